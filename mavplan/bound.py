"""A valid upper bound on the worst-case throughput of any feasible plan (docs/model.md, "The upper bound").

The bound solves a relaxation of MODEL.md's problem exactly enough to stay
above its optimum, so ``1 - plan / bound`` is a proven gap:

1. **Reachable sets.**  Waypoint ``q_u[n]`` lies within ``v_max n dt`` of the
   start and ``v_max (N - n) dt`` of the end (C1, C2 and the triangle
   inequality) and in the altitude band (C3).  Everything else (C6 turning,
   C7 climbing, C8 separation, C9 minimum speed, C10 keep-out) is dropped, and
   so is the coupling between slots: each UAV may sit anywhere in its set in
   each slot.
2. **Best link quality.**  With the jammers at their worst points, the link
   quality ``a(q) = h_k(q) / (sigma2 + I(q))`` of GT ``k`` is bounded over the
   set by branch and bound on boxes: on a box, the gain is at most
   ``beta0 / dmin_k^2`` (the box's nearest point to the GT) and the
   interference at least ``sum_j PJ_j beta0 / (dmax_j - Q_j)^2`` (its farthest
   point from the estimate), so their ratio bounds ``a`` on the box.  Boxes
   that miss a ball are dropped; boxes whose bound is within ``tolerance`` of
   the best value found at a point of the set are closed.  Stopping early
   keeps the bound valid (the open boxes' bounds count), only looser.
3. **Schedule and power.**  With those qualities ``A[n, u, k]`` and peak power,
   the energy budget (C5) is priced by Lagrangian duality: for prices
   ``lambda_k >= 0`` (bit/Hz per joule-per-slot),
   ``g(lambda) = sum_k lambda_k N p_mean + sum_n max_assignment_n w(lambda)``
   with ``w[n, u, k] = max_{0 <= P <= p_peak} dt log2(1 + P A) - lambda_k P``.
   Weak duality makes every ``g(lambda)`` an upper bound; the per-slot
   assignment (C4) is exact (bipartite, integral).  The prices are chosen by
   coordinate descent on the convex ``g``; any stopping point is valid.

Everything is numpy; nothing here imports a solver.
"""

from __future__ import annotations

import itertools
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from mavplan.scenario import Scenario

BOUND_METHODS = ("auto", "reachable", "path", "heading", "none")
#: "auto" computes the reachable bound up to this many (UAV, slot, GT) links, the size at which it costs
#: well under a tenth of the plan (missions/plane_sitl.yaml: 960 links); beyond, it is skipped unless asked for.
AUTO_MAX_LINKS = 2000
AUTO_TOLERANCE = 0.05  # the link-quality tolerance of "auto" (the explicit methods use 0.02)
LN2 = float(np.log(2.0))
_DEFAULT_TOLERANCE = 0.02  # relative, on the link quality: the bound over-states a by at most this (when it converges)
_MAX_BOXES = 400_000  # open boxes at once in the branch and bound; beyond, it stops (still valid)
_MAX_ROUNDS = 60
_CHUNK = 1000  # sets searched at once
_MAX_SEARCHED = 5_000  # beyond this many sets without the GT's best point, they get the GT's overall bound


@dataclass
class ThroughputBound:
    """An upper bound (bit/Hz) on the worst-case throughput of every feasible plan of a scenario.

    ``prices`` are the energy prices ``lambda_k`` (bit/Hz per W, one per GT) at which the dual
    bound was evaluated; ``quality_gap`` the largest relative distance left between the link
    quality's upper bound and the best value found at a point (0.02 = within 2 %).
    """

    method: str
    bits_per_hz: float
    seconds: float
    prices: list[float] = field(default_factory=list)
    quality_gap: float = 0.0
    restricted_to: str | None = None  # a restriction (the search's association), None for the whole problem

    def gap(self, plan_bits_per_hz: float) -> float:
        """``1 - plan / bound``: how far below the bound a plan is (0 = proven optimal)."""
        return 1.0 - plan_bits_per_hz / self.bits_per_hz if self.bits_per_hz > 0 else 0.0

    def to_json(self, plan_bits_per_hz: float | None = None) -> dict:
        out: dict = {"method": self.method, "bits_per_hz": self.bits_per_hz, "seconds": self.seconds,
                     "prices": list(self.prices), "quality_gap": self.quality_gap}
        if plan_bits_per_hz is not None:
            out["gap"] = self.gap(plan_bits_per_hz)
        return out


# --------------------------------------------------------------------------- 1. reachable sets


@dataclass(frozen=True)
class ReachableSets:
    """Per UAV and slot ``n = 1..N``: two balls (centres (U, N, 3) m, radii (U, N) m) and the band [h_min, h_max]."""

    start: np.ndarray
    start_radius: np.ndarray
    end: np.ndarray
    end_radius: np.ndarray
    h_min: float
    h_max: float
    straight: np.ndarray  # (U, N, 3) m: the straight line at constant speed, a point of each set

    def boxes(self) -> tuple[np.ndarray, np.ndarray]:
        """The bounding box of each set, ``lo, hi`` (U, N, 3) m."""
        lo = np.maximum(self.start - self.start_radius[..., None], self.end - self.end_radius[..., None])
        hi = np.minimum(self.start + self.start_radius[..., None], self.end + self.end_radius[..., None])
        lo[..., 2] = np.maximum(lo[..., 2], self.h_min)
        hi[..., 2] = np.minimum(hi[..., 2], self.h_max)
        return lo, np.maximum(hi, lo)


def reachable_sets(s: Scenario) -> ReachableSets:
    """Where each UAV can be in each slot (C1, C2, C3 only): step 1 of the bound."""
    n_slots = s.n_slots
    n = np.arange(1, n_slots + 1, dtype=float)
    reach = s.limits.v_max * s.slot_s
    u = s.n_uavs
    start = np.broadcast_to(s.starts[:, None, :], (u, n_slots, 3)).copy()
    end = np.broadcast_to(s.ends[:, None, :], (u, n_slots, 3)).copy()
    r_start = np.broadcast_to(reach * n, (u, n_slots)).copy()
    r_end = np.broadcast_to(reach * (n_slots - n), (u, n_slots)).copy()
    frac = (n / n_slots)[None, :, None]
    straight = start + frac * (end - start)
    return ReachableSets(start, r_start * (1 + 1e-12) + 1e-9, end, r_end * (1 + 1e-12) + 1e-9,
                         s.limits.h_min, s.limits.h_max, straight)


# --------------------------------------------------------------------------- 2. the best link quality over a set


def _quality_at(points: np.ndarray, gt: np.ndarray, s: Scenario) -> np.ndarray:
    """True worst-case link quality ``a`` (1/W) at ``points`` (M, 3) for GT positions ``gt`` (M, 3)."""
    from mavplan.model import worst_case_interference

    gain = s.radio.beta0 / np.sum((points - gt) ** 2, axis=-1)
    interference = worst_case_interference(points, s.jammer_positions, s.jammer_radii, s.jammer_powers, s.radio.beta0)
    return gain / (s.radio.noise_w + interference)


def _quality_upper(lo: np.ndarray, hi: np.ndarray, gt: np.ndarray, s: Scenario,
                   balls: Sequence[tuple[np.ndarray, np.ndarray]] = ()) -> np.ndarray:
    """An upper bound of ``a`` over each box ``[lo, hi]`` (M, 3) intersected with every ball (centres (M, 3), radii (M,)).

    The gain is at most ``beta0 / d^2`` with ``d`` the larger of the box's and each ball's distance
    to the GT; the worst-case interference at least that of each jammer at the smaller of the
    box's and each ball's farthest distance from its estimate, less ``Q_j``.
    """
    nearest = np.sqrt(np.sum((np.clip(gt, lo, hi) - gt) ** 2, axis=-1))
    for c, r in balls:
        nearest = np.maximum(nearest, np.linalg.norm(c - gt, axis=-1) - r)
    gain = s.radio.beta0 / nearest**2
    interference = np.zeros(lo.shape[0])
    for c_j, radius, power in zip(s.jammer_positions, s.jammer_radii, s.jammer_powers, strict=True):
        far = np.sqrt(np.sum(np.maximum(np.abs(lo - c_j), np.abs(hi - c_j)) ** 2, axis=-1))
        for c, r in balls:
            far = np.minimum(far, np.linalg.norm(c - c_j, axis=-1) + r)
        rho = np.maximum(far - radius, 0.0)  # the box lies above every estimate (physics check: z(c_j) <= h_min)
        with np.errstate(divide="ignore"):
            interference += power * s.radio.beta0 / rho**2
    return gain / (s.radio.noise_w + interference)


def _box_distance(lo: np.ndarray, hi: np.ndarray, c: np.ndarray) -> np.ndarray:
    """Distance (m) from each point ``c`` to its box ``[lo, hi]`` (0 inside)."""
    return np.linalg.norm(c - np.clip(c, lo, hi), axis=-1)


def _branch_and_bound(lo: np.ndarray, hi: np.ndarray, gts: np.ndarray, balls: list[tuple[np.ndarray, np.ndarray]],
                      best: np.ndarray, best_at: np.ndarray, s: Scenario, tolerance: float
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Upper bounds of ``a`` over ``box_i ∩ balls_i`` for M problems at once; also the best values and points found.

    ``lo, hi`` (M, 3) the boxes, ``gts`` (M, 3), ``balls`` a list of (centres (M, 3), radii (M,)) every
    point must be in; ``best`` (M,) values found at the points ``best_at`` (M, 3) of the sets (a start).
    """
    m = lo.shape[0]
    best, best_at = best.copy(), best_at.copy()
    idx = np.arange(m)
    closed_at = np.zeros(m)  # the largest bound of a closed box per problem
    for _ in range(_MAX_ROUNDS):
        ub = _quality_upper(lo, hi, gts[idx], s, [(c[idx], r[idx]) for c, r in balls])
        centre = 0.5 * (lo + hi)
        feasible = np.ones(idx.size, dtype=bool)
        meets = np.ones(idx.size, dtype=bool)
        for c, r in balls:
            feasible &= np.linalg.norm(centre - c[idx], axis=-1) <= r[idx]
            meets &= _box_distance(lo, hi, c[idx]) <= r[idx]
        if np.any(feasible):
            val = _quality_at(centre[feasible], gts[idx[feasible]], s)
            order = np.argsort(val)  # so that the largest value per problem is written last
            f_idx, f_val, f_pt = idx[feasible][order], val[order], centre[feasible][order]
            better = f_val > best[f_idx]
            best_at[f_idx[better]] = f_pt[better]
            np.maximum.at(best, f_idx, f_val)
        done = ub <= best[idx] * (1.0 + tolerance)
        keep = meets & ~done
        np.maximum.at(closed_at, idx[meets & done], ub[meets & done])
        lo, hi, idx = lo[keep], hi[keep], idx[keep]
        if idx.size == 0 or 2 * idx.size > _MAX_BOXES:
            break
        rows = np.arange(idx.size)
        axis = np.argmax(hi - lo, axis=1)
        mid = 0.5 * (lo[rows, axis] + hi[rows, axis])
        lo_b, hi_a = lo.copy(), hi.copy()
        hi_a[rows, axis] = mid
        lo_b[rows, axis] = mid
        lo, hi, idx = np.concatenate((lo, lo_b)), np.concatenate((hi_a, hi)), np.concatenate((idx, idx))
    upper = np.maximum(best * (1.0 + tolerance), closed_at)  # a closed box's bound is below this already
    if idx.size:  # stopped with open boxes: their bounds count
        np.maximum.at(upper, idx, _quality_upper(lo, hi, gts[idx], s, [(c[idx], r[idx]) for c, r in balls]))
    return upper, best, best_at


def _seed_points(inside: np.ndarray, target: np.ndarray, gts: np.ndarray, ball1: tuple[np.ndarray, np.ndarray],
                 ball2: tuple[np.ndarray, np.ndarray], s: Scenario, steps: int = 16) -> tuple[np.ndarray, np.ndarray]:
    """Good points of each set to start the branch and bound from: along the segment from a point of the set
    (``inside``) towards the GT's best point (``target``), the best value found at a point of the set."""
    best_at, best = inside.copy(), _quality_at(inside, gts, s)
    for frac in np.linspace(1.0 / steps, 1.0, steps):
        pts = inside + frac * (target - inside)
        ok = (np.linalg.norm(pts - ball1[0], axis=-1) <= ball1[1]) & (np.linalg.norm(pts - ball2[0], axis=-1) <= ball2[1])
        val = np.where(ok, _quality_at(pts, gts, s), -np.inf)
        better = val > best
        best_at[better], best[better] = pts[better], val[better]
    return best_at, best


def best_quality(s: Scenario, sets: ReachableSets | None = None, tolerance: float = _DEFAULT_TOLERANCE,
                 allowed: np.ndarray | None = None) -> tuple[np.ndarray, float]:
    """Upper bound ``A[n, u, k]`` (1/W) of the link quality over each reachable set, and the gap left.

    ``allowed`` (U, K) bool: only these links are bounded (the others get 0, for restricted bounds).
    Branch and bound (:func:`_branch_and_bound`): a box is split in two across its longest edge until
    its upper bound is within ``tolerance`` (relative) of the best value found at a point of the set.
    First, per GT, over the box holding every set: a set that holds that problem's best point gets
    its bound (it is within ``tolerance`` of the set's own maximum); the other sets are searched
    one by one (up to ``_MAX_SEARCHED`` of them; beyond, each keeps the GT's bound over the box of all
    sets, valid and looser in the first and last slots only).  The returned gap is the largest
    relative excess left (of the searched sets).
    """
    sets = sets or reachable_sets(s)
    n_uavs, n_slots, n_gts = s.n_uavs, s.n_slots, s.n_gts
    allowed = np.ones((n_uavs, n_gts), dtype=bool) if allowed is None else np.asarray(allowed, dtype=bool)
    box_lo, box_hi = sets.boxes()
    result = np.zeros((n_slots, n_uavs, n_gts))
    own = np.array([(u, n, k) for u in range(n_uavs) for n in range(n_slots) for k in range(n_gts) if allowed[u, k]],
                   dtype=int).reshape(-1, 3)
    if own.size == 0:
        return result, 0.0
    # per GT, over the box that holds every set (no ball: an upper bound for each set)
    g_lo = np.broadcast_to(box_lo.reshape(-1, 3).min(axis=0), (n_gts, 3)).copy()
    g_hi = np.broadcast_to(box_hi.reshape(-1, 3).max(axis=0), (n_gts, 3)).copy()
    over = s.gt_positions.copy()
    over[:, 2] = s.limits.h_min
    over = np.clip(over, g_lo, g_hi)
    g_up, g_best, g_at = _branch_and_bound(g_lo, g_hi, s.gt_positions, [], _quality_at(over, s.gt_positions, s), over,
                                           s, tolerance)
    uu, nn, kk = own.T
    c1, r1 = sets.start[uu, nn], sets.start_radius[uu, nn]
    c2, r2 = sets.end[uu, nn], sets.end_radius[uu, nn]
    holds = (np.linalg.norm(g_at[kk] - c1, axis=-1) <= r1) & (np.linalg.norm(g_at[kk] - c2, axis=-1) <= r2)
    upper = np.where(holds, g_up[kk], 0.0)
    best = np.where(holds, g_best[kk], 0.0)
    rest_all = np.nonzero(~holds)[0]
    if rest_all.size > _MAX_SEARCHED:  # many sets (long missions): each keeps the GT's bound over the whole box
        upper[rest_all] = g_up[kk[rest_all]]
        best[rest_all] = g_up[kk[rest_all]] / (1.0 + tolerance)
        rest_all = rest_all[:0]
    for first in range(0, rest_all.size, _CHUNK):  # chunks keep the open boxes under _MAX_BOXES
        rest = rest_all[first:first + _CHUNK]
        gts = s.gt_positions[kk[rest]]
        seed, seed_value = _seed_points(sets.straight[uu[rest], nn[rest]], g_at[kk[rest]], gts,
                                        (c1[rest], r1[rest]), (c2[rest], r2[rest]), s)
        up, found, _ = _branch_and_bound(box_lo[uu[rest], nn[rest]], box_hi[uu[rest], nn[rest]], gts,
                                         [(c1[rest], r1[rest]), (c2[rest], r2[rest])],
                                         seed_value, seed, s, tolerance)
        upper[rest] = np.minimum(up, g_up[kk[rest]])
        best[rest] = found
    result[nn, uu, kk] = upper
    return result, float(np.max(upper / best - 1.0))


# --------------------------------------------------------------------------- 3. schedule and power: the dual bound


def _assignments(n_uavs: int, n_gts: int) -> np.ndarray:
    """Every way for the UAVs to hear at most one GT each, no GT twice (C4): (M, U), -1 for none."""
    rows = [c for c in itertools.product(range(-1, n_gts), repeat=n_uavs)
            if len({k for k in c if k >= 0}) == sum(k >= 0 for k in c)]
    return np.array(rows, dtype=int)


def _best_assignment_values(weights: np.ndarray, exact: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Per slot, an upper bound of the largest total weight of a C4 assignment, and the UAVs' picks (N, U) (-1: none).

    Small fleets: the exact maximum (every partial assignment).  Larger ones: ``exact`` solves each
    slot's assignment (Hungarian method); otherwise the smaller of "each UAV its best GT" and "each
    GT its best UAV", both above the maximum (a relaxation of one side of C4), with the UAVs' picks.
    """
    n_slots, n_uavs, n_gts = weights.shape
    w = np.maximum(weights, 0.0)
    if n_uavs * (n_gts + 1) ** n_uavs <= 50_000:
        combos = _assignments(n_uavs, n_gts)
        padded = np.concatenate((w, np.zeros((n_slots, n_uavs, 1))), axis=2)
        totals = padded[:, np.arange(n_uavs), combos].sum(axis=2)  # (N, M)
        pick = totals.argmax(axis=1)
        return totals[np.arange(n_slots), pick], combos[pick]
    picks = np.where(w.max(axis=2) > 0, w.argmax(axis=2), -1)
    relaxed = np.minimum(w.max(axis=2).sum(axis=1), w.max(axis=1).sum(axis=1))
    if not exact:
        return relaxed, picks
    from scipy.optimize import linear_sum_assignment

    values = np.zeros(n_slots)
    chosen = np.full((n_slots, n_uavs), -1, dtype=int)
    for n in range(n_slots):
        rows, cols = linear_sum_assignment(w[n], maximize=True)
        values[n] = w[n][rows, cols].sum()
        chosen[n, rows] = np.where(w[n][rows, cols] > 0, cols, -1)
    return values, chosen


def dual_value(quality: np.ndarray, prices: np.ndarray, s: Scenario, exact: bool = True) -> tuple[float, np.ndarray]:
    """``g(lambda)`` (bit/Hz), an upper bound for any prices >= 0, and each GT's energy used at the maximizer (W-slots)."""
    dt, p_peak = s.slot_s, s.radio.p_peak_w
    lam = np.asarray(prices, dtype=float)[None, None, :]
    with np.errstate(divide="ignore", invalid="ignore"):
        p_star = np.where(lam > 0, dt / (np.where(lam > 0, lam, 1.0) * LN2) - 1.0 / np.where(quality > 0, quality, np.inf), p_peak)
    p_star = np.clip(np.nan_to_num(p_star, nan=0.0), 0.0, p_peak)
    w = dt * np.log2(1.0 + p_star * quality) - lam * p_star
    values, chosen = _best_assignment_values(w, exact)
    energy = np.zeros(s.n_gts)
    n_idx, u_idx = np.nonzero(chosen >= 0)
    np.add.at(energy, chosen[n_idx, u_idx], p_star[n_idx, u_idx, chosen[n_idx, u_idx]])
    g = float(np.sum(values) + np.sum(prices) * s.n_slots * s.radio.p_mean_w)
    return g, energy


def dual_bound(quality: np.ndarray, s: Scenario, sweeps: int = 4, steps: int = 30) -> tuple[float, np.ndarray]:
    """The smallest ``g(lambda)`` found by coordinate descent (bisection on each GT's energy excess); any value is valid."""
    n_gts = s.n_gts
    prices = np.zeros(n_gts)
    best, energy = dual_value(quality, prices, s, exact=False)
    best_prices = prices.copy()
    budget = s.n_slots * s.radio.p_mean_w
    top = s.slot_s * np.max(quality, axis=(0, 1)) / LN2 + 1e-300  # at this price a GT's best power is 0
    for _ in range(sweeps):
        moved = False
        for k in range(n_gts):
            if energy[k] <= budget * (1 + 1e-9) and prices[k] == 0.0:
                continue  # the budget does not bind at price 0: 0 is optimal in this coordinate
            lo_p, hi_p = 0.0, float(top[k])
            for _ in range(steps):  # energy(lambda_k) is non-increasing: find where it crosses the budget
                mid = 0.5 * (lo_p + hi_p)
                trial = prices.copy()
                trial[k] = mid
                g, e = dual_value(quality, trial, s, exact=False)
                if g < best:
                    best, best_prices, moved = g, trial.copy(), True
                if e[k] > budget:
                    lo_p = mid
                else:
                    hi_p = mid
            prices = best_prices.copy()
            _, energy = dual_value(quality, prices, s, exact=False)
        if not moved:
            break
    return min(best, dual_value(quality, best_prices, s)[0]), best_prices


# --------------------------------------------------------------------------- 4. the path bound: slots coupled by the speed limit


def _octagon(reach_cells: float) -> tuple[int, int]:
    """Half-widths ``(a, b)`` of a square and a diamond whose Minkowski sum holds every cell offset a step can make.

    A step of at most ``reach_cells`` cell widths between two points moves between cells ``(i, j)``
    apart with ``|i|, |j| <= 1 + reach`` and ``|i| + |j| <= 2 + sqrt(2) reach``; the sum of the square
    ``|i|, |j| <= a`` and the diamond ``|i| + |j| <= b`` is the octagon ``|i|, |j| <= a + b``,
    ``|i| + |j| <= 2a + b``.
    """
    side = int(np.ceil(1 + reach_cells - 1e-9))
    diag = int(np.ceil(2 + np.sqrt(2) * reach_cells - 1e-9))
    a = max(0, min(side, diag - side))
    return a, max(side - a, diag - 2 * a, 0)


def _dilate(values: np.ndarray, a: int, b: int) -> np.ndarray:
    """Max over the octagon of :func:`_octagon` around each cell (``-inf`` outside the grid)."""
    from scipy.ndimage import maximum_filter, maximum_filter1d

    out = values
    if a > 0:
        out = maximum_filter(out, size=2 * a + 1, mode="constant", cval=-np.inf)
    for _ in range(b):
        out = np.maximum(maximum_filter1d(out, 3, axis=0, mode="constant", cval=-np.inf),
                         maximum_filter1d(out, 3, axis=1, mode="constant", cval=-np.inf))
    return out


def _cell_quality(s: Scenario, x: np.ndarray, y: np.ndarray, cell: float, layers: int) -> np.ndarray:
    """Upper bound of ``a`` over each column (cell x [h_min, h_max]), ``(K, len(x), len(y))`` 1/W: max over z-layers."""
    zs = np.linspace(s.limits.h_min, s.limits.h_max, layers + 1)
    gx, gy = np.meshgrid(x, y, indexing="ij")
    lo2 = np.stack((gx - cell / 2, gy - cell / 2), axis=-1).reshape(-1, 2)
    hi2 = lo2 + cell
    out = np.zeros((s.n_gts, lo2.shape[0]))
    for z0, z1 in zip(zs[:-1], zs[1:], strict=True):
        lo = np.column_stack((lo2, np.full(lo2.shape[0], z0)))
        hi = np.column_stack((hi2, np.full(lo2.shape[0], z1)))
        for k in range(s.n_gts):
            out[k] = np.maximum(out[k], _quality_upper(lo, hi, np.broadcast_to(s.gt_positions[k], lo.shape), s))
    return out.reshape(s.n_gts, len(x), len(y))


def _slot_value(quality: np.ndarray, prices: np.ndarray, s: Scenario) -> np.ndarray:
    """``max(0, max_k max_P dt log2(1 + P A_k) - lambda_k P)`` for quality ``(K, ...)``: the best a UAV earns in a slot there."""
    dt, p_peak = s.slot_s, s.radio.p_peak_w
    lam = np.asarray(prices, dtype=float).reshape((-1,) + (1,) * (quality.ndim - 1))
    with np.errstate(divide="ignore", invalid="ignore"):
        p = np.where(lam > 0, dt / (np.where(lam > 0, lam, 1.0) * LN2) - 1.0 / np.where(quality > 0, quality, np.inf), p_peak)
    p = np.clip(np.nan_to_num(p, nan=0.0), 0.0, p_peak)
    return np.maximum(np.max(dt * np.log2(1.0 + p * quality) - lam * p, axis=0), 0.0)


def _cell_of(p: np.ndarray, x: np.ndarray, y: np.ndarray, cell: float) -> tuple[int, int]:
    """The grid cell (centres ``x``, ``y``, width ``cell`` m) holding point ``p``."""
    return (int(np.clip(np.floor((p[0] - (x[0] - cell / 2)) / cell), 0, len(x) - 1)),
            int(np.clip(np.floor((p[1] - (y[0] - cell / 2)) / cell), 0, len(y) - 1)))


def _uav_grid(lo: np.ndarray, hi: np.ndarray, step: float, max_cells: int, cell: float | None = None
              ) -> tuple[np.ndarray, np.ndarray, float]:
    """Cell centres ``x``, ``y`` and width (m) of a grid over a UAV's reachable boxes ``lo, hi`` (N, 3) plus one step.

    Every waypoint ``1..N-1`` lies in its slot's box, so in a cell of the grid.  ``cell`` None: the
    larger of ``step / 4`` and the width that gives about ``max_cells`` cells.
    """
    x0, y0 = lo[:, :2].min(axis=0) - step
    x1, y1 = hi[:, :2].max(axis=0) + step
    if cell is None:
        cell = max(step / 4.0, float(np.sqrt((x1 - x0) * (y1 - y0) / max_cells)))
    return np.arange(x0, x1 + cell, cell), np.arange(y0, y1 + cell, cell), float(cell)


def path_bound(s: Scenario, prices: np.ndarray, max_cells: int = 250_000, layers: int = 6) -> float:
    """The Lagrangian bound with each UAV's slots coupled by the speed limit (dynamic programming on a grid).

    Relaxation: a UAV's waypoint ``n`` lies in a horizontal grid cell (any altitude in the band);
    consecutive cells are at most one step ``v_max dt`` apart at their nearest points (the octagon
    of :func:`_octagon` holds every such offset); C4 is kept per UAV (one GT per slot) but a GT may
    be counted by several UAVs in a slot; C6-C10 dropped; the energy budget priced by ``prices``.
    Each UAV's best path is then a longest path over slots, solved exactly; the sum over UAVs plus
    ``sum_k lambda_k N p_mean`` bounds every plan.
    """
    sets = reachable_sets(s)
    lo, hi = sets.boxes()
    step = s.limits.v_max * s.slot_s
    total = float(np.sum(prices) * s.n_slots * s.radio.p_mean_w)
    for u in range(s.n_uavs):
        x, y, cell = _uav_grid(lo[u], hi[u], step, max_cells)
        earn = _slot_value(_cell_quality(s, x, y, cell, layers), prices, s)  # (X, Y) bit/Hz per slot
        a, b = _octagon(step / cell)

        value = np.full(earn.shape, -np.inf)
        value[_cell_of(s.starts[u], x, y, cell)] = 0.0
        for _ in range(1, s.n_slots):  # waypoints 1 .. N-1: free
            value = _dilate(value, a, b) + earn
        end_cell = np.full(earn.shape, -np.inf)
        end_cell[_cell_of(s.ends[u], x, y, cell)] = 0.0
        reach_end = _dilate(end_cell, a, b) > -np.inf  # cells one step from the end's cell
        last = float(np.max(np.where(reach_end, value, -np.inf)))
        end_quality = _quality_at(np.broadcast_to(s.ends[u], (s.n_gts, 3)), s.gt_positions, s)
        total += last + float(_slot_value(end_quality[:, None], prices, s)[0])  # slot N is served from the end point
    return total


# --------------------------------------------------------------------------- 5. the heading bound: turning and minimum speed kept


def _min_horizontal_step(s: Scenario, length_tol: float, angle_tol: float) -> float:
    """A proven lower bound (m) on every step's horizontal length ``||h_u[n]||`` (0 when none can be proven).

    C9 gives ``||d|| >= v_min dt`` (the checker accepts ``length_tol`` less), C7 gives
    ``|d_z| <= tan(phi) ||h||``, so ``||h|| >= ||d|| cos(phi)`` (``phi`` plus ``angle_tol``), and C3 gives
    ``|d_z| <= h_max - h_min``, so ``||h||^2 >= ||d||^2 - (h_max - h_min)^2``; both grow with ``||d||``.
    """
    lim = s.limits
    d_min = max(0.0, lim.v_min * s.slot_s - length_tol)
    phi = min(np.radians(lim.climb_max_deg) + angle_tol, np.pi / 2)
    band = lim.h_max - lim.h_min + 2 * length_tol
    return float(max(d_min * np.cos(phi) if phi < np.pi / 2 else 0.0, np.sqrt(max(0.0, d_min**2 - band**2))))


def _clip(poly: list[tuple[float, float]], nx: float, ny: float, slack: float) -> list[tuple[float, float]]:
    """The part of the convex polygon ``poly`` with ``nx x + ny y >= -slack`` (Sutherland-Hodgman, one edge)."""
    out: list[tuple[float, float]] = []
    for i, p in enumerate(poly):
        q = poly[(i + 1) % len(poly)]
        fp, fq = nx * p[0] + ny * p[1] + slack, nx * q[0] + ny * q[1] + slack
        if fp >= 0:
            out.append(p)
        if (fp >= 0) != (fq >= 0):
            w = fp / (fp - fq)
            out.append((p[0] + w * (q[0] - p[0]), p[1] + w * (q[1] - p[1])))
    return out


def _radial_range(poly: list[tuple[float, float]]) -> tuple[float, float]:
    """The smallest and largest distance from the origin over the convex polygon ``poly`` (counter-clockwise)."""
    r_max = max(float(np.hypot(*p)) for p in poly)
    inside = len(poly) >= 3
    r_min = np.inf
    for i, p in enumerate(poly):
        q = poly[(i + 1) % len(poly)]
        ex, ey = q[0] - p[0], q[1] - p[1]
        if ex * (-p[1]) - ey * (-p[0]) < -1e-12:  # the origin is right of this edge: outside
            inside = False
        e2 = ex * ex + ey * ey
        w = 0.0 if e2 == 0 else min(1.0, max(0.0, -(p[0] * ex + p[1] * ey) / e2))
        r_min = min(r_min, float(np.hypot(p[0] + w * ex, p[1] + w * ey)))
    return (0.0 if inside else r_min), r_max


def _step_offsets(cell: float, bins: int, step_min: float, step_max: float) -> list[np.ndarray]:
    """Per heading bin ``b`` (directions ``[b w, (b+1) w]``, ``w = 2 pi / bins``; ``bins = 1``: any direction),
    every cell offset ``(di, dj)`` (M_b, 2) between two cells holding points ``p``, ``p'`` with
    ``step_min <= ||p' - p|| <= step_max`` and the direction of ``p' - p`` in the bin.

    ``p' - p`` ranges over the square ``cell (di, dj) + [-cell, cell]^2`` exactly (the Minkowski
    difference of the two cells).  The square is clipped to the bin's wedge (two half-planes,
    ``w < pi``); the clipped polygon is convex, hence connected, so the distance from the origin
    takes every value between its smallest and largest there, and the offset is kept iff that
    range meets ``[step_min, step_max]``: exact, with 1e-9 m of slack towards keeping.
    """
    eps = 1e-9
    reach = int(np.ceil(step_max / cell)) + 1
    width = 2 * np.pi / bins
    out: list[list[tuple[int, int]]] = [[] for _ in range(bins)]
    for di in range(-reach, reach + 1):
        for dj in range(-reach, reach + 1):
            x0, x1 = cell * (di - 1) - eps, cell * (di + 1) + eps
            y0, y1 = cell * (dj - 1) - eps, cell * (dj + 1) + eps
            square = [(x0, y0), (x1, y0), (x1, y1), (x0, y1)]
            lo, hi = _radial_range(square)
            if lo > step_max + eps or hi < step_min - eps:
                continue
            if bins == 1:
                out[0].append((di, dj))
                continue
            for b in range(bins):
                a0, a1 = b * width, (b + 1) * width
                # left of the ray at a0 and right of the ray at a1: cross(u0, p) >= 0, cross(p, u1) >= 0
                poly = _clip(_clip(square, -np.sin(a0), np.cos(a0), eps), np.sin(a1), -np.cos(a1), eps)
                if not poly:
                    continue
                lo, hi = _radial_range(poly)
                if lo <= step_max + eps and hi >= step_min - eps:
                    out[b].append((di, dj))
    return [np.array(o, dtype=int).reshape(-1, 2) for o in out]


def _shift_max(values: np.ndarray, offsets: list[np.ndarray]) -> np.ndarray:
    """``out[b, i, j] = max over (di, dj) in offsets[b] of values[b, i - di, j - dj]`` (``-inf`` off the grid)."""
    n_bins, nx, ny = values.shape
    reach = max([int(np.abs(o).max()) for o in offsets if o.size] + [0])
    padded = np.full((n_bins, nx + 2 * reach, ny + 2 * reach), -np.inf)
    padded[:, reach:reach + nx, reach:reach + ny] = values
    out = np.full(values.shape, -np.inf)
    for b, off in enumerate(offsets):
        for di, dj in off:
            np.maximum(out[b], padded[b, reach - di:reach - di + nx, reach - dj:reach - dj + ny], out=out[b])
    return out


Runs = list[tuple[int, list[tuple[int, int, int]]]]  # per bin: (axis, [(first, length, other), ...])


def _offset_runs(offsets: list[np.ndarray]) -> Runs:
    """Each bin's offsets as runs of consecutive ones along one axis (the axis giving fewer runs).

    ``(0, [(a, L, dj)])``: the offsets ``(a .. a + L - 1, dj)``; ``(1, [(a, L, di)])``: ``(di, a .. a + L - 1)``.
    """
    out: Runs = []
    for off in offsets:
        best: tuple[int, list[tuple[int, int, int]]] | None = None
        for axis in (0, 1):
            runs: list[tuple[int, int, int]] = []
            for other in sorted(set(off[:, 1 - axis].tolist())):
                along = sorted(off[off[:, 1 - axis] == other, axis].tolist())
                first = prev = along[0]
                for v in along[1:] + [None]:
                    if v is not None and v == prev + 1:
                        prev = v
                        continue
                    runs.append((first, prev - first + 1, other))
                    if v is not None:
                        first = prev = v
            if best is None or len(runs) < len(best[1]):
                best = (axis, runs)
        out.append(best if best is not None else (0, []))
    return out


def _shift_max_runs(values: np.ndarray, runs: Runs, reach: int) -> np.ndarray:
    """:func:`_shift_max` with the offsets given as runs (:func:`_offset_runs`; ``|offset| <= reach``): one
    running maximum (``maximum_filter1d``, window ``[r - L//2, r - L//2 + L - 1]``) per run length, then one
    shifted maximum per run, instead of one per offset.  The same values exactly (max is exact)."""
    from scipy.ndimage import maximum_filter1d

    n_bins, nx, ny = values.shape
    pad = 3 * reach + 2
    padded = np.full((nx + 2 * pad, ny + 2 * pad), -np.inf)
    out = np.full(values.shape, -np.inf)
    for b, (axis, bin_runs) in enumerate(runs):
        if not bin_runs:
            continue
        padded[pad:pad + nx, pad:pad + ny] = values[b]
        filtered: dict[int, np.ndarray] = {}
        for first, length, other in bin_runs:
            if length not in filtered:
                filtered[length] = (padded if length == 1 else
                                    maximum_filter1d(padded, length, axis=axis, mode="constant", cval=-np.inf))
            f = filtered[length]
            # out[i, j] = max_t values[i - first - t, j - other] (axis 0) = f[pad + i - first - (L - 1) + L // 2, pad + j - other]
            along = pad - first - (length - 1) + length // 2
            across = pad - other
            if axis == 0:
                np.maximum(out[b], f[along:along + nx, across:across + ny], out=out[b])
            else:
                np.maximum(out[b], f[across:across + nx, along:along + ny], out=out[b])
    return out


Window = tuple[int, int, int, int]  # cell index ranges [i0, i1) x [j0, j1) of a grid


def _step_into(came: np.ndarray, at: Window, to: Window, runs: Runs, reach: int, earn: np.ndarray) -> np.ndarray:
    """One step of the heading bound's programme: from values ``came`` (bins, cells of window ``at``; already
    turned) to the values over window ``to`` (their best predecessor plus ``earn``, the whole grid's)."""
    i0, i1, j0, j1 = to
    wide = np.full((came.shape[0], i1 - i0 + 2 * reach, j1 - j0 + 2 * reach), -np.inf)
    a0, a1, b0, b1 = max(at[0], i0 - reach), min(at[1], i1 + reach), max(at[2], j0 - reach), min(at[3], j1 + reach)
    if a0 < a1 and b0 < b1:  # the predecessors that can reach the window: within ``reach`` cells of it
        wide[:, a0 - i0 + reach:a1 - i0 + reach, b0 - j0 + reach:b1 - j0 + reach] = \
            came[:, a0 - at[0]:a1 - at[0], b0 - at[2]:b1 - at[2]]
    out = _shift_max_runs(wide, runs, reach)[:, reach:reach + i1 - i0, reach:reach + j1 - j0]
    return out + earn[i0:i1, j0:j1]


def heading_relaxation(s: Scenario, bins: int) -> tuple[int, int, float, float]:
    """The heading bound's step model: ``(n_bins, reach_bins, step_min, step_max)``.

    Heading bins used (``bins``, or 1 when no turn can be limited), how many bins apart two
    consecutive steps' bins may be, and the proven range (m) of a step's horizontal length, with
    the checker's tolerances granted (C2 ``+ 1e-3`` m, C9 ``- 1e-3`` m, C6/C7 ``+ 1e-4`` rad).
    """
    from mavplan.check import Tolerances

    if bins < 4:
        raise ValueError(f"heading bins {bins}: at least 4 are needed (each bin narrower than 180 deg)")
    tol = Tolerances()
    lim = s.limits
    step_max = lim.v_max * s.slot_s + tol.distance_m
    step_min = _min_horizontal_step(s, tol.distance_m, tol.angle_rad)
    turning = lim.has_turn_limit and step_min > tol.distance_m  # C6 exempts horizontal steps under 1e-3 m
    n_bins = bins if turning else 1
    reach_bins = 1 + int(np.floor((np.radians(lim.turn_max_deg) + tol.angle_rad) / (2 * np.pi / bins) + 1e-9))
    return n_bins, (reach_bins if turning else 0), step_min, step_max


def heading_path_bound(s: Scenario, prices: np.ndarray, cell: float | None = None, bins: int = 72,
                       max_cells: int = 250_000, layers: int = 6) -> float:
    """The Lagrangian bound of :func:`path_bound` with the turning limit (C6) and the minimum speed (C9) kept.

    The dynamic programme's state after step ``n`` is (the cell of ``q_u[n]``, the heading bin of
    ``h_u[n]``), bin ``b`` holding the directions ``[b w, (b+1) w]``, ``w = 360 deg / bins``.  Each
    dilation holds every feasible pair of consecutive steps (docs/model.md, "The heading bound"):

    1. **Step lengths.**  C2: ``||h|| <= ||d|| <= v_max dt``.  C9 with C7 (and C3):
       ``||h|| >= l_min`` (:func:`_min_horizontal_step`).  The step model also grants the checker's
       tolerances on C2, C6, C7 and C9 (1e-3 m, 1e-4 rad); C1, C3 and C5 are taken exactly, as in
       :func:`path_bound`, so the proof is for exactly feasible plans.
    2. **Cells to bin.**  With ``q[n-1]`` in cell ``c`` and ``q[n]`` in cell ``c'``, ``h[n]`` lies in
       the square ``cell (c' - c) + [-cell, cell]^2``; the transition ``c -> c'`` is allowed into bin
       ``b'`` iff that square has a point of length in ``[l_min, v_max dt]`` in the bin's wedge
       (:func:`_step_offsets`, exact on the square).  So every bin the step's true direction can
       fall in is allowed, and the true one is among them.
    3. **Bin to bin.**  C6 says the directions of ``h[n-1]`` and ``h[n]`` differ by at most
       ``alpha_max``.  Two bins ``m`` apart (circularly) hold directions at least ``(m - 1) w`` apart,
       so ``m <= 1 + floor(alpha_max / w)`` is allowed (``alpha_max`` plus the checker's 1e-4 rad).
       C6 exempts a turn whose horizontal step is under 1e-3 m; when ``l_min`` does not exceed
       that, or ``alpha_max = 180`` deg, no turn is limited and a single bin (any direction) is used.
    4. **The ends.**  ``q[0]`` is the start and ``q[N]`` the end (C1); the scenario fixes no heading,
       so the first step may take any bin its offset allows; the last step into the end's cell is a
       transition like any other (its turn is limited too: C6 holds for ``n = 2..N``).
    5. **Earnings.**  As in :func:`path_bound`: waypoint ``n = 1..N-1`` earns the best slot value
       over its cell's column at ``prices``; slot ``N`` is served from the end point itself.

    The relaxation's best value is a longest path, solved exactly; ``sum_k lambda_k N p_mean`` plus
    the sum over UAVs bounds every plan for any prices >= 0 (weak duality).  ``cell`` (m) None:
    :func:`path_bound`'s grid, so the value is at most the path bound's (the offsets are a subset
    of its octagon, but for an offset whose cells are within the 1e-3 m C2 tolerance beyond
    ``v_max dt``); finer cells and more bins tighten it, coarse ones stay valid.  Memory: about
    4 arrays of ``cells x bins`` floats.
    """
    from scipy.ndimage import maximum_filter1d

    n_bins, reach_bins, step_min, step_max = heading_relaxation(s, bins)
    sets = reachable_sets(s)
    lo, hi = sets.boxes()
    step = s.limits.v_max * s.slot_s
    total = float(np.sum(prices) * s.n_slots * s.radio.p_mean_w)
    offsets_at: dict[float, list[np.ndarray]] = {}
    for u in range(s.n_uavs):
        x, y, width = _uav_grid(lo[u], hi[u], step, max_cells, cell)
        if width not in offsets_at:
            offsets_at[width] = _step_offsets(width, n_bins, step_min, step_max)
        offsets = offsets_at[width]
        runs = _offset_runs(offsets)
        reach = max([int(np.abs(o).max()) for o in offsets if o.size] + [0])
        earn = _slot_value(_cell_quality(s, x, y, width, layers), prices, s)  # (X, Y) bit/Hz per slot

        def turn(v: np.ndarray) -> np.ndarray:  # the best value of a bin within reach_bins of each bin
            if n_bins == 1 or 2 * reach_bins + 1 >= n_bins:
                return np.broadcast_to(v.max(axis=0), v.shape)
            return maximum_filter1d(v, size=2 * reach_bins + 1, axis=0, mode="wrap")

        # waypoint n's cells: those meeting its reachable box, widened by the C2 tolerance over N steps and one
        # cell more; no waypoint lies elsewhere (cells left out are -inf: nothing feasible is lost)
        edge_x, edge_y = x[0] - width / 2, y[0] - width / 2
        m = 1 + int(np.ceil(s.n_slots * (step_max - step) / width))
        windows = [(max(0, int(np.floor((lo[u, n - 1, 0] - edge_x) / width)) - m),
                    min(len(x), int(np.floor((hi[u, n - 1, 0] - edge_x) / width)) + 1 + m),
                    max(0, int(np.floor((lo[u, n - 1, 1] - edge_y) / width)) - m),
                    min(len(y), int(np.floor((hi[u, n - 1, 1] - edge_y) / width)) + 1 + m)) for n in range(1, s.n_slots)]

        si, sj = _cell_of(s.starts[u], x, y, width)
        first = np.zeros((n_bins, 1, 1))
        value = _step_into(first, (si, si + 1, sj, sj + 1), windows[0], runs, reach, earn)  # waypoint 1: any heading from the start
        for n in range(2, s.n_slots):  # waypoints 2 .. N-1
            value = _step_into(turn(value), windows[n - 2], windows[n - 1], runs, reach, earn)
        came = turn(value)
        i0, i1, j0, j1 = windows[-1]
        ei, ej = _cell_of(s.ends[u], x, y, width)
        last = -np.inf
        for b, off in enumerate(offsets):  # the last step, into the end's cell
            i, j = ei - off[:, 0], ej - off[:, 1]
            ok = (i >= i0) & (i < i1) & (j >= j0) & (j < j1)
            if ok.any():
                last = max(last, float(came[b, i[ok] - i0, j[ok] - j0].max()))
        end_quality = _quality_at(np.broadcast_to(s.ends[u], (s.n_gts, 3)), s.gt_positions, s)
        total += last + float(_slot_value(end_quality[:, None], prices, s)[0])
    return total


# --------------------------------------------------------------------------- the bound


def throughput_bound(s: Scenario, method: str = "reachable", tolerance: float = _DEFAULT_TOLERANCE,
                     allowed: np.ndarray | None = None) -> ThroughputBound | None:
    """The upper bound of ``method`` for scenario ``s``: "reachable"; "auto" (reachable up to AUTO_MAX_LINKS); "none".

    "path" also runs :func:`path_bound`, "heading" :func:`heading_path_bound` (turning and minimum speed
    kept; tens of seconds on missions/plane_sitl.yaml), each at the reachable bound's prices scaled by
    1, 0.7 and 1.4 (any prices are valid), the smallest value kept.

    Returns None when no bound is computed.  ``allowed`` (U, K) bool restricts which GT each UAV may
    serve (then it bounds that family of plans only).
    """
    if method not in BOUND_METHODS:
        raise ValueError(f"bound method {method!r}: expected one of {BOUND_METHODS}")
    if method == "none" or (method == "auto" and s.n_uavs * s.n_slots * s.n_gts > AUTO_MAX_LINKS):
        return None
    t0 = time.perf_counter()
    if method == "auto":
        tolerance = max(tolerance, AUTO_TOLERANCE)  # beside every plan: cheaper, about 1 % looser (paper 74.7 vs 73.7)
    quality, gap = best_quality(s, tolerance=tolerance, allowed=allowed)
    value, prices = dual_bound(quality, s)
    name = "reachable"
    if method in ("path", "heading") and allowed is None:
        relaxed = path_bound if method == "path" else heading_path_bound
        tried = [relaxed(s, prices * f) for f in (1.0, 0.7, 1.4)]  # any prices are valid: the smallest counts
        if min(tried) < value:
            value, name = min(tried), method
    return ThroughputBound(name, value, time.perf_counter() - t0, [float(p) for p in prices], gap,
                           None if allowed is None else "association")


def skipped_note(s: Scenario, method: str) -> str | None:
    """Why ``method`` computed no bound for ``s`` (None when it did, or was not asked to)."""
    links = s.n_uavs * s.n_slots * s.n_gts
    if method == "auto" and links > AUTO_MAX_LINKS:
        return (f"upper bound skipped: {links} (UAV, slot, GT) links > {AUTO_MAX_LINKS} "
                "(--bound reachable computes it; `mavplan check --bound reachable` too)")
    return None
