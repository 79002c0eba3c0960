"""How well a flight kept the plan, from a recorded track on the fleet's clock.

Inputs per UAV: times ``t`` (s on the plan's clock: 0 at the synchronized
start, in the vehicle's seconds) and positions (ENU m) of its reports.
Used by ``mavplan fly`` (its own telemetry), by ``sitl_tests`` and
``bench/fly_bench.py`` (their own recording on the simulator's second port).

* cross-track: distance of every report with ``0 <= t <= T`` from the planned
  polyline (median / p95 / max);
* clock error: at each ``t = n dt`` the distance between where the UAV is
  (interpolated) and where the plan puts it, ``|p(t) - q_u[n]|``;
* start / arrival: when the UAV crosses the plane through ``q_u[0]`` /
  ``q_u[N]`` perpendicular to the plan's course there, against 0 / T (the
  first crossing of the start's; of the finish's after it, the nearest T);
* separation: the smallest pair distance on a common 0.5 s grid;
* throughput: the worst-case throughput of the *flown* positions at
  ``t = n dt`` with the plan's schedule and power
  (:func:`mavplan.check.worst_case_rates`, :func:`mavplan.model.throughput`).
"""

from __future__ import annotations

import math

import numpy as np

from mavplan import model
from mavplan.check import worst_case_rates
from mavplan.fly.plan import FleetPlan, UavPlan


def _interp(t_query, t, pos) -> np.ndarray:
    return np.column_stack([np.interp(t_query, t, pos[:, i]) for i in range(3)])


def crossing_times(t, pos, point, direction, *, near_m: float = 300.0) -> list[float]:
    """Every time (s) the track crosses the plane through ``point`` perpendicular to ``direction`` (horizontal),
    in that direction, while within ``near_m`` of the point."""
    d = np.asarray(direction, dtype=float).copy()
    d[2] = 0.0
    n = float(np.linalg.norm(d))
    if n == 0:
        return []
    d /= n
    rel = np.asarray(pos, dtype=float) - np.asarray(point, dtype=float)
    side = rel @ d
    dist = np.linalg.norm(rel[:, :2], axis=1)
    out = []
    for i in range(len(side) - 1):
        if side[i] < 0 <= side[i + 1] and min(dist[i], dist[i + 1]) < near_m:
            f = -side[i] / (side[i + 1] - side[i])
            out.append(float(t[i] + f * (t[i + 1] - t[i])))
    return out


def crossing_time(t, pos, point, direction, *, near_m: float = 300.0) -> float | None:
    """The first of :func:`crossing_times`; None if the track never crosses."""
    times = crossing_times(t, pos, point, direction, near_m=near_m)
    return times[0] if times else None


def _summary(x) -> dict:
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    if x.size == 0:
        return {"median": None, "p95": None, "max": None}
    return {"median": float(np.median(x)), "p95": float(np.percentile(x, 95)), "max": float(np.max(x))}


def evaluate_uav(plan: UavPlan, t, pos) -> dict:
    """The per-UAV figures of the module docstring (m, s); ``flown`` is (N+1, 3) at t = n dt (NaN outside the track)."""
    t = np.asarray(t, dtype=float)
    pos = np.asarray(pos, dtype=float)
    order = np.argsort(t)
    t, pos = t[order], pos[order]
    T = plan.horizon_s
    inside = (t >= 0) & (t <= T)
    xt = [plan.locate(p, tt)[1] for p, tt in zip(pos[inside], t[inside])]
    grid = plan.times_s
    covered = (grid >= t[0]) & (grid <= t[-1]) if len(t) else np.zeros(len(grid), bool)
    flown = np.full((len(grid), 3), np.nan)
    if covered.any():
        flown[covered] = _interp(grid[covered], t, pos)
    clock = np.linalg.norm(flown - plan.trajectory, axis=1)
    traj = plan.trajectory
    start = crossing_time(t, pos, traj[0], traj[1] - traj[0])
    # the arrival: of the crossings after the start, the one nearest T (a climb-out or hold may cross the
    # finish's plane long before: campaign flight ap-2510-3 was judged 468.8 s early, fly itself 0.1 s late)
    ends = [c for c in crossing_times(t, pos, traj[-1], traj[-1] - traj[-2]) if start is None or c >= start]
    end = min(ends, key=lambda c: abs(c - T)) if ends else None
    return {
        "cross_track_m": _summary(xt),
        "clock_error_m": _summary(clock[covered]),
        "clock_error_series_m": [None if not math.isfinite(c) else round(float(c), 2) for c in clock],
        "start_pass_s": start,
        "arrival_s": end,
        "arrival_error_s": None if end is None else end - T,
        "samples": int(inside.sum()),
        "flown": flown,
    }


def min_separation(tracks: list[tuple[np.ndarray, np.ndarray]], t_end: float, step_s: float = 0.5) -> tuple[float, float]:
    """(smallest pair distance m, at plan time s) over ``0..t_end`` on the fleet's clock."""
    if len(tracks) < 2:
        return math.inf, math.nan
    grid = np.arange(0.0, t_end + 1e-9, step_s)
    pts = []
    for t, pos in tracks:
        t = np.asarray(t, dtype=float)
        o = np.argsort(t)
        p = _interp(grid, t[o], np.asarray(pos, dtype=float)[o])
        p[(grid < t[o][0]) | (grid > t[o][-1])] = np.nan
        pts.append(p)
    best, when = math.inf, math.nan
    for i in range(len(pts)):
        for j in range(i + 1, len(pts)):
            d = np.linalg.norm(pts[i] - pts[j], axis=1)
            if np.isfinite(d).any():
                k = int(np.nanargmin(d))
                if d[k] < best:
                    best, when = float(d[k]), float(grid[k])
    return best, when


def throughputs(fleet: FleetPlan, flown: np.ndarray) -> tuple[float, float | None]:
    """(planned, realized) worst-case throughput (bit/Hz); realized None when a flown point is missing."""
    sol, s = fleet.solution, fleet.scenario
    sched = np.asarray(sol.schedule)  # type: ignore[attr-defined]
    power: np.ndarray = np.asarray(sol.power_w, dtype=np.float64)  # type: ignore[attr-defined]
    planned_q: np.ndarray = np.asarray(sol.trajectories, dtype=np.float64)  # type: ignore[attr-defined]
    planned = model.throughput(worst_case_rates(planned_q, sched, power, s), s.slot_s)  # type: ignore[arg-type, attr-defined]
    if not np.all(np.isfinite(flown)):
        return float(planned), None
    realized = model.throughput(worst_case_rates(flown, sched, power, s), s.slot_s)  # type: ignore[arg-type, attr-defined]
    return float(planned), float(realized)


def evaluate_fleet(fleet: FleetPlan, tracks: dict[str, tuple[np.ndarray, np.ndarray]]) -> dict:
    """Per-UAV figures, start spread, minimum separation and throughputs for tracks on the fleet's clock."""
    per = {u.name: evaluate_uav(u, *tracks[u.name]) for u in fleet.uavs if u.name in tracks}
    starts = [r["start_pass_s"] for r in per.values() if r["start_pass_s"] is not None]
    sep, sep_t = min_separation([tracks[n] for n in per], fleet.horizon_s)
    flown = np.stack([per[u.name]["flown"] if u.name in per else np.full_like(u.trajectory, np.nan) for u in fleet.uavs])
    planned, realized = throughputs(fleet, flown)
    return {
        "uavs": {n: {k: v for k, v in r.items() if k != "flown"} for n, r in per.items()},
        "start_spread_s": (max(starts) - min(starts)) if len(starts) == len(per) and starts else None,
        "min_separation_m": sep,
        "min_separation_at_s": sep_t,
        "d_min_m": fleet.d_min,
        "throughput_planned_bits_per_hz": planned,
        "throughput_realized_bits_per_hz": realized,
        "flown": flown,
    }


def window_mask(times_s, windows) -> np.ndarray:
    """True at each time (s) inside any closed window ``(start_s, end_s)``; an ``end_s`` of None runs to the
    last time.  Used to judge the clock during a link outage: windows on the plan's clock (s from t0)."""
    t = np.asarray(times_s, dtype=float)
    mask = np.zeros(t.shape, dtype=bool)
    for start, end in windows:
        hi = math.inf if end is None else float(end)
        mask |= (t >= float(start)) & (t <= hi)
    return mask


def clock_error_during(times_s, clock_error_series_m, windows) -> dict:
    """Median / p95 / max (m) of a clock-error series (``evaluate_uav``'s ``clock_error_series_m``, None where
    the track is missing) at the times (s, plan clock) inside ``windows`` (see :func:`window_mask`)."""
    series = np.array([math.nan if c is None else c for c in clock_error_series_m], dtype=float)
    mask = window_mask(times_s, windows)
    return {**_summary(series[mask]), "points": int(np.sum(mask & np.isfinite(series)))}
