"""Exact per-slot scheduling and the lock-in-free joint (schedule, power) update (Algorithm 1 step 2)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from mavplan.model import NO_GT, slot_rates, throughput
from mavplan.optimize.power import capped_water_filling
from mavplan.optimize.schedule import assign_slots, schedule_and_power, scheduled_gains


def _brute_force_slot(rates: np.ndarray) -> float:
    """Best sum rate of one slot over every assignment respecting C4 (UAV -> GT or nobody)."""
    n_uavs, n_gts = rates.shape
    best = 0.0
    for choice in itertools.product(range(-1, n_gts), repeat=n_uavs):
        used = [k for k in choice if k >= 0]
        if len(used) != len(set(used)):
            continue
        best = max(best, sum(rates[u, k] for u, k in enumerate(choice) if k >= 0))
    return best


@pytest.mark.parametrize("seed", range(10))
def test_assignment_equals_brute_force_on_small_instances(seed):
    rng = np.random.default_rng(seed)
    n_uavs, n_gts = int(rng.integers(1, 4)), int(rng.integers(1, 5))
    rates = np.where(rng.random((6, n_uavs, n_gts)) < 0.7, rng.uniform(0, 5, (6, n_uavs, n_gts)), 0.0)
    schedule = assign_slots(rates)
    for n in range(6):
        got = sum(rates[n, u, k] for u, k in enumerate(schedule[n]) if k != NO_GT)
        assert got == pytest.approx(_brute_force_slot(rates[n]), abs=1e-12)
        used = [k for k in schedule[n] if k != NO_GT]
        assert len(used) == len(set(used))  # C4
        assert all(rates[n, u, k] > 0 for u, k in enumerate(schedule[n]) if k != NO_GT)  # zero-rate pairs dropped


def test_assignment_leaves_a_uav_idle_when_every_link_has_zero_rate():
    rates = np.zeros((1, 2, 3))
    rates[0, 0, 1] = 1.0
    np.testing.assert_array_equal(assign_slots(rates), [[1, NO_GT]])


def _random_quality(rng, n_slots=30, n_uavs=2, n_gts=4):
    return 10 ** rng.uniform(0, 3, (n_slots, n_uavs, n_gts))


@pytest.mark.parametrize("seed", range(5))
def test_joint_update_is_never_worse_than_the_papers_schedule_then_power_step(seed):
    rng = np.random.default_rng(seed)
    quality = _random_quality(rng)
    schedule = np.stack([np.zeros(30, int), np.full(30, 1)], axis=1)
    power = np.full((4, 30), 0.2)
    # the paper's step: schedule for the current powers, then water-fill
    rates = np.log2(1 + np.transpose(power[None] * np.transpose(quality, (1, 2, 0)), (2, 0, 1)))
    paper_b = assign_slots(rates)
    paper_p, _ = capped_water_filling(scheduled_gains(quality, paper_b), 0.5, 0.2)
    paper_value = throughput(slot_rates(quality, paper_b, paper_p), 0.5)
    result = schedule_and_power(quality, schedule, power, 0.5, 0.2, 0.5)
    assert result.throughput >= paper_value - 1e-12
    assert result.throughput == pytest.approx(throughput(slot_rates(quality, result.schedule, result.power_w), 0.5))
    assert np.all(result.power_w.sum(axis=1) <= 30 * 0.2 * (1 + 1e-12))


def test_joint_update_escapes_the_zero_power_lock_in():
    """A GT with zero power everywhere is never scheduled by the paper's step; scoring with potential power revives it."""
    quality = np.full((4, 1, 2), 1.0)
    quality[:, 0, 1] = 100.0  # GT 1 has by far the better link ...
    schedule = np.zeros((4, 1), int)  # ... but the UAV hears GT 0
    power = np.zeros((2, 4))
    power[0] = 0.5  # and GT 1 has no power anywhere
    result = schedule_and_power(quality, schedule, power, 0.5, 0.5, 1.0)
    assert np.all(result.schedule[:, 0] == 1)
    assert result.throughput == pytest.approx(4 * np.log2(1 + 50.0))
