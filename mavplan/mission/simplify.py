"""Reduce a dense optimized trajectory to the fewest waypoints a fixed wing can fly.

The optimizer gives one point per slot (every 0.5-2 s); acceptance radii are
tens of metres, so flying every point is neither needed nor wise.  This module
keeps a subset of the trajectory's points such that the *flown polyline*
(straight legs between kept points) stays within a tolerance of the optimized
polyline -- and, given the planned times, such that flying each leg at one
speed keeps every dropped point within a time tolerance of its planned time
(a straight line whose speed changes keeps the point where it changes) --
then merges legs shorter than a firmware's minimum spacing.

Deviation, as reported here, is the *span deviation*: every optimized point
``Q[j]`` with ``i_k <= j <= i_{k+1}`` is measured against the flown leg
``Q[i_k] -> Q[i_{k+1}]`` it belongs to.  It bounds the two-sided (Hausdorff)
distance between the polylines:

* a point moving linearly along an optimized segment has a convex distance to
  the leg, so the segment's farthest point from the leg is one of its ends;
* the optimized sub-path between ``Q[i_k]`` and ``Q[i_{k+1}]`` projects onto the
  whole leg, so every point of the leg has an optimized point within the
  largest perpendicular distance.

All lengths in metres; points are ENU ``(M, 3)`` arrays.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


def point_segment_distances(points: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Distance (m) of each of ``points`` (M, D) to the segment ``a -> b`` (works in 2-D and 3-D)."""
    p = np.atleast_2d(np.asarray(points, dtype=float))
    a = np.asarray(a, dtype=float)
    ab = np.asarray(b, dtype=float) - a
    denom = float(ab @ ab)
    if denom <= 0.0:
        return np.linalg.norm(p - a, axis=1)
    t = np.clip((p - a) @ ab / denom, 0.0, 1.0)
    return np.linalg.norm(p - (a + t[:, None] * ab), axis=1)


def span_deviations(points: np.ndarray, kept: list[int] | np.ndarray) -> np.ndarray:
    """Per optimized point, its distance (m) to the flown leg whose span contains it.

    ``kept`` are increasing indices into ``points`` starting at 0 and ending at
    ``len(points) - 1``.  Kept points have deviation 0.
    """
    q = np.asarray(points, dtype=float)
    out = np.zeros(len(q))
    for a, b in zip(kept[:-1], kept[1:]):
        if b - a > 1:
            out[a + 1 : b] = point_segment_distances(q[a + 1 : b], q[a], q[b])
    return out


def max_deviation(points: np.ndarray, kept: list[int] | np.ndarray) -> float:
    """The largest span deviation (m): an upper bound on the Hausdorff distance of the polylines."""
    dev = span_deviations(points, kept)
    return float(dev.max()) if len(dev) else 0.0


def clock_errors(points: np.ndarray, times_s: np.ndarray, a: int, b: int) -> np.ndarray:
    """For the optimized points strictly between ``a`` and ``b``: when a UAV flying the leg
    ``a -> b`` at constant speed (on time at both ends) passes each point's projection,
    minus the point's planned time (s)."""
    q = np.asarray(points, dtype=float)
    t = np.asarray(times_s, dtype=float)
    ab = q[b] - q[a]
    denom = float(ab @ ab)
    if denom <= 0.0:
        frac = np.zeros(b - a - 1)
    else:
        frac = np.clip((q[a + 1 : b] - q[a]) @ ab / denom, 0.0, 1.0)
    return t[a] + frac * (t[b] - t[a]) - t[a + 1 : b]


def douglas_peucker(
    points: np.ndarray,
    tolerance_m: float,
    times_s: np.ndarray | None = None,
    time_tolerance_s: float | None = None,
) -> list[int]:
    """Indices kept by Douglas-Peucker in 3-D: every dropped point within ``tolerance_m`` of its leg.

    With ``times_s`` and ``time_tolerance_s`` a point is also kept where flying
    its leg at constant speed would pass it more than ``time_tolerance_s`` off
    its planned time (a speed change along a straight line).  The split point
    is the worst one by the larger of the two ratios.  Iterative (no
    recursion limit on long trajectories).  Always keeps the first and last point.
    """
    q = np.asarray(points, dtype=float)
    n = len(q)
    if n <= 2:
        return list(range(n))
    timed = times_s is not None and time_tolerance_s is not None and time_tolerance_s > 0
    times = np.asarray(times_s if times_s is not None else [], dtype=float)
    time_tol = float(time_tolerance_s) if time_tolerance_s is not None else math.inf
    keep = np.zeros(n, dtype=bool)
    keep[0] = keep[-1] = True
    stack = [(0, n - 1)]
    while stack:
        a, b = stack.pop()
        if b - a < 2:
            continue
        score = point_segment_distances(q[a + 1 : b], q[a], q[b]) / tolerance_m
        if timed:
            score = np.maximum(score, np.abs(clock_errors(q, times, a, b)) / time_tol)
        j = int(np.argmax(score))
        if score[j] > 1.0:
            m = a + 1 + j
            keep[m] = True
            stack.append((a, m))
            stack.append((m, b))
    return [int(i) for i in np.flatnonzero(keep)]


def merge_short_legs(points: np.ndarray, kept: list[int], min_spacing_m: float) -> list[int]:
    """Drop kept interior points until no leg is shorter than ``min_spacing_m`` (3-D length).

    The shortest leg is fixed first, by dropping whichever of its two ends
    (never the trajectory's first or last point) raises the deviation of the
    affected legs less.  The deviation this adds is what a caller reports.
    """
    q = np.asarray(points, dtype=float)
    kept = list(kept)
    if min_spacing_m <= 0:
        return kept
    while len(kept) > 2:
        lengths = np.linalg.norm(np.diff(q[kept], axis=0), axis=1)
        k = int(np.argmin(lengths))
        if lengths[k] >= min_spacing_m:
            break
        candidates = [c for c in (k, k + 1) if 0 < c < len(kept) - 1]
        best, best_cost = None, np.inf
        for c in candidates:
            trial = kept[: c] + kept[c + 1 :]
            lo, hi = trial[max(c - 1, 0)], trial[min(c, len(trial) - 1)]
            cost = float(point_segment_distances(q[lo : hi + 1], q[lo], q[hi]).max())
            if cost < best_cost:
                best, best_cost = c, cost
        if best is None:
            break
        del kept[best]
    return kept


@dataclass(frozen=True)
class Simplification:
    """The kept trajectory indices and how far the flown polyline strays (m)."""

    indices: tuple[int, ...]
    max_deviation_m: float  # after merging short legs: what is flown
    tolerance_deviation_m: float  # after Douglas-Peucker alone (<= tolerance)
    merged_indices: tuple[int, ...]  # kept by Douglas-Peucker, dropped for spacing
    tolerance_m: float
    min_spacing_m: float

    @property
    def extra_deviation_m(self) -> float:
        """Deviation added by merging legs shorter than the minimum spacing."""
        return max(0.0, self.max_deviation_m - self.tolerance_deviation_m)


def simplify_trajectory(
    points: np.ndarray,
    tolerance_m: float,
    min_spacing_m: float = 0.0,
    times_s: np.ndarray | None = None,
    time_tolerance_s: float | None = None,
) -> Simplification:
    """Fewest waypoints within ``tolerance_m`` (and ``time_tolerance_s`` of the clock, when given),
    then legs of at least ``min_spacing_m``."""
    q = np.asarray(points, dtype=float)
    dp = douglas_peucker(q, tolerance_m, times_s, time_tolerance_s)
    dp_dev = max_deviation(q, dp)
    merged = merge_short_legs(q, dp, min_spacing_m)
    return Simplification(
        indices=tuple(merged),
        max_deviation_m=max_deviation(q, merged),
        tolerance_deviation_m=dp_dev,
        merged_indices=tuple(sorted(set(dp) - set(merged))),
        tolerance_m=float(tolerance_m),
        min_spacing_m=float(min_spacing_m),
    )
