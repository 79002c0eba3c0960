"""The SCA trajectory subproblem as Clarabel's ``P, q, A, b, cones``, assembled with numpy index maps.

Clarabel solves ``min 1/2 z'Pz + q'z  s.t.  Az + s = b,  s in K``.  Every block
below is written as an affine map ``f(z) = F z + g`` that must lie in a cone,
stored as ``A = -F``, ``b = g`` (so ``s = f(z)``).  No modelling layer sits in
between: the rows are built from the coefficients of
:mod:`mavplan.optimize.surrogates` (computed by
:class:`~mavplan.optimize.trajectory.TrajectoryProblem`) with sparse index
maps, linear in the number of rows, and the same problem is stated in CVXPY by
the reference backend (``TrajectoryProblem(s, backend="cvxpy")``), which the
tests solve side by side.

Variables ``z`` (solver units: positions / ``SCALE_M``):

* ``x``: the interior waypoints, ``3 i + c`` for waypoint ``i = u (N-1) + n - 1``
  (``n = 1 .. N-1``) and coordinate ``c``; start and end points are constants;
* ``s_l``: the epigraph of each scheduled link's distance norm;
* ``r_e, y_e, w_e``: per near (link, jammer) pair, the epigraph of its distance
  norm, and with the cone-free rate ``y >= 1 / t``, ``w >= y^2 >= 1 / t^2``
  (``t`` the tangent distance); with the exact rate ``y <= log t`` and
  ``w >= exp(log A - 2 y - z_l)``;
* exact rate only, per link: ``z_l`` (the log-sum-exp's epigraph) and ``u0_l >=
  exp(log noise - z_l)``, with ``sum_e w_e + u0_l <= 1``.

Rows, in this order (each block one cone type, cones of one block equal):

* nonnegative: the trust box and C3 merged per coordinate
  (``max(x_op - trust, h_min) <= x <= min(x_op + trust, h_max)``, the same set
  as the two separately), C10, C7 (two per step), C9, C8 (two per kept segment),
  and for turns over 90 deg the projections ``x_a, y_b >= 0``;
* second-order cones: C2 (dim 4 per step), the rate's link norms (dim 4) and
  near-jammer norms (dim 4), ``y t >= 1`` and ``w >= y^2`` (rotated, dim 3),
  C6 Young (rotated, dim 6, pairs with usable steps), the C6 cone fallback
  (dim 3, two per pair with a zero-length step), or C6's product form (dim 5);
* exponential cones (exact rate only): ``(y, 1, t)``, ``(log A - 2 y - z, 1, w)``,
  ``(log noise - z, 1, u0)``, and the nonnegative row ``1 - sum w - u0``.

The objective (minimised: minus the surrogate) is the exact rate surrogate
(:class:`~mavplan.optimize.trajectory._ExactRate`: the norms and ``weight z``
enter ``q``) or the exponential-cone-free one
(:class:`~mavplan.optimize.trajectory._LargeRate`: the norms and ``coef_u w``
enter ``q``; the far jammers' concave quadratic enters ``P`` as ``2 S'KS`` with
``S`` the served points' rows of ``x`` and ``K`` the per-link 3x3 blocks; ``P``
and ``q`` are divided by the total link weight).  The predicted surrogate value
(bit/Hz) is ``-(1/2 z'Pz + q'z) / cost_scale - offset``.

Young rows of pairs without usable steps are left out: there the reference
states ``||a - b||^2 / 4 <= 1.01 (v_max dt)^2``, which C2 already implies.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, cast

import clarabel
import numpy as np
import scipy.sparse as sp

from mavplan.optimize import surrogates as sg

if TYPE_CHECKING:
    from mavplan.optimize.trajectory import _ExactRate, _LargeRate, _Structure
    from mavplan.scenario import Scenario

# Clarabel's statuses as the solver block names them (CVXPY's names where CVXPY has one).
STATUS_NAMES = {
    "Solved": "optimal",
    "AlmostSolved": "optimal_inaccurate",
    "PrimalInfeasible": "infeasible",
    "DualInfeasible": "unbounded",
    "AlmostPrimalInfeasible": "infeasible_inaccurate",
    "AlmostDualInfeasible": "unbounded_inaccurate",
    "MaxIterations": "max_iterations",
    "MaxTime": "max_time",
    "NumericalError": "numerical_error",
    "InsufficientProgress": "insufficient_progress",
}


@dataclass
class _Aff:
    """``K`` scalar affine rows ``sum_t vals[k, t] z[cols[k, t]] + c[k]`` (``cols`` -1: no term).

    Dense (K, T) term arrays rather than sparse matrices: every row of the subproblem touches a
    handful of coordinates, and numpy on whole arrays is far cheaper than many small sparse products.
    Repeated columns are summed when the matrix is built.
    """

    cols: np.ndarray  # (K, T) int
    vals: np.ndarray  # (K, T)
    c: np.ndarray  # (K,)

    def __add__(self, other: _Aff) -> _Aff:
        return _Aff(np.hstack([self.cols, other.cols]), np.hstack([self.vals, other.vals]), self.c + other.c)

    def __sub__(self, other: _Aff) -> _Aff:
        return _Aff(np.hstack([self.cols, other.cols]), np.hstack([self.vals, -other.vals]), self.c - other.c)

    def scale(self, k) -> _Aff:
        k = np.broadcast_to(np.asarray(k, dtype=float), self.c.shape)
        return _Aff(self.cols, self.vals * k[:, None], k * self.c)

    def shift(self, k) -> _Aff:
        return _Aff(self.cols, self.vals, self.c + k)

    def rows(self, idx: np.ndarray) -> _Aff:
        return _Aff(self.cols[idx], self.vals[idx], self.c[idx])


def _dot(vec: list[_Aff], e: np.ndarray) -> _Aff:
    """Row-wise ``e . v`` of a vector expression (list of coordinates) with coefficients ``e`` (K, D)."""
    out = vec[0].scale(e[:, 0])
    for c in range(1, len(vec)):
        out = out + vec[c].scale(e[:, c])
    return out


def _const(k: int, value) -> _Aff:
    return _Aff(np.zeros((k, 0), dtype=int), np.zeros((k, 0)), np.broadcast_to(np.asarray(value, dtype=float), (k,)).copy())


def _unit(cols: np.ndarray) -> _Aff:
    """The variables ``z[cols]`` as rows."""
    k = len(cols)
    return _Aff(np.asarray(cols, dtype=int).reshape(k, 1), np.ones((k, 1)), np.zeros(k))


def _matrix(parts: list[_Aff], n: int) -> tuple[sp.csr_matrix, np.ndarray]:
    """Stack row sets into one sparse matrix (duplicates summed) and constant vector."""
    rows, cols, vals = [], [], []
    offset = 0
    for f in parts:
        k, width = f.cols.shape
        keep = f.cols >= 0
        rows.append(np.broadcast_to(np.arange(offset, offset + k)[:, None], (k, width))[keep])
        cols.append(f.cols[keep])
        vals.append(f.vals[keep])
        offset += k
    m = sp.csr_matrix(
        (np.concatenate(vals) if vals else np.zeros(0), (np.concatenate(rows) if rows else np.zeros(0, int), np.concatenate(cols) if cols else np.zeros(0, int))),
        shape=(offset, n),
    )
    c = np.concatenate([f.c for f in parts]) if parts else np.zeros(0)
    return m, c


@dataclass
class ConicProgram:
    """One subproblem in Clarabel's form plus what maps its solution back."""

    P: sp.csc_matrix
    q: np.ndarray
    A: sp.csc_matrix
    b: np.ndarray
    cones: list
    offset: float  # the predicted objective (bit/Hz) is -(clarabel objective) / cost_scale - offset
    n_x: int  # leading entries of z that are the interior waypoints (solver units, row-major (U(N-1), 3))
    cost_scale: float = 1.0  # P and q are multiplied by this (the duality gap's absolute tolerance too)


@dataclass
class ConicResult:
    status: str
    x: np.ndarray | None  # (U(N-1), 3) interior waypoints (solver units), None without a usable solution
    predicted: float | None  # bit/Hz
    objective: float  # Clarabel's objective in bit/Hz (without the offset): its duality gap is relative to this
    seconds: float  # wall time in Clarabel (setup + solve)
    solve_seconds: float  # Clarabel's own solve time (its ``solve_time``)
    iterations: int


class _Blocks:
    """Accumulates the cone blocks ``f(z) in K`` in order."""

    def __init__(self, n: int):
        self.n = n
        self.parts: list[_Aff] = []
        self.cones: list = []

    def nonneg(self, f: _Aff) -> None:
        if len(f.c):
            self.parts.append(f)
            self.cones.append(clarabel.NonnegativeConeT(len(f.c)))

    def soc(self, comps: list[_Aff]) -> None:
        """One second-order cone ``||(comps[1:])|| <= comps[0]`` per row."""
        self._interleaved(comps, clarabel.SecondOrderConeT(len(comps)))

    def exp(self, comps: list[_Aff]) -> None:
        """One exponential cone ``comps[1] exp(comps[0] / comps[1]) <= comps[2]`` per row."""
        self._interleaved(comps, clarabel.ExponentialConeT())

    def _interleaved(self, comps: list[_Aff], cone) -> None:
        k, dim = len(comps[0].c), len(comps)
        if not k:
            return
        width = max(f.cols.shape[1] for f in comps)
        cols = np.full((k, dim, width), -1)
        vals = np.zeros((k, dim, width))
        for j, f in enumerate(comps):  # cone-major rows: row k*dim + j is component j of cone k
            cols[:, j, : f.cols.shape[1]] = f.cols
            vals[:, j, : f.cols.shape[1]] = f.vals
        c = np.stack([f.c for f in comps], axis=1)
        self.parts.append(_Aff(cols.reshape(k * dim, width), vals.reshape(k * dim, width), c.ravel()))
        self.cones.extend([cone] * k)

    def rotated(self, lhs: list[_Aff], r: _Aff) -> None:
        """``||lhs||^2 <= r`` per row, as ``||(lhs, (r - 1)/2)|| <= (r + 1)/2``."""
        self.soc([r.scale(0.5).shift(0.5), *lhs, r.scale(0.5).shift(-0.5)])

    def matrices(self) -> tuple[sp.csc_matrix, np.ndarray]:
        m, c = _matrix(self.parts, self.n)
        return (-m).tocsc(), c


def assemble(
    s: Scenario,
    q_op: np.ndarray,
    trust_m: float,
    st: _Structure,
    rate: _LargeRate | _ExactRate,
    coef: dict[str, np.ndarray],
    turn_mode: str | None,
    turn_pairs: tuple[np.ndarray, np.ndarray],
    pairs: list[tuple[int, int]],
    scale_m: float,
    inward_m: float,
) -> ConicProgram:
    """The subproblem around ``q_op`` (U, N+1, 3) m for rows ``st``, rate surrogate ``rate`` and the
    constraint coefficients ``coef`` (the reference backend's parameter values, same names)."""
    U, N1 = q_op.shape[0], q_op.shape[1]
    N = N1 - 1
    L = scale_m
    lim = s.limits
    inward = inward_m / L
    n_int = U * (N - 1)
    nx = 3 * n_int
    Ml, E = len(rate.links), len(rate.near_link)
    exact = not hasattr(rate, "far_link")
    ex, lr = cast("_ExactRate", rate), cast("_LargeRate", rate)
    col_s, col_r, col_y, col_w = nx, nx + Ml, nx + Ml + E, nx + Ml + 2 * E  # exact: y = log t, w = u
    col_lse, col_u0 = nx + Ml + 3 * E, nx + 2 * Ml + 3 * E  # exact: the log-sum-exp's epigraph, noise term
    n = nx + Ml + 3 * E + (2 * Ml if exact and E else 0)

    # waypoint w = u (N+1) + n -> variable row (or -1) and fixed position (solver units)
    wp = np.arange(U * N1).reshape(U, N1)
    var_of = np.full(U * N1, -1)
    var_of[wp[:, 1:N].ravel()] = np.arange(n_int)
    fixed = np.zeros((U * N1, 3))
    fixed[wp[:, 0]] = s.starts / L
    fixed[wp[:, N]] = s.ends / L

    def point(w: np.ndarray) -> list[_Aff]:
        """The waypoints ``w`` (K,) as three coordinate rows."""
        w = np.asarray(w, dtype=int)
        v = var_of[w]
        inner = v >= 0
        return [
            _Aff(np.where(inner, 3 * v + c, -1)[:, None], inner[:, None].astype(float), np.where(inner, 0.0, fixed[w, c]))
            for c in range(3)
        ]

    def served(links: np.ndarray) -> list[_Aff]:  # link u*N + n-1 is waypoint (u, n)
        links = np.asarray(links, dtype=int)
        return point((links // N) * N1 + links % N + 1)

    def sub(a: list[_Aff], b: list[_Aff]) -> list[_Aff]:
        return [x - y for x, y in zip(a, b)]

    blocks = _Blocks(n)

    # trust box and C3, merged per coordinate
    x0 = q_op[:, 1:N].reshape(-1, 3) / L
    tr = trust_m / L
    lo, hi = x0 - tr, x0 + tr
    inward_z = sg.altitude_inward(lim.h_min, lim.h_max, inward_m) / L  # a fixed altitude (h_min = h_max) stays feasible
    lo[:, 2] = np.maximum(lo[:, 2], lim.h_min / L + inward_z)
    hi[:, 2] = np.minimum(hi[:, 2], lim.h_max / L - inward_z)
    xs = _unit(np.arange(nx))
    blocks.nonneg(xs.shift(-lo.ravel()))
    blocks.nonneg(xs.scale(-1.0).shift(hi.ravel()))

    # C10 on the kept (link, jammer) rows
    if len(st.c10_link):
        t10 = _dot(served(st.c10_link), coef["ej"]).shift(-coef["ecj"])
        blocks.nonneg(t10.shift(-(lim.jammer_margin / L + inward)))

    # steps: row u*N + (n-1) = q_u[n] - q_u[n-1]
    step_hi = (np.arange(U)[:, None] * N1 + np.arange(1, N1)[None]).ravel()
    d = sub(point(step_hi), point(step_hi - 1))
    if lim.has_climb_limit:
        allowed = _dot(d[:2], coef["climb"]).shift(-coef["climb_inward"])  # 0 where the op step has no direction
        blocks.nonneg(allowed - d[2])
        blocks.nonneg(allowed + d[2])
    if lim.v_min > 0:
        blocks.nonneg(_dot(d, coef["vdir"]).shift(-(lim.v_min * s.slot_s / L + inward)))
    S = len(st.sep_rows)
    if S:
        iu = np.array([p[0] for p in pairs])[st.sep_rows // N]
        iv = np.array([p[1] for p in pairs])[st.sep_rows // N]
        k = st.sep_rows % N
        dmin = lim.d_min / L + inward
        for end in (0, 1):
            rel = sub(point(iu * N1 + k + end), point(iv * N1 + k + end))
            blocks.nonneg(_dot(rel, coef["sep"]).shift(-dmin))
    ext = st.external
    if ext is not None and len(ext.waypoints):  # C8 halves against UAVs of other blocks: e.q >= b
        blocks.nonneg(_dot(point(ext.waypoints), ext.directions).shift(-ext.bounds))

    # C6 turning: a = h[step n], b = h[step n-1]
    if turn_mode is not None:
        ta, tb = turn_pairs
        a = [c.rows(ta) for c in d[:2]]
        b = [c.rows(tb) for c in d[:2]]
        s0 = coef["s0"]
        dot_lin = (_dot(a, s0) + _dot(b, s0)).scale(0.5).shift(-coef["s0sq"] / 4)
        half_diff = [(x - y).scale(0.5) for x, y in zip(a, b)]
        if turn_mode == "young":
            young = coef["young"]
            yi = np.nonzero(young)[0]
            # ||a - b||^2/4 + ra^2 ||a||^2 + rb^2 ||b||^2 = sum_c (a_c, b_c) M (a_c, b_c)' with
            # M = [[1/4 + ra^2, -1/4], [-1/4, 1/4 + rb^2]] = R'R (Cholesky): 4 components, not 6
            ra2, rb2 = coef["ra"][yi, 0] ** 2, coef["rb"][yi, 0] ** 2
            r00 = np.sqrt(0.25 + ra2)
            r01 = -0.25 / r00
            r11 = np.sqrt(np.maximum(0.25 + rb2 - r01**2, 0.0))
            lhs = []
            for ac, bc in zip(a, b):
                ay, by = ac.rows(yi), bc.rows(yi)
                lhs += [ay.scale(r00) + by.scale(r01), by.scale(r11)]
            blocks.rotated(lhs, dot_lin.rows(yi))
            ci = np.nonzero(~young)[0]
            if len(ci):
                half = math.cos(math.radians(lim.turn_max_deg) / 2)
                axis = _fallback_axis(coef, st, len(young))
                for v in (a, b):
                    vi = [c.rows(ci) for c in v]
                    blocks.soc([_dot(vi, axis[ci]), *[c.scale(half) for c in vi]])
        else:
            xa, yb = _dot(a, coef["ea"]), _dot(b, coef["eb"])
            blocks.nonneg(xa)
            blocks.nonneg(yb)
            nu = -math.cos(math.radians(lim.turn_max_deg))
            r = dot_lin + _dot(a, coef["ea2"]) + _dot(b, coef["eb2"])
            blocks.rotated([*half_diff, (xa - yb).scale(math.sqrt(nu) / 2)], r.shift(-coef["p0"]))

    # C2 speed
    blocks.soc([_const(U * N, lim.v_max * s.slot_s / L - inward), *d])

    # rate: link norms, near-jammer norms and 1/t^2, far jammers' quadratic
    qvec = np.zeros(n)
    offset = -rate.const
    P = sp.csc_matrix((n, n))
    if Ml:
        cd = rate.cd
        xs_l = served(rate.links)
        blocks.soc([_unit(col_s + np.arange(Ml)), *[xs_l[c].scale(cd).shift(-cd * rate.gt[:, c] / L) for c in range(3)]])
        qvec[col_s : col_s + Ml] = 1.0
    if E:
        cr = rate.cr
        xr = served(rate.near_link)
        blocks.soc([_unit(col_r + np.arange(E)), *[xr[c].scale(cr).shift(-cr * rate.near_c[:, c] / L) for c in range(3)]])
        t = _dot(xr, rate.near_e).shift(-rate.near_off)
        y = _unit(col_y + np.arange(E))
        w = _unit(col_w + np.arange(E))
        qvec[col_r : col_r + E] = 1.0
        if not exact:
            blocks.soc([y + t, _const(E, 2.0), y - t])  # y t >= 1
            blocks.soc([w.shift(1.0), y.scale(2.0), w.shift(-1.0)])  # w >= y^2
            qvec[col_w : col_w + E] = lr.coef_u
        else:
            # y <= log t; u_e >= exp(log_a - 2 y - z_l), u0_l >= exp(log_noise - z_l), sum u + u0 <= 1
            R = E // Ml
            link_of = np.repeat(np.arange(Ml), R)
            z = _unit(col_lse + np.arange(Ml))
            u0 = _unit(col_u0 + np.arange(Ml))
            blocks.exp([y, _const(E, 1.0), t])
            blocks.exp([y.scale(-2.0).shift(ex.log_a) - z.rows(link_of), _const(E, 1.0), w])
            blocks.exp([z.scale(-1.0).shift(ex.log_noise), _const(Ml, 1.0), u0])
            cols = np.hstack([(col_w + np.arange(E)).reshape(Ml, R), (col_u0 + np.arange(Ml))[:, None]])
            blocks.nonneg(_Aff(cols, -np.ones(cols.shape), np.ones(Ml)))
            qvec[col_lse : col_lse + Ml] = ex.weight
    F = 0 if exact else len(lr.far_link)
    if F:
        xf = served(lr.far_link)
        # rows 3f + c of delta = S z + f0 - op (link-major, as far_G's blocks)
        Sm, f0 = _matrix(xf, n)
        perm = (np.arange(3)[None, :] * F + np.arange(F)[:, None]).ravel()  # coordinate-major -> link-major
        Sm, f0 = Sm[perm], f0[perm]
        c0 = f0 - (lr.far_op / L).ravel()
        g = lr.far_g.ravel()
        K = (lr.far_G.T @ lr.far_G).tocsr()
        qvec -= Sm.T @ g
        qvec += 2.0 * (Sm.T @ (K @ c0))
        offset += -float(g @ c0) + float(c0 @ (K @ c0))
        P = (2.0 * (Sm.T @ K @ Sm)).tocsc()

    A, bvec = blocks.matrices()
    # The cone-free objective is a sum over links of ~w nats each (1e5 in total on missions/mission10min.yaml):
    # divided by the total weight it is a mean rate of order one, which took Clarabel 10-15 % fewer
    # iterations on every mission measured (mission10min 21 -> 18 at a 200 m trust region, swarm 19 -> 16);
    # for the exact surrogate it did not help (plane_sitl 21 -> 29), so it keeps scale 1.
    k = 1.0 if exact else 1.0 / max(lr.total_weight, 1e-12)
    return ConicProgram(sp.triu(P, format="csc") * k, qvec * k, A, bvec, blocks.cones, offset, nx, k)


def _fallback_axis(coef: dict[str, np.ndarray], st: _Structure, n_pairs: int) -> np.ndarray:
    """The cone fallback's axis per turning pair (the reference keeps it only for ``st.cone_pairs``)."""
    axis = np.zeros((n_pairs, 2))
    idx = st.cone_pairs if st.cone_pairs is not None else np.arange(n_pairs)
    axis[idx] = coef["axis"]
    return axis


def solve(prog: ConicProgram, settings: dict) -> ConicResult:
    """Solve ``prog`` with Clarabel (``settings``: DefaultSettings attributes); status named as in :data:`STATUS_NAMES`."""
    opts = clarabel.DefaultSettings()
    opts.verbose = False
    for key, value in settings.items():
        setattr(opts, key, value)
    opts.tol_gap_abs *= prog.cost_scale  # the same absolute gap in bit/Hz
    t0 = time.perf_counter()
    solver = clarabel.DefaultSolver(prog.P, prog.q, prog.A, prog.b, prog.cones, opts)
    sol = solver.solve()
    seconds = time.perf_counter() - t0
    name = str(sol.status)
    status = STATUS_NAMES.get(name, name.lower())
    usable = status in ("optimal", "optimal_inaccurate")
    x = np.asarray(sol.x)[: prog.n_x].reshape(-1, 3) if usable else None
    predicted = -(float(sol.obj_val) / prog.cost_scale + prog.offset) if usable else None
    objective = float(sol.obj_val) / prog.cost_scale
    return ConicResult(status, x, predicted, objective, seconds, float(sol.solve_time), int(sol.iterations))
