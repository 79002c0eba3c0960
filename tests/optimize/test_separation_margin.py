"""vehicle.separation_margin: the optimizer keeps every pair d_min + margin apart, the checker judges d_min."""

from __future__ import annotations

import copy

import pytest

from mavplan.check import check_solution, separation_note
from mavplan.errors import InputError
from mavplan.optimize import optimize
from mavplan.scenario import parse_scenario
from mavplan.solution import Solution

# Two fixed wings whose straight paths cross at the origin at the same time, in a 10 m band (no room to
# pass above each other), with their ground terminals 28 m apart under the crossing: the plan wants
# both UAVs over the terminals, so the separation is what holds them apart.
CROSSING = {
    "version": 1, "name": "crossing_margin",
    "time": {"horizon": 20.0, "slot": 1.0},
    "limits": {"v_max": 30.0, "v_min": 15.0, "h_min": 100.0, "h_max": 110.0, "d_min": 40.0,
               "turn_max_deg": 45.0, "climb_max_deg": 10.0},
    "radio": {"p_mean": 0.2, "p_peak": 0.5, "noise_dbm_per_hz": -169.0, "beta0_db": -30.0},
    "uavs": [{"name": "uav1", "start": [-250.0, 0.0, 105.0], "end": [250.0, 0.0, 105.0]},
             {"name": "uav2", "start": [0.0, -250.0, 105.0], "end": [0.0, 250.0, 105.0]}],
    "ground_terminals": [{"name": "gt1", "position": [10.0, 10.0, 0.0]},
                         {"name": "gt2", "position": [-10.0, -10.0, 0.0]}],
    "solver": {"tolerance": 1e-3, "max_iterations": 4, "sca_steps": 3},
}
TOL_M = 0.05  # the solver's: rows are kept with a small inward offset, the checker's distance tolerance is 1e-3 m


def _scenario(margin: float | None):
    doc = copy.deepcopy(CROSSING)
    if margin is not None:
        doc["vehicle"] = {"separation_margin": margin}
    return parse_scenario(doc)


@pytest.fixture(scope="module")
def plans() -> dict[float, tuple]:
    out = {}
    for margin in (0.0, 20.0):
        s = _scenario(margin)
        sol = optimize(s, "joint")
        out[margin] = (s, sol, check_solution(sol, s))
    return out


def test_without_a_margin_the_crossing_is_planned_about_d_min_apart(plans):
    s, _sol, report = plans[0.0]
    assert report.feasible
    sep = report.separation
    assert sep is not None and sep.margin_planned_m == 0.0
    assert s.limits.d_min - TOL_M <= sep.closest_approach_m < s.limits.d_min + 5.0
    assert separation_note(sep) is not None and "vehicle.separation_margin" in separation_note(sep)


def test_with_a_margin_the_crossing_keeps_d_min_plus_the_margin(plans):
    s, sol, report = plans[20.0]
    assert report.feasible  # judged against limits.d_min = 40 m, the hard constraint
    sep = report.separation
    assert sep is not None
    assert sep.d_min_m == 40.0 and sep.margin_planned_m == 20.0
    assert sep.closest_approach_m >= 60.0 - TOL_M
    assert sep.margin_kept_m == pytest.approx(sep.closest_approach_m - 40.0)
    assert separation_note(sep) is None
    # the solution embeds the user's scenario (d_min 40 and the margin), not the planning one
    assert sol.scenario_document["limits"]["d_min"] == 40.0
    assert sol.scenario_document["vehicle"]["separation_margin"] == 20.0
    js = report.to_json()["separation"]
    assert js["margin_planned_m"] == 20.0 and js["closest_approach_m"] == pytest.approx(sep.closest_approach_m)
    assert any("vehicle.separation_margin 20 m" in n for n in s.notes)


def test_the_checker_accepts_the_margin_plan_against_d_min_alone(plans):
    s0, _, _ = plans[0.0]
    _, sol20, _ = plans[20.0]
    assert check_solution(sol20, s0).feasible  # the same plan, judged with no margin at all
    _, sol0, _ = plans[0.0]
    s20, _, _ = plans[20.0]
    report = check_solution(sol0, s20)  # a plan short of the margin is still feasible: the margin is room, not C8
    assert report.feasible and report.separation is not None and report.separation.margin_kept_m < 20.0


def test_planning_folds_the_margin_into_d_min_once_and_no_margin_is_the_scenario_itself():
    s = _scenario(20.0)
    p = s.for_planning()
    assert p.limits.d_min == 60.0 and p.vehicle.separation_margin == 0.0
    assert p.for_planning() is p
    assert p.document is s.document and s.limits.d_min == 40.0
    plain = _scenario(None)
    assert plain.vehicle.separation_margin == 0.0 and plain.for_planning() is plain


@pytest.mark.parametrize("value, expected", [(-1.0, "greater than or equal to 0"), ("20", "number"),
                                             (float("nan"), "finite")])
def test_bad_margins_are_refused_with_the_key_named(value, expected):
    with pytest.raises(InputError) as exc:
        _scenario(value)
    text = str(exc.value)
    assert "vehicle.separation_margin" in text and expected in text


def test_a_margin_the_fixed_starts_cannot_keep_is_refused_naming_the_largest_that_fits():
    doc = copy.deepcopy(CROSSING)
    doc["uavs"][1]["start"] = [-250.0, 50.0, 105.0]  # 50 m from uav1's start: d_min 40 + 20 does not fit
    doc["vehicle"] = {"separation_margin": 20.0}
    with pytest.raises(InputError) as exc:
        parse_scenario(doc)
    text = str(exc.value)
    assert "vehicle.separation_margin" in text and "at most 10.00 m" in text
    doc["vehicle"] = {"separation_margin": 10.0}
    assert parse_scenario(doc).vehicle.separation_margin == 10.0


def test_a_single_uav_has_no_separation_to_report():
    doc = copy.deepcopy(CROSSING)
    doc["uavs"] = doc["uavs"][:1]
    doc["vehicle"] = {"separation_margin": 20.0}
    s = parse_scenario(doc)
    assert s.for_planning() is s
    sol = optimize(s, "no-opt")
    assert isinstance(sol, Solution) and check_solution(sol, s).separation is None


def test_closest_approach_is_the_continuous_time_minimum_of_any_pair():
    import numpy as np

    from mavplan.check import closest_approach

    q = np.array([[[-100.0, 0.0, 100.0], [100.0, 0.0, 100.0]],  # crossing at the origin 10 m apart in height
                  [[0.0, -100.0, 110.0], [0.0, 100.0, 110.0]]])
    sep = closest_approach(q, ["a", "b"], 10.0)
    assert sep is not None and sep.closest_approach_m == pytest.approx(10.0) and sep.pair == "a-b" and sep.slot == 1
    assert separation_note(sep) is not None  # 0 m over d_min, no margin planned
    assert separation_note(closest_approach(q, ["a", "b"], 4.0)) is None  # 6 m over d_min
    assert separation_note(closest_approach(q, ["a", "b"], 10.0, margin=5.0)) is None  # planned with a margin
    assert closest_approach(q[:1], ["a"], 10.0) is None
