"""Feasibility restoration of the initial point: horizontal detours where the vertical tents cannot separate.

Every scenario here is one where no vertical move helps (a band thinner than
``d_min``, or no band at all), so a feasible start exists only with the paths
bent sideways.  Each is checked with the true constraints and then planned
end to end through ``mavplan plan``.
"""

from __future__ import annotations

import copy
import json
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from mavplan import model
from mavplan.cli import cli
from mavplan.errors import JobError
from mavplan.optimize import surrogates as sg
from mavplan.optimize.feasibility import constraint_violations
from mavplan.optimize.init import initial_point, separate_paths
from mavplan.optimize.restore import (
    INWARD_M,
    RESTORE_SEPARATION_FACTOR,
    describe_violations,
    restore_feasibility,
    row_violations,
    separation_directions,
    total_violation,
)
from mavplan.scenario import Scenario, load_scenario, parse_scenario

MISSIONS = Path(__file__).resolve().parents[2] / "missions"
CROSSING = yaml.safe_load((MISSIONS / "crossing.yaml").read_text())


def _doc(limits: dict | None = None, uavs: list | None = None, **top) -> dict:
    doc = copy.deepcopy(CROSSING)
    doc["limits"].update(limits or {})
    if uavs is not None:
        doc["uavs"] = uavs
    doc.update(top)
    return doc


def _star(n: int, radius: float, z: float) -> list[dict]:
    """``n`` UAVs on a circle, each flying through the centre to the opposite point: all meet there at T/2."""
    angles = np.radians(np.arange(n) * 360.0 / n + 10.0)
    return [
        {"name": f"uav{i + 1}", "start": [float(radius * np.cos(a)), float(radius * np.sin(a)), z],
         "end": [float(-radius * np.cos(a)), float(-radius * np.sin(a)), z]}
        for i, a in enumerate(angles)
    ]


FLAT = _doc(limits={"h_min": 120.0, "h_max": 120.0})  # one altitude: no vertical freedom at all
THREE = _doc(  # three UAVs converging on one point at one altitude, a shorter mission
    limits={"h_min": 120.0, "h_max": 120.0}, uavs=_star(3, 600.0, 120.0), name="converging",
    time={"horizon": 60.0, "slot": 2.0}, solver={"tolerance": 1e-3, "max_iterations": 4, "sca_steps": 3},
)
# a head-on swap on one line at one altitude with v_max T 0.5 m over the distance: each UAV can
# bend at most sqrt(500.25^2 - 500^2) = 15.8 m sideways, so d_min = 40 m cannot be kept
HEAD_ON = _doc(
    limits={"h_min": 120.0, "h_max": 120.0, "v_max": 1000.5 / 120.0, "v_min": 5.0},
    uavs=[{"name": "uav1", "start": [-500, 0, 120], "end": [500, 0, 120]},
          {"name": "uav2", "start": [500, 0, 120], "end": [-500, 0, 120]}],
    name="head_on",
)


def _scenario(doc: dict) -> Scenario:
    return parse_scenario(copy.deepcopy(doc), source="test")


def _straight(s: Scenario) -> np.ndarray:
    return s.starts[:, None] + np.linspace(0, 1, s.n_slots + 1)[None, :, None] * (s.ends - s.starts)[:, None]


def _assert_restored_horizontally(s: Scenario) -> np.ndarray:
    """The initial point is feasible, needed the restoration, and bent the paths sideways."""
    straight = _straight(s)
    _, before = model.pair_min_distance_between_waypoints(straight)
    assert before.min(axis=1).max() < 1e-6  # every pair really meets
    with pytest.raises(JobError, match="cannot separate"):
        separate_paths(s, straight)  # no vertical tent fits
    start = initial_point(s)
    q = start.trajectories
    assert constraint_violations(s, q) == []
    assert any(note.startswith("initial paths restored to feasibility") for note in start.notes), start.notes
    _, between = model.pair_min_distance_between_waypoints(q)
    assert between.min() >= s.limits.d_min
    assert q[..., 2].min() >= s.limits.h_min and q[..., 2].max() <= s.limits.h_max
    # with a band thinner than d_min the vertical gap alone cannot do it: the paths left their lines
    sideways = np.linalg.norm(q[..., :2] - straight[..., :2], axis=-1).max()
    assert sideways > (s.limits.d_min - (s.limits.h_max - s.limits.h_min)) / 2
    return q


def test_a_crossing_at_one_fixed_altitude_is_restored_by_a_horizontal_detour():
    s = _scenario(FLAT)
    q = _assert_restored_horizontally(s)
    np.testing.assert_allclose(q[..., 2], 120.0, atol=1e-9)


def test_the_crossing_in_a_band_thinner_than_d_min_is_restored_by_a_horizontal_detour():
    s = load_scenario(MISSIONS / "crossing_flat.yaml")
    assert s.limits.h_max - s.limits.h_min < s.limits.d_min
    _assert_restored_horizontally(s)


def test_three_uavs_converging_on_one_point_are_restored():
    s = _scenario(THREE)
    _assert_restored_horizontally(s)


@pytest.mark.parametrize(
    "limits, no_angles",
    [
        ({}, False),  # rotary wing (v_min = 0), turns <= 45 deg: Young's bound
        ({"turn_max_deg": 120.0}, False),  # turns over 90 deg: the projection-product bound
        ({}, True),  # no turn or climb limit
        ({"v_min": 25.0}, False),  # fixed wing: the straight lines are too short, the loiter polygons cross
    ],
    ids=["rotary", "wide-turns", "no-angles", "loiter"],
)
def test_the_paper_scenario_at_one_altitude_is_restored_under_every_turn_model(paper, variant, limits, no_angles):
    s = variant(paper, limits={"h_min": 200.0, "h_max": 200.0, **limits})
    if no_angles:
        s = s.without_angle_limits()
    start = initial_point(s)
    assert constraint_violations(s, start.trajectories) == []
    assert any(note.startswith("initial paths restored to feasibility") for note in start.notes), start.notes
    np.testing.assert_allclose(start.trajectories[..., 2], 200.0, atol=1e-9)


def test_a_detour_under_a_tight_turn_limit_takes_several_monotone_steps():
    s = _scenario(_doc(limits={"h_min": 120.0, "h_max": 120.0, "turn_max_deg": 0.5}))
    fixed = restore_feasibility(s, _straight(s))
    assert constraint_violations(s, fixed.trajectories) == []
    assert np.all(np.diff([fixed.violation_before, *fixed.history]) < 0)
    assert model.turn_angles_deg(fixed.trajectories).max() <= 0.5 + 1e-4


def test_the_restoration_lowers_the_violation_monotonically_to_zero():
    s = _scenario(FLAT)
    straight = _straight(s)
    d_sep = RESTORE_SEPARATION_FACTOR * s.limits.d_min
    before = total_violation(s, straight, d_sep)
    # at the straight lines only C8 is violated: d_sep - closest over the slots around the crossing
    rows = row_violations(s, straight, d_sep, INWARD_M)
    assert {f for f, v in rows.items() if v.max() > 0} == {"C8"}
    assert before == pytest.approx(rows["C8"].sum())
    fixed = restore_feasibility(s, straight)
    assert fixed.violation_before == pytest.approx(before)
    assert fixed.steps >= fixed.accepted >= 1
    assert np.all(np.diff([before, *fixed.history]) < 0)
    assert fixed.history[-1] <= 1e-9  # the margined targets (1.1 d_min, INWARD_M) are met, not just the limits
    assert constraint_violations(s, fixed.trajectories) == []
    np.testing.assert_array_equal(fixed.trajectories[:, 0], s.starts)
    np.testing.assert_array_equal(fixed.trajectories[:, -1], s.ends)


def test_row_violations_agree_with_the_true_check_on_a_feasible_point(paper):
    q = initial_point(paper).trajectories
    assert constraint_violations(paper, q) == []
    rows = row_violations(paper, q, paper.limits.d_min, 0.0)
    assert max(float(v.max(initial=0.0)) for v in rows.values()) <= 1e-5


def test_the_failure_description_names_the_family_the_uav_and_the_slot(paper):
    q = initial_point(paper).trajectories.copy()
    q[0, 10, :2] += [0.0, 20.0]  # a kink in uav1's path at waypoint 10: the sharpest turn is there, after slot 10
    lines = describe_violations(paper, q)
    turn = [line for line in lines if line.startswith("C6 (turn over alpha_max): uav1 turns ")]
    assert turn and "after slot 10" in turn[0] and "alpha_max = 45 deg" in turn[0], lines
    worst = float(model.turn_angles_deg(q)[0].max())
    assert f"{worst:.2f} deg" in turn[0]
    assert describe_violations(paper, initial_point(paper).trajectories) == []


def test_a_pair_that_meets_exactly_is_pushed_apart_sideways():
    r0 = np.array([[0.0, 0.0, 0.0], [30.0, 0.0, 5.0]])
    r1 = np.array([[10.0, 0.0, 0.0], [40.0, 2.0, 5.0]])
    e = separation_directions(r0, r1)
    np.testing.assert_allclose(e[0], [0.0, 1.0, 0.0])  # left of the relative motion, horizontal
    np.testing.assert_allclose(e[1], sg.segment_separation_direction(r0[1:], r1[1:])[0])  # otherwise unchanged


def test_no_room_for_a_detour_is_a_job_error_naming_the_constraint_the_uavs_and_the_slot():
    s = _scenario(HEAD_ON)
    with pytest.raises(JobError) as info:
        initial_point(s)
    message = str(info.value)
    assert message.startswith("cannot find a feasible initial point: C8 (separation): uav1 and uav2 ")
    assert "in slot 3" in message  # the pair meets at slot 30/31 of 60
    assert "vertical tents failed" in message and "feasibility restoration" in message


def _plan(tmp_path: Path, doc_or_path) -> tuple:
    if isinstance(doc_or_path, Path):
        path = doc_or_path
    else:
        path = tmp_path / "scenario.yaml"
        path.write_text(yaml.safe_dump(doc_or_path))
    out = tmp_path / "out"
    result = CliRunner().invoke(
        cli, ["plan", str(path), "-o", str(out), "--no-missions", "--no-figures", "--monte-carlo", "20"], terminal_width=200
    )
    return result, out


@pytest.mark.parametrize("case", ["crossing_flat.yaml", "flat", "converging"])
def test_mavplan_plan_from_a_restored_start_exits_0_with_a_feasible_verdict(tmp_path, case):
    doc = {"flat": FLAT, "converging": THREE}.get(case, MISSIONS / case)
    result, out = _plan(tmp_path, doc)
    assert result.exit_code == 0, result.output
    solution = json.loads((out / "solution.json").read_text())
    assert solution["check"]["feasible"] is True and solution["check"]["violations"] == []


def test_mavplan_plan_without_a_feasible_start_exits_1_naming_it(tmp_path):
    result, out = _plan(tmp_path, HEAD_ON)
    assert result.exit_code == 1, result.output
    assert "Traceback" not in result.output
    assert "C8 (separation): uav1 and uav2" in " ".join(result.output.split())
    assert not (out / "solution.json").exists()


def test_a_start_inside_another_uavs_d_min_is_bad_input(tmp_path):
    """Starts are fixed (C1): no restoration can help, and the scenario check says so before any solve."""
    doc = _doc(uavs=[{"name": "uav1", "start": [-1000, -1000, 120], "end": [1000, 1000, 120]},
                     {"name": "uav2", "start": [-1000, -975, 120], "end": [1000, -1000, 120]}])
    result, out = _plan(tmp_path, doc)
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    errors = [line for line in result.output.splitlines() if line.startswith("error:")]
    assert any("uavs[1].start" in line and "at least d_min=40 m from uavs[0].start" in line for line in errors), errors
    assert not out.exists()
