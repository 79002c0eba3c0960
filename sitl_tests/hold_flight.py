"""Fly one hold circle on any MAVLink vehicle (real ArduPlane SITL or the mock) and record it.

The same driver flies both, over the vehicle's own link, so that a recording
of the real firmware and one of the mock are made the same way:

1. set the simulated wind (``SIM_WIND_SPD`` / ``SIM_WIND_DIR`` / ``SIM_WIND_TURB``
   by PARAM_SET, which ArduPlane SITL and the mock both take);
2. upload :func:`hold_mission` (home, NAV_TAKEOFF, DO_CHANGE_SPEED, one
   NAV_LOITER_UNLIM of ``radius_m`` at ``alt_m`` above home, ``center_ne`` from home);
3. switch to AUTO and arm (retrying while the vehicle refuses, bounded);
4. once the vehicle is on the hold item and within 1.5 radii of its centre,
   wait ``settle_s`` vehicle seconds, then record GLOBAL_POSITION_INT, ATTITUDE,
   NAV_CONTROLLER_OUTPUT and VFR_HUD for ``record_s`` vehicle seconds.

Times are the vehicle's ``time_boot_ms``; positions are metres north / east
of the home given.  :func:`mavplan.link.mock_vehicle.holds.hold_figures`
turns a recording into radius, period and phase.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from mavplan.link.connection import mavlink, open_connection
from mavplan.link.mock_vehicle.flight import LocalFrame
from mavplan.link.mock_vehicle.holds import HoldFigures, hold_figures
from mavplan.mission.items import MissionItem, deg_to_e7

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
             wall_timeout_s: float = 600.0, progress=None) -> HoldRecording:
    """Fly :func:`hold_mission` on the vehicle at ``url`` in ``wind`` (m/s, degrees from, m/s turbulence)."""
    conn = open_connection(url)
    say = progress or (lambda _text: None)
    try:
        conn.mav.heartbeat_send(C.MAV_TYPE_GCS, C.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = _wait(conn, f"autopilot heartbeat on {url}",
                   lambda m: m.get_type() == "HEARTBEAT" and m.type == C.MAV_TYPE_FIXED_WING, 60.0)
        sysid = hb.get_srcSystem()
        for name, value in zip(("SIM_WIND_SPD", "SIM_WIND_DIR", "SIM_WIND_TURB"), wind):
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
        frame = LocalFrame(*home)
        rec = HoldRecording()
        seq, t_start = 0, None
        t_end = None
        wall_deadline = time.monotonic() + wall_timeout_s
        while True:
            if time.monotonic() > wall_deadline:
                raise AssertionError(f"{url}: the hold recording did not finish in {wall_timeout_s:.0f} s "
                                     f"(seq {seq}, {len(rec.t_s)} positions)")
            msg = conn.recv_match(blocking=True, timeout=0.5)
            if msg is None or msg.get_srcSystem() != sysid:
                continue
            kind = msg.get_type()
            if kind == "MISSION_CURRENT":
                seq = msg.seq
                continue
            t = getattr(msg, "time_boot_ms", None)
            if kind == "GLOBAL_POSITION_INT":
                n, e = frame.to_ne(msg.lat * 1e-7, msg.lon * 1e-7)
                if t_start is None:
                    if seq == HOLD_SEQ and math.hypot(n - center_ne[0], e - center_ne[1]) < 1.5 * radius_m:
                        t_start = t / 1000.0 + settle_s
                        t_end = t_start + record_s
                        say(f"{url}: on the hold at {t / 1000.0:.0f} s, recording from {t_start:.0f} s")
                    continue
                ts = t / 1000.0
                if ts < t_start:
                    continue
                if rec.t_s and ts <= rec.t_s[-1]:
                    continue
                if ts > t_end:
                    return rec
                rec.t_s.append(ts)
                rec.north.append(n)
                rec.east.append(e)
                rec.up.append(msg.relative_alt / 1000.0)
            elif t_start is None:
                continue
            elif kind == "ATTITUDE" and t / 1000.0 >= t_start:
                rec.roll_deg.append((t / 1000.0, math.degrees(msg.roll)))
            elif kind == "NAV_CONTROLLER_OUTPUT" and rec.t_s:
                rec.nav_roll_deg.append((rec.t_s[-1], float(msg.nav_roll)))
            elif kind == "VFR_HUD" and rec.t_s:
                rec.airspeed.append((rec.t_s[-1], float(msg.airspeed), float(msg.groundspeed)))
    finally:
        conn.close()
