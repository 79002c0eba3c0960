"""Benchmark of the initial point's feasibility restoration (run by hand; prints figures, asserts nothing).

    python bench/restore_bench.py            # restoration figures, then a whole plan of each feasible case
    python bench/restore_bench.py --no-plan  # restoration figures only

Cases are variants of ``missions/crossing.yaml`` (fixed wings, 14-28 m/s, turns <= 20 deg per
2 s slot, climbs <= 8 deg, d_min 40 m) where the vertical tents cannot make the start feasible,
and one where no feasible start exists.  Per case: the phase-1 SCA steps (convex solves) and
the accepted ones, wall and CPU seconds of the restoration alone (cvxpy imported beforehand),
the largest waypoint move (m), the violation before (m, of the margined targets), whether the
true constraints hold after; then Algorithm 1 from it through ``optimize``: worst-case
throughput (bit/Hz) and the independent checker's verdict.  The machine may be shared: the load
average is printed; CPU seconds are the figure to compare when it is loaded.
"""

from __future__ import annotations

import argparse
import copy
import os
import sys
import time
from pathlib import Path

import numpy as np
import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mavplan.errors import JobError  # noqa: E402
from mavplan.optimize.feasibility import constraint_violations  # noqa: E402
from mavplan.optimize.init import separate_paths, single_uav_path  # noqa: E402
from mavplan.optimize.restore import restore_feasibility  # noqa: E402
from mavplan.scenario import Scenario, load_scenario, parse_scenario  # noqa: E402

BASE = yaml.safe_load((ROOT / "missions" / "crossing.yaml").read_text())


def _variant(name: str, limits: dict | None = None, uavs: list | None = None, jammers: list | None = None) -> Scenario:
    doc = copy.deepcopy(BASE)
    doc["name"] = name
    doc["limits"].update(limits or {})
    if uavs is not None:
        doc["uavs"] = uavs
    if jammers is not None:
        doc["jammers"] = jammers
    return parse_scenario(doc, source=name)


def _star(n: int, radius: float = 1000.0, z: float = 120.0) -> list[dict]:
    angles = np.radians(np.arange(n) * 360.0 / n + 10.0)
    return [
        {"name": f"uav{i + 1}", "start": [float(radius * np.cos(a)), float(radius * np.sin(a)), z],
         "end": [float(-radius * np.cos(a)), float(-radius * np.sin(a)), z]}
        for i, a in enumerate(angles)
    ]


FLAT = {"h_min": 120.0, "h_max": 120.0}


def cases() -> list[tuple[str, Scenario]]:
    return [
        ("crossing_flat.yaml (band 20 m)", load_scenario(ROOT / "missions" / "crossing_flat.yaml")),
        ("crossing, h_min = h_max", _variant("flat", FLAT)),
        ("crossing, climbs <= 0.3 deg", _variant("climb03", {"climb_max_deg": 0.3})),
        ("head-on, h_min = h_max", _variant("headon", FLAT, [
            {"name": "uav1", "start": [-1000, 0, 120], "end": [1000, 0, 120]},
            {"name": "uav2", "start": [1000, 0, 120], "end": [-1000, 0, 120]}])),
        ("crossing over a jammer, h_min = h_max", _variant("jammer", FLAT, jammers=[
            {"name": "j1", "position": [0, 0, 0], "radius": 110, "power": 0.4}])),
        ("3 converging, h_min = h_max", _variant("star3", FLAT, _star(3))),
        ("4 converging, h_min = h_max", _variant("star4", FLAT, _star(4))),
        ("8 converging, h_min = h_max", _variant("star8", FLAT, _star(8))),
        ("head-on, no room (infeasible)", _variant("noroom", {**FLAT, "v_max": 1000.5 / 120.0, "v_min": 5.0}, [
            {"name": "uav1", "start": [-500, 0, 120], "end": [500, 0, 120]},
            {"name": "uav2", "start": [500, 0, 120], "end": [-500, 0, 120]}])),
    ]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--no-plan", action="store_true", help="restoration figures only")
    args = parser.parse_args()
    import cvxpy  # noqa: F401  (imported here so that the first case does not pay for it)

    print(f"load average {os.getloadavg()[0]:.1f}")
    print("| case | U x N | steps | accepted | wall s | CPU s | max move m | violation before m | feasible | bit/Hz | checker |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for label, s in cases():
        paths = np.array([single_uav_path(s, u)[0] for u in range(s.n_uavs)])
        try:
            separate_paths(s, paths)
            tents = "tents fit"
        except JobError:
            tents = ""
        c0, t0 = time.process_time(), time.perf_counter()
        try:
            fixed = restore_feasibility(s, paths)
        except JobError as exc:
            wall, cpu = time.perf_counter() - t0, time.process_time() - c0
            print(f"| {label} | {s.n_uavs} x {s.n_slots} | - | - | {wall:.2f} | {cpu:.2f} | - | - | no: {str(exc)[:90]}... | - | - |")
            continue
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        ok = not constraint_violations(s, fixed.trajectories)
        value = verdict = "-"
        if not args.no_plan and ok:
            from mavplan.check import check_solution
            from mavplan.optimize import optimize

            solution = optimize(s, "joint")
            value = f"{solution.throughput_bits_per_hz:.2f}"
            verdict = "feasible" if check_solution(solution, s).feasible else "INFEASIBLE"
        move = float(np.abs(fixed.trajectories - paths).max())
        note = f" ({tents})" if tents else ""
        print(f"| {label}{note} | {s.n_uavs} x {s.n_slots} | {fixed.steps} | {fixed.accepted} | {wall:.2f} | {cpu:.2f} | "
              f"{move:.1f} | {fixed.violation_before:.1f} | {'yes' if ok else 'no'} | {value} | {verdict} |")
    print(f"load average {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
