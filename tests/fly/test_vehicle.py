"""One vehicle's view of its link (mavplan.fly.vehicle): what its reader thread makes of real MAVLink.

Messages are framed and parsed by pymavlink and queued to the reader thread as
the link delivers them (tests/fly/wire.py); nothing is sent over a socket.
"""

from __future__ import annotations

import pytest

from mavplan.fly.ardupilot import ArduPilot
from mavplan.fly.vehicle import Vehicle
from mavplan.link.connection import mavlink

from .wire import QueueLink, parsed, wait_for

_AUTO, _LOITER = 10, 12  # ArduPlane custom modes


def _param_value(name: str, value: float):
    return parsed(mavlink.MAVLink_param_value_message(name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32, 1, 0))


def _position(boot_ms: int, lat_e7: int = 473977420, lon_e7: int = 85455940):
    return parsed(mavlink.MAVLink_global_position_int_message(boot_ms, lat_e7, lon_e7, 600_000, 100_000, 0, 0, 0, 0))


def _heartbeat(custom_mode: int):
    return parsed(mavlink.MAVLink_heartbeat_message(
        mavlink.MAV_TYPE_FIXED_WING, mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA,
        mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_SAFETY_ARMED, custom_mode,
        mavlink.MAV_STATE_ACTIVE, 3))


def test_a_parameter_echo_queued_before_the_set_is_not_taken_for_its_answer(fleet):
    """A read answered twice (a link that duplicates, a read retried) leaves one PARAM_VALUE queued.
    A PARAM_SET the vehicle never answers must not be confirmed by it."""
    def answer(name, args):
        if name == "param_request_read":
            return [_param_value("NAVL1_PERIOD", 17.0)] * 2
        return []  # PARAM_SET: never echoed

    link = QueueLink(answer)
    v = Vehicle(fleet.uavs[0], link, ArduPilot(), fleet.origin, sysid=1, compid=1)
    try:
        assert v.read_parameters(["NAVL1_PERIOD"], timeout_s=1.0, retries=0) == {"NAVL1_PERIOD": 17.0}
        wait_for(lambda: v.telemetry.messages == 2, "read both answers")
        assert not v.set_parameter("NAVL1_PERIOD", 17.0, timeout_s=0.3, retries=1)
    finally:
        v.close()
    assert [name for name, _ in link.sent].count("param_set") == 2  # the first try and one retry


def test_a_parameter_set_is_confirmed_by_its_own_echo(fleet):
    link = QueueLink(lambda name, args: [_param_value("NAVL1_PERIOD", 15.0)] if name == "param_set" else [])
    v = Vehicle(fleet.uavs[0], link, ArduPilot(), fleet.origin, sysid=1, compid=1)
    try:
        assert v.set_parameter("NAVL1_PERIOD", 15.0, timeout_s=2.0, retries=0)
    finally:
        v.close()


def test_a_mode_change_is_dated_by_the_last_position_before_its_first_heartbeat(fleet):
    """fly looks for the firmware's reason around a mode change, not around when its own loop noticed it."""
    link = QueueLink()
    v = Vehicle(fleet.uavs[0], link, ArduPilot(), fleet.origin, sysid=1, compid=1)
    try:
        link.q.put(parsed(mavlink.MAVLink_gps_raw_int_message(0, 6, 0, 0, 0, 121, 200, 0, 0, 10)))
        for msg in (_position(5000), _heartbeat(_AUTO), _position(6000), _position(7000), _heartbeat(_LOITER),
                    _position(8000), _heartbeat(_LOITER)):
            link.q.put(msg)
        wait_for(lambda: v.telemetry.messages == 8, "read all eight messages")
    finally:
        v.close()
    assert v.telemetry.mode == "LOITER"
    assert v.telemetry.mode_since_boot_s == 7.0  # the second LOITER heartbeat does not move it


def test_a_silent_vehicles_clock_coasts_piece_by_piece_at_the_paces_set(fleet):
    """Out of contact, the clock runs at each pace from when it was set (a loaded machine's SIH: 0.5 for
    150 wall s, then 2.5 when the load lifts), not at the newest pace times the whole silence."""
    v = Vehicle(fleet.uavs[0], QueueLink(lambda name, args: []), ArduPilot(), fleet.origin, sysid=1, compid=1)
    try:
        for i in range(50):  # 5 wall s of reports at 10 Hz, 3 vehicle s per wall s
            v.clock.add(100.0 + i / 10.0, 50.0 + 3.0 * i / 10.0)
        last, b_last = 104.9, 50.0 + 3.0 * 4.9
        v.telemetry.last_heard_wall = last
        assert v.now_boot_s(now=last + 1.0) == pytest.approx(b_last + 3.0, abs=0.01)  # heard 1 s ago: the fit
        v.coast(0.5, now=last + 2.5)  # silent over CLOCK_FRESH_S (2 s): counted on from last + 2 s
        v.coast(0.5, now=last + 100.0)
        v.coast(2.5, now=last + 150.0)
        assert v.coast_rate == 2.5
        # 2 s on the fit (3), 148 s at 0.5, 10 s at 2.5
        assert v.now_boot_s(now=last + 160.0) == pytest.approx(b_last + 2 * 3.0 + 148 * 0.5 + 10 * 2.5, abs=0.01)
        v.coast(None)  # heard again: the fit's line
        assert v.coast_rate is None
        assert v.now_boot_s(now=last + 1.0) == pytest.approx(b_last + 3.0, abs=0.01)
    finally:
        v.close()
