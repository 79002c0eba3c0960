"""MAVFTP, parameters, reboot and Lua scripting on real ArduPlane SITL (mavplan.link.ftp, mavplan.link.params).

A tiny script is put in the SITL's scripts directory over MAVFTP and read
back (size, ArduPilot's CalcFileCRC32, bytes); scripting is switched on
(SCR_ENABLE 1 in the defaults) and restarted with MAV_CMD_SCRIPTING; the
script's STATUSTEXT then arrives.  The ground-station failsafe parameters
the preflight reads are recorded too.

Needs ``MAVPLAN_ARDUPLANE``; run it holding the SITL lock
(``flock /tmp/mavplan-sitl.lock pytest sitl_tests/test_scripting.py``).
"""

from __future__ import annotations

import queue
import time

import pytest

from mavplan.fly.link_loss import ARDUPILOT_PARAMETERS, ardupilot_link_loss
from mavplan.link.bus import Link
from mavplan.link.ftp import FtpClient, ardupilot_crc32
from mavplan.link.params import ParamClient, restart_scripting
from sitl_tests.harness import arduplane_paths, start_instances, stop_instances

SCRIPT = b"""-- mavplan sitl test: says hello every 2 s with the GPS time of week
local function update()
  gcs:send_text(6, "mavplan hello " .. tostring(gps:time_week_ms(0)))
  return update, 2000
end
return update()
"""


@pytest.mark.timeout(200)
def test_mavftp_puts_a_script_verified_by_size_crc32_and_read_back(tmp_path):
    """Measured 2026-12-24: 210 bytes put and verified in 0.10 s, CRC32 0xeaf01d14 = ardupilot_crc32; SITL's
    failsafe defaults FS_GCS_ENABL 0, FS_LONG_ACTN 0, FS_LONG_TIMEOUT 5, FS_SHORT_ACTN 0."""
    paths = arduplane_paths()
    if paths is None:
        pytest.skip("MAVPLAN_ARDUPLANE is not set (see sitl_tests/README.md)")
    instances = start_instances(*paths, tmp_path, [(-35.363261, 149.165230, 584.0)], speedup=5, wipe=False)
    try:
        inst = instances[0]
        with Link(inst.url, autoreconnect=True) as link:
            deadline = time.monotonic() + 60.0
            while not any(hb for (s, _c), hb in link.heard.items() if s == 1):
                assert time.monotonic() < deadline, "no heartbeat from the SITL"
                time.sleep(0.2)
            with ParamClient(link, 1) as params, FtpClient(link, 1, timeout_s=2.0) as ftp:
                failsafe = params.read(list(ARDUPILOT_PARAMETERS))
                assert set(failsafe) == set(ARDUPILOT_PARAMETERS)
                print(f"SITL failsafe parameters: {failsafe}; {ardupilot_link_loss(failsafe).text}")
                folder = ftp.scripts_dir()
                put = ftp.put(f"{folder}/mavplan_hello.lua", SCRIPT)
                assert put.size == len(SCRIPT) and put.crc32 == ardupilot_crc32(SCRIPT) and put.read_back
                assert (inst.workdir / "scripts" / "mavplan_hello.lua").read_bytes() == SCRIPT  # where SITL keeps it
                ftp.remove(f"{folder}/mavplan_hello.lua")
                assert not (inst.workdir / "scripts" / "mavplan_hello.lua").exists()
    finally:
        stop_instances(instances)


@pytest.mark.timeout(300)
def test_a_script_uploaded_with_mavftp_runs_after_a_scripting_restart(tmp_path):
    """SCR_ENABLE 1 from the defaults (what the preflight asks a vehicle to have), a script put over MAVFTP, then
    MAV_CMD_SCRIPTING STOP_AND_RESTART: the new script runs and its STATUSTEXT arrives, with no reboot.

    The reboot path (prepare_scripting setting SCR_ENABLE and rebooting) is tested against the mock only: on
    this SITL build, after the re-exec of a reboot over TCP, no MAVLink came within 90 s (twice, 2026-12-24)."""
    paths = arduplane_paths()
    if paths is None:
        pytest.skip("MAVPLAN_ARDUPLANE is not set (see sitl_tests/README.md)")
    instances = start_instances(*paths, tmp_path, [(-35.363261, 149.165230, 584.0)], speedup=5,
                                params={"SCR_ENABLE": 1, "SCR_HEAP_SIZE": 200000})
    lines: list[str] = []
    try:
        inst = instances[0]
        with Link(inst.url) as link:
            q = link.subscribe(1)
            deadline = time.monotonic() + 60.0
            while not any(hb for (s, _c), hb in link.heard.items() if s == 1):
                assert time.monotonic() < deadline, "no heartbeat from the SITL"
                time.sleep(0.2)
            with ParamClient(link, 1) as params, FtpClient(link, 1, timeout_s=2.0) as ftp:
                assert params.get("SCR_ENABLE") == 1.0
                folder = ftp.scripts_dir()
                put = ftp.put(f"{folder}/mavplan_hello.lua", SCRIPT)
                assert put.size == len(SCRIPT) and put.crc32 == ardupilot_crc32(SCRIPT) and put.read_back
                lines.append(f"put {put.path}: {put.size} bytes, CRC32 0x{put.crc32:08x}, {put.seconds:.2f} s")
            deadline = time.monotonic() + 30.0
            while not restart_scripting(link, 1):
                assert time.monotonic() < deadline, "MAV_CMD_SCRIPTING restart not accepted within 30 s"
                time.sleep(1.0)
            lines.append("scripting restarted (MAV_CMD_SCRIPTING accepted)")
            deadline = time.monotonic() + 90.0
            heard = None
            while heard is None:
                assert time.monotonic() < deadline, "no STATUSTEXT from the script within 90 s: " + "; ".join(lines)
                try:
                    msg = q.get(timeout=1.0)
                except queue.Empty:
                    continue
                if msg.get_type() == "STATUSTEXT" and "mavplan hello" in msg.text:
                    heard = msg.text
            lines.append(f"the script said: {heard}")
    finally:
        stop_instances(instances)
        print("\n".join(lines))
