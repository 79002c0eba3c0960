"""The trajectory step in per-UAV blocks (mavplan.optimize.blocks): exact separation, never worse, core-independent."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from mavplan import model
from mavplan.optimize import bcd
from mavplan.optimize.blocks import BlockTrajectory, external_separation, sub_scenario, uav_blocks
from mavplan.optimize.feasibility import constraint_violations, true_throughput
from mavplan.optimize.init import initial_point
from mavplan.optimize.trajectory import SCALE_M
from mavplan.scenario import load_scenario

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


@pytest.fixture(scope="module")
def crossing():
    """Two fixed wings whose straight lines cross at the same time (d_min 40 m): the blocks' separation binds."""
    return load_scenario(MISSIONS / "crossing.yaml")


def test_every_uav_is_a_block_of_its_own(paper):
    assert [b.tolist() for b in uav_blocks(paper)] == [[0], [1]]


def test_a_sub_scenario_keeps_its_uavs_and_everything_else(paper):
    sub = sub_scenario(paper, np.array([1]))
    assert sub.uav_names == (paper.uav_names[1],) and sub.n_uavs == 1
    np.testing.assert_array_equal(sub.starts, paper.starts[[1]])
    np.testing.assert_array_equal(sub.ends, paper.ends[[1]])
    np.testing.assert_array_equal(sub.gt_positions, paper.gt_positions)
    assert sub.limits == paper.limits and sub.n_slots == paper.n_slots


def test_the_two_halves_of_a_separation_row_add_up_to_the_full_row_and_hold_at_the_op(crossing):
    q = initial_point(crossing).trajectories
    d_min = crossing.limits.d_min
    mine, theirs = external_separation(crossing, q, np.array([0]), 50.0), external_separation(crossing, q, np.array([1]), 50.0)
    assert len(mine.waypoints) == len(theirs.waypoints) > 0  # the lines cross: rows where they come close
    n1 = crossing.n_slots + 1
    assert np.all((mine.waypoints % n1 > 0) & (mine.waypoints % n1 < n1 - 1))  # no rows on fixed start or end points
    wp = mine.waypoints % n1
    np.testing.assert_array_equal(np.sort(wp), np.sort(theirs.waypoints % n1))
    # each half holds at the op (the op is feasible: each UAV is half its distance from the midpoint) ...
    assert np.all(np.sum(mine.directions * q[0, wp], axis=-1) / SCALE_M >= mine.bounds - 1e-9)
    # ... and for the same row of the other block the direction is reversed and the bounds add up to d_min
    order_m, order_t = np.lexsort((mine.bounds, wp)), np.lexsort((theirs.bounds, theirs.waypoints % n1))
    total = mine.bounds[order_m] * SCALE_M + theirs.bounds[order_t] * SCALE_M
    ties = np.abs(np.sum(mine.directions[order_m] + theirs.directions[order_t], axis=-1)) < 1e-9
    assert np.allclose(total[ties], d_min + 5e-5, atol=1e-6) and ties.any()


def test_block_steps_keep_crossing_uavs_apart_and_never_lose_throughput(crossing):
    start = initial_point(crossing)
    q, schedule, power = start.trajectories, start.schedule, start.power_w
    blocks = BlockTrajectory(crossing, [np.array([0]), np.array([1])])

    def objective(traj):
        return true_throughput(crossing, traj, schedule, power)

    values = [objective(q)]
    for _ in range(6):
        q, value, taken = blocks.improve(q, schedule, power, objective, 1, 1e-4)
        assert taken == 2  # one solve per block
        assert constraint_violations(crossing, q) == []
        values.append(value)
    assert all(b >= a for a, b in zip(values, values[1:]))
    assert values[-1] > values[0] * 1.05
    assert blocks.union_rejections == 0  # the halves make every union feasible, not the final check
    _, between = model.pair_min_distance_between_waypoints(q)
    assert between.min() >= crossing.limits.d_min - 1e-3


def test_a_large_plan_is_solved_in_blocks_and_does_not_depend_on_the_cores(crossing, monkeypatch):
    monkeypatch.setattr(bcd, "MULTISTART_MAX_LINKS", 0)  # crossing's 120 links count as large: one run, in blocks
    plans = []
    for cores in (1, 2):
        monkeypatch.setattr(bcd, "_cores", lambda cores=cores: cores)
        plans.append(bcd.run_scheme(crossing, "joint", max_iterations=3))
    one, two = plans
    np.testing.assert_array_equal(one.trajectories, two.trajectories)
    np.testing.assert_array_equal(one.schedule, two.schedule)
    assert one.throughput_bits_per_hz == two.throughput_bits_per_hz
    assert one.solver["solves"] == 2 * (len(one.history) - 1)  # each iteration: one solve per block
    assert any(note.startswith("trajectory step per UAV (2 blocks)") for note in one.notes)
    assert constraint_violations(crossing, one.trajectories) == []


def test_blocks_solved_in_threads_give_the_same_step_as_one_after_the_other(crossing):
    start = initial_point(crossing)

    def step(pool):
        blocks = BlockTrajectory(crossing, [np.array([0]), np.array([1])], pool)
        return blocks.improve(start.trajectories, start.schedule, start.power_w,
                              lambda t: true_throughput(crossing, t, start.schedule, start.power_w), 2, 1e-4)

    with ThreadPoolExecutor(2) as pool:
        threaded = step(pool)
    alone = step(None)
    np.testing.assert_array_equal(threaded[0], alone[0])
    assert threaded[1:] == alone[1:]
