"""The on-board clock keeper put on a real ArduPlane SITL by MAVFTP (mavplan.fly.onboard.install).

SCR_ENABLE 1 and SCR_HEAP_SIZE 200000 from the defaults; nothing in scripts/:
install_applet puts mavplan_clock.lua and uav1's table, verified (size, CRC32,
read-back), restarts scripting and hears ``MVP: v1: uav1, ...`` from the applet.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from mavplan.fly.onboard import APPLET, TABLE_NAME
from mavplan.fly.onboard.install import install_applet
from mavplan.fly.onboard.table import table_text
from mavplan.fly.plan import load_fleet_plan
from mavplan.link.bus import Link
from sitl_tests.harness import arduplane_paths, start_instances, stop_instances

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.timeout(300)
def test_install_applet_on_arduplane_sitl(tmp_path):
    paths = arduplane_paths()
    if paths is None:
        pytest.skip("MAVPLAN_ARDUPLANE is not set (see sitl_tests/README.md)")
    plan = tmp_path / "plan"
    subprocess.run([sys.executable, "-m", "mavplan", "plan", str(ROOT / "missions/plane_sitl.yaml"), "-o", str(plan),
                    "--monte-carlo", "0", "--no-figures"], check=True, capture_output=True)
    fleet = load_fleet_plan(plan)
    instances = start_instances(*paths, tmp_path / "sitl", [(-35.363261, 149.165230, 584.0)], speedup=5,
                                params={"SCR_ENABLE": 1, "SCR_HEAP_SIZE": 200000})
    said: list[str] = []
    try:
        inst = instances[0]
        with Link(inst.url) as link:
            deadline = time.monotonic() + 60.0
            while not any(hb for (s, _c), hb in link.heard.items() if s == 1):
                assert time.monotonic() < deadline, "no heartbeat from the SITL"
                time.sleep(0.2)
            time.sleep(5.0)  # scripting up after boot
            done = install_applet(link, 1, 1, "uav1", table_text(fleet, fleet.uavs[0]), ready_timeout_s=60.0,
                                  say=said.append)
        on_disk = inst.workdir / "scripts"
    finally:
        stop_instances(instances)
        print("\n" + "\n".join(said))
    print(done.said())
    assert {p.path.rsplit("/", 1)[1] for p in done.files} == {APPLET.name, TABLE_NAME}
    assert all(p.read_back for p in done.files)
    assert done.ready_text is not None and done.ready_text.startswith("MVP: v1: uav1, 81 rows")
    assert (on_disk / APPLET.name).read_bytes() == APPLET.read_bytes()
