"""How fast the independent checker is on a swarm-size solution (run by hand; prints figures).

    python bench/bench_check.py [--draws 1000] [--repeat 5]

Builds a feasible straight-line solution of missions/swarm.yaml (6 UAVs, 24
GTs, 5 jammers, 120 slots; each UAV takes the nearest free GT per slot, P =
p_mean) and times ``check_solution`` with and without the Monte Carlo.
Target: well under a few seconds for 1000 draws.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from mavplan.check import check_solution, worst_case_rates
from mavplan.model import NO_GT, throughput
from mavplan.scenario import load_scenario
from mavplan.solution import Solution

ROOT = Path(__file__).resolve().parents[1]


def swarm_solution():
    s = load_scenario(ROOT / "missions" / "swarm.yaml")
    f = np.linspace(0.0, 1.0, s.n_slots + 1)[None, :, None]
    q = s.starts[:, None, :] + f * (s.ends - s.starts)[:, None, :]
    schedule = np.full((s.n_slots, s.n_uavs), NO_GT)
    for n in range(s.n_slots):
        taken: set[int] = set()
        for u in range(s.n_uavs):
            k = next(int(k) for k in np.argsort(np.linalg.norm(s.gt_positions - q[u, n + 1], axis=1)) if int(k) not in taken)
            schedule[n, u] = k
            taken.add(k)
    power = np.full((s.n_gts, s.n_slots), s.radio.p_mean_w)
    thr = throughput(worst_case_rates(q, schedule, power, s), s.slot_s)
    sol = Solution(s.name, "no-opt", s.slot_s, list(s.uav_names), q, list(s.gt_names), schedule, power, thr,
                   scenario_document=s.document)
    return s, sol


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=1000)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    s, sol = swarm_solution()
    print(f"swarm: {s.n_uavs} UAVs, {s.n_gts} GTs, {s.n_jammers} jammers, N = {s.n_slots}")
    for draws in (0, args.draws):
        times = []
        for _ in range(args.repeat):
            t0 = time.perf_counter()
            report = check_solution(sol, s, monte_carlo=draws, seed=0)
            times.append(time.perf_counter() - t0)
        line = f"  monte_carlo={draws:5d}: best {min(times) * 1e3:8.1f} ms, median {np.median(times) * 1e3:8.1f} ms; feasible={report.feasible}"
        if report.monte_carlo:
            mc = report.monte_carlo
            line += f"; realized/worst min {mc.min_ratio:.3f} mean {mc.mean_ratio:.3f}, below {mc.below_worst_case}"
        print(line)


if __name__ == "__main__":
    main()
