"""The independent checker: hand-built feasible solutions pass; every planted violation is caught.

The feasible reference is the paper's initial point built by hand: straight
lines at constant speed, uav1 dipping 30 m in a tent (10 m per 11.2 m step,
41.8 deg < 45) where the two paths cross, the paper's association and
``P = p_mean``.  Each planted violation changes one thing and must be caught
with the right constraint id and location; the reported throughput is
recomputed with a scalar transcription of MODEL.md's formulas (not the
checker's code) whenever the plant moves a served waypoint, so only the
planted constraint fails.
"""

from __future__ import annotations

import copy
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rich.console import Console

from mavplan.check import CheckReport, Tolerances, check_solution, sample_jammer_positions
from mavplan.cli import cli
from mavplan.model import NO_GT
from mavplan.scenario import Scenario, load_scenario, parse_scenario
from mavplan.solution import Solution, write_solution

MISSIONS = Path(__file__).resolve().parents[1] / "missions"


@pytest.fixture(scope="module")
def paper() -> Scenario:
    return load_scenario(MISSIONS / "paper.yaml")


def variant(scenario: Scenario, **limits) -> Scenario:
    """The scenario with some ``limits`` changed (through the YAML document, so it is validated)."""
    doc = copy.deepcopy(scenario.document)
    doc["limits"].update(limits)
    return parse_scenario(doc)


def reference_throughput(q: np.ndarray, schedule: np.ndarray, power: np.ndarray, s: Scenario) -> float:
    """MODEL.md's worst-case throughput, one scalar term at a time (UAVs above the estimates)."""
    total = 0.0
    for n in range(1, s.n_slots + 1):
        for u in range(s.n_uavs):
            k = int(schedule[n - 1, u])
            if k == NO_GT:
                continue
            p = q[u, n]
            interference = 0.0
            for c, radius, pj in zip(s.jammer_positions, s.jammer_radii, s.jammer_powers):
                rho = math.dist(p, c) - radius
                interference += pj * s.radio.beta0 / rho**2
            gain = s.radio.beta0 / math.dist(p, s.gt_positions[k]) ** 2
            sinr = power[k, n - 1] * gain / (s.radio.noise_w + interference)
            total += s.slot_s * math.log2(1.0 + sinr)
    return total


def make_solution(s: Scenario, q: np.ndarray, schedule: np.ndarray, power: np.ndarray, throughput: float | None = None) -> Solution:
    """A Solution whose reported throughput is the reference value unless given."""
    if throughput is None:
        throughput = reference_throughput(q, schedule, power, s)
    return Solution(
        scenario_name=s.name, scheme="no-opt", slot_s=s.slot_s, uav_names=list(s.uav_names),
        trajectories=np.array(q, dtype=float), gt_names=list(s.gt_names), schedule=np.array(schedule),
        power_w=np.array(power, dtype=float), throughput_bits_per_hz=throughput, scenario_document=s.document,
    )


def straight_lines(s: Scenario) -> np.ndarray:
    """Constant-speed straight lines from start to end, (U, N+1, 3)."""
    f = np.linspace(0.0, 1.0, s.n_slots + 1)[None, :, None]
    return s.starts[:, None, :] + f * (s.ends - s.starts)[:, None, :]


def paper_initial_point(s: Scenario) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Trajectory, schedule and power of the hand-built feasible No opt. solution of paper.yaml."""
    n_slots = s.n_slots
    q = straight_lines(s)
    q[0, :, 2] -= np.maximum(0.0, 30.0 - 10.0 * np.abs(np.arange(n_slots + 1) - n_slots // 2))
    schedule = np.full((n_slots, 2), NO_GT)
    half = n_slots // 2
    gt = {name: k for k, name in enumerate(s.gt_names)}
    schedule[:half, 0], schedule[half:, 0] = gt["gt3"], gt["gt4"]
    schedule[:half, 1], schedule[half:, 1] = gt["gt1"], gt["gt2"]
    power = np.full((s.n_gts, n_slots), s.radio.p_mean_w)
    return q, schedule, power


@pytest.fixture()
def initial(paper):
    return paper_initial_point(paper)


def ids(report: CheckReport) -> set[str]:
    return {v.constraint for v in report.violations}


# --------------------------------------------------------------------------- feasible solutions pass


def test_the_hand_built_initial_point_of_the_paper_passes_every_check(paper, initial):
    solution = make_solution(paper, *initial)
    report = check_solution(solution, paper)
    assert report.feasible, [str(v) for v in report.violations]
    assert report.violations == []
    assert all(m.ok for m in report.margins)
    # the tightest values are the ones built in: 41.8 deg climbs, 30 m/s tent steps, 22.4 m closest approach
    margins = {(m.constraint, m.quantity): m for m in report.margins}
    assert margins["C7", "max climb"].value == pytest.approx(math.degrees(math.atan2(10, math.hypot(400, 200) / 40)))
    assert margins["C2", "max speed"].value == pytest.approx(30.0)  # 15 m tent steps in 0.5 s
    assert margins["C8", "min U2U at waypoints"].value == pytest.approx(math.hypot(20, 10))
    assert margins["C8", "min U2U between waypoints"].value <= margins["C8", "min U2U at waypoints"].value
    assert margins["C3", "min altitude"].value == pytest.approx(170.0)


def test_the_recomputed_throughput_matches_a_scalar_transcription_of_the_model(paper, initial):
    solution = make_solution(paper, *initial)
    report = check_solution(solution, paper)
    assert report.throughput_recomputed == pytest.approx(reference_throughput(*initial, paper), rel=1e-12)
    # the paper's replica reports 9.17 bit/Hz for No opt. (its initial separation differs slightly)
    assert report.throughput_recomputed == pytest.approx(9.17, abs=0.05)


def test_a_straight_line_swarm_solution_passes(tmp_path):
    s = load_scenario(MISSIONS / "swarm.yaml")
    q = straight_lines(s)
    schedule = greedy_schedule(s, q)
    power = np.full((s.n_gts, s.n_slots), s.radio.p_mean_w)
    report = check_solution(make_solution(s, q, schedule, power), s, monte_carlo=200, seed=3)
    assert report.feasible, [str(v) for v in report.violations[:5]]
    assert report.monte_carlo.below_worst_case == 0


def greedy_schedule(s: Scenario, q: np.ndarray) -> np.ndarray:
    """Each slot, each UAV in turn takes the nearest ground terminal nobody has taken."""
    schedule = np.full((s.n_slots, s.n_uavs), NO_GT)
    for n in range(s.n_slots):
        taken: set[int] = set()
        for u in range(s.n_uavs):
            order = np.argsort(np.linalg.norm(s.gt_positions - q[u, n + 1], axis=1))
            k = next(int(k) for k in order if int(k) not in taken)
            schedule[n, u] = k
            taken.add(k)
    return schedule


def test_reported_throughput_within_the_relative_tolerance_passes(paper, initial):
    exact = reference_throughput(*initial, paper)
    assert check_solution(make_solution(paper, *initial, throughput=exact * (1 + 5e-7)), paper).feasible


# --------------------------------------------------------------------------- planted violations


def test_c1_a_start_waypoint_off_the_start(paper, initial):
    q, schedule, power = initial
    q[1, 0, 0] += 0.5
    report = check_solution(make_solution(paper, q, schedule, power), paper)
    assert ids(report) == {"C1"}
    (v,) = report.violations
    assert (v.uav, v.waypoint, v.value) == ("uav2", 0, pytest.approx(0.5))


def test_c1_an_end_waypoint_off_the_end(paper, initial):
    q, schedule, power = initial
    q[0, -1, 2] -= 0.01
    report = check_solution(make_solution(paper, q, schedule, power), paper)
    assert [(v.constraint, v.uav, v.waypoint) for v in report.violations] == [("C1", "uav1", 40)]


def test_c1_within_the_length_tolerance_passes(paper, initial):
    q, schedule, power = initial
    q[1, 0, 0] += 0.9e-3
    assert check_solution(make_solution(paper, q, schedule, power), paper).feasible


def test_c2_a_step_longer_than_v_max_dt(paper, initial):
    q, schedule, power = initial
    # uav2 covers its first 5 steps at 31 m each, then crawls: same line, same directions
    f = np.concatenate([np.arange(6) * 31.0, 155.0 + np.arange(1, 36) * (math.hypot(400, 200) - 155.0) / 35]) / math.hypot(400, 200)
    q[1] = paper.starts[1] + f[:, None] * (paper.ends[1] - paper.starts[1])
    report = check_solution(make_solution(paper, q, schedule, power), paper)
    assert ids(report) == {"C2"}
    assert [(v.uav, v.slot) for v in report.violations] == [("uav2", n) for n in range(1, 6)]
    assert all(v.value == pytest.approx(31.0) and v.limit == pytest.approx(30.0) for v in report.violations)


def test_c3_below_h_min(paper, initial):
    stricter = variant(paper, h_min=175.0)  # uav1's tent bottoms out at 170 m, waypoint 20
    report = check_solution(make_solution(stricter, *initial), stricter)
    assert [(v.constraint, v.uav, v.waypoint, v.value) for v in report.violations] == [("C3", "uav1", 20, pytest.approx(170.0))]


def test_c3_above_h_max(paper, initial):
    q, schedule, power = initial
    q[1, :, 2] += np.maximum(0.0, 20.0 - 10.0 * np.abs(np.arange(41) - 30))  # a 20 m bump up, 41.8 deg
    report = check_solution(make_solution(paper, q, schedule, power), paper)
    assert ids(report) == {"C3"}
    assert [(v.uav, v.waypoint) for v in report.violations] == [("uav2", 29), ("uav2", 30), ("uav2", 31)]


def test_c4_a_ground_terminal_scheduled_with_two_uavs(paper, initial):
    q, schedule, power = initial
    schedule[4, 1] = schedule[4, 0]  # slot 5: uav2 also listens to uav1's gt3
    report = check_solution(make_solution(paper, q, schedule, power), paper)
    assert ids(report) == {"C4"}
    (v,) = report.violations
    assert (v.gt, v.slot, v.value, v.limit) == ("gt3", 5, 2.0, 1.0)
    assert {v.uav, v.other} == {"uav1", "uav2"}


def test_schedule_naming_no_ground_terminal(paper, initial):
    q, schedule, power = initial
    schedule[7, 0] = 9
    report = check_solution(make_solution(paper, q, schedule, power, throughput=9.0), paper, monte_carlo=10)
    assert ids(report) == {"SCHEDULE"}
    assert (report.violations[0].uav, report.violations[0].slot) == ("uav1", 8)
    assert report.throughput_recomputed is None and report.monte_carlo is None


def test_c5_peak_power(paper, initial):
    q, schedule, power = initial
    power[0, 2], power[0, 3], power[0, 4] = 0.6, 0.0, 0.0  # same energy, one slot above p_peak
    report = check_solution(make_solution(paper, q, schedule, power), paper)
    assert [(v.constraint, v.gt, v.slot, v.value, v.limit) for v in report.violations] == [("C5", "gt1", 3, 0.6, 0.5)]


def test_c5_negative_power(paper, initial):
    q, schedule, power = initial
    power[3, 10] = -0.01
    report = check_solution(make_solution(paper, q, schedule, power), paper)
    assert [(v.constraint, v.gt, v.slot) for v in report.violations] == [("C5", "gt4", 11)]


def test_c5_mean_power_budget(paper, initial):
    q, schedule, power = initial
    power[2] *= 1.0 + 1e-4  # gt3 spends 0.01 % more energy than N p_mean dt
    report = check_solution(make_solution(paper, q, schedule, power), paper)
    assert [(v.constraint, v.gt, v.slot) for v in report.violations] == [("C5", "gt3", None)]
    assert "mean" in report.violations[0].message


def test_c5_mean_power_within_the_relative_tolerance_passes(paper, initial):
    q, schedule, power = initial
    power[2] *= 1.0 + 5e-7
    assert check_solution(make_solution(paper, q, schedule, power), paper).feasible


def lateral(s: Scenario, u: int) -> np.ndarray:
    d = (s.ends[u] - s.starts[u])[:2]
    return np.array([-d[1], d[0], 0.0]) / np.linalg.norm(d)


def test_c6_a_sharp_turn(paper, initial):
    q, schedule, power = initial
    q[1, 10] += 6.0 * lateral(paper, 1)  # a 6 m kink: 28 deg in, 56 deg at the apex, 28 deg out
    report = check_solution(make_solution(paper, q, schedule, power), paper)
    assert ids(report) == {"C6"}
    (v,) = report.violations
    assert (v.uav, v.slot, v.limit) == ("uav2", 11, 45.0)
    assert v.value == pytest.approx(2 * math.degrees(math.atan2(6.0, math.hypot(400, 200) / 40)))


def test_c6_is_not_checked_without_a_turn_limit(paper, initial):
    q, schedule, power = initial
    q[1, 10] += 6.0 * lateral(paper, 1)
    free = variant(paper, turn_max_deg=180.0)
    assert check_solution(make_solution(free, q, schedule, power), free).feasible


def tiny(**limits) -> Scenario:
    """One UAV, four 1-s slots, one GT and no jammer: room for hand-made turns and stops."""
    doc = {
        "version": 1, "name": "tiny", "time": {"horizon": 4.0, "slot": 1.0},
        "limits": {"v_max": 20.0, "h_min": 100.0, "h_max": 200.0, "turn_max_deg": 45.0, **limits},
        "radio": {"p_mean": 0.2, "p_peak": 0.5, "noise_dbm_per_hz": -169.0, "beta0_db": -30.0},
        "uavs": [{"name": "solo", "start": [0, 0, 100], "end": [20, 10, 100]}],
        "ground_terminals": [{"name": "g", "position": [0, 0, 0]}],
    }
    return parse_scenario(doc)


def tiny_solution(s: Scenario, path) -> Solution:
    q = np.array([path], dtype=float)
    schedule = np.zeros((4, 1), dtype=int)
    power = np.full((1, 4), 0.2)
    return make_solution(s, q, schedule, power)


def test_c6_skips_a_turn_out_of_a_stop_as_the_model_does_and_says_so():
    s = tiny(v_min=0.0)
    # east, stop, north (a 90 deg turn out of the stop: hollow), east (a real 90 deg turn)
    path = [(0, 0, 100), (10, 0, 100), (10, 0, 100), (10, 10, 100), (20, 10, 100)]
    report = check_solution(tiny_solution(s, path), s)
    assert [(v.constraint, v.slot, v.value) for v in report.violations] == [("C6", 4, pytest.approx(90.0))]
    assert any("2 turn(s) not checked" in note and "v_min = 0" in note for note in report.notes)


def test_c6_ignores_the_direction_of_sub_tolerance_jitter():
    s = tiny(v_min=0.0)
    path = [(0, 0, 100), (10, 0, 100), (10, 2e-4, 100), (10, 10, 100), (20, 10, 100)]
    report = check_solution(tiny_solution(s, path), s)
    assert [(v.constraint, v.slot) for v in report.violations] == [("C6", 4)]


def test_c9_flags_the_stop_a_fixed_wing_cannot_make():
    s = tiny(v_min=5.0)
    path = [(0, 0, 100), (10, 0, 100), (10, 0, 100), (10, 10, 100), (20, 10, 100)]
    report = check_solution(tiny_solution(s, path), s)
    assert ("C9", 2) in {(v.constraint, v.slot) for v in report.violations}


def test_c7_a_steep_climb(paper, initial):
    q, schedule, power = initial
    q[1, 10, 2] -= 15.0  # 15 m down over an 11.2 m step and back: 53 deg twice
    report = check_solution(make_solution(paper, q, schedule, power), paper)
    assert ids(report) == {"C7"}
    assert [(v.uav, v.slot) for v in report.violations] == [("uav2", 10), ("uav2", 11)]
    assert report.violations[0].value == pytest.approx(math.degrees(math.atan2(15.0, math.hypot(400, 200) / 40)))


def test_c7_a_vertical_step_is_90_degrees():
    s = tiny(v_min=0.0, climb_max_deg=45.0)
    path = [(0, 0, 100), (10, 0, 100), (10, 0, 110), (10, 10, 110), (20, 10, 100)]
    report = check_solution(tiny_solution(s, path), s)
    assert ("C7", 2, pytest.approx(90.0)) in [(v.constraint, v.slot, v.value) for v in report.violations]


def test_c8_two_uavs_meeting_at_a_waypoint(paper, initial):
    q, schedule, power = initial
    q[0, :, 2] = 200.0  # no dip: the straight lines meet at (250, 0, 200) at waypoint 20
    report = check_solution(make_solution(paper, q, schedule, power), paper)
    assert ids(report) == {"C8"}
    (v,) = report.violations  # waypoints 19 and 21 are exactly d_min apart: allowed
    assert (v.uav, v.other, v.waypoint, v.value) == ("uav1", "uav2", 20, pytest.approx(0.0, abs=1e-9))


def test_c8_a_crossing_between_waypoints_that_the_waypoints_miss(paper, initial):
    q, schedule, power = initial
    # both UAVs at the same fraction of their (crossing) lines, jumping 0.47 -> 0.53 in slot 20:
    # 12 m apart at waypoints 19 and 20, through each other in between (26.8 m step, 53.7 m/s)
    f = np.concatenate([np.linspace(0.0, 0.47, 20), np.linspace(0.53, 1.0, 21)])[:, None]
    for u in range(2):
        q[u] = paper.starts[u] + f * (paper.ends[u] - paper.starts[u])
    report = check_solution(make_solution(paper, q, schedule, power), paper)
    margins = {(m.constraint, m.quantity): m for m in report.margins}
    assert margins["C8", "min U2U at waypoints"].value == pytest.approx(12.0)
    assert ids(report) == {"C8"}
    (v,) = report.violations
    assert (v.slot, v.waypoint, v.value) == (20, None, pytest.approx(0.0, abs=1e-9))
    assert "between waypoints 19 and 20" in v.message


def test_c9_a_step_slower_than_v_min(paper, initial):
    fixed_wing = variant(paper, v_min=20.0)  # 10 m per slot; the straight steps are 11.2 m
    q, schedule, power = initial
    assert check_solution(make_solution(fixed_wing, q, schedule, power), fixed_wing).feasible
    q[1, 5] -= 6.0 * (paper.ends[1] - paper.starts[1]) / np.linalg.norm(paper.ends[1] - paper.starts[1])
    report = check_solution(make_solution(fixed_wing, q, schedule, power), fixed_wing)
    assert [(v.constraint, v.uav, v.slot) for v in report.violations] == [("C9", "uav2", 5)]
    assert report.violations[0].value == pytest.approx(math.hypot(400, 200) / 40 - 6.0)


def test_c10_too_close_to_an_uncertainty_region(paper, initial):
    wide = variant(paper, jammer_margin=145.0)  # uav2 passes 141 m from j2's half-ball
    report = check_solution(make_solution(wide, *initial), wide)
    assert ids(report) == {"C10"}
    assert {(v.uav, v.other) for v in report.violations} == {("uav2", "j2")}
    assert all(v.value < 145.0 and v.limit == 145.0 for v in report.violations)


def test_c10_inside_an_uncertainty_region_uses_the_exact_half_ball():
    doc = tiny().document
    doc["jammers"] = [{"name": "j", "position": [10, 5, 0], "radius": 102.0, "power": 0.1}]
    doc["uavs"][0].update(start=[-100, 0, 100], end=[-80, 10, 100])  # outside the ball
    s = parse_scenario(doc)
    path = [(-100, 0, 100), (-95, 0, 100), (-90, 0, 100), (10, 5, 100), (-80, 10, 100)]  # waypoint 3 is inside
    report = check_solution(tiny_solution(replace(s, limits=replace(s.limits, v_max=200.0)), path), s)
    c10 = [v for v in report.violations if v.constraint == "C10"]
    assert [(v.waypoint, v.other, v.value) for v in c10] == [(3, "j", pytest.approx(-2.0))]  # 2 m deep


def test_throughput_mismatch(paper, initial):
    exact = reference_throughput(*initial, paper)
    report = check_solution(make_solution(paper, *initial, throughput=exact * (1 + 1e-5)), paper)
    assert ids(report) == {"THROUGHPUT"}
    assert report.throughput_recomputed == pytest.approx(exact, rel=1e-12)
    assert report.violations[0].limit == pytest.approx(exact, rel=1e-12)


def test_a_solution_for_another_scenario_is_a_shape_violation(paper, initial):
    q, schedule, power = initial
    report = check_solution(make_solution(paper, q[:, :-1], schedule[:-1], power[:, :-1], throughput=9.0), paper)
    assert ids(report) == {"SHAPE"} and not report.feasible
    renamed = make_solution(paper, *initial)
    renamed.uav_names = ["uav2", "uav1"]
    assert ids(check_solution(renamed, paper)) == {"SHAPE"}


def test_non_finite_numbers_are_a_shape_violation(paper, initial):
    q, schedule, power = initial
    power[1, 1] = np.nan
    report = check_solution(make_solution(paper, q, schedule, power, throughput=9.0), paper)
    assert ids(report) == {"SHAPE"}


# --------------------------------------------------------------------------- Monte Carlo


def test_monte_carlo_never_falls_below_the_worst_case_on_a_valid_solution(paper, initial):
    report = check_solution(make_solution(paper, *initial), paper, monte_carlo=1000, seed=7)
    mc = report.monte_carlo
    assert report.feasible
    assert mc.draws == 1000 and mc.below_worst_case == 0
    assert mc.worst_case < mc.min <= mc.mean <= mc.max
    assert mc.min_ratio > 1.0


def test_monte_carlo_is_reproducible_by_seed(paper, initial):
    solution = make_solution(paper, *initial)
    a = check_solution(solution, paper, monte_carlo=50, seed=1).monte_carlo
    b = check_solution(solution, paper, monte_carlo=50, seed=1).monte_carlo
    c = check_solution(solution, paper, monte_carlo=50, seed=2).monte_carlo
    assert a == b and a.mean != c.mean


def test_monte_carlo_catches_a_worst_case_that_is_not_a_lower_bound(paper, initial):
    exact = reference_throughput(*initial, paper)
    report = check_solution(make_solution(paper, *initial, throughput=1.2 * exact), paper, monte_carlo=200, seed=0)
    assert report.monte_carlo.below_worst_case > 0
    messages = [v.message for v in report.violations if v.constraint == "THROUGHPUT"]
    assert any("Monte Carlo" in m for m in messages) and len(messages) == 2


def test_with_zero_radii_every_draw_is_the_worst_case(paper, initial):
    exact = variant(paper)
    doc = copy.deepcopy(exact.document)
    for j in doc["jammers"]:
        j["radius"] = 0.0
    s = parse_scenario(doc)
    report = check_solution(make_solution(s, *initial), s, monte_carlo=20)
    mc = report.monte_carlo
    assert mc.below_worst_case == 0
    assert mc.min == pytest.approx(mc.worst_case, rel=1e-12) and mc.max == pytest.approx(mc.worst_case, rel=1e-12)


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(seed=st.integers(0, 2**32 - 1))
def test_no_jammer_draw_beats_the_worst_case_on_any_trajectory(paper, seed):
    # random waypoints anywhere in the altitude band, random schedule and power: the property is the model's
    rng = np.random.default_rng(seed)
    n = paper.n_slots
    q = np.concatenate([rng.uniform([-100, -300], [600, 300], size=(2, n + 1, 2)),
                        rng.uniform(100, 200, size=(2, n + 1, 1))], axis=-1)
    schedule = rng.integers(-1, paper.n_gts, size=(n, 2))
    power = rng.uniform(0, paper.radio.p_peak_w, size=(paper.n_gts, n))
    worst = check_solution(make_solution(paper, q, schedule, power, throughput=0.0), paper).throughput_recomputed
    mc = check_solution(make_solution(paper, q, schedule, power, throughput=worst), paper, monte_carlo=100, seed=seed).monte_carlo
    assert mc.below_worst_case == 0 and mc.min >= worst * (1 - 1e-12)


def test_jammer_draws_are_uniform_in_the_half_ball_above_each_estimate(paper):
    draws = sample_jammer_positions(paper, 20000, np.random.default_rng(11))
    assert draws.shape == (20000, 2, 3)
    offset = draws - paper.jammer_positions[None]
    ratio = np.linalg.norm(offset, axis=-1) / paper.jammer_radii  # r / Q
    assert np.all(offset[..., 2] >= 0.0) and np.all(ratio <= 1.0 + 1e-12)
    # uniform in volume: E[r/Q] = 3/4, P(r/Q < 2^(-1/3)) = 1/2, E[z]/Q = 3/8, no horizontal bias
    assert ratio.mean(axis=0) == pytest.approx([0.75, 0.75], abs=0.01)
    assert np.mean(ratio < 2 ** (-1 / 3), axis=0) == pytest.approx([0.5, 0.5], abs=0.02)
    assert (offset[..., 2] / paper.jammer_radii).mean(axis=0) == pytest.approx([0.375, 0.375], abs=0.01)
    assert np.abs((offset[..., :2] / paper.jammer_radii[:, None]).mean(axis=0)).max() < 0.02


# --------------------------------------------------------------------------- report formats


def test_the_report_json_states_tolerances_violations_and_margins(paper, initial):
    q, schedule, power = initial
    power[0, 2], power[0, 3], power[0, 4] = 0.6, 0.0, 0.0
    report = check_solution(make_solution(paper, q, schedule, power), paper, monte_carlo=10)
    data = json.loads(json.dumps(report.to_json()))
    assert data["feasible"] is False
    assert data["tolerances"] == {"distance_m": 1e-3, "angle_rad": 1e-4, "relative": 1e-6}
    assert data["violations"] == [{"constraint": "C5", "gt": "gt1", "slot": 3, "value": 0.6, "limit": 0.5,
                                   "tolerance": pytest.approx(5e-7), "message": data["violations"][0]["message"]}]
    assert data["violation_counts"] == {"C5": 1}
    assert {m["constraint"] for m in data["margins"]} >= {"C1", "C2", "C3", "C4", "C5", "C6", "C7", "C8", "C9", "C10", "THROUGHPUT"}
    assert data["monte_carlo"]["draws"] == 10 and data["monte_carlo"]["below_worst_case"] == 0
    assert data["throughput_recomputed"] == pytest.approx(data["throughput_reported"], rel=1e-9)


def test_the_report_json_lists_at_most_50_violations_per_constraint_but_counts_all(paper, initial):
    q, schedule, power = initial
    power[:] = -0.1  # 4 GTs x 40 slots of negative power
    data = check_solution(make_solution(paper, q, schedule, power, throughput=0.0), paper).to_json()
    assert data["violation_counts"] == {"C5": 160, "THROUGHPUT": 1}
    assert sum(v["constraint"] == "C5" for v in data["violations"]) == 50


def test_render_says_feasible_or_lists_violations(paper, initial):
    console = Console(record=True, width=160)
    console.print(check_solution(make_solution(paper, *initial), paper, monte_carlo=10).render())
    text = console.export_text()
    assert "feasible: every constraint holds" in text and "Monte Carlo (10 draws" in text
    q, schedule, power = initial
    q[0, :, 2] = 200.0
    console = Console(record=True, width=160)
    console.print(check_solution(make_solution(paper, q, schedule, power), paper).render())
    text = console.export_text()
    assert "INFEASIBLE: 1 violation(s): C8 x1" in text and "VIOLATED" in text


def test_custom_tolerances_are_used(paper, initial):
    q, schedule, power = initial
    q[1, 0, 0] += 0.5
    loose = Tolerances(distance_m=1.0)
    assert check_solution(make_solution(paper, q, schedule, power), paper, tolerances=loose).feasible


# --------------------------------------------------------------------------- the `mavplan check` command


def write(tmp_path: Path, solution: Solution) -> Path:
    return write_solution(solution, tmp_path / "solution.json")


def test_check_command_exits_0_on_a_feasible_solution(tmp_path, paper, initial):
    path = write(tmp_path, make_solution(paper, *initial))
    result = CliRunner().invoke(cli, ["check", str(path), "--monte-carlo", "100", "--seed", "4"])
    assert result.exit_code == 0, result.output
    assert "feasible" in result.output and "below worst case: 0" in result.output


def test_check_command_accepts_the_directory_and_prints_json(tmp_path, paper, initial):
    write(tmp_path, make_solution(paper, *initial))
    result = CliRunner().invoke(cli, ["check", str(tmp_path), "--monte-carlo", "0", "--json"])
    assert result.exit_code == 0, result.output
    data = json.loads(result.output)
    assert data["feasible"] is True and data["monte_carlo"] is None


def test_check_command_exits_1_on_a_violation(tmp_path, paper, initial):
    q, schedule, power = initial
    q[0, :, 2] = 200.0
    path = write(tmp_path, make_solution(paper, q, schedule, power))
    result = CliRunner().invoke(cli, ["check", str(path), "--json", "--monte-carlo", "0"])
    assert result.exit_code == 1
    assert json.loads(result.output)["violation_counts"] == {"C8": 1}


def test_check_command_exits_2_on_a_malformed_solution(tmp_path, paper, initial):
    path = write(tmp_path, make_solution(paper, *initial))
    data = json.loads(path.read_text())
    data["uavs"][1]["trajectory_enu_m"] = data["uavs"][1]["trajectory_enu_m"][:-3]
    del data["throughput_bits_per_hz"]
    path.write_text(json.dumps(data))
    result = CliRunner().invoke(cli, ["check", str(path)])
    assert result.exit_code == 2
    assert isinstance(result.exception, SystemExit)
    assert "throughput_bits_per_hz" in result.output and "Traceback" not in result.output


def test_check_command_exits_2_on_a_bad_embedded_scenario(tmp_path, paper, initial):
    path = write(tmp_path, make_solution(paper, *initial))
    data = json.loads(path.read_text())
    data["scenario_document"]["limits"]["v_max"] = "fast"
    path.write_text(json.dumps(data))
    result = CliRunner().invoke(cli, ["check", str(path)])
    assert result.exit_code == 2
    assert "limits.v_max" in result.output


def test_check_command_exits_2_on_a_missing_file_or_invalid_json(tmp_path):
    assert CliRunner().invoke(cli, ["check", str(tmp_path / "nothing.json")]).exit_code == 2
    bad = tmp_path / "bad.json"
    bad.write_text("{not json")
    result = CliRunner().invoke(cli, ["check", str(bad)])
    assert result.exit_code == 2 and "valid JSON" in result.output


def test_check_command_prints_each_problem_on_one_intact_line(tmp_path, paper, initial):
    path = write(tmp_path, make_solution(paper, *initial))
    data = json.loads(path.read_text())
    data["scenario_document"]["uavs"][1]["start"] = [50, -100]
    data["scenario_document"]["limits"]["vmax"] = 60.0
    path.write_text(json.dumps(data))
    result = CliRunner().invoke(cli, ["check", str(path)], terminal_width=60)
    assert result.exit_code == 2
    lines = [line for line in result.output.splitlines() if line]
    assert len(lines) == 2 and all(line.startswith("error: ") for line in lines)
    assert any("uavs[1].start: got [50, -100], expected a position [x, y, z] of three numbers" in line for line in lines)


# --------------------------------------------------------------------------- the optimizer's own output


def test_the_optimized_paper_joint_solution_passes_the_checker(paper, paper_joint):
    solution = paper_joint[1]
    report = check_solution(solution, paper, monte_carlo=200, seed=0)
    assert report.feasible, [str(v) for v in report.violations[:10]]
    assert report.throughput_recomputed == pytest.approx(solution.throughput_bits_per_hz, rel=1e-6)
    assert report.monte_carlo.below_worst_case == 0
    # MODEL.md: real jammer positions realize 7-20 % more than the guaranteed worst case on this scenario
    assert 1.0 < report.monte_carlo.mean_ratio < 1.3


def test_monte_carlo_figures_do_not_depend_on_the_chunking(paper, initial):
    """One vectorized pass or many small chunks: the same draws realize the same throughputs (summary equal)."""
    from mavplan.check import _Findings, _monte_carlo

    solution = make_solution(paper, *initial)
    q = np.asarray(solution.trajectories, dtype=float)
    whole = _monte_carlo(q, solution, paper, 300, 3, Tolerances(), _Findings())
    pieces = _monte_carlo(q, solution, paper, 300, 3, Tolerances(), _Findings(), chunk=7)
    assert whole == pieces
