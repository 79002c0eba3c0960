"""Replay a flight's recorded tracks through the separation checks: straight line (before) and the graded watch (now).

    python bench/separation_replay.py OUT/flight/flight.json [--plan DIR [--wall]] [--d-min M] [--abort M] [--every S]

Every ``--every`` vehicle seconds (0.5) of the whole record (holds included), each pair is judged
from what the flight would have known then (each vehicle's reports up to that instant, aligned on
the vehicles' t0 as flight.json records them, i.e. on the plan's clock; the flight's watch compares
at one wall-clock instant, the same for real aircraft, not for simulators that lose their speed-up
unequally): the former straight-line check (5 s at constant
velocity against d_min) and :class:`mavplan.fly.safety.SeparationWatch` (CTRV along each path,
warning below d_min, abort below the hard minimum; with ``--plan``, the DIR the flight flew, a
climb or descent is predicted to level off at the hold's altitude before the release and at the
start point's until t0, as in the flight).  ``--wall``: the flight's own frame instead, one wall-clock instant, from the
``<uav>.tlog`` files beside flight.json (their receive times, GLOBAL_POSITION_INT with its
velocity; needs ``--plan`` for the origin).  Prints per pair the true minimum distance of
the records, how often the straight line would have aborted, and the watch's warnings and aborts.
"""

from __future__ import annotations

import argparse
import json
import math
from itertools import combinations
from pathlib import Path

import numpy as np

from mavplan.fly.safety import (
    Alarm,
    SeparationWarning,
    SeparationWatch,
    estimate_motion,
    separation_alarm,
)


def _tracks(report: dict) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    out = {}
    for name, v in report["vehicles"].items():
        tr, t0 = v["track"], v.get("t0_boot_s")
        if t0 is None or not tr["boot_s"]:
            continue
        t = np.array(tr["boot_s"], dtype=float) - t0
        p = np.array(tr["enu_m"], dtype=float)
        dt = np.gradient(t)
        dt[dt <= 0] = np.nan
        vel = np.gradient(p, axis=0) / dt[:, None]  # the record keeps no velocity: differences of positions
        vel = np.nan_to_num(vel)
        out[name] = (t, p, vel)
    return out


def _wall_tracks(flight_dir: Path, plan_dir: Path) -> dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per UAV (receive time s, ENU m, velocity ENU m/s) from its tlog, times relative to the first report."""
    from mavplan.fly.plan import load_fleet_plan
    from mavplan.geodesy import geodetic_to_enu
    from mavplan.link.connection import mavutil

    fleet = load_fleet_plan(plan_dir)
    out = {}
    for u in fleet.uavs:
        conn = mavutil.mavlink_connection(str(flight_dir / f"{u.name}.tlog"))
        rows = []
        while (m := conn.recv_match(type="GLOBAL_POSITION_INT")) is not None:
            if m.lat == 0 and m.lon == 0:
                continue
            e, n, up = geodetic_to_enu(m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3, fleet.origin)
            rows.append((m._timestamp, m.time_boot_ms / 1000.0, float(e), float(n), float(up),
                         m.vy / 100.0, m.vx / 100.0, -m.vz / 100.0))
        out[u.name] = np.array(rows)
    return out


def _wall_state(a: np.ndarray, wall: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """A tlog track's reports up to ``wall`` (boot s, ENU, velocity) and the last one's age in vehicle seconds."""
    k = int(np.searchsorted(a[:, 0], wall, "right"))
    sl = slice(max(0, k - 60), k)
    j = max(0, k - 30)
    rate = (a[k - 1, 1] - a[j, 1]) / max(a[k - 1, 0] - a[j, 0], 1e-6) if k - 1 > j else 1.0
    return a[sl, 1], a[sl, 2:5], a[sl, 5:8], (wall - a[k - 1, 0]) * rate


def replay_wall(report: dict, d_min: float, abort_m: float, every_s: float, flight_dir: Path, plan_dir: Path) -> list[dict]:
    """As :func:`replay`, at wall-clock instants from the tlogs, as the flight's watch judges, from the start
    chosen (every UAV holding) to the abort or the end."""
    tracks = _wall_tracks(flight_dir, plan_dir)
    said = {e["text"].split(":")[0]: e["wall"] for e in report["events"]}
    rows = []
    for a, b in combinations(sorted(tracks), 2):
        ta, tb = tracks[a], tracks[b]
        lo = max(ta[0, 0], tb[0, 0], said.get("start chosen", -math.inf)) + 1.0
        hi = min(ta[-1, 0], tb[-1, 0], said.get("ABORT", math.inf))
        watch = SeparationWatch(d_min=d_min, abort_m=abort_m)
        straight = warnings = aborts = 0
        first_abort = None
        true_min = math.inf
        for w in np.arange(lo, hi, every_s):
            ba, pa, va, age_a = _wall_state(ta, w)
            bb, pb, vb, age_b = _wall_state(tb, w)
            now_a, now_b = pa[-1] + va[-1] * age_a, pb[-1] + vb[-1] * age_b
            true_min = min(true_min, float(np.linalg.norm(now_a - now_b)))
            if separation_alarm(a, now_a, va[-1], b, now_b, vb[-1], d_min, 5.0) is not None:
                straight += 1
            r = watch.assess(a, estimate_motion(ba, pa, va), age_a, "timed", b, estimate_motion(bb, pb, vb), age_b,
                             "timed", float(w))
            if isinstance(r, SeparationWarning):
                warnings += 1
            elif isinstance(r, Alarm):
                aborts += 1
                first_abort = first_abort if first_abort is not None else (round(float(w - lo), 1), r.reason)
        rows.append({"pair": f"{a}/{b}", "frame": "wall", "true_min_m": round(true_min, 1),
                     "straight_line_aborts": straight, "watch_warnings": warnings, "watch_aborts": aborts,
                     "first_abort": first_abort})
    return rows


def _level(report: dict, plan_dir: Path | None) -> dict[str, tuple[float, float, float]]:
    """Per UAV (release time on the plan's clock, hold z, start z), from the plan flown."""
    if plan_dir is None:
        return {}
    from mavplan.fly.plan import load_fleet_plan

    out = {}
    for u in load_fleet_plan(plan_dir).uavs:
        v = report["vehicles"].get(u.name, {})
        if v.get("release_boot_s") is None or v.get("t0_boot_s") is None:
            continue
        rel = u.mission.release
        out[u.name] = (v["release_boot_s"] - v["t0_boot_s"], float(rel.hold_centre_enu[2]), float(rel.start_enu[2]))
    return out


def _level_at(levels, name: str, t: float) -> float | None:
    if name not in levels:
        return None
    release, hold_z, start_z = levels[name]
    return hold_z if t < release else start_z if t < 0 else None


def replay(report: dict, d_min: float, abort_m: float, every_s: float, plan_dir: Path | None = None) -> list[dict]:
    tracks, levels = _tracks(report), _level(report, plan_dir)
    rows = []
    for a, b in combinations(sorted(tracks), 2):
        ta, pa, va = tracks[a]
        tb, pb, vb = tracks[b]
        lo, hi = max(ta[0], tb[0]) + 3.0, min(ta[-1], tb[-1])
        watch = SeparationWatch(d_min=d_min, abort_m=abort_m)
        straight = warnings = aborts = 0
        first_abort = None
        true_min = math.inf
        for t in np.arange(lo, hi, every_s):
            ka, kb = int(np.searchsorted(ta, t, "right")), int(np.searchsorted(tb, t, "right"))
            sa, sb = slice(max(0, ka - 60), ka), slice(max(0, kb - 60), kb)
            if pa[ka - 1][2] < 30.0 or pb[kb - 1][2] < 30.0:
                continue  # still on or near the ground
            true_min = min(true_min, float(np.linalg.norm(pa[ka - 1] - pb[kb - 1])))
            age_a, age_b = t - ta[ka - 1], t - tb[kb - 1]
            now_a, now_b = pa[ka - 1] + va[ka - 1] * age_a, pb[kb - 1] + vb[kb - 1] * age_b
            if separation_alarm(a, now_a, va[ka - 1], b, now_b, vb[kb - 1], d_min, 5.0) is not None:
                straight += 1
            ma = estimate_motion(ta[sa], pa[sa], va[sa], level_z=_level_at(levels, a, t))
            mb = estimate_motion(tb[sb], pb[sb], vb[sb], level_z=_level_at(levels, b, t))
            state = "holding" if t < 0 else "timed"
            r = watch.assess(a, ma, age_a, state, b, mb, age_b, state, float(t))
            if isinstance(r, SeparationWarning):
                warnings += 1
            elif isinstance(r, Alarm):
                aborts += 1
                first_abort = first_abort if first_abort is not None else (float(t), r.reason)
        rows.append({"pair": f"{a}/{b}", "frame": "plan", "true_min_m": round(true_min, 1), "straight_line_aborts": straight,
                     "watch_warnings": warnings, "watch_aborts": aborts, "first_abort": first_abort})
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("flight_json", type=Path)
    ap.add_argument("--plan", type=Path, default=None, help="the plan DIR flown (levels the predicted climbs)")
    ap.add_argument("--wall", action="store_true", help="the wall-clock frame from the tlogs (needs --plan)")
    ap.add_argument("--d-min", type=float, default=None, help="d_min (m); default the record's evaluation d_min_m")
    ap.add_argument("--abort", type=float, default=None, help="the hard minimum (m); default d_min / 2")
    ap.add_argument("--every", type=float, default=0.5)
    args = ap.parse_args()
    report = json.loads(args.flight_json.read_text())
    d_min = args.d_min if args.d_min is not None else float(report["evaluation"]["d_min_m"])
    abort_m = args.abort if args.abort is not None else d_min / 2.0
    if args.wall and args.plan is None:
        ap.error("--wall needs --plan DIR (the origin)")
    if args.wall:
        rows = replay_wall(report, d_min, abort_m, args.every, args.flight_json.parent, args.plan)
    else:
        rows = replay(report, d_min, abort_m, args.every, args.plan)
    for row in rows:
        print(json.dumps(row))


if __name__ == "__main__":
    main()
