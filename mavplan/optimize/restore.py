"""Feasibility restoration of the initial trajectories: a phase-1 SCA on the total constraint violation.

The straight lines (or the loiter paths) of the initial point can break C8 where
two UAVs meet, and the vertical tents of :mod:`mavplan.optimize.init` cannot
always repair it: an altitude band thinner than ``d_min``, a climb limit too
tight for the time available, several UAVs converging on one point.  This
module moves the waypoints in all three dimensions (start and end fixed, C1)
to a point where every true constraint of
:func:`~mavplan.optimize.feasibility.constraint_violations` holds.

Method (phase 1 of SCA).  Every constraint row of C2, C3, C6, C7, C8, C9, C10
gets a nonnegative slack; each step solves the convex problem

    minimize  sum of weighted slacks + a small pull towards the op
    s.t.      every row in the trajectory step's conservative form (C2, C3 exact;
              C6 Young's bound or a cone for zero-length steps; C7 and C9 and
              C10 by tangents; C8 ``e.r >= d`` at both ends of each segment),
              relaxed by its slack, inside a box trust region around the op.

The surrogates (:mod:`mavplan.optimize.surrogates`) are inner approximations
that are tight at the op, so the slacks at the op equal the true violations and
at the candidate bound them from above: the total true violation never rises.
A step is accepted only when it falls (else the trust region halves).  Where
two UAVs meet exactly (the closest-approach direction is undefined) the
separation direction is horizontal and perpendicular to their relative motion,
so the pair is pushed apart sideways, one left and one right: the detour a flat
altitude band needs.  Rows that cannot reach their bound inside the trust
region are left out (exactly, by the triangle inequality).

The targets keep a margin inside the true limits (``RESTORE_SEPARATION_FACTOR
d_min`` for C8, ``INWARD_M`` elsewhere) so the point handed to the trajectory
step is strictly inside.  CVXPY is imported inside :func:`restore_feasibility`
only (the ordinary ``mavplan plan`` path does not load it for this module).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field

import numpy as np

from mavplan import model
from mavplan.errors import JobError
from mavplan.optimize import surrogates as sg
from mavplan.optimize.feasibility import constraint_violations
from mavplan.scenario import Scenario

SCALE_M = 100.0  # solver length unit (m)
INWARD_M = 1e-3  # the targets of C2, C6, C7, C9, C10 keep this far inside the true limits (m)
RESTORE_SEPARATION_FACTOR = 1.1  # C8 is restored to this multiple of d_min
MAX_STEPS = 80  # phase-1 SCA steps before giving up
TRUST_MIN_M = 1e-2
KEEP_WEIGHT = 100.0  # merit weight of the families that hold at the start (those violated weigh 1)
PULL = 1e-3  # weight of the squared move (solver units) that keeps the steps small
_STALL_STEPS = 6  # give up after this many accepted steps that each lower the violation by < 1e-6 relative
_DEGENERATE_M = 1e-6  # a closest approach shorter than this has no direction (m)


@dataclass
class Restoration:
    """The restored trajectories (U, N+1, 3) m and how the restoration went."""

    trajectories: np.ndarray
    steps: int  # convex solves
    accepted: int  # steps that lowered the violation
    seconds: float
    violation_before: float  # the total weighted violation of the targets (m) at the start
    history: list[float] = field(default_factory=list)  # the total violation after each accepted step (m)


# --------------------------------------------------------------------------- the violation, row by row


def _pairs(n_uavs: int) -> tuple[np.ndarray, np.ndarray]:
    pairs = [(u, v) for u in range(n_uavs) for v in range(u + 1, n_uavs)]
    if not pairs:
        return np.zeros(0, int), np.zeros(0, int)
    iu, iv = np.array(pairs).T
    return iu, iv


def _closest(r0: np.ndarray, r1: np.ndarray) -> np.ndarray:
    """The relative position at closest approach over each segment r0 -> r1 (..., 3)."""
    dr = r1 - r0
    dd = np.sum(dr * dr, axis=-1)
    t = np.where(dd > 0, -np.sum(r0 * dr, axis=-1) / np.where(dd > 0, dd, 1.0), 0.0)
    return r0 + np.clip(t, 0.0, 1.0)[..., None] * dr


def row_violations(s: Scenario, q: np.ndarray, d_sep: float, inward: float) -> dict[str, np.ndarray]:
    """Per family, how far (m, >= 0) each row misses its target: ``d_sep`` for C8, ``inward`` inside the others.

    Shapes: C2, C7, C9 (U, N) per step; C3 (U, N+1) per waypoint; C6 (U, N-1) per
    pair of consecutive steps, as ``(cos(alpha) |a||b| - a.b) / (v_max dt)``, which
    is a length; C8 (P, N) per pair segment; C10 (U, N+1, J).  At the op these are
    exactly the slacks of the restoration problem.
    """
    lim = s.limits
    dt = s.slot_s
    d = np.diff(q, axis=1)
    length = np.linalg.norm(d, axis=-1)
    h = d[..., :2]
    out: dict[str, np.ndarray] = {}
    out["C2"] = np.maximum(length - (lim.v_max * dt - inward), 0.0)
    out["C3"] = np.maximum(np.maximum(lim.h_min - q[..., 2], q[..., 2] - lim.h_max), 0.0)
    if lim.v_min > 0:
        out["C9"] = np.maximum(lim.v_min * dt + inward - length, 0.0)
    if lim.has_climb_limit:
        out["C7"] = np.maximum(np.abs(d[..., 2]) - math.tan(math.radians(lim.climb_max_deg)) * np.linalg.norm(h, axis=-1) + inward, 0.0)
    if lim.has_turn_limit and s.n_slots >= 2:
        a, b = h[:, 1:], h[:, :-1]
        cos_alpha = math.cos(math.radians(lim.turn_max_deg))
        gap = cos_alpha * np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1) - np.sum(a * b, axis=-1)
        out["C6"] = np.maximum(gap / (lim.v_max * dt) + inward, 0.0)
    if s.n_uavs > 1 and lim.d_min > 0:
        iu, iv = _pairs(s.n_uavs)
        rel = q[iu] - q[iv]
        out["C8"] = np.maximum(d_sep - np.linalg.norm(_closest(rel[:, :-1], rel[:, 1:]), axis=-1), 0.0)
    if s.n_jammers:
        rho = np.linalg.norm(q[..., None, :] - s.jammer_positions, axis=-1) - s.jammer_radii
        out["C10"] = np.maximum(lim.jammer_margin + inward - rho, 0.0)
    return out


def total_violation(s: Scenario, q: np.ndarray, d_sep: float, weights: dict[str, float] | None = None, inward: float = INWARD_M) -> float:
    """The weighted sum (m) of every row's miss of its target: the merit the restoration lowers."""
    rows = row_violations(s, q, d_sep, inward)
    return float(sum((weights or {}).get(f, 1.0) * float(v.sum()) for f, v in rows.items()))


def describe_violations(s: Scenario, q: np.ndarray, limit: int = 3) -> list[str]:
    """The worst rows of each violated true constraint, naming UAVs and slots (for error messages)."""
    lim = s.limits
    names = s.uav_names
    rows = row_violations(s, q, lim.d_min, 0.0)
    out: list[str] = []
    what = {
        "C2": "step longer than v_max dt",
        "C3": "altitude outside [h_min, h_max]",
        "C6": "turn over alpha_max",
        "C7": "climb over phi_max",
        "C9": "step shorter than v_min dt",
        "C10": "inside the jammer margin",
    }
    iu, iv = _pairs(s.n_uavs)
    turns = model.turn_angles_deg(q)
    for family, v in rows.items():
        tol = 1e-5
        bad = np.argwhere(v > tol)
        if not len(bad):
            continue
        order = np.argsort(-v[tuple(bad.T)])[:limit]
        items = []
        for idx in bad[order]:
            miss = float(v[tuple(idx)])
            if family == "C8":
                p, n = int(idx[0]), int(idx[1])
                items.append(f"{names[iu[p]]} and {names[iv[p]]} {lim.d_min - miss:.1f} m apart in slot {n + 1} (d_min = {lim.d_min:g} m)")
            elif family == "C10":
                u, n, j = (int(x) for x in idx)
                items.append(f"{names[u]} at waypoint {n} {miss:.2f} m inside the margin of {s.jammer_names[j]}")
            elif family == "C3":
                u, n = int(idx[0]), int(idx[1])
                items.append(f"{names[u]} at waypoint {n} {miss:.2f} m outside [{lim.h_min:g}, {lim.h_max:g}] m")
            elif family == "C6":
                u, n = int(idx[0]), int(idx[1])
                items.append(f"{names[u]} turns {float(turns[u, n]):.2f} deg after slot {n + 1} (alpha_max = {lim.turn_max_deg:g} deg)")
            else:
                u, n = int(idx[0]), int(idx[1])
                items.append(f"{names[u]} in slot {n + 1} by {miss:.3g} m")
        more = f" and {len(bad) - len(items)} more" if len(bad) > len(items) else ""
        out.append(f"{family} ({what.get(family, 'separation')}): " + "; ".join(items) + more)
    return out


# --------------------------------------------------------------------------- directions at the op


def separation_directions(r0: np.ndarray, r1: np.ndarray) -> np.ndarray:
    """Unit separation direction per pair segment (M, 3), as the trajectory step's, with a sideways fallback.

    Where the closest approach is (near) zero, the direction is horizontal and
    perpendicular to the relative motion ``r1 - r0`` (to its left, so the pair
    ``(u, v)`` parts with ``u`` to the left of ``v``'s relative track); when the
    relative motion has no horizontal part either, east.
    """
    e = sg.segment_separation_direction(r0, r1)
    closest = np.linalg.norm(_closest(r0, r1), axis=-1)
    degenerate = closest < _DEGENERATE_M
    if np.any(degenerate):
        dr = (r1 - r0)[:, :2]
        side, n = sg.unit_rows(np.column_stack([-dr[:, 1], dr[:, 0]]), 1e-9)
        side = np.where((n > 1e-9)[:, None], side, [1.0, 0.0])
        e = np.where(degenerate[:, None], np.column_stack([side, np.zeros(len(e))]), e)
    return e


# --------------------------------------------------------------------------- one convex step


def _step(s: Scenario, q: np.ndarray, trust: float, d_sep: float, inward: float, weights: dict[str, float]):
    """Solve one phase-1 subproblem around ``q``; the candidate (U, N+1, 3) m or None if the solve failed."""
    import cvxpy as cp  # lazily: only a start that needs restoring pays for it

    lim = s.limits
    U, N1, _ = q.shape
    N = N1 - 1
    L = SCALE_M
    dt = s.slot_s
    x = cp.Variable((U * N1, 3), name="waypoints")
    x_op = q.reshape(-1, 3) / L
    rows = np.arange(U * N1).reshape(U, N1)
    i1, i0 = rows[:, 1:].ravel(), rows[:, :-1].ravel()
    d = x[i1] - x[i0]  # (U*N, 3) steps
    d_op = np.diff(q, axis=1).reshape(-1, 3)
    ends = np.concatenate([rows[:, 0], rows[:, -1]])
    cons = [x[ends] == x_op[ends], cp.abs(x - x_op) <= trust / L]
    penalties: list[cp.Expression] = []

    def slack(n: int, family: str) -> cp.Variable:
        v = cp.Variable(n, nonneg=True)
        penalties.append(weights.get(family, 1.0) * cp.sum(v))
        return v

    # C2 (exact) and C3 (exact)
    cons.append(cp.norm(d, 2, axis=1) <= (lim.v_max * dt - inward) / L + slack(U * N, "C2"))
    cons.append(x[:, 2] >= lim.h_min / L - slack(U * N1, "C3"))
    cons.append(x[:, 2] <= lim.h_max / L + slack(U * N1, "C3"))
    # C9: the tangent of ||d|| at the op
    if lim.v_min > 0:
        vdir = sg.unit_rows(d_op)[0]
        cons.append(cp.sum(cp.multiply(vdir, d), axis=1) >= (lim.v_min * dt + inward) / L - slack(U * N, "C9"))
    # C7: |d_z| <= tan(phi) h_op.h / |h_op|
    if lim.has_climb_limit:
        cdir = sg.climb_direction(d_op[:, :2], lim.climb_max_deg)
        cons.append(cp.sum(cp.multiply(cdir, d[:, :2]), axis=1) - cp.abs(d[:, 2]) >= inward / L - slack(U * N, "C7"))
    # C6: consecutive horizontal steps (n, n-1)
    if lim.has_turn_limit and N >= 2:
        steps = np.arange(U * N).reshape(U, N)
        ta, tb = steps[:, 1:].ravel(), steps[:, :-1].ravel()
        a, b = d[ta][:, :2], d[tb][:, :2]
        tl = sg.turn_linearization(d_op[ta, :2], d_op[tb, :2], lim.turn_max_deg, _fallback_axes(d_op[:, :2], U, N))
        s0 = tl.sum_op / L
        dot_lin = (2 * cp.sum(cp.multiply(s0, a + b), axis=1) - np.sum(s0**2, axis=-1)) / 4
        length_unit = lim.v_max * dt / L  # a C6 row's slack in m^2 / (v_max dt), as in row_violations
        if tl.cos_alpha >= 0:
            young = np.nonzero(tl.young)[0]
            cone = np.nonzero(~tl.young)[0]
            if len(young):
                th = tl.theta[young][:, None]
                quad = (
                    cp.sum(cp.square(a[young] - b[young]), axis=1) / 4
                    + tl.cos_alpha / 2 * cp.sum(cp.square(cp.multiply(np.sqrt(th), a[young])), axis=1)
                    + tl.cos_alpha / 2 * cp.sum(cp.square(cp.multiply(1 / np.sqrt(th), b[young])), axis=1)
                )
                cons.append(quad - dot_lin[young] <= length_unit * (slack(len(young), "C6") - inward / L))
            if len(cone):
                half = math.cos(math.radians(lim.turn_max_deg) / 2)
                axis = tl.axis[cone]
                for side in (a[cone], b[cone]):
                    cons.append(cp.sum(cp.multiply(axis, side), axis=1) - half * cp.norm(side, 2, axis=1) >= -slack(len(cone), "C6"))
        else:
            nu = -tl.cos_alpha
            xa = cp.sum(cp.multiply(tl.dir_a, a), axis=1)
            yb = cp.sum(cp.multiply(tl.dir_b, b), axis=1)
            sig = tl.proj_sum / L
            prod_lb = (2 * cp.multiply(sig, xa + yb) - sig**2 - cp.square(xa - yb)) / 4
            margin = dot_lin - cp.sum(cp.square(a - b), axis=1) / 4 + nu * prod_lb
            cons.append(margin >= length_unit * (inward / L - slack(len(ta), "C6")))
            cons += [xa >= -slack(len(ta), "C6"), yb >= -slack(len(ta), "C6")]
    reach = math.sqrt(3.0) * trust
    # C8: e.r >= d_sep at both ends of each segment that can come within d_sep inside the trust region
    if U > 1 and lim.d_min > 0:
        iu, iv = _pairs(U)
        rel = q[iu] - q[iv]
        r0, r1 = rel[:, :-1].reshape(-1, 3), rel[:, 1:].reshape(-1, 3)
        closest = np.linalg.norm(_closest(r0, r1), axis=-1)
        keep = np.nonzero(closest - 2 * reach < d_sep)[0]
        if len(keep):
            e = separation_directions(r0[keep], r1[keep])
            p, n = np.divmod(keep, N)
            ra = x[rows[iu[p], n]] - x[rows[iv[p], n]]
            rb = x[rows[iu[p], n + 1]] - x[rows[iv[p], n + 1]]
            sl = slack(len(keep), "C8")
            cons.append(cp.sum(cp.multiply(e, ra), axis=1) >= d_sep / L - sl)
            cons.append(cp.sum(cp.multiply(e, rb), axis=1) >= d_sep / L - sl)
    # C10: the tangent of ||q - c_j|| where the margin is within reach
    if s.n_jammers:
        flat = q.reshape(-1, 3)
        diff = flat[:, None, :] - s.jammer_positions[None]
        rho = np.linalg.norm(diff, axis=-1) - s.jammer_radii[None]
        wp, jam = np.nonzero(rho - reach < lim.jammer_margin + inward)
        if len(wp):
            e = sg.unit_rows(diff[wp, jam])[0]
            offset = (np.sum(e * s.jammer_positions[jam], axis=-1) + s.jammer_radii[jam] + lim.jammer_margin + inward) / L
            cons.append(cp.sum(cp.multiply(e, x[wp]), axis=1) >= offset - slack(len(wp), "C10"))
    objective = cp.sum(cp.hstack(penalties)) * L + PULL * cp.sum_squares(x - x_op)
    problem = cp.Problem(cp.Minimize(objective), cons)
    try:
        with warnings.catch_warnings():  # optimal_inaccurate: the candidate is judged on the true violation
            warnings.filterwarnings("ignore", message="Solution may be inaccurate", category=UserWarning)
            problem.solve(solver=cp.CLARABEL)
    except cp.error.SolverError:
        return None
    if problem.status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or x.value is None:
        return None
    out = np.asarray(x.value, dtype=float).reshape(U, N1, 3) * L
    out[:, 0], out[:, -1] = q[:, 0], q[:, -1]  # C1 exactly
    out[..., 2] = np.clip(out[..., 2], lim.h_min, lim.h_max)  # C3 exactly (solver residuals of ~1e-8 units)
    return out


def _fallback_axes(h: np.ndarray, U: int, N: int) -> np.ndarray:
    """Per turning pair, the latest usable horizontal step direction at or before it (else east)."""
    unit, norm = sg.unit_rows(h, sg.TINY_STEP_M)
    unit = unit.reshape(U, N, 2)
    usable = (norm > sg.TINY_STEP_M).reshape(U, N)
    idx = np.where(usable, np.arange(N)[None], -1)
    last = np.maximum.accumulate(idx, axis=1)
    out = np.where((last >= 0)[..., None], np.take_along_axis(unit, np.maximum(last, 0)[..., None], axis=1), [1.0, 0.0])
    return out[:, 1:].reshape(-1, 2)


# --------------------------------------------------------------------------- the loop


def restore_feasibility(s: Scenario, trajectories: np.ndarray, max_steps: int = MAX_STEPS, tried: str = "") -> Restoration:
    """Trajectories meeting every true constraint, found by phase-1 SCA from ``trajectories`` (U, N+1, 3) m.

    The families violated at the start are weighted 1 in the merit, the others
    ``KEEP_WEIGHT`` (an exact penalty: what holds keeps holding unless only breaking it
    helps), so a failure names the constraint that could not be met.  Raises
    :class:`~mavplan.errors.JobError` naming the constraints, UAVs and slots still
    violated when no feasible point is reached (``tried`` says what came before, for the message).
    """
    t0 = time.perf_counter()
    lim = s.limits
    q = np.array(trajectories, dtype=float)
    d_sep = RESTORE_SEPARATION_FACTOR * lim.d_min
    start_rows = row_violations(s, q, d_sep, INWARD_M)
    weights = {f: (1.0 if float(v.max(initial=0.0)) > 0 else KEEP_WEIGHT) for f, v in start_rows.items()}
    trust = max(2.0 * d_sep, 0.5 * lim.v_max * s.slot_s, 10.0)
    trust_max = 4.0 * trust
    merit = total_violation(s, q, d_sep, weights)
    before = merit
    history: list[float] = []
    steps = accepted = stalled = 0
    while steps < max_steps and merit > 1e-9 and trust >= TRUST_MIN_M:
        steps += 1
        candidate = _step(s, q, trust, d_sep, INWARD_M, weights)
        new = math.inf if candidate is None else total_violation(s, candidate, d_sep, weights)
        if candidate is not None and new < merit:
            stalled = stalled + 1 if merit - new < 1e-6 * max(merit, 1.0) else 0
            q, merit = candidate, new
            accepted += 1
            history.append(merit)
            trust = min(1.5 * trust, trust_max)
            if stalled >= _STALL_STEPS:
                break
        else:
            trust /= 2.0
    seconds = time.perf_counter() - t0
    problems = constraint_violations(s, q)
    if problems:
        detail = describe_violations(s, q) or problems
        first = sorted(f for f, w in weights.items() if w == 1.0)
        raise JobError(
            "cannot find a feasible initial point: " + "; ".join(detail) + f" ({tried + '; ' if tried else ''}"
            f"then {steps} steps of feasibility restoration, moving every waypoint horizontally and vertically "
            f"to minimize the violation of {', '.join(first)} while keeping the others, left {merit:.3g} m of it)"
        )
    return Restoration(q, steps, accepted, seconds, before, history)
