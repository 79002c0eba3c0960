"""Algorithm 1 (block coordinate descent) and its benchmark schemes (MODEL.md).

Each BCD iteration runs the trajectory block (several SCA steps), then the
joint schedule-and-power block; every block keeps its input when it cannot
improve the true objective, so the recorded history is monotone.  Iteration 0
is the initial point.  Convergence: the relative rise of the true objective
falls below ``scenario.solver.tolerance``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mavplan.errors import JobError
from mavplan.optimize.feasibility import link_quality, true_throughput
from mavplan.optimize.init import InitialPoint, initial_point, loiter_starts, visit_starts
from mavplan.optimize.schedule import schedule_and_power
from mavplan.optimize.trajectory import TRUST_INITIAL_M, TrajectoryProblem
from mavplan.scenario import Scenario
from mavplan.solution import IterationRecord, Solution

# In the joint scheme the trajectory step optimizes for the previous iteration's schedule and
# powers; after a few SCA steps those weights are stale and further steps steer towards a worse
# local optimum.  Measured on missions/paper.yaml (bit/Hz, joint / no angle): 1 step 53.3 / 53.7,
# 2: 54.1 / 54.1, 3: 54.2 / 54.2, 5: 54.1 / 54.1, 10: 53.9 / 53.9.  scenario.solver.sca_steps stays the cap.
JOINT_SCA_STEPS = 3
# Above MULTISTART_MAX_LINKS links a fixed wing's SCA steps are each bounded by the surrogates'
# geometry, so every step gains about as much as the last, and the schedule and powers (milliseconds per
# slot) are refreshed after every step.  Measured on missions/mission10min.yaml (bit/Hz after SCA solves):
# 3 steps per iteration 19535.5 after 39 solves (14 iterations); 1 step: 18441 after 14, 19145 after 20,
# 19538 after 30.
LARGE_JOINT_SCA_STEPS = 1
# A one-step iteration whose step the true objective or constraints rejected changes nothing but the trust
# region (now a quarter): up to this many such iterations in a row do not count as convergence.
ONE_STEP_RETRIES = 3


# Fixed wings (v_min > 0): the optimum flies over or circles near its terminals, which SCA cannot reach
# from the straight line (every step is local).  Up to this many links (U * N) the joint scheme
# also starts from the pursuit path and the LOITER_STARTS best-scored loiter placements of
# mavplan.optimize.init and keeps the best plan on the true objective.  Measured on
# missions/plane_sitl.yaml (bit/Hz): straight 1189.6, pursuit 1214.3; loiter polygon beside
# (uav1, uav2) = (gt1, gt4) 1215.6 (loiter_path's own pick), (gt3, gt6) 1250.6, (gt3, gt4) 1259.3,
# (gt1, gt6) 1209.9, (gt2, gt4) 1194.7, (gt2, gt6) 1185.9, (gt3, gt5) 1137.6, (gt1, gt5) 1092.3,
# (gt2, gt5) 1074.3; the two best runs are the two best scores (729 and 725 of 520..729).
MULTISTART_MAX_LINKS = 2000
LOITER_STARTS = 2
VISIT_STARTS = 1


@dataclass
class _Run:
    q: np.ndarray
    schedule: np.ndarray
    power: np.ndarray
    value: float
    history: list[IterationRecord]
    notes: list[str]
    converged: bool


def run_scheme(
    s: Scenario,
    scheme: str,
    on_iteration: Callable[[IterationRecord], None] | None = None,
    max_iterations: int | None = None,
) -> Solution:
    """Plan ``s`` with ``scheme`` ("joint": Algorithm 1; "only-traj": trajectory only; "no-opt": the initial point)."""
    t_start = time.perf_counter()
    start = initial_point(s)
    problem = TrajectoryProblem(s) if scheme != "no-opt" else None
    large = s.n_uavs * s.n_slots > MULTISTART_MAX_LINKS
    if scheme == "joint" and large and s.limits.v_min > 0:
        start = _better_start(s, start)
    best = _run_from(s, scheme, start, problem, on_iteration, max_iterations, t_start)
    if scheme == "joint" and problem is not None and not large:
        tried = [f"straight {best.value:.4g}"]
        for kind, other_start in _alternative_starts(s):
            problem.trust_m = TRUST_INITIAL_M
            other = _run_from(s, scheme, other_start, problem, on_iteration, max_iterations, t_start)
            tried.append(f"{kind} {other.value:.4g}")
            if other.value > best.value:
                best = other
        if len(tried) > 1:
            best.notes.append("starts tried (bit/Hz): " + ", ".join(tried) + "; the best is kept")
    q, schedule, power = best.q, best.schedule, best.power
    history, notes, converged = best.history, best.notes, best.converged
    if problem is not None:
        failed = problem.stats.failed_solves
        if failed:
            statuses = ", ".join(f"{k} x{n}" for k, n in sorted(problem.stats.statuses.items()))
            notes.append(f"{failed} of {problem.stats.solves} SCA solves failed ({statuses}); each kept the previous feasible iterate")
    wall = time.perf_counter() - t_start
    stats = problem.stats if problem is not None else None
    solver = {
        "name": "CLARABEL",
        "seconds": stats.solver_seconds if stats else 0.0,
        "solves": stats.solves if stats else 0,
        "wall_seconds": wall,
        "call_seconds": stats.call_seconds if stats else 0.0,
        "setup_seconds": stats.setup_seconds if stats else 0.0,
        "statuses": dict(stats.statuses) if stats else {},
        "first_solve_seconds": stats.call_times[0] if stats and stats.call_times else 0.0,
        "first_solve_solver_seconds": stats.solver_times[0] if stats and stats.solver_times else 0.0,
    }
    final = true_throughput(s, q, schedule, power)
    return Solution(
        scenario_name=s.name,
        scheme=scheme,
        slot_s=s.slot_s,
        uav_names=list(s.uav_names),
        trajectories=q,
        gt_names=list(s.gt_names),
        schedule=np.asarray(schedule, dtype=int),
        power_w=np.asarray(power, dtype=float),
        throughput_bits_per_hz=final,
        history=history,
        solver=solver,
        scenario_document=s.document,
        notes=notes,
        converged=converged,
    )


def _better_start(s: Scenario, straight: InitialPoint) -> InitialPoint:
    """For a large fixed-wing problem (one start only): the loiter start when it is better on the true objective.

    Measured on missions/mission10min.yaml: straight start 6724 bit/Hz, 15651 after 4 SCA solves and 19535
    after 39; loiter start 10043, 19500 after 4 solves.
    """
    try:
        loiter = initial_point(s, loiter_at_gts=True)
    except JobError:
        return straight
    if not any("ground terminals" in note for note in loiter.notes):
        return straight
    value = true_throughput(s, loiter.trajectories, loiter.schedule, loiter.power_w)
    if value > true_throughput(s, straight.trajectories, straight.schedule, straight.power_w):
        loiter.notes.append(f"the loiter start ({value:.6g} bit/Hz) is kept: better than the straight lines")
        return loiter
    return straight


def _alternative_starts(s: Scenario) -> list[tuple[str, InitialPoint]]:
    """The other starts of the joint scheme: loiter and pursuit paths for fixed wings, visit paths for rotary wings."""
    out: list[tuple[str, InitialPoint]] = []
    if s.limits.v_min > 0:
        try:
            pursuit = initial_point(s, loiter_at_gts="pursuit")
            if any("ground terminals" in note for note in pursuit.notes):  # else no UAV got the alternative path
                out.append(("pursuit", pursuit))
        except JobError:
            pass
        out += [("loiter", start) for _, start in loiter_starts(s, LOITER_STARTS)]
    else:
        out += [("visit", start) for _, start in visit_starts(s, VISIT_STARTS)]
    return out


def _run_from(
    s: Scenario,
    scheme: str,
    start: InitialPoint,
    problem: TrajectoryProblem | None,
    on_iteration: Callable[[IterationRecord], None] | None,
    max_iterations: int | None,
    t_start: float,
) -> _Run:
    """Algorithm 1 (or the benchmark scheme) from ``start``; the history's seconds count from ``t_start``."""
    q, schedule, power = start.trajectories, start.schedule, start.power_w
    value = true_throughput(s, q, schedule, power)
    history = [IterationRecord(0, value, time.perf_counter() - t_start, None, 0)]
    if on_iteration:
        on_iteration(history[0])
    notes = list(start.notes)
    converged = True
    if problem is not None:
        converged = False
        stalled = None
        change = 0.0
        retries = 0
        limit = s.solver.max_iterations if max_iterations is None else max_iterations
        for it in range(1, limit + 1):
            previous = value
            failed_before = problem.stats.failed_solves

            def objective(traj, schedule=schedule, power=power):
                return true_throughput(s, traj, schedule, power)

            joint_steps = JOINT_SCA_STEPS if s.n_uavs * s.n_slots <= MULTISTART_MAX_LINKS else LARGE_JOINT_SCA_STEPS
            steps_cap = s.solver.sca_steps if scheme != "joint" else min(s.solver.sca_steps, joint_steps)
            q, value, taken = problem.improve(q, schedule, power, objective, steps_cap, s.solver.tolerance)
            if scheme == "joint":
                update = schedule_and_power(
                    link_quality(s, q), schedule, power, s.radio.p_peak_w, s.radio.p_mean_w, s.slot_s
                )
                if update.throughput >= value:
                    schedule, power, value = update.schedule, update.power_w, update.throughput
            change = (value - previous) / max(abs(previous), 1e-12)
            record = IterationRecord(it, value, time.perf_counter() - t_start, change, taken)
            history.append(record)
            if on_iteration:
                on_iteration(record)
            rejected = taken == 1 and problem.stats.steps and problem.stats.steps[-1][3] in ("worse", "infeasible")
            if change < s.solver.tolerance and rejected and retries < ONE_STEP_RETRIES:
                retries += 1  # a one-step iteration whose step was rejected: the trust region shrank, try again
                continue
            retries = 0
            if change < s.solver.tolerance:
                if taken and problem.stats.failed_solves - failed_before == taken and value == previous:
                    stalled = it  # no progress because the solver failed, not because the plan converged
                else:
                    converged = True
                break
        if stalled is not None:
            notes.append(f"stopped at BCD iteration {stalled}: every SCA solve of it failed; the last feasible iterate is kept")
        elif not converged:
            notes.append(f"stopped after {limit} BCD iterations; the last relative change was {change:.2e} (tolerance {s.solver.tolerance:g})")
        if scheme == "only-traj":
            notes.append("only-traj: trajectories optimized; the initial association and P = p_mean kept")
    else:
        notes.append("no-opt: the initial trajectories, association and P = p_mean, not optimized")
    return _Run(q, schedule, power, value, history, notes, converged)
