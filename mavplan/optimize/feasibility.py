"""The true trajectory constraints C1-C3, C6-C10 (MODEL.md), evaluated with mavplan.model.

The optimizer accepts an SCA step only when these hold; the tolerances are
tighter than the checker's (1e-3 m, 1e-4 rad), so an accepted plan passes it.
"""

from __future__ import annotations

import numpy as np

from mavplan import model
from mavplan.scenario import Scenario

DIST_TOL_M = 1e-5  # metres, for lengths and distances
ANGLE_TOL_DEG = 1e-4  # degrees
# A horizontal step shorter than this has no direction for C6 (the checker skips turns at steps under its
# 1e-3 m length tolerance); a solver leaves ~1e-7 m of noise in a hover step, whose "direction" is random.
TINY_TURN_STEP_M = 1e-4


def constraint_violations(s: Scenario, trajectories: np.ndarray, dist_tol: float = DIST_TOL_M) -> list[str]:
    """One human-readable line per violated constraint family (empty when the trajectories are feasible)."""
    q = np.asarray(trajectories, dtype=float)
    lim = s.limits
    dt = s.slot_s
    out: list[str] = []
    if q.shape != (s.n_uavs, s.n_slots + 1, 3) or not np.all(np.isfinite(q)):
        return [f"trajectories: shape {q.shape} or non-finite values, expected ({s.n_uavs}, {s.n_slots + 1}, 3)"]
    if np.max(np.abs(q[:, 0] - s.starts)) > 1e-9 or np.max(np.abs(q[:, -1] - s.ends)) > 1e-9:
        out.append("C1: start or end point moved")
    step = np.linalg.norm(model.steps(q), axis=-1)
    if step.max() > lim.v_max * dt + dist_tol:
        out.append(f"C2: a step of {step.max():.6f} m > v_max dt = {lim.v_max * dt:g} m")
    if lim.v_min > 0 and step.min() < lim.v_min * dt - dist_tol:
        out.append(f"C9: a step of {step.min():.6f} m < v_min dt = {lim.v_min * dt:g} m")
    z = q[..., 2]
    if z.min() < lim.h_min - dist_tol or z.max() > lim.h_max + dist_tol:
        out.append(f"C3: altitude range [{z.min():.4f}, {z.max():.4f}] outside [{lim.h_min:g}, {lim.h_max:g}] m")
    if lim.has_turn_limit and q.shape[1] > 2:
        turn = model.turn_angles_deg(q, min_step_m=TINY_TURN_STEP_M)
        if turn.max() > lim.turn_max_deg + ANGLE_TOL_DEG:
            out.append(f"C6: a turn of {turn.max():.5f} deg > {lim.turn_max_deg:g} deg")
    if lim.has_climb_limit:
        d = model.steps(q)
        excess = np.abs(d[..., 2]) - np.tan(np.radians(lim.climb_max_deg)) * np.linalg.norm(d[..., :2], axis=-1)
        if excess.max() > dist_tol:
            out.append(f"C7: a climb exceeds {lim.climb_max_deg:g} deg by {excess.max():.2e} m")
    if s.n_uavs > 1 and lim.d_min > 0:
        _, between = model.pair_min_distance_between_waypoints(q)
        if between.min() < lim.d_min - dist_tol:
            out.append(f"C8: two UAVs {between.min():.4f} m apart < d_min = {lim.d_min:g} m")
    if s.n_jammers:
        rho = signed_jammer_distance(s, q)
        if rho.min() < lim.jammer_margin - dist_tol:
            out.append(f"C10: {rho.min():.4f} m from an uncertainty region < margin {lim.jammer_margin:g} m")
    return out


def signed_jammer_distance(s: Scenario, trajectories: np.ndarray) -> np.ndarray:
    """Distance (m) of each waypoint outside each uncertainty hemisphere, negative inside, (U, N+1, J).

    Above the estimate's height it is ``||q - c_j|| - Q_j``; below it no point of the
    region is closer than the hemisphere distance of mavplan.model, which is >= 0.
    """
    q = np.asarray(trajectories, dtype=float)
    diff = q[..., None, :] - s.jammer_positions
    above = np.linalg.norm(diff, axis=-1) - s.jammer_radii
    return np.where(diff[..., 2] >= 0, above, model.hemisphere_distance(q, s.jammer_positions, s.jammer_radii))


def true_throughput(s: Scenario, trajectories: np.ndarray, schedule: np.ndarray, power_w: np.ndarray) -> float:
    """Worst-case sum throughput (bit/Hz) of a plan, from mavplan.model."""
    return model.throughput(model.slot_rates(link_quality(s, trajectories), schedule, power_w), s.slot_s)


def link_quality(s: Scenario, trajectories: np.ndarray) -> np.ndarray:
    """``(N, U, K)`` worst-case SINR per watt of every UAV-GT link in every slot."""
    served = np.asarray(trajectories)[:, 1:, :]
    interference = model.worst_case_interference(
        served, s.jammer_positions, s.jammer_radii, s.jammer_powers, s.radio.beta0
    )
    return model.link_quality(trajectories, s.gt_positions, interference, s.radio.noise_w, s.radio.beta0)
