"""The numbers behind MODEL.md's qualitative claims that the Fig. 9/10 sweeps do not show.

Run by hand from the repository root:  python bench/claims.py
Prints, for Algorithm 1 on missions/paper.yaml:
* with and without angle limits: throughput, largest and summed turn angle,
  largest climb angle (do the angle limits smooth the paths?);
* for Q = (0,0), (30,60), (30,90): throughput and the UAVs' distance to each
  jammer estimate, mean and minimum over the waypoints (does a larger Q push
  the UAVs away?);
* the altitude of every waypoint within 30 m (horizontally) of a ground
  terminal (do the UAVs descend towards h_min over their GTs?).
"""

from __future__ import annotations

import copy
import time
from pathlib import Path

import numpy as np

from mavplan import model
from mavplan.check import check_solution
from mavplan.optimize import optimize
from mavplan.scenario import load_scenario, parse_scenario

PAPER = Path(__file__).resolve().parents[1] / "missions" / "paper.yaml"
NEAR_GT_M = 30.0


def with_j2_radius(scenario, radius: float):
    doc = copy.deepcopy(scenario.document)
    doc["jammers"][1]["radius"] = radius
    return parse_scenario(doc)


def main() -> None:
    base = load_scenario(PAPER)
    cases = {
        "angle 45/45, Q=(30,60)": base,
        "no angle,    Q=(30,60)": base.without_angle_limits(),
        "angle 45/45, Q=(0,0)  ": base.with_radius_scale(0.0),
        "angle 45/45, Q=(30,90)": with_j2_radius(base, 90.0),
    }
    for name, scenario in cases.items():
        start = time.perf_counter()
        solution = optimize(scenario, "joint")
        seconds = time.perf_counter() - start
        feasible = check_solution(solution, scenario).feasible
        q = solution.trajectories
        turn = model.turn_angles_deg(q)
        climb = model.climb_angles_deg(q)
        d = np.linalg.norm(q[:, :, None, :] - scenario.jammer_positions[None, None], axis=-1)  # (U, N+1, J)
        print(f"{name}: {solution.throughput_bits_per_hz:7.2f} bit/Hz  feasible={feasible}  {seconds:5.1f} s")
        print(f"    turn per UAV: max {turn.max(axis=1).round(1).tolist()} deg, sum {turn.sum(axis=1).round(0).tolist()} deg;"
              f" climb max {climb.max(axis=1).round(1).tolist()} deg")
        for j, jn in enumerate(scenario.jammer_names):
            print(f"    distance to {jn} estimate per UAV: mean {d[:, :, j].mean(axis=1).round(1).tolist()} m,"
                  f" min {d[:, :, j].min(axis=1).round(1).tolist()} m")
        for k, gn in enumerate(scenario.gt_names):
            horizontal = np.linalg.norm(q[:, :, :2] - scenario.gt_positions[k, :2], axis=-1)
            z = q[..., 2][horizontal < NEAR_GT_M]
            shown = f"{z.min():.1f}..{z.max():.1f} m" if z.size else "-"
            print(f"    over {gn}: {z.size} waypoints within {NEAR_GT_M:g} m, altitude {shown}")


if __name__ == "__main__":
    main()
