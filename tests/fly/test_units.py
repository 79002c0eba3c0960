"""The pure parts of ``mavplan fly``: plan clock, boot clock, hold tracking, start choice, clock law, safety, analysis."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavplan.fly.analysis import crossing_time, evaluate_fleet, evaluate_uav
from mavplan.fly.ardupilot import ArduPilot
from mavplan.fly.clock import ClockKeeper, RatioEstimator
from mavplan.fly.preflight import looks_booting
from mavplan.fly.safety import closest_approach, link_alarm, separation_alarm
from mavplan.fly.sync import HoldTracker
from mavplan.fly.vehicle import BootClock


def test_plan_clock_puts_waypoint_n_at_n_dt_and_locate_inverts_it(fleet):
    u = fleet.uavs[0]
    for n in (0, 7, len(u.trajectory) - 1):
        assert np.allclose(u.position_at(n * u.slot_s), u.trajectory[n])
    t = 37.3
    p = u.position_at(t)
    s, dist = u.locate(p, t)
    assert dist == pytest.approx(0.0, abs=1e-6)
    assert s == pytest.approx(u.arc_at(t), abs=1e-6)
    assert u.time_of_arc(s) == pytest.approx(t, abs=1e-6)
    # 20 m to the side of a segment (horizontal normal to it): 20 m cross-track, same arc length
    d = u.course_at(t)
    side = np.array([-d[1], d[0], 0.0]) / math.hypot(d[0], d[1])
    s2, dist2 = u.locate(p + 20 * side, t)
    assert dist2 == pytest.approx(20.0, rel=0.05)


def test_boot_clock_recovers_speedup_and_offset_despite_latency():
    rng = np.random.default_rng(1)
    clock = BootClock(window_s=30.0)
    for i in range(400):
        wall = 100.0 + i * 0.05
        boot = 5.0 * (wall - 100.0) + 42.0
        clock.add(wall + rng.uniform(0.0, 0.02), boot)  # arrives up to 20 ms late
    assert clock.rate == pytest.approx(5.0, rel=0.01)
    # boot time now is known to within the latency (x rate) at most
    assert abs(clock.boot_at(110.0) - (5.0 * 10.0 + 42.0)) < 0.02 * 5.0 + 0.05
    assert clock.wall_at(clock.boot_at(123.0)) == pytest.approx(123.0)


def _paced_clock(rate_at, seconds: float = 20.0, hz: float = 10.0, jitter_s: float = 0.02) -> BootClock:
    """A BootClock fed ``seconds`` of reports at ``hz`` (wall), the vehicle's pace ``rate_at(wall)``,
    each report up to ``jitter_s`` late."""
    rng = np.random.default_rng(7)
    clock, boot = BootClock(), 10.0
    for i in range(int(seconds * hz)):
        wall = 500.0 + i / hz
        boot += rate_at(wall) / hz
        clock.add(wall + rng.uniform(0.0, jitter_s), boot)
    return clock


def test_boot_clock_follows_a_simulator_that_slows_down_within_seconds():
    # PX4 SIH at factor 3 on a loaded 2-core machine: 2.9 vehicle s per wall s, then 1.5 from wall 510
    rng = np.random.default_rng(3)
    clock, boot = BootClock(), 10.0
    errors = {}
    for i in range(200):  # 20 wall s at 10 Hz, each report up to 20 ms late
        wall = 500.0 + i / 10.0
        boot += (2.9 if wall < 510.0 else 1.5) / 10.0
        clock.add(wall + rng.uniform(0.0, 0.02), boot)
        if wall >= 510.0:
            errors[round(wall - 510.0, 1)] = clock.boot_at(wall) - boot
    # within a latency (x rate) once the rate window (6 s) is past the change; before that, at most the
    # pace's fall over the offset window (1 s): the line keeps the older rate through the newest reports
    assert max(abs(e) for t, e in errors.items() if t >= 6.5) < 0.02 * 2.9 + 0.05
    assert max(abs(e) for t, e in errors.items()) < (2.9 - 1.5) * 1.0 + 0.1
    assert clock.rate == pytest.approx(1.5, rel=0.01)
    # the former 20-s fit through its highest residual: about 7 vehicle s ahead of the clock 10 s after
    former = BootClock(rate_window_s=20.0, offset_window_s=20.0)
    boot = 10.0
    for i in range(200):
        wall = 500.0 + i / 10.0
        boot += (2.9 if wall < 510.0 else 1.5) / 10.0
        former.add(wall, boot)
    assert former.boot_at(wall) - boot > 5.0


def test_boot_clock_pace_is_steady_for_a_clock_that_keeps_its_speed_up():
    change = _paced_clock(lambda w: 4.0).pace_change()
    assert change is not None and abs(change) < 0.01


def test_boot_clock_pace_change_shows_a_simulator_catching_up_with_its_speed_up():
    # PX4 SIH at factor 4 beside an ArduPlane: 2.9 -> 3.8 vehicle s per wall s over 20 wall s
    change = _paced_clock(lambda w: 2.9 + 0.9 * (w - 500.0) / 20.0).pace_change()
    # the halves' mean paces, 3.125 and 3.575: well over the start's 5 % (CLOCK_STEADY_TOLERANCE)
    assert change is not None and change == pytest.approx(3.575 / 3.125 - 1.0, abs=0.02)
    slowing = _paced_clock(lambda w: 4.0 if w < 510.0 else 3.0).pace_change()
    assert slowing is not None and slowing == pytest.approx(3.0 / 4.0 - 1.0, abs=0.03)


def test_boot_clock_pace_change_needs_both_halves_of_its_window():
    assert _paced_clock(lambda w: 4.0, seconds=0.8).pace_change() is None
    assert BootClock().pace_change() is None


def test_hold_tracker_measures_a_clockwise_circle_and_predicts_its_passes():
    c = np.array([100.0, -50.0, 120.0])
    r, w = 90.0, -0.25  # rad/s, clockwise
    tr = HoldTracker(c)
    for i in range(200):
        t = i * 0.2
        a = 1.0 + w * t
        tr.add(t, c + [r * math.cos(a), r * math.sin(a), 0.0])
    assert tr.omega == pytest.approx(w, rel=1e-6)
    assert tr.radius == pytest.approx(r)
    passes = tr.passes(release_angle=0.3, count=3)
    t_last = 199 * 0.2
    for p in passes:
        ang = 1.0 + w * p
        assert math.cos(ang - 0.3) == pytest.approx(1.0, abs=1e-9)
        assert p >= t_last
    assert passes[1] - passes[0] == pytest.approx(2 * math.pi / abs(w))


def test_clock_keeper_commands_the_plan_speed_on_time_and_more_when_behind(fleet):
    u = fleet.uavs[0]
    k = ClockKeeper(u, airspeed_min=10, airspeed_max=30, v_min=14, v_max=26, tau_s=6.0, lead_s=0.0,
                    ratio=RatioEstimator())
    t = 60.0
    k.ratio.value = 1.05
    on_time = k.update(100.0, t, u.position_at(t), 20.0, 20.0 / 1.05)
    assert k.state.along_error_m == pytest.approx(0.0, abs=1e-6)
    assert on_time == pytest.approx(round(float(np.clip(u.speed_at(t), 14, 26)) / k.ratio.value, 1), abs=0.11)
    behind_pos = u.position_at(t - 2.0)  # 2 s behind the plan
    k2 = ClockKeeper(u, airspeed_min=10, airspeed_max=30, v_min=14, v_max=26, tau_s=6.0, lead_s=0.0)
    k2.ratio.value = 1.05
    cmd = k2.update(100.0, t, behind_pos, 20.0, 20.0 / 1.05)
    assert k2.state.along_error_m > 0 and k2.state.clock_error_s > 1.0
    assert cmd is not None and on_time is not None and cmd > on_time or cmd == round(26 / 1.05, 1)
    k3 = ClockKeeper(u, airspeed_min=10, airspeed_max=22, v_min=14, v_max=40, tau_s=1.0, lead_s=0.0)
    k3.ratio.value = 1.0
    assert k3.update(100.0, t, u.position_at(t - 20.0), 20.0, 20.0) == 22.0  # clipped to the vehicle's limit


def test_ratio_estimator_follows_ground_over_air_speed():
    r = RatioEstimator(tau_s=2.0)
    for i in range(200):
        r.add(i * 0.2, 21.3, 20.0)
    assert r.value == pytest.approx(21.3 / 20.0, rel=1e-6)


def test_safety_alarms_now_and_ahead_and_on_silence():
    d, t = closest_approach([0, 0, 0], [10, 0, 0], [100, 5, 0], [-10, 0, 0], 10.0)
    assert t == pytest.approx(5.0) and d == pytest.approx(5.0)
    assert separation_alarm("a", [0, 0, 0], [0, 0, 0], "b", [50, 0, 0], [0, 0, 0], 60.0, 5.0) is not None
    ahead = separation_alarm("a", [0, 0, 0], [20, 0, 0], "b", [250, 0, 0], [-20, 0, 0], 60.0, 5.0)
    assert ahead is not None and "would be" in ahead.reason
    assert separation_alarm("a", [0, 0, 0], [20, 0, 0], "b", [250, 0, 0], [-20, 0, 0], 60.0, 3.0) is None
    assert link_alarm("a", 6.0, 5.0) is not None and link_alarm("a", 4.0, 5.0) is None


def test_evaluation_of_the_plan_itself_is_exact_and_a_late_track_is_late(fleet):
    tracks = {}
    for u in fleet.uavs:
        t = np.arange(-20.0, u.horizon_s + 20.0, 0.2)
        first = u.trajectory[0] + (u.trajectory[0] - u.trajectory[1]) / u.slot_s * np.clip(-t, 0, None)[:, None]
        last = u.trajectory[-1] + (u.trajectory[-1] - u.trajectory[-2]) / u.slot_s * np.clip(t - u.horizon_s, 0, None)[:, None]
        pos = np.array([u.position_at(tt) for tt in t])
        pos[t < 0] = first[t < 0]
        pos[t > u.horizon_s] = last[t > u.horizon_s]  # flown on past both ends, as a UAV does
        tracks[u.name] = (t, pos)
    ev = evaluate_fleet(fleet, tracks)
    for r in ev["uavs"].values():
        assert r["cross_track_m"]["max"] == pytest.approx(0.0, abs=1e-6)
        assert r["clock_error_m"]["max"] == pytest.approx(0.0, abs=1e-6)
        assert r["start_pass_s"] == pytest.approx(0.0, abs=1e-6)
    assert ev["throughput_realized_bits_per_hz"] == pytest.approx(ev["throughput_planned_bits_per_hz"], rel=1e-9)
    assert ev["start_spread_s"] == pytest.approx(0.0, abs=1e-6)
    u = fleet.uavs[0]
    t, pos = tracks[u.name]
    late = evaluate_uav(u, t + 1.5, pos)  # the same track 1.5 s later
    assert late["arrival_error_s"] == pytest.approx(1.5, abs=1e-6)
    assert late["start_pass_s"] == pytest.approx(1.5, abs=1e-6)
    assert crossing_time(t, pos, pos[0] + [1e6, 0, 0], [1, 0, 0]) is None


def test_the_arrival_is_the_finish_crossing_after_the_start_nearest_t(fleet):
    """Campaign flight ap-2510-3: a UAV crossed its finish's plane near q_N long before its start (its climb-out
    from a shared home), and the first crossing judged it 468.8 s early; fly, from the release on, said -0.1 s."""
    u = fleet.uavs[0]
    T = u.horizon_s
    t = np.arange(-20.0, T + 20.0, 0.2)
    pos = np.array([u.position_at(min(max(tt, 0.0), T)) for tt in t])
    pos[t < 0] = u.trajectory[0] + (u.trajectory[0] - u.trajectory[1]) / u.slot_s * (-t[t < 0])[:, None]  # the lead-in
    pos[t > T] = u.trajectory[-1] + (u.trajectory[-1] - u.trajectory[-2]) / u.slot_s * (t[t > T] - T)[:, None]
    course = (u.trajectory[-1] - u.trajectory[-2]) / np.linalg.norm((u.trajectory[-1] - u.trajectory[-2])[:2])
    early_t = np.arange(-480.0, -460.0, 0.2)  # a pass through q_N on the finish's course, 470 s before t = 0
    early = u.trajectory[-1] + course * ((early_t + 470.0) * 20.0)[:, None]
    r = evaluate_uav(u, np.concatenate([early_t, t + 0.7]), np.concatenate([early, pos]))
    assert r["arrival_error_s"] == pytest.approx(0.7, abs=0.05)
    assert r["start_pass_s"] == pytest.approx(0.7, abs=0.05)


def test_ardupilot_refuses_a_mission_whose_speeds_the_vehicle_would_refuse(fleet):
    u = fleet.uavs[0]
    ap = ArduPilot()
    vs = fleet.scenario.vehicle
    good = ap.judge_parameters({"AIRSPEED_MIN": 10, "AIRSPEED_MAX": 30, "ROLL_LIMIT_DEG": 65}, u.mission, vs)
    assert good.problems == [] and good.limits is not None and good.limits.airspeed_max == 30
    bad = ap.judge_parameters({"AIRSPEED_MIN": 10, "AIRSPEED_MAX": 20, "ROLL_LIMIT_DEG": 30}, u.mission, vs)
    assert any("AIRSPEED_MAX" in p for p in bad.problems) and any("ROLL_LIMIT_DEG" in p for p in bad.problems)
    assert ap.mode_name(10, 1) == "AUTO" and ap.set_mode("LOITER").params[1] == 12
    slow = ap.judge_parameters({"AIRSPEED_MIN": 10, "AIRSPEED_MAX": 30, "NAVL1_PERIOD": 15}, u.mission, vs)
    assert slow.problems == [] and any("--tune-guidance" in n for n in slow.notes)  # advice, never a refusal
    assert not any("NAVL1_PERIOD" in n for n in ap.judge_parameters({"AIRSPEED_MIN": 10, "AIRSPEED_MAX": 30, "NAVL1_PERIOD": 9},
                                                                      u.mission, vs).notes)


def test_an_early_no_space_is_booting_a_late_one_is_not():
    assert looks_booting("mission upload: MAV_MISSION_NO_SPACE", None, 5.0)
    assert not looks_booting("mission upload: MAV_MISSION_NO_SPACE", None, 600.0)
    assert looks_booting("anything", 1, 600.0)  # MAV_STATE_BOOT


def test_lead_in_clock_covers_the_distance_and_ends_at_the_plan_speed(fleet):
    u = fleet.uavs[0]
    k = ClockKeeper(u, airspeed_min=10, airspeed_max=30, v_min=10, v_max=30)
    k.set_lead_in(-30.0, 560.0)
    remaining, speed = k._lead_remaining(-30.0)
    assert remaining == pytest.approx(560.0)
    assert k._lead_remaining(0.0) == pytest.approx((0.0, u.speed_at(0.0)))
    # distance is the integral of speed
    ts = np.linspace(-30.0, 0.0, 3001)
    v = np.array([k._lead_remaining(t)[1] for t in ts])
    assert float(np.sum((v[1:] + v[:-1]) / 2 * np.diff(ts))) == pytest.approx(560.0, rel=1e-4)
