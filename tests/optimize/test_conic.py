"""The direct Clarabel subproblem (mavplan.optimize.conic) is the CVXPY reference's problem, and the planning path needs no CVXPY.

For the same op point, schedule and powers, the direct backend and the reference backend
(``TrajectoryProblem(s, backend="cvxpy")``) must reach the same optimal surrogate value within the
duality gap Clarabel is given (``SOLVER_SETTINGS`` over Clarabel's defaults): both the exact
log-sum-exp surrogate (the small path; the reference's compile-once DPP problem) and the
exponential-cone-free one (the large path; the reference rebuilt per step).  The direct candidate
must also pass the true constraints and the true-objective acceptance of ``improve``.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import clarabel
import numpy as np
import pytest

from mavplan.optimize import conic, trajectory
from mavplan.optimize import surrogates as sg
from mavplan.optimize.feasibility import DIST_TOL_M, constraint_violations, true_throughput
from mavplan.optimize.init import initial_point
from mavplan.optimize.trajectory import SOLVER_SETTINGS, TrajectoryProblem
from mavplan.scenario import load_scenario

MISSIONS = Path(__file__).resolve().parents[2] / "missions"


def gap_tolerance(status: str, value: float) -> float:
    """How far one reported optimum may lie from the true one: Clarabel's stopping gap for ``status``.

    Clarabel stops when ``|primal - dual| <= tol_gap_abs + tol_gap_rel * |objective|`` (the
    reduced tolerances for an inaccurate solve); the optimum lies between the two.  ``objective``
    is Clarabel's own, without the constant the program carries aside (``ConicResult.objective``).
    """
    settings = clarabel.DefaultSettings()
    for key, v in SOLVER_SETTINGS.items():
        setattr(settings, key, v)
    if status == "optimal":
        return settings.tol_gap_abs + settings.tol_gap_rel * abs(value)
    return settings.reduced_tol_gap_abs + settings.reduced_tol_gap_rel * abs(value)


def _hovering(s, q):
    """``q`` with UAV 0 holding still over its first two slots, then straight to its end (zero-length steps:
    C6's cone fallback; a feasible op of the paper's scenario)."""
    q = q.copy()
    n = s.n_slots
    q[0, 1:3] = q[0, 0]
    q[0, 2:] = q[0, 0] + np.linspace(0.0, 1.0, n - 1)[:, None] * (q[0, n] - q[0, 0])
    assert constraint_violations(s, q) == []
    return q


CASES = {
    "paper (rotary wing, v_min 0)": ("paper.yaml", {}, False),
    # C7 at a zero-length op step reads |dz| <= 0 (not pulled inward, which would be infeasible)
    "paper, hovering op (cone fallback)": ("paper.yaml", {}, True),
    "paper, turns up to 120 deg (product form)": ("paper.yaml", {"turn_max_deg": 120.0}, False),
    "plane_sitl": ("plane_sitl.yaml", {}, False),
    "crossing": ("crossing.yaml", {}, False),
    # C3 with h_min = h_max: the altitude is fixed (C3 not pulled inward past the band's middle)
    "crossing at one fixed altitude": ("crossing.yaml", {"h_min": 120.0, "h_max": 120.0}, False),
}


@pytest.fixture(scope="module", params=list(CASES), ids=list(CASES))
def case(request, variant):
    name, limits, hover = CASES[request.param]
    s = load_scenario(MISSIONS / name)
    if limits:
        s = variant(s, limits=limits)
    start = initial_point(s)
    q = _hovering(s, start.trajectories) if hover else start.trajectories
    return s, q, start.schedule, start.power_w


def _solve(problem, q, schedule, power, trust):
    problem.trust_m = trust
    problem.set_point(q, schedule, power)
    return problem.solve()


@pytest.mark.parametrize("trust", [30.0, 100.0, 400.0])
@pytest.mark.parametrize("exact", [True, False], ids=["exact rate", "cone-free rate"])
def test_the_direct_subproblem_has_the_cvxpy_reference_optimum_and_an_acceptable_candidate(case, exact, trust, monkeypatch):
    s, q, schedule, power = case
    if not exact:
        monkeypatch.setattr(trajectory, "DPP_MAX_PARAMETER_ENTRIES", 0)  # the reference's large path
    reference = TrajectoryProblem(s, backend="cvxpy")
    assert reference.use_dpp == exact
    direct = TrajectoryProblem(s)
    direct.exact_rate = exact
    ref = _solve(reference, q, schedule, power, trust)
    got = _solve(direct, q, schedule, power, trust)
    assert ref.status == "optimal" and got.status in ("optimal", "optimal_inaccurate")
    # the reference's Clarabel objective splits off its constant as CVXPY does; bound it by the larger magnitude
    size = max(abs(direct.last_conic.objective), abs(got.predicted))
    tol = gap_tolerance(ref.status, size) + gap_tolerance(got.status, size)
    assert got.predicted == pytest.approx(ref.predicted, abs=tol)
    # the direct candidate: feasible for the true constraints, the surrogate a minorant, tight at the op
    assert constraint_violations(s, got.trajectories) == []
    before = true_throughput(s, q, schedule, power)
    after = true_throughput(s, got.trajectories, schedule, power)
    assert after >= got.predicted - tol
    assert got.predicted >= before - tol


def test_every_surrogate_constraint_holds_at_the_direct_candidate():
    """Each surrogate family, evaluated in numpy (mavplan.optimize.surrogates), holds at the direct solution.

    Tolerances: the acceptance tolerance of lengths (``DIST_TOL_M``, 1e-5 m; the rows keep
    ``_INWARD_M`` = 5e-5 m inside their bounds, the trust box none); C6's margin (m^2) has no
    inward offset: Clarabel's feasibility tolerance (1e-8) in solver units (``SCALE_M`` = 100 m) squared.
    """
    s = load_scenario(MISSIONS / "plane_sitl.yaml")
    start = initial_point(s)
    problem = TrajectoryProblem(s)
    step = _solve(problem, start.trajectories, start.schedule, start.power_w, 100.0)
    assert step.status == "optimal"
    q, op, lim, tol = step.trajectories, start.trajectories, s.limits, DIST_TOL_M
    assert np.abs(q[:, 1:-1] - op[:, 1:-1]).max() <= problem.trust_m + tol  # trust box
    d, d_op = np.diff(q, axis=1).reshape(-1, 3), np.diff(op, axis=1).reshape(-1, 3)
    assert np.linalg.norm(d, axis=-1).max() <= lim.v_max * s.slot_s + tol  # C2
    assert q[..., 2].min() >= lim.h_min - tol and q[..., 2].max() <= lim.h_max + tol  # C3
    assert sg.climb_surrogate_margin(d, sg.climb_direction(d_op[:, :2], lim.climb_max_deg)).min() >= -tol  # C7
    assert sg.tangent_norm(d, d_op).min() >= lim.v_min * s.slot_s - tol  # C9
    h, h_op = d[:, :2], d_op[:, :2]
    tl = sg.turn_linearization(h_op[problem.turn_a], h_op[problem.turn_b], lim.turn_max_deg)
    assert sg.turn_surrogate_margin(h[problem.turn_a], h[problem.turn_b], tl).min() >= -1e-8 * trajectory.SCALE_M**2  # C6
    iu, iv = np.triu_indices(s.n_uavs, 1)
    rel, rel_op = q[iu] - q[iv], op[iu] - op[iv]
    e = sg.segment_separation_direction(rel_op[:, :-1].reshape(-1, 3), rel_op[:, 1:].reshape(-1, 3))
    assert sg.segment_separation_surrogate(rel[:, :-1].reshape(-1, 3), rel[:, 1:].reshape(-1, 3), e).min() >= lim.d_min - tol  # C8
    served, served_op = q[:, 1:].reshape(-1, 3), op[:, 1:].reshape(-1, 3)
    for c, radius in zip(s.jammer_positions, s.jammer_radii):  # C10
        assert (sg.tangent_norm(served - c, served_op - c) - radius).min() >= lim.jammer_margin - tol


def test_clarabel_statuses_are_named_and_a_failed_solve_keeps_the_iterate(paper, monkeypatch):
    assert conic.STATUS_NAMES[str(clarabel.SolverStatus.Solved)] == "optimal"
    assert conic.STATUS_NAMES[str(clarabel.SolverStatus.AlmostSolved)] == "optimal_inaccurate"
    start = initial_point(paper)
    problem = TrajectoryProblem(paper)
    monkeypatch.setattr(trajectory, "SOLVER_SETTINGS", {**SOLVER_SETTINGS, "max_iter": 2})  # Clarabel stops early

    def objective(q):
        return true_throughput(paper, q, start.schedule, start.power_w)

    q, value, taken = problem.improve(start.trajectories, start.schedule, start.power_w, objective, 2, 1e-3)
    np.testing.assert_array_equal(q, start.trajectories)
    assert value == objective(start.trajectories) and taken == 2
    assert dict(problem.stats.statuses) == {"max_iterations": 2} and problem.stats.failed_solves == 2
    assert problem.trust_m == pytest.approx(trajectory.TRUST_INITIAL_M * 0.25**2)


def test_an_inaccurate_solve_is_still_a_candidate_and_counted(paper, monkeypatch):
    start = initial_point(paper)
    problem = TrajectoryProblem(paper)
    real = conic.solve

    def almost(*args, **kwargs):
        result = real(*args, **kwargs)
        result.status = "optimal_inaccurate"
        return result

    monkeypatch.setattr(conic, "solve", almost)
    step = _solve(problem, start.trajectories, start.schedule, start.power_w, 100.0)
    assert step.status == "optimal_inaccurate" and step.trajectories is not None  # checked by improve on the true objective
    assert problem.stats.statuses == {"optimal_inaccurate": 1} and problem.stats.failed_solves == 0


def test_a_clarabel_error_is_a_failed_solve_with_its_message(paper, monkeypatch):
    start = initial_point(paper)
    problem = TrajectoryProblem(paper)

    def broken(*args, **kwargs):
        raise ValueError("bad cone")

    monkeypatch.setattr(conic, "solve", broken)
    step = _solve(problem, start.trajectories, start.schedule, start.power_w, 100.0)
    assert step.trajectories is None and step.status == "solver_error: bad cone"
    assert problem.stats.failed_solves == 1


def test_an_unknown_backend_is_refused(paper):
    with pytest.raises(ValueError, match="backend 'mosek'"):
        TrajectoryProblem(paper, backend="mosek")


def test_planning_does_not_import_cvxpy(tmp_path):
    """``import mavplan.optimize.trajectory`` and a whole ``mavplan plan`` run leave cvxpy unimported."""
    script = (
        "import sys\n"
        "import mavplan.optimize.trajectory, mavplan.optimize.bcd\n"
        "assert 'cvxpy' not in sys.modules, 'imported with the trajectory step'\n"
        "from mavplan.cli import main\n"
        f"sys.argv = ['mavplan', 'plan', {str(MISSIONS / 'paper.yaml')!r}, '--no-figures', '-o', {str(tmp_path / 'out')!r}]\n"
        "try:\n"
        "    main()\n"
        "except SystemExit as exc:\n"
        "    assert not exc.code, exc.code\n"
        "assert 'cvxpy' not in sys.modules, 'imported by mavplan plan'\n"
    )
    done = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert (tmp_path / "out" / "solution.json").exists()


@pytest.mark.parametrize("exact", [True, False], ids=["exact rate", "cone-free rate"])
def test_only_the_exact_rate_surrogate_uses_exponential_cones(paper, exact):
    start = initial_point(paper)
    problem = TrajectoryProblem(paper)
    problem.exact_rate = exact
    problem.set_point(start.trajectories, start.schedule, start.power_w)
    program = problem._program
    assert program is not None
    n_exp = sum(isinstance(c, clarabel.ExponentialConeT) for c in program.cones)
    links, jammers = paper.n_uavs * paper.n_slots, int(np.sum(paper.jammer_powers > 0))
    assert n_exp == (links * (2 * jammers + 1) if exact else 0)  # every slot is scheduled at the start
    rows = sum(3 if isinstance(c, clarabel.ExponentialConeT) else c.dim for c in program.cones)
    assert program.A.shape == (rows, len(program.q)) and len(program.b) == rows
