"""``mavplan fly`` end to end against the mock vehicle's kinematic fixed wing, over real UDP.

The mock (mavplan.link.mock_vehicle, ``fly=True``) flies its mission with a
kinematic model at a speed-up, speaks MAVLink like ArduPlane SITL (arming
refused for its first seconds, NO_SPACE before its storage is up, modes,
DO_CHANGE_SPEED, DO_SET_MISSION_CURRENT, streams), and has its own boot clock
per vehicle (``boot_offset_s``), so the fleet clock is exercised too.  Bounds
are loose (a kinematic model, a loaded machine): what is asserted is that
the flight completes, starts together and stays on the plan's clock to tens
of metres; bench/fly_bench.py measures the real simulator.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time
from dataclasses import replace

import pytest

from mavplan.errors import JobError
from mavplan.fly.flight import Flight, FlyOptions
from mavplan.fly.plan import load_fleet_plan
from mavplan.link.connection import mavlink, mavutil
from mavplan.link.mock_vehicle import MockFleet, MockVehicleConfig, Rejection

SPEEDUP = 20.0
# The flight judged on its start and clock runs slower: the ground station's scheduling delays (wall
# seconds on a busy machine) reach the vehicles' clocks multiplied by the speed-up (at 20x, 0.16 s of
# wall delay made a 3.2 s start spread on a 2-core machine at load 6).
JUDGED_SPEEDUP = 10.0


def _configs(speedup: float = SPEEDUP, **kw):
    return [MockVehicleConfig(sysid=i, fly=True, speedup=speedup, boot_offset_s=37.0 * i, **kw) for i in (1, 2)]


def _as_a_background_script_starts_it() -> None:
    """A non-interactive shell starts background jobs with SIGINT ignored; `mavplan fly` must still hear it."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _fly(plane_sitl_dir, out, fleet, *extra):
    args = [sys.executable, "-m", "mavplan", "fly", str(plane_sitl_dir), "--link", f"uav1={fleet.urls[0]}",
            "--link", f"uav2={fleet.urls[1]}", "--no-live", "-o", str(out), *extra]
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            preexec_fn=_as_a_background_script_starts_it)


@pytest.mark.timeout(360)
def test_two_mock_planes_fly_the_plan_together_and_record_it(plane_sitl_dir, tmp_path):
    out = tmp_path / "flight"
    with MockFleet(_configs(JUDGED_SPEEDUP)) as fleet:
        proc = _fly(plane_sitl_dir, out, fleet)
        stdout, _ = proc.communicate(timeout=300)
        modes = [v.flight().mode for v in fleet.vehicles]
    assert proc.returncode == 0, stdout[-3000:]
    report = json.loads((out / "flight.json").read_text())
    assert report["ok"] and {v["state"] for v in report["vehicles"].values()} == {"done"}
    assert modes == ["AUTO", "AUTO"]  # left in the mission's own end loiter, as the output says
    ev = report["evaluation"]
    assert ev["start_spread_s"] is not None and ev["start_spread_s"] <= 2.0, ev
    assert ev["min_separation_m"] >= ev["d_min_m"]
    for r in ev["uavs"].values():
        assert r["clock_error_m"]["p95"] <= 80.0, r
        assert r["arrival_error_s"] is not None and abs(r["arrival_error_s"]) <= 5.0, r
    for v in report["vehicles"].values():
        assert len({len(column) for column in v["track"].values()}) == 1  # one sample per row
    planned, realized = ev["throughput_planned_bits_per_hz"], ev["throughput_realized_bits_per_hz"]
    assert abs(realized - planned) <= 0.15 * planned
    # the two vehicles' t0 lie on their own boot clocks, 37 s apart like the clocks themselves
    t0 = [report["vehicles"][n]["t0_boot_s"] for n in ("uav1", "uav2")]
    assert t0[1] - t0[0] == pytest.approx(37.0, abs=1.0)
    # the tlog holds the vehicle's positions and our airspeed commands, readable by pymavlink
    conn = mavutil.mavlink_connection(str(out / "uav1.tlog"))
    kinds, speeds = set(), 0
    while (m := conn.recv_match()) is not None:
        kinds.add(m.get_type())
        if m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            speeds += 1
    assert {"GLOBAL_POSITION_INT", "HEARTBEAT", "MISSION_ITEM_INT", "COMMAND_LONG"} <= kinds
    assert speeds >= 5
    assert (out / "flight_track.png").stat().st_size > 0 and (out / "flight_clock.png").stat().st_size > 0


@pytest.mark.timeout(240)
def test_a_wind_stronger_than_the_plans_margin_is_said_and_recorded(plane_sitl_dir, tmp_path):
    """plane_sitl.yaml (no vehicle.wind_max) leaves 14 - 10 x 1.066 = 3.34 m/s of wind margin; the mock flies in 6 m/s.

    The mock sends no WIND message, so the estimate (ground minus air velocity) is what is judged.
    """
    out = tmp_path / "flight"
    with MockFleet(_configs()) as fleet:
        proc = _fly(plane_sitl_dir, out, fleet, "--sim-wind", "6,0,0")
        stdout, _ = proc.communicate(timeout=200)
    assert proc.returncode == 0, stdout[-3000:]
    report = json.loads((out / "flight.json").read_text())
    for name, v in report["vehicles"].items():
        wind = v["wind"]
        assert wind["margin_m_s"] == pytest.approx(3.34, abs=0.01) and wind["plan_wind_max_m_s"] == 0.0
        assert wind["exceeded"] and wind["source"] == "estimate", wind
        # 6 m/s from the north, give or take the mock's own airspeed calibration against the plan's 1.066
        assert 4.0 <= wind["strongest_m_s"] <= 8.5, wind
        assert abs((wind["strongest_from_deg"] + 180.0) % 360.0 - 180.0) <= 30.0, wind
        said = [e["text"] for e in report["events"] if e["text"].startswith(f"{name}: WIND ")]
        assert len(said) == 1 and "exceeds the plan's wind margin 3.3 m/s" in said[0], said  # once
        assert "planned without vehicle.wind_max" in said[0] and "plan with vehicle.wind_max >=" in said[0]
        assert f"{name}: WIND " in stdout  # and printed (rich wraps the line at the terminal's width)


@pytest.mark.timeout(240)
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["ctrl-c", "sigterm"])
def test_ctrl_c_puts_every_vehicle_in_loiter_and_names_their_states(plane_sitl_dir, tmp_path, signum):
    with MockFleet(_configs()) as fleet:
        proc = _fly(plane_sitl_dir, tmp_path / "flight", fleet, "--no-figures")
        lines: list[str] = []

        def read() -> None:
            assert proc.stdout is not None
            for line in proc.stdout:
                lines.append(line)

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        deadline = time.monotonic() + 150
        while not any("uav1: AUTO, taking off" in ln for ln in lines):
            assert proc.poll() is None and time.monotonic() < deadline, "".join(lines)
            time.sleep(0.1)
        proc.send_signal(signum)
        proc.wait(timeout=60)
        reader.join(timeout=5)
        modes = {v.config.sysid: v.flight().mode for v in fleet.vehicles}
    text = "".join(lines)
    assert proc.returncode == 1, text
    assert ("Ctrl-C" if signum == signal.SIGINT else "SIGTERM") + " from the operator" in text, text
    assert "uav1: aborted: LOITER" in text
    assert "uav2:" in text.split("outputs:")[-1]  # every vehicle's state is named
    assert modes[1] == "LOITER"


def test_preflight_refuses_a_vehicle_whose_airspeed_range_the_mission_exceeds(plane_sitl_dir, tmp_path):
    cfgs = [MockVehicleConfig(sysid=1, fly=True, speedup=SPEEDUP, params={"AIRSPEED_MAX": 20.0}),
            MockVehicleConfig(sysid=2, fly=True, speedup=SPEEDUP)]
    with MockFleet(cfgs) as fleet:
        proc = _fly(plane_sitl_dir, tmp_path / "flight", fleet, "--no-figures")
        stdout, _ = proc.communicate(timeout=120)
        armed = [v.flight().armed for v in fleet.vehicles]
    assert proc.returncode == 1, stdout
    assert "preflight failed, nothing armed" in stdout and "AIRSPEED_MAX" in stdout and "uav1" in stdout
    assert armed == [False, False]


def _preflight_only(fleet_plan, fleet, tmp_path) -> Flight:
    """Connect ``fleet_plan``'s UAVs to the mock ``fleet`` and run the preflight alone (nothing armed)."""
    for u, url in zip(fleet_plan.uavs, fleet.urls):
        u.link = type(u.link)(url, u.link.sysid, u.link.compid)  # type: ignore[union-attr, misc]
    flight = Flight(fleet_plan, FlyOptions(out_dir=tmp_path / "f", live=False, figures=False))
    try:
        flight.connect()
        flight.run_preflight()
    finally:
        flight._close()
    return flight


def test_upload_to_a_booting_vehicle_is_retried_until_it_takes(plane_sitl_dir, tmp_path):
    fleet_plan = load_fleet_plan(plane_sitl_dir)
    cfgs = [MockVehicleConfig(sysid=i, fly=True, speedup=4.0,
                              reject=Rejection(mavlink.MAV_MISSION_NO_SPACE, times=2) if i == 1 else None)
            for i in (1, 2)]
    with MockFleet(cfgs) as fleet:
        flight = _preflight_only(fleet_plan, fleet, tmp_path)
    # (a refused MISSION_COUNT may be answered twice within one upload: the client re-sends it)
    assert flight.preflight["uav1"].upload_attempts >= 2
    assert any("still booting" in e.text for e in flight.vehicles[0].events)
    assert flight.preflight["uav2"].upload_attempts == 1
    assert all(r.ok for r in flight.preflight.values())


def test_an_upload_rejected_with_a_generic_error_is_tried_again_twice_then_refused(plane_sitl_dir, tmp_path):
    """MAV_MISSION_ERROR is what a starved PX4 answers when its transfer times out: up to 2 more attempts, said;
    an error that persists is still a refusal naming it."""
    fleet_plan = load_fleet_plan(plane_sitl_dir)
    bad_item = Rejection(mavlink.MAV_MISSION_ERROR, seq=3, mission_type=mavlink.MAV_MISSION_TYPE_MISSION)
    cfgs = [MockVehicleConfig(sysid=1, fly=True, speedup=4.0, reject=replace(bad_item, times=1)),
            MockVehicleConfig(sysid=2, fly=True, speedup=4.0, reject=bad_item)]
    with MockFleet(cfgs) as fleet:
        for u, url in zip(fleet_plan.uavs, fleet.urls):
            u.link = type(u.link)(url, u.link.sysid, u.link.compid)  # type: ignore[union-attr, misc]
        flight = Flight(fleet_plan, FlyOptions(out_dir=tmp_path / "f", live=False, figures=False))
        try:
            flight.connect()
            with pytest.raises(JobError, match="uav2: upload failed: .*MAV_MISSION_ERROR"):
                flight.run_preflight()
        finally:
            flight._close()
    once, always = flight.preflight["uav1"], flight.preflight["uav2"]
    assert once.ok and once.upload_attempts == 2
    assert any(e.text.startswith("attempt 1 failed") and "uploading again" in e.text for e in flight.vehicles[0].events)
    assert not always.ok and always.upload_attempts == 3
    assert any("MAV_MISSION_ERROR" in p for p in always.problems), always.problems


@pytest.mark.timeout(240)
def test_a_firmware_failsafe_on_the_way_to_the_hold_is_said_at_once_not_waited_out(plane_sitl_dir, tmp_path):
    """PX4 SIH x3 once hit its geofence on the way to the hold and went to Hold: fly then waited out its
    300-s --hold-timeout.  Out of AUTO without a command from mavplan for 5 s, the flight stops and says why."""
    out = tmp_path / "flight"
    with MockFleet(_configs()) as fleet:
        proc = _fly(plane_sitl_dir, out, fleet, "--no-figures")
        uav1 = fleet.vehicles[0]
        hold_seq = load_fleet_plan(plane_sitl_dir).uavs[0].mission.release.hold_seq
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not (uav1.flight().mode == "AUTO" and uav1.current_seq >= hold_seq):
            time.sleep(0.05)
        assert uav1.current_seq >= hold_seq, "uav1 never flew toward its hold"
        uav1.failsafe("Geofence: approaching or outside geofence")
        stdout, _ = proc.communicate(timeout=120)
    assert proc.returncode == 1, stdout[-3000:]
    assert "uav1 left AUTO for LOITER on its way to the hold" in stdout, stdout[-3000:]
    assert "Geofence: approaching or outside geofence" in stdout
    assert "gave up waiting for uav1 holding" not in stdout  # said, not waited out


@pytest.mark.timeout(240)
@pytest.mark.parametrize(("args", "period"), [((), 9.0), (("--tune-guidance", "11"), 11.0)], ids=["auto", "11"])
def test_tune_guidance_sets_the_l1_period_for_the_flight_and_restores_the_users_value(plane_sitl_dir, tmp_path,
                                                                                       args, period):
    """By default (auto) a vehicle slower than 9 s flies 9 s; --tune-guidance SECONDS sets that; both restored."""
    out = tmp_path / "flight"
    with MockFleet(_configs()) as fleet:
        proc = _fly(plane_sitl_dir, out, fleet, "--no-figures", *args)
        stdout, _ = proc.communicate(timeout=200)
        after = [v.autopilot.params["NAVL1_PERIOD"] for v in fleet.vehicles]
    assert proc.returncode == 0, stdout[-3000:]
    assert after == [15.0, 15.0]  # the vehicles' own value (the mock's ArduPlane default) is back
    report = json.loads((out / "flight.json").read_text())
    for name in ("uav1", "uav2"):
        assert report["vehicles"][name]["parameters"]["NAVL1_PERIOD"] == 15.0
        assert report["vehicles"][name]["tuned_for_flight"] == {"NAVL1_PERIOD": period}
        assert f"{name}: NAVL1_PERIOD 15 -> {period:g} s for this flight" in stdout
        assert f"{name}: NAVL1_PERIOD restored to 15" in stdout
    # what went out on the link: the flight's period before the arming command, 15 after the flight
    conn = mavutil.mavlink_connection(str(out / "uav1.tlog"))
    sent = []
    while (m := conn.recv_match()) is not None:
        if m.get_type() == "PARAM_SET" and m.param_id == "NAVL1_PERIOD":
            sent.append(("set", m.param_value))
        elif m.get_type() == "COMMAND_LONG" and m.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and m.param1 == 1:
            sent.append(("arm", None))
    first_arm = sent.index(("arm", None))
    assert ("set", period) in sent[:first_arm] and sent[-1] == ("set", 15.0), sent


def _waypoint_acceptance(items) -> set[float]:
    return {round(float(it.param2), 3) for it in items if it.command == mavlink.MAV_CMD_NAV_WAYPOINT}


def test_a_px4_with_another_nav_acc_rad_gets_its_mission_rebuilt_for_it(px4_sitl_dir, tmp_path):
    """PX4 switches waypoints at NAV_ACC_RAD whatever the item says, so fly builds that UAV's mission for the vehicle's value."""
    fleet_plan = load_fleet_plan(px4_sitl_dir)
    assert [_waypoint_acceptance(u.mission.plan.mission) for u in fleet_plan.uavs] == [{40.0}, {40.0}]  # built for 40 m
    cfgs = [MockVehicleConfig(sysid=u.link.sysid, firmware="px4", fly=True, speedup=4.0, home=u.mission.plan.home_lat_lon_alt,
                              params={"NAV_ACC_RAD": 60.0} if i == 0 else {})
            for i, u in enumerate(fleet_plan.uavs)]
    with MockFleet(cfgs) as fleet:
        flight = _preflight_only(fleet_plan, fleet, tmp_path)
        uploaded = [v.items() for v in fleet.vehicles]  # what each vehicle stores
    assert all(r.ok for r in flight.preflight.values()), {n: r.problems for n, r in flight.preflight.items()}
    assert any("mission rebuilt" in note and "switch_distance_m 60" in note for note in flight.preflight["uav1"].notes)
    assert not any("mission rebuilt" in note for note in flight.preflight["uav2"].notes)
    assert _waypoint_acceptance(fleet_plan.uavs[0].mission.plan.mission) == {60.0}  # what the flight then flies
    assert _waypoint_acceptance(uploaded[0]) == {60.0} and _waypoint_acceptance(uploaded[1]) == {40.0}


def _homes_off_by(plane_sitl_dir, dz_m: float) -> list[tuple[float, float, float]]:
    """The plan's homes with their altitude ``dz_m`` higher: the vehicles' home altitude disagrees with the plan's."""
    homes = [u.mission.plan.home_lat_lon_alt for u in load_fleet_plan(plane_sitl_dir).uavs]
    return [(lat, lon, alt + dz_m) for lat, lon, alt in homes]


@pytest.mark.timeout(360)
def test_a_home_20_m_above_the_plans_still_holds_starts_and_flies_in_the_missions_frame(plane_sitl_dir, tmp_path):
    """The relative-altitude mission is flown 20 m higher (above the vehicle's home); the flight judges it there.

    Before, the hold test compared AMSL heights with the plan's and never declared the UAVs holding.
    """
    out = tmp_path / "flight"
    homes = _homes_off_by(plane_sitl_dir, 20.0)
    cfgs = [MockVehicleConfig(sysid=i, fly=True, speedup=JUDGED_SPEEDUP, boot_offset_s=37.0 * i, home=homes[i - 1])
            for i in (1, 2)]
    with MockFleet(cfgs) as fleet:
        proc = _fly(plane_sitl_dir, out, fleet, "--no-figures")
        stdout, _ = proc.communicate(timeout=300)
    assert proc.returncode == 0, stdout[-3000:]
    report = json.loads((out / "flight.json").read_text())
    said = [e["text"] for e in report["events"]]  # what was printed, unwrapped
    for name in ("uav1", "uav2"):
        assert (f"{name}: note: home altitude 604.0 m AMSL, 20.0 m above the plan's home (584.0 m), more than "
                "--home-alt-warn 10 m: its heights are flown and judged above the vehicle's home") in said, said
        assert any(t.startswith(f"{name}: preflight ok (home 0.0 m from the plan's, altitude +20.0 m; heights judged "
                                "above the vehicle's home;") for t in said), said
        assert any(t.startswith(f"{name}: holding (radius") for t in said), said
    assert report["ok"] and {v["state"] for v in report["vehicles"].values()} == {"done"}
    ev = report["evaluation"]
    assert ev["start_spread_s"] is not None and ev["start_spread_s"] <= 2.0, ev
    for r in ev["uavs"].values():
        assert r["clock_error_m"]["p95"] <= 80.0, r
        assert r["cross_track_m"]["p95"] <= 40.0, r  # 3-D, so a 20 m height error would show
    assert ev["min_separation_m"] >= ev["d_min_m"]


def test_a_home_altitude_beyond_home_alt_max_is_refused_before_anything_moves(plane_sitl_dir, tmp_path):
    fleet_plan = load_fleet_plan(plane_sitl_dir)
    homes = _homes_off_by(plane_sitl_dir, -20.0)
    cfgs = [MockVehicleConfig(sysid=i, fly=True, speedup=4.0, home=homes[i - 1]) for i in (1, 2)]
    with MockFleet(cfgs) as fleet:
        for u, url in zip(fleet_plan.uavs, fleet.urls):
            u.link = type(u.link)(url, u.link.sysid, u.link.compid)  # type: ignore[union-attr, misc]
        flight = Flight(fleet_plan, FlyOptions(out_dir=tmp_path / "f", live=False, figures=False, home_alt_max_m=15.0))
        try:
            flight.connect()
            with pytest.raises(JobError) as err:
                flight.run_preflight()
        finally:
            flight._close()
        armed = [v.flight().armed for v in fleet.vehicles]
    text = str(err.value)
    assert text.startswith("preflight failed, nothing armed"), text
    assert "home altitude 564.0 m AMSL, 20.0 m below the plan's home (584.0 m): more than --home-alt-max 15 m" in text
    assert flight.preflight["uav1"].home_alt_offset_m == pytest.approx(-20.0, abs=0.01)
    assert armed == [False, False]


@pytest.mark.timeout(240)
def test_a_vehicle_that_never_arms_times_out_names_every_state_and_exits_1(plane_sitl_dir, tmp_path):
    cfgs = [MockVehicleConfig(sysid=i, fly=True, speedup=SPEEDUP, arm_delay_s=1e9) for i in (1, 2)]
    with MockFleet(cfgs) as fleet:
        proc = _fly(plane_sitl_dir, tmp_path / "flight", fleet, "--no-figures", "--arm-timeout", "400")
        stdout, _ = proc.communicate(timeout=200)
        armed = [v.flight().armed for v in fleet.vehicles]
    assert proc.returncode == 1, stdout[-3000:]
    stdout = " ".join(stdout.split())  # rich wraps the lines at the terminal's width
    assert "launch plan (" in stdout, stdout[-3000:]  # past the preflight
    first = stdout.split("launch plan (")[1].split(" ->")[0].strip()
    other = "uav2" if first == "uav1" else "uav1"
    assert f"waiting for {first} armed (up to 400 s of vehicle time, --arm-timeout): " in stdout, stdout[-3000:]
    assert f"{first}: arming refused: Arm: Gyros inconsistent (retrying)" in stdout
    assert f"still waiting for {first} armed: " in stdout  # 400 s at speed-up 20: 20 s of wall time, at least one line
    said = "ABORT: " + stdout.split("ABORT: ")[1].split(" outputs:")[0]
    assert f"gave up waiting for {first} armed after 400 s of vehicle time, --arm-timeout: disarmed" in said, said
    assert "refused: Arm: Gyros inconsistent" in said
    assert f"{first}: arming (" in said and f"{other}: preflight ok (" in said  # every vehicle's state
    assert "; every vehicle: LOITER" in said  # the safe action closes the abort line
    tail = stdout.split("outputs:")[-1]
    assert f"{first}: not launched (disarmed)" in tail and f"{other}: not launched (disarmed)" in tail
    assert "flight aborted: gave up waiting for" in stdout
    assert armed == [False, False]
