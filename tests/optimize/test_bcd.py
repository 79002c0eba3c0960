"""Algorithm 1 and the paper's benchmark schemes on missions/paper.yaml (MODEL.md reference numbers).

Each scheme is solved once per test session (about a second each) and shared.
Thresholds are the numbers this implementation reaches, with a margin, and
never below MODEL.md's references where we meet them.
"""

from __future__ import annotations

import numpy as np
import pytest

from mavplan import model
from mavplan.errors import InputError
from mavplan.model import NO_GT
from mavplan.optimize import optimize
from mavplan.optimize.bcd import VISIT_STARTS
from mavplan.optimize.feasibility import constraint_violations, true_throughput
from mavplan.optimize.init import initial_point, visit_starts


@pytest.fixture(scope="module")
def plans(paper, variant, paper_joint):
    q90 = variant(paper, jammers=[dict(j, radius=r) for j, r in zip(paper.document["jammers"], (30.0, 90.0))])
    cases = {
        "no-opt": (paper, "no-opt"),
        "only-traj": (paper, "only-traj"),
        "no-angle": (paper.without_angle_limits(), "joint"),
        "no-error": (paper.with_radius_scale(0.0), "joint"),
        "q30-90": (q90, "joint"),
    }
    solved = {name: (scenario, optimize(scenario, scheme)) for name, (scenario, scheme) in cases.items()}
    return {"joint": paper_joint, **solved}


def value(plans, name):
    return plans[name][1].throughput_bits_per_hz


def test_every_plan_meets_every_true_constraint(plans):
    for name, (scenario, solution) in plans.items():
        assert constraint_violations(scenario, solution.trajectories) == [], name
        for row in solution.schedule:  # C4
            used = [k for k in row if k != NO_GT]
            assert len(used) == len(set(used)), name
        assert np.all(solution.power_w >= 0) and np.all(solution.power_w <= scenario.radio.p_peak_w * (1 + 1e-12))
        assert np.all(solution.power_w.mean(axis=1) <= scenario.radio.p_mean_w * (1 + 1e-9)), name  # C5


def test_reported_throughput_is_the_true_objective_of_the_plan(plans):
    for name, (scenario, solution) in plans.items():
        recomputed = true_throughput(scenario, solution.trajectories, solution.schedule, solution.power_w)
        assert solution.throughput_bits_per_hz == pytest.approx(recomputed, rel=1e-12), name
        assert solution.history[-1].throughput_bits_per_hz == pytest.approx(recomputed, rel=1e-12), name


def test_schemes_reach_the_reference_numbers(plans):
    # MODEL.md references (plain paper method): 9.17, 31.3, 49.8, 54.1, 61.8, 46.4
    assert value(plans, "no-opt") == pytest.approx(9.17, abs=0.01)
    assert value(plans, "only-traj") >= 31.0  # reaches 31.16: a local optimum 0.5 % below the reference 31.3
    # with the visit starts (the straight start alone: 53.9, 54.2, 65.4, 49.9)
    assert value(plans, "joint") >= 57.5  # reaches 58.14
    assert value(plans, "no-angle") >= 58.5  # 59.06
    assert value(plans, "no-error") >= 69.5  # 70.12
    assert value(plans, "q30-90") >= 53.3  # 53.84


def test_joint_beats_only_trajectory_beats_no_optimization(plans):
    assert value(plans, "joint") > value(plans, "only-traj") + 15 > value(plans, "no-opt") + 30


def test_larger_uncertainty_lowers_the_worst_case_throughput(plans):
    assert value(plans, "no-error") > value(plans, "joint") > value(plans, "q30-90")


def test_history_starts_at_the_initial_point_rises_monotonically_and_converges(plans):
    for name, (scenario, solution) in plans.items():
        values = [h.throughput_bits_per_hz for h in solution.history]
        # the kept run starts at the straight-line initial point or (joint) at one of the visit starts
        starts = [initial_point(scenario)] + ([st for _, st in visit_starts(scenario, VISIT_STARTS)] if name not in ("no-opt", "only-traj") else [])
        values0 = [true_throughput(scenario, st.trajectories, st.schedule, st.power_w) for st in starts]
        assert any(values[0] == pytest.approx(v0, rel=1e-12) for v0 in values0), name
        assert all(b >= a for a, b in zip(values, values[1:])), name
        assert solution.converged, name
        if name != "no-opt":
            assert 2 <= len(values) - 1 <= scenario.solver.max_iterations, name
            assert solution.history[-1].relative_change < scenario.solver.tolerance, name
            assert all(h.sca_steps >= 1 for h in solution.history[1:]), name


def test_uavs_descend_to_h_min_over_their_ground_terminals(plans):
    scenario, solution = plans["joint"]
    q = solution.trajectories
    for u in range(scenario.n_uavs):
        served = solution.schedule[:, u]
        near = [
            n for n in range(scenario.n_slots)
            if served[n] != NO_GT
            and np.linalg.norm(q[u, n + 1, :2] - scenario.gt_positions[served[n], :2]) < 50.0
        ]
        assert len(near) >= 5
        assert np.median(q[u, [n + 1 for n in near], 2]) < scenario.limits.h_min + 5.0  # some arrive descending


def test_angle_limits_smooth_the_paths(plans):
    # steps shorter than the checker's 1e-3 m length tolerance (solver noise in a hover) have no direction
    joint = model.turn_angles_deg(plans["joint"][1].trajectories, min_step_m=1e-3).max()
    assert joint <= 45.0 + 1e-4
    # without the limits the path turns sharply, here across its stops: the heading change between
    # consecutive steps of at least 1 m (hovers skipped)
    free = 0.0
    for path in plans["no-angle"][1].trajectories:
        h = np.diff(path, axis=0)[:, :2]
        h = h[np.linalg.norm(h, axis=-1) >= 1.0]
        free = max(free, float(model.turn_angles_deg(np.cumsum(h, axis=0)[None]).max()))
    assert free > 45.0


def test_solution_reports_solver_figures_notes_and_the_scenario(plans, paper):
    scenario, solution = plans["joint"]
    solver = solution.solver
    assert solver["name"] == "CLARABEL"
    assert solver["solves"] >= sum(h.sca_steps for h in solution.history)  # the kept run's, plus the other starts'
    assert any(note.startswith("starts tried") for note in solution.notes)
    from mavplan.optimize.bcd import _cores

    assert 0 < solver["seconds"] < solver["wall_seconds"] * _cores()  # summed over the starts, which run in parallel
    assert solver["statuses"].get("optimal", 0) >= 1
    assert any(note.startswith("initial paths") for note in solution.notes)
    assert solution.scenario_document == paper.document
    assert solution.trajectories.shape == (2, 41, 3) and solution.power_w.shape == (4, 40)


def test_no_opt_is_the_initial_point_without_solving(plans):
    _, solution = plans["no-opt"]
    assert solution.solver["solves"] == 0 and len(solution.history) == 1
    np.testing.assert_array_equal(solution.power_w, 0.2)


def test_fixed_wing_plan_with_v_min_stays_feasible_and_improves(fixed_wing, variant):
    quick = variant(fixed_wing, solver={"max_iterations": 3})
    solution = optimize(quick, "joint")
    assert constraint_violations(quick, solution.trajectories) == []
    assert model.speeds(solution.trajectories, quick.slot_s).min() >= 25.0 - 1e-4
    assert solution.throughput_bits_per_hz > 2 * solution.history[0].throughput_bits_per_hz


def test_an_unknown_scheme_is_an_input_error(paper):
    with pytest.raises(InputError, match="scheme"):
        optimize(paper, "everything")


def _clarabel_failing_after(monkeypatch, good_solves: int) -> None:
    """Make the Clarabel call of the trajectory step raise on every call after the first ``good_solves``."""
    from mavplan.optimize import conic

    real = conic.solve
    calls = {"n": 0}

    def solve(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] > good_solves:
            raise ValueError("Clarabel failed")
        return real(*args, **kwargs)

    monkeypatch.setattr(conic, "solve", solve)


def test_when_every_solve_fails_the_plan_keeps_the_feasible_start_and_does_not_claim_convergence(paper, monkeypatch):
    _clarabel_failing_after(monkeypatch, 0)
    solution = optimize(paper, "only-traj")
    start = initial_point(paper)
    np.testing.assert_array_equal(solution.trajectories, start.trajectories)
    assert constraint_violations(paper, solution.trajectories) == []
    assert solution.throughput_bits_per_hz == pytest.approx(solution.history[0].throughput_bits_per_hz)
    assert not solution.converged
    assert any("every SCA solve of it failed" in note for note in solution.notes)
    failed = sum(n for status, n in solution.solver["statuses"].items() if status.startswith("solver_error"))
    assert failed == solution.solver["solves"] >= 1


def test_a_solver_failure_midway_keeps_the_last_accepted_iterate(paper, monkeypatch):
    _clarabel_failing_after(monkeypatch, 4)
    solution = optimize(paper, "joint")
    values = [h.throughput_bits_per_hz for h in solution.history]
    assert all(b >= a for a, b in zip(values, values[1:]))
    assert constraint_violations(paper, solution.trajectories) == []
    assert solution.throughput_bits_per_hz == pytest.approx(values[-1])
    straight = initial_point(paper)
    start_value = true_throughput(paper, straight.trajectories, straight.schedule, straight.power_w)
    assert solution.throughput_bits_per_hz > start_value + 10  # the 4 good solves' progress (or a better start) is kept
    assert not solution.converged
    assert any("SCA solves failed" in note and "solver_error" in note for note in solution.notes)


def test_fixed_wings_keep_the_best_plan_of_the_straight_loiter_and_pursuit_starts(fixed_wing):
    """v_min > 0: BCD also runs from the loiter and pursuit starts; the plan kept is the best on the true objective."""
    import re

    from mavplan.check import check_solution
    from mavplan.optimize.bcd import run_scheme

    solution = run_scheme(fixed_wing, "joint")
    note = next(n for n in solution.notes if n.startswith("starts tried"))
    tried = re.findall(r"(straight|loiter\d*|pursuit) ([0-9.eE+-]+)( \(dropped after \d+\))?", note)
    assert len(tried) >= 3 and note.startswith("starts tried (bit/Hz): straight")
    finished = [float(value) for _, value, dropped in tried if not dropped]
    # the note prints 4 significant digits; a dropped start is never the one kept
    assert solution.throughput_bits_per_hz == pytest.approx(max(finished), rel=1e-3)
    assert check_solution(solution, fixed_wing).feasible


def test_a_large_fixed_wing_problem_runs_once_from_the_better_of_the_straight_and_loiter_starts(fixed_wing, monkeypatch):
    from mavplan.optimize import bcd

    monkeypatch.setattr(bcd, "MULTISTART_MAX_LINKS", 0)  # the paper's 80 links count as large: one run only
    solution = bcd.run_scheme(fixed_wing, "joint", max_iterations=2)
    assert not any(note.startswith("starts tried") for note in solution.notes)
    straight, loiter = initial_point(fixed_wing), initial_point(fixed_wing, loiter_at_gts=True)
    values = [true_throughput(fixed_wing, st.trajectories, st.schedule, st.power_w) for st in (straight, loiter)]
    assert solution.history[0].throughput_bits_per_hz == pytest.approx(max(values), rel=1e-12)
    assert any("loiter start" in note for note in solution.notes) == (values[1] > values[0])
    assert constraint_violations(fixed_wing, solution.trajectories) == []


class _ScriptedRun:
    """A stand-in for one start of the race: its value after each BCD iteration is given."""

    def __init__(self, kind: str, values: list[float]):
        self.kind, self.values, self.iteration, self.done = kind, values, 0, False
        self.value = values[0]
        self.history = [values[0]]

    def advance(self, limit: int) -> None:
        self.iteration += 1
        self.value = self.values[min(self.iteration, len(self.values) - 1)]
        self.history.append(self.value)
        if self.iteration >= len(self.values) - 1 or self.iteration >= limit:
            self.done = True

    def finish(self, limit: int) -> None:
        self.done = True


def test_the_race_drops_a_start_far_behind_the_leader_and_keeps_the_best_finisher():
    from mavplan.optimize.bcd import RACE_MARGIN, _race

    far_behind = _ScriptedRun("straight", [9.0, 33.7, 50.3, 53.0, 99.0])  # would win late: the race gives that up
    leader = _ScriptedRun("visit1", [51.2, 58.1, 58.14])
    close = _ScriptedRun("visit2", [33.3, 58.1 * (1 - RACE_MARGIN / 2), 58.2, 58.25])
    best = _race([far_behind, leader, close], limit=30)
    assert far_behind.iteration == 1 and not far_behind.done  # dropped after round 1
    assert leader.done and close.done
    assert best is close


def test_the_race_runs_every_start_to_the_iteration_limit_when_none_falls_behind():
    from mavplan.optimize.bcd import _race

    runs = [_ScriptedRun("a", [1.0] + [10.0 + i for i in range(50)]), _ScriptedRun("b", [1.0] + [10.0 + i for i in range(50)])]
    best = _race(runs, limit=4)
    assert all(run.done and run.iteration == 4 for run in runs)
    assert best.value == 13.0


def test_the_race_reports_every_start_in_order_and_its_threads_do_not_change_the_plan(paper, monkeypatch):
    from mavplan.optimize import bcd

    plans = {}
    for cores in (1, 2):
        monkeypatch.setattr(bcd, "_cores", lambda cores=cores: cores)
        records = []
        plans[cores] = (bcd.run_scheme(paper, "joint", on_iteration=records.append), records)
    (one, seen_one), (two, seen_two) = plans[1], plans[2]
    assert np.array_equal(one.trajectories, two.trajectories) and np.array_equal(one.schedule, two.schedule)
    assert one.throughput_bits_per_hz == two.throughput_bits_per_hz
    assert [(r.start, r.iteration, r.throughput_bits_per_hz) for r in seen_one] == [(r.start, r.iteration, r.throughput_bits_per_hz) for r in seen_two]
    assert one.solver["solves"] == two.solver["solves"] == sum(r.sca_steps for r in seen_two)
    first_seen: dict[str, int] = {}
    for r in seen_two:
        first_seen.setdefault(r.start, r.iteration)
    assert len(first_seen) >= 2 and set(first_seen.values()) == {0}  # each start reported from its iteration 0
