"""Scenarios shared by the optimizer tests (built from missions/paper.yaml with the Scenario helpers)."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest

from mavplan.scenario import Scenario, load_scenario, parse_scenario

PAPER = Path(__file__).resolve().parents[2] / "missions" / "paper.yaml"


def variant(base: Scenario, **changes) -> Scenario:
    """``base`` with document keys replaced, e.g. ``variant(s, limits={"v_min": 25.0})`` (re-validated)."""
    doc = copy.deepcopy(base.document)
    for key, value in changes.items():
        if isinstance(value, dict):
            doc[key].update(value)
        else:
            doc[key] = value
    return parse_scenario(doc, source="test variant")


@pytest.fixture(scope="session", name="variant")
def variant_fixture():
    return variant


@pytest.fixture(scope="session")
def paper() -> Scenario:
    return load_scenario(PAPER)


@pytest.fixture(scope="session")
def fixed_wing(paper) -> Scenario:
    """The paper's scenario flown by a fixed wing with v_min = 25 m/s: the straight lines (22.4 m/s) are too short."""
    return variant(paper, limits={"v_min": 25.0})
