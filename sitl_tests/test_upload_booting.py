"""``mavplan upload`` right after an ArduPlane SITL starts: the booting vehicle is waited for, then verified.

While ArduPlane boots its HEARTBEAT says MAV_STATE_CALIBRATING and it answers
MISSION_COUNT with MAV_MISSION_NO_SPACE ("Only 0 items are supported": its
mission storage is not set up yet); a second or so later it says STANDBY and
takes the same mission.  Measured here at speed-up 1: first HEARTBEAT
(CALIBRATING) about 0.9 s after the TCP link opens, NO_SPACE until STANDBY
("ArduPilot Ready") about 0.7 s later.  Before the fix the upload failed
with NO_SPACE (exit 1) every time.

This test starts its own simulator: ``MAVPLAN_ARDUPLANE`` is the path of the
``arduplane`` SITL binary, with ``plane.parm`` next to it (skipped, saying why,
when unset or absent).  ``MAVPLAN_ARDUPLANE_INSTANCE`` (default 7) is its
``-I``: TCP 5760 + 10 * I.  It runs in a working directory of its own and is
stopped by its PID whatever happens.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from mavplan.link.connection import mavlink
from mavplan.mission.items import Firmware, MissionItem, VehiclePlan, deg_to_e7
from mavplan.mission.plan_file import fence_circle_item, home_item, rally_item, write_plan

HOME = (-35.363261, 149.165230, 584.0)
N_WAYPOINTS = 57  # + home = 58 mission items, the size of plane_sitl's uav1


@pytest.fixture
def arduplane() -> tuple[Path, Path]:
    text = os.environ.get("MAVPLAN_ARDUPLANE", "").strip()
    if not text:
        pytest.skip("MAVPLAN_ARDUPLANE is not set (the path of an ArduPlane SITL binary, plane.parm next to it)")
    binary = Path(text).resolve()
    parm = binary.parent / "plane.parm"
    if not binary.is_file() or not os.access(binary, os.X_OK):
        pytest.skip(f"MAVPLAN_ARDUPLANE={text} is not an executable file")
    if not parm.is_file():
        pytest.skip(f"no plane.parm next to MAVPLAN_ARDUPLANE ({parm})")
    return binary, parm


def _plan() -> VehiclePlan:
    lat, lon, alt = HOME
    waypoints = [
        MissionItem(seq=i, frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=mavlink.MAV_CMD_NAV_WAYPOINT,
                    x=deg_to_e7(lat + 0.0004 * i), y=deg_to_e7(lon + 0.0003 * (i % 5)), z=80.0 + i)
        for i in range(1, N_WAYPOINTS + 1)
    ]
    return VehiclePlan(
        "uav1", Firmware.ARDUPILOT,
        mission=[replace(home_item(lat, lon, alt), current=1), *waypoints],
        fence=[fence_circle_item(0, lat, lon, 3000.0, inclusion=True, firmware=Firmware.ARDUPILOT)],
        rally=[rally_item(0, lat + 0.001, lon, 60.0)],
        home_lat_lon_alt=HOME,
    )


def test_upload_right_after_the_simulator_starts_waits_for_the_boot_and_verifies(arduplane, tmp_path):
    binary, parm = arduplane
    instance = int(os.environ.get("MAVPLAN_ARDUPLANE_INSTANCE", "7"))
    port = 5760 + 10 * instance
    plan_path = write_plan(_plan(), tmp_path / "uav1.plan")
    workdir = tmp_path / "sitl"
    workdir.mkdir()
    log = (workdir / "arduplane.log").open("w")
    sim = subprocess.Popen(
        [str(binary), "--model", "plane", "--defaults", str(parm), "-I", str(instance), "--sysid", "1",
         "--speedup", "1", "--wipe", "--home", ",".join(str(v) for v in (*HOME, 353))],
        cwd=workdir, stdout=log, stderr=subprocess.STDOUT,
    )
    try:
        # At once: the simulator boots only once this client is connected to its SERIAL0.
        upload = subprocess.run(
            [sys.executable, "-m", "mavplan", "upload", str(plan_path), "--tcp", f"127.0.0.1:{port}"],
            capture_output=True, text=True, timeout=180, env={**os.environ, "COLUMNS": "200"},
        )
    finally:
        os.kill(sim.pid, signal.SIGTERM)
        try:
            sim.wait(timeout=10)
        except subprocess.TimeoutExpired:
            os.kill(sim.pid, signal.SIGKILL)
            sim.wait()
        log.close()
    output = upload.stdout + upload.stderr
    print(output)
    assert upload.returncode == 0, output
    assert "Traceback" not in output
    row = next(line for line in output.splitlines() if line.strip().startswith(("│ uav1", "| uav1")))
    assert "58/1/1" in row and " yes " in row, row
