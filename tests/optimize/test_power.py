"""Capped water-filling is the optimum of the per-GT power problem (MODEL.md C5, Algorithm 1 step 3)."""

from __future__ import annotations

import cvxpy as cp
import numpy as np
import pytest

from mavplan.optimize.power import capped_water_filling, potential_power


def _generic_optimum(gains: np.ndarray, p_peak: float, p_mean: float) -> float:
    p = cp.Variable(gains.size)
    objective = cp.sum(cp.log(1 + cp.multiply(gains, p))) / np.log(2)
    cp.Problem(cp.Maximize(objective), [p >= 0, p <= p_peak, cp.sum(p) <= gains.size * p_mean]).solve(solver=cp.CLARABEL)
    return float(objective.value)


def _value(gains, power):
    return float(np.sum(np.log2(1 + gains * power)))


@pytest.mark.parametrize("seed", range(12))
def test_water_filling_matches_a_generic_convex_solver_on_random_instances(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 40))
    gains = np.where(rng.random(n) < 0.6, 10 ** rng.uniform(-1, 3, n), 0.0)  # 1/W, some slots unscheduled
    p_peak, p_mean = 0.5, float(rng.uniform(0.05, 0.4))
    power, levels = capped_water_filling(gains[None], p_peak, p_mean)
    assert np.all(power >= 0) and np.all(power <= p_peak + 1e-15)
    assert power.sum() <= n * p_mean * (1 + 1e-12)
    assert np.all(power[0][gains == 0] == 0)
    assert _value(gains, power[0]) >= _generic_optimum(gains, p_peak, p_mean) - 1e-6


def test_water_filling_gives_peak_power_where_scheduled_when_the_budget_does_not_bind():
    gains = np.array([[5.0, 0.0, 20.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]])
    power, levels = capped_water_filling(gains, p_peak=0.5, p_mean=0.2)  # 3 slots at 0.5 W <= 10 * 0.2 W
    np.testing.assert_array_equal(power[0], np.where(gains[0] > 0, 0.5, 0.0))
    assert np.isinf(levels[0])


def test_water_filling_spends_the_whole_budget_when_it_binds_and_pours_more_into_better_slots():
    gains = np.array([[1.0, 4.0, 16.0, 64.0]])
    power, level = capped_water_filling(gains, p_peak=0.5, p_mean=0.2)
    assert power.sum() == pytest.approx(0.8, rel=1e-12)
    assert np.all(np.diff(power[0]) >= 0)
    active = (power[0] > 0) & (power[0] < 0.5)
    np.testing.assert_allclose(power[0][active] + 1 / gains[0][active], level[0], rtol=1e-9)


def test_potential_power_is_what_a_gt_would_get_at_its_water_level():
    levels = np.array([0.3, np.inf])
    gains = np.array([[10.0, 2.0, 0.0], [10.0, 2.0, 0.0]])
    pot = potential_power(gains, levels, p_peak=0.5)
    np.testing.assert_allclose(pot[0], [0.2, 0.0, 0.0])
    np.testing.assert_allclose(pot[1], [0.5, 0.5, 0.0])
