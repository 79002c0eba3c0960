"""Power step of Algorithm 1: capped water-filling per ground terminal (MODEL.md C5).

For a fixed trajectory and schedule the power problem separates per GT ``k``::

    maximize  sum_n log2(1 + P[n] a[n])   s.t.  0 <= P[n] <= p_peak,  sum_n P[n] <= N p_mean,

with ``a[n]`` the scheduled link's SINR per watt (1/W; 0 when GT ``k`` is not
scheduled in slot ``n``).  Its optimum is ``P[n] = clip(mu - 1/a[n], 0, p_peak)``
with the water level ``mu`` set so the energy budget is met, or ``P = p_peak``
wherever ``a > 0`` when even that fits the budget (the budget does not bind).
"""

from __future__ import annotations

import numpy as np


def capped_water_filling(gains: np.ndarray, p_peak: float, p_mean: float) -> tuple[np.ndarray, np.ndarray]:
    """Optimal powers ``(K, N)`` W and water levels ``(K,)`` W (``inf`` where the budget does not bind).

    ``gains`` is ``(K, N)``: SINR per watt of GT ``k``'s scheduled link in slot ``n``, 0 if unscheduled.
    The level is exact, not searched: a GT's energy ``E(mu) = sum_n clip(mu - 1/a[n], 0, p_peak)`` is
    piecewise linear in ``mu`` with breakpoints at ``1/a[n]`` and ``1/a[n] + p_peak``, so the level is
    interpolated on the segment where ``E`` crosses the budget.  The result never exceeds the budget
    ``N p_mean`` per GT (it is scaled down by rounding's worth where it would).
    """
    gains = np.asarray(gains, dtype=float)
    n_gts, n_slots = gains.shape
    budget = n_slots * p_mean
    active = gains > 0
    power = np.zeros_like(gains)
    levels = np.full(n_gts, np.inf)
    fits = active.sum(axis=1) * p_peak <= budget
    power[fits] = np.where(active[fits], p_peak, 0.0)
    bind = np.nonzero(~fits)[0]
    if bind.size:
        with np.errstate(divide="ignore"):
            floors = np.where(active[bind], 1.0 / np.where(active[bind], gains[bind], 1.0), np.inf)  # 1/a, W
        for row, k in enumerate(bind):
            levels[k] = _water_level(np.sort(floors[row][active[k]]), p_peak, budget)
        filled = np.clip(levels[bind, None] - floors, 0.0, p_peak)  # 0 where unscheduled (floor inf)
        spent = filled.sum(axis=1)
        over = spent > budget
        filled[over] *= (budget / spent[over] * (1.0 - 1e-12))[:, None]
        power[bind] = filled
    return power, levels


def _water_level(floors: np.ndarray, p_peak: float, budget: float) -> float:
    """The level ``mu`` (W) with ``sum clip(mu - floors, 0, p_peak) = budget``; ``floors`` sorted, and at full power they overspend."""
    if budget <= 0.0:
        return float(floors[0])
    cumulative = np.concatenate(([0.0], np.cumsum(floors)))
    breakpoints = np.sort(np.concatenate((floors, floors + p_peak)))
    below = np.searchsorted(floors, breakpoints, side="left")  # slots with 1/a < mu: filling or full
    full = np.searchsorted(floors + p_peak, breakpoints, side="right")  # slots with 1/a + p_peak <= mu: full
    energy = p_peak * full + (below - full) * breakpoints - (cumulative[below] - cumulative[full])
    b = int(np.argmax(energy >= budget))  # energy at the last breakpoint is the overspending full power
    e0, e1, m0, m1 = energy[b - 1], energy[b], breakpoints[b - 1], breakpoints[b]
    return float(m0 + (budget - e0) * (m1 - m0) / (e1 - e0))


def potential_power(gains: np.ndarray, levels: np.ndarray, p_peak: float) -> np.ndarray:
    """The power a GT would get at its current water level if scheduled on a link of this gain.

    ``gains`` (..., K, N) SINR per watt of hypothetical links, ``levels`` (K,).  Used to score
    the scheduling step without the zero-power lock-in of MODEL.md.
    """
    gains = np.asarray(gains, dtype=float)
    with np.errstate(divide="ignore"):
        inv = np.where(gains > 0, 1.0 / np.where(gains > 0, gains, 1.0), np.inf)
    lv = np.asarray(levels, dtype=float)[:, None]
    with np.errstate(invalid="ignore"):  # inf - inf where the level is infinite; replaced by p_peak below
        below_level = np.clip(lv - inv, 0.0, p_peak)
    return np.where(np.isinf(lv), np.where(gains > 0, p_peak, 0.0), below_level)
