"""Conservative convex surrogates of MODEL.md's trajectory step, as numpy functions.

Each function returns the *coefficients* of a surrogate built around an
operating point ``op`` (the current trajectory) and, where useful, evaluates the
surrogate at another point.  The CVXPY problem in
:mod:`mavplan.optimize.trajectory` is assembled from exactly these
coefficients, and the property tests check that every surrogate is below
(objective) or inside (constraints) the true function everywhere and equal to
it at ``op`` — the two facts that make every SCA step feasible and monotone.

All lengths are metres, powers W, rates nats unless a name says ``bits``.

Rate surrogate (MODEL.md "Rate", in the tighter distance form).  With
``d = ||q - q_k||`` and ``rho_j = ||q - c_j|| - Q_j`` (above the estimate's
height, C10 keeps ``rho_j > 0``)::

    r = f1(d, rho) - log(sigma2 + sum_j A_j / rho_j^2),
    f1(d, rho) = log(sigma2 + sum_j A_j / rho_j^2 + B / d^2),  A_j = PJ_j beta0,  B = P beta0.

``f1`` is convex in ``(d, rho)`` (a log of a sum of log-convex terms), so its
tangent at ``(d_op, rho_op)`` is a global lower bound, affine with
non-positive coefficients; substituting the convex ``d(q)`` and ``rho_j(q)``
makes it concave in ``q``.  The second term is concave and increasing in
``t_j``, where ``t_j(q) = e_j . (q - c_j) - Q_j <= rho_j(q)`` is the tangent of
the convex ``rho_j`` (``e_j`` the unit vector from ``c_j`` to ``q_op``).  The
tangent in ``(d, rho)`` is tighter than MODEL.md's tangent in
``(v, w) = (d^2, rho^2)`` (they differ by ``f1' (x - x_op)^2 / 2 x_op <= 0``),
and ``t_j^2`` is tighter than the tangent of ``w_j``
(``t^2 - (2 rho_op t - rho_op^2) = (t - rho_op)^2 >= 0``): both stay
conservative and tight at ``op``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TINY_STEP_M = 1e-3  # a horizontal step shorter than this has no usable direction (m)
MIN_JAMMER_DISTANCE_M = 1e-6  # floor of rho_op, for a point on an uncertainty region's boundary


def unit_rows(x: np.ndarray, floor: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """Row-wise unit vectors and norms; rows with norm <= ``floor`` give a zero vector."""
    x = np.asarray(x, dtype=float)
    n = np.linalg.norm(x, axis=-1)
    ok = n > floor
    u = np.where(ok[..., None], x / np.where(ok, n, 1.0)[..., None], 0.0)
    return u, n


# --------------------------------------------------------------------------- rate


@dataclass(frozen=True)
class RateLinearization:
    """Coefficients of the rate surrogate of M links (one per scheduled UAV-slot) around ``q_op``.

    ``value(q) = const + coef_d * d(q) + sum_j coef_rho[:, j] * rho_j(q) - log(sigma2 + sum_j A_j / t_j(q)^2)``
    in nats, with ``coef_d, coef_rho <= 0`` and ``t_j(q) = e[:, j] . (q - c_j) - Q_j``.
    """

    const: np.ndarray  # (M,)
    coef_d: np.ndarray  # (M,) 1/m, <= 0
    coef_rho: np.ndarray  # (M, J) 1/m, <= 0
    e: np.ndarray  # (M, J, 3) unit vectors c_j -> q_op


def rate_linearization(q_op, gt, power_w, jam_c, jam_q, jam_p, beta0, noise_w) -> RateLinearization:
    """Tangent of ``f1`` in ``(d, rho)`` at ``q_op`` (M, 3) and the jammers' tangent directions."""
    q_op = np.atleast_2d(np.asarray(q_op, dtype=float))
    d0 = np.linalg.norm(q_op - gt, axis=-1)
    e, dist = unit_rows(q_op[:, None, :] - jam_c[None])
    rho0 = np.maximum(dist - jam_q[None], MIN_JAMMER_DISTANCE_M)
    a = jam_p * beta0  # (J,)
    b = np.asarray(power_w, dtype=float) * beta0  # (M,)
    jam_terms = a[None] / rho0**2  # (M, J)
    total = noise_w + np.sum(jam_terms, axis=-1) + b / d0**2
    coef_d = -2.0 * b / d0**3 / total
    coef_rho = -2.0 * jam_terms / rho0 / total[:, None]
    const = np.log(total) - coef_d * d0 - np.sum(coef_rho * rho0, axis=-1)
    return RateLinearization(const=const, coef_d=coef_d, coef_rho=coef_rho, e=e)


def rate_surrogate(q, lin: RateLinearization, gt, jam_c, jam_q, jam_p, beta0, noise_w) -> np.ndarray:
    """The surrogate (nats) at ``q`` (M, 3); ``-inf`` where a tangent distance ``t_j <= 0``."""
    q = np.atleast_2d(np.asarray(q, dtype=float))
    d = np.linalg.norm(q - gt, axis=-1)
    rho = np.linalg.norm(q[:, None, :] - jam_c[None], axis=-1) - jam_q[None]
    t = np.sum(lin.e * (q[:, None, :] - jam_c[None]), axis=-1) - jam_q[None]
    first = lin.const + lin.coef_d * d + np.sum(lin.coef_rho * rho, axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        second = -np.log(noise_w + np.sum(jam_p * beta0 / np.where(t > 0, t, np.nan) ** 2, axis=-1))
    return np.where(np.all(t > 0, axis=-1), first + second, -np.inf)


# --------------------------------------------------------------------------- turning (C6)


@dataclass(frozen=True)
class TurnLinearization:
    """Surrogate of ``a.b >= cos(alpha) ||a|| ||b||`` for consecutive horizontal steps ``b = h[n-1]``, ``a = h[n]``.

    ``kind`` per pair: ``"young"`` (both steps usable, cos >= 0), ``"cone"``
    (a zero-length step, cos >= 0: both steps within alpha/2 of ``axis``),
    ``"product"`` (cos < 0: the norm product bounded below by the product of
    the projections on the op directions) or ``"halfplane"`` (cos < 0 and a
    zero-length step: ``a.b >= 0``, i.e. at most 90 degrees).
    """

    cos_alpha: float
    sum_op: np.ndarray  # (M, 2) a_op + b_op (zero where unused)
    theta: np.ndarray  # (M,) ||b_op|| / ||a_op|| for Young, 0 elsewhere
    young: np.ndarray  # (M,) bool
    axis: np.ndarray  # (M, 2) unit cone axis where ``cone``, else 0
    dir_a: np.ndarray  # (M, 2) unit a_op where ``product``, else 0
    dir_b: np.ndarray  # (M, 2) unit b_op where ``product``, else 0
    proj_sum: np.ndarray  # (M,) ||a_op|| + ||b_op|| where ``product``, else 0


def turn_linearization(a_op: np.ndarray, b_op: np.ndarray, alpha_deg: float, fallback_axis: np.ndarray | None = None) -> TurnLinearization:
    """Coefficients of the turning surrogate around horizontal steps ``a_op = h[n]``, ``b_op = h[n-1]`` (M, 2)."""
    a_op = np.atleast_2d(np.asarray(a_op, dtype=float))
    b_op = np.atleast_2d(np.asarray(b_op, dtype=float))
    cos_alpha = float(np.cos(np.radians(alpha_deg)))
    ua, na = unit_rows(a_op, TINY_STEP_M)
    ub, nb = unit_rows(b_op, TINY_STEP_M)
    usable = (na > TINY_STEP_M) & (nb > TINY_STEP_M)
    m = len(a_op)
    zeros2 = np.zeros((m, 2))
    if cos_alpha >= 0.0:
        theta = np.where(usable, nb / np.where(usable, na, 1.0), 0.0)
        # cone axis: the bisector of the usable directions, else the one usable direction, else the fallback
        bis, nbis = unit_rows(ua + ub, 1e-9)
        axis = np.where((nbis > 0)[:, None], bis, 0.0)
        if fallback_axis is not None:
            fb = np.atleast_2d(np.asarray(fallback_axis, dtype=float))
            axis = np.where((nbis > 0)[:, None], axis, fb)
        axis = np.where(usable[:, None], 0.0, axis)
        return TurnLinearization(
            cos_alpha, np.where(usable[:, None], a_op + b_op, 0.0), theta, usable, axis, zeros2, zeros2, np.zeros(m)
        )
    return TurnLinearization(
        cos_alpha,
        a_op + b_op,
        np.zeros(m),
        np.zeros(m, dtype=bool),
        zeros2,
        np.where(usable[:, None], ua, 0.0),
        np.where(usable[:, None], ub, 0.0),
        np.where(usable, na + nb, 0.0),
    )


def turn_surrogate_margin(a: np.ndarray, b: np.ndarray, lin: TurnLinearization) -> np.ndarray:
    """The surrogate's margin (m^2, >= 0 means accepted) at steps ``a``, ``b`` (M, 2).

    ``young``: ``(2 s_op.(a+b) - ||s_op||^2 - ||a-b||^2)/4 - cos (theta ||a||^2/2 + ||b||^2/(2 theta))``.
    ``cone``: ``min(axis.a - cos(alpha/2) ||a||, axis.b - cos(alpha/2) ||b||)`` (m, not m^2).
    ``product``: the dot lower bound plus ``|cos|`` times the lower bound of
    ``x y`` (x, y the projections, required >= 0), same expansion trick.
    """
    a = np.atleast_2d(a)
    b = np.atleast_2d(b)
    s_op = lin.sum_op
    dot_lb = (2.0 * np.sum(s_op * (a + b), axis=-1) - np.sum(s_op**2, axis=-1) - np.sum((a - b) ** 2, axis=-1)) / 4.0
    if lin.cos_alpha >= 0.0:
        th = np.where(lin.young, lin.theta, 1.0)
        young = dot_lb - lin.cos_alpha * (th / 2.0 * np.sum(a**2, axis=-1) + np.sum(b**2, axis=-1) / (2.0 * th))
        half = np.cos(np.arccos(lin.cos_alpha) / 2.0)
        cone = np.minimum(
            np.sum(lin.axis * a, axis=-1) - half * np.linalg.norm(a, axis=-1),
            np.sum(lin.axis * b, axis=-1) - half * np.linalg.norm(b, axis=-1),
        )
        return np.where(lin.young, young, cone)
    x = np.sum(lin.dir_a * a, axis=-1)
    y = np.sum(lin.dir_b * b, axis=-1)
    sig = lin.proj_sum
    prod_lb = (2.0 * sig * (x + y) - sig**2 - (x - y) ** 2) / 4.0
    margin = dot_lb + (-lin.cos_alpha) * prod_lb
    return np.where((x >= 0) & (y >= 0), margin, -np.inf)


# --------------------------------------------------------------------------- climbing, speed, separation, jammers


def fallback_axes(h: np.ndarray, U: int, N: int) -> np.ndarray:
    """Per step (U*N, 2), row u*N + (n-1): a horizontal direction for surrogates that need one.

    The step's own direction where it is usable (longer than ``TINY_STEP_M``); else the latest
    usable step's before it, else the next one's, else east (a UAV that never moves).
    """
    unit, norm = unit_rows(h, TINY_STEP_M)
    unit = unit.reshape(U, N, 2)
    usable = (norm > TINY_STEP_M).reshape(U, N)
    idx = np.where(usable, np.arange(N)[None], -1)
    last = np.maximum.accumulate(idx, axis=1)  # latest usable step index <= n
    nxt = np.where(usable, np.arange(N)[None], N)
    nxt = np.minimum.accumulate(nxt[:, ::-1], axis=1)[:, ::-1]  # earliest usable index >= n
    choice = np.where(last >= 0, last, np.where(nxt < N, nxt, -1))
    out = np.where((choice >= 0)[..., None], np.take_along_axis(unit, np.maximum(choice, 0)[..., None], axis=1), [1.0, 0.0])
    return out.reshape(-1, 2)


def turn_fallback_axes(h: np.ndarray, U: int, N: int) -> np.ndarray:
    """Per turning pair (step n, step n-1), n = 2..N: :func:`fallback_axes` of step n."""
    return fallback_axes(h, U, N).reshape(U, N, 2)[:, 1:].reshape(-1, 2)


def altitude_inward(h_min: float, h_max: float, inward_m: float) -> float:
    """How far (m) C3's surrogate keeps inside [h_min, h_max]: ``inward_m``, or half the band if it is
    thinner (h_min = h_max: the altitude is fixed, not an empty set)."""
    return min(inward_m, 0.5 * (h_max - h_min))


def climb_direction(h_op: np.ndarray, phi_deg: float) -> np.ndarray:
    """``tan(phi) h_op / ||h_op||`` (M, 2); zero (forcing a level step) where the op step is ~vertical."""
    u, _ = unit_rows(h_op, TINY_STEP_M)
    return np.tan(np.radians(phi_deg)) * u


def climb_surrogate_margin(d: np.ndarray, direction: np.ndarray) -> np.ndarray:
    """``direction . h - |d_z|`` (m); >= 0 implies ``|d_z| <= tan(phi) ||h||``."""
    d = np.atleast_2d(d)
    return np.sum(direction * d[:, :2], axis=-1) - np.abs(d[:, 2])


def segment_separation_direction(r0_op: np.ndarray, r1_op: np.ndarray) -> np.ndarray:
    """Unit vector along the op relative position at its closest approach over each segment (M, 3).

    ``e . r(t)`` is affine in ``t``, so ``e . r0 >= d_min`` and ``e . r1 >= d_min``
    imply ``||r(t)|| >= d_min`` for the whole segment (stronger than waypoints and
    midpoints); at the op it equals the closest-approach distance, so it is tight.
    """
    r0 = np.atleast_2d(r0_op)
    dr = np.atleast_2d(r1_op) - r0
    dd = np.sum(dr * dr, axis=-1)
    t = np.where(dd > 0, -np.sum(r0 * dr, axis=-1) / np.where(dd > 0, dd, 1.0), 0.0)
    closest = r0 + np.clip(t, 0.0, 1.0)[:, None] * dr
    e, n = unit_rows(closest, 1e-12)
    fallback = np.tile([0.0, 0.0, 1.0], (len(e), 1))
    return np.where((n > 1e-12)[:, None], e, fallback)


def segment_separation_surrogate(r0: np.ndarray, r1: np.ndarray, e: np.ndarray) -> np.ndarray:
    """The surrogate's guaranteed distance ``min(e.r0, e.r1)`` (m) of each segment."""
    return np.minimum(np.sum(e * r0, axis=-1), np.sum(e * r1, axis=-1))


def tangent_norm(x: np.ndarray, x_op: np.ndarray) -> np.ndarray:
    """``(x_op / ||x_op||) . x``, the tangent (a lower bound) of the convex ``||x||`` at ``x_op`` (C9, C10)."""
    u, _ = unit_rows(x_op)
    return np.sum(u * np.atleast_2d(x), axis=-1)
