"""The physics of MODEL.md, checked against values computed by hand."""

import math

import numpy as np
import pytest

from mavplan import model

BETA0 = 1e-3  # -30 dB


def test_gt_gain_is_beta0_over_squared_distance():
    # 100 m straight above the GT: 1e-3 / 100^2
    assert model.gt_gain(np.array([0.0, 0.0, 100.0]), np.zeros(3), BETA0) == pytest.approx(1e-7)
    # 3-4-5 triangle scaled: distance 50 m
    assert model.gt_gain(np.array([30.0, 40.0, 0.0]), np.zeros(3), BETA0) == pytest.approx(1e-3 / 2500)


@pytest.mark.parametrize(
    "point, expected",
    [
        ((0.0, 0.0, 100.0), 70.0),  # above the estimate: ||q - c|| - Q
        ((40.0, 0.0, 0.0), 10.0),  # on the ground plane, outside the region
        ((10.0, 0.0, 5.0), 0.0),  # inside the half-ball
        ((50.0, 0.0, -10.0), math.hypot(20.0, 10.0)),  # below the face, beyond its rim
        ((10.0, 0.0, -5.0), 5.0),  # below the face, under the disk
    ],
)
def test_hemisphere_distance_is_exact_for_a_half_ball(point, expected):
    rho = model.hemisphere_distance(np.array(point), np.zeros((1, 3)), np.array([30.0]))
    assert rho.shape == (1,)
    assert rho[0] == pytest.approx(expected)


def test_worst_case_interference_sums_jammers_at_their_nearest_points():
    q = np.array([0.0, 0.0, 100.0])
    centers = np.array([[0.0, 0.0, 0.0], [0.0, 200.0, 0.0]])
    radii = np.array([30.0, 60.0])
    powers = np.array([0.4, 0.4])
    d2 = math.hypot(200.0, 100.0) - 60.0
    expected = 0.4 * BETA0 / 70.0**2 + 0.4 * BETA0 / d2**2
    assert model.worst_case_interference(q, centers, radii, powers, BETA0) == pytest.approx(expected)


def test_worst_case_interference_is_infinite_inside_a_region():
    i = model.worst_case_interference(np.array([0.0, 0.0, 10.0]), np.zeros((1, 3)), np.array([30.0]), np.array([0.4]), BETA0)
    assert math.isinf(i)


def test_no_jammers_means_no_interference():
    i = model.worst_case_interference(np.zeros((4, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0), BETA0)
    assert i.shape == (4,) and np.all(i == 0.0)


def test_rate_and_throughput_of_one_scheduled_link():
    # One UAV hovering 100 m above GT 0 for 2 slots of 0.5 s; GT 1 far away; one jammer.
    q = np.array([[[0.0, 0.0, 100.0]] * 3])  # (U=1, N+1=3, 3)
    gts = np.array([[0.0, 0.0, 0.0], [500.0, 0.0, 0.0]])
    interference = model.worst_case_interference(
        q[:, 1:], np.array([[0.0, 300.0, 0.0]]), np.array([30.0]), np.array([0.4]), BETA0
    )
    noise = 1.2589254117941713e-20
    quality = model.link_quality(q, gts, interference, noise, BETA0)
    assert quality.shape == (2, 1, 2)
    schedule = np.array([[0], [model.NO_GT]])
    power = np.array([[0.2, 0.2], [0.5, 0.5]])
    rates = model.slot_rates(quality, schedule, power)
    i_expected = 0.4 * BETA0 / (math.hypot(300.0, 100.0) - 30.0) ** 2
    r_expected = math.log2(1.0 + 0.2 * 1e-7 / (noise + i_expected))
    assert rates[0, 0] == pytest.approx(r_expected)
    assert rates[1, 0] == 0.0  # listening to nobody
    assert model.throughput(rates, 0.5) == pytest.approx(0.5 * r_expected)
    per_gt = model.per_gt_throughput(rates, schedule, 2, 0.5)
    assert per_gt == pytest.approx([0.5 * r_expected, 0.0])


def test_kinematics_of_a_square_with_a_climb():
    q = np.array([[[0, 0, 100], [10, 0, 100], [10, 10, 110], [0, 10, 110]]], dtype=float)
    assert model.speeds(q, 0.5)[0] == pytest.approx([20.0, 2 * math.hypot(10, 10), 20.0])
    assert model.turn_angles_deg(q)[0] == pytest.approx([90.0, 90.0])
    assert model.climb_angles_deg(q)[0] == pytest.approx([0.0, 45.0, 0.0])


def test_turn_angle_of_a_zero_length_step_is_zero():
    q = np.array([[[0, 0, 100], [10, 0, 100], [10, 0, 100], [10, 10, 100]]], dtype=float)
    assert model.turn_angles_deg(q)[0] == pytest.approx([0.0, 0.0])


def test_crossing_uavs_collide_between_waypoints_not_at_them():
    a = np.array([[-10.0, 0.0, 100.0], [10.0, 0.0, 100.0]])
    b = np.array([[0.0, -10.0, 100.0], [0.0, 10.0, 100.0]])
    pairs, at_waypoints = model.pair_distances(np.array([a, b]))
    assert pairs == [(0, 1)]
    assert at_waypoints[0] == pytest.approx([math.hypot(10, 10)] * 2)
    _, between = model.pair_min_distance_between_waypoints(np.array([a, b]))
    assert between[0, 0] == pytest.approx(0.0, abs=1e-12)


def test_parallel_uavs_keep_their_distance_between_waypoints():
    a = np.array([[0.0, 0.0, 100.0], [30.0, 0.0, 100.0]])
    b = a + np.array([0.0, 12.0, 0.0])
    _, between = model.pair_min_distance_between_waypoints(np.array([a, b]))
    assert between[0, 0] == pytest.approx(12.0)
