"""The flyability report (mavplan.mission.flyability): turn radius and bank, climb, speed, against airframe limits."""

from __future__ import annotations

import json
import math

import pytest

from mavplan.errors import JobError
from mavplan.mission.flyability import (
    FlyabilityReport,
    VehicleLimits,
    bank_for_radius,
    check_flyability,
    fillet_radius,
    make_leg,
    turn_radius_for_bank,
)

SITL = VehicleLimits(airspeed_min=10.0, airspeed_max=30.0, max_bank_deg=45.0, max_climb_rate=5.0)


def _leg(**kw):
    base = dict(length_m=100.0, ground_speed_m_s=20.0, commanded_airspeed_m_s=20.0, turn_deg=0.0,
                turn_radius_m=math.inf, dz_m=0.0, horizontal_m=100.0, limits=SITL)
    base.update(kw)
    return make_leg("timed", "seq 5 -> 6", **base)


def test_bank_is_atan_v_squared_over_g_r():
    assert bank_for_radius(22.0, 80.0) == pytest.approx(math.degrees(math.atan(22.0**2 / (9.80665 * 80.0))))
    assert bank_for_radius(22.0, 80.0) == pytest.approx(31.7, abs=0.05)
    assert turn_radius_for_bank(22.0, 45.0) == pytest.approx(22.0**2 / 9.80665)
    assert bank_for_radius(22.0, math.inf) == 0.0


def test_fillet_radius_turns_within_half_the_shorter_leg():
    assert fillet_radius(90.0, 100.0, 300.0) == pytest.approx(50.0)
    assert fillet_radius(20.0, 80.0, 80.0) == pytest.approx(40.0 / math.tan(math.radians(10.0)))
    assert fillet_radius(0.0, 10.0, 10.0) == math.inf
    assert fillet_radius(1e-6, 300.0, 300.0) == math.inf  # collinear legs up to rounding: straight


def test_a_leg_within_every_limit_has_no_flags():
    leg = _leg(turn_deg=20.0, turn_radius_m=fillet_radius(20.0, 80.0, 80.0), dz_m=5.0)
    assert not leg.flagged
    assert leg.climb_rate_m_s == pytest.approx(1.0)  # 5 m over 100 m at 20 m/s
    assert leg.climb_deg == pytest.approx(math.degrees(math.atan2(5.0, 100.0)))


def test_each_limit_is_flagged_with_its_numbers():
    assert _leg(ground_speed_m_s=60.0).flags == ("airspeed 60.0 > airspeed_max 30 m/s",)
    assert _leg(ground_speed_m_s=0.0).flags[0] == "airspeed 0.0 < airspeed_min 10 m/s"
    steep = _leg(turn_deg=90.0, turn_radius_m=20.0)
    assert steep.bank_deg == pytest.approx(math.degrees(math.atan(400 / (9.80665 * 20))))
    assert steep.flags[0].startswith("bank 63.9 > max_bank 45 deg (turn 90.0 deg, R 20 m at 20.0 m/s)")
    assert _leg(dz_m=-40.0).flags[0].startswith("climb rate -8.0 beyond +-5 m/s")


def test_the_bank_of_a_turn_is_taken_at_the_faster_leg():
    assert not _leg(turn_deg=30.0, turn_radius_m=60.0).flagged
    assert _leg(turn_deg=30.0, turn_radius_m=60.0, turn_speed_m_s=30.0).flagged


def test_ground_speed_is_converted_to_airspeed_by_the_ratio():
    limits = VehicleLimits(10.0, 30.0, 45.0, 5.0, groundspeed_ratio=1.066)
    leg = make_leg("timed", "x", length_m=100, ground_speed_m_s=31.0, commanded_airspeed_m_s=29.1, turn_deg=0,
                   turn_radius_m=math.inf, dz_m=0, horizontal_m=100, limits=limits)
    assert leg.airspeed_needed_m_s == pytest.approx(31.0 / 1.066) and not leg.flagged


def test_report_renders_serialises_and_strict_raises():
    report = FlyabilityReport("uav1", SITL, [_leg(), _leg(ground_speed_m_s=45.0)])
    assert not report.ok and len(report.flagged_legs) == 1
    text = report.render()
    assert "1 of 2 legs over a limit" in text and "airspeed 45.0 > airspeed_max 30" in text
    json.dumps(report.to_json())  # inf radii become null
    assert report.to_json()["legs"][0]["turn_radius_m"] is None
    assert report.summary()["airspeed_needed_max_m_s"] == 45.0
    assert check_flyability(report) is report
    with pytest.raises(JobError, match="uav1: 1 legs over the airframe's limits: seq 5 -> 6: airspeed 45.0"):
        check_flyability(report, strict=True)
    assert report.rich_table().row_count == 2
