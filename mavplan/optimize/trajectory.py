"""Trajectory step of Algorithm 1: successive convex approximation (SCA) with CVXPY + Clarabel.

The convex subproblem (MODEL.md "The trajectory step") is built **once** per
scenario with ``cp.Parameter``s; it is DPP, so CVXPY compiles it once and each
SCA step only rewrites parameter values (above ``DPP_MAX_PARAMETER_ENTRIES``
the same problem is re-canonicalized per step instead, because CVXPY's DPP
compilation grows about quadratically).  The schedule and powers enter as
nonnegative per-(UAV, slot) weights, so a new schedule needs no rebuild either.
Clarabel is called through :class:`~mavplan.optimize.clarabel_fast.FastClarabel`
(CVXPY's interface with a linear-time restructuring of the compiled problem).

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
(a candidate is never trusted on its status alone) and the *true* objective
(mavplan.model) rises with every true constraint met; otherwise the previous
iterate is kept and the trust region shrinks.
"""

from __future__ import annotations

import math
import time
import warnings
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field

import cvxpy as cp
import numpy as np
import scipy.sparse as sp

from mavplan.optimize import surrogates as sg
from mavplan.optimize.clarabel_fast import FastClarabel
from mavplan.optimize.feasibility import constraint_violations
from mavplan.scenario import Scenario

SCALE_M = 100.0  # solver length unit (m)
_LN2 = math.log(2.0)
_INWARD_M = 2e-6  # the surrogate constraints keep this far inside the true ones (m), over solver tolerance
TRUST_INITIAL_M = 100.0
TRUST_MAX_M = 400.0
TRUST_MIN_M = 1e-2
# CVXPY's DPP compilation grows about quadratically with the problem (measured for the generated
# lanes of bench/plan_bench.py: N=160, U=8 took 24 s and 1.5 GiB to compile, and later solves spent
# seconds applying the parameter tensor), while canonicalizing the same problem afresh with
# ``ignore_dpp=True`` takes 0.2 s.  Below this many parameter entries the compile-once DPP path is
# faster (paper.yaml: ~2400 entries, 0.07 s once, then ~0.01 s per step instead of ~0.05 s).
DPP_MAX_PARAMETER_ENTRIES = 20_000


@dataclass
class SolverStats:
    """Accumulated solver figures for the ``solver`` block of a Solution."""

    solves: int = 0
    solver_seconds: float = 0.0  # Clarabel's own solve time
    call_seconds: float = 0.0  # wall time inside problem.solve (incl. CVXPY's parameter mapping)
    setup_seconds: float = 0.0  # building the CVXPY problem
    statuses: Counter = field(default_factory=Counter)
    call_times: list[float] = field(default_factory=list)  # per solve: wall time in problem.solve (the first compiles)
    solver_times: list[float] = field(default_factory=list)  # per solve: time inside Clarabel

    @property
    def failed_solves(self) -> int:
        """Solves that returned no usable candidate (status neither optimal nor optimal_inaccurate)."""
        return sum(n for status, n in self.statuses.items() if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE))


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


class TrajectoryProblem:
    """The parametrised SCA subproblem of one scenario: :meth:`set_point`, :meth:`solve`, :meth:`improve`."""

    def __init__(self, s: Scenario):
        t0 = time.perf_counter()
        self.s = s
        self.stats = SolverStats()
        lim = s.limits
        U, N, L = s.n_uavs, s.n_slots, SCALE_M
        self.U, self.N = U, N
        self.trust_m = TRUST_INITIAL_M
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

        x = cp.Variable((n_int, 3), name="waypoints")
        self.x = x
        d_expr = steps.expr(x)
        xs = served.expr(x)
        cons: list[cp.Constraint] = []
        inward = _INWARD_M / L

        # Every Euclidean norm of the problem goes into ONE vectorised SOC block (CVXPY's DPP compile
        # cost grows with the number of cone constraint groups); coefficients sit inside the norms.
        norm_rows: list[cp.Expression] = []

        def add_norms(rows: cp.Expression) -> slice:
            start = sum(r.shape[0] for r in norm_rows)
            norm_rows.append(rows if rows.shape[1] == 3 else cp.hstack([rows, np.zeros((rows.shape[0], 3 - rows.shape[1]))]))
            return slice(start, start + rows.shape[0])

        # trust region, C3
        self.p_x0 = cp.Parameter((n_int, 3), name="x_op")
        self.p_trust = cp.Parameter(nonneg=True, name="trust")
        cons.append(cp.abs(x - self.p_x0) <= self.p_trust)
        cons += [x[:, 2] >= lim.h_min / L + inward, x[:, 2] <= lim.h_max / L - inward]

        # rate objective: coef_d * ||xs - gt|| written as ||coef_d xs - coef_d gt||
        M = U * N
        self.p_cd = cp.Parameter((M, 1), nonneg=True, name="coef_d")
        self.p_cdg = cp.Parameter((M, 3), name="coef_d_gt")
        self.p_c0 = cp.Parameter(name="const")
        link_norms = add_norms(cp.multiply(self.p_cd, xs) - self.p_cdg)
        # jammers: tangent distances (C10 and the rate's t_j), per (jammer, served point), jammer-major rows
        J = s.n_jammers
        self.rate_jammers = np.nonzero(s.jammer_powers > 0)[0]
        R = len(self.rate_jammers)
        lse = None
        if J:
            rep = sp.vstack([sp.identity(M, format="csr")] * J).tocsr()
            xj_map = served.then(rep)
            xj = xj_map.expr(x)
            self.p_ej = cp.Parameter((J * M, 3), name="jammer_dir")
            self.p_ecj = cp.Parameter(J * M, name="jammer_offset")
            t_lin = cp.sum(cp.multiply(self.p_ej, xj), axis=1) - self.p_ecj
            cons.append(t_lin >= lim.jammer_margin / L + inward)  # C10
            if R:
                rows = np.concatenate([np.arange(j * M, (j + 1) * M) for j in self.rate_jammers])
                xr = served.then(sp.vstack([sp.identity(M, format="csr")] * R).tocsr()).expr(x)
                self.p_cr = cp.Parameter((R * M, 1), nonneg=True, name="coef_rho")
                self.p_crc = cp.Parameter((R * M, 3), name="coef_rho_c")
                rho_norms = add_norms(cp.multiply(self.p_cr, xr) - self.p_crc)
                self.p_cf = cp.Parameter(M, nonneg=True, name="coef_f2")
                interference = s.jammer_powers[self.rate_jammers] * s.radio.beta0 / L**2
                self.i_ref = float(interference.sum())
                log_a = np.log(interference / self.i_ref)
                log_noise = math.log(s.radio.noise_w / self.i_ref)
                t = cp.Variable(R * M, name="tangent_distance")  # t <= t_lin keeps lse parameter-free (DPP)
                cons.append(t <= t_lin[rows])
                log_t = cp.reshape(cp.log(t), (M, R), order="F")
                lse_args = cp.hstack([np.tile(log_a, (M, 1)) - 2.0 * log_t, np.full((M, 1), log_noise)])
                lse = cp.log_sum_exp(lse_args, axis=1)
        if not R:
            self.i_ref = s.radio.noise_w
        # C2 speed
        speed_norms = add_norms(d_expr)

        # C6 turning, pairs (step n, step n-1) for n = 2..N, rows u*(N-1) + (n-2)
        dh = d_expr[:, :2]
        step_rows = np.arange(U * N).reshape(U, N)
        self.turn_a = step_rows[:, 1:].ravel()
        self.turn_b = step_rows[:, :-1].ravel()
        self.turn_mode = None
        cone_norms = None
        if lim.has_turn_limit and N >= 2:
            n_pairs = len(self.turn_a)
            a = steps.then(_selector(n_pairs, U * N, self.turn_a)).expr(x)[:, :2]
            b = steps.then(_selector(n_pairs, U * N, self.turn_b)).expr(x)[:, :2]
            self.p_s0 = cp.Parameter((n_pairs, 2), name="turn_sum_op")
            self.p_s0sq = cp.Parameter(n_pairs, name="turn_sum_op_sq")
            dot_lin = (2 * cp.sum(cp.multiply(self.p_s0, a + b), axis=1) - self.p_s0sq) / 4
            cos_alpha = math.cos(math.radians(lim.turn_max_deg))
            if cos_alpha >= 0:
                self.turn_mode = "young"
                # ||a-b||^2/4 + (cos theta/2) ||a||^2 + (cos/(2 theta)) ||b||^2 <= dot_lin + relax
                self.p_ra = cp.Parameter((n_pairs, 1), nonneg=True, name="young_a_sqrt")
                self.p_rb = cp.Parameter((n_pairs, 1), nonneg=True, name="young_b_sqrt")
                self.p_relax = cp.Parameter(n_pairs, nonneg=True, name="young_off")
                stacked = cp.hstack([(a - b) / 2, cp.multiply(self.p_ra, a), cp.multiply(self.p_rb, b)])
                cons.append(cp.sum(cp.square(stacked), axis=1) <= dot_lin + self.p_relax)
                # cone fallback: ||kc a|| <= axis.a and ||kc b|| <= axis.b
                self.p_kc = cp.Parameter((n_pairs, 1), nonneg=True, name="cone_cos")
                self.p_axis = cp.Parameter((n_pairs, 2), name="cone_axis")
                cone_a = add_norms(cp.multiply(self.p_kc, a))
                cone_b = add_norms(cp.multiply(self.p_kc, b))
                cone_norms = (cone_a, cone_b, cp.sum(cp.multiply(self.p_axis, a), axis=1), cp.sum(cp.multiply(self.p_axis, b), axis=1))
            else:
                self.turn_mode = "product"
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
        objective = self.p_c0 - cp.sum(norms[link_norms])
        if lse is not None:
            objective = objective - cp.sum(norms[rho_norms]) - cp.sum(cp.multiply(self.p_cf, lse))
        cons.append(norms[speed_norms] <= lim.v_max * s.slot_s / L - inward)
        if cone_norms is not None:
            cons += [norms[cone_norms[0]] <= cone_norms[2], norms[cone_norms[1]] <= cone_norms[3]]

        # C7 climbing
        if lim.has_climb_limit:
            self.p_climb = cp.Parameter((U * N, 2), name="climb_dir")
            allowed = cp.sum(cp.multiply(self.p_climb, dh), axis=1) - inward
            cons += [d_expr[:, 2] <= allowed, -d_expr[:, 2] <= allowed]
        # C9 minimum speed
        if lim.v_min > 0:
            self.p_vdir = cp.Parameter((U * N, 3), name="speed_dir")
            cons.append(cp.sum(cp.multiply(self.p_vdir, d_expr), axis=1) >= lim.v_min * s.slot_s / L + inward)
        # C8 separation on whole segments
        self.pairs = [(u, v) for u in range(U) for v in range(u + 1, U)]
        if self.pairs and lim.d_min > 0:
            P = len(self.pairs)
            iu = np.array([p[0] for p in self.pairs])
            iv = np.array([p[1] for p in self.pairs])
            n_idx = np.arange(N)
            seg0_u = (iu[:, None] * (N + 1) + n_idx[None]).ravel()
            seg0_v = (iv[:, None] * (N + 1) + n_idx[None]).ravel()
            start_rel = _selector(P * N, n_all, seg0_u) - _selector(P * N, n_all, seg0_v)
            end_rel = _selector(P * N, n_all, seg0_u + 1) - _selector(P * N, n_all, seg0_v + 1)
            r0 = waypoints.then(start_rel).expr(x)
            r1 = waypoints.then(end_rel).expr(x)
            self.p_sep = cp.Parameter((P * N, 3), name="separation_dir")
            dmin = lim.d_min / L + inward
            cons += [cp.sum(cp.multiply(self.p_sep, r0), axis=1) >= dmin, cp.sum(cp.multiply(self.p_sep, r1), axis=1) >= dmin]

        self.problem = cp.Problem(cp.Maximize(objective), cons)
        self._solver = FastClarabel()
        if not self.problem.is_dpp():
            raise AssertionError("the trajectory subproblem is not DPP; it would be recompiled at every step")
        self.parameter_entries = sum(p.size for p in self.problem.parameters())
        self.use_dpp = self.parameter_entries <= DPP_MAX_PARAMETER_ENTRIES
        self.stats.setup_seconds += time.perf_counter() - t0

    # ------------------------------------------------------------------ parameters

    def set_point(self, trajectories: np.ndarray, schedule: np.ndarray, power_w: np.ndarray) -> None:
        """Write the surrogates' coefficients around the op ``trajectories`` for schedule/power."""
        s, U, N, L = self.s, self.U, self.N, SCALE_M
        q = np.asarray(trajectories, dtype=float)
        self.q_op = q.copy()
        self.p_x0.value = q[:, 1:N].reshape(-1, 3) / L
        self.p_trust.value = self.trust_m / L
        q_served = q[:, 1:].reshape(-1, 3)  # row u*N + (n-1)
        M = U * N
        gt_idx = np.asarray(schedule, dtype=int).T.ravel()  # (U*N,)
        scheduled = gt_idx >= 0
        gt = np.where(scheduled[:, None], s.gt_positions[np.maximum(gt_idx, 0)], 0.0)
        power = np.where(scheduled, np.asarray(power_w)[np.maximum(gt_idx, 0), np.tile(np.arange(N), U)], 0.0)
        weight = (scheduled & (power > 0)).astype(float) * s.slot_s / _LN2  # bits, times dt

        jr = self.rate_jammers
        lin = sg.rate_linearization(
            q_served, gt, power, s.jammer_positions[jr], s.jammer_radii[jr], s.jammer_powers[jr], s.radio.beta0, s.radio.noise_w
        )
        cd = weight * (-lin.coef_d) * L
        self.p_cd.value = cd[:, None]
        self.p_cdg.value = cd[:, None] * gt / L
        const = lin.const - np.sum(lin.coef_rho * s.jammer_radii[jr][None], axis=-1) - math.log(self.i_ref)
        self.p_c0.value = float(np.sum(weight * const))
        if len(jr):
            cr = (weight[:, None] * (-lin.coef_rho) * L).T.ravel()  # jammer-major
            self.p_cr.value = cr[:, None]
            self.p_crc.value = cr[:, None] * np.repeat(s.jammer_positions[jr] / L, M, axis=0)
            self.p_cf.value = weight
        if s.n_jammers:
            e, _ = sg.unit_rows(q_served[None] - s.jammer_positions[:, None])  # (J, M, 3)
            self.p_ej.value = e.reshape(-1, 3)
            self.p_ecj.value = (np.sum(e * s.jammer_positions[:, None] / L, axis=-1) + s.jammer_radii[:, None] / L).ravel()

        steps = np.diff(q, axis=1).reshape(-1, 3)  # metres, row u*N + (n-1)
        h = steps[:, :2]
        if self.turn_mode is not None:
            a_op, b_op = h[self.turn_a], h[self.turn_b]
            if self.turn_mode == "young":
                tl = sg.turn_linearization(a_op, b_op, s.limits.turn_max_deg, _fallback_axes(h, U, N))
                young = tl.young
                s0 = tl.sum_op / L
                self.p_s0.value = s0
                self.p_s0sq.value = np.sum(s0**2, axis=-1)
                self.p_ra.value = np.sqrt(np.where(young, tl.cos_alpha * tl.theta / 2, 0.0))[:, None]
                self.p_rb.value = np.sqrt(np.where(young, tl.cos_alpha / (2 * np.where(young, tl.theta, 1.0)), 0.0))[:, None]
                self.p_relax.value = np.where(young, 0.0, 1.01 * (s.limits.v_max * s.slot_s / L) ** 2)
                half = math.cos(math.radians(s.limits.turn_max_deg) / 2)
                self.p_kc.value = np.where(young, 0.0, half)[:, None]
                self.p_axis.value = tl.axis
            else:
                tl = sg.turn_linearization(a_op, b_op, s.limits.turn_max_deg)
                nu = -tl.cos_alpha
                s0 = tl.sum_op / L
                sig = tl.proj_sum / L
                self.p_s0.value = s0
                self.p_s0sq.value = np.sum(s0**2, axis=-1)
                self.p_ea.value = tl.dir_a
                self.p_eb.value = tl.dir_b
                self.p_ea2.value = tl.dir_a * (nu * sig / 2)[:, None]
                self.p_eb2.value = tl.dir_b * (nu * sig / 2)[:, None]
                self.p_p0.value = nu * sig**2 / 4
        if s.limits.has_climb_limit:
            self.p_climb.value = sg.climb_direction(h, s.limits.climb_max_deg)
        if s.limits.v_min > 0:
            self.p_vdir.value = sg.unit_rows(steps)[0]
        if self.pairs and s.limits.d_min > 0:
            iu = np.array([p[0] for p in self.pairs])
            iv = np.array([p[1] for p in self.pairs])
            rel = q[iu] - q[iv]  # (P, N+1, 3)
            self.p_sep.value = sg.segment_separation_direction(rel[:, :-1].reshape(-1, 3), rel[:, 1:].reshape(-1, 3))

    # ------------------------------------------------------------------ one solve

    def solve(self) -> StepResult:
        """Solve the subproblem at the current parameters; the candidate trajectories or a failure status."""
        t0 = time.perf_counter()
        inside_before = self._solver.seconds
        try:
            with warnings.catch_warnings():  # counted as status optimal_inaccurate; the candidate is checked below
                warnings.filterwarnings("ignore", message="Solution may be inaccurate", category=UserWarning)
                self.problem.solve(solver=self._solver, ignore_dpp=not self.use_dpp)
            status = self.problem.status
        except cp.error.SolverError as exc:  # Clarabel gave up
            status = f"solver_error: {str(exc)[:60]}"
        elapsed = time.perf_counter() - t0
        self.stats.call_seconds += elapsed
        self.stats.call_times.append(elapsed)
        self.stats.solver_times.append(self._solver.seconds - inside_before)
        self.stats.solves += 1
        self.stats.solver_seconds = self._solver.seconds
        self.stats.statuses[status] += 1
        if status not in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE) or self.x.value is None:
            return StepResult(status, None, None)
        s, N = self.s, self.N
        q = self.q_op.copy()
        q[:, 1:N] = self.x.value.reshape(self.U, N - 1, 3) * SCALE_M
        q[:, :, 2] = np.clip(q[:, :, 2], s.limits.h_min, s.limits.h_max)
        return StepResult(status, q, float(self.problem.value))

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
        taken = 0
        for _ in range(max_steps):
            self.set_point(q, schedule, power_w)
            result = self.solve()
            taken += 1
            if result.trajectories is not None and result.predicted is not None:
                predicted_gain = result.predicted - value
                if predicted_gain <= rel_tol * 1e-2 * max(abs(value), 1e-12):
                    break  # the op is (numerically) stationary for the surrogate
                cand_value = objective(result.trajectories)
                if cand_value > value and not constraint_violations(self.s, result.trajectories):
                    gain = cand_value - value
                    q, value = result.trajectories, cand_value
                    self.trust_m = min(self.trust_m * 2.0, TRUST_MAX_M)
                    if gain < rel_tol * max(abs(value), 1e-12):
                        break
                    continue
            self.trust_m *= 0.25
            if self.trust_m < TRUST_MIN_M:
                self.trust_m = TRUST_MIN_M
                break
        return q, value, taken


def _fallback_axes(h: np.ndarray, U: int, N: int) -> np.ndarray:
    """Per turning pair, the direction of the latest usable step at or before it (else the next one, else east)."""
    unit, norm = sg.unit_rows(h, sg.TINY_STEP_M)
    unit = unit.reshape(U, N, 2)
    usable = (norm > sg.TINY_STEP_M).reshape(U, N)
    idx = np.where(usable, np.arange(N)[None], -1)
    last = np.maximum.accumulate(idx, axis=1)  # latest usable step index <= n
    nxt = np.where(usable, np.arange(N)[None], N)
    nxt = np.minimum.accumulate(nxt[:, ::-1], axis=1)[:, ::-1]  # earliest usable index >= n
    choice = np.where(last >= 0, last, np.where(nxt < N, nxt, -1))
    out = np.where((choice >= 0)[..., None], np.take_along_axis(unit, np.maximum(choice, 0)[..., None], axis=1), [1.0, 0.0])
    return out[:, 1:].reshape(-1, 2)  # pair (n, n-1) for n = 2..N uses step n's history
