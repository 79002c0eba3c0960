"""Fly a generated fixed-wing mission in SITL and compare the flown track with the plan.

The flight test (``test_generated_mission_flies_in_sitl``) needs a simulator
(``MAVPLAN_SITL_URL``, see conftest.py and README.md) and is skipped without
one.  It:

1. builds a mission: from ``MAVPLAN_SITL_SOLUTION`` with
   :func:`mavplan.mission.builder.build_vehicle_plans` when given, else a small
   hand-built square (takeoff, speed, hold loiter, lead-in, three timed legs,
   final loiter; PX4 also gets the landing its feasibility check demands);
2. uploads it with :class:`mavplan.link.client.MissionClient` and requires the
   read-back to verify;
3. arms (retrying until the HEARTBEAT says armed: ArduPlane refuses for a few
   seconds after boot, MAVLINK.md 9), switches to AUTO, waits in the hold,
   then releases the vehicle by making ``release_seq`` current (MAV_CMD_DO_SET_MISSION_CURRENT,
   falling back to MISSION_SET_CURRENT on firmware without the command);
4. records GLOBAL_POSITION_INT, MISSION_ITEM_REACHED and MISSION_CURRENT until
   the last timed waypoint is completed;
5. reports the distance of the track from the planned 3-D path (median, p95,
   max) and each timed waypoint's arrival against the plan's clock, writes the
   report as JSON and asserts the bounds stated in ``BOUNDS``.

The analysis functions are pure and tested below without a simulator.
"""

from __future__ import annotations

import math
import os
import queue
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from mavplan.fileio import write_json
from mavplan.geodesy import GeodeticOrigin, enu_to_geodetic, geodetic_to_enu
from mavplan.link.connection import mavlink
from mavplan.mission.items import Firmware, MissionItem, VehiclePlan, deg_to_e7

C = mavlink

#: What a flight must achieve to pass (metres, seconds).  MAVLINK.md 9.1: a naive
#: mission flew 7 m median / 43-47 m p95 / 60-84 m max from the planned path, and
#: arrived -0.4 .. +3.7 s against a 150 s plan; these bounds leave room for PX4's
#: larger switch distance (~70 m) and for the simple hand-built square.
BOUNDS = {"median_m": 30.0, "p95_m": 90.0, "max_m": 150.0, "duration_error_frac": 0.25}

ARDUPLANE_AUTO = 10  # ArduPlane custom_mode of AUTO
PX4_MAIN_AUTO, PX4_SUB_MISSION = 4, 4  # PX4 custom main/sub mode of AUTO.MISSION


# --------------------------------------------------------------------------- the plan to fly


@dataclass
class FlightPlan:
    """A mission plus what is needed to judge its flight (ENU metres around the home, seconds)."""

    plan: VehiclePlan
    origin: GeodeticOrigin  # the home: ENU (0, 0) and relative altitude 0
    hold_seq: int
    release_seq: int
    timed_seqs: list[int]  # NAV_WAYPOINTs of the timed part, in order
    timed_enu: np.ndarray  # (M, 3) their positions; z = height above home
    planned_s: np.ndarray  # (M,) planned time at each, from the first
    source: str


def hand_built_square(firmware: Firmware, home: tuple[float, float, float], *, airspeed: float = 20.0,
                      ground_ratio: float = 1.0, alt: float = 100.0, side_m: float = 600.0) -> FlightPlan:
    """Takeoff, speed, hold, lead-in, three 600-m legs of a square, final loiter (PX4: + landing).

    ``ground_ratio`` is ground speed / commanded airspeed (ArduPlane SITL 1.066, MAVLINK.md 9.1).
    """
    origin = GeodeticOrigin(home[0], home[1], home[2])
    items: list[MissionItem] = []

    def nav(command: int, e: float, n: float, z: float, **params) -> int:
        lat, lon, _ = enu_to_geodetic(e, n, 0.0, origin)
        items.append(MissionItem(seq=len(items), frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=command,
                                 x=deg_to_e7(float(lat)), y=deg_to_e7(float(lon)), z=z, **params))
        return len(items) - 1

    def do(command: int, **params) -> int:
        items.append(MissionItem(seq=len(items), frame=C.MAV_FRAME_MISSION, command=command, **params))
        return len(items) - 1

    if firmware is Firmware.ARDUPILOT:
        items.append(MissionItem(seq=0, frame=C.MAV_FRAME_GLOBAL_INT, command=C.MAV_CMD_NAV_WAYPOINT,
                                 x=deg_to_e7(home[0]), y=deg_to_e7(home[1]), z=home[2]))
    takeoff_p4 = math.nan if firmware is Firmware.PX4 else 0.0
    nav(C.MAV_CMD_NAV_TAKEOFF, 0.0, 300.0, 60.0, param1=15.0, param4=takeoff_p4)
    do(C.MAV_CMD_DO_CHANGE_SPEED, param1=0.0, param2=airspeed, param3=-1.0)
    hold = nav(C.MAV_CMD_NAV_LOITER_UNLIM, -300.0, 300.0, alt, param3=120.0)
    release = nav(C.MAV_CMD_NAV_WAYPOINT, -side_m / 2, side_m, alt)  # lead-in start, on the first leg's line
    corners = [(0.0, side_m), (side_m, side_m), (side_m, 0.0), (0.0, 0.0)]
    timed = [nav(C.MAV_CMD_NAV_WAYPOINT, e, n, alt) for e, n in corners]
    nav(C.MAV_CMD_NAV_LOITER_UNLIM, -200.0, 0.0, alt, param3=120.0)
    if firmware is Firmware.PX4:  # MIS_TKO_LAND_REQ: a fixed-wing mission needs a landing
        do(C.MAV_CMD_DO_LAND_START)
        nav(C.MAV_CMD_NAV_LOITER_TO_ALT, -600.0, 0.0, 40.0, param2=120.0)
        nav(C.MAV_CMD_NAV_LAND, 0.0, 0.0, 0.0, param4=math.nan)
    items[0] = MissionItem(**{**items[0].__dict__, "current": 1})
    timed_enu = np.array([[e, n, alt] for e, n in corners])
    legs = np.linalg.norm(np.diff(timed_enu, axis=0), axis=1)
    planned = np.concatenate([[0.0], np.cumsum(legs / (airspeed * ground_ratio))])
    plan = VehiclePlan(name="square", firmware=firmware, mission=items, home_lat_lon_alt=home)
    return FlightPlan(plan, origin, hold, release, timed, timed_enu, planned, "hand-built square")


def from_solution(path: Path, firmware: Firmware, sysid: int) -> FlightPlan:
    """The builder's mission for one UAV of a solution.json (MAVPLAN_SITL_SOLUTION)."""
    from mavplan.mission.builder import build_vehicle_plans
    from mavplan.solution import read_solution, scenario_of

    solution = read_solution(path)
    scenario = scenario_of(solution, source=str(path))
    built = build_vehicle_plans(solution, scenario, firmware=firmware)
    wanted = os.environ.get("MAVPLAN_SITL_UAV", "").strip()
    index = 0
    for u, (name, link) in enumerate(zip(scenario.uav_names, scenario.uav_links)):
        if (wanted and name == wanted) or (not wanted and link is not None and link.sysid == sysid):
            index = u
            break
    else:
        if wanted:
            pytest.fail(f"MAVPLAN_SITL_UAV={wanted} is not a UAV of {path} ({', '.join(scenario.uav_names)})")
    b = built[index]
    home_enu = scenario.uav_homes[index]
    lat, lon, h = enu_to_geodetic(*home_enu, scenario.origin)
    origin = GeodeticOrigin(float(lat), float(lon), float(h))
    points = np.asarray(b.speed.points, dtype=float) - home_enu
    return FlightPlan(
        plan=b.plan, origin=origin, hold_seq=b.release.hold_seq, release_seq=b.release_seq,
        timed_seqs=list(b.timed_seqs), timed_enu=points,
        planned_s=np.asarray(b.speed.times_s, dtype=float) - float(b.speed.times_s[0]),
        source=f"builder: {path} UAV {b.name}",
    )


# --------------------------------------------------------------------------- analysis (pure)


def distances_to_path(points: np.ndarray, path: np.ndarray) -> np.ndarray:
    """Shortest 3-D distance (m) from each of ``points`` (P, 3) to the polyline ``path`` (M, 3)."""
    p = np.asarray(points, dtype=float)[:, None, :]
    a, b = path[:-1][None], path[1:][None]
    ab = b - a
    t = np.clip(np.sum((p - a) * ab, axis=2) / np.maximum(np.sum(ab * ab, axis=2), 1e-12), 0.0, 1.0)
    nearest = a + t[..., None] * ab
    return np.min(np.linalg.norm(p - nearest, axis=2), axis=1)


def error_summary(errors: np.ndarray) -> dict:
    e = np.asarray(errors, dtype=float)
    return {"n": int(e.size), "median_m": float(np.median(e)), "p95_m": float(np.percentile(e, 95)),
            "max_m": float(np.max(e))}


def completion_times(seqs: list[int], current: list[tuple[float, int]], reached: list[tuple[float, int]]) -> list[float | None]:
    """When each mission item of ``seqs`` was completed: its MISSION_ITEM_REACHED, or the first
    MISSION_CURRENT beyond it (ArduPlane's REACHED is lossy, MAVLINK.md 9), whichever came first."""
    out: list[float | None] = []
    for seq in seqs:
        times = [t for t, s in reached if s == seq] + [t for t, s in current if s > seq]
        out.append(min(times) if times else None)
    return out


def timing_report(planned_s: np.ndarray, completed: list[float | None]) -> dict:
    """Arrival at each timed waypoint against the plan's clock, both counted from the first waypoint."""
    if completed[0] is None or any(c is None for c in completed):
        missing = [i for i, c in enumerate(completed) if c is None]
        return {"complete": False, "missing_waypoints": missing}
    flown = np.array([c - completed[0] for c in completed])
    errors = flown - planned_s
    duration = float(planned_s[-1])
    return {
        "complete": True,
        "planned_duration_s": duration,
        "flown_duration_s": float(flown[-1]),
        "duration_error_s": float(errors[-1]),
        "duration_error_frac": float(errors[-1] / duration) if duration > 0 else 0.0,
        "arrival_error_s": {"median": float(np.median(errors)), "max_abs": float(np.max(np.abs(errors)))},
        "in_order": bool(np.all(np.diff(flown) >= 0)),
    }


# --------------------------------------------------------------------------- talking to the simulator


@dataclass
class Recorder:
    """Collects, with receive times, the messages the flight test looks at, on its own thread."""

    q: queue.Queue
    positions: list[tuple[float, float, float, float]] = field(default_factory=list)  # t, lat, lon, rel alt
    current: list[tuple[float, int]] = field(default_factory=list)
    reached: list[tuple[float, int]] = field(default_factory=list)
    acks: list[tuple[float, int, int]] = field(default_factory=list)  # t, command, result
    texts: list[str] = field(default_factory=list)
    heartbeat: object | None = None
    boot_s: float = 0.0  # latest vehicle time (s since its boot)
    changed: threading.Condition = field(default_factory=threading.Condition)
    _stop: threading.Event = field(default_factory=threading.Event)

    def start(self) -> Recorder:
        threading.Thread(target=self._run, daemon=True, name="sitl-recorder").start()
        return self

    def stop(self) -> None:
        self._stop.set()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.q.get(timeout=0.2)
            except queue.Empty:
                continue
            if not hasattr(msg, "get_type"):
                continue
            # Time by the vehicle's clock (time_boot_ms), never the wall: a SITL at speed-up S runs S times
            # faster than the wall clock.  Messages without a time get the latest vehicle time seen.
            name = msg.get_type()
            boot_ms = getattr(msg, "time_boot_ms", None)
            if boot_ms is not None and name != "HEARTBEAT":
                self.boot_s = boot_ms / 1000.0
            t = self.boot_s
            with self.changed:
                if name == "GLOBAL_POSITION_INT":
                    self.positions.append((t, msg.lat / 1e7, msg.lon / 1e7, msg.relative_alt / 1000.0))
                elif name == "MISSION_CURRENT":
                    self.current.append((t, msg.seq))
                elif name == "MISSION_ITEM_REACHED":
                    self.reached.append((t, msg.seq))
                elif name == "COMMAND_ACK":
                    self.acks.append((t, msg.command, msg.result))
                elif name == "STATUSTEXT":
                    self.texts.append(msg.text)
                elif name == "HEARTBEAT" and msg.type == C.MAV_TYPE_FIXED_WING:
                    self.heartbeat = msg
                self.changed.notify_all()

    def wait(self, predicate, timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        with self.changed:
            while not predicate(self):
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise AssertionError(f"timed out after {timeout:g} s waiting for {what}; "
                                         f"last statustexts: {self.texts[-5:]}")
                self.changed.wait(min(remaining, 1.0))

    @property
    def armed(self) -> bool:
        return bool(self.heartbeat is not None and self.heartbeat.base_mode & C.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def current_seq(self) -> int | None:
        return self.current[-1][1] if self.current else None


def _command(sitl, command: int, *params: float) -> None:
    p = list(params) + [0.0] * (7 - len(params))
    sitl.link.send("command_long", sitl.sysid, sitl.compid, command, 0, *p)


def _request_streams(sitl) -> None:
    """Ask for positions at 5 Hz and MISSION_CURRENT at 2 Hz (both firmwares), and AP's legacy streams."""
    for msg_id, interval_us in ((C.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 200_000), (C.MAVLINK_MSG_ID_MISSION_CURRENT, 500_000)):
        _command(sitl, C.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us)
    if sitl.firmware is Firmware.ARDUPILOT:
        sitl.link.send("request_data_stream", sitl.sysid, sitl.compid, C.MAV_DATA_STREAM_ALL, 4, 1)


def _arm(sitl, rec: Recorder, timeout: float = 120.0) -> None:
    """ARM until the heartbeat says armed (ArduPlane refuses while its EKF settles)."""
    deadline = time.monotonic() + timeout
    while not rec.armed:
        if time.monotonic() > deadline:
            acks = [mavlink.enums["MAV_RESULT"][r].name for _, c, r in rec.acks if c == C.MAV_CMD_COMPONENT_ARM_DISARM]
            raise AssertionError(f"vehicle would not arm within {timeout:g} s; last arm acks: {acks[-3:]}; "
                                 f"statustexts: {rec.texts[-5:]}")
        _command(sitl, C.MAV_CMD_COMPONENT_ARM_DISARM, 1.0)
        try:
            rec.wait(lambda r: r.armed, 3.0, "armed")
        except AssertionError:
            continue


def _set_auto(sitl, rec: Recorder, timeout: float = 30.0) -> None:
    if sitl.firmware is Firmware.ARDUPILOT:
        params, wanted = (C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, ARDUPLANE_AUTO), ARDUPLANE_AUTO
    else:
        params = (C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_MAIN_AUTO, PX4_SUB_MISSION)
        wanted = (PX4_MAIN_AUTO << 16) | (PX4_SUB_MISSION << 24)
    deadline = time.monotonic() + timeout
    while not (rec.heartbeat is not None and rec.heartbeat.custom_mode == wanted):
        if time.monotonic() > deadline:
            raise AssertionError(f"vehicle did not switch to AUTO within {timeout:g} s; statustexts: {rec.texts[-5:]}")
        _command(sitl, C.MAV_CMD_DO_SET_MODE, *params)
        try:
            rec.wait(lambda r: r.heartbeat is not None and r.heartbeat.custom_mode == wanted, 2.0, "AUTO")
        except AssertionError:
            continue


def _home_of(sitl, rec: Recorder, timeout: float = 60.0) -> tuple[float, float, float]:
    """The vehicle's home (deg, deg, m AMSL) from HOME_POSITION, asked for with REQUEST_MESSAGE."""
    q = sitl.link.subscribe(sitl.sysid)
    try:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            _command(sitl, C.MAV_CMD_REQUEST_MESSAGE, C.MAVLINK_MSG_ID_HOME_POSITION)
            end = time.monotonic() + 2.0
            while time.monotonic() < end:
                try:
                    msg = q.get(timeout=0.5)
                except queue.Empty:
                    continue
                if hasattr(msg, "get_type") and msg.get_type() == "HOME_POSITION":
                    return msg.latitude / 1e7, msg.longitude / 1e7, msg.altitude / 1000.0
    finally:
        sitl.link.unsubscribe(q)
    raise AssertionError(f"no HOME_POSITION within {timeout:g} s (no GPS fix yet?)")


# --------------------------------------------------------------------------- the flight


@pytest.mark.timeout(900)
def test_generated_mission_flies_in_sitl(sitl, flight_timeout_s, report_dir):
    started = time.monotonic()
    rec = Recorder(sitl.link.subscribe(sitl.sysid)).start()
    try:
        _request_streams(sitl)
        home = _home_of(sitl, rec)
        solution_path = os.environ.get("MAVPLAN_SITL_SOLUTION", "").strip()
        if solution_path:
            fp = from_solution(Path(solution_path), sitl.firmware, sitl.sysid)
            offset = geodetic_to_enu(home[0], home[1], home[2], fp.origin)
            assert math.hypot(float(offset[0]), float(offset[1])) < 50.0, (
                f"the SITL home {home} is {offset} m from the plan's home {fp.origin}: start SITL at the scenario origin")
        else:
            ratio = 1.066 if sitl.firmware is Firmware.ARDUPILOT else 1.0
            fp = hand_built_square(sitl.firmware, home, ground_ratio=ratio)

        result = sitl.client.upload_plan(fp.plan)
        assert result.verified, f"upload did not verify: {result.error}"

        _arm(sitl, rec)
        _set_auto(sitl, rec)
        rec.wait(lambda r: r.current_seq == fp.hold_seq, flight_timeout_s, f"the hold (seq {fp.hold_seq})")
        hold_alt = float(fp.timed_enu[0, 2])
        rec.wait(lambda r: bool(r.positions) and abs(r.positions[-1][3] - hold_alt) < 15.0,
                 min(180.0, flight_timeout_s), f"hold altitude {hold_alt:g} m")
        released_at = rec.boot_s
        sitl.client.set_current(fp.release_seq)  # DO_SET_MISSION_CURRENT or MISSION_SET_CURRENT; MISSION_CURRENT confirms
        last = fp.timed_seqs[-1]
        remaining = flight_timeout_s - (time.monotonic() - started)
        rec.wait(lambda r: (r.current_seq or 0) > last or any(s == last for _, s in r.reached),
                 max(remaining, 1.0), f"completion of the last timed waypoint (seq {last})")
        with rec.changed:
            positions = list(rec.positions)
            current, reached = list(rec.current), list(rec.reached)
    finally:
        rec.stop()

    completed = completion_times(fp.timed_seqs, current, reached)
    timing = timing_report(fp.planned_s, completed)
    assert timing["complete"], f"timed waypoints never completed: {timing['missing_waypoints']}"
    t_first, t_last = completed[0], completed[-1]
    track = np.array([(t, la, lo, z) for t, la, lo, z in positions if t_first <= t <= t_last])
    assert len(track) >= 10, f"only {len(track)} GLOBAL_POSITION_INT between the first and last timed waypoint"
    east, north, _ = geodetic_to_enu(track[:, 1], track[:, 2], np.full(len(track), fp.origin.height_m), fp.origin)
    track_enu = np.column_stack([east, north, track[:, 3]])  # z: height above home, as in the plan
    errors = error_summary(distances_to_path(track_enu, fp.timed_enu))
    report = {
        "source": fp.source,
        "url": sitl.url,
        "firmware": sitl.firmware.value,
        "sysid": sitl.sysid,
        "mission_items": len(fp.plan.mission),
        "upload_s": round(result.seconds, 3),
        "set_current_via": sitl.client.set_current_via,
        "release_to_first_waypoint_s": round(t_first - released_at, 2),
        "cross_track": errors,
        "timing": timing,
        "bounds": BOUNDS,
    }
    path = write_json(Path(report_dir) / f"flight_{sitl.firmware.value}_sysid{sitl.sysid}.json", report)
    print(f"\nSITL flight report ({path}):\n"
          f"  cross-track median {errors['median_m']:.1f} m, p95 {errors['p95_m']:.1f} m, max {errors['max_m']:.1f} m "
          f"over {errors['n']} fixes\n"
          f"  duration {timing['flown_duration_s']:.1f} s flown vs {timing['planned_duration_s']:.1f} s planned "
          f"({timing['duration_error_s']:+.1f} s); arrival error median {timing['arrival_error_s']['median']:+.1f} s, "
          f"max |{timing['arrival_error_s']['max_abs']:.1f}| s")
    assert timing["in_order"]
    assert errors["median_m"] <= BOUNDS["median_m"], report
    assert errors["p95_m"] <= BOUNDS["p95_m"], report
    assert errors["max_m"] <= BOUNDS["max_m"], report
    assert abs(timing["duration_error_frac"]) <= BOUNDS["duration_error_frac"], report


# --------------------------------------------------------------------------- the analysis, without a simulator


def test_distance_to_path_is_the_perpendicular_distance_or_the_nearest_end():
    path = np.array([[0.0, 0.0, 100.0], [100.0, 0.0, 100.0], [100.0, 100.0, 100.0]])
    points = np.array([[50.0, 10.0, 100.0], [50.0, 0.0, 90.0], [-30.0, 40.0, 100.0], [110.0, 50.0, 100.0]])
    assert distances_to_path(points, path) == pytest.approx([10.0, 10.0, 50.0, 10.0])


def test_error_summary_reports_median_p95_and_max():
    s = error_summary(np.arange(101.0))
    assert (s["median_m"], s["p95_m"], s["max_m"], s["n"]) == (50.0, 95.0, 100.0, 101)


def test_completion_uses_the_earlier_of_reached_and_current_passing_beyond():
    current = [(10.0, 5), (20.0, 6), (30.0, 8), (40.0, 9)]
    reached = [(19.0, 5), (29.5, 7)]  # seq 6's REACHED was lost; 8 has none yet
    assert completion_times([5, 6, 7, 8, 9], current, reached) == [19.0, 30.0, 29.5, 40.0, None]


def test_timing_report_compares_arrivals_with_the_plans_clock():
    report = timing_report(np.array([0.0, 30.0, 60.0]), [100.0, 131.0, 166.0])
    assert report["complete"] and report["in_order"]
    assert report["duration_error_s"] == pytest.approx(6.0)
    assert report["duration_error_frac"] == pytest.approx(0.1)
    assert report["arrival_error_s"]["max_abs"] == pytest.approx(6.0)
    assert timing_report(np.array([0.0, 30.0]), [100.0, None]) == {"complete": False, "missing_waypoints": [1]}


@pytest.mark.parametrize("firmware", [Firmware.ARDUPILOT, Firmware.PX4])
def test_hand_built_square_is_accepted_and_read_back_by_the_mock_vehicle(firmware):
    """The hand-built SITL mission passes the firmware's upload validation (mock vehicle + MissionClient)."""
    from mavplan.link.client import connect
    from mavplan.link.mock_vehicle import SITL_HOME, MockFleet, MockVehicleConfig

    fp = hand_built_square(firmware, SITL_HOME, ground_ratio=1.066)
    assert fp.release_seq == fp.hold_seq + 1 and fp.timed_seqs[0] == fp.release_seq + 1
    with MockFleet([MockVehicleConfig(firmware=firmware, heartbeat_interval_s=0.2)]) as fleet:
        link, client = connect(fleet.urls[0])
        try:
            client.wait_heartbeat(5.0)
            result = client.upload_plan(fp.plan)
            assert result.verified, result.error
            client.set_current(fp.release_seq)
            assert fleet.vehicles[0].current_seq == fp.release_seq
        finally:
            client.close()
            link.close()
    corners = fp.timed_enu
    assert np.allclose(np.diff(fp.planned_s), 600.0 / (20.0 * 1.066))
    assert corners.shape == (4, 3)


@pytest.mark.parametrize("firmware", [Firmware.ARDUPILOT, Firmware.PX4])
def test_builder_mission_from_a_solution_file_is_picked_by_sysid_and_verifies_on_the_mock(firmware, tmp_path):
    """``MAVPLAN_SITL_SOLUTION`` path: missions/plane_sitl.yaml with straight-line trajectories."""
    from mavplan.check import worst_case_rates
    from mavplan.link.client import connect
    from mavplan.link.mock_vehicle import MockFleet, MockVehicleConfig
    from mavplan.model import NO_GT
    from mavplan.scenario import load_scenario
    from mavplan.solution import Solution, write_solution

    scenario = load_scenario(Path(__file__).resolve().parents[1] / "missions" / "plane_sitl.yaml")
    n = scenario.n_slots
    t = np.linspace(0.0, 1.0, n + 1)[None, :, None]
    trajectories = scenario.starts[:, None, :] * (1 - t) + scenario.ends[:, None, :] * t
    schedule = np.full((n, scenario.n_uavs), NO_GT, dtype=int)
    power = np.full((scenario.n_gts, n), scenario.radio.p_mean_w)
    rates = worst_case_rates(trajectories, schedule, power, scenario)
    solution = Solution(
        scenario_name=scenario.name, scheme="no-opt", slot_s=scenario.slot_s, uav_names=list(scenario.uav_names),
        trajectories=trajectories, gt_names=list(scenario.gt_names), schedule=schedule, power_w=power,
        throughput_bits_per_hz=float(scenario.slot_s * rates.sum()), scenario_document=scenario.document,
    )
    path = write_solution(solution, tmp_path / "solution.json")

    fp = from_solution(path, firmware, sysid=2)
    assert fp.source.endswith("UAV uav2")
    assert fp.planned_s[0] == 0.0 and fp.planned_s[-1] == pytest.approx(scenario.horizon_s, rel=0.05)
    assert np.allclose(fp.timed_enu[0], scenario.starts[1], atol=1.0)  # uav2 starts at (-1200, -600, 120)
    with MockFleet([MockVehicleConfig(sysid=2, firmware=firmware, home=fp.plan.home_lat_lon_alt,
                                      heartbeat_interval_s=0.2)]) as fleet:
        link, client = connect(fleet.urls[0])
        try:
            client.wait_heartbeat(5.0)
            result = client.upload_plan(fp.plan)
            assert result.verified, result.error
            client.set_current(fp.release_seq)
        finally:
            client.close()
            link.close()
        stored = fleet.vehicles[0].items()
    assert [stored[s].command for s in fp.timed_seqs] == [C.MAV_CMD_NAV_WAYPOINT] * len(fp.timed_seqs)
    assert stored[fp.hold_seq].command == C.MAV_CMD_NAV_LOITER_UNLIM
