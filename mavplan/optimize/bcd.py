"""Algorithm 1 (block coordinate descent) and its benchmark schemes (MODEL.md).

Each BCD iteration runs the trajectory block (several SCA steps), then the
joint schedule-and-power block; every block keeps its input when it cannot
improve the true objective, so the recorded history is monotone.  Iteration 0
is the initial point.  Convergence: the relative rise of the true objective
falls below ``scenario.solver.tolerance``.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from mavplan.errors import JobError
from mavplan.optimize.blocks import BlockTrajectory, uav_blocks
from mavplan.optimize.feasibility import link_quality, true_throughput
from mavplan.optimize.init import InitialPoint, initial_point, loiter_starts, visit_starts
from mavplan.optimize.schedule import schedule_and_power
from mavplan.optimize.trajectory import SolverStats, TrajectoryProblem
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
# The starts race: all advance one BCD iteration at a time, and after round r a start more than
# RACE_MARGIN / r below the leader (relative, true objective) is dropped; the survivors run to
# convergence.  Measured (bit/Hz after 1 / 2 iterations, final): on missions/paper.yaml the straight start
# is at 33.7 / 50.3 (final 54.1) while the two visit starts are at 58.1 and 58.0 after one (final 58.1 and
# 58.2): dropped after one round, 33 SCA solves become 13, the same plan.  On swarm.yaml the start that
# wins (1438 after one round, final 1783.6) is 6.6 % behind the pursuit start after one (1540, final
# below 1700): a 5 % margin lost it (1780.6), 10 % keeps it (89 solves become 73).  With 10 % every
# scenario of missions/ keeps the plan it had when every start ran to the end.
RACE_MARGIN = 0.10


def run_scheme(
    s: Scenario,
    scheme: str,
    on_iteration: Callable[[IterationRecord], None] | None = None,
    max_iterations: int | None = None,
) -> Solution:
    """Plan ``s`` with ``scheme`` ("joint": Algorithm 1; "only-traj": trajectory only; "no-opt": the initial point)."""
    t_start = time.perf_counter()
    s = s.for_planning()  # vehicle.separation_margin on top of d_min; the solution keeps the user's document
    start = initial_point(s)
    large = s.n_uavs * s.n_slots > MULTISTART_MAX_LINKS
    if scheme == "joint" and large and s.limits.v_min > 0:
        start = _better_start(s, start)
    limit = s.solver.max_iterations if max_iterations is None else max_iterations
    with ThreadPoolExecutor(_cores()) as pool:
        problem: TrajectoryProblem | BlockTrajectory | None = None  # the straight start's; each start has its own
        if scheme != "no-opt":
            blocks = uav_blocks(s) if large else []
            problem = BlockTrajectory(s, blocks, pool) if len(blocks) > 1 else TrajectoryProblem(s)
        runs = [_Descent(s, scheme, "straight", start, problem, t_start)]
        if scheme == "joint" and problem is not None and not large:
            first_round = pool.submit(runs[0].advance, limit)  # while the other starts are built and scored
            alternatives = _alternative_starts(s)
            kinds = [kind for kind, _ in alternatives]
            for i, (kind, other) in enumerate(alternatives):
                label = f"{kind}{kinds[: i + 1].count(kind)}" if kinds.count(kind) > 1 else kind
                runs.append(_Descent(s, scheme, label, other, TrajectoryProblem(s), t_start))
            first_round.result()
        best = _race(runs, limit, on_iteration, pool)
    if isinstance(problem, BlockTrajectory):
        best.notes.append(f"trajectory step per UAV ({len(problem.blocks)} blocks), solved {min(_cores(), len(problem.blocks))} "
                          "at a time with the separation between UAVs kept exact")
    if len(runs) > 1:
        tried = ", ".join(f"{r.kind} {r.value:.4g}" + ("" if r.done else f" (dropped after {r.iteration})") for r in runs)
        best.notes.append(f"starts tried (bit/Hz): {tried}; the best is kept")
    q, schedule, power = best.q, best.schedule, best.power
    history, notes, converged = best.history, best.notes, best.converged
    stats = SolverStats.combined([run.problem.stats for run in runs if run.problem is not None]) if problem is not None else None
    if stats is not None and stats.failed_solves:
        statuses = ", ".join(f"{k} x{n}" for k, n in sorted(stats.statuses.items()))
        notes.append(f"{stats.failed_solves} of {stats.solves} SCA solves failed ({statuses}); each kept the previous feasible iterate")
    wall = time.perf_counter() - t_start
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


def _race(
    runs: list[_Descent],
    limit: int,
    on_iteration: Callable[[IterationRecord], None] | None = None,
    pool: ThreadPoolExecutor | None = None,
) -> _Descent:
    """Advance the starts in rounds of one BCD iteration, dropping the laggards (RACE_MARGIN); the best finished run.

    Round ``r`` brings every run still in the race to iteration ``r`` (one that is there already waits).
    With a ``pool`` (one thread per core) the starts of a round run in parallel: Clarabel releases
    the GIL while it solves, and each start has its own trajectory problem, so the result does not
    depend on the threads.  ``on_iteration`` gets every record, each round's in the order of ``runs``.
    """
    for run in runs:
        _report(run, 0, on_iteration)
    alive = list(runs)
    for round_ in range(1, limit + 1):
        seen = [len(run.history) for run in alive]
        behind = [run for run in alive if run.iteration < round_]
        if pool is not None and len(behind) > 1:
            list(pool.map(lambda run: run.advance(limit), behind))
        else:
            for run in behind:
                run.advance(limit)
        for run, before in zip(alive, seen, strict=True):
            _report(run, before, on_iteration)
        alive = _survivors(runs, alive, round_)
        if not alive:
            break
    for run in alive:  # the iteration limit ends a run too
        run.finish(limit)
    return max((run for run in runs if run.done), key=lambda run: run.value)


def _survivors(runs: list[_Descent], alive: list[_Descent], round_: int) -> list[_Descent]:
    """The runs of ``alive`` still to advance after round ``round_``: not done, and within the race's margin of the leader."""
    leader = max(run.value for run in runs if run.done or run in alive)
    margin = RACE_MARGIN / round_
    return [run for run in alive if not run.done and (len(alive) == 1 or run.value >= leader - margin * abs(leader))]


def _report(run: _Descent, first: int, on_iteration: Callable[[IterationRecord], None] | None) -> None:
    """Hand ``run``'s history records from index ``first`` on to ``on_iteration`` (in the caller's thread)."""
    if on_iteration is not None:
        for record in run.history[first:]:
            on_iteration(record)


def _cores() -> int:
    """The CPU cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


class _Descent:
    """Algorithm 1 (or a benchmark scheme) from one start, one BCD iteration per :meth:`advance`.

    Each descent has its own :class:`TrajectoryProblem`, and with it its own trust region, so the starts can run
    in parallel.  The
    history's seconds count from ``t_start``.  ``done``: converged, stalled or at the iteration limit
    (dropped runs of the race are not done and never kept).
    """

    def __init__(
        self,
        s: Scenario,
        scheme: str,
        kind: str,
        start: InitialPoint,
        problem: TrajectoryProblem | BlockTrajectory | None,
        t_start: float,
    ) -> None:
        self.s, self.scheme, self.kind, self.problem = s, scheme, kind, problem
        self.t_start = t_start
        self.q, self.schedule, self.power = start.trajectories, start.schedule, start.power_w
        self.value = true_throughput(s, self.q, self.schedule, self.power)
        self.history = [IterationRecord(0, self.value, time.perf_counter() - t_start, None, 0, kind)]
        self.notes = list(start.notes)
        self.iteration = 0
        self.retries = 0
        self.change = 0.0
        self.stalled: int | None = None
        self.converged = problem is None
        self.done = problem is None
        if problem is None:
            self.notes.append("no-opt: the initial trajectories, association and P = p_mean, not optimized")

    def advance(self, limit: int) -> None:
        """One BCD iteration: the trajectory block (SCA steps), then for "joint" the schedule-and-power block."""
        problem, s = self.problem, self.s
        if self.done or problem is None:
            return
        self.iteration += 1
        previous = self.value
        schedule, power = self.schedule, self.power

        def objective(traj: np.ndarray) -> float:
            return true_throughput(s, traj, schedule, power)

        joint_steps = JOINT_SCA_STEPS if s.n_uavs * s.n_slots <= MULTISTART_MAX_LINKS else LARGE_JOINT_SCA_STEPS
        steps_cap = s.solver.sca_steps if self.scheme != "joint" else min(s.solver.sca_steps, joint_steps)
        self.q, self.value, taken = problem.improve(self.q, schedule, power, objective, steps_cap, s.solver.tolerance)
        if self.scheme == "joint":
            update = schedule_and_power(link_quality(s, self.q), schedule, power, s.radio.p_peak_w, s.radio.p_mean_w, s.slot_s)
            if update.throughput >= self.value:
                self.schedule, self.power, self.value = update.schedule, update.power_w, update.throughput
        self.change = (self.value - previous) / max(abs(previous), 1e-12)
        record = IterationRecord(self.iteration, self.value, time.perf_counter() - self.t_start, self.change, taken, self.kind)
        self.history.append(record)
        if self.change < s.solver.tolerance and problem.last_call_rejected() and self.retries < ONE_STEP_RETRIES:
            self.retries += 1  # a one-step iteration whose step was rejected: the trust region shrank, try again
        else:
            self.retries = 0
            if self.change < s.solver.tolerance:
                if problem.last_call_failed() and self.value == previous:
                    self.stalled = self.iteration  # no progress because the solver failed, not because the plan converged
                else:
                    self.converged = True
                self.finish(limit)
                return
        if self.iteration >= limit:
            self.finish(limit)

    def finish(self, limit: int) -> None:
        """End the run where it stands, with the note that says why it stopped."""
        if self.done:
            return
        self.done = True
        if self.stalled is not None:
            self.notes.append(f"stopped at BCD iteration {self.stalled}: every SCA solve of it failed; the last feasible iterate is kept")
        elif not self.converged:
            self.notes.append(
                f"stopped after {limit} BCD iterations; the last relative change was {self.change:.2e} (tolerance {self.s.solver.tolerance:g})"
            )
        if self.scheme == "only-traj":
            self.notes.append("only-traj: trajectories optimized; the initial association and P = p_mean kept")
