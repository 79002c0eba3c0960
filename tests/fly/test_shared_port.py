"""``mavplan fly`` with every vehicle on ONE ground-station port, told apart by system id.

This is how several PX4 SITL instances (and many radios behind one telemetry
modem) reach a ground station: each vehicle sends from its own address to the
same UDP port, and the ground station listens there with ``udpin``.  Two mock
vehicles, each with its own socket, send to one free port (never 14550, which
real simulators on this machine may use); ``fly`` gets the same URL for both
UAVs and must keep their messages, commands and recordings apart.
"""

from __future__ import annotations

import json
import socket
import subprocess
import sys

import pytest

from mavplan.link.connection import mavutil
from mavplan.link.mock_vehicle import MockFleet, MockVehicleConfig
from mavplan.link.mock_vehicle.config import LinkMode

SPEEDUP = 20.0


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _sources(tlog) -> set[int]:
    """System ids of the vehicles' messages recorded in a .tlog (our own, sysid 255, left out)."""
    conn = mavutil.mavlink_connection(str(tlog))
    seen = set()
    while (m := conn.recv_match()) is not None:
        if m.get_type() != "BAD_DATA":
            seen.add(m.get_srcSystem())
    return seen - {255}


@pytest.mark.timeout(240)
def test_two_vehicles_sending_to_one_port_fly_the_plan_each_recorded_on_its_own(plane_sitl_dir, tmp_path):
    port = _free_udp_port()
    url = f"udpin:127.0.0.1:{port}"
    out = tmp_path / "flight"
    configs = [MockVehicleConfig(sysid=i, fly=True, speedup=SPEEDUP, boot_offset_s=37.0 * i,
                                 mode=LinkMode.CONNECT, port=port) for i in (1, 2)]
    # one fleet per vehicle: each vehicle its own socket and source address, like separate simulators
    with MockFleet(configs[:1]) as first, MockFleet(configs[1:]) as second:
        assert first.urls == second.urls == [url]
        proc = subprocess.run(
            [sys.executable, "-m", "mavplan", "fly", str(plane_sitl_dir), "--link", f"uav1={url}@1",
             "--link", f"uav2={url}@2", "--no-live", "--no-figures", "-o", str(out)],
            capture_output=True, text=True, timeout=220,
        )
        modes = [first.vehicles[0].flight().mode, second.vehicles[0].flight().mode]
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-3000:]
    report = json.loads((out / "flight.json").read_text())
    assert report["ok"] and {v["state"] for v in report["vehicles"].values()} == {"done"}
    assert [report["vehicles"][n]["sysid"] for n in ("uav1", "uav2")] == [1, 2]
    assert modes == ["AUTO", "AUTO"]
    assert report["evaluation"]["start_spread_s"] <= 2.0
    assert _sources(out / "uav1.tlog") == {1}
    assert _sources(out / "uav2.tlog") == {2}


def test_uavs_sharing_a_url_need_distinct_system_ids_and_the_refusal_names_the_fix(plane_sitl_dir):
    from mavplan.errors import InputError
    from mavplan.fly.plan import load_fleet_plan

    shared = "udpin:127.0.0.1:14999"
    with pytest.raises(InputError) as same:
        load_fleet_plan(plane_sitl_dir, links={"uav1": f"{shared}@3", "uav2": f"{shared}@3"})
    text = str(same.value)
    assert "--link" in text and shared in text and "URL@SYSID" in text and "uav1" in text and "uav2" in text
    with pytest.raises(InputError, match="1..255"):
        load_fleet_plan(plane_sitl_dir, links={"uav1": f"{shared}@0", "uav2": f"{shared}@2"})
    fleet = load_fleet_plan(plane_sitl_dir, links={"uav1": f"{shared}@3", "uav2": f"{shared}@4"})
    assert [(u.link.url, u.link.sysid) for u in fleet.uavs] == [(shared, 3), (shared, 4)]
    # without @SYSID the scenario's own system ids (plane_sitl.yaml: 1 and 2) are kept
    fleet = load_fleet_plan(plane_sitl_dir, links={"uav1": shared, "uav2": shared})
    assert [u.link.sysid for u in fleet.uavs] == [1, 2]


def test_the_cli_reports_a_shared_url_with_one_system_id_twice_as_bad_input(plane_sitl_dir, tmp_path):
    shared = "udpin:127.0.0.1:14999"
    proc = subprocess.run([sys.executable, "-m", "mavplan", "fly", str(plane_sitl_dir), "--link", f"uav1={shared}@5",
                           "--link", f"uav2={shared}@5", "--no-live", "-o", str(tmp_path / "f")],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr and "URL@SYSID" in proc.stdout + proc.stderr
