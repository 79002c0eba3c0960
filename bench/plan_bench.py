"""Benchmark of the optimizer (run by hand; prints figures, asserts nothing).

    python bench/plan_bench.py                      # everything below
    python bench/plan_bench.py --skip-scaling --skip-paper-schemes

Tables:

1. every scenario in ``missions/`` (sweep files aside), Algorithm 1 ("joint"):
   worst-case throughput (bit/Hz), wall and CPU seconds of the solve, SCA
   solves, peak memory of the child process, the independent checker's
   verdict, and the paper's method side by side where a figure for it exists
   (``PAPER_METHOD``: a plain CVXPY port of the paper's algorithm, measured
   outside this repository and quoted, not re-run here) with the ratio;
   then ``mission10min``'s wall time over ``paper``'s, measured in this run
   (target: at most 60x, the growth of U x N); beside each, the upper bound
   of :mod:`mavplan.bound` (``--bound``, default ``reachable``), the gap
   ``1 - plan/bound`` and the bound's seconds; ``--effort thorough`` runs the
   search of :mod:`mavplan.optimize.search` instead of the quick optimizer;
2. the paper's benchmark schemes on ``missions/paper.yaml`` against MODEL.md's
   reference figures;
3. scaling: generated lanes (``scaling_scenario``) over N in {150, 300, 600,
   1200} and U in {2, 4, 8}, at most ``--table-iterations`` BCD iterations;
4. terminals: the same lanes at N = 600, U = 4 with 2, 4, 8 and 16 GTs per
   lane (K = 8 to 64).

Every case runs in a fresh child process (spawn), so its wall time includes
building the CVXPY problems but not importing cvxpy, and its peak memory
(``ru_maxrss``) and CPU time (user + system) are its own.  The machine may be
shared: the load average is printed before and after, and CPU seconds are the
figure to compare across runs when it is loaded.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import resource
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

# The paper's method (S-procedure SDP, penalized scheduling LP, generic power step, one SCA step per BCD
# iteration, CVXPY rebuilt every iteration, Clarabel) on the same scenarios, bit/Hz: MODEL.md's reference
# figures and the plane_sitl run quoted in issue 11.
PAPER_METHOD = {"paper": 49.78, "paper_noangle": 54.1, "paper_noerror": 61.8, "paper_q90": 46.4, "plane_sitl": 1169.6}
PAPER_CASES = [
    ("No opt.", "paper.yaml", "no-opt", {}),
    ("Only Tra.", "paper.yaml", "only-traj", {}),
    ("Joint", "paper.yaml", "joint", {}),
    ("No angle", "paper.yaml", "joint", {"no_angle": True}),
    ("No error (Q=0)", "paper.yaml", "joint", {"radius_scale": 0.0}),
    ("Joint Q=(30,90)", "paper_q90.yaml", "joint", {}),
]
REFERENCE = {"No opt.": 9.17, "Only Tra.": 31.3, "Joint": 49.8, "No angle": 54.1, "No error (Q=0)": 61.8, "Joint Q=(30,90)": 46.4}


def _run_case(queue, kind, arg, scheme, options):
    t_import = time.perf_counter()
    from mavplan.check import check_solution
    from mavplan.optimize.bcd import run_scheme
    from mavplan.scenario import load_scenario

    import_s = time.perf_counter() - t_import
    scenario = load_scenario(ROOT / "missions" / arg) if kind == "file" else scaling_scenario(*arg)
    if options.get("no_angle"):
        scenario = scenario.without_angle_limits()
    if "radius_scale" in options:
        scenario = scenario.with_radius_scale(options["radius_scale"])
    cpu0 = resource.getrusage(resource.RUSAGE_SELF)
    if options.get("effort") == "thorough" and scheme == "joint":
        from mavplan.optimize.search import search

        solution = search(scenario)
    else:
        solution = run_scheme(scenario, scheme, max_iterations=options.get("max_iterations"))
    cpu1 = resource.getrusage(resource.RUSAGE_SELF)
    solver = solution.solver
    from mavplan.bound import throughput_bound

    found = throughput_bound(scenario, options.get("bound", "none"))
    queue.put(
        {
            "throughput": solution.throughput_bits_per_hz,
            "initial": solution.history[0].throughput_bits_per_hz,
            "iterations": len(solution.history) - 1,
            "solves": solver["solves"],
            "wall": solver["wall_seconds"],
            "cpu": (cpu1.ru_utime - cpu0.ru_utime) + (cpu1.ru_stime - cpu0.ru_stime),
            "clarabel": solver["seconds"],
            "peak_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "import_s": import_s,
            "converged": solution.converged,
            "feasible": check_solution(solution, scenario).feasible,  # the independent checker, all of C1-C10
            "statuses": solver["statuses"],
            "links": scenario.n_uavs * scenario.n_slots,
            "bound": found.bits_per_hz if found is not None else None,
            "bound_s": found.seconds if found is not None else None,
        }
    )


def run_case(kind, arg, scheme, options=None) -> dict:
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=_run_case, args=(queue, kind, arg, scheme, options or {}))
    proc.start()
    result = queue.get()
    proc.join()
    return result


def scaling_scenario(n_slots: int, n_uavs: int, gts_per_lane: int = 2):
    """U parallel west-east lanes 300 m apart, ``gts_per_lane`` GTs along each lane (alternately 80 m north and
    south of it), 2 jammers, 0.5 s slots, paper's radio and limits."""
    from mavplan.scenario import parse_scenario

    slot = 0.5
    horizon = n_slots * slot
    length = 20.0 * horizon  # 20 m/s straight-line speed
    lanes = [300.0 * (i - (n_uavs - 1) / 2) for i in range(n_uavs)]
    gts = []
    for y in lanes:
        for j in range(gts_per_lane):
            side = 80.0 if j % 2 == 0 else -80.0
            gts.append({"name": f"gt{len(gts) + 1}", "position": [length * (j + 1) / (gts_per_lane + 1), y + side, 0.0]})
    doc = {
        "version": 1,
        "name": f"scale-N{n_slots}-U{n_uavs}-K{n_uavs * gts_per_lane}",
        "time": {"horizon": horizon, "slot": slot},
        "limits": {"v_max": 60.0, "v_min": 0.0, "h_min": 100.0, "h_max": 200.0, "d_min": 10.0, "turn_max_deg": 45.0, "climb_max_deg": 45.0},
        "radio": {"p_mean": 0.2, "p_peak": 0.5, "noise_dbm_per_hz": -169.0, "beta0_db": -30.0},
        "uavs": [{"name": f"uav{i + 1}", "start": [0.0, y, 200.0], "end": [length, y, 200.0]} for i, y in enumerate(lanes)],
        "ground_terminals": gts,
        "jammers": [
            {"name": "j1", "position": [length / 2, lanes[0] - 150.0, 0.0], "radius": 30.0, "power": 0.4},
            {"name": "j2", "position": [length / 2, lanes[-1] + 150.0, 0.0], "radius": 60.0, "power": 0.4},
        ],
        "solver": {"tolerance": 1e-3, "max_iterations": 30, "sca_steps": 2},
    }
    return parse_scenario(doc, source="bench")


def mission_files() -> list[Path]:
    """Scenario files of missions/ (sweep specifications, which have a ``sweep`` key, left out)."""
    import yaml

    out = []
    for path in sorted((ROOT / "missions").glob("*.yaml")):
        doc = yaml.safe_load(path.read_text())
        if isinstance(doc, dict) and "sweep" not in doc and "uavs" in doc:
            out.append(path)
    return out


def _load() -> str:
    one, five, fifteen = os.getloadavg()
    return f"load average {one:.2f} {five:.2f} {fifteen:.2f} on {os.cpu_count()} cores"


def _gap(r: dict) -> str:
    """The bound, the gap ``1 - plan/bound`` and the bound's seconds, or dashes when none was computed."""
    if r.get("bound") is None:
        return f"{'-':>10s} {'-':>6s} {'-':>6s}"
    return f"{r['bound']:10.2f} {100 * (1 - r['throughput'] / r['bound']):5.1f}% {r['bound_s']:6.2f}"


def _flag(value: bool) -> str:
    return "yes" if value else "NO"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-missions", action="store_true")
    parser.add_argument("--skip-paper-schemes", action="store_true")
    parser.add_argument("--skip-scaling", action="store_true")
    parser.add_argument("--skip-terminals", action="store_true", help="skip the table over the number of ground terminals")
    parser.add_argument("--only", nargs="*", help="scenario names of missions/ to run (default: all)")
    parser.add_argument("--table-iterations", type=int, default=2, help="BCD iteration cap for the scaling table")
    parser.add_argument("--bound", default="reachable", choices=["auto", "reachable", "path", "none"],
                        help="upper bound beside each mission and paper case (gap = 1 - plan/bound)")
    parser.add_argument("--effort", default="quick", choices=["quick", "thorough"], help="the missions table's optimizer")
    args = parser.parse_args()
    print(_load())
    if not args.skip_missions:
        print("\nmissions/ (joint; ref = the paper's method, quoted; wall/CPU s of the solve, peak MiB of the child)")
        print(f"effort {args.effort}; bound {args.bound} (gap = 1 - plan/bound; s = the bound's seconds)")
        print(f"{'scenario':14s} {'U*N':>6s} {'bit/Hz':>10s} {'ref':>8s} {'ratio':>6s} {'iters':>5s} {'solves':>6s} "
              f"{'wall s':>7s} {'CPU s':>7s} {'peak MiB':>8s} conv feas {'bound':>10s} {'gap':>6s} {'s':>6s}")
        walls = {}
        for path in mission_files():
            name = path.stem
            if args.only and name not in args.only:
                continue
            r = run_case("file", path.name, "joint", {"bound": args.bound, "effort": args.effort})
            walls[name] = r
            ref = PAPER_METHOD.get(name)
            ref_s = f"{ref:8.2f}" if ref else f"{'-':>8s}"
            ratio = f"{r['throughput'] / ref:6.3f}" if ref else f"{'-':>6s}"
            print(
                f"{name:14s} {r['links']:6d} {r['throughput']:10.2f} {ref_s} {ratio} {r['iterations']:5d} {r['solves']:6d} "
                f"{r['wall']:7.2f} {r['cpu']:7.2f} {r['peak_mib']:8.0f} {_flag(r['converged']):>4s} {_flag(r['feasible']):>4s}"
                f" {_gap(r)}",
                flush=True,
            )
        if "mission10min" in walls and "paper" in walls:
            big, small = walls["mission10min"], walls["paper"]
            print(f"mission10min / paper in this run: wall {big['wall'] / small['wall']:.1f}x, CPU {big['cpu'] / small['cpu']:.1f}x "
                  f"(U x N grows {big['links'] / small['links']:.0f}x; target at most 60x)")
        print(_load())
    if not args.skip_paper_schemes:
        print("\nmissions/paper.yaml schemes (ref = MODEL.md's figures for the paper's method)")
        print(f"{'case':18s} {'bit/Hz':>8s} {'ref':>6s} {'ratio':>6s} {'iters':>5s} {'solves':>6s} {'wall s':>7s} {'CPU s':>6s} conv feas"
              f" {'bound':>10s} {'gap':>6s} {'s':>6s}")
        for name, path, scheme, options in PAPER_CASES:
            r = run_case("file", path, scheme, {**options, "bound": args.bound})
            print(
                f"{name:18s} {r['throughput']:8.3f} {REFERENCE[name]:6.2f} {r['throughput'] / REFERENCE[name]:6.3f} {r['iterations']:5d} "
                f"{r['solves']:6d} {r['wall']:7.2f} {r['cpu']:6.2f} {_flag(r['converged']):>4s} {_flag(r['feasible']):>4s}"
                f" {_gap(r)}",
                flush=True,
            )
        print(f"(importing cvxpy + mavplan in a fresh process: {r['import_s']:.2f} s, not in wall)")
    if not args.skip_scaling:
        print(f"\nscaling (generated lanes, joint, at most {args.table_iterations} BCD iterations)")
        # above 2000 UAV-slots a solve is one UAV's (mavplan.optimize.blocks): CPU per iteration is the figure to compare
        print(f"{'N':>5s} {'U':>2s} {'U*N':>6s} {'iters':>5s} {'solves':>6s} {'wall s':>7s} {'CPU s':>7s} {'CPU/iter':>8s} "
              f"{'CPU/(iter*UN) us':>16s} {'peak MiB':>8s} {'bit/Hz':>17s} feas")
        for n_uavs in (2, 4, 8):
            for n_slots in (150, 300, 600, 1200):
                r = run_case("gen", (n_slots, n_uavs), "joint", {"max_iterations": args.table_iterations})
                per = r["cpu"] / max(r["iterations"], 1)
                print(
                    f"{n_slots:5d} {n_uavs:2d} {r['links']:6d} {r['iterations']:5d} {r['solves']:6d} {r['wall']:7.2f} {r['cpu']:7.2f} "
                    f"{per:8.3f} {1e6 * per / r['links']:16.1f} {r['peak_mib']:8.0f} {r['initial']:8.1f}->{r['throughput']:8.1f} "
                    f"{_flag(r['feasible']):>4s}",
                    flush=True,
                )
        print(_load())
    if not args.skip_terminals:
        print(f"\nterminals (generated lanes, N = 600, U = 4, K = 4 x GTs per lane, at most {args.table_iterations} BCD iterations)")
        print(f"{'K':>4s} {'iters':>5s} {'solves':>6s} {'wall s':>7s} {'CPU s':>7s} {'CPU/iter':>8s} {'peak MiB':>8s} {'bit/Hz':>17s} feas")
        for per_lane in (2, 4, 8, 16):
            r = run_case("gen", (600, 4, per_lane), "joint", {"max_iterations": args.table_iterations})
            per = r["cpu"] / max(r["iterations"], 1)
            print(
                f"{4 * per_lane:4d} {r['iterations']:5d} {r['solves']:6d} {r['wall']:7.2f} {r['cpu']:7.2f} {per:8.3f} {r['peak_mib']:8.0f} "
                f"{r['initial']:8.1f}->{r['throughput']:8.1f} {_flag(r['feasible']):>4s}",
                flush=True,
            )
        print(_load())


if __name__ == "__main__":
    main()
