"""mavplan_clock.lua under lupa on a scripted ArduPlane (tests/fly/onboard/conftest.py): table, trim, release, take-over."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavplan.fly.clock import ClockKeeper, RatioEstimator
from mavplan.fly.onboard.table import keeper_settings, table_text

RATIO = 1.066  # the SITL's ground/air speed ratio in still air


def _fly_plan(a, u, t0_boot: float, *, behind_s: float = 0.0, seconds: float = 10.0, seen: bool | None = None):
    """Tick the applet for ``seconds`` with the UAV on its planned track ``behind_s`` late; ``seen``: GCS heartbeats."""
    h = a.host
    for _ in range(int(seconds * 10)):
        t = h.now_ms / 1000.0 + 0.1 - t0_boot
        p = u.position_at(t - behind_s)
        v = u.speed_at(t - behind_s) * u.course_at(t - behind_s)
        h.enu, h.vel_enu, h.air = p, v, float(np.linalg.norm(v)) / RATIO
        if seen:
            h.gcs_seen_ms = h.now_ms
        a.tick()


def _timed(make_applet, fleet, mode=1, **params):
    u = fleet.uavs[0]
    a = make_applet(0, ENABLE=1, MODE=mode, **params)
    t0_boot = 200.0
    a.host.now_ms = int((t0_boot + 40.0) * 1000)  # 40 s into the timed part
    a.host.params.update(a.host.boot_of_plan_time(t0_boot))
    a.host.nav = u.mission.release.release_seq + 3
    return a, u, t0_boot


def test_applet_creates_its_parameters_and_says_it_is_ready(make_applet, fleet):
    a = make_applet(0)
    names = {"MVP_ENABLE": 0, "MVP_MODE": 0, "MVP_T0_WK": 0, "MVP_T0_S": 0, "MVP_T0_MS": 0, "MVP_REL_S": 0, "MVP_GCS_S": 5}
    assert {k: a.host.params[k] for k in names} == names
    a.tick()
    assert not a.host.texts  # disabled: silent
    a.host.params["MVP_ENABLE"] = 1
    for _ in range(40):  # the chunk asks for its first update after 1 s, then every 100 ms; loading takes ~1.3 s
        a.tick()
    n = len(fleet.uavs[0].trajectory)
    assert any(t.startswith(f"MVP: v1: uav1, {n} rows, T 160 s") for t in a.host.texts), a.host.texts
    assert all(len(t) <= 50 for t in a.host.texts)  # what one STATUSTEXT carries
    assert a.host.named["MVP_ST"][-1][1] == a.M.ST.WAIT  # no t0 yet


@pytest.mark.parametrize("table, why", [("", "empty table"), ("mavplan-clock 1\nuav x\n", "cut short"),
                                         ("mavplan-clock 2\n", "not a mavplan-clock 1 table")])
def test_applet_refuses_a_bad_table_and_says_why(make_applet, table, why):
    a = make_applet(0, table=table, ENABLE=1)
    for _ in range(25):
        a.tick()
    assert any("not running" in t and why in t for t in a.host.texts), a.host.texts
    assert a.host.named["MVP_ST"][-1][1] == a.M.ST.FAILED
    assert not a.host.commands and not a.host.set_currents


def test_applet_table_without_a_table_file(fleet, make_applet):
    a = make_applet(0, ENABLE=1)
    a.host.files.clear()
    for _ in range(11):
        a.tick()
    assert any("no scripts/mavplan_clock.txt" in t for t in a.host.texts), a.host.texts


def test_applet_trims_airspeed_as_the_ground_keeper_does(make_applet, fleet):
    """Late by 2 s, then early by 2 s: the applet's commands follow the ground keeper's for the same track."""
    a, u, t0_boot = _timed(make_applet, fleet)
    s = keeper_settings(fleet, u)
    ground = ClockKeeper(u, airspeed_min=10.0, airspeed_max=30.0, v_min=s.v_min, v_max=s.v_max, lead_s=s.lead_s,
                         smooth_s=s.smooth_s, still_ratio=s.still_ratio, ratio=RatioEstimator(tau_s=10.0))
    ground.wind_ne = (0.0, 0.0)
    on_time = None
    for behind_s in (0.0, 2.0, -2.0):
        sent_ground = []
        h = a.host
        for _ in range(60):
            t = h.now_ms / 1000.0 + 0.1 - t0_boot
            p = u.position_at(t - behind_s)
            v = u.speed_at(t - behind_s) * u.course_at(t - behind_s)
            h.enu, h.vel_enu, h.air = p, v, float(np.linalg.norm(v)) / RATIO
            a.tick()
            cmd = ground.update(h.now_ms / 1000.0, t, p, float(np.linalg.norm(v)), h.air)
            if cmd is not None:
                sent_ground.append(cmd)
        applet_cmd = h.commands[-1][2]
        assert h.commands[-1][1] == 178  # MAV_CMD_DO_CHANGE_SPEED
        assert applet_cmd == pytest.approx(sent_ground[-1], abs=0.35), (behind_s, h.commands[-5:], sent_ground[-5:])
        assert abs(h.named["MVP_ERR"][-1][1] - ground.state.along_error_m) < 1.0
        if behind_s == 0.0:
            on_time = applet_cmd
        elif behind_s > 0:
            assert applet_cmd > on_time + 1.0 and h.named["MVP_ERR"][-1][1] > 20  # behind: faster
        else:
            assert applet_cmd < on_time - 1.0 and h.named["MVP_ERR"][-1][1] < -20  # ahead: slower
    assert h.named["MVP_ST"][-1][1] == a.M.ST.TIMED
    assert h.named["MVP_CMD"][-1][1] == pytest.approx(h.commands[-1][2])


def _hold(a, u, *, t0_boot: float, start_boot: float, radius: float = 95.0, speed: float = 21.3, until_boot: float,
          tick_ms: int = 100, height_off=lambda boot_s: 0.0):
    """Circle the hold clockwise at ``radius`` (m) and ``speed`` (m/s) until released or ``until_boot``.

    ``tick_ms``: vehicle time between two runs of the script (100 ms as it asks; more on a busy simulator);
    ``height_off(boot_s)``: the height flown off the hold's (m).
    """
    h = a.host
    rel = u.mission.release
    c = rel.hold_centre_enu
    omega = -speed / radius
    h.nav = rel.hold_seq
    h.now_ms = int(start_boot * 1000)
    h.params.update(h.boot_of_plan_time(t0_boot))
    theta0 = math.atan2(*(rel.release_point_enu - c)[1::-1]) + 2.0  # start 2 rad (about 9 s) before the release point
    while not h.set_currents and h.now_ms < until_boot * 1000:
        th = theta0 + omega * ((h.now_ms + tick_ms) / 1000.0 - start_boot)  # where it is when the script runs
        h.enu = np.array([c[0] + radius * math.cos(th), c[1] + radius * math.sin(th), c[2] + height_off(h.now_ms / 1000.0)])
        h.vel_enu = speed * np.array([math.sin(th), -math.cos(th), 0.0])
        h.air = speed / RATIO
        a.tick(tick_ms)
    return theta0, omega


def _passes(u, theta0: float, omega: float, start_boot: float) -> list[float]:
    """Boot times of the release point's passes on _hold's circle."""
    rel = u.mission.release
    theta_r = math.atan2(*(rel.release_point_enu - rel.hold_centre_enu)[1::-1])
    first = start_boot + ((theta0 - theta_r) % (2 * math.pi)) / abs(omega)
    return [first + k * 2 * math.pi / abs(omega) for k in range(12)]


def _lead_in_m(u, radius: float = 95.0) -> float:
    rel = u.mission.release
    theta_r = math.atan2(*(rel.release_point_enu - rel.hold_centre_enu)[1::-1])
    p_rel = rel.hold_centre_enu + radius * np.array([math.cos(theta_r), math.sin(theta_r), 0.0])
    return float(np.linalg.norm(rel.lead_in_start_enu - p_rel)) + rel.lead_in_m


@pytest.mark.parametrize("v_lead", [17.0, 20.0, 24.0])
def test_applet_releases_at_its_latest_feasible_pass_for_t0(make_applet, fleet, v_lead):
    """t0 as the ground chooses it (a pass 5 circles on, flown at v_lead): that pass is the latest feasible one."""
    u = fleet.uavs[0]
    rel = u.mission.release
    a = make_applet(0, ENABLE=1, MODE=1)
    theta0 = math.atan2(*(rel.release_point_enu - rel.hold_centre_enu)[1::-1]) + 2.0
    omega = -21.3 / 95.0
    t0_boot = _passes(u, theta0, omega, 100.0)[5] + _lead_in_m(u) / v_lead
    _hold(a, u, t0_boot=t0_boot, start_boot=100.0, until_boot=t0_boot)
    h = a.host
    assert h.set_currents and h.set_currents[0][1] == rel.release_seq, h.texts
    t_rel = h.set_currents[0][0] / 1000.0
    period = 2 * math.pi / abs(omega)
    # released about 1 s before the release point (the firmware's reaction)
    th = theta0 + omega * (t_rel - 100.0)
    theta_r = math.atan2(*(rel.release_point_enu - rel.hold_centre_enu)[1::-1])
    ahead_s = (((theta_r - th) * -1) % (2 * math.pi)) / abs(omega)
    assert 0.0 <= ahead_s <= 1.2, ahead_s
    p_rel = rel.hold_centre_enu + 95.0 * np.array([math.cos(theta_r), math.sin(theta_r), 0.0])
    d = float(np.linalg.norm(rel.lead_in_start_enu - p_rel)) + rel.lead_in_m
    v = d / (t0_boot - t_rel - ahead_s)
    v_hi = min(fleet.scenario.limits.v_max, 30.0 * RATIO) - 1.5
    v_lo = max(fleet.scenario.limits.v_min, 10.0 * RATIO) + 1.5
    assert v_lo <= v <= v_hi, v
    left_next = t0_boot - t_rel - ahead_s - period
    assert left_next <= 0 or d / left_next > v_hi  # the next pass would be too late: this was the latest
    assert t_rel + ahead_s == pytest.approx(_passes(u, theta0, omega, 100.0)[5], abs=0.2)
    assert any(t.startswith("MVP: release at t") for t in h.texts), h.texts
    # then the lead-in: the applet keeps the clock toward q0 at t0
    h.nav = rel.release_seq
    for _ in range(30):
        h.enu = h.enu + h.vel_enu * 0.1
        a.tick()
    assert h.named["MVP_ST"][-1][1] == a.M.ST.LEAD_IN and h.commands


def test_applet_releases_at_the_planned_release_instant(make_applet, fleet):
    """MVP_REL_S: the pass nearest the ground's planned release (here one circle earlier than the latest)."""
    u = fleet.uavs[0]
    a = make_applet(0, ENABLE=1, MODE=1)
    t0_boot = 400.0
    _theta0, omega = _hold(a, u, t0_boot=t0_boot, start_boot=100.0, until_boot=t0_boot)
    latest = a.host.set_currents[0][0] / 1000.0
    period = 2 * math.pi / abs(omega)
    b = make_applet(0, ENABLE=1, MODE=1, REL_S=latest - period - t0_boot)
    _hold(b, u, t0_boot=t0_boot, start_boot=100.0, until_boot=t0_boot)
    assert b.host.set_currents[0][0] / 1000.0 == pytest.approx(latest - period, abs=1.0)


@pytest.mark.parametrize("tick_ms", [1500, 2500])
def test_applet_releases_at_its_pass_even_when_its_runs_skip_the_release_window(make_applet, fleet, tick_ms):
    """A busy simulator runs the script less often than its 1-s release window: the pass is judged all the same.

    Seen in ArduPlane SITL under load: no run fell inside the window of the planned pass, and the hold was
    released one circle (20 s) late.  Now a pass flown past between two runs releases at the next run.
    """
    u = fleet.uavs[0]
    t0_boot = 400.0
    a = make_applet(0, ENABLE=1, MODE=1)
    theta0, omega = _hold(a, u, t0_boot=t0_boot, start_boot=100.0, until_boot=t0_boot)
    planned = a.host.set_currents[0][0] / 1000.0  # about 1 s before the pass it takes when it runs every 100 ms
    the_pass = min(_passes(u, theta0, omega, 100.0), key=lambda p: abs(p - planned - 1.0))
    b = make_applet(0, ENABLE=1, MODE=1, REL_S=the_pass - t0_boot)
    _hold(b, u, t0_boot=t0_boot, start_boot=100.0, until_boot=t0_boot, tick_ms=tick_ms)
    assert b.host.set_currents, b.host.texts
    released = b.host.set_currents[0][0] / 1000.0
    # at that pass: up to 1 s before it (the window), or at the first run after it (never a circle late)
    assert the_pass - 1.1 <= released <= the_pass + tick_ms / 1000.0 + 0.1, (the_pass, released, b.host.texts[-4:])
    assert any(t.startswith("MVP: release at t") for t in b.host.texts), b.host.texts


def test_applet_in_standby_neither_releases_nor_commands(make_applet, fleet):
    u = fleet.uavs[0]
    a = make_applet(0, ENABLE=1, MODE=0)
    _hold(a, u, t0_boot=400.0, start_boot=100.0, until_boot=300.0)
    assert not a.host.set_currents and not a.host.commands
    b, u, t0_boot = _timed(make_applet, fleet, mode=0)
    _fly_plan(b, u, t0_boot, behind_s=3.0, seconds=5.0)
    assert not b.host.commands and b.host.named["MVP_ERR"][-1][1] > 30  # it measures all the same
    assert b.host.named["MVP_CMD"][-1][1] == 0


def test_backup_applet_takes_over_when_the_ground_is_silent_and_hands_back(make_applet, fleet):
    a, u, t0_boot = _timed(make_applet, fleet, mode=2, GCS_S=4)
    h = a.host
    _fly_plan(a, u, t0_boot, behind_s=2.0, seconds=6.0, seen=True)
    assert not h.commands and h.named["MVP_CMD"][-1][1] == 0  # the ground keeps the clock
    _fly_plan(a, u, t0_boot, behind_s=2.0, seconds=3.0, seen=False)
    assert not h.commands  # silent for 3 s < MVP_GCS_S
    silent_from = h.now_ms
    _fly_plan(a, u, t0_boot, behind_s=2.0, seconds=3.0, seen=False)
    assert h.commands and 900 <= h.commands[0][0] - silent_from <= 1200  # 4 s after the last heartbeat
    assert "MVP: ground silent: keeping the clock on board" in h.texts
    assert h.named["MVP_CMD"][-1][1] > 0
    n = len(h.commands)
    _fly_plan(a, u, t0_boot, behind_s=2.0, seconds=3.0, seen=True)
    assert len(h.commands) <= n + 1 and "MVP: ground heard again: watching" in h.texts
    assert h.named["MVP_CMD"][-1][1] == 0


def test_applet_sends_the_end_speed_and_is_done_after_T(make_applet, fleet):
    a, u, t0_boot = _timed(make_applet, fleet)
    a.host.now_ms = int((t0_boot + u.horizon_s - 2.0) * 1000)
    _fly_plan(a, u, t0_boot, seconds=3.0)
    a.host.nav = u.mission.timed_seqs[-1] + 1
    _fly_plan(a, u, t0_boot, seconds=1.0)
    end = [it.param2 for it in u.mission.plan.mission if it.command == 178][-1]
    assert a.host.commands[-1][2] == pytest.approx(end)
    assert a.host.named["MVP_ST"][-1][1] == a.M.ST.DONE
    n = len(a.host.commands)
    _fly_plan(a, u, t0_boot, seconds=2.0)
    assert len(a.host.commands) == n  # done: no more commands


def test_table_names_every_timed_item_and_row(fleet):
    u = fleet.uavs[1]
    text = table_text(fleet, u)
    lines = text.splitlines()
    assert lines[0] == "mavplan-clock 1" and lines[-1] == "end" and "uav uav2" in lines
    assert sum(1 for ln in lines if ln.startswith("p ")) == len(u.trajectory)
    items = [ln.split() for ln in lines if ln.startswith("item ")]
    assert [int(i[1]) for i in items] == list(u.mission.timed_seqs)
    assert float(items[0][2]) == 0.0 and float(items[-1][2]) == pytest.approx(u.horizon_s)


def test_plan_writes_the_tables_with_the_settings_fly_gives_the_ground_keeper(fleet, plane_sitl_dir):
    from mavplan.fly.onboard.table import arduplane_keeper_settings

    for u in fleet.uavs:
        assert arduplane_keeper_settings(fleet.scenario) == keeper_settings(fleet, u)
        # the plan's and fly's builds may simplify the timed waypoints differently (export's tolerance);
        # the trajectory, the hold and the lead-in are the same
        def kept(text: str) -> list[str]:
            return [ln for ln in text.splitlines() if ln.split()[0] not in ("item", "last_timed")]

        assert kept((plane_sitl_dir / f"{u.name}.clock.txt").read_text()) == kept(table_text(fleet, u))


@pytest.mark.parametrize("t_pass, rel_s, expect", [
    (-60.0, 0.0, "wait"),    # 560 m in 60 s: 9.3 m/s, too slow; the next pass (32 s: 17.5 m/s) fits
    (-32.0, 0.0, "now"),     # 17.5 m/s fits, the next pass (4 s) would not: the latest feasible one
    (-40.0, 0.0, "now"),     # 14 m/s, 10 % below 15.5, beats the next pass's 47 m/s (90 % above 24.5)
    (-58.0, 0.0, "wait"),    # 9.7 m/s; the next (30 s: 18.7 m/s) fits
    (-45.0, 0.0, "now"),     # 12.4 m/s (20 % slow) beats the next pass's 33 m/s (35 % fast)
    (-10.0, 0.0, "now"),     # 56 m/s: late already, go
    (5.0, 0.0, "now"),       # past t0
    (-60.0, -40.0, "wait"),  # MVP_REL_S -40: not before -54
    (-50.0, -40.0, "now"),
])
def test_release_decision(make_applet, t_pass, rel_s, expect):
    a = make_applet(0)
    assert a.M.release_decision(t_pass, 560.0, 28.0, 15.5, 24.5, rel_s) == expect


def test_applet_releases_at_its_pass_when_the_height_sags_off_the_hold_before_it(make_applet, fleet):
    """A hold airspeed step sags the height by more than the hold's 10 m for a few seconds (TECS trading
    height for speed; gusts): the measured hold survives it and the planned pass is taken.

    Seen in ArduPlane SITL in 5 m/s wind: the applet dropped its measured hold at the excursion, had too little
    of a circle measured again by the planned pass, and released one circle late (start spread about 17 s).
    """
    u = fleet.uavs[0]
    t0_boot = 400.0
    a = make_applet(0, ENABLE=1, MODE=1)
    theta0, omega = _hold(a, u, t0_boot=t0_boot, start_boot=100.0, until_boot=t0_boot)
    planned = a.host.set_currents[0][0] / 1000.0
    the_pass = min(_passes(u, theta0, omega, 100.0), key=lambda p: abs(p - planned - 1.0))
    sag = lambda boot_s: -16.0 if the_pass - 12.0 <= boot_s <= the_pass - 6.0 else 0.0  # noqa: E731
    b = make_applet(0, ENABLE=1, MODE=1, REL_S=the_pass - t0_boot)
    _hold(b, u, t0_boot=t0_boot, start_boot=100.0, until_boot=t0_boot, height_off=sag)
    assert b.host.set_currents, b.host.texts
    released = b.host.set_currents[0][0] / 1000.0
    assert the_pass - 1.1 <= released <= the_pass + 0.2, (the_pass, released, b.host.texts[-4:])
