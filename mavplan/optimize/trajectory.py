"""Trajectory step of Algorithm 1: successive convex approximation (SCA), each subproblem solved by Clarabel.

Two backends state the same convex subproblem (MODEL.md "The trajectory step"):

* ``"clarabel"`` (the default, the planning path): :mod:`mavplan.optimize.conic`
  assembles it at every step as Clarabel's ``P, q, A, b`` and cones with numpy
  index maps, with only the rows that can matter inside the trust region
  (:class:`_Structure`), and solves it with ``clarabel.DefaultSolver``.  No
  CVXPY is imported.  Up to ``EXACT_RATE_MAX_LINKS`` links (U x N) the rate
  surrogate is the exact log-sum-exp form below (exponential cones,
  :class:`_ExactRate`); above, the exponential-cone-free :class:`_LargeRate`:
  conservative and tight at the op like the exact one, a little looser (the
  tangent of ``-log`` in the interference), several times cheaper to solve.
* ``"cvxpy"`` (the reference, used by the tests to prove the direct one is the
  same problem): CVXPY, imported lazily.  On small problems (at most
  ``DPP_MAX_PARAMETER_ENTRIES`` parameter entries) it is built **once** with
  ``cp.Parameter``s (DPP: each step rewrites parameter values) with the exact
  surrogate; on large ones it is rebuilt per step with the rows of
  :class:`_Structure` and :class:`_LargeRate`.  Clarabel is called through
  :class:`~mavplan.optimize.clarabel_fast.FastClarabel`.

Scaling: positions are in units of ``SCALE_M`` (100 m); the interference terms
enter only through logarithms normalised by a reference interference, so the
solver sees numbers of order one although the noise is ~1e-20 W and the
jamming ~1e-8 W.  Every expression is vectorised over (UAV, slot): the size of
the problem grows linearly in U*N plus U^2*N separation rows.

Surrogates (coefficients from :mod:`mavplan.optimize.surrogates`):

* objective: the rate minorant per scheduled UAV-slot (tangent of ``f1`` in
  the distances, ``-log(sigma2 + sum_j A_j / t_j^2)`` with tangent distances
  ``t_j``), as ``-log_sum_exp`` of logs;
* C2, C3 as they are; C10 via the tangent of ``||q - c_j||``;
* C6: Young's inequality (``alpha_max <= 90``) with a cone fallback for
  zero-length steps, or the projection-product bound (``90 < alpha_max < 180``);
* C7: ``|d_z| <= tan(phi) h_op.h/||h_op||``; C9: ``d_op.d/||d_op|| >= v_min dt``;
* C8 on whole segments: ``e.r(t) >= d_min`` at both ends of every slot, with
  ``e`` the op direction at closest approach, which bounds the continuous-time
  distance (waypoints and midpoints included);
* a box trust region around the op, grown after accepted steps and shrunk
  after failed ones.

A step is accepted only if the solve status is optimal or optimal-inaccurate
(Clarabel's Solved / AlmostSolved; a candidate is never trusted on its status alone) and the *true* objective
(mavplan.model) rises with every true constraint met; otherwise the previous
iterate is kept and the trust region shrinks.
"""

from __future__ import annotations

import math
import time
import warnings
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING

import numpy as np
import scipy.sparse as sp

from mavplan.optimize import conic
from mavplan.optimize import surrogates as sg
from mavplan.optimize.feasibility import constraint_violations
from mavplan.scenario import Scenario

if TYPE_CHECKING:
    import cvxpy as cp

SCALE_M = 100.0  # solver length unit (m)
_LN2 = math.log(2.0)
# The surrogate constraints keep this far inside the true ones (m), over the solver tolerance: Clarabel's
# feasibility tolerance is relative, and with the exact rate surrogate's exponential cones a 2e-6 m offset
# was measured to leave C2 steps 1.3e-5 m long (missions/crossing.yaml, 400 m trust region), over the
# acceptance tolerance of 1e-5 m; the candidate was then refused.
_INWARD_M = 5e-5
TRUST_INITIAL_M = 100.0
TRUST_MAX_M = 400.0
TRUST_MIN_M = 1e-2
# On the large path the subproblem grows with the trust region's reach (near jammers get cones, more C8
# and C10 rows are kept).  For fixed wings (v_min > 0) the steps are bounded by the surrogates' geometry
# (C9 and C6 linearized) rather than by the trust region.  Measured on missions/mission10min.yaml, two
# BCD iterations: cap 400 m 16290 bit/Hz in 21.3 s CPU, 200 m 16285 in 14.1 s, 100 m 16088 in 12.6 s.
# Rotary wings' steps are trust-limited (bench lanes, 8 x 1200, two iterations: 18598 bit/Hz at 400 m,
# 17234 at 200 m for the same CPU), so they keep TRUST_MAX_M.
LARGE_TRUST_MAX_M = 200.0
# CVXPY's DPP compilation grows about quadratically with the problem (measured for the generated
# lanes of bench/plan_bench.py: N=160, U=8 took 24 s and 1.5 GiB to compile, and later solves spent
# seconds applying the parameter tensor), while canonicalizing the same problem afresh with
# ``ignore_dpp=True`` takes 0.2 s.  Below this many parameter entries the compile-once DPP path is
# faster (paper.yaml: ~2400 entries, 0.07 s once, then ~0.01 s per step instead of ~0.05 s).
DPP_MAX_PARAMETER_ENTRIES = 20_000
# The direct backend's exact (exponential-cone) rate surrogate up to this many links (U x N), the
# cone-free one above.  Measured with the direct backend (whole plan: bit/Hz, solves, CPU s of the
# optimizer on a loaded 2-core machine): paper.yaml exact 54.13, 18, 1.45 s; cone-free 53.89, 15,
# 0.65 s; plane_sitl.yaml exact 1215.56, 38, 5.1 s; cone-free 1224.51, 53, 4.7 s; the CVXPY path of
# before (exact, DPP): 53.91, 16, 1.50 s and 1215.56, 38, 7.9 s.  Only the exact one keeps paper's
# figure.  One swarm.yaml solve (720 links): exact 1.42 s CPU, 32 iterations; cone-free 0.38 s, 16.
# 400 splits missions/ as DPP_MAX_PARAMETER_ENTRIES did.
EXACT_RATE_MAX_LINKS = 400
# Clarabel's stopping tolerances for the SCA subproblems.  Feasibility stays at its 1e-8 default (the
# surrogate constraints keep _INWARD_M inside the true ones); the duality gap is loosened from 1e-8 to
# 1e-6 relative: a step is accepted on the true objective, so the last digits of the surrogate optimum
# buy nothing (paper.yaml: 31 -> 27 interior-point iterations per solve).
SOLVER_SETTINGS = {"tol_gap_abs": 1e-7, "tol_gap_rel": 1e-6}
OPTIMAL, OPTIMAL_INACCURATE = "optimal", "optimal_inaccurate"  # the statuses with a candidate (CVXPY's names)
BACKENDS = ("clarabel", "cvxpy")


@dataclass
class SolverStats:
    """Accumulated solver figures for the ``solver`` block of a Solution."""

    solves: int = 0
    solver_seconds: float = 0.0  # wall time inside Clarabel (its setup and solve)
    call_seconds: float = 0.0  # wall time inside solve() (the reference: incl. CVXPY's parameter mapping)
    setup_seconds: float = 0.0  # building the subproblem (the direct rows, or the CVXPY problem)
    statuses: Counter = field(default_factory=Counter)
    call_times: list[float] = field(default_factory=list)  # per solve: wall time in solve() (the reference's first compiles)
    solver_times: list[float] = field(default_factory=list)  # per solve: time inside Clarabel
    # per SCA step: (trust region m, predicted gain, true gain, outcome) in bit/Hz; outcome is "accepted",
    # "worse" (true objective fell), "infeasible" (a true constraint broke), "stationary" or "failed"
    steps: list[tuple[float, float, float, str]] = field(default_factory=list)

    @property
    def failed_solves(self) -> int:
        """Solves that returned no usable candidate (status neither optimal nor optimal_inaccurate)."""
        return sum(n for status, n in self.statuses.items() if status not in (OPTIMAL, OPTIMAL_INACCURATE))

    @classmethod
    def combined(cls, parts: list[SolverStats]) -> SolverStats:
        """The figures of several problems (one per start of the optimizer's race) as one: counts and seconds
        summed, statuses counted together, the per-solve and per-step lists joined in ``parts``' order."""
        out = cls()
        for part in parts:
            for f in fields(cls):
                mine, theirs = getattr(out, f.name), getattr(part, f.name)
                if isinstance(mine, Counter):
                    mine.update(theirs)
                elif isinstance(mine, list):
                    mine.extend(theirs)
                else:
                    setattr(out, f.name, mine + theirs)
        return out


@dataclass
class StepResult:
    status: str
    trajectories: np.ndarray | None  # (U, N+1, 3) m, the candidate, None if the solve failed
    predicted: float | None  # the surrogate objective at the candidate (bit/Hz)


class _Affine:
    """``M @ X + c``: a row-linear map of the interior-waypoint variable, as sparse matrix and constant."""

    def __init__(self, matrix: sp.csr_matrix, const: np.ndarray):
        self.matrix = matrix.tocsr()
        self.const = const

    def then(self, rows: sp.spmatrix) -> _Affine:
        return _Affine(rows @ self.matrix, rows @ self.const)

    def expr(self, x: cp.Variable) -> cp.Expression:
        return self.matrix @ x + self.const


def _selector(n_rows: int, n_cols: int, cols: np.ndarray) -> sp.csr_matrix:
    """The 0/1 matrix picking row ``cols[i]`` of an ``n_cols``-row operand into row ``i``."""
    return sp.csr_matrix((np.ones(len(cols)), (np.arange(n_rows), cols)), shape=(n_rows, n_cols))


@dataclass(frozen=True)
class ExternalSeparation:
    """Separation rows against UAVs outside this problem (:mod:`mavplan.optimize.blocks`): ``e.q >= b``.

    ``waypoints`` are this problem's waypoint indices ``u (N+1) + n`` (interior ones only), ``directions``
    (S, 3) unit vectors, ``bounds`` (S,) in solver units (``SCALE_M``).
    """

    waypoints: np.ndarray
    directions: np.ndarray
    bounds: np.ndarray


@dataclass(frozen=True)
class _Structure:
    """Which surrogate rows the subproblem holds (all of them on the compile-once DPP path).

    Above the DPP size limit the subproblem is rebuilt at every step around the op and
    keeps only the rows that can matter inside the trust region (every waypoint moves at
    most ``reach = sqrt(3) trust`` m), which is exact or conservative:

    * C10 for (link, jammer) only where ``rho_op - reach`` can reach the margin, and C8
      for pair segments only where ``closest_op - 2 reach`` can reach ``d_min``: the true
      constraint holds for every point of the trust region otherwise (triangle inequality);
    * the rate's jammer terms as variables only for *near* jammers of each scheduled
      link; a far jammer's distance is bounded by ``rho_op +- reach`` (its interference
      from above, its ``f1`` term from below), a conservative constant;
    * no rate rows for unscheduled links (weight 0).
    """

    links: np.ndarray  # (Ml,) links (u*N + n-1) with a rate term
    rate_link: np.ndarray  # (E,) position in ``links`` of each near (link, jammer) pair, sorted
    rate_jam: np.ndarray  # (E,) jammer index of the pair
    log_noise: np.ndarray  # (Ml,) log((noise + frozen interference bound) / i_ref)
    c10_link: np.ndarray  # (E10,) link of each C10 row
    c10_jam: np.ndarray  # (E10,) jammer of each C10 row
    sep_rows: np.ndarray  # (S,) rows of the pair-segment list kept for C8
    cone_pairs: np.ndarray | None = None  # turning pairs with the cone fallback rows (None: all, as parameters)
    external: ExternalSeparation | None = None  # C8 halves against UAVs of other blocks (direct backend only)


_NOT_PARAMETERS = {"young"}  # coefficient keys without a CVXPY parameter
NEAR_REACH_FACTOR = 3.0  # on the large path a jammer farther than this many trust-region reaches gets the quadratic bound


@dataclass(frozen=True)
class _LargeRate:
    """The rate surrogate of the large (re-canonicalizing) path, without exponential cones.

    Per scheduled link (weight ``w``, nats): the tangent of ``f1`` as in MODEL.md, and the
    interference term ``-log(z)`` replaced by its tangent in ``z = sigma2 + I`` (``-log`` is
    convex: a global lower bound, tight at the op), so that only an upper bound of
    ``I = sum_j A_j / rho_j^2`` is needed:

    * near jammers: ``A_j / t_j^2`` with ``t_j`` the tangent distance (a convex power of an
      affine function: second-order cones), and ``coef_j ||q - c_j||`` as a norm;
    * far jammers (``rho_op > NEAR_REACH_FACTOR * reach``): over the trust region, Taylor
      bounds with the curvature at its nearest point, ``||q - c|| <= r0 + e.dq + |dq|^2/(2 r_lo)``
      and ``1/t^2 <= 1/rho0^2 - 2 e.dq/rho0^3 + 3 (e.dq)^2/rho_lo^4``: a concave quadratic in
      ``dq`` per link (a 3x3 block of the objective's P), tight at the op.

    Coefficients are in solver units (positions / SCALE_M), weights included.
    """

    links: np.ndarray  # (Ml,) links with a rate term
    const: float
    cd: np.ndarray  # (Ml,) coefficient of the link distance norm
    gt: np.ndarray  # (Ml, 3) m, the scheduled GT
    near_link: np.ndarray  # (E,) link of each near (link, jammer) pair
    cr: np.ndarray  # (E,) coefficient of its distance norm
    near_c: np.ndarray  # (E, 3) m, jammer estimate
    near_e: np.ndarray  # (E, 3) tangent direction
    near_off: np.ndarray  # (E,) tangent offset (solver units)
    coef_u: np.ndarray  # (E,) coefficient of 1/t^2
    far_link: np.ndarray  # (F,) links with far jammers
    far_op: np.ndarray  # (F, 3) m, the op
    far_g: np.ndarray  # (F, 3) linear coefficient of dq
    far_G: sp.csr_matrix  # (3F, 3F) block-diagonal, G^T G = the quadratic's matrix
    total_weight: float = 1.0  # sum of the links' weights (bits per nat of rate): the direct backend's cost scale


@dataclass(frozen=True)
class _ExactRate:
    """The exact rate surrogate (MODEL.md, the log-sum-exp form of the compile-once path) for the direct backend.

    Per scheduled link ``l`` (weight ``w``): ``-cd ||q - g|| - sum_j cr_j ||q - c_j||`` and
    ``-w log(noise/i_ref + sum_j exp(log_a_j - 2 log t_j))`` with ``t_j`` the tangent distance,
    every rate jammer of every link (pairs link-major, ``R`` per link).  Solver units, weights included.
    """

    links: np.ndarray  # (Ml,)
    const: float
    cd: np.ndarray  # (Ml,)
    gt: np.ndarray  # (Ml, 3) m
    near_link: np.ndarray  # (E,) = repeat(links, R)
    cr: np.ndarray  # (E,)
    near_c: np.ndarray  # (E, 3) m
    near_e: np.ndarray  # (E, 3)
    near_off: np.ndarray  # (E,)
    log_a: np.ndarray  # (E,) log(A_j / SCALE_M^2 / i_ref)
    weight: np.ndarray  # (Ml,) the log-sum-exp's coefficient
    log_noise: float  # log(noise / i_ref)


class TrajectoryProblem:
    """The parametrised SCA subproblem of one scenario: :meth:`set_point`, :meth:`solve`, :meth:`improve`."""

    def __init__(self, s: Scenario, backend: str = "clarabel", exact_rate: bool | None = None):
        """``exact_rate``: the exact rate surrogate (None: up to ``EXACT_RATE_MAX_LINKS`` links; direct backend only)."""
        if backend not in BACKENDS:
            raise ValueError(f"backend {backend!r}: expected one of {', '.join(BACKENDS)}")
        t0 = time.perf_counter()
        self.s = s
        self.backend = backend
        self.stats = SolverStats()
        U, N = s.n_uavs, s.n_slots
        self.U, self.N = U, N
        M = U * N
        self.trust_m = TRUST_INITIAL_M
        self.external: ExternalSeparation | None = None  # set by mavplan.optimize.blocks before improve()
        self._last_call = (0, "", 0)  # the last improve(): (solves, last step's outcome, failed solves)
        self.rate_jammers = np.nonzero(s.jammer_powers > 0)[0]
        if len(self.rate_jammers):
            self.i_ref = float((s.jammer_powers[self.rate_jammers] * s.radio.beta0 / SCALE_M**2).sum())
        else:
            self.i_ref = s.radio.noise_w
        self.pairs = [(u, v) for u in range(U) for v in range(u + 1, U)]
        R, J = len(self.rate_jammers), s.n_jammers
        # C6 turning pairs (step n, step n-1) for n = 2..N, rows u*(N-1) + (n-2)
        step_rows = np.arange(M).reshape(U, N)
        self.turn_a = step_rows[:, 1:].ravel()
        self.turn_b = step_rows[:, :-1].ravel()
        self.turn_mode: str | None = None
        if s.limits.has_turn_limit and N >= 2:
            self.turn_mode = "young" if math.cos(math.radians(s.limits.turn_max_deg)) >= 0 else "product"
        self._program: conic.ConicProgram | None = None
        if backend == "clarabel":
            self.use_dpp = False
            self.exact_rate = M <= EXACT_RATE_MAX_LINKS if exact_rate is None else exact_rate
            self.stats.setup_seconds += time.perf_counter() - t0
            return
        every = np.arange(M)
        self.full = _Structure(
            links=every,
            rate_link=np.repeat(every, R),
            rate_jam=np.tile(self.rate_jammers, M),
            log_noise=np.full(M, math.log(s.radio.noise_w / self.i_ref)),
            c10_link=np.repeat(every, J),
            c10_jam=np.tile(np.arange(J), M),
            sep_rows=np.arange(len(self.pairs) * N) if s.limits.d_min > 0 else np.zeros(0, dtype=int),
        )
        self._build(self.full)
        self.parameter_entries = sum(p.size for p in self.problem.parameters())
        self.use_dpp = self.parameter_entries <= DPP_MAX_PARAMETER_ENTRIES
        if self.use_dpp and not self.problem.is_dpp():
            raise AssertionError("the trajectory subproblem is not DPP; it would be recompiled at every step")
        self.stats.setup_seconds += time.perf_counter() - t0

    def _build(self, st: _Structure, large: _LargeRate | None = None) -> None:
        """Assemble the CVXPY problem for structure ``st`` (parameters get their values in :meth:`set_point`).

        With ``large`` (the re-canonicalizing path) the rate objective is the exponential-cone-free
        form of :class:`_LargeRate`, built from its constant coefficients.
        """
        import cvxpy as cp

        from mavplan.optimize.clarabel_fast import FastClarabel

        s, U, N, L = self.s, self.U, self.N, SCALE_M
        lim = s.limits
        self.structure = st
        n_all, n_int = U * (N + 1), U * (N - 1)

        # X (interior waypoints, scaled) -> all waypoints, steps, served points
        all_rows = np.arange(n_all).reshape(U, N + 1)
        sel = _selector(n_int, n_all, all_rows[:, 1:N].ravel()).T.tocsr()
        fixed = np.zeros((n_all, 3))
        fixed[all_rows[:, 0]] = s.starts / L
        fixed[all_rows[:, N]] = s.ends / L
        waypoints = _Affine(sel, fixed)
        diff = _selector(U * N, n_all, all_rows[:, 1:].ravel()) - _selector(U * N, n_all, all_rows[:, :-1].ravel())
        steps = waypoints.then(diff)  # row u*N + (n-1) = q_u[n] - q_u[n-1]
        served = waypoints.then(_selector(U * N, n_all, all_rows[:, 1:].ravel()))  # row u*N + (n-1) = q_u[n]
        M = U * N

        x = cp.Variable((n_int, 3), name="waypoints")
        self.x = x
        d_expr = steps.expr(x)
        cons: list[cp.Constraint] = []
        inward = _INWARD_M / L

        # Every Euclidean norm of the problem goes into ONE vectorised SOC block (CVXPY's DPP compile
        # cost grows with the number of cone constraint groups); coefficients sit inside the norms.
        norm_rows: list[cp.Expression] = []

        def add_norms(rows: cp.Expression) -> slice:
            start = sum(r.shape[0] for r in norm_rows)
            norm_rows.append(rows if rows.shape[1] == 3 else cp.hstack([rows, np.zeros((rows.shape[0], 3 - rows.shape[1]))]))
            return slice(start, start + rows.shape[0])

        def rows_of(affine: _Affine, idx: np.ndarray) -> cp.Expression:
            return affine.then(_selector(len(idx), M, idx)).expr(x)

        # trust region, C3
        self.p_x0 = cp.Parameter((n_int, 3), name="x_op")
        self.p_trust = cp.Parameter(nonneg=True, name="trust")
        cons += [x - self.p_x0 <= self.p_trust, self.p_x0 - x <= self.p_trust]
        inward_z = sg.altitude_inward(lim.h_min, lim.h_max, _INWARD_M) / L
        cons += [x[:, 2] >= lim.h_min / L + inward_z, x[:, 2] <= lim.h_max / L - inward_z]

        Ml = len(st.links)
        E = len(st.rate_link) if large is None else 0
        lse_terms: list[tuple[np.ndarray, cp.Expression]] = []
        if large is None:
            # rate objective: coef_d * ||xs - gt|| written as ||coef_d xs - coef_d gt||
            self.p_c0 = cp.Parameter(name="const")
            objective: cp.Expression = self.p_c0
            if Ml:
                self.p_cd = cp.Parameter((Ml, 1), nonneg=True, name="coef_d")
                self.p_cdg = cp.Parameter((Ml, 3), name="coef_d_gt")
                link_norms = add_norms(cp.multiply(self.p_cd, rows_of(served, st.links)) - self.p_cdg)
            # C10: tangent distances per (served point, jammer)
            E10 = len(st.c10_link)
            if E10:
                self.p_ej = cp.Parameter((E10, 3), name="jammer_dir")
                self.p_ecj = cp.Parameter(E10, name="jammer_offset")
                t10 = cp.sum(cp.multiply(self.p_ej, rows_of(served, st.c10_link)), axis=1) - self.p_ecj
                cons.append(t10 >= lim.jammer_margin / L + inward)
            # the rate's near jammers: f1 terms as norms, the interference through tangent distances t
            if E:
                xr = rows_of(served, st.links[st.rate_link])
                self.p_cr = cp.Parameter((E, 1), nonneg=True, name="coef_rho")
                self.p_crc = cp.Parameter((E, 3), name="coef_rho_c")
                rho_norms = add_norms(cp.multiply(self.p_cr, xr) - self.p_crc)
                self.p_ejr = cp.Parameter((E, 3), name="rate_jammer_dir")
                self.p_ecjr = cp.Parameter(E, name="rate_jammer_offset")
                t_lin = cp.sum(cp.multiply(self.p_ejr, xr), axis=1) - self.p_ecjr
                t = cp.Variable(E, name="tangent_distance")  # t <= t_lin keeps lse parameter-free (DPP)
                cons.append(t <= t_lin)
                log_t = cp.log(t)
                log_a = np.log(s.jammer_powers[st.rate_jam] * s.radio.beta0 / L**2 / self.i_ref)
                counts = np.bincount(st.rate_link, minlength=Ml)
                offsets = np.concatenate([[0], np.cumsum(counts)[:-1]])
                for k in np.unique(counts[counts > 0]):
                    pos = np.nonzero(counts == k)[0]
                    flat = (offsets[pos][:, None] + np.arange(k)[None]).ravel()
                    args = log_a[flat] - 2.0 * log_t[flat]
                    args = cp.reshape(args, (len(pos), int(k)), order="C")
                    lse = cp.log_sum_exp(cp.hstack([args, st.log_noise[pos][:, None]]), axis=1)
                    lse_terms.append((pos, lse))
        else:
            objective = cp.Constant(large.const)
            if len(large.links):
                xs = rows_of(served, large.links)
                link_norms = add_norms(cp.multiply(large.cd[:, None], xs) - large.cd[:, None] * large.gt / L)
                Ml = len(large.links)
            if len(large.near_link):
                xr = rows_of(served, large.near_link)
                rho_norms_l = add_norms(cp.multiply(large.cr[:, None], xr) - large.cr[:, None] * large.near_c / L)
                t_lin = cp.sum(cp.multiply(large.near_e, xr), axis=1) - large.near_off
                objective = objective - cp.sum(cp.multiply(large.coef_u, cp.power(t_lin, -2)))
            if len(large.far_link):
                delta = rows_of(served, large.far_link) - large.far_op / L
                objective = objective + cp.sum(cp.multiply(large.far_g, delta))
                objective = objective - cp.sum_squares(large.far_G @ cp.vec(delta, order="C"))
            E10 = len(st.c10_link)
            if E10:
                self.p_ej = cp.Parameter((E10, 3), name="jammer_dir")
                self.p_ecj = cp.Parameter(E10, name="jammer_offset")
                t10 = cp.sum(cp.multiply(self.p_ej, rows_of(served, st.c10_link)), axis=1) - self.p_ecj
                cons.append(t10 >= lim.jammer_margin / L + inward)
        # C2 speed
        speed_norms = add_norms(d_expr)

        # C6 turning, pairs (step n, step n-1) for n = 2..N, rows u*(N-1) + (n-2)
        dh = d_expr[:, :2]
        cone_norms = None
        if self.turn_mode is not None:
            n_pairs = len(self.turn_a)
            a = steps.then(_selector(n_pairs, U * N, self.turn_a)).expr(x)[:, :2]
            b = steps.then(_selector(n_pairs, U * N, self.turn_b)).expr(x)[:, :2]
            self.p_s0 = cp.Parameter((n_pairs, 2), name="turn_sum_op")
            self.p_s0sq = cp.Parameter(n_pairs, name="turn_sum_op_sq")
            dot_lin = (2 * cp.sum(cp.multiply(self.p_s0, a + b), axis=1) - self.p_s0sq) / 4
            cos_alpha = math.cos(math.radians(lim.turn_max_deg))
            if self.turn_mode == "young":
                # ||a-b||^2/4 + (cos theta/2) ||a||^2 + (cos/(2 theta)) ||b||^2 <= dot_lin + relax
                self.p_ra = cp.Parameter((n_pairs, 1), nonneg=True, name="young_a_sqrt")
                self.p_rb = cp.Parameter((n_pairs, 1), nonneg=True, name="young_b_sqrt")
                self.p_relax = cp.Parameter(n_pairs, nonneg=True, name="young_off")
                stacked = cp.hstack([(a - b) / 2, cp.multiply(self.p_ra, a), cp.multiply(self.p_rb, b)])
                # ||stacked||^2 <= r as one rotated cone per pair: ||(stacked, (r - 1)/2)|| <= (r + 1)/2
                rhs = dot_lin + self.p_relax
                young_rows = cp.hstack([stacked, cp.reshape((rhs - 1) / 2, (n_pairs, 1), order="C")])
                cons.append(cp.norm(young_rows, 2, axis=1) <= (rhs + 1) / 2)
                # cone fallback: ||kc a|| <= axis.a and ||kc b|| <= axis.b
                # (on the large path only for the pairs that use it)
                cp_idx = st.cone_pairs if st.cone_pairs is not None else np.arange(n_pairs)
                if len(cp_idx):
                    a_c, b_c = a[cp_idx], b[cp_idx]
                    self.p_kc = cp.Parameter((len(cp_idx), 1), nonneg=True, name="cone_cos")
                    self.p_axis = cp.Parameter((len(cp_idx), 2), name="cone_axis")
                    cone_a = add_norms(cp.multiply(self.p_kc, a_c))
                    cone_b = add_norms(cp.multiply(self.p_kc, b_c))
                    cone_norms = (cone_a, cone_b, cp.sum(cp.multiply(self.p_axis, a_c), axis=1), cp.sum(cp.multiply(self.p_axis, b_c), axis=1))
            else:
                nu = -cos_alpha
                self.p_ea = cp.Parameter((n_pairs, 2), name="dir_a")
                self.p_eb = cp.Parameter((n_pairs, 2), name="dir_b")
                self.p_ea2 = cp.Parameter((n_pairs, 2), name="dir_a_scaled")
                self.p_eb2 = cp.Parameter((n_pairs, 2), name="dir_b_scaled")
                self.p_p0 = cp.Parameter(n_pairs, name="product_const")
                xa = cp.sum(cp.multiply(self.p_ea, a), axis=1)
                yb = cp.sum(cp.multiply(self.p_eb, b), axis=1)
                prod_lb = (
                    cp.sum(cp.multiply(self.p_ea2, a), axis=1)
                    + cp.sum(cp.multiply(self.p_eb2, b), axis=1)
                    - self.p_p0
                    - (nu / 4) * cp.square(xa - yb)
                )
                cons += [dot_lin - cp.sum(cp.square(a - b), axis=1) / 4 + prod_lb >= 0, xa >= 0, yb >= 0]

        norms = cp.norm(cp.vstack(norm_rows), 2, axis=1)
        if Ml:
            objective = objective - cp.sum(norms[link_norms])
        if large is not None and len(large.near_link):
            objective = objective - cp.sum(norms[rho_norms_l])
        if E:
            objective = objective - cp.sum(norms[rho_norms])
            self.p_cf = cp.Parameter(Ml, nonneg=True, name="coef_f2")
            for pos, term in lse_terms:
                objective = objective - cp.sum(cp.multiply(self.p_cf[pos], term))
        cons.append(norms[speed_norms] <= lim.v_max * s.slot_s / L - inward)
        if cone_norms is not None:
            cons += [norms[cone_norms[0]] <= cone_norms[2], norms[cone_norms[1]] <= cone_norms[3]]

        # C7 climbing
        if lim.has_climb_limit:
            self.p_climb = cp.Parameter((U * N, 2), name="climb_dir")
            self.p_climb_inward = cp.Parameter(U * N, nonneg=True, name="climb_inward")
            allowed = cp.sum(cp.multiply(self.p_climb, dh), axis=1) - self.p_climb_inward
            cons += [d_expr[:, 2] <= allowed, -d_expr[:, 2] <= allowed]
        # C9 minimum speed
        if lim.v_min > 0:
            self.p_vdir = cp.Parameter((U * N, 3), name="speed_dir")
            cons.append(cp.sum(cp.multiply(self.p_vdir, d_expr), axis=1) >= lim.v_min * s.slot_s / L + inward)
        # C8 separation on whole segments (pair-major rows p*N + n)
        S = len(st.sep_rows)
        if S:
            iu = np.array([p[0] for p in self.pairs])[st.sep_rows // N]
            iv = np.array([p[1] for p in self.pairs])[st.sep_rows // N]
            n_idx = st.sep_rows % N
            start_rel = _selector(S, n_all, iu * (N + 1) + n_idx) - _selector(S, n_all, iv * (N + 1) + n_idx)
            end_rel = _selector(S, n_all, iu * (N + 1) + n_idx + 1) - _selector(S, n_all, iv * (N + 1) + n_idx + 1)
            r0 = waypoints.then(start_rel).expr(x)
            r1 = waypoints.then(end_rel).expr(x)
            self.p_sep = cp.Parameter((S, 3), name="separation_dir")
            dmin = lim.d_min / L + inward
            cons += [cp.sum(cp.multiply(self.p_sep, r0), axis=1) >= dmin, cp.sum(cp.multiply(self.p_sep, r1), axis=1) >= dmin]

        self.problem = cp.Problem(cp.Maximize(objective), cons)
        self._solver = getattr(self, "_solver", None) or FastClarabel()

    def _exact_rate(self, lin: sg.RateLinearization, weight: np.ndarray, gt: np.ndarray) -> _ExactRate:
        """The exact (log-sum-exp) rate surrogate's coefficients for the direct backend (as :meth:`_set_rate_parameters`)."""
        s, L = self.s, SCALE_M
        jr = self.rate_jammers
        R = len(jr)
        links = np.nonzero(weight > 0)[0]
        w = weight[links]
        coef = lin.coef_rho[links]  # (Ml, R)
        log_noise = math.log(s.radio.noise_w / self.i_ref)
        const = lin.const[links] - coef @ s.jammer_radii[jr] - math.log(self.i_ref)
        if R == 0:
            const = const - log_noise
        near_c = np.tile(s.jammer_positions[jr], (len(links), 1))
        near_e = lin.e[links].reshape(-1, 3)
        radii = np.tile(s.jammer_radii[jr], len(links))
        return _ExactRate(
            links=links,
            const=float(np.sum(w * const)),
            cd=w * (-lin.coef_d[links]) * L,
            gt=gt[links],
            near_link=np.repeat(links, R),
            cr=(w[:, None] * (-coef) * L).ravel(),
            near_c=near_c,
            near_e=near_e,
            near_off=np.sum(near_e * near_c / L, axis=-1) + radii / L,
            log_a=np.tile(np.log(s.jammer_powers[jr] * s.radio.beta0 / L**2 / self.i_ref), len(links)),
            weight=w,
            log_noise=log_noise,
        )

    def _large_point(self, q: np.ndarray, lin: sg.RateLinearization, weight: np.ndarray, gt: np.ndarray) -> tuple[_Structure, _LargeRate]:
        """The rows that can matter within the trust region around ``q`` and the exponential-cone-free
        rate surrogate of :class:`_LargeRate` (coefficients in solver units)."""
        s, L = self.s, SCALE_M
        q_served = q[:, 1:].reshape(-1, 3)
        reach = math.sqrt(3.0) * self.trust_m
        links = np.nonzero(weight > 0)[0]
        w = weight[links]
        jr = self.rate_jammers
        a = s.jammer_powers[jr] * s.radio.beta0  # (R,) W m^2
        qs = q_served[links]
        diff = qs[:, None] - s.jammer_positions[jr][None]  # (Ml, R, 3)
        r0 = np.linalg.norm(diff, axis=-1)
        e = lin.e[links]  # (Ml, R, 3) unit c_j -> q_op
        rho0 = np.maximum(r0 - s.jammer_radii[jr][None], sg.MIN_JAMMER_DISTANCE_M)
        interference = np.sum(a[None] / rho0**2, axis=-1)
        z_op = s.radio.noise_w + interference  # (Ml,)
        coef = lin.coef_rho[links]  # (Ml, R) <= 0, per metre of rho
        near = rho0 <= NEAR_REACH_FACTOR * reach
        far = ~near
        # constant: f1's tangent constant, -log z_op + I_op / z_op (tangent of -log in I), -coef Q (near),
        # coef rho0 - A / (z rho0^2) (far: the value at the op of their bounds)
        c_link = lin.const[links] - np.log(z_op) + interference / z_op
        c_link += np.sum(np.where(near, -coef * s.jammer_radii[jr][None], coef * rho0 - a[None] / (z_op[:, None] * rho0**2)), axis=-1)
        const = float(np.sum(w * c_link))
        # near jammers: -|coef| ||q - c|| as norms, -(A/z) / t^2 with t the tangent distance
        pos, jj = np.nonzero(near)
        cr = w[pos] * (-coef[pos, jj]) * L
        near_e = e[pos, jj]
        near_c = s.jammer_positions[jr][jj]
        near_off = np.sum(near_e * near_c / L, axis=-1) + s.jammer_radii[jr][jj] / L
        coef_u = w[pos] * a[jj] / (z_op[pos] * L**2)
        # far jammers: ||q - c|| <= r0 + e.dq + |dq|^2 / (2 r_lo), 1/t^2 <= 1/rho0^2 - 2 e.dq / rho0^3 + 3 (e.dq)^2 / rho_lo^4
        rho_lo = np.where(far, rho0 - reach, 1.0)
        r_lo = np.where(far, r0 - reach, 1.0)
        lin_coef = np.where(far, coef + 2.0 * a[None] / (z_op[:, None] * rho0**3), 0.0)  # per metre of e.dq
        g = w[:, None] * L * np.sum(lin_coef[..., None] * e, axis=1)  # (Ml, 3) per solver unit of dq
        iso = np.sum(np.where(far, -coef / (2.0 * r_lo), 0.0), axis=-1)  # (Ml,) per m^2 of |dq|^2
        rank1 = np.where(far, 3.0 * a[None] / (z_op[:, None] * rho_lo**4), 0.0)  # (Ml, R) per m^2 of (e.dq)^2
        K = iso[:, None, None] * np.eye(3)[None] + np.einsum("mr,mri,mrj->mij", rank1, e, e)
        K *= (w * L**2)[:, None, None]
        has_far = np.any(far, axis=-1)
        far_links = np.nonzero(has_far)[0]
        lam, vec = np.linalg.eigh(K[far_links])
        G = np.sqrt(np.maximum(lam, 0.0))[:, :, None] * np.transpose(vec, (0, 2, 1))  # G^T G = K
        nf = len(far_links)
        rows = np.repeat(np.arange(3 * nf).reshape(nf, 3), 3, axis=1).ravel()
        cols = np.tile(np.arange(3 * nf).reshape(nf, 1, 3), (1, 3, 1)).ravel()
        far_G = sp.csr_matrix((G.ravel(), (rows, cols)), shape=(3 * nf, 3 * nf))
        large = _LargeRate(
            links=links,
            const=const,
            cd=w * (-lin.coef_d[links]) * L,
            gt=gt[links],
            near_link=links[pos],
            cr=cr,
            near_c=near_c,
            near_e=near_e,
            near_off=near_off,
            coef_u=coef_u,
            far_link=links[far_links],
            far_op=qs[far_links],
            far_g=g[far_links],
            far_G=far_G,
            total_weight=float(np.sum(w)),
        )
        if s.n_jammers:
            dist = np.linalg.norm(q_served[:, None] - s.jammer_positions[None], axis=-1) - s.jammer_radii[None]
            c10_link, c10_jam = np.nonzero(dist - reach <= s.limits.jammer_margin + 1.0)
        else:
            c10_link = c10_jam = np.zeros(0, dtype=int)
        sep_rows = np.zeros(0, dtype=int)
        if self.pairs and s.limits.d_min > 0:
            iu = np.array([p[0] for p in self.pairs])
            iv = np.array([p[1] for p in self.pairs])
            rel = q[iu] - q[iv]
            r_0, r_1 = rel[:, :-1].reshape(-1, 3), rel[:, 1:].reshape(-1, 3)
            closest = sg.segment_separation_surrogate(r_0, r_1, sg.segment_separation_direction(r_0, r_1))
            sep_rows = np.nonzero(closest - 2.0 * reach <= s.limits.d_min + 1.0)[0]
        empty = np.zeros(0, dtype=int)
        cone_pairs = None
        if s.limits.has_turn_limit and self.N >= 2 and math.cos(math.radians(s.limits.turn_max_deg)) >= 0:
            h = np.diff(q, axis=1).reshape(-1, 3)[:, :2]
            step_rows = np.arange(self.U * self.N).reshape(self.U, self.N)
            a_op, b_op = h[step_rows[:, 1:].ravel()], h[step_rows[:, :-1].ravel()]
            young = sg.turn_linearization(a_op, b_op, s.limits.turn_max_deg).young
            cone_pairs = np.nonzero(~young)[0]
        if self.external is not None and self.backend != "clarabel":
            raise NotImplementedError("external separation rows (per-UAV blocks) are assembled by the direct backend only")
        structure = _Structure(links, empty, empty, np.zeros(len(links)), c10_link, c10_jam, sep_rows, cone_pairs, self.external)
        return structure, large

    # ------------------------------------------------------------------ parameters

    def set_point(self, trajectories: np.ndarray, schedule: np.ndarray, power_w: np.ndarray) -> None:
        """Write the surrogates' coefficients around the op ``trajectories`` for schedule/power.

        On the re-canonicalizing path (large problems) the problem is rebuilt here with only the
        rows that can matter inside the current trust region.
        """
        s, U, N, L = self.s, self.U, self.N, SCALE_M
        q = np.asarray(trajectories, dtype=float)
        self.q_op = q.copy()
        q_served = q[:, 1:].reshape(-1, 3)  # row u*N + (n-1)
        gt_idx = np.asarray(schedule, dtype=int).T.ravel()  # (U*N,)
        scheduled = gt_idx >= 0
        gt = np.where(scheduled[:, None], s.gt_positions[np.maximum(gt_idx, 0)], 0.0)
        power = np.where(scheduled, np.asarray(power_w)[np.maximum(gt_idx, 0), np.tile(np.arange(N), U)], 0.0)
        weight = (scheduled & (power > 0)).astype(float) * s.slot_s / _LN2  # bits, times dt

        jr = self.rate_jammers
        lin = sg.rate_linearization(
            q_served, gt, power, s.jammer_positions[jr], s.jammer_radii[jr], s.jammer_powers[jr], s.radio.beta0, s.radio.noise_w
        )
        large = None
        t0 = time.perf_counter()
        if self.use_dpp:
            st = self.full
        else:
            st, large = self._large_point(q, lin, weight, gt)
            if self.backend == "cvxpy":
                self._build(st, large)
        self.large = large
        self.structure = st
        coef = self._constraint_coefficients(q, st)
        if self.backend == "clarabel":
            assert large is not None
            rate: _LargeRate | _ExactRate = large
            if self.exact_rate:
                rate = self._exact_rate(lin, weight, gt)
            self._program = conic.assemble(
                s, q, self.trust_m, st, rate, coef, self.turn_mode, (self.turn_a, self.turn_b), self.pairs, L, _INWARD_M
            )
            self.stats.setup_seconds += time.perf_counter() - t0
            return
        if not self.use_dpp:
            self.stats.setup_seconds += time.perf_counter() - t0
        self.p_x0.value = q[:, 1:N].reshape(-1, 3) / L
        self.p_trust.value = self.trust_m / L
        if large is None:
            self._set_rate_parameters(st, lin, weight, gt)
        for key, value in coef.items():
            if key not in _NOT_PARAMETERS:
                getattr(self, "p_" + key).value = value

    def _set_rate_parameters(self, st: _Structure, lin: sg.RateLinearization, weight: np.ndarray, gt: np.ndarray) -> None:
        """The exact (log-sum-exp) rate surrogate's parameters on the DPP path."""
        s, L = self.s, SCALE_M
        jr = self.rate_jammers
        links = st.links
        w = weight[links]
        # constants: f1's tangent constant, -coef Q of the near jammers' distances, the frozen bounds
        near_q = np.zeros(len(links))
        if len(st.rate_link):
            jpos = np.searchsorted(jr, st.rate_jam)
            np.add.at(near_q, st.rate_link, -lin.coef_rho[links[st.rate_link], jpos] * s.jammer_radii[st.rate_jam])
        const = lin.const[links] + near_q - math.log(self.i_ref)
        if len(links):
            counts = np.bincount(st.rate_link, minlength=len(links))
            const = const - np.where(counts == 0, st.log_noise, 0.0)  # links without a near jammer: -log(noise_eff)
            cd = w * (-lin.coef_d[links]) * L
            self.p_cd.value = cd[:, None]
            self.p_cdg.value = cd[:, None] * gt[links] / L
        self.p_c0.value = float(np.sum(w * const))
        if len(st.rate_link):
            jpos = np.searchsorted(jr, st.rate_jam)
            m = links[st.rate_link]
            cr = w[st.rate_link] * (-lin.coef_rho[m, jpos]) * L
            self.p_cr.value = cr[:, None]
            self.p_crc.value = cr[:, None] * s.jammer_positions[st.rate_jam] / L
            e = lin.e[m, jpos]
            self.p_ejr.value = e
            self.p_ecjr.value = np.sum(e * s.jammer_positions[st.rate_jam] / L, axis=-1) + s.jammer_radii[st.rate_jam] / L
            self.p_cf.value = w

    def _constraint_coefficients(self, q: np.ndarray, st: _Structure) -> dict[str, np.ndarray]:
        """Keep-out, turning, climbing, minimum speed and separation surrogates around the op ``q``.

        Keyed by the reference backend's parameter names (``p_<key>``); ``young`` (the turning pairs
        with usable steps) is for the direct backend only.
        """
        s, U, N, L = self.s, self.U, self.N, SCALE_M
        out: dict[str, np.ndarray] = {}
        if len(st.c10_link):
            q_served = q[:, 1:].reshape(-1, 3)
            e, _ = sg.unit_rows(q_served[st.c10_link] - s.jammer_positions[st.c10_jam])
            out["ej"] = e
            out["ecj"] = np.sum(e * s.jammer_positions[st.c10_jam] / L, axis=-1) + s.jammer_radii[st.c10_jam] / L
        steps = np.diff(q, axis=1).reshape(-1, 3)  # metres, row u*N + (n-1)
        h = steps[:, :2]
        if self.turn_mode is not None:
            a_op, b_op = h[self.turn_a], h[self.turn_b]
            if self.turn_mode == "young":
                tl = sg.turn_linearization(a_op, b_op, s.limits.turn_max_deg, sg.turn_fallback_axes(h, U, N))
                young = tl.young
                out["young"] = young
                s0 = tl.sum_op / L
                out["s0"] = s0
                out["s0sq"] = np.sum(s0**2, axis=-1)
                out["ra"] = np.sqrt(np.where(young, tl.cos_alpha * tl.theta / 2, 0.0))[:, None]
                out["rb"] = np.sqrt(np.where(young, tl.cos_alpha / (2 * np.where(young, tl.theta, 1.0)), 0.0))[:, None]
                out["relax"] = np.where(young, 0.0, 1.01 * (s.limits.v_max * s.slot_s / L) ** 2)
                half = math.cos(math.radians(s.limits.turn_max_deg) / 2)
                cp_idx = st.cone_pairs if st.cone_pairs is not None else np.arange(len(young))
                if len(cp_idx):
                    out["kc"] = np.where(young, 0.0, half)[cp_idx, None]
                    out["axis"] = tl.axis[cp_idx]
            else:
                tl = sg.turn_linearization(a_op, b_op, s.limits.turn_max_deg)
                nu = -tl.cos_alpha
                s0 = tl.sum_op / L
                sig = tl.proj_sum / L
                out["s0"] = s0
                out["s0sq"] = np.sum(s0**2, axis=-1)
                out["ea"] = tl.dir_a
                out["eb"] = tl.dir_b
                out["ea2"] = tl.dir_a * (nu * sig / 2)[:, None]
                out["eb2"] = tl.dir_b * (nu * sig / 2)[:, None]
                out["p0"] = nu * sig**2 / 4
        if s.limits.has_climb_limit:
            # |d_z| <= tan(phi) e.h with e the op step's direction; a zero-length op step takes its
            # neighbours' (sg.fallback_axes) and is not pulled inward: |d_z| <= -inward would make the
            # op itself infeasible (a hovering UAV), and e.h <= ||h|| keeps the row conservative
            usable = sg.unit_rows(h, sg.TINY_STEP_M)[1] > sg.TINY_STEP_M
            out["climb"] = math.tan(math.radians(s.limits.climb_max_deg)) * sg.fallback_axes(h, U, N)
            out["climb_inward"] = np.where(usable, _INWARD_M / SCALE_M, 0.0)
        if s.limits.v_min > 0:
            out["vdir"] = sg.unit_rows(steps)[0]
        if len(st.sep_rows):
            iu = np.array([p[0] for p in self.pairs])
            iv = np.array([p[1] for p in self.pairs])
            rel = q[iu] - q[iv]  # (P, N+1, 3)
            dirs = sg.segment_separation_direction(rel[:, :-1].reshape(-1, 3), rel[:, 1:].reshape(-1, 3))
            out["sep"] = dirs[st.sep_rows]
        return out

    # ------------------------------------------------------------------ one solve

    def solve(self) -> StepResult:
        """Solve the subproblem at the current op; the candidate trajectories or a failure status."""
        t0 = time.perf_counter()
        if self.backend == "clarabel":
            x, predicted, status, inside = self._solve_direct()
        else:
            x, predicted, status, inside = self._solve_cvxpy()
        elapsed = time.perf_counter() - t0
        self.stats.call_seconds += elapsed
        self.stats.call_times.append(elapsed)
        self.stats.solver_times.append(inside)
        self.stats.solver_seconds += inside
        self.stats.solves += 1
        self.stats.statuses[status] += 1
        if status not in (OPTIMAL, OPTIMAL_INACCURATE) or x is None or predicted is None:
            return StepResult(status, None, None)
        s, N = self.s, self.N
        q = self.q_op.copy()
        q[:, 1:N] = x.reshape(self.U, N - 1, 3) * SCALE_M
        q[:, :, 2] = np.clip(q[:, :, 2], s.limits.h_min, s.limits.h_max)
        return StepResult(status, q, predicted)

    def _solve_direct(self) -> tuple[np.ndarray | None, float | None, str, float]:
        """Clarabel on the assembled program: (interior waypoints in solver units, predicted bit/Hz, status, seconds inside)."""
        if self._program is None:
            raise RuntimeError("set_point() first")
        try:
            result = conic.solve(self._program, SOLVER_SETTINGS)
        except Exception as exc:  # Clarabel rejected the data or gave up: no candidate, the iterate is kept
            return None, None, f"solver_error: {str(exc)[:60]}", 0.0
        self.last_conic = result
        return result.x, result.predicted, result.status, result.seconds

    def _solve_cvxpy(self) -> tuple[np.ndarray | None, float | None, str, float]:
        """The reference backend: CVXPY's problem solved with Clarabel through FastClarabel."""
        import cvxpy as cp

        inside_before = self._solver.seconds
        try:
            with warnings.catch_warnings():  # counted as status optimal_inaccurate; the candidate is checked below
                warnings.filterwarnings("ignore", message="Solution may be inaccurate", category=UserWarning)
                self.problem.solve(solver=self._solver, ignore_dpp=not self.use_dpp, **SOLVER_SETTINGS)
            status = self.problem.status
        except cp.error.SolverError as exc:  # Clarabel gave up
            status = f"solver_error: {str(exc)[:60]}"
        inside = self._solver.seconds - inside_before
        if status not in (OPTIMAL, OPTIMAL_INACCURATE) or self.x.value is None:
            return None, None, status, inside
        return np.asarray(self.x.value), float(self.problem.value), status, inside

    # ------------------------------------------------------------------ the SCA loop

    def improve(
        self,
        trajectories: np.ndarray,
        schedule: np.ndarray,
        power_w: np.ndarray,
        objective: Callable[[np.ndarray], float],
        max_steps: int,
        rel_tol: float,
    ) -> tuple[np.ndarray, float, int]:
        """Up to ``max_steps`` SCA steps from ``trajectories``; returns (trajectories, true objective, steps taken).

        ``objective(Q)`` is the true throughput (bit/Hz) for the fixed schedule and powers.
        Stops when an accepted step gains less than ``rel_tol`` (relative) or the
        trust region collapses.  The returned objective is never below the input's.
        """
        q = np.asarray(trajectories, dtype=float)
        value = objective(q)
        solves_before, failed_before = self.stats.solves, self.stats.failed_solves
        taken = 0
        for _ in range(max_steps):
            self.set_point(q, schedule, power_w)
            result = self.solve()
            taken += 1
            trust = self.trust_m
            if result.trajectories is None or result.predicted is None:
                self.stats.steps.append((trust, math.nan, math.nan, "failed"))
            else:
                predicted_gain = result.predicted - value
                if predicted_gain <= rel_tol * 1e-2 * max(abs(value), 1e-12):
                    self.stats.steps.append((trust, predicted_gain, 0.0, "stationary"))
                    break  # the op is (numerically) stationary for the surrogate
                cand_value = objective(result.trajectories)
                broken = constraint_violations(self.s, result.trajectories)
                outcome = "infeasible" if broken else ("worse" if cand_value <= value else "accepted")
                self.stats.steps.append((trust, predicted_gain, cand_value - value, outcome))
                if outcome == "accepted":
                    gain = cand_value - value
                    q, value = result.trajectories, cand_value
                    fixed_wing_large = not self.use_dpp and self.s.limits.v_min > 0
                    self.trust_m = min(self.trust_m * 2.0, LARGE_TRUST_MAX_M if fixed_wing_large else TRUST_MAX_M)
                    if gain < rel_tol * max(abs(value), 1e-12):
                        break
                    continue
            self.trust_m *= 0.25
            if self.trust_m < TRUST_MIN_M:
                self.trust_m = TRUST_MIN_M
                break
        last = self.stats.steps[-1][3] if self.stats.steps else ""
        self._last_call = (self.stats.solves - solves_before, last, self.stats.failed_solves - failed_before)
        return q, value, taken

    def last_call_rejected(self) -> bool:
        """The last :meth:`improve` made one SCA step, and the true objective or constraints refused it."""
        solves, outcome, _ = self._last_call
        return solves == 1 and outcome in ("worse", "infeasible")

    def last_call_failed(self) -> bool:
        """Every solve of the last :meth:`improve` failed (no usable candidate)."""
        solves, _, failed = self._last_call
        return solves > 0 and failed == solves

