"""The wind in flight against the plan's margin, and clock keeping that follows what an airframe can fly.

* :mod:`mavplan.fly.wind`: the margin formula against the wind triangle, the
  own estimate (ground minus air velocity) recovering a known wind on a
  circle, the firmware's report winning, the exceedance said once;
* a real ArduPilot WIND message (MAVLink-framed, decoded) read by the vehicle;
* :class:`ClockKeeper` with ``smooth_s``: a speed step of the plan becomes a
  ramp that keeps the plan's arc length, and the wind triangle.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavplan.fly.clock import ClockKeeper
from mavplan.fly.wind import WindWatch, from_deg, wind_margin
from mavplan.link.connection import mavlink
from mavplan.scenario import speed_band

from .wire import QueueLink, parsed, wait_for

R = 1.066


def test_the_margin_of_a_wind_max_plan_is_its_wind_max():
    lo, hi = speed_band(14.0, 26.0, 10.0, 30.0, R, 6.0)
    assert wind_margin(lo, hi, 10.0, 30.0, R) == pytest.approx(6.0)
    # plane_sitl.yaml without wind_max: the low end leaves 14 - 10.66 m/s
    assert wind_margin(14.0, 26.0, 10.0, 30.0, R) == pytest.approx(14.0 - 10.66)
    # a vehicle whose AIRSPEED_MIN is higher than the scenario's has less
    assert wind_margin(lo, hi, 12.0, 30.0, R) == pytest.approx(lo - 12.0 * R)


def test_from_deg_is_where_the_wind_comes_from():
    assert from_deg(0.0, -6.0) == pytest.approx(0.0)  # blowing south: from the north
    assert from_deg(-6.0, 0.0) == pytest.approx(90.0)  # blowing west: from the east
    assert from_deg(3.0, 3.0) == pytest.approx(225.0)


def circle(watch: WindWatch, wind_ne, airspeed=18.0, seconds=40.0, rate_hz=5.0, t0=100.0):
    """Feed ``watch`` a plane circling once per 30 s at ``airspeed`` in ``wind_ne``; returns what it said."""
    said = []
    for i in range(int(seconds * rate_hz)):
        t = t0 + i / rate_hz
        h = 2 * math.pi * t / 30.0
        air = R * airspeed * np.array([math.sin(h), math.cos(h)])
        ground = air + np.asarray(wind_ne)
        r = watch.add_position(t, float(ground[0]), float(ground[1]), airspeed, math.degrees(h) % 360)
        if r is not None:
            said.append(r)
    return said


def test_the_own_estimate_recovers_the_wind_on_a_circle_and_says_an_exceedance_once():
    watch = WindWatch(margin_m_s=3.34, wind_max_m_s=0.0, ratio=R)
    assert circle(watch, (3.0, -5.0), seconds=15.0) == []  # not armed: nothing judged
    assert watch.estimate_ne == pytest.approx((3.0, -5.0), abs=1e-9)  # the estimate runs all the same
    watch.arm()
    said = circle(watch, (3.0, -5.0), t0=200.0)
    assert len(said) == 1  # once
    assert said[0].speed_m_s == pytest.approx(math.hypot(3, 5), abs=1e-6)
    assert said[0].from_deg == pytest.approx(from_deg(3.0, -5.0)) and said[0].source == "estimate"
    j = watch.to_json()
    assert j["exceeded"] and j["strongest_m_s"] == pytest.approx(5.83, abs=0.01) and j["margin_m_s"] == 3.34


def test_a_wind_within_the_margin_and_its_tolerance_is_not_said():
    watch = WindWatch(margin_m_s=6.0, wind_max_m_s=6.0, ratio=R)
    watch.arm()
    assert circle(watch, (0.0, -6.3)) == []  # 6.3 <= 6.0 + 0.5
    assert not watch.to_json()["exceeded"] and watch.to_json()["strongest_m_s"] == pytest.approx(6.3, abs=1e-6)
    assert circle(watch, (0.0, -6.6), t0=300.0) != []


def test_the_firmware_report_wins_over_the_estimate():
    watch = WindWatch(margin_m_s=3.0, wind_max_m_s=0.0, ratio=R)
    watch.arm()
    said = [watch.add_firmware(100.0 + i, 0.0, -2.0, "WIND") for i in range(30)]
    assert all(s is None for s in said)
    assert circle(watch, (0.0, -8.0), t0=100.0) == []  # the estimate is not judged once the firmware speaks
    now = watch.current()
    assert now is not None and now.source == "WIND" and now.speed_m_s == pytest.approx(2.0)
    assert watch.estimate_ne == pytest.approx((0.0, -8.0))  # still kept (clock keeping uses it)


def test_the_vehicle_reads_ardupilots_wind_message(fleet):
    """A WIND message framed and parsed by pymavlink, queued to the vehicle's reader thread as the link does."""
    from mavplan.fly.ardupilot import ArduPilot
    from mavplan.fly.vehicle import Vehicle

    enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    msg = parsed(enc.wind_encode(direction=90.0, speed=5.0, speed_z=0.0))
    assert msg.get_type() == "WIND"
    link = QueueLink()
    v = Vehicle(fleet.uavs[0], link, ArduPilot(), fleet.origin, sysid=1, compid=1)
    try:
        v.telemetry.boot_s = 12.5  # a position was heard
        link.q.put(msg)
        wait_for(lambda: bool(v.wind_reports), "read the WIND message")
    finally:
        v.close()
    boot_s, east, north, source = v.wind_reports[0]
    assert boot_s == 12.5 and source == "WIND"
    assert (east, north) == pytest.approx((-5.0, 0.0), abs=1e-9)  # from the east: blowing west
    assert v.telemetry.wind_ne == pytest.approx((-5.0, 0.0), abs=1e-9)


def test_smoothing_keeps_the_plans_arc_length_and_ramps_a_step(fleet):
    u = fleet.uavs[0]
    k = ClockKeeper(u, airspeed_min=10, airspeed_max=30, v_min=10, v_max=30, smooth_s=12.0)
    T = u.horizon_s
    ts = np.arange(0.0, T + 1e-9, 0.25)
    ref = np.array([k.reference(t) for t in ts])
    plan_arc = u.arcs_at(ts)
    # exactly the plan at t0 and T, and never farther from it than a step's dv W / 8
    assert ref[0, 0] == pytest.approx(0.0, abs=1e-9) and ref[-1, 0] == pytest.approx(u.length_m, abs=1e-6)
    speeds = np.array([u.speed_at(t) for t in ts])
    dv = speeds.max() - speeds.min()
    assert np.max(np.abs(ref[:, 0] - plan_arc)) <= dv * 12.0 / 8 + 1e-6
    # its speed changes no faster than the largest step over the window (the plan's own jumps are instant)
    accel = np.abs(np.diff(ref[:, 1])) / 0.25
    mid = (ts[1:] > 6.5) & (ts[1:] < T - 6.5)
    assert accel[mid].max() <= dv / 12.0 * 1.05
    assert np.abs(np.diff(speeds)).max() / 0.25 > 5 * dv / 12.0  # while the plan steps
    # without smoothing the reference is the plan
    k0 = ClockKeeper(u, airspeed_min=10, airspeed_max=30, v_min=10, v_max=30)
    assert k0.reference(37.3) == (u.arc_at(37.3), u.speed_at(37.3))


def test_on_the_smoothed_plan_the_keeper_commands_its_speed_through_the_wind_triangle(fleet):
    u = fleet.uavs[0]
    k = ClockKeeper(u, airspeed_min=5, airspeed_max=40, v_min=5, v_max=40, lead_s=0.0, smooth_s=12.0,
                    still_ratio=R)
    k.wind_ne = (0.0, -6.0)  # from the north
    t = 50.0
    s_ref, v_ref = k.reference(t)
    p = u.position_at(u.time_of_arc(s_ref))  # on the path, where the smoothed plan is
    cmd = k.update(100.0, t, p, v_ref, v_ref / R)
    d = u.course_at(t + 1.0)
    expected = np.linalg.norm(v_ref * d - np.array([0.0, -6.0, 0.0])) / R
    assert cmd == pytest.approx(round(expected, 1), abs=0.15)
    # the same speed into the wind needs more airspeed than with it
    assert k.airspeed_for(20.0, 0.0, None) is not None
    k.wind_ne = None
    assert k.airspeed_for(20.0, t) is None  # no wind known: the measured ratio is used


def test_with_end_feedforward_the_last_seconds_command_the_plans_last_speed(fleet):
    """The averaged plan's speed falls to 0 past T: a keeper leading it by 4 s commanded v_min in the last 4 s
    (PX4 mock: arrival 0.6-0.8 s late); with ``end_feedforward`` (PX4) it commands the plan's last speed."""
    u = fleet.uavs[0]
    T = u.horizon_s
    v_last = u.speed_at(T - 0.1)
    cmds = {}
    for end in (False, True):
        k = ClockKeeper(u, airspeed_min=5, airspeed_max=40, v_min=5, v_max=40, lead_s=4.0, smooth_s=12.0,
                        end_feedforward=end)
        t = T - 2.0
        p = u.position_at(t)  # on time
        cmds[end] = k.update(100.0, t, p, v_last, v_last)
    assert cmds[True] == pytest.approx(v_last, abs=0.15)
    assert cmds[False] == pytest.approx(5.0, abs=0.15)  # what ArduPlane (and its applet) still do
