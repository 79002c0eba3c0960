"""MAVFTP, parameters, reboot and Lua scripting on real ArduPlane SITL (mavplan.link.ftp, mavplan.link.params).

A tiny script is put in the SITL's scripts directory over MAVFTP and read
back (size, ArduPilot's CalcFileCRC32, bytes); scripting is switched on
(SCR_ENABLE 1) with a reboot; the script's STATUSTEXT then arrives.  The
instance runs without ``--wipe`` (a reboot re-executes SITL with its
arguments, and ``--wipe`` would put the defaults back).  The link reconnects
(SITL's TCP port closes on the reboot).  The ground-station failsafe
parameters the preflight reads are recorded too.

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
from mavplan.link.params import ParamClient, ParamError, prepare_scripting
from sitl_tests.harness import arduplane_paths, start_instances, stop_instances

SCRIPT = b"""-- mavplan sitl test: says hello every 2 s with the GPS time of week
local function update()
  gcs:send_text(6, string.format("mavplan hello %u", gps:time_week_ms(0)))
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


@pytest.mark.timeout(400)
def test_a_script_uploaded_with_mavftp_runs_after_scripting_is_enabled(tmp_path):
    """Failed here on 2026-12-24 at the reboot (twice): SITL re-executed itself ("Starting sketch" again in its
    log) and logged our reconnection on 5760, but sent nothing within 90 s after "Waiting for internal clock
    bits to be set"; not understood yet (restart_scripting, MAV_CMD_SCRIPTING, avoids the reboot when
    SCR_ENABLE is 1 in the defaults)."""
    paths = arduplane_paths()
    if paths is None:
        pytest.skip("MAVPLAN_ARDUPLANE is not set (see sitl_tests/README.md)")
    instances = start_instances(*paths, tmp_path, [(-35.363261, 149.165230, 584.0)], speedup=5, wipe=False)
    lines: list[str] = []
    try:
        inst = instances[0]
        with Link(inst.url, autoreconnect=True) as link:
            q = link.subscribe(1)
            deadline = time.monotonic() + 60.0
            while not any(hb for (s, _c), hb in link.heard.items() if s == 1):
                assert time.monotonic() < deadline, "no heartbeat from the SITL"
                time.sleep(0.2)
            with ParamClient(link, 1) as params, FtpClient(link, 1, timeout_s=2.0) as ftp:
                failsafe = params.read(list(ARDUPILOT_PARAMETERS))
                lines.append(f"SITL failsafe parameters: {failsafe}; {ardupilot_link_loss(failsafe).text}")
                folder = ftp.scripts_dir()
                put = ftp.put(f"{folder}/mavplan_hello.lua", SCRIPT)
                assert put.size == len(SCRIPT) and put.crc32 == ardupilot_crc32(SCRIPT) and put.read_back
                assert (inst.workdir / "scripts" / "mavplan_hello.lua").read_bytes() == SCRIPT  # where SITL keeps it
                lines.append(f"put {put.path}: {put.size} bytes, CRC32 0x{put.crc32:08x}, {put.seconds:.2f} s")
                try:
                    state = prepare_scripting(params, heap_bytes=100_000, say=lines.append, name="sitl")
                except ParamError as exc:
                    log = (inst.workdir / "sitl.log").read_text(errors="replace")[-3000:]
                    raise AssertionError(f"{exc}; link reconnects {link.reconnects}; SITL log tail:\n{log}") from None
                lines += state.notes
                assert state.rebooted and state.restore.get("SCR_ENABLE") == 0.0
            deadline = time.monotonic() + 90.0
            heard = None
            while heard is None:
                assert time.monotonic() < deadline, "\n".join(lines)
                try:
                    msg = q.get(timeout=1.0)
                except queue.Empty:
                    continue
                if msg.get_type() == "STATUSTEXT" and "mavplan hello" in msg.text:
                    heard = msg.text
            lines.append(f"the script said: {heard}")
            with ParamClient(link, 1) as params:
                assert params.get("SCR_ENABLE") == 1.0  # kept over the reboot (no --wipe)
    finally:
        stop_instances(instances)
        print("\n".join(lines))
