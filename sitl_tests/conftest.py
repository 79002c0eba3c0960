"""Fixtures for flying generated missions in a real PX4 or ArduPlane SITL.

Every SITL test takes the ``sitl`` fixture, which is skipped (with the reason)
unless ``MAVPLAN_SITL_URL`` names the simulator, e.g. ``tcp:127.0.0.1:5760``
(ArduPlane instance 0) or ``udpin:127.0.0.1:14550`` (PX4 / ArduPlane sending
to a ground station).  A URL that is set but answers no heartbeat is a
failure, not a skip.  See sitl_tests/README.md for starting the simulators.

Optional environment:

* ``MAVPLAN_SITL_SYSID``     target system id (default: the first autopilot heard)
* ``MAVPLAN_SITL_SOLUTION``  a solution.json (e.g. from ``mavplan plan missions/plane_sitl.yaml``):
                             the mission is built from it by ``mavplan.mission.builder``
                             instead of the small hand-built square
* ``MAVPLAN_SITL_UAV``       which UAV of that solution to fly (default: the one whose
                             scenario link has the vehicle's sysid, else the first)
* ``MAVPLAN_SITL_TIMEOUT``   seconds the whole flight may take (default 600)
* ``MAVPLAN_SITL_REPORT_DIR`` where the flight report JSON goes (default out/sitl)
* ``MAVPLAN_SITL_SIGNING_KEY`` signing key (64 hex digits or a passphrase)
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import pytest

from mavplan.link.client import Link, MissionClient, MissionError, VehicleInfo, connect
from mavplan.link.connection import mavlink, parse_signing_key
from mavplan.mission.items import Firmware
from sitl_tests.harness import arduplane_paths


def pytest_collection_modifyitems(config, items):
    """Every test of sitl_tests/ in one pytest-xdist group: one worker flies them, one after another.

    Two simulator fleets at once would share the machine's two cores and each other's free-port
    probing; the rest of the suite (mock flights, solver tests) runs on the other workers meanwhile.
    """
    for item in items:
        if "sitl_tests" in item.path.parts:
            item.add_marker(pytest.mark.xdist_group("sitl"))


@dataclass
class Sitl:
    """A connected simulator: the link, a mission client bound to the vehicle, and what it is."""

    url: str
    link: Link
    client: MissionClient
    vehicle: VehicleInfo
    firmware: Firmware

    @property
    def sysid(self) -> int:
        return self.vehicle.system_id

    @property
    def compid(self) -> int:
        return self.vehicle.component_id


@pytest.fixture(scope="module")
def sitl_url(tmp_path_factory):
    """``MAVPLAN_SITL_URL``; else an ArduPlane started from ``MAVPLAN_ARDUPLANE`` (stopped after the module)."""
    url = os.environ.get("MAVPLAN_SITL_URL", "").strip()
    if url:
        yield url
        return
    from sitl_tests.harness import arduplane_paths, start_instances, stop_instances

    paths = arduplane_paths()
    if paths is None:
        pytest.skip("neither MAVPLAN_SITL_URL (e.g. tcp:127.0.0.1:5760) nor MAVPLAN_ARDUPLANE is set; see sitl_tests/README.md")
    instances = start_instances(*paths, tmp_path_factory.mktemp("sitl_single"), [(-35.363261, 149.165230, 584.0)], speedup=5)
    try:
        yield instances[0].url
    finally:
        stop_instances(instances)


@pytest.fixture(scope="module")
def sitl(sitl_url: str):
    sysid_text = os.environ.get("MAVPLAN_SITL_SYSID", "").strip()
    key_text = os.environ.get("MAVPLAN_SITL_SIGNING_KEY", "").strip()
    key = parse_signing_key(key_text, option="MAVPLAN_SITL_SIGNING_KEY") if key_text else None
    link, client = connect(sitl_url, target_system=int(sysid_text) if sysid_text else None, signing_key=key)
    try:
        try:
            info = client.wait_heartbeat(60.0)  # a simulator can take a while to boot
        except MissionError as exc:
            pytest.fail(f"MAVPLAN_SITL_URL={sitl_url} is set but: {exc}")
        if info.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
            firmware = Firmware.ARDUPILOT
        elif info.autopilot == mavlink.MAV_AUTOPILOT_PX4:
            firmware = Firmware.PX4
        else:
            pytest.fail(f"{sitl_url}: autopilot {info.autopilot_name} is neither ArduPilot nor PX4")
        if info.vehicle_type != mavlink.MAV_TYPE_FIXED_WING:
            pytest.fail(f"{sitl_url}: vehicle type {info.vehicle_type} is not MAV_TYPE_FIXED_WING")
        yield Sitl(sitl_url, link, client, info, firmware)
    finally:
        client.close()
        link.close()


@pytest.fixture(scope="module")
def flight_timeout_s() -> float:
    return float(os.environ.get("MAVPLAN_SITL_TIMEOUT", "600"))


@pytest.fixture(scope="module")
def report_dir():
    from pathlib import Path

    return Path(os.environ.get("MAVPLAN_SITL_REPORT_DIR", "out/sitl"))


@pytest.fixture(scope="module")
def arduplane():
    """(binary, defaults) of the ArduPlane SITL named by MAVPLAN_ARDUPLANE: skipped, saying why, when unset;
    a failure when it names nothing."""
    paths = arduplane_paths()
    if paths is None:
        pytest.skip("MAVPLAN_ARDUPLANE is not set (path of an ArduPlane SITL binary); see sitl_tests/README.md")
    binary, defaults = paths
    if not binary.is_file() or not defaults.is_file():
        pytest.fail(f"MAVPLAN_ARDUPLANE={binary}: binary or defaults {defaults} missing")
    return paths
