"""The initial point (MODEL.md "Initial point"): straight lines, separated where they cross, detoured for v_min."""

from __future__ import annotations

import numpy as np
import pytest

from mavplan import model
from mavplan.errors import JobError
from mavplan.model import NO_GT
from mavplan.optimize.feasibility import constraint_violations, true_throughput
from mavplan.optimize.init import initial_point


def test_paper_initial_point_is_feasible_and_reproduces_the_no_opt_throughput(paper):
    start = initial_point(paper)
    assert constraint_violations(paper, start.trajectories) == []
    # MODEL.md reference for "No opt.": 9.17 bit/Hz
    assert true_throughput(paper, start.trajectories, start.schedule, start.power_w) == pytest.approx(9.17, abs=0.01)
    np.testing.assert_array_equal(start.power_w, paper.radio.p_mean_w)


def test_paper_initial_paths_are_separated_by_a_tent_and_the_notes_say_so(paper):
    start = initial_point(paper)
    _, between = model.pair_min_distance_between_waypoints(start.trajectories)
    assert between.min() >= paper.limits.d_min  # the straight lines cross exactly at (250, 0, 200)
    assert any(note.startswith("initial paths separated") for note in start.notes)
    moved = np.abs(start.trajectories[:, :, 2] - 200.0)
    assert moved.max() == pytest.approx(1.25 * paper.limits.d_min)  # one UAV lowered by the tent ...
    assert np.all(start.trajectories[:, :, :2] == pytest.approx(
        paper.starts[:, None, :2] + np.linspace(0, 1, 41)[None, :, None] * (paper.ends - paper.starts)[:, None, :2]
    ))  # ... the horizontal paths stay straight at constant speed
    assert model.climb_angles_deg(start.trajectories).max() <= paper.limits.climb_max_deg


def test_paper_initial_association_serves_gt3_then_gt4_and_gt1_then_gt2(paper):
    schedule = initial_point(paper).schedule
    gt = {name: k for k, name in enumerate(paper.gt_names)}
    np.testing.assert_array_equal(schedule[:20, 0], gt["gt3"])
    np.testing.assert_array_equal(schedule[20:, 0], gt["gt4"])
    np.testing.assert_array_equal(schedule[:20, 1], gt["gt1"])
    np.testing.assert_array_equal(schedule[20:, 1], gt["gt2"])


def test_without_a_given_association_each_gt_goes_to_the_uav_passing_nearest(paper, variant):
    doc_initial = variant(paper, initial=None)
    start = initial_point(doc_initial)
    served = {int(k) for k in np.unique(start.schedule) if k != NO_GT}
    assert served == set(range(paper.n_gts))
    for row in start.schedule:  # C4: no GT heard by two UAVs in a slot
        used = [k for k in row if k != NO_GT]
        assert len(used) == len(set(used))


def test_fixed_wing_initial_point_loiters_to_keep_v_min_and_stays_feasible(fixed_wing):
    start = initial_point(fixed_wing)
    assert constraint_violations(fixed_wing, start.trajectories) == []
    assert model.speeds(start.trajectories, fixed_wing.slot_s).min() >= 25.0 - 1e-6
    assert model.turn_angles_deg(start.trajectories).max() <= 45.0 + 1e-6
    assert sum("loiter polygon" in note for note in start.notes) == 2


def test_an_initial_point_that_cannot_meet_v_min_is_a_job_error(paper, variant):
    close = variant(
        paper,
        limits={"v_min": 25.0},
        uavs=[
            {"name": "uav1", "start": [50, 100, 200], "end": [60, 100, 200]},
            {"name": "uav2", "start": [50, -100, 200], "end": [450, 100, 200]},
        ],
    )
    with pytest.raises(JobError, match="too short to fly"):
        initial_point(close)


def test_crossing_fixed_wings_with_no_room_for_one_tent_are_separated_by_moving_both():
    """missions/crossing.yaml: simultaneous crossing at 120 m in [80, 150] m, d_min 40 m, climbs <= 8 deg.

    Lowering one UAV by 1.25 d_min = 50 m leaves h_min, raising one leaves h_max:
    only moving both apart gives a feasible start (it exists: 95 m and 145 m).
    """
    from pathlib import Path

    from mavplan.scenario import load_scenario

    s = load_scenario(Path(__file__).resolve().parents[2] / "missions" / "crossing.yaml")
    straight = s.starts[:, None] + np.linspace(0, 1, s.n_slots + 1)[None, :, None] * (s.ends - s.starts)[:, None]
    _, before = model.pair_min_distance_between_waypoints(straight)
    assert before.min() < 1e-6  # the straight lines really meet
    start = initial_point(s)
    assert constraint_violations(s, start.trajectories) == []
    z = start.trajectories[:, :, 2]
    assert z.max() > 120.0 + 1.0 and z.min() < 120.0 - 1.0  # one went up, the other down
    assert any("raised" in note and "lowered" in note for note in start.notes)
