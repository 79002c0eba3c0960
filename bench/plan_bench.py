"""Benchmark of the optimizer (run by hand; prints figures, asserts nothing).

    python bench/plan_bench.py                  # paper.yaml schemes, swarm.yaml, scaling table
    python bench/plan_bench.py --skip-swarm --skip-scaling

Every case runs in a fresh child process, so its wall time includes building
the CVXPY problem and compiling it (but not importing cvxpy, which is reported
separately), and its peak memory (ru_maxrss of the child) is its own.

Figures per case: wall s (the solve, from the initial point to the returned
Solution), BCD iterations, SCA solves, the solver's share of wall time after
the first solve (the first includes CVXPY's compilation), peak memory, and the
true worst-case throughput.  The machine is shared: the load average is printed.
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
    if kind == "file":
        scenario = load_scenario(ROOT / "missions" / arg)
    else:
        scenario = scaling_scenario(*arg)
    if options.get("no_angle"):
        scenario = scenario.without_angle_limits()
    if "radius_scale" in options:
        scenario = scenario.with_radius_scale(options["radius_scale"])
    solution = run_scheme(scenario, scheme, max_iterations=options.get("max_iterations"))
    solver = solution.solver
    wall = solver["wall_seconds"]
    first = solver["first_solve_seconds"]
    # the first solve ends at roughly setup + first call after the initial point; share over the rest
    after_wall = max(wall - solver["setup_seconds"] - first, 1e-9)
    after_solver = solver["seconds"] - solver["first_solve_solver_seconds"]
    queue.put(
        {
            "throughput": solution.throughput_bits_per_hz,
            "initial": solution.history[0].throughput_bits_per_hz,
            "iterations": len(solution.history) - 1,
            "solves": solver["solves"],
            "wall": wall,
            "first": first,
            "share": after_solver / after_wall if solver["solves"] > 1 else float("nan"),
            "peak_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
            "import_s": import_s,
            "converged": solution.converged,
            "feasible": check_solution(solution, scenario).feasible,  # the independent checker, all of C1-C10
            "statuses": solver["statuses"],
            "links": scenario.n_uavs * scenario.n_slots,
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


def scaling_scenario(n_slots: int, n_uavs: int):
    """U parallel west-east lanes 300 m apart, 2 GTs per lane, 2 jammers, 0.5 s slots, paper's radio and limits."""
    from mavplan.scenario import parse_scenario

    slot = 0.5
    horizon = n_slots * slot
    length = 20.0 * horizon  # 20 m/s straight-line speed
    lanes = [300.0 * (i - (n_uavs - 1) / 2) for i in range(n_uavs)]
    gts = []
    for i, y in enumerate(lanes):
        gts.append({"name": f"gt{2 * i + 1}", "position": [length / 3, y + 80.0, 0.0]})
        gts.append({"name": f"gt{2 * i + 2}", "position": [2 * length / 3, y - 80.0, 0.0]})
    doc = {
        "version": 1,
        "name": f"scale-N{n_slots}-U{n_uavs}",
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--skip-paper", action="store_true")
    parser.add_argument("--skip-swarm", action="store_true")
    parser.add_argument("--skip-scaling", action="store_true")
    parser.add_argument("--table-iterations", type=int, default=2, help="BCD iteration cap for the scaling table")
    args = parser.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f} {os.getloadavg()[1]:.2f} {os.getloadavg()[2]:.2f} on {os.cpu_count()} cores")
    header = f"{'case':18s} {'bit/Hz':>8s} {'ref':>6s} {'iters':>5s} {'solves':>6s} {'wall s':>7s} {'1st s':>6s} {'share':>6s} {'peak MiB':>8s} conv feas"
    if not args.skip_paper:
        print("\nmissions/paper.yaml (share = solver time / wall time after the first solve)")
        print(header)
        for name, path, scheme, options in PAPER_CASES:
            r = run_case("file", path, scheme, options)
            print(
                f"{name:18s} {r['throughput']:8.3f} {REFERENCE[name]:6.2f} {r['iterations']:5d} {r['solves']:6d} {r['wall']:7.2f} "
                f"{r['first']:6.2f} {r['share']:6.2f} {r['peak_mib']:8.0f} {str(r['converged'])[0]:>4s} {str(r['feasible'])[0]:>4s}"
            )
        print(f"(importing cvxpy + mavplan in a fresh process: {r['import_s']:.2f} s, not in wall)")
    if not args.skip_swarm:
        print("\nmissions/swarm.yaml")
        print(header)
        r = run_case("file", "swarm.yaml", "joint")
        print(
            f"{'swarm Joint':18s} {r['throughput']:8.1f} {'-':>6s} {r['iterations']:5d} {r['solves']:6d} {r['wall']:7.2f} "
            f"{r['first']:6.2f} {r['share']:6.2f} {r['peak_mib']:8.0f} {str(r['converged'])[0]:>4s} {str(r['feasible'])[0]:>4s}"
            f"   statuses {r['statuses']}"
        )
    if not args.skip_scaling:
        print(f"\nscaling (generated lanes, Joint, at most {args.table_iterations} BCD iterations x 2 SCA steps each)")
        print(f"{'N':>4s} {'U':>2s} {'U*N':>5s} {'solves':>6s} {'wall s':>7s} {'1st s':>6s} {'later/solve s':>13s} {'share':>6s} {'peak MiB':>8s} {'bit/Hz':>16s}")
        for n_uavs in (2, 4, 8):
            for n_slots in (40, 80, 160, 320):
                r = run_case("gen", (n_slots, n_uavs), "joint", {"max_iterations": args.table_iterations})
                later = (r["wall"] - r["first"]) / max(r["solves"] - 1, 1)
                print(
                    f"{n_slots:4d} {n_uavs:2d} {r['links']:5d} {r['solves']:6d} {r['wall']:7.2f} {r['first']:6.2f} {later:13.2f} "
                    f"{r['share']:6.2f} {r['peak_mib']:8.0f} {r['initial']:7.1f}->{r['throughput']:7.1f}",
                    flush=True,
                )


if __name__ == "__main__":
    main()
