"""Bench: how close do two UAVs' lead-ins come, as planned? (issue 16, a gap found in stop 24)

The holds and climb-outs of a plan are deconflicted by construction
(mavplan.mission.holds), and since stop 25 the lead-ins too
(mavplan.mission.leadins: turned about q0 where they would come within
d_min + 30 m).  Every UAV leaves its hold at
its release point and flies release point -> A -> q0 so as to reach q0 at
t0, all at the same time.  This prints, for each planned directory, the
smallest 3-D distance between two UAVs' lead-ins when each is flown at its
planned lead-in ground speed (``Release.ground_speed_m_s``), its height
going linearly from the hold's to q0's, over the last 60 s before t0.  It
is a model, not a flight: the start chooses each lead-in's speed inside a
window, so flown distances differ (ap-2480-2: 66 m here, 28 m flown).  So it
also prints the builder's own bound over that window (``bound``): the least
distance at any of the window's speeds (ap-2480-2 before the turn: 31 m).
The missions are built anew from each directory's solution by today's
builder (as ``mavplan fly`` does), so directories planned before stop 25
show the turns too; ``git stash`` the builder to see the old lead-ins.

    python bench/leadin_separation.py 'runs/**/plan'      # a glob of directories written by mavplan plan
"""

from __future__ import annotations

import argparse
import glob
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mavplan.fly.plan import load_fleet_plan  # noqa: E402
from mavplan.mission import leadins  # noqa: E402
from mavplan.mission.builder import Release  # noqa: E402

WINDOW_S = 60.0
STEP_S = 0.25


def lead_in_positions(rel: Release, q0: np.ndarray, t: np.ndarray) -> np.ndarray:
    """ENU m at plan times ``t`` (<= 0) on release point -> A -> q0; NaN before the release."""
    p0 = np.array([*rel.release_point_enu[:2], rel.hold_centre_enu[2]], dtype=float)
    a = np.asarray(rel.lead_in_start_enu, dtype=float)
    q = np.asarray(q0, dtype=float)
    seg1 = float(np.linalg.norm((a - p0)[:2]))
    seg2 = float(np.linalg.norm((q - a)[:2]))
    total = seg1 + seg2
    s = total + t * rel.ground_speed_m_s  # distance flown from the release point
    out = np.full((len(t), 3), np.nan)
    for i, si in enumerate(s):
        if si < 0:
            continue
        if si <= seg1:
            xy = p0[:2] + (si / max(seg1, 1e-9)) * (a - p0)[:2]
        else:
            xy = a[:2] + ((si - seg1) / max(seg2, 1e-9)) * (q - a)[:2]
        out[i] = [xy[0], xy[1], p0[2] + (q[2] - p0[2]) * min(1.0, si / total)]
    return out


def closest_lead_ins(directory: Path) -> tuple[float, str, float, float, float]:
    """(smallest distance m at the planned speeds, the pair, at plan time s, d_min m, the window bound m) of one directory."""
    fleet = load_fleet_plan(directory)
    t = np.arange(-WINDOW_S, STEP_S / 2, STEP_S)
    paths = {u.name: lead_in_positions(u.mission.release, u.trajectory[0], t) for u in fleet.uavs}
    sc = fleet.scenario
    lo, hi = leadins.speed_window(sc.limits.v_min, sc.limits.v_max, sc.vehicle.airspeed_min, sc.vehicle.airspeed_max,
                                  sc.vehicle.groundspeed_ratio, sc.vehicle.wind_max)
    lines = {u.name: leadins.LeadIn.from_line(u.name, u.mission.release.release_point_enu,
                                              u.mission.release.lead_in_start_enu, u.trajectory[0], lo, hi)
             for u in fleet.uavs}
    best, pair, when, bound = np.inf, "-", np.nan, np.inf
    names = list(paths)
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            bound = min(bound, leadins.clearance_m(lines[names[i]], 0.0, lines[names[j]], 0.0))
            d = np.linalg.norm(paths[names[i]] - paths[names[j]], axis=1)
            if np.isfinite(d).any():
                k = int(np.nanargmin(d))
                if d[k] < best:
                    best, pair, when = float(d[k]), f"{names[i]}/{names[j]}", float(t[k])
    return best, pair, when, float(fleet.d_min), bound


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("pattern", help="a glob of planned directories (quote it), e.g. 'runs/**/plan'")
    args = ap.parse_args()
    dirs = sorted({Path(p) for p in glob.glob(args.pattern, recursive=True) if (Path(p) / "solution.json").exists()})
    if not dirs:
        print(f"no planned directory matches {args.pattern!r}", file=sys.stderr)
        return 2
    near = short = 0
    for d in dirs:
        best, pair, when, d_min, bound = closest_lead_ins(d)
        flag = " within 2 d_min" if best < 2 * d_min else ""
        near += bool(flag)
        short += bound < d_min + leadins.LEAD_IN_MARGIN_M
        print(f"{d}: lead-ins {pair} {best:.0f} m apart at t {when:+.1f} s (d_min {d_min:g}){flag}; "
              f"bound over the start's window {bound:.0f} m")
    print(f"{near} of {len(dirs)} plans have two lead-ins within 2 d_min at the planned speeds; "
          f"{short} a bound under d_min + {leadins.LEAD_IN_MARGIN_M:g} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
