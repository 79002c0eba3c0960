"""``mavplan plan --effort thorough``: a global search over the choices that decide the local optimum.

The quick optimizer (:func:`mavplan.optimize.bcd.run_scheme`) races a handful of
starts; the local optimum BCD/SCA reaches is decided by discrete choices no SCA
step changes: which ground terminals each UAV serves and in what order, where a
fixed wing loiters, the vertical order in which paths that must separate cross.
This module enumerates those choices as *candidate starts*, scores each by the
exact schedule-and-power block on its paths (no SCA solve), prunes by the upper
bound of :mod:`mavplan.bound` restricted to the candidate's association (no plan
serving only those links can beat the incumbent), and refines the best few
with the same BCD/SCA as the quick optimizer, in parallel: local processes, or
a Dask cluster (``--scheduler ADDRESS``).  The result is never worse than the
quick plan, which is computed first and is the incumbent.

Candidates (``U`` UAVs, ``K`` terminals):

* fixed wings (``v_min > 0``): per UAV, pursuit paths over each ordered
  sequence of one or two of the ``NEAR_GTS`` terminals nearest its straight
  line, loiter polygons beside each of them at three line speeds (how long and
  how tight it loiters); each UAV's options are ranked by their value alone
  (the UAV by itself), the best ``PER_UAV`` of each are combined (at most
  ``combination_limit``, a seeded sample beyond);
* rotary wings: the visit paths of :func:`mavplan.optimize.init.visit_starts`
  over every association and order (sampled when there are too many);
* every candidate whose paths come closer than ``d_min`` is separated by
  vertical tents both ways round (which UAV goes over: the crossing order).

Then it hops (iterated local search): the best plan so far is displaced by a
few smooth random bumps per UAV (start and end kept), made feasible again
(:func:`mavplan.optimize.init.feasible_paths`) and refined with BCD/SCA; a hop
that ends higher becomes the plan the next hops start from.  The starts above
reach the basins that discrete choices decide; the hops reach the nearby
basins no SCA step leaves (how long a UAV stays on each terminal, where
exactly it turns), which the enumeration cannot name.  The hops are seeded
and run ``HOP_BATCH`` at a time whatever the number of cores, so a plan does
not depend on the machine that made it.
"""

from __future__ import annotations

import contextlib
import itertools
import os
import time
from collections.abc import Callable
from concurrent.futures import Executor, ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import dataclass
from multiprocessing import get_context
from typing import Any

import numpy as np

from mavplan.errors import JobError
from mavplan.model import NO_GT
from mavplan.optimize.feasibility import constraint_violations, link_quality
from mavplan.optimize.init import (
    _PURSUIT_SPEEDS,
    InitialPoint,
    initial_schedule,
    loiter_path,
    pursuit_path,
    separate_paths,
    single_uav_path,
    visit_starts,
)
from mavplan.optimize.schedule import schedule_and_power
from mavplan.scenario import Scenario
from mavplan.solution import IterationRecord, Solution

PER_UAV = 6  # options per UAV kept for the combinations (fixed wings)
NEAR_GTS = 4  # per UAV, its pursuits and loiters consider the terminals nearest its straight line (swarm: 4 of 24)
PURSUIT_SLOTS = 24_000  # slots a pursuit option simulates over its speeds (N = 600: 40 speeds instead of 200)
MIN_PURSUIT_SPEEDS = 40
MAX_COMBINATIONS = 96  # candidate starts scored exactly (a seeded sample beyond)
SCORING_UAV_SLOTS = 12_000  # ... and at most this many UAV-slots of them (swarm: 16 combinations, mission10min: 8)
MIN_COMBINATIONS = 8
REFINE = 4  # candidates refined with BCD/SCA (the best scores not pruned)
REFINE_UAV_SLOTS = 1_000  # ... and at most this many UAV-slots of them, at least one (plane_sitl: 4, swarm and mission10min: 1)
# Up to this many UAV-slots the local refinements run in threads of this process (Clarabel releases
# the GIL; a plane_sitl refinement is about 1 s, less than a spawned process takes to import CVXPY),
# beyond in spawned processes, one per core (the Python side of a large refinement then runs in
# parallel too; swarm's takes 10 s).
THREAD_UAV_SLOTS = 400
HOPS = 120  # perturbation hops after the refinements ...
HOP_UAV_SLOTS = 9_600  # ... at most this many UAV-slots of them in all (paper_noangle: 120 hops) ...
ANGLE_HOP_UAV_SLOTS = 4_800  # ... with turn, climb or minimum-speed limits, whose hops need the restoration (paper: 60, plane_sitl: 30) ...
HOP_MAX_UAV_SLOTS = 400  # ... and none for larger plans (swarm's single refinement takes 10 s)
HOP_BATCH = 2  # hops run this many at a time from the same best plan (worker processes, or Dask tasks)
HOP_SEED = 18
HOP_REACH = (0.3, 4.0)  # a hop's bump amplitude is drawn in this range of slots flown at v_max (m = x v_max dt)
HOP_BUMPS = (1, 3)  # bumps per UAV and hop (inclusive)
HOP_WIDTH = (0.05, 0.3)  # a bump's standard deviation, fraction of the horizon
HOP_RESTORE_STEPS = 12  # a hop's restoration gives up after this many phase-1 steps (most that succeed need 2-7)
HOP_WARP = (0.3, 0.1)  # a UAV's hop also slides it along its path with this probability, by up to this fraction of the horizon
ROTARY_VISITS = 8  # visit starts per altitude profile (rotary wings)
LOITER_SPEED_USES = (0.9, 0.8, 0.7)  # fractions of v_max a loiter start's line is flown at


@dataclass
class Candidate:
    """A start of the search: its paths, schedule and powers, score (bit/Hz), and what it is."""

    label: str
    start: InitialPoint
    score: float
    restricted_bound: float | None = None


def _single_score(s: Scenario, u: int, path: np.ndarray) -> float:
    """The value of UAV ``u`` alone on ``path`` (exact schedule and power, the other UAVs silent)."""
    quality = link_quality(s, path[None])  # (N, 1, K): UAV u alone
    sched = np.full((s.n_slots, 1), NO_GT, dtype=int)
    p_mean = np.full((s.n_gts, s.n_slots), s.radio.p_mean_w)
    return schedule_and_power(quality, sched, p_mean, s.radio.p_peak_w, s.radio.p_mean_w, s.slot_s).throughput


def fixed_wing_options(s: Scenario, u: int) -> list[tuple[str, np.ndarray]]:
    """UAV ``u``'s candidate paths: pursuits over 1-2 terminals in order, loiters beside each terminal."""
    out: list[tuple[str, np.ndarray]] = []
    names = s.gt_names
    line = s.ends[u][:2] - s.starts[u][:2]
    along = (s.gt_positions[:, :2] - s.starts[u][:2]) @ line  # passing order along the straight line
    near = near_gts(s, u)
    orders = [(k,) for k in near] + [(a, b) for a, b in itertools.permutations(near, 2) if along[a] <= along[b]]
    for order in orders:
        path = pursuit_path(s, u, list(order), speeds=pursuit_speeds(s))
        if path is not None:
            out.append((f"over {'>'.join(names[k] for k in order)}", path))
    for k in near:
        for use in LOITER_SPEED_USES:  # how long it loiters and how tight: the line flown slower leaves fewer slots
            path = loiter_path(s, u, [k], speed_use=use)
            if path is not None:
                out.append((f"loiter by {names[k]} (line at {use:.2f} v_max)", path))
    default, _ = single_uav_path(s, u)
    out.append(("straight", default))
    unique: list[tuple[str, np.ndarray]] = []
    for label, path in out:
        if not any(np.array_equal(path, other) for _, other in unique):
            unique.append((label, path))
    return unique


def near_gts(s: Scenario, u: int, count: int = NEAR_GTS) -> list[int]:
    """The ``count`` ground terminals nearest UAV ``u``'s straight segment (horizontal distance), in index order."""
    a, b = np.asarray(s.starts[u][:2], float), np.asarray(s.ends[u][:2], float)
    g = np.asarray(s.gt_positions[:, :2], float)
    span = b - a
    t = np.clip((g - a) @ span / max(float(span @ span), 1e-12), 0.0, 1.0)
    dist = np.linalg.norm(g - (a + t[:, None] * span), axis=1)
    return sorted(int(k) for k in np.argsort(dist, kind="stable")[:count])


def pursuit_speeds(s: Scenario) -> int:
    """The speeds each pursuit option tries: the quick start's 200, fewer for long horizons (PURSUIT_SLOTS)."""
    return max(MIN_PURSUIT_SPEEDS, min(_PURSUIT_SPEEDS, PURSUIT_SLOTS // s.n_slots))


def combination_limit(s: Scenario) -> int:
    """How many combinations of the UAVs' options :func:`candidates` scores (SCORING_UAV_SLOTS)."""
    return max(MIN_COMBINATIONS, min(MAX_COMBINATIONS, SCORING_UAV_SLOTS // (s.n_uavs * s.n_slots)))


def refine_limit(s: Scenario, refine: int = REFINE) -> int:
    """How many candidates :func:`search` refines: at most ``refine``, within REFINE_UAV_SLOTS, at least one."""
    return max(1, min(refine, REFINE_UAV_SLOTS // (s.n_uavs * s.n_slots)))


def candidates(s: Scenario) -> list[Candidate]:
    """Every candidate start of the search, scored exactly (schedule and power), best first."""
    p_mean = np.full((s.n_gts, s.n_slots), s.radio.p_mean_w)
    out: list[Candidate] = []
    if s.limits.v_min <= 0:
        for score, start in visit_starts(s, ROTARY_VISITS):
            out.append(Candidate(start.notes[0] if start.notes else "visit", start, score))
        return sorted(out, key=lambda c: -c.score)
    per_uav = []
    for u in range(s.n_uavs):
        options = fixed_wing_options(s, u)
        ranked = sorted(options, key=lambda opt: -_single_score(s, u, opt[1]))
        loiters = [o for o in ranked if o[0].startswith("loiter")]
        others = [o for o in ranked if not o[0].startswith("loiter")]
        half = PER_UAV // 2  # both kinds: a pursuit scores higher before SCA, a loiter often ends higher after
        per_uav.append(loiters[:half] + others[: PER_UAV - min(half, len(loiters))])
    combos = list(itertools.product(*(range(len(o)) for o in per_uav)))
    limit = combination_limit(s)
    if len(combos) > limit:
        rng = np.random.default_rng(0)
        keep = set(rng.choice(len(combos), limit - 1, replace=False).tolist()) | {0}
        combos = [combos[i] for i in sorted(keep)]
    for combo in combos:
        raw = np.array([per_uav[u][i][1] for u, i in enumerate(combo)])
        what = ", ".join(f"{s.uav_names[u]} {per_uav[u][i][0]}" for u, i in enumerate(combo))
        for flipped in (False, True):  # the crossing order: which UAV the tents move first
            order = list(range(s.n_uavs))[::-1] if flipped else list(range(s.n_uavs))
            try:
                q_perm, notes = separate_paths(s, raw[order])
            except JobError:
                continue
            q = np.empty_like(q_perm)
            q[order] = q_perm
            if constraint_violations(s, q):
                continue
            schedule, assoc = initial_schedule(s, q)
            update = schedule_and_power(link_quality(s, q), schedule, p_mean, s.radio.p_peak_w, s.radio.p_mean_w, s.slot_s)
            label = what + (" (crossing order reversed)" if flipped else "")
            start = InitialPoint(q, update.schedule, update.power_w, [f"search start: {label}", *notes])
            if not any(np.array_equal(q, c.start.trajectories) for c in out):
                out.append(Candidate(label, start, update.throughput))
            if s.n_uavs < 2 or not notes:
                break  # no tent was needed: the order does not matter
    return sorted(out, key=lambda c: -c.score)


def _not_raced(s: Scenario, found: list[Candidate]) -> list[Candidate]:
    """The candidates whose paths are not those of a start the quick optimizer already raced (same basin, same plan)."""
    from mavplan.optimize.bcd import MULTISTART_MAX_LINKS, _alternative_starts

    if s.n_uavs * s.n_slots > MULTISTART_MAX_LINKS:
        return found  # a large plan races no other start
    try:
        raced = [start.trajectories for _, start in _alternative_starts(s)]
    except JobError:
        raced = []
    return [c for c in found if not any(np.allclose(c.start.trajectories, q) for q in raced)]


def _interleaved(found: list[Candidate]) -> list[Candidate]:
    """The candidates in score order, alternating those where every UAV loiters and the others (diversity)."""
    loiter = [c for c in found if all("loiter" in part for part in c.label.split(", "))]
    other = [c for c in found if c not in loiter]
    out: list[Candidate] = []
    for pair in itertools.zip_longest(loiter, other):
        out.extend(c for c in pair if c is not None)
    return out


def perturbed_paths(s: Scenario, trajectories: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``trajectories`` (U, N+1, 3) m displaced by a hop: smooth random bumps per UAV, start and end kept.

    Each UAV gets ``HOP_BUMPS`` Gaussian bumps in time (width ``HOP_WIDTH`` of the horizon,
    amplitude ``HOP_REACH`` slots of flight at ``v_max``, a third of it vertically), tapered to
    zero at both ends, and with probability ``HOP_WARP[0]`` a monotone time warp that slides it
    along its path.  Altitudes are clipped to the band; the result is generally not feasible
    (speed, turn and climb limits, separation) until :func:`mavplan.optimize.init.feasible_paths`.
    """
    q = np.array(trajectories, dtype=float)
    t = np.linspace(0.0, 1.0, s.n_slots + 1)
    taper = np.sin(np.pi * t)
    step = s.limits.v_max * s.slot_s
    amp = rng.uniform(*HOP_REACH) * step
    for u in range(s.n_uavs):
        if rng.random() < HOP_WARP[0]:
            warp = t + rng.uniform(-HOP_WARP[1], HOP_WARP[1]) * taper * np.sin(np.pi * t * rng.integers(1, 3))
            warp = np.clip(np.maximum.accumulate(warp), 0.0, 1.0)
            q[u] = np.stack([np.interp(warp, t, q[u, :, d]) for d in range(3)], axis=1)
        for _ in range(int(rng.integers(HOP_BUMPS[0], HOP_BUMPS[1] + 1))):
            centre, width = rng.uniform(0.05, 0.95), rng.uniform(*HOP_WIDTH)
            bump = np.exp(-0.5 * ((t - centre) / width) ** 2) * taper
            q[u] += bump[:, None] * rng.normal(0.0, 1.0, 3) * np.array([amp, amp, amp / 3.0])
    q[:, :, 2] = np.clip(q[:, :, 2], s.limits.h_min, s.limits.h_max)
    q[:, 0], q[:, -1] = trajectories[:, 0], trajectories[:, -1]
    return q


def hop_limit(s: Scenario, hops: int | None = None) -> int:
    """How many hops :func:`search` makes: at most ``hops`` (None: HOPS), within the UAV-slot budget, none above HOP_MAX_UAV_SLOTS.

    The budget is HOP_UAV_SLOTS, or ANGLE_HOP_UAV_SLOTS where a turn or climb limit or a minimum
    speed holds (every fixed wing; missions/paper.yaml): displaced paths break those limits, and
    restoring them costs several times a hop without them (plane_sitl about 1.3 s of CPU a hop,
    paper 0.8 s, paper_noangle 0.16 s).
    """
    size = s.n_uavs * s.n_slots
    lim = s.limits
    limited = lim.v_min > 0 or lim.turn_max_deg < 180.0 or lim.climb_max_deg < 90.0
    budget = ANGLE_HOP_UAV_SLOTS if limited else HOP_UAV_SLOTS
    return 0 if size > HOP_MAX_UAV_SLOTS else min(HOPS if hops is None else hops, budget // size)


def _hop(document: dict, q: np.ndarray, schedule: np.ndarray, power: np.ndarray, label: str) -> dict[str, Any]:
    """One hop from perturbed paths ``q``: made feasible, schedule and power refreshed, then BCD/SCA (:func:`_descend`).

    A hop whose paths cannot be made feasible returns ``value`` None (and no plan).
    """
    from mavplan.optimize.init import feasible_paths
    from mavplan.scenario import parse_scenario

    s = parse_scenario(document).for_planning()
    t0 = time.perf_counter()
    lost = {"label": label, "value": None, "solves": 0, "iterations": 0}
    try:
        fixed, _ = feasible_paths(s, q, max_steps=HOP_RESTORE_STEPS)
    except JobError:
        return {**lost, "seconds": time.perf_counter() - t0}
    if constraint_violations(s, fixed):
        return {**lost, "seconds": time.perf_counter() - t0}
    update = schedule_and_power(link_quality(s, fixed), schedule, power, s.radio.p_peak_w, s.radio.p_mean_w, s.slot_s)
    return _descend(s, fixed, update.schedule, update.power_w, label, t0)


def _refine(document: dict, q: np.ndarray, schedule: np.ndarray, power: np.ndarray, label: str) -> dict[str, Any]:
    """BCD/SCA from one start to convergence (runs in a thread, a worker process or on a Dask worker)."""
    from mavplan.scenario import parse_scenario

    s = parse_scenario(document).for_planning()  # the document is the user's: its margin is added here too
    return _descend(s, q, schedule, power, label, time.perf_counter())


def _descend(s: Scenario, q: np.ndarray, schedule: np.ndarray, power: np.ndarray, label: str, t0: float) -> dict[str, Any]:
    """BCD/SCA on the planning scenario ``s`` from (q, schedule, power) to convergence; its record, seconds from ``t0``."""
    from mavplan.optimize.bcd import MULTISTART_MAX_LINKS, _Descent
    from mavplan.optimize.blocks import BlockTrajectory, uav_blocks
    from mavplan.optimize.trajectory import TrajectoryProblem

    with ThreadPoolExecutor(_cores()) as pool:  # a large plan's trajectory step per UAV, as the quick optimizer solves it
        blocks = uav_blocks(s) if s.n_uavs * s.n_slots > MULTISTART_MAX_LINKS else []
        problem = BlockTrajectory(s, blocks, pool) if len(blocks) > 1 else TrajectoryProblem(s)
        run = _Descent(s, "joint", "search", InitialPoint(q, schedule, power, []), problem, t0)
        limit = s.solver.max_iterations
        while not run.done:
            run.advance(limit)
    solves = problem.stats.solves
    return {"label": label, "value": run.value, "q": run.q, "schedule": run.schedule, "power": run.power,
            "iterations": run.iteration, "seconds": time.perf_counter() - t0, "solves": solves}


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:
        return os.cpu_count() or 1


def _workers_label(s: Scenario, count: int) -> str:
    """How :func:`_run_refinements` runs ``count`` local refinements ("2 threads", "1 process", ...)."""
    workers = max(1, min(_cores(), count))
    if workers == 1:
        return "in this process"
    return f"{workers} threads" if s.n_uavs * s.n_slots <= THREAD_UAV_SLOTS else f"{workers} processes"


def _run_refinements(s: Scenario, chosen: list[Candidate], scheduler: str | None) -> list[dict[str, Any]]:
    """Refine ``chosen`` in parallel, one per core: threads (small problems) or spawned processes, or on the Dask cluster at ``scheduler``."""
    args = [(s.document, c.start.trajectories, c.start.schedule, c.start.power_w, c.label) for c in chosen]
    return _run_parallel(s, _refine, args, scheduler)


def _run_parallel(s: Scenario, task: Callable[..., dict[str, Any]], args: list[tuple], scheduler: str | None,
                  pool: Executor | None = None) -> list[dict[str, Any]]:
    """``task(*a)`` for each ``a`` of ``args``, in order: on the Dask cluster at ``scheduler``, in ``pool`` when
    given, else in threads (small problems) or spawned processes started for this call."""
    if not args:
        return []
    if scheduler is not None:
        from dask.distributed import Client

        from mavplan.sweep import check_scheduler_address

        check_scheduler_address(scheduler)
        try:
            client = Client(scheduler, timeout="10s")
        except (OSError, TimeoutError) as exc:
            raise JobError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
        try:
            futures = [client.submit(task, *a, pure=False) for a in args]
            return list(client.gather(futures))
        finally:
            client.close()
    if pool is not None:
        return list(pool.map(task, *zip(*args, strict=True)))
    workers = max(1, min(_cores(), len(args)))
    if workers == 1:
        return [task(*a) for a in args]
    if s.n_uavs * s.n_slots <= THREAD_UAV_SLOTS:  # small: threads (Clarabel releases the GIL), no process to start
        with ThreadPoolExecutor(workers) as threads:
            return list(threads.map(task, *zip(*args, strict=True)))
    with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) as pool:
        return list(pool.map(task, *zip(*args, strict=True)))


def _record(r: dict[str, Any]) -> dict[str, Any]:
    """What ``stages`` keeps of a refinement or a hop: label, bit/Hz, BCD iterations, SCA solves, seconds."""
    return {k: r[k] for k in ("label", "value", "iterations", "solves", "seconds")}


def _hops(s: Scenario, best: dict[str, Any], hops: int, scheduler: str | None, seed: int = HOP_SEED) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """``hops`` hops from ``best`` (q, schedule, power, value, label), ``HOP_BATCH`` at a time; the best plan and every hop's record.

    Locally the hops run in worker processes started once for all of them (a hop's feasibility
    restoration is mostly CVXPY's Python, which threads would serialize); on one core, here.
    """
    rng = np.random.default_rng(seed)
    records: list[dict[str, Any]] = []
    workers = min(_cores(), HOP_BATCH)
    local = scheduler is None and workers > 1 and hops > 1
    with ProcessPoolExecutor(workers, mp_context=get_context("spawn")) if local else contextlib.nullcontext() as pool:
        while len(records) < hops:
            batch = min(HOP_BATCH, hops - len(records))
            args = [(s.document, perturbed_paths(s, np.asarray(best["q"]), rng), best["schedule"], best["power"],
                     f"hop {len(records) + i + 1}") for i in range(batch)]
            for r in _run_parallel(s, _hop, args, scheduler, pool):
                records.append(_record(r))
                if r["value"] is not None and r["value"] > best["value"]:
                    best = r
    return best, records


def search(
    s: Scenario,
    *,
    scheduler: str | None = None,
    on_iteration: Callable[[IterationRecord], None] | None = None,
    console: Any = None,
    refine: int = REFINE,
    hops: int | None = None,
    stages: dict[str, Any] | None = None,
) -> Solution:
    """The thorough plan: the quick plan, then the candidates' best few refined; the best on the true objective.

    ``stages``, when given, receives where the time went (seconds of wall from the start, counts):
    quick_s, scored_s, pruned_s, refined_s, hopped_s; candidates, pruned, refined, and per refinement
    and per hop its label, bit/Hz (None: a hop that could not be made feasible), BCD iterations,
    SCA solves and seconds inside its worker (``refinements``, ``hops``).
    """
    from mavplan import bound as B
    from mavplan.optimize.bcd import run_scheme
    from mavplan.optimize.feasibility import true_throughput

    t0 = time.perf_counter()
    s = s.for_planning()  # every candidate keeps d_min + vehicle.separation_margin (run_scheme does the same)
    quick = run_scheme(s, "joint", on_iteration=on_iteration)
    incumbent = quick.throughput_bits_per_hz
    t_quick = time.perf_counter() - t0
    found = _not_raced(s, candidates(s))
    t_scored = time.perf_counter() - t0
    # prune by the bound restricted to each candidate's association (the links its start schedules)
    quality = None
    if s.n_uavs * s.n_slots * s.n_gts <= 4 * B.AUTO_MAX_LINKS:
        quality, _ = B.best_quality(s, tolerance=B.AUTO_TOLERANCE)  # the looser, cheaper bound of auto: still valid
    chosen: list[Candidate] = []
    pruned = 0
    refine = refine_limit(s, refine)
    for cand in _interleaved(found):
        if len(chosen) >= refine:
            break
        if quality is not None:
            allowed = np.zeros((s.n_uavs, s.n_gts), dtype=bool)
            n_idx, u_idx = np.nonzero(cand.start.schedule >= 0)
            allowed[u_idx, cand.start.schedule[n_idx, u_idx]] = True
            cand.restricted_bound, _ = B.dual_bound(np.where(allowed[None], quality, 0.0), s)
            if cand.restricted_bound <= incumbent:
                pruned += 1
                continue
        chosen.append(cand)
    if console is not None:
        console.print(f"  search: {len(found)} candidate starts scored in {t_scored - t_quick:.2f} s, {pruned} pruned by the bound, "
                      f"refining {len(chosen)} ({'Dask ' + scheduler if scheduler else _workers_label(s, len(chosen))})")
    t_pruned = time.perf_counter() - t0
    results = _run_refinements(s, chosen, scheduler)
    t_refined = time.perf_counter() - t0
    best: dict[str, Any] = {"label": "quick plan", "value": incumbent, "q": quick.trajectories, "schedule": quick.schedule, "power": quick.power_w}
    for r in results:
        if r["value"] > best["value"]:
            best = r
    asked = hops
    hops = hop_limit(s, hops)
    if console is not None and hops:
        workers = min(_cores(), HOP_BATCH)
        where = "Dask " + scheduler if scheduler else (f"{workers} processes" if workers > 1 and hops > 1 else "in this process")
        console.print(f"  search: best so far {best['value']:.6g} bit/Hz ({best['label']}); {hops} hops from it, "
                      f"{HOP_BATCH} at a time ({where})")
    before_hops = best["value"]
    best, hopped = _hops(s, best, hops, scheduler)
    if stages is not None:
        stages.update(quick_s=t_quick, scored_s=t_scored, pruned_s=t_pruned, refined_s=t_refined, hopped_s=time.perf_counter() - t0,
                      candidates=len(found), pruned=pruned, refined=len(results), quick=incumbent,
                      refinements=[_record(r) for r in results],
                      hops=hopped)
    notes = list(quick.notes)
    tried = "; ".join(f"{r['label']}: {r['value']:.6g}" for r in results)
    notes.append(f"thorough search: quick plan {incumbent:.6g} bit/Hz in {t_quick:.1f} s; {len(found)} candidate starts "
                 f"(associations, orders, loiter placements, crossing orders) scored, {pruned} pruned by the bound "
                 f"restricted to their association, {len(results)} refined (bit/Hz): {tried or 'none'}")
    if hops:
        gains = [r for r in hopped if r["value"] is not None]
        notes.append(f"thorough search: {len(hopped)} hops (seed {HOP_SEED}) from the best so far ({before_hops:.6g} bit/Hz), "
                     f"{len(hopped) - len(gains)} could not be made feasible; best hop {max((r['value'] for r in gains), default=float('nan')):.6g}, "
                     f"the plan {best['value']:.6g} bit/Hz")
    elif asked == 0:
        notes.append("thorough search: no hops (none asked for)")
    else:
        notes.append(f"thorough search: no hops (a plan of {s.n_uavs * s.n_slots} UAV-slots, above {HOP_MAX_UAV_SLOTS})")
    solver = dict(quick.solver)
    solver["wall_seconds"] = time.perf_counter() - t0
    solver["solves"] = int(solver.get("solves", 0)) + sum(int(r["solves"]) for r in results) + sum(int(r["solves"]) for r in hopped)
    if best["value"] <= incumbent:
        quick.notes = notes + ["thorough search: the quick plan is kept (no refined candidate or hop beat it)"]
        quick.solver = solver
        return quick
    value = true_throughput(s, best["q"], best["schedule"], best["power"])
    notes.append(f"thorough search: kept '{best['label']}' ({value:.6g} bit/Hz, "
                 f"+{100 * (value / incumbent - 1):.2f} % over the quick plan)")
    history = list(quick.history) + [IterationRecord(len(quick.history), value, solver["wall_seconds"], None, 0, "search")]
    return Solution(
        scenario_name=s.name, scheme="joint", slot_s=s.slot_s, uav_names=list(s.uav_names),
        trajectories=np.asarray(best["q"], dtype=float), gt_names=list(s.gt_names),
        schedule=np.asarray(best["schedule"], dtype=int), power_w=np.asarray(best["power"], dtype=float),
        throughput_bits_per_hz=value, history=history, solver=solver, scenario_document=s.document,
        notes=notes, converged=quick.converged,
    )
