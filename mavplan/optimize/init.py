"""The initial point of Algorithm 1 (MODEL.md "Initial point"): trajectories, association, power.

* Trajectories: straight lines from start to end at constant speed.  With a
  fixed-wing minimum speed (``v_min > 0``, C9) a straight line can be too short
  to fly in ``T``; the UAV then flies the line at the slowest allowed speed and
  spends the remaining slots on closed regular polygons ("loiter circles")
  inserted in the line, each turning ``360/m <= alpha_max`` degrees per slot.
* Separation (C8): where two initial paths come closer than ``d_min`` (the
  paper's lines cross exactly at (250, 0, 200) at slot N/2), one UAV is moved
  vertically by a tent: a plateau over the conflicting slots and linear ramps
  whose slope stays within the climb limit (C7) and the speed limit (C2); when
  neither UAV has the altitude margin alone, both move apart (one up, one down).
  When no tent fits, or another constraint is still broken, the paths go to
  :mod:`mavplan.optimize.restore` (phase-1 SCA: horizontal and vertical detours).
* Association: ``scenario.initial_association`` (UAV -> ordered GTs, each GT
  served over an equal contiguous share of the slots) or, without one, each
  GT to the UAV whose path passes nearest, in the order the path passes them.
* Power: ``p_mean`` in every slot.

The result is checked against the true constraints; an infeasible initial
point is a :class:`~mavplan.errors.JobError`, never silently used.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np

from mavplan import model
from mavplan.errors import JobError
from mavplan.model import NO_GT
from mavplan.optimize.feasibility import constraint_violations, signed_jammer_distance
from mavplan.scenario import Scenario

SEPARATION_FACTOR = 1.25  # tents separate conflicting paths by this multiple of d_min
_RAMP_USE = 0.9  # fraction of the allowed climb per slot a tent ramp may use
_FALLBACK_FACTOR = 1.05  # when 1.25 d_min does not fit the altitude band, separate by this multiple of d_min
_SPLIT_SHARES = (0.5, 0.3, 0.7, 0.1, 0.9)
_LOITER_SPEED_USE = 0.9  # the loiter start flies its line at this fraction of v_max
_VISIT_SPEED_USE = 0.9  # the visit start flies its legs at this fraction of v_max
_ASSOCIATION_CANDIDATES = 400  # associations scored for the visit starts (at most)
_LOITER_CANDIDATES = 64  # loiter placements scored for the fixed-wing starts (at most)
# Scoring a start (the exact schedule-and-power block) costs about linearly in U x N, so the candidates
# scored per altitude profile are capped at this many UAV-slots in all: the paper's 120 associations
# (U x N = 80) and plane_sitl's 64 placements (160) are all scored; generated lanes of 2 x 150 took
# 13.5 s scoring 120 associations twice against 2.4 s for their 11 SCA solves.
_SCORING_BUDGET_UAV_SLOTS = 12_000
_MIN_CANDIDATES = 8
_PURSUIT_SPEEDS = 200  # speeds tried by the pursuit start


@dataclass
class InitialPoint:
    """Trajectories (U, N+1, 3) m, schedule (N, U), power (K, N) W, and what was done to make them feasible."""

    trajectories: np.ndarray
    schedule: np.ndarray
    power_w: np.ndarray
    notes: list[str] = field(default_factory=list)


def initial_point(s: Scenario, loiter_at_gts: bool | str = False) -> InitialPoint:
    """The feasible initial point for scenario ``s`` (raises JobError when none can be built).

    ``loiter_at_gts``: a second start for fixed wings (``v_min > 0``), see :func:`loiter_path`;
    a UAV for which none fits keeps its default path.
    """
    notes: list[str] = []
    paths = []
    straight = initial_point(s).trajectories if loiter_at_gts else None
    for u in range(s.n_uavs):
        path, note = single_uav_path(s, u)
        if loiter_at_gts and straight is not None:
            gts = [k for k in np.unique(initial_schedule(s, straight)[0][:, u]) if k != NO_GT]
            order = [int(k) for k in gts]
            detour = pursuit_path(s, u, order) if loiter_at_gts == "pursuit" else loiter_path(s, u, order)
            if detour is not None:
                path, note = detour, f"initial path of {s.uav_names[u]}: loiter circles beside its ground terminals"
        paths.append(path)
        if note:
            notes.append(note)
    trajectories, sep_notes = feasible_paths(s, np.array(paths))
    notes += sep_notes
    problems = constraint_violations(s, trajectories)
    if problems:  # feasible_paths checks this already; a safety net, never an infeasible start
        raise JobError("cannot build a feasible initial point: " + "; ".join(problems))
    schedule, assoc_notes = initial_schedule(s, trajectories)
    notes += assoc_notes
    power = np.full((s.n_gts, s.n_slots), s.radio.p_mean_w)
    return InitialPoint(trajectories, schedule, power, notes)


# --------------------------------------------------------------------------- one UAV


def single_uav_path(s: Scenario, u: int) -> tuple[np.ndarray, str | None]:
    """Waypoints (N+1, 3) of UAV ``u``: the straight line, or the line with loiter polygons when C9/C7 need it."""
    lim = s.limits
    n_slots, dt = s.n_slots, s.slot_s
    start, end = np.asarray(s.starts[u], float), np.asarray(s.ends[u], float)
    frac = np.arange(n_slots + 1)[:, None] / n_slots
    line = start + frac * (end - start)
    horiz = end[:2] - start[:2]
    length_h = float(np.linalg.norm(horiz))
    dz = (end[2] - start[2]) / n_slots
    step_3d = float(np.linalg.norm(end - start)) / n_slots
    tan_phi = math.tan(math.radians(lim.climb_max_deg)) if lim.has_climb_limit else math.inf
    too_slow = lim.v_min > 0 and step_3d < lim.v_min * dt * (1 + 1e-6)
    too_steep = abs(dz) > tan_phi * length_h / n_slots
    if not (too_slow or too_steep):
        return line, None

    # slowest horizontal step that meets C9 (3-D) and C7 with the level change spread evenly
    need_h = max(math.sqrt(max((lim.v_min * dt) ** 2 - dz**2, 0.0)), abs(dz) / tan_phi if tan_phi < math.inf else 0.0)
    step_min = need_h * (1 + 1e-3) + 1e-6
    step_max = math.sqrt(max((lim.v_max * dt) ** 2 - dz**2, 0.0)) * (1 - 1e-9)
    if step_min > step_max:
        raise JobError(f"UAV {s.uav_names[u]}: no horizontal speed meets v_min, v_max and the climb limit together")
    turn = lim.turn_max_deg if lim.has_turn_limit else 180.0
    polygon_min = max(3, math.ceil(360.0 / turn - 1e-9))
    n_line = min(n_slots, int(math.floor(length_h / step_min))) if length_h > 0 else 0
    n_loiter = n_slots - n_line
    if 0 < n_loiter < polygon_min:
        n_line, n_loiter = n_slots - polygon_min, polygon_min
    if n_loiter < polygon_min or (length_h > 0 and (n_line < 1 or length_h / n_line > step_max)):
        raise JobError(
            f"UAV {s.uav_names[u]}: the straight path ({length_h:.1f} m horizontally) is too short to fly in "
            f"T = {s.horizon_s:g} s at v_min = {lim.v_min:g} m/s, and {n_slots} slots do not fit a loiter "
            f"polygon of {polygon_min} slots (turns <= {turn:g} deg)"
        )
    n_polygons = n_loiter // polygon_min
    sizes = [n_loiter // n_polygons + (1 if i < n_loiter % n_polygons else 0) for i in range(n_polygons)]
    heading = math.atan2(horiz[1], horiz[0]) if length_h > 0 else 0.0
    line_step = length_h / n_line if n_line else 0.0

    best = None
    for where in (n_line // 2, 0, n_line, n_line // 4, (3 * n_line) // 4):
        for side in (1.0, -1.0):
            headings, lengths = [heading] * where, [line_step] * where
            for size in sizes:
                headings += [heading + side * 2 * math.pi * i / size for i in range(1, size + 1)]
                lengths += [step_min] * size
            headings += [heading] * (n_line - where)
            lengths += [line_step] * (n_line - where)
            steps = np.column_stack([np.cos(headings) * lengths, np.sin(headings) * lengths, np.full(n_slots, dz)])
            path = start + np.vstack([np.zeros(3), np.cumsum(steps, axis=0)])
            path[-1] = end
            clearance = _jammer_clearance(s, path)
            if clearance >= 0 and (best is None or clearance > best[0]):
                best = (clearance, path, where, side)
        if best is not None:
            break
    if best is None:
        raise JobError(f"UAV {s.uav_names[u]}: every loiter placement of the initial path enters a jammer's uncertainty region")
    _, path, where, side = best
    note = (
        f"initial path of {s.uav_names[u]}: the straight line is too "
        f"{'short to fly at v_min' if too_slow else 'steep for the climb limit'}; flies it at "
        f"{step_min / dt:.2f} m/s horizontally with {n_polygons} loiter polygon(s) of {sizes} slots "
        f"({'left' if side > 0 else 'right'} turns) after slot {where}"
    )
    return path, note


def loiter_path(s: Scenario, u: int, gts: list[int], speed_use: float = _LOITER_SPEED_USE) -> np.ndarray | None:
    """Waypoints (N+1, 3) of UAV ``u``: its straight line flown fast, with one closed loiter polygon beside
    each of its ground terminals ``gts`` (inserted where the line passes the terminal, turning towards it).

    A fixed wing cannot hover, so the optimum spends its spare time circling near its terminals; SCA
    moves a path only locally, and from the straight line it cannot discover those circles.  This start
    spends the slots the line does not need on regular polygons (at most ``alpha_max`` per slot, the
    line's step length, so C2, C6, C9 hold by construction); the optimizer then pulls them over the
    terminals.  None when no such path fits (too few slots, a jammer region, the climb limit).
    ``speed_use``: the fraction of ``v_max`` the line is flown at (slower: fewer spare slots, a
    smaller polygon, i.e. a tighter circle for a shorter time).
    """
    lim = s.limits
    n_slots, dt = s.n_slots, s.slot_s
    start, end = np.asarray(s.starts[u], float), np.asarray(s.ends[u], float)
    horiz = end[:2] - start[:2]
    length_h = float(np.linalg.norm(horiz))
    if not gts or length_h <= 0 or lim.v_min <= 0:
        return None
    dz = (end[2] - start[2]) / n_slots
    turn = lim.turn_max_deg if lim.has_turn_limit else 180.0
    polygon_min = max(3, math.ceil(360.0 / turn - 1e-9))
    step_max = math.sqrt(max((speed_use * lim.v_max * dt) ** 2 - dz**2, 0.0))
    n_line = math.ceil(length_h / step_max)
    n_loiter = n_slots - n_line
    k = min(len(gts), n_loiter // polygon_min)
    if k < 1:
        return None
    line_step = length_h / n_line
    if math.hypot(line_step, dz) < lim.v_min * dt * (1 + 1e-6):
        return None
    direction = horiz / length_h
    heading = math.atan2(direction[1], direction[0])
    along = [(float(np.dot(s.gt_positions[g][:2] - start[:2], direction)), g) for g in gts]
    along.sort()
    chosen = along[:: max(1, len(along) // k)][:k]
    sizes = [n_loiter // k + (1 if i < n_loiter % k else 0) for i in range(k)]
    headings: list[float] = []
    cursor = 0
    for (proj, g), size in zip(chosen, sizes, strict=True):
        at = int(np.clip(round(proj / line_step), cursor, n_line))
        headings += [heading] * (at - cursor)
        cursor = at
        offset = s.gt_positions[g][:2] - start[:2]
        side = 1.0 if direction[0] * offset[1] - direction[1] * offset[0] >= 0 else -1.0
        headings += [heading + side * 2 * math.pi * i / size for i in range(1, size + 1)]
    headings += [heading] * (n_line - cursor)
    h = np.asarray(headings)
    steps = np.column_stack([np.cos(h) * line_step, np.sin(h) * line_step, np.full(n_slots, dz)])
    path = start + np.vstack([np.zeros(3), np.cumsum(steps, axis=0)])
    if np.max(np.abs(path[-1] - end)) > 1e-6 * max(length_h, 1.0):
        return None
    path[-1] = end
    if _jammer_clearance(s, path) < 0:
        return None
    single = s.n_uavs == 1
    del single
    return path


def pursuit_path(s: Scenario, u: int, gts: list[int], speeds: int = _PURSUIT_SPEEDS) -> np.ndarray | None:
    """Waypoints (N+1, 3) of UAV ``u`` flying over its ground terminals ``gts`` (in passing order), then to its end.

    Heading-limited pursuit at a constant speed: each slot the heading turns towards the current
    target by at most ``alpha_max``; a target within one turn diameter counts as passed.  The speed
    is the first of a grid in ``[v_min, v_max]`` whose last step lands exactly on the end point within
    the speed and turn limits.  A fixed wing's optimum passes (or circles) over its terminals, which
    SCA cannot find from the straight line; this start lets it.  None when no speed fits.
    ``speeds``: how many speeds of the grid are tried (each simulates N slots).
    """
    lim = s.limits
    n_slots, dt = s.n_slots, s.slot_s
    start, end = np.asarray(s.starts[u], float), np.asarray(s.ends[u], float)
    if not gts or n_slots < 3:
        return None
    dz = (end[2] - start[2]) / n_slots
    alpha = math.radians(lim.turn_max_deg if lim.has_turn_limit else 180.0) * (1 - 1e-6)
    targets = [s.gt_positions[g][:2] for g in gts] + [end[:2]]
    first = targets[0] - start[:2]
    heading0 = math.atan2(first[1], first[0])
    tx, ty = [float(t[0]) for t in targets], [float(t[1]) for t in targets]
    last_target = len(targets) - 1
    for frac in np.linspace(0.02, 0.98, speeds):
        v = lim.v_min + frac * (lim.v_max - lim.v_min)
        step = math.sqrt(max((v * dt) ** 2 - dz**2, 0.0))
        capture = step / (2.0 * math.sin(min(alpha, math.pi / 2) / 2.0))  # about one turn diameter
        px, py, heading, k = float(start[0]), float(start[1]), heading0, 0
        xy = [(px, py)]
        for _ in range(n_slots - 1):  # plain floats: this loop runs N times for each of _PURSUIT_SPEEDS speeds
            while k < last_target and math.hypot(tx[k] - px, ty[k] - py) < capture:
                k += 1
            delta = (math.atan2(ty[k] - py, tx[k] - px) - heading + math.pi) % (2 * math.pi) - math.pi
            heading += min(max(delta, -alpha), alpha)
            px, py = px + step * math.cos(heading), py + step * math.sin(heading)
            xy.append((px, py))
        if k < last_target:
            continue
        pos = np.array([px, py])
        last = end[:2] - pos
        length = math.hypot(float(np.linalg.norm(last)), dz)
        if not (lim.v_min * dt * (1 + 1e-6) <= length <= lim.v_max * dt * (1 - 1e-6)):
            continue
        if lim.has_turn_limit:
            turn = abs((math.atan2(last[1], last[0]) - heading + math.pi) % (2 * math.pi) - math.pi)
            if math.degrees(turn) > lim.turn_max_deg - 1e-6:
                continue
        xy.append((float(end[0]), float(end[1])))
        path = np.column_stack([np.asarray(xy), start[2] + dz * np.arange(n_slots + 1)])
        path[-1] = end
        if not constraint_violations_single(s, path):
            return path
    return None


def loiter_starts(s: Scenario, count: int) -> list[tuple[float, InitialPoint]]:
    """The ``count`` best fixed-wing loiter starts over the choices of where each UAV loiters.

    :func:`loiter_path` fits only a few closed polygons in the slots its line leaves spare (plane_sitl:
    one), and which terminal gets one decides the local optimum SCA reaches from it.  Per UAV the
    choices are each of its terminals (of the straight lines' association) alone and all of them
    (loiter_path's own pick); over the UAVs every combination up to ``_LOITER_CANDIDATES``, a seeded
    sample beyond.  Each is scored by its true objective after the exact schedule-and-power block
    (no SCA solve) and starts from the association of :func:`initial_schedule` at ``P = p_mean``.
    Returns ``(score bit/Hz, start)`` pairs, best first; empty for rotary wings.
    """
    from mavplan.optimize.feasibility import link_quality
    from mavplan.optimize.schedule import schedule_and_power

    if s.limits.v_min <= 0 or not s.n_gts or count <= 0:
        return []
    straight = initial_point(s)
    own = [[int(k) for k in np.unique(straight.schedule[:, u]) if k != NO_GT] for u in range(s.n_uavs)]
    options: list[list[tuple[tuple[int, ...], np.ndarray]]] = []
    for u in range(s.n_uavs):
        opts: list[tuple[tuple[int, ...], np.ndarray]] = []
        for gts in [[g] for g in own[u]] + ([own[u]] if len(own[u]) > 1 else []):
            path = loiter_path(s, u, gts)
            if path is not None and not any(np.array_equal(path, other) for _, other in opts):
                opts.append((tuple(gts), path))
        options.append(opts or [((), straight.trajectories[u])])
    combos = list(itertools.product(*(range(len(o)) for o in options)))
    limit = _scoring_limit(s, _LOITER_CANDIDATES)
    if len(combos) > limit:
        rng = np.random.default_rng(0)
        combos = [combos[i] for i in sorted(rng.choice(len(combos), limit, replace=False))]
    p_mean = np.full((s.n_gts, s.n_slots), s.radio.p_mean_w)
    scored: list[tuple[float, InitialPoint]] = []
    for combo in combos:
        try:
            q, notes = separate_paths(s, np.array([options[u][i][1] for u, i in enumerate(combo)]))
        except JobError:
            continue
        if constraint_violations(s, q):
            continue
        schedule, assoc_notes = initial_schedule(s, q)
        score = schedule_and_power(link_quality(s, q), schedule, p_mean, s.radio.p_peak_w, s.radio.p_mean_w, s.slot_s).throughput
        where = ", ".join(f"{s.uav_names[u]}: {[s.gt_names[k] for k in options[u][i][0]]}" for u, i in enumerate(combo))
        notes = [f"initial paths: loiter polygons beside the ground terminals ({where})", *notes, *assoc_notes]
        scored.append((score, InitialPoint(q, schedule, p_mean.copy(), notes)))
    scored.sort(key=lambda item: -item[0])
    return scored[:count]


def visit_path(s: Scenario, u: int, gts: list[int], descend: bool = True) -> np.ndarray | None:
    """Waypoints (N+1, 3) of a rotary-wing UAV ``u`` (``v_min = 0``) that flies over its ground terminals ``gts``.

    Straight legs at ``_VISIT_SPEED_USE * v_max`` from the start to each terminal in turn and on to the
    end, hovering over each terminal for an equal share of the slots the legs leave (at least one,
    so every corner is a stop and C6 holds).  The altitude changes with the horizontal distance flown
    (none while hovering, C7): with ``descend``, down to ``h_min`` over the terminals where the climb
    limit allows, else linear in the distance flown.  The straight-line start lets the trajectory step pull a path only
    towards the terminals the first schedule gives it; this start realizes another association in
    the geometry itself.  None when the legs do not fit in ``T`` or a single-UAV constraint breaks.
    """
    lim = s.limits
    n_slots, dt = s.n_slots, s.slot_s
    if not gts or lim.v_min > 0:
        return None
    start, end = np.asarray(s.starts[u], float), np.asarray(s.ends[u], float)
    points = [start[:2]] + [np.asarray(s.gt_positions[g][:2], float) for g in gts] + [end[:2]]
    # hover at h_min (the optimum descends over its terminals) where the climb limit lets the legs get there
    tan_phi = math.tan(math.radians(lim.climb_max_deg)) * _RAMP_USE if lim.has_climb_limit else math.inf
    levels = [float(start[2])] + [lim.h_min] * len(gts) + [float(end[2])]
    lengths = [float(np.linalg.norm(b - a)) for a, b in zip(points[:-1], points[1:], strict=True)]
    reachable = all(abs(h1 - h0) <= tan_phi * length for h0, h1, length in zip(levels[:-1], levels[1:], lengths, strict=True))
    heights = levels if descend and reachable else None  # else the altitude is linear in the distance flown
    step = _VISIT_SPEED_USE * lim.v_max * dt
    if heights is None:
        legs = [max(1, math.ceil(length / step)) for length in lengths]
    else:
        legs = [max(1, math.ceil(math.hypot(length, h1 - h0) / step)) for h0, h1, length in zip(heights[:-1], heights[1:], lengths, strict=True)]
    spare = n_slots - sum(legs)
    if spare < len(gts):
        return None
    hover = [spare // len(gts) + (1 if i < spare % len(gts) else 0) for i in range(len(gts))]
    wp = [np.array([*points[0], start[2]])]
    for i, (a, b) in enumerate(zip(points[:-1], points[1:], strict=True)):
        z0 = heights[i] if heights is not None else 0.0
        z1 = heights[i + 1] if heights is not None else 0.0
        wp += [np.array([*(a + (b - a) * j / legs[i]), z0 + (z1 - z0) * j / legs[i]]) for j in range(1, legs[i] + 1)]
        if i < len(gts):
            wp += [wp[-1].copy() for _ in range(hover[i])]
    path = np.asarray(wp)
    if heights is None:
        flown = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(path[:, :2], axis=0), axis=1))])
        path[:, 2] = start[2] + (end[2] - start[2]) * flown / max(float(flown[-1]), 1e-9)
    path[-1] = end
    return None if constraint_violations_single(s, path) else path


def _scoring_limit(s: Scenario, most: int) -> int:
    """How many candidate starts to score: at most ``most``, within ``_SCORING_BUDGET_UAV_SLOTS``."""
    return max(_MIN_CANDIDATES, min(most, _SCORING_BUDGET_UAV_SLOTS // (s.n_uavs * s.n_slots)))


def association_candidates(s: Scenario, limit: int = _ASSOCIATION_CANDIDATES) -> list[tuple[tuple[int, ...], ...]]:
    """Associations to try as starts: per UAV an ordered tuple of ground terminals, each terminal to one UAV.

    Every assignment and order when there are at most ``limit`` of them (2 UAVs, 4 terminals: 120),
    else a seeded random sample of ``limit`` (deterministic).
    """
    U, K = s.n_uavs, s.n_gts
    if math.factorial(K) * math.comb(K + U - 1, U - 1) <= limit:  # ordered lists of K distinct terminals
        return [
            orders
            for owners in itertools.product(range(U), repeat=K)
            for orders in itertools.product(*(itertools.permutations([k for k in range(K) if owners[k] == u]) for u in range(U)))
        ]
    rng = np.random.default_rng(0)
    seen: set[tuple[tuple[int, ...], ...]] = set()
    for _ in range(50 * limit):
        if len(seen) >= limit:
            break
        owners, perm = rng.integers(0, U, size=K), rng.permutation(K)
        seen.add(tuple(tuple(int(k) for k in perm if owners[k] == u) for u in range(U)))
    return sorted(seen)


def visit_starts(s: Scenario, count: int) -> list[tuple[float, InitialPoint]]:
    """The ``count`` best rotary-wing visit starts (:func:`visit_path`) over :func:`association_candidates`, per altitude profile.

    Each candidate is scored by its true objective after the exact schedule-and-power block
    (no SCA solve, milliseconds each); the start carries that schedule and those powers.
    Returns ``(bit/Hz, start)`` pairs, the descending profile's first, each best first; empty for fixed wings.
    """
    from mavplan.optimize.feasibility import link_quality
    from mavplan.optimize.schedule import schedule_and_power

    if s.limits.v_min > 0 or not s.n_gts or count <= 0:
        return []
    p_mean = np.full((s.n_gts, s.n_slots), s.radio.p_mean_w)
    out: list[tuple[float, InitialPoint]] = []
    for descend in (True, False):
        scored: list[tuple[float, InitialPoint]] = []
        cache: dict[tuple[int, tuple[int, ...]], np.ndarray | None] = {}
        for cand in association_candidates(s, _scoring_limit(s, _ASSOCIATION_CANDIDATES)):
            paths = []
            for u, gts in enumerate(cand):
                if (u, gts) not in cache:
                    cache[(u, gts)] = visit_path(s, u, list(gts), descend) if gts else single_uav_path(s, u)[0]
                paths.append(cache[(u, gts)])
            if any(p is None for p in paths):
                continue
            try:
                q, _ = separate_paths(s, np.array(paths))
            except JobError:
                continue
            if constraint_violations(s, q):
                continue
            update = schedule_and_power(link_quality(s, q), _visit_schedule(s, cand), p_mean, s.radio.p_peak_w, s.radio.p_mean_w, s.slot_s)
            described = ", ".join(f"{s.uav_names[u]}: {[s.gt_names[k] for k in gts]}" for u, gts in enumerate(cand))
            how = "descending to h_min" if descend else "at the altitude of their lines"
            note = f"initial paths fly over the ground terminals ({described}) and hover there {how}"
            scored.append((update.throughput, InitialPoint(q, update.schedule, update.power_w, [note])))
        scored.sort(key=lambda item: -item[0])
        out += scored[:count]
    return out


def _visit_schedule(s: Scenario, cand: tuple[tuple[int, ...], ...]) -> np.ndarray:
    """Each UAV's terminals over equal contiguous shares of the slots (C4: later UAVs yield)."""
    schedule = np.full((s.n_slots, s.n_uavs), NO_GT, dtype=int)
    for u, gts in enumerate(cand):
        for i, k in enumerate(gts):
            lo, hi = (i * s.n_slots) // len(gts), ((i + 1) * s.n_slots) // len(gts)
            schedule[lo:hi, u] = k
    for n in range(s.n_slots):
        row = schedule[n]
        for u in range(s.n_uavs):
            if row[u] != NO_GT and row[u] in row[:u]:
                row[u] = NO_GT
    return schedule


def constraint_violations_single(s: Scenario, path: np.ndarray) -> bool:
    """Whether one UAV's path breaks C2, C3, C6, C7, C9 or C10 (the pair constraint C8 aside)."""
    lim = s.limits
    d = np.diff(path, axis=0)
    length = np.linalg.norm(d, axis=-1)
    if length.max() > lim.v_max * s.slot_s + 1e-9 or (lim.v_min > 0 and length.min() < lim.v_min * s.slot_s - 1e-9):
        return True
    if path[:, 2].min() < lim.h_min - 1e-9 or path[:, 2].max() > lim.h_max + 1e-9:
        return True
    if lim.has_turn_limit and model.turn_angles_deg(path[None]).max() > lim.turn_max_deg:
        return True
    if lim.has_climb_limit and np.any(np.abs(d[:, 2]) > math.tan(math.radians(lim.climb_max_deg)) * np.linalg.norm(d[:, :2], axis=-1)):
        return True
    return _jammer_clearance(s, path) < 0


def _jammer_clearance(s: Scenario, path: np.ndarray) -> float:
    """Smallest distance (m) beyond ``jammer_margin`` from any uncertainty region (inf without jammers)."""
    if not s.n_jammers:
        return math.inf
    return float(signed_jammer_distance(s, path).min() - s.limits.jammer_margin)


# --------------------------------------------------------------------------- separation


def feasible_paths(s: Scenario, trajectories: np.ndarray, max_steps: int | None = None) -> tuple[np.ndarray, list[str]]:
    """The initial trajectories (U, N+1, 3) m made feasible: vertical tents first, else feasibility restoration.

    The tents (:func:`separate_paths`) keep the horizontal paths and are tried first;
    when they cannot separate a pair (a band thinner than ``d_min``, the climb limit,
    several UAVs meeting at one point) or another constraint is still broken (a path
    through a jammer's margin), :func:`mavplan.optimize.restore.restore_feasibility`
    moves the waypoints in all three dimensions until every true constraint holds,
    or raises a JobError naming what is still violated.  ``max_steps``: the restoration's
    phase-1 steps at most (None: its own limit).
    """
    paths = np.array(trajectories, dtype=float)
    try:
        q, notes = separate_paths(s, paths)
    except JobError as exc:
        q, notes, tried = paths, [], f"vertical tents failed: {exc}"
    else:
        problems = constraint_violations(s, q)
        if not problems:
            return q, notes
        tried = "after vertical tents still " + "; ".join(problems)
    from mavplan.optimize.restore import restore_feasibility

    fixed = restore_feasibility(s, q, tried=tried) if max_steps is None else restore_feasibility(s, q, max_steps, tried=tried)
    notes.append(
        f"initial paths restored to feasibility ({tried}): {fixed.steps} phase-1 SCA step(s) "
        f"({fixed.accepted} accepted, {fixed.seconds:.2f} s) moved waypoints by up to "
        f"{float(np.abs(fixed.trajectories - q).max()):.1f} m"
    )
    return fixed.trajectories, notes


def separate_paths(s: Scenario, trajectories: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """Move UAVs vertically (tents) until every pair is ``d_min`` apart between waypoints too."""
    q = np.array(trajectories, dtype=float)
    lim = s.limits
    notes: list[str] = []
    if s.n_uavs < 2 or lim.d_min <= 0:
        return q, notes
    target = SEPARATION_FACTOR * lim.d_min
    for _ in range(4 * s.n_uavs**2):
        pairs, seg = model.pair_min_distance_between_waypoints(q)
        if seg.min() >= lim.d_min * (1 + 1e-3):
            return q, notes
        p, i = np.unravel_index(np.argmin(seg), seg.shape)
        u, v = pairs[p]
        # the plateau covers the contiguous run of close segments around the worst one
        run = _contiguous_run(seg[p] < target, int(i))
        first, last = run[0], run[1] + 1
        note = _separate_pair(s, q, int(u), int(v), first, last, target)
        if note is None and target > _FALLBACK_FACTOR * lim.d_min:  # a smaller margin may fit the altitude band
            note = _separate_pair(s, q, int(u), int(v), first, last, _FALLBACK_FACTOR * lim.d_min)
        if note is None:
            raise JobError(
                f"cannot separate the initial paths of {s.uav_names[u]} and {s.uav_names[v]} "
                f"({seg[p, i]:.1f} m apart around slot {i + 1}) within [h_min, h_max] and the climb limit "
                f"(tried lowering or raising either UAV, and moving both apart vertically)"
            )
        notes.append(f"{note} to keep d_min = {lim.d_min:g} m (straight lines came {seg[p, i]:.1f} m apart)")
    raise JobError("cannot separate the initial paths: too many conflicts")


def _separate_pair(s: Scenario, q: np.ndarray, u: int, v: int, first: int, last: int, target: float) -> str | None:
    """Open a vertical gap of ``target`` m between UAVs ``u`` and ``v`` over waypoints ``first..last`` (in place).

    Tries, in order: one UAV lowered or raised by the whole gap (either UAV), then
    both moved apart (one up, one down) sharing the gap in several proportions,
    which fits when neither altitude margin alone is large enough (two UAVs at
    120 m in [80, 150] m that need 50 m: 95 m and 145 m).  Returns a note saying
    what was done, or None (``q`` untouched) when nothing fits.
    """
    names = s.uav_names
    for mover, other in ((v, u), (u, v)):
        for direction in (-1.0, 1.0):
            tent = _tent(s, q[mover], q[other], first, last, direction, target)
            if tent is not None:
                q[mover, :, 2] += tent
                return (
                    f"initial paths separated: {names[mover]} {'lowered' if direction < 0 else 'raised'} by up to "
                    f"{np.abs(tent).max():.1f} m around slots {first}-{last} from {names[other]}"
                )
    for up, down in ((u, v), (v, u)):
        need = float(np.max(target - (q[up, first : last + 1, 2] - q[down, first : last + 1, 2])))
        if need <= 0:
            continue
        for share in _SPLIT_SHARES:
            tent_up = _tent(s, q[up], q[down], first, last, 1.0, target, amplitude=share * need)
            tent_down = _tent(s, q[down], q[up], first, last, -1.0, target, amplitude=(1.0 - share) * need)
            if tent_up is not None and tent_down is not None:
                q[up, :, 2] += tent_up
                q[down, :, 2] += tent_down
                return (
                    f"initial paths separated: {names[up]} raised by up to {np.abs(tent_up).max():.1f} m and "
                    f"{names[down]} lowered by up to {np.abs(tent_down).max():.1f} m around slots {first}-{last}"
                )
    return None


def _contiguous_run(mask: np.ndarray, at: int) -> tuple[int, int]:
    lo = hi = at
    while lo > 0 and mask[lo - 1]:
        lo -= 1
    while hi < len(mask) - 1 and mask[hi + 1]:
        hi += 1
    return lo, hi


def _tent(
    s: Scenario,
    path: np.ndarray,
    other: np.ndarray,
    first: int,
    last: int,
    direction: float,
    target: float,
    amplitude: float | None = None,
) -> np.ndarray | None:
    """Vertical offsets (N+1,) m lifting/lowering ``path`` over waypoints ``first..last``, or None if they do not fit.

    The plateau height is ``amplitude`` m, or by default what opens a vertical gap of
    ``target`` m to ``other`` on its own.
    """
    lim = s.limits
    n_slots, dt = s.n_slots, s.slot_s
    if amplitude is None:
        gap = direction * (path[first : last + 1, 2] - other[first : last + 1, 2])
        amplitude = float(np.max(target - gap))
    amplitude = max(amplitude, 0.0)
    steps = np.diff(path, axis=0)
    horiz = np.linalg.norm(steps[:, :2], axis=-1)
    level = np.abs(steps[:, 2])
    slope = np.sqrt(np.maximum((lim.v_max * dt) ** 2 - horiz**2, 0.0)) - level
    if lim.has_climb_limit:
        slope = np.minimum(slope, math.tan(math.radians(lim.climb_max_deg)) * horiz - level)
    slope_max = _RAMP_USE * float(slope.min())
    if slope_max <= 0:
        return None
    width = max(1, math.ceil(amplitude / slope_max))
    if first - width < 0 or last + width > n_slots:
        return None
    n = np.arange(n_slots + 1)
    outside = np.maximum.reduce([first - n, n - last, np.zeros_like(n)])
    offset = direction * amplitude * np.clip(1.0 - outside / width, 0.0, 1.0)
    z = path[:, 2] + offset
    if z.min() < lim.h_min or z.max() > lim.h_max:
        return None
    return offset


# --------------------------------------------------------------------------- association


def initial_schedule(s: Scenario, trajectories: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """The initial association as a schedule (N, U) (GT index or -1), and a note on how it was made."""
    n_slots = s.n_slots
    schedule = np.full((n_slots, s.n_uavs), NO_GT, dtype=int)
    notes: list[str] = []
    if s.initial_association is not None:
        order = {name: [s.gt_names.index(g) for g in s.initial_association.get(name, ())] for name in s.uav_names}
        source = "scenario initial.association"
    else:
        order = _association_from_geometry(s, trajectories)
        source = "geometry (each GT to the UAV passing nearest, in passing order)"
    for u, name in enumerate(s.uav_names):
        gts = order[name]
        for i, k in enumerate(gts):
            lo, hi = (i * n_slots) // len(gts), ((i + 1) * n_slots) // len(gts)
            schedule[lo:hi, u] = k
    # C4: a GT talks to at most one UAV per slot; later UAVs yield
    for n in range(n_slots):
        seen: set[int] = set()
        for u in range(s.n_uavs):
            k = schedule[n, u]
            if k == NO_GT:
                continue
            if k in seen:
                schedule[n, u] = NO_GT
                notes.append(f"initial association: {s.gt_names[k]} already heard by another UAV in slot {n + 1}; {s.uav_names[u]} listens to nobody")
            seen.add(int(k))
    described = ", ".join(f"{name}: {[s.gt_names[k] for k in order[name]]}" for name in s.uav_names)
    notes.insert(0, f"initial association from {source}: {described}")
    return schedule, notes


def _association_from_geometry(s: Scenario, trajectories: np.ndarray) -> dict[str, list[int]]:
    served = np.asarray(trajectories)[:, 1:, :]  # (U, N, 3)
    dist = np.linalg.norm(served[:, :, None, :] - s.gt_positions[None, None], axis=-1)  # (U, N, K)
    nearest_uav = np.argmin(dist.min(axis=1), axis=0)  # (K,)
    order: dict[str, list[int]] = {}
    for u, name in enumerate(s.uav_names):
        gts = [k for k in range(s.n_gts) if nearest_uav[k] == u]
        gts.sort(key=lambda k: int(np.argmin(dist[u, :, k])))
        order[name] = gts
    return order
