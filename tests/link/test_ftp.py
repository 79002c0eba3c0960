"""MAVFTP (mavplan.link.ftp), parameters, reboot and scripting (mavplan.link.params) against the mock vehicle.

The mock's FTP server (mavplan.link.mock_vehicle.ftp) answers as ArduPilot's
GCS_FTP.cpp does, CalcFileCRC32 included; real ArduPlane SITL is in
sitl_tests/test_scripting.py.
"""

from __future__ import annotations

import os
import time

import pytest

from mavplan.link.bus import Link
from mavplan.link.ftp import FtpClient, FtpError, ardupilot_crc32
from mavplan.link.mock_vehicle import LinkFaults, MockFleet, MockVehicleConfig
from mavplan.link.params import (
    ParamClient,
    ParamError,
    ScriptingRefused,
    prepare_scripting,
    reboot,
    restart_scripting,
)
from mavplan.mission.items import Firmware

SCRIPT = b"-- mavplan test\nlocal function update()\n  gcs:send_text(6, 'mavplan hello')\n  return update, 2000\nend\nreturn update()\n"


def _reference_crc32(data: bytes) -> int:
    """ArduPilot's crc_crc32 bit by bit: reflected 0xEDB88320 from 0, no inversion."""
    crc = 0
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ (0xEDB88320 if crc & 1 else 0)
    return crc


@pytest.mark.parametrize("n", [0, 1, 63, 64, 65, 1000])
def test_ardupilot_crc32_is_crc_crc32_from_zero_without_inversion(n):
    data = os.urandom(n)
    assert ardupilot_crc32(data) == _reference_crc32(data)
    assert ardupilot_crc32(data[n // 2 :], ardupilot_crc32(data[: n // 2])) == _reference_crc32(data)  # as AP chunks it


def _vehicle(**kw) -> MockVehicleConfig:
    return MockVehicleConfig(sysid=1, fly=True, **kw)


def test_put_writes_lists_checks_the_crc_and_reads_back():
    content = os.urandom(1000)  # five 239-byte writes
    with MockFleet([_vehicle()]) as fleet, Link(fleet.urls[0]) as link, FtpClient(link, 1) as ftp:
        folder = ftp.scripts_dir()
        assert folder == "/scripts"  # SITL: the root is the working directory
        result = ftp.put(f"{folder}/clock.lua", content)
        assert result.size == 1000 and result.crc32 == ardupilot_crc32(content) and result.read_back
        assert fleet.vehicles[0].ftp.fs.files["/scripts/clock.lua"] == content  # what the vehicle stores
        listing = {e.name: e for e in ftp.list(folder)}
        assert listing["clock.lua"].kind == "file" and listing["clock.lua"].size == 1000
        assert ftp.read(f"{folder}/clock.lua") == content
        ftp.put(f"{folder}/clock.lua", b"short")  # CreateFile truncates
        assert ftp.read(f"{folder}/clock.lua") == b"short"
        ftp.remove(f"{folder}/clock.lua")
        assert "clock.lua" not in {e.name for e in ftp.list(folder)}
        ftp.remove(f"{folder}/clock.lua")  # missing_ok
        with pytest.raises(FtpError) as exc:
            ftp.read(f"{folder}/nothing.lua")
        assert "FailErrno (ENOENT)" in str(exc.value)
        ftp.mkdir(folder)  # exists: fine


def test_a_board_keeps_its_scripts_on_the_sd_card():
    with MockFleet([_vehicle(sd_card=True)]) as fleet, Link(fleet.urls[0]) as link, FtpClient(link, 1) as ftp:
        assert ftp.scripts_dir() == "/APM/scripts"
        ftp.put("/APM/scripts/a.lua", SCRIPT)
        assert "/APM/scripts/a.lua" in fleet.vehicles[0].ftp.fs.files


def test_put_refuses_a_file_the_vehicle_stores_differently():
    """A vehicle that flips one byte of what it is sent: the CRC (and the read-back) says so."""
    with MockFleet([_vehicle()]) as fleet, Link(fleet.urls[0]) as link, FtpClient(link, 1) as ftp:
        server = fleet.vehicles[0].ftp
        handle = server.handle

        def corrupting(payload):
            reply = handle(payload)
            for path, data in server.fs.files.items():
                if data[:1] == b"-":
                    server.fs.files[path] = b"+" + data[1:]
            return reply

        ftp.mkdir("/scripts")
        server.handle = corrupting  # type: ignore[method-assign]
        with pytest.raises(FtpError) as exc:
            ftp.put("/scripts/x.lua", SCRIPT)
        assert "CRC32" in str(exc.value)


def test_put_over_a_lossy_link_still_verifies():
    lossy = LinkFaults(loss=0.2)
    with MockFleet([_vehicle(faults_in=lossy, faults_out=lossy, seed=3)]) as fleet, Link(fleet.urls[0]) as link, \
            FtpClient(link, 1, timeout_s=0.3, retries=10) as ftp:
        ftp.mkdir("/scripts")
        content = os.urandom(600)
        assert ftp.put("/scripts/lossy.lua", content).crc32 == ardupilot_crc32(content)


def test_param_client_reads_many_sets_with_verification_and_px4_ints_bit_for_bit():
    with MockFleet([_vehicle(), MockVehicleConfig(sysid=2, fly=True, firmware=Firmware.PX4)]) as fleet:
        with Link(fleet.urls[0]) as link, ParamClient(link, 1) as params:
            got = params.read(["AIRSPEED_MIN", "AIRSPEED_MAX", "NO_SUCH_PARAM"])
            assert got == {"AIRSPEED_MIN": 10.0, "AIRSPEED_MAX": 30.0}
            assert params.set("FS_GCS_ENABL", 1) == 1.0
            assert fleet.vehicles[0].autopilot.params["FS_GCS_ENABL"] == 1.0  # type: ignore[union-attr]
            with pytest.raises(ParamError, match="no such parameter"):
                params.set("NO_SUCH_PARAM", 1)
        with Link(fleet.urls[1]) as link, ParamClient(link, 2, bytewise_ints=True) as params:
            assert params.get("NAV_DLL_ACT") == 0.0 and params.get("COM_DL_LOSS_T") == 10.0
            before = params.set_many({"COM_DLL_EXCEPT": 1})
            assert before == {"COM_DLL_EXCEPT": 0.0}
            assert fleet.vehicles[1].autopilot.params["COM_DLL_EXCEPT"] == 1.0  # type: ignore[union-attr]


def test_reboot_waits_until_the_vehicle_is_back_from_a_fresh_boot():
    lines: list[str] = []
    with MockFleet([_vehicle(speedup=5.0, reboot_s=1.5)]) as fleet, Link(fleet.urls[0]) as link:
        link.send("command_long", 1, 1, 511, 0, 2, 100000, 0, 0, 0, 0, 0)  # SYSTEM_TIME at 10 Hz: a boot clock to watch
        time.sleep(1.0)
        result = reboot(link, 1, say=lines.append, name="uav1")
        assert fleet.vehicles[0].reboots == 1
    assert result.how in ("boot time restarted", "heartbeat after silence")
    assert lines and lines[0].startswith("uav1: rebooting")


@pytest.mark.timeout(60)
def test_prepare_scripting_enables_it_reboots_and_the_script_runs():
    lines: list[str] = []
    with MockFleet([_vehicle(reboot_s=1.0, boot_offset_s=30.0)]) as fleet, Link(fleet.urls[0]) as link, FtpClient(link, 1) as ftp, \
            ParamClient(link, 1) as params:
        ftp.put(f"{ftp.scripts_dir()}/hello.lua", SCRIPT)
        state = prepare_scripting(params, heap_bytes=300_000, say=lines.append, name="uav1")
        assert state.rebooted and state.restore == {"SCR_ENABLE": 0.0, "SCR_HEAP_SIZE": 204800.0}
        assert fleet.vehicles[0].scripts_running == ["hello.lua"]
        assert "Scripting: running hello.lua (mock)" in fleet.vehicles[0].statustexts()
        again = prepare_scripting(params, heap_bytes=300_000)  # already on: nothing changes, no reboot
        assert not again.rebooted and again.restore == {}
        assert fleet.vehicles[0].reboots == 1
        ftp.put("/scripts/second.lua", SCRIPT)  # a new script: scripting restarted, no reboot
        assert restart_scripting(link, 1)
        fleet.vehicles[0].wait_for(lambda v: v.scripts_running == ["hello.lua", "second.lua"])
        assert fleet.vehicles[0].reboots == 1
    assert any("SCR_ENABLE 0 -> 1" in line and "rebooting" in line for line in lines)


def test_prepare_scripting_refuses_a_firmware_without_it_or_without_the_memory():
    with MockFleet([_vehicle(scripting=False)]) as fleet, Link(fleet.urls[0]) as link, ParamClient(link, 1) as params:
        with pytest.raises(ScriptingRefused, match="no Lua scripting"):
            prepare_scripting(params)
    with MockFleet([_vehicle(reboot_s=1.0, boot_offset_s=30.0, scripting_heap_max=150_000)]) as fleet, Link(fleet.urls[0]) as link, \
            ParamClient(link, 1) as params:
        with pytest.raises(ScriptingRefused, match="too little memory for SCR_HEAP_SIZE 204800"):
            prepare_scripting(params, heap_bytes=100_000)


def test_a_reconnecting_tcp_link_comes_back_when_the_vehicle_restarts_its_port():
    """ArduPilot SITL re-executes itself on a reboot: its TCP port closes and listens again."""
    import socket

    from mavplan.link.mock_vehicle import Transport

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    cfg = _vehicle(transport=Transport.TCP, port=port)
    first = MockFleet([cfg]).start()
    link = Link(f"tcp:127.0.0.1:{port}", autoreconnect=True)
    try:
        q = link.subscribe(1)
        assert q.get(timeout=10.0) is not None
        first.stop()
        time.sleep(1.0)
        with MockFleet([cfg]):
            deadline = time.monotonic() + 20.0
            while link.reconnects == 0:
                assert time.monotonic() < deadline, "the link did not reconnect"
                time.sleep(0.1)
            while not q.empty():
                q.get_nowait()
            assert q.get(timeout=10.0).get_srcSystem() == 1  # heard again on the new connection
    finally:
        link.close()
        first.stop()
