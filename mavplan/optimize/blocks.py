"""The trajectory step of a large fleet in per-UAV blocks, solved in parallel with the separation kept exact.

Above ``MULTISTART_MAX_LINKS`` links the optimizer makes one run, and its time is
Clarabel's (83 % of the wall on missions/mission10min.yaml), one core busy.  The
trajectory subproblem couples UAVs only through C8 (same-slot pairs); given the
schedule and powers the objective is a sum over UAVs.  So the fleet is cut into
``n_blocks`` blocks of nearby UAVs, each block a subproblem of its own (a
:class:`~mavplan.optimize.trajectory.TrajectoryProblem` of the sub-scenario with
only its UAVs), and the blocks are solved at the same time on the local cores.

The separation between UAVs of different blocks stays exact.  For a pair
``(u, v)`` and a slot segment the full problem keeps ``e.(q_u - q_v) >= d_min`` at
both ends, ``e`` the op's direction at closest approach (the C8 surrogate of
:mod:`mavplan.optimize.surrogates`).  Split at the op's midpoint ``m`` that is

    e.(q_u - m) >= d_min / 2   (u's block)   and   e.(m - q_v) >= d_min / 2   (v's block),

whose sum is the full row; both hold at the op (each is half the op's own
distance).  Each block keeps its half for the whole call, so whatever the other
block does the pair stays ``d_min`` apart over the whole segment.  Each block
accepts its steps on its own true objective (its UAVs' throughput) and its own
true constraints, so the union is feasible and never worse: the blocks'
throughputs add up to the fleet's.  The union is checked again on the true
constraints of the whole fleet; a break (not expected) discards it.

The blocks depend on the scenario only (never on the number of cores): the same
plan on one core or eight.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

import numpy as np

from mavplan.optimize import surrogates as sg
from mavplan.optimize.feasibility import constraint_violations, true_throughput
from mavplan.optimize.trajectory import (
    _INWARD_M,  # the full problem's inward margin (m): each half of a C8 row takes half of it
    EXACT_RATE_MAX_LINKS,
    LARGE_TRUST_MAX_M,
    SCALE_M,
    TRUST_MAX_M,
    ExternalSeparation,
    SolverStats,
    TrajectoryProblem,
)
from mavplan.scenario import Scenario


def uav_blocks(s: Scenario) -> list[np.ndarray]:
    """One block per UAV.

    Measured on missions/mission10min.yaml (8 UAVs, 2 cores, 16 BCD iterations, wall s / bit/Hz): one
    problem 22.2-26.8 / 20980.88; blocks of 4 UAVs 16.8-19.3 / 20980.85; of 2 17.6-18.5 / 20980.87;
    of 1 19.0-19.8 / 20980.90.  The same within the machine's noise, and one UAV a block uses up to
    U cores where there are more.
    """
    return [np.array([u]) for u in range(s.n_uavs)]


def sub_scenario(s: Scenario, uavs: np.ndarray) -> Scenario:
    """The scenario with only the UAVs ``uavs`` (their order kept); terminals, jammers and limits the same."""
    idx = [int(u) for u in uavs]
    return replace(
        s,
        uav_names=tuple(s.uav_names[u] for u in idx),
        starts=s.starts[idx],
        ends=s.ends[idx],
        uav_links=tuple(s.uav_links[u] for u in idx),
        uav_homes=s.uav_homes[idx],
        uav_firmwares=tuple(s.uav_firmwares[u] for u in idx) if s.uav_firmwares else (),
        initial_association=None,
    )


def external_separation(s: Scenario, q: np.ndarray, mine: np.ndarray, reach_m: float) -> ExternalSeparation:
    """Block ``mine``'s halves of the C8 rows against every UAV outside it, around the op ``q`` (U, N+1, 3) m.

    Only segments whose op surrogate distance minus ``2 reach_m`` can come within 1 m of
    ``d_min`` get rows (the others hold whatever both blocks do, by the triangle
    inequality); rows on a start or end point (constants that hold at the op) are left out.
    """
    lim = s.limits
    N1 = q.shape[1]
    wps, dirs, bounds = [], [], []
    others = np.setdiff1d(np.arange(s.n_uavs), mine)
    if lim.d_min > 0 and len(others):
        for i, u in enumerate(mine):
            rel = q[u][None] - q[others]  # (V, N+1, 3)
            r0, r1 = rel[:, :-1].reshape(-1, 3), rel[:, 1:].reshape(-1, 3)
            e = sg.segment_separation_direction(r0, r1)
            closest = sg.segment_separation_surrogate(r0, r1, e)
            row = np.nonzero(closest - 2.0 * reach_m <= lim.d_min + 1.0)[0]  # v-major: row = j*N + k
            j, k = row // (N1 - 1), row % (N1 - 1)
            for end in (0, 1):
                wp = k + end
                keep = (wp > 0) & (wp < N1 - 1)
                mid = 0.5 * (q[u, wp[keep]] + q[others[j[keep]], wp[keep]])
                ek = e[row[keep]]
                wps.append(i * N1 + wp[keep])
                dirs.append(ek)
                bounds.append(np.sum(ek * mid, axis=-1) + 0.5 * (lim.d_min + _INWARD_M))
    if not wps:
        return ExternalSeparation(np.zeros(0, dtype=int), np.zeros((0, 3)), np.zeros(0))
    return ExternalSeparation(np.concatenate(wps), np.concatenate(dirs), np.concatenate(bounds) / SCALE_M)


class BlockTrajectory:
    """The trajectory step in per-UAV blocks (the module docstring), with :class:`TrajectoryProblem`'s ``improve``."""

    def __init__(self, s: Scenario, blocks: list[np.ndarray], pool: ThreadPoolExecutor | None = None):
        self.s = s
        self.blocks = blocks
        self.pool = pool
        self.subs = [sub_scenario(s, b) for b in blocks]
        # the rate surrogate of the whole problem's size (a block of a large plan may be small enough for the exact one)
        exact = s.n_uavs * s.n_slots <= EXACT_RATE_MAX_LINKS
        self.problems = [TrajectoryProblem(sub, exact_rate=exact) for sub in self.subs]
        self.union_rejections = 0  # unions the fleet's true constraints refused (not expected)

    @property
    def stats(self) -> SolverStats:
        """The blocks' solver figures together (their steps in block order)."""
        return SolverStats.combined([p.stats for p in self.problems])

    def last_call_rejected(self) -> bool:
        """Every block's last call was one SCA step that the true objective or constraints refused."""
        return all(p.last_call_rejected() for p in self.problems)

    def last_call_failed(self) -> bool:
        """Every solve of every block's last call failed."""
        return all(p.last_call_failed() for p in self.problems)

    def improve(
        self,
        trajectories: np.ndarray,
        schedule: np.ndarray,
        power_w: np.ndarray,
        objective: Callable[[np.ndarray], float],
        max_steps: int,
        rel_tol: float,
    ) -> tuple[np.ndarray, float, int]:
        """Up to ``max_steps`` SCA steps per block from ``trajectories``, the blocks in parallel.

        Returns (trajectories, true objective by ``objective``, SCA solves made); never below the input's.
        """
        q = np.asarray(trajectories, dtype=float)
        value = objective(q)
        schedule = np.asarray(schedule)
        reach = 2.0 * math.sqrt(3.0) * max(TRUST_MAX_M, LARGE_TRUST_MAX_M)

        def run(i: int) -> tuple[np.ndarray, int]:
            block, sub, problem = self.blocks[i], self.subs[i], self.problems[i]
            problem.external = external_separation(self.s, q, block, reach)
            sched = schedule[:, block]

            def block_objective(traj: np.ndarray) -> float:
                return true_throughput(sub, traj, sched, power_w)

            q_block, _, taken = problem.improve(q[block], sched, power_w, block_objective, max_steps, rel_tol)
            return q_block, taken

        if self.pool is not None:
            results = list(self.pool.map(run, range(len(self.blocks))))
        else:
            results = [run(i) for i in range(len(self.blocks))]
        union = q.copy()
        for block, (q_block, _) in zip(self.blocks, results, strict=True):
            union[block] = q_block
        taken = sum(t for _, t in results)
        union_value = objective(union)
        if constraint_violations(self.s, union) or union_value < value:
            self.union_rejections += 1
            return q, value, taken
        return union, union_value, taken
