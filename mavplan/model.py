"""The physics of MODEL.md as pure numpy functions, shared by the optimizer and the checker.

Shapes: a *trajectory set* ``Q`` is ``(U, N+1, 3)`` ENU metres (waypoint ``n`` of
UAV ``u`` is ``Q[u, n]``; slot ``n = 1..N`` is served from ``Q[:, n]``).  A
*schedule* is ``(N, U)`` integers: the index of the ground terminal UAV ``u``
hears in slot ``n``, or ``-1`` for none.  *Power* is ``(K, N)`` watts.
Rates are bit/s/Hz; throughput bit/Hz (multiply by the bandwidth for bits).

Nothing here knows about surrogates or solvers: these are the true functions,
so the checker that uses them is independent of the optimizer's approximations.
"""

from __future__ import annotations

import numpy as np

NO_GT = -1  # schedule entry: the UAV listens to nobody in this slot


# --------------------------------------------------------------------------- channel


def gt_gain(q_uav: np.ndarray, q_gt: np.ndarray, beta0: float) -> np.ndarray:
    """Free-space LoS power gain ``beta0 / ||q_uav - q_gt||^2`` (linear), broadcasting over leading axes."""
    d2 = np.sum((np.asarray(q_uav) - np.asarray(q_gt)) ** 2, axis=-1)
    return beta0 / d2


def hemisphere_distance(q: np.ndarray, centers: np.ndarray, radii: np.ndarray) -> np.ndarray:
    """Exact distance (m) from points ``q`` (..., 3) to each jammer's uncertainty half-ball.

    The region of jammer ``j`` is ``{p : ||p - c_j|| <= Q_j, z_p >= z(c_j)}``; the
    worst case for a UAV is the region's point nearest to it.  Above the
    estimate's height this is ``max(||q - c_j|| - Q_j, 0)``; below it the
    nearest point lies on the flat face.  Returns shape (..., J).
    """
    q = np.asarray(q, dtype=float)[..., None, :]  # (..., 1, 3)
    c = np.asarray(centers, dtype=float).reshape(-1, 3)
    radius = np.asarray(radii, dtype=float).reshape(-1)
    diff = q - c  # (..., J, 3)
    dz = diff[..., 2]
    dist = np.linalg.norm(diff, axis=-1)
    above = np.maximum(dist - radius, 0.0)
    horiz = np.linalg.norm(diff[..., :2], axis=-1)
    below = np.sqrt(np.maximum(horiz - radius, 0.0) ** 2 + dz**2)
    return np.where(dz >= 0.0, above, below)


def worst_case_interference(
    q: np.ndarray, centers: np.ndarray, radii: np.ndarray, powers: np.ndarray, beta0: float
) -> np.ndarray:
    """``I = sum_j PJ_j beta0 / rho_j^2`` (W) with every jammer at its worst point; inf inside a region."""
    rho = hemisphere_distance(q, centers, radii)
    with np.errstate(divide="ignore"):
        terms = np.asarray(powers, dtype=float) * beta0 / rho**2
    return np.sum(terms, axis=-1) if terms.shape[-1] else np.zeros(terms.shape[:-1])


def actual_interference(q: np.ndarray, jammer_positions: np.ndarray, powers: np.ndarray, beta0: float) -> np.ndarray:
    """Interference (W) from jammers at known positions ``(J, 3)`` (a Monte Carlo draw)."""
    d2 = np.sum((np.asarray(q)[..., None, :] - np.asarray(jammer_positions)) ** 2, axis=-1)
    return np.sum(np.asarray(powers) * beta0 / d2, axis=-1) if d2.shape[-1] else np.zeros(d2.shape[:-1])


# --------------------------------------------------------------------------- rates and throughput


def link_quality(
    trajectories: np.ndarray,
    gt_positions: np.ndarray,
    interference: np.ndarray,
    noise_w: float,
    beta0: float,
) -> np.ndarray:
    """``a[n, u, k] = h_ku[n] / (sigma2 + I_u[n])`` (1/W) for slots n = 1..N: SINR per watt of GT power.

    ``interference`` is (U, N) for the served waypoints ``Q[:, 1:]``.
    """
    served = np.asarray(trajectories)[:, 1:, :]  # (U, N, 3)
    gains = gt_gain(served[:, :, None, :], np.asarray(gt_positions)[None, None], beta0)  # (U, N, K)
    a = gains / (noise_w + np.asarray(interference))[:, :, None]
    return np.transpose(a, (1, 0, 2))  # (N, U, K)


def slot_rates(quality: np.ndarray, schedule: np.ndarray, power_w: np.ndarray) -> np.ndarray:
    """Rate (bit/s/Hz) of each UAV's scheduled link per slot, ``(N, U)``; 0 where it listens to nobody."""
    n_slots, n_uavs, _ = quality.shape
    sched = np.asarray(schedule, dtype=int)
    rates = np.zeros((n_slots, n_uavs))
    n_idx, u_idx = np.nonzero(sched >= 0)
    k_idx = sched[n_idx, u_idx]
    snr = quality[n_idx, u_idx, k_idx] * np.asarray(power_w)[k_idx, n_idx]
    rates[n_idx, u_idx] = np.log2(1.0 + snr)
    return rates


def throughput(rates: np.ndarray, slot_s: float) -> float:
    """Sum throughput over the mission (bit/Hz): ``dt * sum_n sum_u r``."""
    return float(slot_s * np.sum(rates))


def per_gt_throughput(rates: np.ndarray, schedule: np.ndarray, n_gts: int, slot_s: float) -> np.ndarray:
    """Throughput (bit/Hz) delivered by each ground terminal, ``(K,)``."""
    out = np.zeros(n_gts)
    sched = np.asarray(schedule, dtype=int)
    mask = sched >= 0
    np.add.at(out, sched[mask], rates[mask] * slot_s)
    return out


# --------------------------------------------------------------------------- kinematics


def steps(trajectories: np.ndarray) -> np.ndarray:
    """Displacements ``d_u[n] = q_u[n] - q_u[n-1]``, shape (U, N, 3) m."""
    return np.diff(np.asarray(trajectories, dtype=float), axis=1)


def speeds(trajectories: np.ndarray, slot_s: float) -> np.ndarray:
    """3-D speed per slot (U, N) m/s."""
    return np.linalg.norm(steps(trajectories), axis=-1) / slot_s


def turn_angles_deg(trajectories: np.ndarray, min_step_m: float = 1e-9) -> np.ndarray:
    """Horizontal turning angle between consecutive steps (U, N-1) degrees; 0 where a step is ~zero."""
    h = steps(trajectories)[..., :2]
    a, b = h[:, 1:], h[:, :-1]
    na, nb = np.linalg.norm(a, axis=-1), np.linalg.norm(b, axis=-1)
    ok = (na > min_step_m) & (nb > min_step_m)
    cos = np.where(ok, np.sum(a * b, axis=-1) / np.where(ok, na * nb, 1.0), 1.0)
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def climb_angles_deg(trajectories: np.ndarray) -> np.ndarray:
    """Climb angle ``atan(|d_z| / ||h||)`` per step (U, N) degrees (90 for a vertical step)."""
    d = steps(trajectories)
    return np.degrees(np.arctan2(np.abs(d[..., 2]), np.linalg.norm(d[..., :2], axis=-1)))


def pair_distances(trajectories: np.ndarray) -> tuple[list[tuple[int, int]], np.ndarray]:
    """UAV pairs ``(u, v), u < v`` and their distance at every waypoint, (P, N+1) m."""
    q = np.asarray(trajectories, dtype=float)
    pairs = [(u, v) for u in range(q.shape[0]) for v in range(u + 1, q.shape[0])]
    if not pairs:
        return pairs, np.zeros((0, q.shape[1]))
    iu, iv = np.array(pairs).T
    return pairs, np.linalg.norm(q[iu] - q[iv], axis=-1)


def pair_min_distance_between_waypoints(trajectories: np.ndarray) -> tuple[list[tuple[int, int]], np.ndarray]:
    """Minimum continuous-time distance of each pair over each slot (P, N) m.

    Both UAVs fly straight at constant speed from ``q[n-1]`` to ``q[n]``; their
    relative position ``r(t) = r0 + t (r1 - r0)`` is minimised in closed form over ``t in [0, 1]``.
    """
    q = np.asarray(trajectories, dtype=float)
    pairs = [(u, v) for u in range(q.shape[0]) for v in range(u + 1, q.shape[0])]
    if not pairs:
        return pairs, np.zeros((0, q.shape[1] - 1))
    iu, iv = np.array(pairs).T
    rel = q[iu] - q[iv]  # (P, N+1, 3)
    r0, r1 = rel[:, :-1], rel[:, 1:]
    dr = r1 - r0
    dd = np.sum(dr * dr, axis=-1)
    t = np.where(dd > 0, -np.sum(r0 * dr, axis=-1) / np.where(dd > 0, dd, 1.0), 0.0)
    t = np.clip(t, 0.0, 1.0)
    closest = r0 + t[..., None] * dr
    return pairs, np.linalg.norm(closest, axis=-1)
