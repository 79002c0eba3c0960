"""Scheduling step of Algorithm 1 and the joint (schedule, power) update for a fixed trajectory.

For fixed rates each slot is a bipartite assignment between UAVs and GTs (C4:
a GT talks to at most one UAV, a UAV hears at most one GT), whose LP has
integral optima, so an exact per-slot assignment (Hungarian method) is optimal
and binary.  Pairs with zero rate are dropped (the UAV listens to nobody).

Lock-in (MODEL.md): scored with the current powers, a (GT, slot) that got zero
power is never scheduled again.  :func:`schedule_and_power` scores with several
*potential* powers (``p_peak``; each GT's current water level; the current
powers, i.e. the paper's step), water-fills each candidate schedule, keeps the
best on the true objective, and repeats until no candidate improves — so the
result is never worse than the paper's B-step followed by its P-step.
"""

from __future__ import annotations

import functools
import itertools
from dataclasses import dataclass

import numpy as np

from mavplan.model import NO_GT, slot_rates, throughput
from mavplan.optimize.power import capped_water_filling, potential_power

# Up to this many (slot, partial assignment, UAV) entries the per-slot assignment is an exhaustive
# vectorized search over the partial assignments (2 UAVs and 4 terminals: 21 of them), else SciPy's
# Hungarian method slot by slot.  Both are exact; the search is about 20x faster on missions/paper.yaml.
_EXHAUSTIVE_MAX_ENTRIES = 2_000_000


def assign_slots(rates: np.ndarray) -> np.ndarray:
    """Per-slot maximum-rate assignment. ``rates`` (N, U, K) bit/s/Hz -> schedule (N, U) GT index or -1."""
    rates = np.asarray(rates, dtype=float)
    n_slots, n_uavs, n_gts = rates.shape
    combos = _partial_assignments(n_uavs, n_gts) if n_uavs * (n_gts + 1) ** n_uavs * n_slots <= _EXHAUSTIVE_MAX_ENTRIES else None
    if combos is not None:
        padded = np.concatenate((rates, np.zeros((n_slots, n_uavs, 1))), axis=2)  # GT index -1 -> the zero column
        best = padded[:, np.arange(n_uavs), combos].sum(axis=2).argmax(axis=1)  # (N,)
        schedule = combos[best].copy()
        schedule[np.take_along_axis(rates, np.maximum(schedule, 0)[..., None], axis=2)[..., 0] <= 0] = NO_GT
        return schedule
    # the larger fleets only: SciPy's optimize takes 0.3 s to import
    from scipy.optimize import linear_sum_assignment

    schedule = np.full((n_slots, n_uavs), NO_GT, dtype=int)
    for n in range(n_slots):
        r = rates[n]
        if not np.any(r > 0):
            continue
        rows, cols = linear_sum_assignment(r, maximize=True)
        keep = r[rows, cols] > 0
        schedule[n, rows[keep]] = cols[keep]
    return schedule


@functools.lru_cache(maxsize=16)
def _partial_assignments(n_uavs: int, n_gts: int) -> np.ndarray:
    """Every way for ``n_uavs`` UAVs to hear at most one GT each, no GT twice (C4): ``(M, U)``, -1 for none."""
    rows = [c for c in itertools.product(range(-1, n_gts), repeat=n_uavs) if len({k for k in c if k >= 0}) == sum(k >= 0 for k in c)]
    combos = np.array(rows, dtype=int)
    combos.setflags(write=False)  # shared by every call through the cache
    return combos


def scheduled_gains(quality: np.ndarray, schedule: np.ndarray) -> np.ndarray:
    """SINR per watt of each GT's scheduled link ``(K, N)`` (0 where the GT is not scheduled).

    ``quality`` is ``(N, U, K)`` from :func:`mavplan.model.link_quality`.
    """
    n_slots, n_uavs, n_gts = quality.shape
    gains = np.zeros((n_gts, n_slots))
    n_idx, u_idx = np.nonzero(schedule >= 0)
    k_idx = schedule[n_idx, u_idx]
    gains[k_idx, n_idx] = quality[n_idx, u_idx, k_idx]
    return gains


@dataclass
class ScheduleAndPower:
    """Result of the joint (B, P) update: schedule (N, U), power (K, N) W, throughput bit/Hz."""

    schedule: np.ndarray
    power_w: np.ndarray
    throughput: float
    rounds: int


def schedule_and_power(
    quality: np.ndarray,
    schedule: np.ndarray,
    power_w: np.ndarray,
    p_peak: float,
    p_mean: float,
    slot_s: float,
    max_rounds: int = 20,
) -> ScheduleAndPower:
    """Best (B, P) found for fixed trajectories, never worse than the current (B, P) on the true objective."""
    best_b = np.asarray(schedule, dtype=int)
    best_p = np.asarray(power_w, dtype=float)
    best_r = throughput(slot_rates(quality, best_b, best_p), slot_s)
    # the current schedule with its own optimal powers is a candidate too
    p_wf, levels = capped_water_filling(scheduled_gains(quality, best_b), p_peak, p_mean)
    r_wf = throughput(slot_rates(quality, best_b, p_wf), slot_s)
    if r_wf > best_r:
        best_p, best_r = p_wf, r_wf
    quality_kn = np.transpose(quality, (1, 2, 0))  # (U, K, N)
    rounds = 0
    while rounds < max_rounds:
        rounds += 1
        _, levels = capped_water_filling(scheduled_gains(quality, best_b), p_peak, p_mean)
        scorings = (
            np.full_like(best_p, p_peak)[None].repeat(quality.shape[1], axis=0),  # (U, K, N)
            potential_power(quality_kn, levels, p_peak),
            np.broadcast_to(best_p, quality_kn.shape),
        )
        improved = False
        for score_power in scorings:
            rates = np.log2(1.0 + np.transpose(score_power * quality_kn, (2, 0, 1)))  # (N, U, K)
            cand_b = assign_slots(rates)
            cand_p, _ = capped_water_filling(scheduled_gains(quality, cand_b), p_peak, p_mean)
            cand_r = throughput(slot_rates(quality, cand_b, cand_p), slot_s)
            if cand_r > best_r * (1.0 + 1e-12) + 1e-15:
                best_b, best_p, best_r, improved = cand_b, cand_p, cand_r, True
        if not improved:
            break
    return ScheduleAndPower(best_b, best_p, best_r, rounds)
