"""Every SCA surrogate is conservative everywhere and tight at its expansion point (MODEL.md "The trajectory step")."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from mavplan import model
from mavplan.optimize import surrogates as sg

BETA0 = 1e-3
NOISE = 10 ** ((-169 - 30) / 10)
coord = st.floats(-400, 400, allow_nan=False)
height = st.floats(100, 200, allow_nan=False)
point = st.tuples(coord, coord, height).map(np.array)


def true_rate(q, gt, power, jam_c, jam_q, jam_p):
    interference = model.worst_case_interference(q, jam_c, jam_q, jam_p, BETA0)
    return np.log1p(power * model.gt_gain(q, gt, BETA0) / (NOISE + interference))


@st.composite
def rate_case(draw):
    n_jam = draw(st.integers(0, 3))
    jam_c = np.array([[draw(coord), draw(coord), 0.0] for _ in range(n_jam)]).reshape(-1, 3)
    jam_q = np.array([draw(st.floats(0, 90)) for _ in range(n_jam)])
    jam_p = np.array([draw(st.floats(0.01, 1.0)) for _ in range(n_jam)])
    gt = np.array([draw(coord), draw(coord), 0.0])
    power = draw(st.floats(1e-3, 0.5))
    q_op, q = draw(point), draw(point)
    return q_op, q, gt, power, jam_c, jam_q, jam_p


@settings(max_examples=300, deadline=None, derandomize=True)
@given(rate_case())
def test_rate_surrogate_is_below_the_true_rate_and_equal_at_the_op(case):
    q_op, q, gt, power, jam_c, jam_q, jam_p = case
    lin = sg.rate_linearization(q_op[None], gt[None], np.array([power]), jam_c, jam_q, jam_p, BETA0, NOISE)
    at_op = sg.rate_surrogate(q_op[None], lin, gt[None], jam_c, jam_q, jam_p, BETA0, NOISE)[0]
    truth_op = true_rate(q_op, gt, power, jam_c, jam_q, jam_p)
    assert math.isclose(at_op, truth_op, rel_tol=1e-9, abs_tol=1e-12)
    elsewhere = sg.rate_surrogate(q[None], lin, gt[None], jam_c, jam_q, jam_p, BETA0, NOISE)[0]
    truth = true_rate(q, gt, power, jam_c, jam_q, jam_p)
    assert elsewhere <= truth + 1e-9 * max(1.0, abs(truth))


def test_rate_surrogate_is_minus_infinity_where_a_tangent_distance_is_not_positive():
    jam_c, jam_q, jam_p = np.array([[0.0, 0.0, 0.0]]), np.array([50.0]), np.array([0.4])
    gt = np.array([[300.0, 0.0, 0.0]])
    q_op = np.array([[0.0, 0.0, 150.0]])  # the tangent plane is z = 50 above the estimate
    lin = sg.rate_linearization(q_op, gt, np.array([0.5]), jam_c, jam_q, jam_p, BETA0, NOISE)
    below_plane = np.array([[200.0, 0.0, 40.0]])
    assert sg.rate_surrogate(below_plane, lin, gt, jam_c, jam_q, jam_p, BETA0, NOISE)[0] == -np.inf


def turn_true_margin(a, b, alpha_deg):
    """``a.b - cos(alpha) ||a|| ||b||``: >= 0 iff the turn from b to a is within alpha (or a step is zero)."""
    return np.sum(a * b, axis=-1) - math.cos(math.radians(alpha_deg)) * np.linalg.norm(a, axis=-1) * np.linalg.norm(b, axis=-1)


step2 = st.tuples(st.floats(-30, 30), st.floats(-30, 30)).map(np.array)


@settings(max_examples=400, deadline=None, derandomize=True)
@given(step2, step2, step2, step2, st.floats(5, 90))
def test_young_turn_surrogate_is_below_the_true_margin_and_tight_at_the_op(a_op, b_op, a, b, alpha):
    lin = sg.turn_linearization(a_op[None], b_op[None], alpha)
    scale = 1e-9 * max(1.0, float(np.sum(a**2 + b**2 + a_op**2 + b_op**2)))
    if lin.young[0]:
        assert sg.turn_surrogate_margin(a[None], b[None], lin)[0] <= turn_true_margin(a[None], b[None], alpha)[0] + scale
        assert math.isclose(
            sg.turn_surrogate_margin(a_op[None], b_op[None], lin)[0],
            turn_true_margin(a_op[None], b_op[None], alpha)[0],
            abs_tol=scale,
        )


@settings(max_examples=400, deadline=None, derandomize=True)
@given(step2, step2, st.floats(5, 90), st.floats(0, 2 * math.pi), st.floats(0, 9e-4))
def test_cone_fallback_for_a_zero_length_step_only_accepts_turns_within_the_limit(a, b, alpha, heading, tiny):
    b_op = 20.0 * np.array([math.cos(heading), math.sin(heading)])
    a_op = tiny * np.array([1.0, 0.0])  # shorter than TINY_STEP_M: no usable direction
    lin = sg.turn_linearization(a_op[None], b_op[None], alpha)
    assert not lin.young[0]
    assert sg.turn_surrogate_margin(a_op[None], b_op[None], lin)[0] >= -2 * sg.TINY_STEP_M  # (nearly) feasible at the op
    if sg.turn_surrogate_margin(a[None], b[None], lin)[0] >= 0 and np.linalg.norm(a) > 1e-9 and np.linalg.norm(b) > 1e-9:
        cos = float(a @ b) / (np.linalg.norm(a) * np.linalg.norm(b))
        assert math.degrees(math.acos(min(1.0, max(-1.0, cos)))) <= alpha + 1e-6


@settings(max_examples=400, deadline=None, derandomize=True)
@given(step2, step2, step2, step2, st.floats(91, 179))
def test_product_turn_surrogate_for_wide_limits_is_below_the_true_margin_and_tight(a_op, b_op, a, b, alpha):
    lin = sg.turn_linearization(a_op[None], b_op[None], alpha)
    scale = 1e-9 * max(1.0, float(np.sum(a**2 + b**2 + a_op**2 + b_op**2)))
    assert sg.turn_surrogate_margin(a[None], b[None], lin)[0] <= turn_true_margin(a[None], b[None], alpha)[0] + scale
    if np.linalg.norm(a_op) > sg.TINY_STEP_M and np.linalg.norm(b_op) > sg.TINY_STEP_M:
        assert math.isclose(
            sg.turn_surrogate_margin(a_op[None], b_op[None], lin)[0],
            turn_true_margin(a_op[None], b_op[None], alpha)[0],
            abs_tol=scale,
        )


step3 = st.tuples(st.floats(-30, 30), st.floats(-30, 30), st.floats(-30, 30)).map(np.array)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(step3, step3, st.floats(5, 89))
def test_climb_surrogate_is_below_the_true_margin_and_tight_at_the_op(d_op, d, phi):
    direction = sg.climb_direction(d_op[None, :2], phi)
    true = lambda x: math.tan(math.radians(phi)) * np.linalg.norm(x[:2]) - abs(x[2])  # noqa: E731
    assert sg.climb_surrogate_margin(d[None], direction)[0] <= true(d) + 1e-9
    if np.linalg.norm(d_op[:2]) > sg.TINY_STEP_M:
        assert math.isclose(sg.climb_surrogate_margin(d_op[None], direction)[0], true(d_op), abs_tol=1e-9)


def _closest(r0, r1):
    t = np.linspace(0.0, 1.0, 2001)[:, None]
    return float(np.min(np.linalg.norm(r0 + t * (r1 - r0), axis=-1)))


rel = st.tuples(st.floats(-80, 80), st.floats(-80, 80), st.floats(-80, 80)).map(np.array)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(rel, rel, rel, rel)
def test_segment_separation_bounds_the_continuous_time_distance_and_is_tight(r0_op, r1_op, r0, r1):
    e = sg.segment_separation_direction(r0_op[None], r1_op[None])
    guaranteed = sg.segment_separation_surrogate(r0[None], r1[None], e)[0]
    assert guaranteed <= _closest(r0, r1) + 1e-9
    # at the op the guarantee is the exact closest approach (model.py's closed form), when the op is not a collision
    traj = np.stack([np.stack([r0_op, r1_op]), np.zeros((2, 3))])
    _, closest_op = model.pair_min_distance_between_waypoints(traj)
    if closest_op[0, 0] < 1e-6:
        return
    assert math.isclose(sg.segment_separation_surrogate(r0_op[None], r1_op[None], e)[0], closest_op[0, 0], abs_tol=1e-7)


@settings(max_examples=300, deadline=None, derandomize=True)
@given(rel, rel)
def test_norm_tangent_for_speed_and_jammer_clearance_is_below_the_norm_and_tight(x_op, x):
    if np.linalg.norm(x_op) < 1e-6:
        return
    assert sg.tangent_norm(x[None], x_op[None])[0] <= np.linalg.norm(x) + 1e-9
    assert math.isclose(sg.tangent_norm(x_op[None], x_op[None])[0], np.linalg.norm(x_op), rel_tol=1e-12)
