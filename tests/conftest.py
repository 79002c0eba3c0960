"""Fixtures shared across the test packages: optimizer runs are expensive, so each is made once per session."""

from __future__ import annotations

from pathlib import Path

import pytest

from mavplan.scenario import Scenario, load_scenario
from mavplan.solution import Solution

PAPER = Path(__file__).resolve().parents[1] / "missions" / "paper.yaml"


@pytest.fixture(scope="session")
def paper_joint() -> tuple[Scenario, Solution]:
    """Algorithm 1 (Joint) on missions/paper.yaml, solved once per session; read it, never modify it."""
    from mavplan.optimize import optimize

    scenario = load_scenario(PAPER)
    return scenario, optimize(scenario, "joint")
