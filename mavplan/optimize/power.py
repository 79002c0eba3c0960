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

_BISECTION_STEPS = 200  # halves the bracket to machine precision for any realistic level


def capped_water_filling(gains: np.ndarray, p_peak: float, p_mean: float) -> tuple[np.ndarray, np.ndarray]:
    """Optimal powers ``(K, N)`` W and water levels ``(K,)`` W (``inf`` where the budget does not bind).

    ``gains`` is ``(K, N)``: SINR per watt of GT ``k``'s scheduled link in slot ``n``, 0 if unscheduled.
    The result never exceeds the budget ``N p_mean`` per GT (the level is bracketed from below).
    """
    gains = np.asarray(gains, dtype=float)
    n_gts, n_slots = gains.shape
    budget = n_slots * p_mean
    active = gains > 0
    with np.errstate(divide="ignore"):
        floor = np.where(active, 1.0 / np.where(active, gains, 1.0), np.inf)  # 1/a, inf where unscheduled
    power = np.zeros_like(gains)
    levels = np.full(n_gts, np.inf)
    fits = active.sum(axis=1) * p_peak <= budget
    power[fits] = np.where(active[fits], p_peak, 0.0)
    bind = np.nonzero(~fits)[0]
    if bind.size:
        fl = floor[bind]
        finite = np.where(np.isfinite(fl), fl, 0.0)
        lo = np.zeros(bind.size)
        hi = finite.max(axis=1) + p_peak  # every active slot at p_peak: energy > budget
        for _ in range(_BISECTION_STEPS):
            mid = 0.5 * (lo + hi)
            energy = np.clip(mid[:, None] - fl, 0.0, p_peak).sum(axis=1)
            over = energy > budget
            hi = np.where(over, mid, hi)
            lo = np.where(over, lo, mid)
            if np.all(hi - lo <= 1e-15 * np.maximum(hi, 1e-300)):
                break
        power[bind] = np.clip(lo[:, None] - fl, 0.0, p_peak)
        levels[bind] = lo
    return power, levels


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
