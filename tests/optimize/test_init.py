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


def test_association_candidates_are_every_ordered_split_of_the_terminals(paper):
    from mavplan.optimize.init import association_candidates

    cands = association_candidates(paper)
    assert len(cands) == len(set(cands)) == 120  # 4! orders x 5 cut points between 2 UAVs
    for cand in cands:
        assert sorted(k for gts in cand for k in gts) == list(range(paper.n_gts))


def test_association_candidates_beyond_the_limit_are_a_deterministic_sample(paper):
    from mavplan.optimize.init import association_candidates

    first, again = association_candidates(paper, limit=30), association_candidates(paper, limit=30)
    assert first == again and len(first) == 30 == len(set(first))


def test_a_visit_path_hovers_over_each_terminal_at_h_min_and_meets_the_single_uav_limits(paper):
    from mavplan.optimize.init import constraint_violations_single, visit_path

    gts = [2, 3]  # uav1: gt3 then gt4
    for descend in (True, False):
        path = visit_path(paper, 0, gts, descend)
        assert path is not None and path.shape == (paper.n_slots + 1, 3)
        np.testing.assert_allclose(path[0], paper.starts[0])
        np.testing.assert_allclose(path[-1], paper.ends[0])
        assert not constraint_violations_single(paper, path)
        for k in gts:
            over = np.linalg.norm(path[:, :2] - paper.gt_positions[k, :2], axis=-1) < 1e-9
            assert over.sum() >= 2  # arrives and hovers
            if descend:
                np.testing.assert_allclose(path[over, 2], paper.limits.h_min)
    assert visit_path(paper, 0, list(range(paper.n_gts)) * 3) is None  # 12 legs do not fit in 40 slots


def test_visit_starts_are_feasible_and_scored_by_their_true_objective(paper, fixed_wing):
    from mavplan.optimize.init import visit_starts

    starts = visit_starts(paper, 2)
    assert len(starts) == 4  # two per altitude profile
    straight = initial_point(paper)
    for value, start in starts:
        assert constraint_violations(paper, start.trajectories) == []
        assert value == pytest.approx(true_throughput(paper, start.trajectories, start.schedule, start.power_w), rel=1e-12)
        assert np.all(start.power_w.mean(axis=1) <= paper.radio.p_mean_w * (1 + 1e-9))
        assert value > true_throughput(paper, straight.trajectories, straight.schedule, straight.power_w)
    assert starts[0][0] >= starts[1][0] and starts[2][0] >= starts[3][0]
    assert visit_starts(fixed_wing, 2) == []  # fixed wings cannot hover


def test_loiter_starts_place_the_polygons_beside_different_terminals_and_are_feasible(paper, fixed_wing):
    from mavplan.optimize.init import loiter_starts

    starts = loiter_starts(fixed_wing, 10)
    assert len(starts) >= 2
    assert [v for v, _ in starts] == sorted((v for v, _ in starts), reverse=True)
    for _, start in starts:
        assert constraint_violations(fixed_wing, start.trajectories) == []
        assert np.all(np.linalg.norm(np.diff(start.trajectories, axis=1), axis=-1) >= fixed_wing.limits.v_min * fixed_wing.slot_s - 1e-6)
        assert any(note.startswith("initial paths: loiter polygons beside") for note in start.notes)
    paths = [start.trajectories for _, start in starts]
    assert not any(np.array_equal(a, b) for i, a in enumerate(paths) for b in paths[i + 1 :])
    assert loiter_starts(paper, 2) == []  # rotary wings hover instead (visit starts)
