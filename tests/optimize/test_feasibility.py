"""The optimizer's acceptance test names every violated constraint family (C1-C3, C6-C10) and passes feasible plans."""

from __future__ import annotations

import pytest

from mavplan.optimize.feasibility import constraint_violations
from mavplan.optimize.init import initial_point


@pytest.fixture(scope="module")
def feasible(paper):
    return initial_point(paper).trajectories


def _broken(q, edit):
    q = q.copy()
    edit(q)
    return q


def test_a_feasible_initial_point_has_no_violations(paper, feasible):
    assert constraint_violations(paper, feasible) == []


@pytest.mark.parametrize(
    "label, edit",
    [
        ("C1", lambda q: q.__setitem__((0, 0, 0), q[0, 0, 0] + 1.0)),
        ("C2", lambda q: q.__setitem__((0, 10, 0), q[0, 10, 0] + 40.0)),
        ("C3", lambda q: q.__setitem__((1, 5, 2), 99.0)),
        ("C6", lambda q: q.__setitem__((0, 10, 1), q[0, 10, 1] + 12.0)),
        ("C7", lambda q: q.__setitem__((0, 30, 2), q[0, 30, 2] - 15.0)),
        ("C8", lambda q: q.__setitem__((1, slice(17, 24), 2), 200.0)),  # undo the tent: the paths cross
    ],
)
def test_each_broken_constraint_is_reported(paper, feasible, label, edit):
    problems = constraint_violations(paper, _broken(feasible, edit))
    assert any(p.startswith(label + ":") for p in problems), problems


def test_entering_an_uncertainty_region_is_reported(paper, variant):
    wide = variant(paper, jammers=[{"name": "j1", "position": [100.0, -50.0, 0.0], "radius": 120.0, "power": 0.4}])
    q = initial_point(wide).trajectories.copy()
    assert constraint_violations(wide, q) == []
    q[1, 2] = [100.0, -50.0, 110.0]  # 110 m above the estimate, inside the 120 m hemisphere
    assert any(p.startswith("C10:") for p in constraint_violations(wide, q))


def test_minimum_speed_is_checked_when_set(fixed_wing):
    q = initial_point(fixed_wing).trajectories.copy()
    q[0, 12] = q[0, 11] + 0.2 * (q[0, 12] - q[0, 11])  # one short step
    assert any(p.startswith("C9:") for p in constraint_violations(fixed_wing, q))


def test_a_wrong_shape_is_reported_instead_of_checked(paper, feasible):
    assert constraint_violations(paper, feasible[:, :-1])[0].startswith("trajectories: shape")
