"""The trajectory subproblem: assembled from the tested surrogates, conservative, tight at the op.

The default (direct Clarabel) backend and the CVXPY reference backend (DPP, built once on small
problems); tests/optimize/test_conic.py proves the two are the same problem.
"""

from __future__ import annotations

import math
import warnings

import cvxpy as cp
import numpy as np
import pytest

from mavplan.optimize import surrogates as sg
from mavplan.optimize.clarabel_fast import FastClarabel
from mavplan.optimize.feasibility import constraint_violations, true_throughput
from mavplan.optimize.init import initial_point
from mavplan.optimize.trajectory import TrajectoryProblem


@pytest.fixture(scope="module")
def paper_problem(paper):
    start = initial_point(paper)
    return TrajectoryProblem(paper, backend="cvxpy"), start


@pytest.fixture(scope="module")
def paper_direct(paper):
    start = initial_point(paper)
    return TrajectoryProblem(paper), start


def _numpy_surrogate_objective(s, q, q_op, schedule, power):
    """Sum over scheduled links of dt * rate surrogate (bits), straight from mavplan.optimize.surrogates."""
    n_idx, u_idx = np.nonzero(schedule >= 0)
    k_idx = schedule[n_idx, u_idx]
    p = power[k_idx, n_idx]
    keep = p > 0
    n_idx, u_idx, k_idx, p = n_idx[keep], u_idx[keep], k_idx[keep], p[keep]
    args = (s.jammer_positions, s.jammer_radii, s.jammer_powers, s.radio.beta0, s.radio.noise_w)
    gt = s.gt_positions[k_idx]
    lin = sg.rate_linearization(q_op[u_idx, n_idx + 1], gt, p, *args)
    return s.slot_s / math.log(2) * float(np.sum(sg.rate_surrogate(q[u_idx, n_idx + 1], lin, gt, *args)))


def test_subproblem_is_dpp_and_is_compiled_once_for_all_sca_steps(paper_problem):
    problem, start = paper_problem
    assert problem.problem.is_dpp()
    problem.set_point(start.trajectories, start.schedule, start.power_w)
    first = problem.solve()
    compiled = problem.problem._cache.param_prog
    problem.set_point(first.trajectories, start.schedule, start.power_w)
    problem.solve()
    assert problem.problem._cache.param_prog is compiled  # parameters changed, no recompilation


@pytest.mark.parametrize("backend", ["clarabel", "cvxpy"])
def test_one_step_is_feasible_and_raises_the_true_objective_at_least_as_predicted(paper, paper_problem, paper_direct, backend):
    problem, start = paper_direct if backend == "clarabel" else paper_problem
    problem.trust_m = 50.0
    problem.set_point(start.trajectories, start.schedule, start.power_w)
    result = problem.solve()
    assert result.status == "optimal"
    before = true_throughput(paper, start.trajectories, start.schedule, start.power_w)
    after = true_throughput(paper, result.trajectories, start.schedule, start.power_w)
    assert constraint_violations(paper, result.trajectories) == []
    assert after >= result.predicted - 1e-6  # the surrogate is a minorant ...
    assert result.predicted >= before - 1e-4  # ... tight at the op (which stays feasible)
    assert after > before + 1.0  # and the step is a real improvement (9.17 -> 10.42 bit/Hz in a 50 m box)


@pytest.mark.parametrize("backend", ["clarabel", "cvxpy"])
def test_solver_objective_is_the_numpy_surrogate_at_the_solution(paper, paper_problem, paper_direct, backend):
    problem, start = paper_direct if backend == "clarabel" else paper_problem
    problem.trust_m = 30.0
    problem.set_point(start.trajectories, start.schedule, start.power_w)
    result = problem.solve()
    expected = _numpy_surrogate_objective(paper, result.trajectories, start.trajectories, start.schedule, start.power_w)
    assert result.predicted == pytest.approx(expected, rel=1e-5)


def test_fast_clarabel_formats_exactly_the_problem_cvxpy_would(paper, paper_problem):
    problem, start = paper_problem
    problem.set_point(start.trajectories, start.schedule, start.power_w)
    fast, _, _ = problem.problem.get_problem_data(FastClarabel())
    fresh = TrajectoryProblem(paper, backend="cvxpy")
    fresh.trust_m = problem.trust_m
    fresh.set_point(start.trajectories, start.schedule, start.power_w)
    reference, _, _ = fresh.problem.get_problem_data(cp.CLARABEL)
    assert abs(fast["A"] - reference["A"]).max() == 0
    np.testing.assert_array_equal(fast["b"], reference["b"])
    np.testing.assert_array_equal(fast["c"], reference["c"])
    assert fast["dims"].soc == reference["dims"].soc and fast["dims"].exp == reference["dims"].exp


def _solver_objective_tolerance(status: str, value: float) -> float:
    """How far two solutions of the same convex problem may differ in objective, from Clarabel's own settings.

    Clarabel stops when ``|primal - dual| <= tol_gap_abs + tol_gap_rel * |objective|``
    (the reduced tolerances for ``optimal_inaccurate``), so each reported value lies
    within that gap of the common optimum: two of them within twice the gap.  The
    settings are those the trajectory step passes (``SOLVER_SETTINGS``) over Clarabel's defaults.
    """
    import clarabel

    from mavplan.optimize.trajectory import SOLVER_SETTINGS

    settings = clarabel.DefaultSettings()
    for key, value in SOLVER_SETTINGS.items():
        setattr(settings, key, value)
    if status == "optimal":
        gap_abs, gap_rel = settings.tol_gap_abs, settings.tol_gap_rel
    else:
        gap_abs, gap_rel = settings.reduced_tol_gap_abs, settings.reduced_tol_gap_rel
    return 2.0 * (gap_abs + gap_rel * abs(value))


def test_large_problems_are_rebuilt_without_exponential_cones_and_take_a_conservative_tight_step(paper, monkeypatch):
    """Above the DPP size limit the subproblem is rebuilt per step (trust-region pruning, no exponential cones).

    Its rate surrogate replaces ``-log(sigma2 + I)`` by its tangent in ``I``, so it lies below the exact
    surrogate of the DPP path, below the true objective (minorant: the step is feasible and the true gain at
    least the predicted one), and equals the true objective at the op (a vanishing trust region predicts
    the current value).  Tolerances: Clarabel's own gap (``_solver_objective_tolerance``).
    """
    from mavplan.optimize import trajectory

    monkeypatch.setattr(trajectory, "DPP_MAX_PARAMETER_ENTRIES", 0)
    start = initial_point(paper)
    before = true_throughput(paper, start.trajectories, start.schedule, start.power_w)
    problem = TrajectoryProblem(paper, backend="cvxpy")
    assert not problem.use_dpp
    problem.set_point(start.trajectories, start.schedule, start.power_w)
    data, _, _ = problem.problem.get_problem_data(cp.CLARABEL, ignore_dpp=True)
    assert data["dims"].exp == 0
    step = problem.solve()
    tol = _solver_objective_tolerance(step.status, step.predicted)
    assert step.status in ("optimal", "optimal_inaccurate")
    assert constraint_violations(paper, step.trajectories) == []
    after = true_throughput(paper, step.trajectories, start.schedule, start.power_w)
    exact = _numpy_surrogate_objective(paper, step.trajectories, start.trajectories, start.schedule, start.power_w)
    assert step.predicted <= exact + tol and exact <= after + tol  # large surrogate <= exact surrogate <= true
    assert after > before + 1.0  # a real step (9.17 -> ~10.4 bit/Hz in the initial 100 m box)

    problem.trust_m = trajectory.TRUST_MIN_M
    problem.set_point(start.trajectories, start.schedule, start.power_w)
    tiny = problem.solve()
    tiny_after = true_throughput(paper, tiny.trajectories, start.schedule, start.power_w)
    tol = _solver_objective_tolerance(tiny.status, tiny.predicted)
    assert before - tol <= tiny.predicted <= tiny_after + tol  # tight at the op


def test_a_failed_solve_keeps_the_current_iterate_and_shrinks_the_trust_region(paper, paper_problem, monkeypatch):
    problem, start = paper_problem
    saved_trust = problem.trust_m
    problem.trust_m = 100.0

    def failing_solve(*args, **kwargs):
        raise cp.error.SolverError("Solver 'CLARABEL' failed. Try another solver.")

    monkeypatch.setattr(problem.problem, "solve", failing_solve)
    failures_before = problem.stats.failed_solves
    try:
        objective = lambda q: true_throughput(paper, q, start.schedule, start.power_w)  # noqa: E731
        q, value, taken = problem.improve(start.trajectories, start.schedule, start.power_w, objective, 2, 1e-3)
        shrunk = problem.trust_m
    finally:
        problem.trust_m = saved_trust
    np.testing.assert_array_equal(q, start.trajectories)  # the feasible input comes back untouched
    assert value == objective(start.trajectories) and taken == 2
    assert shrunk == pytest.approx(100.0 * 0.25**2)
    assert problem.stats.failed_solves - failures_before == 2
    assert any(status.startswith("solver_error") for status in problem.stats.statuses)


def test_an_inaccurate_solve_is_counted_in_the_statuses_and_its_warning_not_printed(paper, paper_problem, monkeypatch):
    problem, start = paper_problem
    real_solve = problem.problem.solve

    def inaccurate_solve(*args, **kwargs):  # what CVXPY does when Clarabel stops at reduced accuracy
        value = real_solve(*args, **kwargs)
        problem.problem._status = "optimal_inaccurate"
        warnings.warn("Solution may be inaccurate. Try another solver, adjusting the solver settings, "
                      "or solve with verbose=True for more information.", UserWarning, stacklevel=2)
        return value

    monkeypatch.setattr(problem.problem, "solve", inaccurate_solve)
    before = problem.stats.statuses["optimal_inaccurate"]
    problem.set_point(start.trajectories, start.schedule, start.power_w)
    with warnings.catch_warnings(record=True) as shown:
        warnings.simplefilter("always")
        result = problem.solve()
    assert [str(w.message) for w in shown] == []
    assert result.status == "optimal_inaccurate" and result.trajectories is not None  # still a candidate, checked by improve
    assert problem.stats.statuses["optimal_inaccurate"] == before + 1


@pytest.mark.parametrize(
    "changes",
    [{"jammers": []}, {"limits": {"turn_max_deg": 120.0}}, {"limits": {"v_min": 20.0}}],
    ids=["no jammers", "turns over 90 deg", "fixed wing"],
)
@pytest.mark.parametrize("exact", [True, False], ids=["exact rate", "cone-free rate"])
def test_the_direct_path_plans_feasibly_without_jammers_with_wide_turns_and_for_fixed_wings(paper, variant, monkeypatch, changes, exact):
    from mavplan.check import check_solution
    from mavplan.optimize import bcd, trajectory
    from mavplan.optimize.bcd import run_scheme

    monkeypatch.setattr(trajectory, "EXACT_RATE_MAX_LINKS", paper.n_uavs * paper.n_slots if exact else 0)
    monkeypatch.setattr(bcd, "VISIT_STARTS", 0)  # the straight start only: its one iteration must gain
    s = variant(paper, **changes)
    solution = run_scheme(s, "joint", max_iterations=1)
    assert set(solution.solver["statuses"]) <= {"optimal", "optimal_inaccurate"}
    assert solution.throughput_bits_per_hz > solution.history[0].throughput_bits_per_hz
    assert check_solution(solution, s).feasible
