"""Holds and climb-outs deconflicted by construction (mavplan.mission.holds)."""

from __future__ import annotations

import numpy as np
import pytest

from mavplan.mission import holds
from mavplan.mission.holds import HoldSpec


def _spec(name, home, centre, radius=85.0, takeoff_m=200.0):
    home = np.asarray(home, dtype=float)
    c = np.asarray(centre, dtype=float)
    d = (c - home)[:2]
    d = d / max(float(np.hypot(*d)), 1e-9)
    takeoff = np.array([home[0] + takeoff_m * d[0], home[1] + takeoff_m * d[1], home[2] + 30.0])
    return HoldSpec(name, home, takeoff, c, radius)


D_MIN = 40.0
CLEAR, STACK = holds.CLEAR_D_MIN * D_MIN, D_MIN + holds.HOLD_ALT_TOLERANCE_M


def test_a_route_through_another_hold_launches_first_and_the_holds_stay_level():
    """Flight 3 of issue 16: one home, uav2's hold on the way to uav1's (the climb-out crossed it)."""
    uav1 = _spec("uav1", [0, 0, 0], [1500, 0, 120])
    uav2 = _spec("uav2", [0, 0, 0], [700, 60, 120])
    specs = [uav1, uav2]
    assert holds.crosses(uav1, uav2, CLEAR, STACK) and not holds.crosses(uav2, uav1, CLEAR, STACK)
    order = holds.launch_order(specs, CLEAR, STACK)
    assert [specs[i].name for i in order] == ["uav1", "uav2"]  # uav1 passes before uav2's hold is flown
    z = holds.stack_altitudes(specs, order, CLEAR, STACK)
    assert z == [120.0, 120.0]  # order alone deconflicts it
    assert holds.check(specs, order, CLEAR, STACK) == []
    # in the other order uav1 would cross the hold uav2 already flies
    assert holds.check(specs, [1, 0], CLEAR, STACK)


def test_two_routes_through_each_others_hold_are_stacked():
    """A cycle (each route passes the other's hold): broken in plan order, the first hold raised d_min + 10 m."""
    uav1 = _spec("uav1", [0, 0, 0], [800, 0, 120])
    uav2 = _spec("uav2", [1600, 0, 0], [800, 120, 120])
    specs = [uav1, uav2]
    assert holds.crosses(uav1, uav2, CLEAR, STACK) and holds.crosses(uav2, uav1, CLEAR, STACK)
    order = holds.launch_order(specs, CLEAR, STACK)
    z = holds.stack_altitudes(specs, order, CLEAR, STACK)
    first, second = order
    assert z[first] == pytest.approx(120.0 + STACK) and z[second] == 120.0
    stacked = [s.with_altitude(zz) for s, zz in zip(specs, z)]
    assert holds.check(stacked, holds.launch_order(stacked, CLEAR, STACK), CLEAR, STACK) == []


def test_route_to_ring_distance():
    route = np.array([[0, 0, 0], [200, 0, 30], [1000, 0, 120]], dtype=float)
    assert holds.route_to_ring_m(route, [500, 0, 120], 80.0) == 0.0  # crosses it
    assert holds.route_to_ring_m(route, [500, 200, 120], 80.0) == pytest.approx(120.0)
    inside = 700.0 - float(np.hypot(500, 30))  # the whole route inside the circle: its farthest vertex to the ring
    assert holds.route_to_ring_m(route, [500, 30, 120], 700.0) == pytest.approx(inside, abs=1e-6)


@pytest.mark.parametrize("seed", range(40))
def test_any_layout_is_deconflicted_by_the_rule_and_no_hold_is_lowered(seed):
    """2-5 UAVs, homes shared or apart, holds anywhere within 2 km, radii 80-120 m, altitudes 80-150 m."""
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 6))
    shared = rng.random() < 0.5
    specs = []
    for k in range(n):
        home = [0.0, 0.0, 0.0] if shared else [*rng.uniform(-800, 800, 2), 0.0]
        centre = [*rng.uniform(-2000, 2000, 2), float(rng.uniform(80, 150))]
        specs.append(_spec(f"uav{k + 1}", home, centre, radius=float(rng.uniform(80, 120))))
    order = holds.launch_order(specs, CLEAR, STACK)
    assert sorted(order) == list(range(n))
    z = holds.stack_altitudes(specs, order, CLEAR, STACK)
    assert all(zz >= s.altitude for zz, s in zip(z, specs))
    stacked = [s.with_altitude(zz) for s, zz in zip(specs, z)]
    assert holds.check(stacked, order, CLEAR, STACK) == []


def test_the_climb_out_turns_at_its_take_off_point_toward_its_hold():
    """North to the take-off point, then a right turn (swinging east of the corner) until it points at the join point."""
    pts = holds.climb_out_turn([0, 0, 0], [0, 200, 30], [1000, 200, 120], 100.0)
    assert len(pts) >= 7
    centre = np.array([100.0, 200.0])
    assert np.allclose(np.hypot(*(pts[:, :2] - centre).T), 100.0)
    assert np.all(pts[:, 0] > 0) and np.all(pts[:, 1] > 200 - 1e-9) and np.all(pts[:, 2] == 30)
    assert pts[-1, 0] == pytest.approx(100.0, abs=20.0)  # about 90 deg round: heading east, toward the join point
    # straight on: no turn; a turn to the left swings west
    assert holds.climb_out_turn([0, 0, 0], [0, 200, 30], [0, 900, 120], 100.0).shape == (0, 3)
    assert np.all(holds.climb_out_turn([0, 0, 0], [0, 200, 30], [-1000, 200, 120], 100.0)[:, 0] < 0)


def test_a_hold_beside_the_climb_out_turn_is_crossed_though_the_straight_route_clears_it():
    """Campaign flight mo-2471-11: uav3 climbed out north, turned right toward its hold east-south-east, and its
    turn swung 21 m from uav2's ring (38 m at 36 m below), where the straight route kept 80 m."""
    uav3 = _spec("uav3", [0, 0, 0], [1600, -300, 100])
    uav3 = HoldSpec("uav3", uav3.home_enu, np.array([0.0, 200.0, 30.0]), uav3.centre_enu, 80.0)  # climbs out north
    uav2 = HoldSpec("uav2", np.zeros(3), np.array([0.0, 200.0, 30.0]), np.array([150.0, 390.0, 98.0]), 80.0)
    straight = np.array([uav3.home_enu, uav3.takeoff_enu, uav3.route()[-1]])
    assert holds.route_to_ring_m(straight, uav2.centre_enu, uav2.radius_m) > CLEAR  # the corner alone: clear
    assert holds.crosses(uav3, uav2, CLEAR, STACK)  # its turn: not
    order = holds.launch_order([uav2, uav3], CLEAR, STACK)
    assert order == [1, 0]  # so uav3 launches first, before uav2's hold is flown
    assert holds.check([uav2, uav3], order, CLEAR, STACK) == []
