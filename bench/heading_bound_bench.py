"""The heading bound (mavplan.bound.heading_path_bound) of a fixed-wing scenario, at the plan's energy prices
and scalings of them (run by hand; prints figures, asserts nothing).

    python bench/heading_bound_bench.py --cell 13 --cell 6.5 --target 1287   # missions/plane_sitl.yaml
    python bench/heading_bound_bench.py missions/px4_sitl.yaml --cell 6.5 --bins 72

Unlike bench/optimality_bench.py (a path search: an estimate from below of the relaxation's value),
every figure printed here is a proven upper bound on the worst-case throughput of every feasible
plan (weak duality: any prices >= 0 give one; the smallest printed counts).  Prices tried: the
plan's own (its water levels, as in bench/optimality_bench.py) times each ``--scale``, and the
reachable bound's (``dual_bound``).  For reference the plain path bound at the reachable bound's
prices is printed too.
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))

from optimality_bench import plan_prices  # noqa: E402

from mavplan import bound as B  # noqa: E402
from mavplan.optimize.bcd import run_scheme  # noqa: E402
from mavplan.scenario import load_scenario  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scenario", nargs="?", default=str(ROOT / "missions" / "plane_sitl.yaml"))
    parser.add_argument("--cell", type=float, action="append", help="cell width (m); repeat for several (default: path_bound's grid)")
    parser.add_argument("--bins", type=int, default=72, help="heading bins (360 / bins deg each)")
    parser.add_argument("--scale", type=float, action="append", help="price scalings of the plan's prices (default 1, 0.8, 1.25)")
    parser.add_argument("--no-dual", action="store_true", help="skip the reachable bound's prices")
    parser.add_argument("--dual-only", action="store_true", help="only the reachable bound's prices (no plan prices)")
    parser.add_argument("--target", type=float, help="a throughput target to compare with (plane_sitl's 1.10x: 1287)")
    args = parser.parse_args()
    s = load_scenario(args.scenario)
    cells: list[float | None] = list(args.cell) if args.cell else [None]
    scales = args.scale or [1.0, 0.8, 1.25]
    print(f"{s.name}: U={s.n_uavs} N={s.n_slots} dt={s.slot_s:g} s, v {s.limits.v_min:g}..{s.limits.v_max:g} m/s, "
          f"turn {s.limits.turn_max_deg:g} deg, climb {s.limits.climb_max_deg:g} deg; load average {os.getloadavg()[0]:.2f}",
          flush=True)
    t0 = time.perf_counter()
    plan = run_scheme(s, "joint")
    print(f"plan: {plan.throughput_bits_per_hz:.2f} bit/Hz ({time.perf_counter() - t0:.1f} s)", flush=True)
    own = plan_prices(s, plan.trajectories, plan.schedule)
    t0 = time.perf_counter()
    quality, _ = B.best_quality(s)
    reach, dual = B.dual_bound(quality, s)
    print(f"reachable bound {reach:.2f} ({time.perf_counter() - t0:.1f} s); "
          f"path bound at its prices {B.path_bound(s, dual):.2f}", flush=True)
    tried = ([] if args.dual_only else [(f"plan x {f:g}", own * f) for f in scales]) + \
        ([] if args.no_dual else [("reachable's", dual)])
    print(f"l_min (proven horizontal step) {B._min_horizontal_step(s, 1e-3, 1e-4):.3f} m")
    print("| prices | cell m | bins | heading bound bit/Hz | wall s | CPU s |")
    print("| --- | --- | --- | --- | --- | --- |")
    best = np.inf
    for cell in cells:
        for name, prices in tried:
            w0, c0 = time.perf_counter(), time.process_time()
            value = B.heading_path_bound(s, prices, cell=cell, bins=args.bins)
            best = min(best, value)
            shown = "path_bound's" if cell is None else f"{cell:g}"
            print(f"| {name} | {shown} | {args.bins} | {value:.2f} | {time.perf_counter() - w0:.1f} | "
                  f"{time.process_time() - c0:.1f} |", flush=True)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2
    verdict = "" if args.target is None else (
        f"; target {args.target:g}: " + ("above the bound: proven out of reach" if best < args.target
                                          else "not decided (the bound is above it)"))
    print(f"smallest heading bound {best:.2f} bit/Hz: plan {plan.throughput_bits_per_hz:.2f} is within "
          f"{100 * (1 - plan.throughput_bits_per_hz / best):.1f} % of it{verdict}; peak RSS {peak:.2f} GiB")


if __name__ == "__main__":
    main()
