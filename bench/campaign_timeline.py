"""Where along the schedule a kept campaign flight lost its track or its clock (issue 16's PX4 analysis).

    python bench/campaign_timeline.py WORK [WORK ...] [--every S] [--quiet]

``WORK`` is one flight kept by ``bench/fly_campaign.py --work`` (``plan/``, ``flight/flight.json`` and the
``<uav>.tlog`` files).  The tracks are put on the fleet's clock exactly as the campaign judges them
(``sitl_tests/campaign/run.py``: t = 0 at the mean of the start passes), and per UAV every ``--every``
plan seconds (default one slot) it prints the planned ground speed, the flown ground speed and airspeed
(VFR_HUD), the last airspeed commanded (DO_CHANGE_SPEED from the ground or a mission item), the current
mission item, the along-track error (m, + behind), the cross-track distance from the planned polyline (3-D,
as judged), the clock error and the height error (flown - planned).  Then the spans in which the vehicle
reported ORBIT_EXECUTION_STATUS (PX4: a loiter, e.g. about a timed waypoint it reached off its height)
inside the schedule, and a one-line summary per flight.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from mavplan.fly.analysis import evaluate_fleet
from mavplan.fly.plan import load_fleet_plan
from mavplan.link.connection import mavutil

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # sitl_tests.campaign: the campaign's own reading of the tlogs


def _extras(path: Path, sysid: int) -> dict[str, list]:
    """VFR_HUD (boot s, air, ground), DO_CHANGE_SPEED (boot s, m/s), MISSION_CURRENT (boot s, seq), orbits (boot s, x, y)."""
    out: dict[str, list] = {"hud": [], "cmd": [], "seq": [], "orbit": []}
    conn = mavutil.mavlink_connection(str(path))
    boot = 0.0
    try:
        while (m := conn.recv_match()) is not None:
            src, kind = m.get_srcSystem(), m.get_type()
            if src == sysid and hasattr(m, "time_boot_ms"):
                boot = m.time_boot_ms / 1000.0
            if src == sysid and kind == "VFR_HUD":
                out["hud"].append((boot, m.airspeed, m.groundspeed))
            elif kind == "COMMAND_LONG" and m.command == 178 and src in (255, sysid):
                out["cmd"].append((boot, m.param2))
            elif src == sysid and kind == "MISSION_CURRENT":
                out["seq"].append((boot, m.seq))
            elif src == sysid and kind == "ORBIT_EXECUTION_STATUS":
                out["orbit"].append((boot, m.x, m.y))
    finally:
        conn.close()
    return out


def _last(rows: list, boot: float, col: int = 1) -> float:
    before = [r for r in rows if r[0] <= boot]
    return float(before[-1][col]) if before else float("nan")


def _spans(orbits: list, b0: float, t_end: float, gap_s: float = 1.0) -> list[tuple[float, float]]:
    """Plan-time spans (s) of ORBIT_EXECUTION_STATUS reports inside 0..t_end, one per centre and stretch."""
    spans: list[list] = []
    for boot, x, y in orbits:
        t = boot - b0
        if not 0.0 <= t <= t_end:
            continue
        if spans and t - spans[-1][1] <= gap_s and spans[-1][2] == (x, y):
            spans[-1][1] = t
        else:
            spans.append([t, t, (x, y)])
    return [(a, b) for a, b, _c in spans]


def timeline(work: Path, every_s: float | None, quiet: bool) -> str:
    from sitl_tests.campaign.run import fleet_clock, read_tracks, start_passes

    fleet = load_fleet_plan(work / "plan")
    report = json.loads((work / "flight" / "flight.json").read_text())
    vehicles = report["vehicles"]
    tracks = read_tracks(fleet, work / "flight", vehicles)
    missing = [u.name for u in fleet.uavs if u.name not in tracks]
    if missing:
        return f"{work.name}: no track of {missing[0]}"
    b0 = fleet_clock(start_passes(fleet, tracks, vehicles))
    late = [u.name for u in fleet.uavs if u.name not in b0]
    if late:
        return f"{work.name}: {late[0]} never passed its start"
    ev = evaluate_fleet(fleet, {n: (tracks[n].boot - b0[n], tracks[n].enu) for n in tracks})
    summary = [f"{work.name}: separation {ev['min_separation_m']:.1f} m at t {ev['min_separation_at_s']:.1f} s "
               f"(d_min {fleet.d_min:g})"]
    for u in fleet.uavs:
        r = ev["uavs"][u.name]
        x = _extras(work / "flight" / f"{u.name}.tlog", vehicles[u.name]["sysid"])
        t, pos = tracks[u.name].boot - b0[u.name], tracks[u.name].enu
        spans = _spans(x["orbit"], b0[u.name], u.horizon_s)
        summary.append(f"  {u.name}: xt p95 {r['cross_track_m']['p95']:.1f} m, clock p95 {r['clock_error_m']['p95']:.1f} m, "
                       f"arrival {r['arrival_error_s']:+.2f} s, loiters in the schedule "
                       + (", ".join(f"{a:.1f}-{b:.1f} s" for a, b in spans) or "none"))
        if quiet:
            continue
        print(f"== {work.name} {u.name}")
        print("    t  v_plan   gs  air  cmd  seq  along    xt  clock    dz")
        step = max(1, int(round((every_s or u.slot_s) / u.slot_s)))
        for n in range(0, len(u.trajectory), step):
            tg = n * u.slot_s
            p = np.array([np.interp(tg, t, pos[:, i]) for i in range(3)])
            s_uav, xt = u.locate(p, tg)
            bq = tg + b0[u.name]
            air = np.interp(bq, *zip(*[(h[0], h[1]) for h in x["hud"]])) if x["hud"] else float("nan")
            gs = np.interp(bq, *zip(*[(h[0], h[2]) for h in x["hud"]])) if x["hud"] else float("nan")
            ce = r["clock_error_series_m"][n]
            print(f"{tg:5.0f} {u.speed_at(tg):6.1f} {gs:5.1f} {air:4.1f} {_last(x['cmd'], bq):4.1f} {int(_last(x['seq'], bq)):4d} "
                  f"{u.arc_at(tg) - s_uav:6.1f} {xt:5.1f} {float('nan') if ce is None else ce:6.1f} "
                  f"{p[2] - u.position_at(tg)[2]:5.1f}")
    return "\n".join(summary)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("work", nargs="+", type=Path)
    ap.add_argument("--every", type=float, default=None, help="plan seconds between rows (default one slot)")
    ap.add_argument("--quiet", action="store_true", help="only the summary lines")
    args = ap.parse_args()
    lines = [timeline(w, args.every, args.quiet) for w in args.work]
    print("\n".join(lines))


if __name__ == "__main__":
    main()
