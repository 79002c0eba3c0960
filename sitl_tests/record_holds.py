"""Record real ArduPlane SITL holds and write their figures (tests/link/mock_vehicle/recordings/).

    flock /tmp/mavplan-sitl.lock python -m sitl_tests.record_holds [--out FILE]

needs ``MAVPLAN_ARDUPLANE``.  Three instances at once, speed-up 5, at
ArduPlane SITL's default home, each flying :func:`mavplan.link.mock_vehicle.holds.hold_mission`
(an 80 m NAV_LOITER_UNLIM 400 m north of home, 120 m up, at 22 m/s, the
parameters of ``plane.parm``: NAVL1_PERIOD 15): one in still air, two in the
same 5 m/s wind from the north with 1 m/s turbulence.  Each is recorded for
``--record-s`` vehicle seconds after ``--settle-s`` on the circle, and the
figures (radius, period, mean bank flown and demanded, airspeed and ground
speed) go to a small JSON file, with the phase drift between the two wind
instances.  The simulators are stopped by PID in any case.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import threading
from pathlib import Path

from mavplan.link.mock_vehicle.holds import fly_hold, phase_drift_s_per_circle
from sitl_tests.harness import arduplane_paths, start_instances, stop_instances

ROOT = Path(__file__).resolve().parents[1]
HOME = (-35.363261, 149.165230, 584.0)
#: name -> (wind: speed m/s, from degrees, turbulence m/s; parameters set first; hold airspeed m/s)
CASES: dict[str, tuple[tuple[float, float, float], dict[str, float], float]] = {
    "still": ((0.0, 0.0, 0.0), {}, 22.0),
    "wind_a": ((5.0, 0.0, 1.0), {}, 22.0),
    "wind_b": ((5.0, 0.0, 1.0), {}, 22.0),
    "still_period20": ((0.0, 0.0, 0.0), {"NAVL1_PERIOD": 20.0}, 22.0),
    "still_18": ((0.0, 0.0, 0.0), {}, 18.0),
    "wind_8_period20": ((8.0, 90.0, 0.0), {"NAVL1_PERIOD": 20.0}, 22.0),
}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "tests/link/mock_vehicle/recordings/arduplane_holds.json")
    ap.add_argument("--settle-s", type=float, default=60.0)
    ap.add_argument("--record-s", type=float, default=330.0)
    ap.add_argument("--speedup", type=int, default=5)
    ap.add_argument("--cases", default="still,wind_a,wind_b",
                    help=f"comma-separated, of {', '.join(CASES)}; merged into --out if it exists")
    args = ap.parse_args(argv)
    names = [n.strip() for n in args.cases.split(",") if n.strip()]
    unknown = [n for n in names if n not in CASES]
    if unknown:
        print(f"--cases: unknown {unknown}, expected some of {', '.join(CASES)}", file=sys.stderr)
        return 2
    paths = arduplane_paths()
    if paths is None:
        print("MAVPLAN_ARDUPLANE is not set (path of the arduplane SITL binary)", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory(prefix="holds_") as tmp:
        instances = start_instances(*paths, Path(tmp), [HOME] * len(names), speedup=args.speedup)
        results: dict = {}
        errors: list[str] = []
        try:
            def run(name: str, url: str) -> None:
                try:
                    wind, params, airspeed = CASES[name]
                    results[name] = fly_hold(url, HOME, wind=wind, params=params, airspeed_m_s=airspeed,
                                             settle_s=args.settle_s, record_s=args.record_s,
                                             wall_timeout_s=900.0, progress=print)
                except Exception as exc:  # reported below
                    errors.append(f"{name}: {exc}")

            threads = [threading.Thread(target=run, args=(name, inst.url)) for name, inst in zip(names, instances)]
            for th in threads:
                th.start()
            for th in threads:
                th.join()
        finally:
            stop_instances(instances)
    if errors:
        print("\n".join(errors), file=sys.stderr)
        return 1
    version = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
    out: dict = json.loads(args.out.read_text()) if args.out.exists() else {}
    out.update({
        "how": ("ArduPlane V4.7.0-dev SITL (shared/sitl/arduplane, plane.parm: NAVL1_PERIOD 15, NAVL1_DAMPING 0.75, "
                "WP_LOITER_RAD 80, AIRSPEED_CRUISE 22), three instances at once (one process per case), speed-up "
                f"{args.speedup}, home {HOME}; mission mavplan/link/mock_vehicle/holds.py hold_mission: take-off to 120 m, "
                "DO_CHANGE_SPEED to the case's airspeed, NAV_LOITER_UNLIM radius 80 m clockwise 400 m north of home "
                f"at 120 m; recorded on the vehicle's clock for {args.record_s:.0f} s after {args.settle_s:.0f} s on "
                "the circle (GLOBAL_POSITION_INT 10 Hz); made with `flock /tmp/mavplan-sitl.lock python -m "
                "sitl_tests.record_holds --cases ...`"),
        "mission": {"radius_m": 80.0, "alt_m": 120.0, "center_ne": [400.0, 0.0]},
    })
    cases = out.setdefault("cases", {})
    for name, rec in results.items():
        wind, params, airspeed = CASES[name]
        cases[name] = {"wind": dict(zip(("speed_m_s", "from_deg", "turbulence_m_s"), wind)), "params": params,
                       "airspeed_cmd_m_s": airspeed, "recorded_at": version,
                       **rec.figures().to_json(), **{k: round(v, 3) for k, v in rec.turn_figures().items()}}
        print(name, cases[name])
    if "wind_a" in results and "wind_b" in results:
        drift = phase_drift_s_per_circle(results["wind_a"].figures(), results["wind_b"].figures())
        out["phase_drift_wind_s_per_circle"] = round(drift, 3)
        print("phase drift between the two wind instances:", round(drift, 3), "s per circle")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
