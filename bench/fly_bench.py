"""Bench: how well ``mavplan fly`` keeps the plan's clock in real ArduPlane SITL, with and without clock keeping.

Plans missions/plane_sitl.yaml (two UAVs), then flies it four times, each in
fresh simulators (sitl_tests/harness.py: one ArduPlane per UAV, --wipe, the
plan's home, free instance numbers): {still air, 6 m/s wind across the legs
with 1 m/s turbulence} x {clock keeping, missions alone (--no-clock-keeping;
the synchronized start is kept)}.  Every figure is measured from the
bench's own recording on each simulator's second port, on one timeline
(see sitl_tests/harness.py ``judge``), from the start passes to the end.

    MAVPLAN_ARDUPLANE=/path/to/arduplane python bench/fly_bench.py [--speedup 5] [--cases still,wind] [--tune-guidance 9] [--json out.json]
    MAVPLAN_ARDUPLANE=/path/to/arduplane python bench/fly_bench.py --scenario plane_sitl_wind --cases wind,still --modes "clock keeping"
    MAVPLAN_PX4=/path/to/px4 python bench/fly_bench.py --cases px4 [--px4-speed-factor 4]

``--scenario NAME`` flies another ArduPlane scenario of missions/ (or a path),
e.g. ``plane_sitl_wind`` (plane_sitl.yaml planned with ``vehicle.wind_max: 6``).

Case ``px4``: missions/px4_sitl.yaml flown in PX4 SITL (SIH fixed wing, one
instance per UAV, sitl_tests/px4_harness.py), still air only (SIH has no
wind model), recorded on each instance's ground-station link.

Targets (the issue's): cross-track p95 <= 15 m, clock error p95 <= 30 m,
arrival within 2 s of t0 + T, start passes within 1 s, separation never
below d_min, realized worst-case throughput within 5 % of the plan's.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from rich.console import Console  # noqa: E402
from rich.table import Table  # noqa: E402

from sitl_tests.harness import arduplane_paths, fly_and_judge  # noqa: E402
from sitl_tests.px4_harness import fly_px4_and_judge, px4_root  # noqa: E402

CASES = {"still": [], "wind": ["--sim-wind", "6,0,1"], "px4": []}
PX4_CASES = {"px4"}
MODES = {"clock keeping": [], "missions alone": ["--no-clock-keeping"]}


def _f(x, fmt=".1f") -> str:
    return "-" if x is None else format(x, fmt)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--speedup", type=int, default=5)
    ap.add_argument("--px4-speed-factor", type=int, default=4)
    ap.add_argument("--cases", default="still,wind")
    ap.add_argument("--modes", default="clock keeping,missions alone")
    ap.add_argument("--tune-guidance", type=float, default=None, metavar="SECONDS",
                    help="pass --tune-guidance SECONDS to mavplan fly (NAVL1_PERIOD for the flights)")
    ap.add_argument("--scenario", default="plane_sitl", metavar="NAME|PATH",
                    help="the ArduPlane cases' scenario: a name in missions/ or a YAML path (default plane_sitl)")
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument("--work", type=Path, default=None, help="keep plans, flights and simulator logs here")
    args = ap.parse_args()
    paths = arduplane_paths()
    px4 = px4_root()
    cases = args.cases.split(",")
    if paths is None and any(c not in PX4_CASES for c in cases):
        print("MAVPLAN_ARDUPLANE is not set: the ArduPlane cases are skipped", file=sys.stderr)
        cases = [c for c in cases if c in PX4_CASES]
    if px4 is None and any(c in PX4_CASES for c in cases):
        print("MAVPLAN_PX4 is not set: the PX4 cases are skipped", file=sys.stderr)
        cases = [c for c in cases if c not in PX4_CASES]
    if not cases:
        print("nothing to fly", file=sys.stderr)
        return 2
    console = Console(width=200)
    rows = []
    with tempfile.TemporaryDirectory(prefix="fly_bench_") as scratch:
        tmp = str(args.work.resolve()) if args.work else scratch
        plans = {}
        plane_yaml = Path(args.scenario) if args.scenario.endswith((".yaml", ".yml")) else ROOT / f"missions/{args.scenario}.yaml"
        for scenario in {"px4_sitl" if c in PX4_CASES else "plane_sitl" for c in cases}:
            plans[scenario] = Path(tmp) / f"plan_{scenario}"
            source = ROOT / "missions/px4_sitl.yaml" if scenario == "px4_sitl" else plane_yaml
            subprocess.run([sys.executable, "-m", "mavplan", "plan", str(source), "-o",
                            str(plans[scenario]), "--monte-carlo", "0", "--no-figures"], check=True, capture_output=True)
        for case in cases:
            for mode in args.modes.split(","):
                work = Path(tmp) / f"{case}_{mode.replace(' ', '_')}"
                started = time.monotonic()
                try:
                    tune = [] if args.tune_guidance is None else ["--tune-guidance", f"{args.tune_guidance:g}"]
                    if case in PX4_CASES:
                        assert px4 is not None
                        ev, report, proc = fly_px4_and_judge(px4, plans["px4_sitl"], work, CASES[case] + MODES[mode],
                                                             speed_factor=args.px4_speed_factor)
                    else:
                        assert paths is not None
                        ev, report, proc = fly_and_judge(paths, plans["plane_sitl"], work,
                                                         CASES[case] + MODES[mode] + tune, speedup=args.speedup)
                except AssertionError as exc:
                    console.print(f"{case} / {mode}: flight failed: {str(exc)[:2000]}")
                    continue
                wall = time.monotonic() - started
                for name, r in ev["uavs"].items():
                    rows.append({"case": case, "mode": mode, "uav": name, "wall_s": wall,
                                 "cross_track_m": r["cross_track_m"], "clock_error_m": r["clock_error_m"],
                                 "arrival_error_s": r["arrival_error_s"], "start_spread_s": ev["start_spread_s"],
                                 "min_separation_m": ev["min_separation_m"], "d_min_m": ev["d_min_m"],
                                 "throughput_planned": ev["throughput_planned_bits_per_hz"],
                                 "throughput_realized": ev["throughput_realized_bits_per_hz"]})
                console.print(f"{case} / {mode}: flown in {wall:.0f} s wall")
                out_text = proc if isinstance(proc, str) else (proc.stdout or "")  # PX4's harness returns the text
                for line in out_text.splitlines():
                    if "NAVL1_PERIOD" in line:
                        console.print("  " + line.strip(), highlight=False)
    table = Table(title=f"mavplan fly in SITL (ArduPlane: {plane_yaml.name}, px4: missions/px4_sitl.yaml "
                        "in PX4 SIH; bench's own recording)")
    for col in ("case", "mode", "UAV", "x-track med/p95/max m", "clock err med/p95 m", "arrival s",
                "start spread s", "min sep m", "throughput flown/planned"):
        table.add_column(col)
    for r in rows:
        xt, ce = r["cross_track_m"], r["clock_error_m"]
        tp = r["throughput_realized"]
        ratio = "-" if tp is None else f"{tp:.1f}/{r['throughput_planned']:.1f} ({100 * (tp / r['throughput_planned'] - 1):+.1f} %)"
        table.add_row(r["case"], r["mode"], r["uav"], f"{_f(xt['median'])}/{_f(xt['p95'])}/{_f(xt['max'])}",
                      f"{_f(ce['median'])}/{_f(ce['p95'])}", _f(r["arrival_error_s"], "+.1f"), _f(r["start_spread_s"], ".2f"),
                      f"{r['min_separation_m']:.0f} (d_min {r['d_min_m']:g})", ratio)
    console.print(table)
    console.print("targets: x-track p95 <= 15 m, clock error p95 <= 30 m, |arrival| <= 2 s, start spread <= 1 s, "
                  "separation >= d_min, throughput within 5 %")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
