"""A flying mock vehicle over a real UDP link: a mission built by mavplan flown end to end, per firmware.

One flight per firmware (module fixture, speed-up 40, a few seconds of wall
time) is driven the way a ground station drives SITL: upload with
mavplan's client, AUTO, arm (refused while "booting", then accepted),
take-off, hold, DO_CHANGE_SPEED, release with MISSION_SET_CURRENT, the timed
waypoints.  Every message is recorded; the tests judge the recording, i.e.
what a ground station sees, and only time on the vehicle's clock
(time_boot_ms), never on the wall clock.
"""

from __future__ import annotations

import math
import queue
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from mavplan.link.client import Link, MissionClient
from mavplan.link.connection import mavlink
from mavplan.link.mock_vehicle import MockFleet, MockVehicleConfig
from mavplan.link.mock_vehicle.autopilot import (
    MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME,
    PX4_AUTO,
    PX4_LOITER,
    PX4_MISSION,
    SITL_PLANE_AIRSPEED_FACTOR,
    px4_custom_mode,
)
from mavplan.link.mock_vehicle.flight import Wind, isa_eas2tas
from mavplan.mission.builder import build_vehicle_plans
from mavplan.mission.items import Firmware, MissionType
from mavplan.scenario import load_scenario
from mavplan.solution import Solution

C = mavlink
AP, PX4 = Firmware.ARDUPILOT, Firmware.PX4
SPEEDUP = 40.0
SCENARIO = Path(__file__).resolve().parents[3] / "missions" / "plane_sitl.yaml"
SYSID = 3
ARM_DELAY_S = 60.0  # sim s: long enough that the first attempt comes while the vehicle is "booting"


def straight_solution(scenario) -> Solution:
    """Each UAV flies straight from its start to its end (a valid, unoptimized solution file)."""
    from mavplan.check import worst_case_rates

    n = scenario.n_slots
    t = np.linspace(0.0, 1.0, n + 1)[None, :, None]
    traj = scenario.starts[:, None, :] * (1 - t) + scenario.ends[:, None, :] * t
    schedule = np.zeros((n, scenario.n_uavs), dtype=int)
    for u in range(scenario.n_uavs):
        schedule[:, u] = u % scenario.n_gts
    power = np.full((scenario.n_gts, n), scenario.radio.p_mean_w)
    rates = worst_case_rates(traj, schedule, power, scenario)
    return Solution(
        scenario_name=scenario.name, scheme="no-opt", slot_s=scenario.slot_s, uav_names=list(scenario.uav_names),
        trajectories=traj, gt_names=list(scenario.gt_names), schedule=schedule, power_w=power,
        throughput_bits_per_hz=float(scenario.slot_s * rates.sum()), scenario_document=scenario.document,
    )


@dataclass
class Flight:
    """What the ground station saw (messages with the wall time they arrived) and the mission flown."""

    firmware: Firmware
    built: object
    messages: list[tuple[float, object]] = field(default_factory=list)
    acks: dict[str, int] = field(default_factory=dict)  # label -> MAV_RESULT
    marks: dict[str, int] = field(default_factory=dict)  # label -> time_boot_ms when it happened
    positions: dict[str, int] = field(default_factory=dict)  # label -> index in messages when it happened
    params: dict[str, float] = field(default_factory=dict)

    def of(self, name: str) -> list:
        return [m for _, m in self.messages if m.get_type() == name]

    def texts(self) -> list[str]:
        return [m.text for m in self.of("STATUSTEXT")]

    def received(self, name: str, start: str, end: str | None = None) -> list:
        """Messages `name` received after the mark `start` (and before `end`), by arrival order.

        Untimed messages (MISSION_CURRENT has no time_boot_ms) that arrived just before a mark share
        its clock value, so for them arrival order, not the vehicle's clock, says what came after.
        """
        stop = self.positions[end] if end is not None else len(self.messages)
        return [m for _, m in self.messages[self.positions[start]:stop] if m.get_type() == name]

    def between(self, name: str, start_ms: int, end_ms: int | None = None) -> list:
        out, clock = [], 0
        for _, m in self.messages:
            clock = getattr(m, "time_boot_ms", clock)
            if m.get_type() == name and clock >= start_ms and (end_ms is None or clock < end_ms):
                out.append(m)
        return out


class Gcs:
    def __init__(self, url: str, flight: Flight):
        self.link = Link(url)
        self.q = self.link.subscribe(SYSID)
        self.flight = flight
        self.boot_ms = 0
        self.client = MissionClient(self.link, target_system=SYSID)

    def pump(self, until=None, timeout: float = 10.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                m = self.q.get(timeout=0.05)
            except queue.Empty:
                continue
            self.flight.messages.append((time.monotonic(), m))
            self.boot_ms = getattr(m, "time_boot_ms", self.boot_ms)
            if until is not None and until(m):
                return m
        return None

    def wait_sim(self, seconds: float) -> None:
        end = self.boot_ms + seconds * 1000
        self.pump(lambda m: self.boot_ms >= end, timeout=seconds / SPEEDUP * 5 + 5)

    def command(self, label: str, cmd: int, *params: float, as_int: bool = False) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        if as_int:
            self.link.send("command_int", SYSID, 1, 0, cmd, 0, 0, *p[:4], int(p[4]), int(p[5]), p[6])
        else:
            self.link.send("command_long", SYSID, 1, cmd, 0, *p)
        ack = self.pump(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, timeout=3)
        assert ack is not None, f"no COMMAND_ACK for {label}"
        self.flight.acks[label] = ack.result
        self.mark(label)
        return ack.result

    def mark(self, label: str) -> None:
        """Note that `label` happened now: on the vehicle's clock and in the order of arrival."""
        self.flight.marks[label] = self.boot_ms
        self.flight.positions[label] = len(self.flight.messages)

    def param(self, name: str) -> float:
        self.link.send("param_request_read", SYSID, 1, name.encode(), -1)
        m = self.pump(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, timeout=3)
        assert m is not None, f"no PARAM_VALUE for {name}"
        self.flight.params[name] = m.param_value
        return m.param_value


def fly(firmware: Firmware) -> Flight:
    scenario = load_scenario(SCENARIO)
    built = build_vehicle_plans(straight_solution(scenario), scenario, firmware)[0]
    plan, release = built.plan, built.release
    flight = Flight(firmware, built)
    cfg = MockVehicleConfig(sysid=SYSID, firmware=firmware, fly=True, speedup=SPEEDUP, home=plan.home_lat_lon_alt,
                            max_stream_hz_wall=250.0, arm_delay_s=ARM_DELAY_S)
    with MockFleet([cfg]) as fleet:
        gcs = Gcs(fleet.urls[0], flight)
        try:
            gcs.client.wait_heartbeat(5)
            for _ in range(50):  # ArduPilot answers NO_SPACE while its storage is still booting
                result = gcs.client.upload_plan(plan)
                if result.verified:
                    break
                gcs.wait_sim(1.0)
            assert result.verified, result.error
            for name in ("AIRSPEED_MIN", "AIRSPEED_MAX", "WP_RADIUS") if firmware is AP else (
                    "FW_AIRSPD_MIN", "FW_AIRSPD_MAX", "NAV_ACC_RAD", "MIS_TKO_LAND_REQ"):
                gcs.param(name)
            for msg_id in (C.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, C.MAVLINK_MSG_ID_VFR_HUD):
                gcs.command(f"interval {msg_id}", C.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 200_000)  # 5 Hz (sim)
            gcs.command("speed before AUTO", C.MAV_CMD_DO_CHANGE_SPEED, 0, 15, -1)
            if firmware is AP:
                gcs.command("mode AUTO", C.MAV_CMD_DO_SET_MODE, C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 10)
            else:
                gcs.command("mode AUTO", C.MAV_CMD_DO_SET_MODE, C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_AUTO, PX4_MISSION)
            for attempt in range(200):
                if gcs.command(f"arm {attempt}", C.MAV_CMD_COMPONENT_ARM_DISARM, 1) == C.MAV_RESULT_ACCEPTED:
                    gcs.mark("armed")
                    break
                gcs.wait_sim(1.0)
            got = gcs.pump(lambda m: m.get_type() == "MISSION_CURRENT" and m.seq == release.hold_seq, timeout=20)
            assert got is not None, "never reached the hold"
            gcs.mark("hold")
            gcs.wait_sim(150.0)  # the hold circle is ~1.8 km from home
            gcs.command("speed 45", C.MAV_CMD_DO_CHANGE_SPEED, 0, 45, -1)
            gcs.command("speed int", C.MAV_CMD_DO_CHANGE_SPEED, 0, 16, -1, as_int=True)
            gcs.command("speed 16", C.MAV_CMD_DO_CHANGE_SPEED, 0, 16, -1)
            gcs.command("speed 5", C.MAV_CMD_DO_CHANGE_SPEED, 0, 5, -1)  # below the minimum airspeed
            gcs.wait_sim(30.0)
            gcs.mark("speed settled")
            gcs.command("set current hold", C.MAV_CMD_DO_SET_MISSION_CURRENT, release.hold_seq)
            gcs.wait_sim(2.0)
            gcs.mark("release")
            gcs.link.send("mission_set_current", SYSID, 1, release.release_seq)
            last_timed = built.timed_seqs[-1]
            end = gcs.pump(lambda m: m.get_type() == "MISSION_CURRENT" and m.seq > last_timed, timeout=30)
            assert end is not None, "never got past the last timed waypoint"
            gcs.mark("end")
            if firmware is AP:  # wind on the end hold
                gcs.wait_sim(30.0)
                gcs.mark("calm")
                for name, value in (("SIM_WIND_DIR", 270.0), ("SIM_WIND_SPD", 8.0)):
                    gcs.link.send("param_set", SYSID, 1, name.encode(), value, C.MAV_PARAM_TYPE_REAL32)
                gcs.wait_sim(10.0)
                gcs.mark("windy")
                gcs.wait_sim(60.0)
                gcs.mark("windy end")
        finally:
            gcs.link.close()
    return flight


@pytest.fixture(scope="module", params=[AP, PX4], ids=["ardupilot", "px4"])
def flight(request) -> Flight:
    return fly(request.param)


def _armed(hb) -> bool:
    return bool(hb.base_mode & C.MAV_MODE_FLAG_SAFETY_ARMED)


# --------------------------------------------------------------------------- identity and arming


def test_heartbeat_is_a_fixed_wing_of_the_firmware_with_its_modes_and_armed_flag(flight):
    hbs = flight.of("HEARTBEAT")
    assert {h.type for h in hbs} == {C.MAV_TYPE_FIXED_WING}
    assert {h.autopilot for h in hbs} == {flight.firmware.mav_autopilot}
    armed = [h for h in hbs if _armed(h)]
    assert armed and all(h.system_status == C.MAV_STATE_ACTIVE for h in armed)
    auto = 10 if flight.firmware is AP else px4_custom_mode(PX4_AUTO, PX4_MISSION)
    assert {h.custom_mode for h in armed} == {auto}
    before = [h.custom_mode for h in hbs if not _armed(h)]
    assert (0 if flight.firmware is AP else px4_custom_mode(PX4_AUTO, PX4_LOITER)) in before


def test_arming_is_refused_with_the_firmwares_prearm_text_then_accepted(flight):
    refusals = [label for label, r in flight.acks.items() if label.startswith("arm ") and r != C.MAV_RESULT_ACCEPTED]
    assert refusals, "the first attempt must be refused while the vehicle is booting"
    refused = {flight.acks[label] for label in refusals}
    texts = flight.texts()
    if flight.firmware is AP:
        assert refused == {C.MAV_RESULT_FAILED}
        assert "Arm: Gyros inconsistent" in texts
    else:
        assert refused == {C.MAV_RESULT_TEMPORARILY_REJECTED}
        assert any(t.startswith("Arming denied") for t in texts)
    assert flight.marks["armed"] > flight.marks["arm 0"]
    # On the vehicle's clock, as the GCS last saw it (time_boot_ms of a 5 Hz stream: at most 1 s behind).
    assert flight.marks["armed"] >= (ARM_DELAY_S - 1.0) * 1000


def test_parameters_report_the_real_defaults(flight):
    if flight.firmware is AP:
        assert flight.params == {"AIRSPEED_MIN": 10.0, "AIRSPEED_MAX": 30.0, "WP_RADIUS": 50.0}
    else:
        tko = flight.params.pop("MIS_TKO_LAND_REQ")
        assert flight.params == {"FW_AIRSPD_MIN": 10.0, "FW_AIRSPD_MAX": 20.0, "NAV_ACC_RAD": 40.0}
        import struct

        assert struct.unpack("<i", struct.pack("<f", tko))[0] == 2  # PX4 INT32 parameters travel bit for bit


# --------------------------------------------------------------------------- take-off, hold, speed


def test_take_off_climbs_to_the_take_off_altitude_and_reports_the_item_reached(flight):
    takeoff = next(i for i in flight.built.plan.mission if i.command == C.MAV_CMD_NAV_TAKEOFF)
    reached = {m.seq for m in flight.of("MISSION_ITEM_REACHED")}
    assert takeoff.seq in reached
    during = flight.between("GLOBAL_POSITION_INT", flight.marks["armed"], flight.marks["hold"] + 5_000)
    assert max(m.relative_alt for m in during) / 1000.0 >= takeoff.z - 2.0  # completes 1 m short; 5 Hz samples


def test_hold_circles_at_its_radius_until_released(flight):
    r = flight.built.release
    home = flight.built.plan.home_lat_lon_alt
    from mavplan.link.mock_vehicle.flight import LocalFrame

    frame = LocalFrame(*home)
    cn, ce = float(r.hold_centre_enu[1]), float(r.hold_centre_enu[0])  # ENU -> north, east
    late = flight.between("GLOBAL_POSITION_INT", flight.marks["hold"] + 130_000, flight.marks["release"])
    assert late, "no positions in the hold"
    dists = [math.hypot(*(np.subtract(frame.to_ne(m.lat / 1e7, m.lon / 1e7), (cn, ce)))) for m in late]
    assert min(dists) > 0.8 * r.hold_radius_m and max(dists) < 1.2 * r.hold_radius_m
    currents = {m.seq for m in flight.received("MISSION_CURRENT", "hold", "release")}
    assert currents == {r.hold_seq}


def test_do_change_speed_answers_and_airspeed_as_the_firmware_does(flight):
    acks = flight.acks
    settled = flight.between("VFR_HUD", flight.marks["speed settled"] - 5_000, flight.marks["speed settled"])
    assert settled
    if flight.firmware is AP:
        assert acks["speed before AUTO"] == C.MAV_RESULT_FAILED  # only in AUTO / GUIDED
        assert acks["speed 45"] == C.MAV_RESULT_FAILED  # above AIRSPEED_MAX
        assert acks["speed int"] == C.MAV_RESULT_ACCEPTED
        assert acks["speed 16"] == C.MAV_RESULT_ACCEPTED
        assert acks["speed 5"] == C.MAV_RESULT_FAILED
        assert "Set airspeed 16 m/s" in flight.texts()
        target = 16.0
    else:
        assert acks["speed before AUTO"] == C.MAV_RESULT_ACCEPTED
        assert acks["speed 45"] == C.MAV_RESULT_ACCEPTED  # accepted, clamped to FW_AIRSPD_MAX
        assert acks["speed int"] == MAV_RESULT_COMMAND_UNSUPPORTED_MAV_FRAME
        assert acks["speed 5"] == C.MAV_RESULT_ACCEPTED  # accepted, and ignored: it keeps flying 16
        target = 16.0
    # 30 s after a step the first-order lag (tau 4 s) has closed all but e^-7.5 of it.
    assert all(abs(m.airspeed - target) < 0.2 for m in settled)


def test_set_mission_current_command_is_accepted_by_ardupilot_and_unsupported_by_px4(flight):
    expected = C.MAV_RESULT_ACCEPTED if flight.firmware is AP else C.MAV_RESULT_UNSUPPORTED
    assert flight.acks["set current hold"] == expected


# --------------------------------------------------------------------------- release and the timed part


def test_release_by_mission_set_current_sequences_every_timed_waypoint_in_order(flight):
    seen = [m.seq for m in flight.received("MISSION_CURRENT", "release")]
    order = list(dict.fromkeys(seen))
    timed = list(flight.built.timed_seqs)
    flown = [s for s in order if s in set(timed)]
    assert flown == timed
    assert order == sorted(order)
    if flight.firmware is AP:
        texts = flight.texts()
        assert any(t.startswith(("Reached waypoint #", "Passed waypoint #")) for t in texts)
        assert f"Mission: {flight.built.release.release_seq} WP" in texts


def test_navigation_telemetry_is_consistent_with_the_position(flight):
    if flight.firmware is PX4:
        assert not flight.of("NAV_CONTROLLER_OUTPUT")  # PX4 does not stream it unless asked
        return
    # The release leg starts where the aircraft is on its circle (ArduPlane: set-current starts the leg
    # from the current position) and the turn off the circle is up to a turning circle wide (97 m radius
    # at the SITL plane's turn response); the legs after it run from waypoint to waypoint.
    release_seq = flight.built.release.release_seq
    nco = {id(m) for m in flight.between("NAV_CONTROLLER_OUTPUT", flight.marks["release"], flight.marks["end"])}
    seq, on_release, after = release_seq, [], []
    for _, m in flight.messages:  # in the order received: MISSION_CURRENT says which leg each report is on
        if m.get_type() == "MISSION_CURRENT":
            seq = m.seq
        elif id(m) in nco:
            (on_release if seq <= release_seq else after).append(abs(m.xtrack_error))
    assert on_release and max(on_release) < 2.0 * 100.0
    assert after and max(after) < 60.0


def test_time_boot_ms_runs_speedup_times_the_wall_clock(flight):
    stamped = [(t, m.time_boot_ms) for t, m in flight.messages if m.get_type() == "GLOBAL_POSITION_INT"]
    (t0, b0), (t1, b1) = stamped[0], stamped[-1]
    ratio = (b1 - b0) / 1000.0 / (t1 - t0)
    assert ratio == pytest.approx(SPEEDUP, rel=0.25)  # the vehicle stamps on its clock; only arrival jitter (ms) over a >10 s window


def test_wind_shifts_ground_speed_by_up_to_the_wind_speed_around_the_hold(flight):
    if flight.firmware is PX4:
        # PX4 SIH has no wind model (no SIM_WIND_*): ground speed is the airspeed all the way through the mission
        timed = flight.between("VFR_HUD", flight.marks["release"], flight.marks["end"])
        assert timed and max(abs(m.groundspeed - m.airspeed) for m in timed) < 0.5
        return
    calm = flight.between("VFR_HUD", flight.marks["end"], flight.marks["calm"])
    windy = flight.between("VFR_HUD", flight.marks["windy"], flight.marks["windy end"])
    # ArduPlane SITL flies 1.069 x the airspeed it reports (EAS -> TAS at 704 m AMSL, recordings/arduplane_holds.json)
    ratio = isa_eas2tas(calm[-1].alt) * SITL_PLANE_AIRSPEED_FACTOR if calm else 0.0  # VFR_HUD alt: m AMSL
    assert calm and max(abs(m.groundspeed - ratio * m.airspeed) for m in calm) < 0.5
    assert ratio == pytest.approx(1.069, abs=0.02)
    diffs = [m.groundspeed - ratio * m.airspeed for m in windy]
    assert max(diffs) == pytest.approx(8.0, abs=1.5)  # tail wind on one side of the circle
    assert min(diffs) == pytest.approx(-8.0, abs=1.5)  # head wind on the other


# --------------------------------------------------------------------------- configuration and command line


def test_config_wind_and_speedup_reach_a_px4_vehicle_too():
    cfg = MockVehicleConfig(sysid=4, firmware=PX4, fly=True, speedup=10, wind=Wind(5.0, 90.0))
    with MockFleet([cfg]) as fleet:
        v = fleet.vehicles[0]
        assert v.flight().wind_ne == (pytest.approx(0.0, abs=1e-9), pytest.approx(0.0, abs=1e-9))  # on the ground
        assert v.autopilot is not None and v.autopilot.wind().speed == 5.0
        assert v.items(MissionType.MISSION) == []


def test_cli_starts_several_flying_vehicles_on_their_own_ports():
    proc = subprocess.Popen(
        [sys.executable, "-m", "mavplan", "mock-vehicle", "--fly", "--count", "2", "--separate-ports",
         "--speedup", "20", "--firmware", "px4", "--duration", "20"],
        stdout=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None
        urls = [proc.stdout.readline().rsplit(" ", 1)[1].strip() for _ in range(2)]
        assert len(set(urls)) == 2
        for sysid, url in enumerate(urls, start=1):
            link = Link(url)
            q = link.subscribe(sysid)
            try:
                deadline, seen = time.monotonic() + 5, set()
                while time.monotonic() < deadline and not {"HEARTBEAT", "GLOBAL_POSITION_INT"} <= seen:
                    try:
                        seen.add(q.get(timeout=0.1).get_type())
                    except queue.Empty:
                        pass
                assert {"HEARTBEAT", "GLOBAL_POSITION_INT"} <= seen
            finally:
                link.close()
    finally:
        proc.terminate()
        proc.wait(10)


@pytest.mark.parametrize("args, key", [
    (["--wind", "5"], "--wind"), (["--home", "1,2"], "--home"), (["--param", "NOPE=1"], "--param"),
])
def test_cli_bad_flight_options_exit_2_naming_the_option(args, key):
    out = subprocess.run([sys.executable, "-m", "mavplan", "mock-vehicle", "--fly", "--duration", "0", *args],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 2
    assert key in out.stderr + out.stdout and "Traceback" not in out.stderr


def test_cli_plans_starts_one_flying_vehicle_per_plan_with_its_firmware_and_home(tmp_path):
    from mavplan.link.upload import load_plans
    from mavplan.mission.plan_file import write_plan

    scenario = load_scenario(SCENARIO)
    built = build_vehicle_plans(straight_solution(scenario), scenario, PX4)
    for b in built:
        write_plan(b.plan, tmp_path / f"{b.name}.plan")
    assert len(load_plans(tmp_path)) == len(built)
    out = subprocess.run([sys.executable, "-m", "mavplan", "mock-vehicle", "--fly", "--plans", str(tmp_path),
                          "--duration", "0.5"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    lines = [line for line in out.stdout.splitlines() if line.startswith("mock vehicle")]
    assert [line.split()[3:5] for line in lines] == [[str(i + 1), "px4"] for i in range(len(built))]


def test_px4_landing_sequence_lands_disarms_and_the_same_mission_again_stays_finished():
    scenario = load_scenario(SCENARIO)
    plan = build_vehicle_plans(straight_solution(scenario), scenario, PX4)[0].plan
    land_start = next(i.seq for i in plan.mission if i.command == C.MAV_CMD_DO_LAND_START)
    land = next(i.seq for i in plan.mission if i.command == C.MAV_CMD_NAV_LAND)
    flight = Flight(PX4, None)
    cfg = MockVehicleConfig(sysid=SYSID, firmware=PX4, fly=True, speedup=SPEEDUP, home=plan.home_lat_lon_alt,
                            arm_delay_s=1.0)
    with MockFleet([cfg]) as fleet:
        gcs = Gcs(fleet.urls[0], flight)
        try:
            gcs.client.wait_heartbeat(5)
            assert gcs.client.upload_plan(plan).verified
            gcs.command("mode", C.MAV_CMD_DO_SET_MODE, C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_AUTO, PX4_MISSION)
            gcs.wait_sim(2.0)
            assert gcs.command("arm", C.MAV_CMD_COMPONENT_ARM_DISARM, 1) == C.MAV_RESULT_ACCEPTED
            gcs.pump(lambda m: m.get_type() == "MISSION_CURRENT" and m.seq > 0, timeout=10)
            gcs.link.send("mission_set_current", SYSID, 1, land_start)  # straight to the landing
            reached = gcs.pump(lambda m: m.get_type() == "MISSION_ITEM_REACHED" and m.seq == land, timeout=30)
            assert reached is not None, "the landing was never completed"
            disarmed = gcs.pump(lambda m: m.get_type() == "HEARTBEAT" and not _armed(m), timeout=10)
            assert disarmed is not None
            assert "Landing detected" in flight.texts()
            assert fleet.vehicles[0].flight().on_ground
            assert gcs.client.upload_plan(plan).verified  # the same mission again
            assert fleet.vehicles[0].current_seq == land  # keeps its end index (PX4 SITL)
            assert gcs.command("arm again", C.MAV_CMD_COMPONENT_ARM_DISARM, 1) == C.MAV_RESULT_ACCEPTED
            gcs.wait_sim(5.0)
            assert "Mission finished, landed" in flight.texts()
            assert fleet.vehicles[0].flight().on_ground
        finally:
            gcs.link.close()
