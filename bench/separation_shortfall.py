"""How far each flown pair's closest approach fell below the planned one (issue 16: vehicle.separation_margin).

    python bench/separation_shortfall.py WORK [WORK ...]

``WORK`` is one flight kept by ``bench/fly_campaign.py --work`` (``plan/``, ``flight/flight.json``, the
``<uav>.tlog`` files), e.g. ``/tmp/camp/ap2414/arduplane_2414_*``.  Per pair of UAVs: the planned closest
approach (``plan/solution.json``'s trajectories, straight constant-speed slots, continuous time, as the
checker computes C8) and the flown one (the tracks on the fleet's clock exactly as
``sitl_tests/campaign/run.py`` judges a flight: t = 0 at the mean start pass, the pair's distance on a
0.5 s grid over the schedule).  The shortfall (planned - flown, m) is what a separation margin must cover;
the last lines give its maximum and 90th percentile per firmware.  Measured on the kept recordings of
2026-12-24: ArduPlane 39 pairs of 23 flights, max 13.2 m (p90 9.7 m); PX4 SIH 24 pairs, max 7.9 m (p90 3.1 m).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from mavplan.check import closest_approach
from mavplan.fly.analysis import min_separation
from mavplan.fly.plan import load_fleet_plan

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # sitl_tests.campaign: the campaign's own reading of the tlogs

from sitl_tests.campaign import run as R  # noqa: E402


def on_clock(work: Path):
    """(fleet, {name: (plan time s, ENU m)}) of a kept flight, or (fleet, None) when not every UAV started."""
    fleet = load_fleet_plan(work / "plan")
    out = work / "flight"
    report = json.loads((out / "flight.json").read_text()) if (out / "flight.json").is_file() else {}
    vehicles = report.get("vehicles", {})
    tracks = R.read_tracks(fleet, out, vehicles)
    b0 = R.fleet_clock(R.start_passes(fleet, tracks, vehicles))
    if len(b0) != len(fleet.uavs):
        return fleet, None
    return fleet, {name: (tracks[name].boot - b0[name], tracks[name].enu) for name in b0}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("work", nargs="+", type=Path)
    args = ap.parse_args(argv)
    short: dict[str, list[float]] = {}
    for work in args.work:
        if not (work / "plan" / "solution.json").is_file():
            continue
        fleet, flown = on_clock(work)
        if flown is None:
            print(f"{work}: not every UAV started; skipped")
            continue
        uavs = fleet.uavs
        for a in range(len(uavs)):
            for b in range(a + 1, len(uavs)):
                planned = closest_approach(np.array([uavs[a].trajectory, uavs[b].trajectory]),
                                           [uavs[a].name, uavs[b].name], fleet.d_min)
                assert planned is not None
                got, _at = min_separation([flown[uavs[a].name], flown[uavs[b].name]], fleet.horizon_s)
                fw = "px4" if "px4" in work.name else "ardupilot"
                short.setdefault(fw, []).append(planned.closest_approach_m - got)
                print(f"{work.name} {planned.pair}: d_min {fleet.d_min:g}, planned {planned.closest_approach_m:.1f}, "
                      f"flown {got:.1f}, shortfall {planned.closest_approach_m - got:+.1f} m")
    for fw, values in short.items():
        v = np.array(values)
        print(f"{fw}: {len(v)} pairs, shortfall max {v.max():.1f} m, p90 {np.percentile(v, 90):.1f} m")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
