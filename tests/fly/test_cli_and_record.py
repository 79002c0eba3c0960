"""``mavplan fly`` bad input (exit 2, no traceback, the key named) and the tlog format."""

from __future__ import annotations

import socket

import pytest
from click.testing import CliRunner

from mavplan.cli import cli
from mavplan.fly.record import TlogWriter
from mavplan.link.connection import mavlink, mavutil


@pytest.mark.parametrize(
    ("args", "names"),
    [
        (["fly", "no/such/dir"], "DIR"),
        (["fly", "{dir}", "--link", "uav1"], "--link"),
        (["fly", "{dir}", "--link", "uav9=tcp:127.0.0.1:5760"], "uav9"),
        (["fly", "{dir}", "--link", "uav1=ftp:nowhere"], "--link uav1"),
        (["fly", "{dir}", "--sim-wind", "6,0"], "--sim-wind"),
    ],
)
def test_bad_input_exits_2_naming_the_key(plane_sitl_dir, args, names):
    args = [a.replace("{dir}", str(plane_sitl_dir)) for a in args]
    result = CliRunner().invoke(cli, args)
    assert result.exit_code == 2, result.output
    assert names in result.output and "Traceback" not in result.output


def test_no_vehicle_on_the_link_is_a_failure_before_anything_moves(plane_sitl_dir, tmp_path):
    with socket.socket() as s:  # a port nobody listens on: the TCP connect is refused
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as u:
        u.bind(("127.0.0.1", 0))
        uport = u.getsockname()[1]
    result = CliRunner().invoke(cli, ["fly", str(plane_sitl_dir), "--link", f"uav1=udpout:127.0.0.1:{uport}",
                                      "--link", f"uav2=udpout:127.0.0.1:{port}", "--heartbeat-timeout", "1",
                                      "--no-live", "-o", str(tmp_path / "f")])
    assert result.exit_code == 1, result.output
    assert "uav1" in result.output and "heartbeat" in result.output


def test_tlog_is_read_back_by_pymavlink(tmp_path):
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    path = tmp_path / "x.tlog"
    w = TlogWriter(path)
    msgs = [mavlink.MAVLink_heartbeat_message(1, 3, 0, 10, 4, 3),
            mavlink.MAVLink_global_position_int_message(1234, -353632610, 1491652300, 700000, 120000, 100, 200, 0, 9000)]
    for m in msgs:
        m.pack(mav)
        w.write(m)
    w.close()
    conn = mavutil.mavlink_connection(str(path))
    got = []
    while True:
        m = conn.recv_match()
        if m is None:
            break
        got.append(m)
    assert [m.get_type() for m in got] == ["HEARTBEAT", "GLOBAL_POSITION_INT"]
    assert got[1].time_boot_ms == 1234 and got[1].lat == -353632610
    assert abs(got[0]._timestamp - got[1]._timestamp) < 5.0
