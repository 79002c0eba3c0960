"""Fly one hold circle on any MAVLink vehicle and judge it: radius, period, phase drift.

Used to hold the mock vehicle's loiters against recordings of the real
firmware (``tests/link/mock_vehicle/recordings/``, ``sitl_tests/record_holds.py``,
``sitl_tests/test_hold_vs_mock.py``): :func:`fly_hold` flies the real
ArduPlane SITL and the mock the same way, over their own MAVLink links, and
:func:`hold_figures` judges both from positions only (what a ground station sees).

Flying (:func:`fly_hold`):

1. set the simulated wind (``SIM_WIND_SPD`` / ``SIM_WIND_DIR`` / ``SIM_WIND_TURB``)
   and any other parameters by PARAM_SET, which ArduPlane SITL and the mock both take;
2. upload :func:`hold_mission` (home, NAV_TAKEOFF, DO_CHANGE_SPEED, one
   NAV_LOITER_UNLIM of ``radius_m`` at ``alt_m`` above home, ``center_ne`` from home);
3. switch to AUTO and arm (retrying while the vehicle refuses, bounded);
4. once the vehicle is on the hold item and within 1.5 radii of its centre,
   wait ``settle_s`` vehicle seconds, then record GLOBAL_POSITION_INT, ATTITUDE,
   NAV_CONTROLLER_OUTPUT and VFR_HUD for ``record_s`` vehicle seconds.

Times are the vehicle's ``time_boot_ms``; positions are metres north / east
of the home given.

Judging (:func:`hold_figures`):

A track is the vehicle's own clock (s) and its position, metres north / east
of any fixed point.  The circle's centre and radius are a least-squares fit
(Kasa's algebraic fit); the period comes from the times at which the
aircraft completes each whole circle about that centre (a straight line
through them), so it is the mean over every circle recorded, not one
circle's, and does not depend on where on the circle the recording starts.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from mavplan.link.connection import mavlink, open_connection
from mavplan.link.mock_vehicle.flight import LocalFrame
from mavplan.mission.items import MissionItem, deg_to_e7

if TYPE_CHECKING:
    from mavplan.link.mock_vehicle.config import MockVehicleConfig


@dataclass(frozen=True)
class HoldFigures:
    """One recorded hold: ``radius_m`` (mean distance from the fitted centre), its 5th / 95th
    percentiles, ``period_s`` (vehicle seconds per circle), ``circles`` (how many were recorded),
    ``center_ne`` (m) and ``groundspeed_m_s`` (mean)."""

    radius_m: float
    radius_p5_m: float
    radius_p95_m: float
    period_s: float
    circles: float
    center_ne: tuple[float, float]
    groundspeed_m_s: float

    def to_json(self) -> dict:
        out = asdict(self)
        out["center_ne"] = list(self.center_ne)
        return {k: (round(v, 3) if isinstance(v, float) else [round(x, 2) for x in v] if isinstance(v, list) else v)
                for k, v in out.items()}


def fit_circle(north: np.ndarray, east: np.ndarray) -> tuple[float, float, float]:
    """(centre north, centre east, radius) m of the least-squares circle through the points."""
    a = np.column_stack([2.0 * north, 2.0 * east, np.ones_like(north)])
    b = north**2 + east**2
    (cn, ce, c), *_ = np.linalg.lstsq(a, b, rcond=None)
    return float(cn), float(ce), float(math.sqrt(max(c + cn * cn + ce * ce, 0.0)))


def hold_figures(t_s: np.ndarray, north: np.ndarray, east: np.ndarray) -> HoldFigures:
    """Figures of a track that circles one hold (at least one full circle; seconds and metres)."""
    t_s, north, east = (np.asarray(x, dtype=float) for x in (t_s, north, east))
    if len(t_s) < 20:
        raise ValueError(f"a hold track of {len(t_s)} points: expected at least 20")
    cn, ce, _ = fit_circle(north, east)
    dist = np.hypot(north - cn, east - ce)
    angle = np.unwrap(np.arctan2(east - ce, north - cn))
    turned = abs(angle[-1] - angle[0]) / (2 * math.pi)
    if turned < 1.0:
        raise ValueError(f"the track turns {turned:.2f} circles about its centre: expected at least one")
    # Whole circles only: in wind the angular rate varies around the circle, so a fit over a fraction
    # of a circle more would depend on where the recording starts.  The time of each whole turn from
    # the first point is interpolated; the period is the mean of (t_k - t_0) / k's least-squares line.
    sign = 1.0 if angle[-1] >= angle[0] else -1.0
    turns = sign * (angle - angle[0]) / (2 * math.pi)
    k = np.arange(1, int(math.floor(turns.max())) + 1)
    t_k = np.interp(k, np.maximum.accumulate(turns), t_s)
    period = float(np.polyfit(np.concatenate([[0.0], k]), np.concatenate([[t_s[0]], t_k]), 1)[0])
    step = np.hypot(np.diff(north), np.diff(east))
    dt = np.diff(t_s)
    speed = float(step.sum() / dt.sum()) if dt.sum() > 0 else 0.0
    return HoldFigures(
        radius_m=float(dist.mean()), radius_p5_m=float(np.percentile(dist, 5)), radius_p95_m=float(np.percentile(dist, 95)),
        period_s=period, circles=float(turned), center_ne=(cn, ce), groundspeed_m_s=speed,
    )


def phase_drift_s_per_circle(a: HoldFigures, b: HoldFigures) -> float:
    """How far two holds' passes drift apart per circle, s: the difference of their periods."""
    return abs(a.period_s - b.period_s)


# --------------------------------------------------------------------------- flying a hold

C = mavlink
AP_AUTO = 10
HOLD_SEQ = 3


def hold_mission(home: tuple[float, float, float], *, center_ne: tuple[float, float] = (400.0, 0.0),
                 radius_m: float = 80.0, alt_m: float = 120.0, airspeed_m_s: float = 22.0) -> list[MissionItem]:
    """ArduPilot mission: 0 home, 1 NAV_TAKEOFF to ``alt_m``, 2 DO_CHANGE_SPEED, 3 the hold (clockwise)."""
    frame = LocalFrame(*home)
    lat, lon = frame.to_lat_lon(*center_ne)
    rel = C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    return [
        MissionItem(seq=0, frame=C.MAV_FRAME_GLOBAL_INT, command=C.MAV_CMD_NAV_WAYPOINT, current=1,
                    x=deg_to_e7(home[0]), y=deg_to_e7(home[1]), z=home[2]),
        MissionItem(seq=1, frame=rel, command=C.MAV_CMD_NAV_TAKEOFF, param1=15.0,
                    x=deg_to_e7(home[0]), y=deg_to_e7(home[1]), z=alt_m),
        MissionItem(seq=2, frame=C.MAV_FRAME_MISSION, command=C.MAV_CMD_DO_CHANGE_SPEED, param1=0.0,
                    param2=airspeed_m_s, param3=-1.0),
        MissionItem(seq=HOLD_SEQ, frame=rel, command=C.MAV_CMD_NAV_LOITER_UNLIM, param3=radius_m,
                    x=deg_to_e7(lat), y=deg_to_e7(lon), z=alt_m),
    ]


@dataclass
class HoldRecording:
    """What :func:`fly_hold` recorded (vehicle seconds; metres north / east of home; degrees; m/s)."""

    t_s: list[float] = field(default_factory=list)
    north: list[float] = field(default_factory=list)
    east: list[float] = field(default_factory=list)
    up: list[float] = field(default_factory=list)
    roll_deg: list[tuple[float, float]] = field(default_factory=list)  # (t, roll)
    nav_roll_deg: list[tuple[float, float]] = field(default_factory=list)  # (t, demanded roll)
    airspeed: list[tuple[float, float, float]] = field(default_factory=list)  # (t, airspeed, groundspeed)

    def figures(self) -> HoldFigures:
        return hold_figures(np.array(self.t_s), np.array(self.north), np.array(self.east))

    def turn_figures(self) -> dict:
        """Mean bank flown and demanded, airspeed reported and ground speed over the recording."""
        out: dict = {}
        if self.roll_deg:
            out["roll_deg"] = float(np.mean([r for _, r in self.roll_deg]))
        if self.nav_roll_deg:
            out["nav_roll_deg"] = float(np.mean([r for _, r in self.nav_roll_deg]))
        if self.airspeed:
            out["airspeed_m_s"] = float(np.mean([a for _, a, _ in self.airspeed]))
            out["groundspeed_m_s"] = float(np.mean([g for _, _, g in self.airspeed]))
        return out


class _Recorder:
    """Turns a vehicle's messages into a :class:`HoldRecording` (see :func:`fly_hold`, step 4)."""

    def __init__(self, home, center_ne, radius_m: float, settle_s: float, record_s: float, say) -> None:
        self.frame = LocalFrame(*home)
        self.center_ne, self.radius_m, self.settle_s, self.record_s, self.say = center_ne, radius_m, settle_s, record_s, say
        self.rec = HoldRecording()
        self.seq = 0
        self.t_start: float | None = None  # vehicle s: recording from, to
        self.t_end = math.inf

    def feed(self, msg) -> bool:
        """Take one message; True once the recording is complete."""
        rec, kind = self.rec, msg.get_type()
        if kind == "MISSION_CURRENT":
            self.seq = msg.seq
            return False
        t = float(getattr(msg, "time_boot_ms", 0)) / 1000.0
        if kind == "GLOBAL_POSITION_INT":
            n, e = self.frame.to_ne(msg.lat * 1e-7, msg.lon * 1e-7)
            if self.t_start is None:
                if self.seq == HOLD_SEQ and math.hypot(n - self.center_ne[0], e - self.center_ne[1]) < 1.5 * self.radius_m:
                    self.t_start = t + self.settle_s
                    self.t_end = self.t_start + self.record_s
                    self.say(f"on the hold at {t:.0f} s, recording from {self.t_start:.0f} s")
                return False
            if t < self.t_start or (rec.t_s and t <= rec.t_s[-1]):
                return False
            if t > self.t_end:
                return True
            rec.t_s.append(t)
            rec.north.append(n)
            rec.east.append(e)
            rec.up.append(msg.relative_alt / 1000.0)
        elif self.t_start is None:
            return False
        elif kind == "ATTITUDE" and t >= self.t_start:
            rec.roll_deg.append((t, math.degrees(msg.roll)))
        elif kind == "NAV_CONTROLLER_OUTPUT" and rec.t_s:
            rec.nav_roll_deg.append((rec.t_s[-1], float(msg.nav_roll)))
        elif kind == "VFR_HUD" and rec.t_s:
            rec.airspeed.append((rec.t_s[-1], float(msg.airspeed), float(msg.groundspeed)))
        return False


def _wait(conn, what: str, predicate, timeout_s: float):
    """Messages until ``predicate(msg)`` is true; AssertionError naming ``what`` after ``timeout_s`` wall s."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = conn.recv_match(blocking=True, timeout=0.5)
        if msg is not None and predicate(msg):
            return msg
    raise AssertionError(f"no {what} within {timeout_s:.0f} s")


def _upload(conn, sysid: int, items: list[MissionItem], timeout_s: float = 60.0) -> None:
    """Upload ``items``; NO_SPACE (ArduPilot's storage is not up for its first seconds) is retried."""
    conn.mav.mission_count_send(sysid, 1, len(items), C.MAV_MISSION_TYPE_MISSION)
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        msg = conn.recv_match(type=["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"], blocking=True, timeout=1.0)
        if msg is None:
            continue
        if msg.get_type() == "MISSION_ACK":
            if msg.type == C.MAV_MISSION_INVALID_SEQUENCE:
                continue  # ArduPilot: an item sent twice (a re-request crossed it); the transfer goes on
            if msg.type == C.MAV_MISSION_NO_SPACE:
                time.sleep(1.0)
                conn.mav.mission_count_send(sysid, 1, len(items), C.MAV_MISSION_TYPE_MISSION)
                continue
            if msg.type != C.MAV_MISSION_ACCEPTED:
                raise AssertionError(f"mission upload answered {msg.type}")
            return
        it = items[msg.seq]
        conn.mav.mission_item_int_send(sysid, 1, it.seq, it.frame, it.command, it.current, it.autocontinue,
                                       it.param1, it.param2, it.param3, it.param4, it.x, it.y, it.z,
                                       C.MAV_MISSION_TYPE_MISSION)
    raise AssertionError(f"mission upload not acknowledged within {timeout_s:.0f} s")


def fly_hold(url: str, home: tuple[float, float, float], *, wind: tuple[float, float, float] = (0.0, 0.0, 0.0),
             center_ne: tuple[float, float] = (400.0, 0.0), radius_m: float = 80.0, alt_m: float = 120.0,
             airspeed_m_s: float = 22.0, settle_s: float = 60.0, record_s: float = 260.0,
             params: dict[str, float] | None = None, wall_timeout_s: float = 600.0, progress=None) -> HoldRecording:
    """Fly :func:`hold_mission` on the vehicle at ``url`` in ``wind`` (m/s, degrees from, m/s turbulence),
    with ``params`` set first (PARAM_SET, e.g. ``{"NAVL1_PERIOD": 20}``)."""
    conn = open_connection(url)
    say = progress or (lambda _text: None)
    try:
        conn.mav.heartbeat_send(C.MAV_TYPE_GCS, C.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = _wait(conn, f"autopilot heartbeat on {url}",
                   lambda m: m.get_type() == "HEARTBEAT" and m.type == C.MAV_TYPE_FIXED_WING, 60.0)
        sysid = hb.get_srcSystem()
        settings = {**dict(zip(("SIM_WIND_SPD", "SIM_WIND_DIR", "SIM_WIND_TURB"), wind)), **(params or {})}
        for name, value in settings.items():
            conn.mav.param_set_send(sysid, 1, name.encode(), float(value), C.MAV_PARAM_TYPE_REAL32)
            _wait(conn, f"PARAM_VALUE {name}", lambda m, n=name: m.get_type() == "PARAM_VALUE" and m.param_id == n, 20.0)
        for msg_id, interval_us in ((C.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 1e5), (C.MAVLINK_MSG_ID_ATTITUDE, 1e5),
                                    (C.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT, 1e5), (C.MAVLINK_MSG_ID_VFR_HUD, 2e5)):
            conn.mav.command_long_send(sysid, 1, C.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, interval_us, 0, 0, 0, 0, 0)
        items = hold_mission(home, center_ne=center_ne, radius_m=radius_m, alt_m=alt_m, airspeed_m_s=airspeed_m_s)
        _upload(conn, sysid, items)
        say(f"{url}: mission uploaded, arming")
        deadline = time.monotonic() + 180.0
        armed = False
        while not armed:
            if time.monotonic() > deadline:
                raise AssertionError(f"{url}: not armed within 180 s")
            conn.mav.command_long_send(sysid, 1, C.MAV_CMD_DO_SET_MODE, 0, 1, AP_AUTO, 0, 0, 0, 0, 0)
            conn.mav.command_long_send(sysid, 1, C.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            end = time.monotonic() + 2.0
            while time.monotonic() < end and not armed:
                m = conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
                armed = m is not None and m.get_srcSystem() == sysid and bool(m.base_mode & C.MAV_MODE_FLAG_SAFETY_ARMED)
        say(f"{url}: armed, flying to the hold")
        recorder = _Recorder(home, center_ne, radius_m, settle_s, record_s, lambda text: say(f"{url}: {text}"))
        wall_deadline = time.monotonic() + wall_timeout_s
        while True:
            if time.monotonic() > wall_deadline:
                raise AssertionError(f"{url}: the hold recording did not finish in {wall_timeout_s:.0f} s "
                                     f"(seq {recorder.seq}, {len(recorder.rec.t_s)} positions)")
            msg = conn.recv_match(blocking=True, timeout=0.5)
            if msg is not None and msg.get_srcSystem() == sysid and recorder.feed(msg):
                return recorder.rec
    finally:
        conn.close()


def fly_hold_offline(config: MockVehicleConfig, *, wind: tuple[float, float, float] = (0.0, 0.0, 0.0),
                     center_ne: tuple[float, float] = (400.0, 0.0), radius_m: float = 80.0, alt_m: float = 120.0,
                     airspeed_m_s: float = 22.0, settle_s: float = 60.0, record_s: float = 260.0,
                     params: dict[str, float] | None = None, max_sim_s: float = 3600.0) -> HoldRecording:
    """:func:`fly_hold` on a mock autopilot in this process, on a stepped clock (no sockets, no wall time).

    The same parameters, mission, mode and arming commands reach the mock's :class:`Autopilot` as
    MAVLink messages, and the same messages it streams are recorded; only the link is left out, so
    the result does not depend on how busy the machine is.  ArduPilot vehicles only.
    """
    from mavplan.link.mock_vehicle.autopilot import Autopilot

    clock = [0.0]
    items = hold_mission(config.vehicle_home, center_ne=center_ne, radius_m=radius_m, alt_m=alt_m,
                         airspeed_m_s=airspeed_m_s)
    current = [1]
    sent: list = []
    pilot = Autopilot(config, send=sent.append, items=lambda: items, get_current=lambda: current[0],
                      set_current=lambda seq: current.__setitem__(0, seq), statustext_log=[], wall=lambda: clock[0])
    settings = {**dict(zip(("SIM_WIND_SPD", "SIM_WIND_DIR", "SIM_WIND_TURB"), wind)), **(params or {})}
    for name, value in settings.items():
        pilot.handle(C.MAVLink_param_set_message(config.sysid, 1, name.encode(), float(value), C.MAV_PARAM_TYPE_REAL32),
                     (255, 190), clock[0])

    def command(cmd: int, *p: float) -> int | None:
        msg = C.MAVLink_command_long_message(config.sysid, 1, cmd, 0, *(list(p) + [0.0] * (7 - len(p))))
        answer = pilot.command(msg, (255, 190), clock[0])
        return None if answer is None else answer[0]

    for msg_id, interval_us in ((C.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 1e5), (C.MAVLINK_MSG_ID_ATTITUDE, 1e5),
                                (C.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT, 1e5), (C.MAVLINK_MSG_ID_VFR_HUD, 2e5)):
        command(C.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us)
    recorder = _Recorder(config.vehicle_home, center_ne, radius_m, settle_s, record_s, lambda _text: None)
    step_wall = 0.2 / pilot.clock.speedup  # 0.2 sim s per tick

    def send_current() -> None:
        sent.append(C.MAVLink_mission_current_message(current[0]))

    armed = False
    while clock[0] * pilot.clock.speedup < max_sim_s:
        clock[0] += step_wall
        pilot.tick(clock[0], send_current)
        if not armed:
            command(C.MAV_CMD_DO_SET_MODE, 1, AP_AUTO)
            armed = command(C.MAV_CMD_COMPONENT_ARM_DISARM, 1) == C.MAV_RESULT_ACCEPTED and pilot.armed
        for msg in sent:
            if recorder.feed(msg):
                return recorder.rec
        sent.clear()
    raise AssertionError(f"the mock's hold recording did not finish in {max_sim_s:.0f} sim s "
                         f"(seq {recorder.seq}, {len(recorder.rec.t_s)} positions)")
