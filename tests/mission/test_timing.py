"""Speed commands and the clock check (mavplan.mission.timing)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavplan.mission.timing import SpeedSettings, _time_to_cover, plan_speeds, simulate_arrivals

SETTINGS = SpeedSettings(airspeed_min=10.0, airspeed_max=30.0)


def _line(speeds, slot=2.0):
    x = np.concatenate([[0.0], np.cumsum(np.asarray(speeds) * slot)])
    return np.column_stack([x, np.zeros_like(x), np.full_like(x, 100.0)]), np.arange(len(x)) * slot


def test_first_order_response_covers_the_distance_of_its_closed_form():
    v0, c, tau, t = 14.0, 26.0, 4.0, 7.5
    distance = c * t + (v0 - c) * tau * (1 - math.exp(-t / tau))
    assert _time_to_cover(distance, v0, c, tau) == pytest.approx(t, abs=1e-6)
    assert _time_to_cover(100.0, 20.0, 20.0, tau) == pytest.approx(5.0)


def test_constant_speed_needs_one_command_and_arrives_on_time():
    points, times = _line([20.0] * 10)
    plan = plan_speeds(points, times, list(range(11)), SETTINGS)
    assert [c.airspeed_m_s for c in plan.commands] == [pytest.approx(20.0)]
    check = simulate_arrivals(plan, lead_in_m=300.0, slot_s=2.0)
    assert check.max_abs_error_s < 1e-9 and check.within_one_slot


def test_small_speed_wobbles_get_no_command_and_the_ground_ratio_scales_the_airspeed():
    points, times = _line([20.0, 21.0, 19.5, 20.5] * 3)
    plan = plan_speeds(points, times, list(range(13)), SpeedSettings(10.0, 30.0, groundspeed_ratio=1.066))
    assert len(plan.commands) == 1
    assert plan.commands[0].airspeed_m_s == pytest.approx(points[-1, 0] / times[-1] / 1.066)


def test_a_step_is_commanded_lead_seconds_early_and_a_clamped_one_says_so():
    points, times = _line([16.0] * 10 + [34.0] * 10)
    plan = plan_speeds(points, times, list(range(21)), SETTINGS)
    step = plan.commands[1]
    # wanted: effect at 20 - 4 s; row 8 lies within snap_m (3 m) of the trigger point, so it triggers, 3 m early
    assert step.needed_at_s == 20.0 and step.trigger_time_s == pytest.approx(16.0 - 3.0 / 16.0)
    assert step.clamped and step.airspeed_m_s == 30.0 and step.wanted_airspeed_m_s == pytest.approx(34.0)
    assert sum(plan.inserted) == 0
    off_row = plan_speeds(points, times, list(range(21)), SpeedSettings(10.0, 30.0, lead_s=5.0))
    assert sum(off_row.inserted) == 1  # effect at 15 s is mid-leg: a trigger waypoint is inserted on it
    assert off_row.commands[1].trigger_time_s == pytest.approx(15.0)
    check = simulate_arrivals(plan, 300.0, 2.0)
    assert check.errors_s[-1] > 2.0  # 30 instead of 34 m/s for 20 s: late by more than a slot
    assert not check.within_one_slot
