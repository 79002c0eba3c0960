"""MAVSDK, an independent implementation, imports every file we write and finds our items.

MAVSDK's ``MissionRaw`` importers need a discovered autopilot (its HEARTBEAT
decides whether ArduPilot's home is inserted), so each module-scoped fixture
runs a real MAVSDK instance listening on a free loopback UDP port and a
pymavlink thread sending fixed-wing HEARTBEATs of one autopilot to it.

What MAVSDK 4.1.0 does with our files (MAVLINK.md 7.2, and checked here):

* ``.plan``: keeps the file's frame numbers (QGC's 0/3/10/2), scales lat/lon to
  degE7, ``null`` -> NaN; with an ArduPilot heartbeat it inserts
  ``plannedHomePosition`` as seq 0 (frame GLOBAL_INT, NAV_WAYPOINT), with a PX4
  one it does not; fence items come back in frame 0, rally points in frame 3.
* ``.waypoints``: with PX4 every line is an item (line 0, home, is item 0);
  with ArduPilot line 0 is copied into an extra seq 0 (frame GLOBAL_INT), so
  home appears twice.

Params travel as float32 in MAVSDK, altitude too: compared within float32
precision and 1 cm; lat/lon within 1e-7 deg (1 degE7 unit).
"""

from __future__ import annotations

import math
import socket
import threading
from dataclasses import dataclass, replace

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mavsdk import ComponentType, Configuration, Mavsdk
from mavsdk.connection_result import ConnectionResult
from mavsdk.plugins.mission_raw.mission_raw import MissionRaw

from mavplan.link.connection import mavlink, open_connection
from mavplan.mission.export import export_solution
from mavplan.mission.items import Firmware, MissionItem, VehiclePlan
from mavplan.mission.plan_file import home_item, to_file_frame, write_plan
from mavplan.mission.wpl import write_waypoints

MAVSDK_FENCE_FRAME = mavlink.MAV_FRAME_GLOBAL
MAVSDK_RALLY_FRAME = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
FLOAT32_EPS = 2.0**-23  # twice float32's unit roundoff: relative error of one rounding to float32 is <= 2**-24


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass
class MavsdkImporter:
    """A MAVSDK ground station that has discovered one (heartbeat-only) autopilot."""

    firmware: Firmware
    sdk: Mavsdk
    mission_raw: MissionRaw
    stop: threading.Event
    heartbeats: threading.Thread

    @classmethod
    def start(cls, firmware: Firmware) -> MavsdkImporter:
        port = _free_udp_port()
        sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        connected = sdk.add_any_connection(f"udpin://127.0.0.1:{port}")
        if connected != ConnectionResult.SUCCESS:
            sdk.destroy()
            raise RuntimeError(f"MAVSDK could not listen on UDP 127.0.0.1:{port}: {connected.name}")
        stop = threading.Event()
        link = open_connection(f"udpout:127.0.0.1:{port}", source_system=1, source_component=1)

        def beat() -> None:
            try:
                while not stop.is_set():
                    link.mav.heartbeat_send(mavlink.MAV_TYPE_FIXED_WING, firmware.mav_autopilot, 0, 0, 0)
                    stop.wait(0.2)
            finally:
                link.close()

        thread = threading.Thread(target=beat, name=f"heartbeat-{firmware.value}", daemon=True)
        thread.start()
        system = sdk.first_autopilot(5.0)
        if system is None:
            stop.set()
            thread.join()
            sdk.destroy()
            raise RuntimeError("MAVSDK discovered no autopilot within 5 s")
        return cls(firmware, sdk, MissionRaw(system), stop, thread)

    def close(self) -> None:
        self.stop.set()
        self.heartbeats.join(timeout=5)
        self.mission_raw.destroy()
        self.sdk.destroy()  # releases systems, plugins and the io thread (mavsdk.py: Mavsdk.destroy)


@pytest.fixture(scope="module", params=[Firmware.PX4, Firmware.ARDUPILOT], ids=["px4-heartbeat", "ardupilot-heartbeat"])
def importer(request):
    imp = MavsdkImporter.start(request.param)
    yield imp
    imp.close()


# --------------------------------------------------------------------------- what MAVSDK should return


def _as_file(item: MissionItem, frame: int | None = None) -> MissionItem:
    return replace(item, frame=to_file_frame(item.frame) if frame is None else frame)


def expected_from_plan_file(plan: VehiclePlan, autopilot: Firmware) -> tuple[list, list, list]:
    """MAVSDK's mission, fence and rally items for our ``.plan`` of ``plan``, seen by ``autopilot``."""
    listed = plan.mission[1:] if plan.firmware.home_at_seq0 else plan.mission
    mission = [_as_file(i) for i in listed]
    if autopilot.home_at_seq0:
        lat, lon, alt = plan.home_lat_lon_alt
        mission = [home_item(lat, lon, alt)] + mission
    fence = [_as_file(i, MAVSDK_FENCE_FRAME) for i in plan.fence]
    rally = [_as_file(i, MAVSDK_RALLY_FRAME) for i in plan.rally]
    return mission, fence, rally


def expected_from_waypoints(plan: VehiclePlan, autopilot: Firmware) -> list:
    """MAVSDK's mission items for our ``.waypoints`` of ``plan``, seen by ``autopilot``."""
    if plan.firmware.home_at_seq0:
        lines = [_as_file(i) for i in plan.mission]
    else:
        lat, lon, alt = plan.home_lat_lon_alt
        lines = [replace(home_item(lat, lon, alt), frame=mavlink.MAV_FRAME_GLOBAL)] + [_as_file(i) for i in plan.mission]
    lines = [
        replace(i, z=0.0 if math.isnan(i.z) else i.z,
                **{f"param{k}": 0.0 for k, p in enumerate(i.params, start=1) if math.isnan(p)})
        for i in lines
    ]  # a .waypoints file has no NaN: 0 is written instead
    if autopilot.home_at_seq0:
        return [replace(lines[0], frame=mavlink.MAV_FRAME_GLOBAL_INT)] + lines
    return lines


def differences(ours: list[MissionItem], theirs: list, label: str) -> list[str]:
    """Command, frame, params (float32), lat/lon (1e-7 deg), altitude (1 cm), seq, type, autocontinue.

    autocontinue only for mission items: MAVSDK sets 0 on fence and rally items,
    where the protocol gives it no meaning.
    """
    out = [f"{label}: {len(ours)} items, MAVSDK {len(theirs)}"] if len(ours) != len(theirs) else []
    names = ("command", "frame", "mission_type") + (("autocontinue",) if label == "mission" else ())
    for k, (a, b) in enumerate(zip(ours, theirs)):
        where = f"{label}[{k}]"
        for name in names:
            if getattr(a, name) != getattr(b, name):
                out.append(f"{where} {name} {getattr(a, name)} != {getattr(b, name)}")
        if b.seq != k:
            out.append(f"{where} seq {b.seq}")
        for name in ("param1", "param2", "param3", "param4"):
            x, y = getattr(a, name), getattr(b, name)
            if math.isnan(x) or math.isnan(y):
                if not (math.isnan(x) and math.isnan(y)):
                    out.append(f"{where} {name} {x} != {y}")
            elif abs(x - y) > FLOAT32_EPS * max(1.0, abs(x)):  # one float32 rounding of ours
                out.append(f"{where} {name} {x} != {y}")
        if abs(a.x - b.x) > 1 or abs(a.y - b.y) > 1:
            out.append(f"{where} lat/lon {a.x},{a.y} != {b.x},{b.y}")
        if not (math.isnan(a.z) and math.isnan(b.z)) and not abs(a.z - b.z) <= 0.01:
            out.append(f"{where} z {a.z} != {b.z}")
    return out


def check_plan_file(importer: MavsdkImporter, plan: VehiclePlan, path) -> None:
    """MAVSDK's import of the ``.plan`` file at ``path`` matches ``plan``."""
    data = importer.mission_raw.import_qgroundcontrol_mission(str(path))
    mission, fence, rally = expected_from_plan_file(plan, importer.firmware)
    problems = (
        differences(mission, data.mission_items, "mission")
        + differences(fence, data.geofence_items, "fence")
        + differences(rally, data.rally_items, "rally")
    )
    assert problems == []


def check_waypoints_file(importer: MavsdkImporter, plan: VehiclePlan, path) -> None:
    """MAVSDK's import of the ``.waypoints`` file at ``path`` matches ``plan``."""
    data = importer.mission_raw.import_mission_planner_mission(str(path))
    assert differences(expected_from_waypoints(plan, importer.firmware), data.mission_items, "mission") == []
    assert data.geofence_items == [] and data.rally_items == []


# --------------------------------------------------------------------------- the tests


def test_mavsdk_imports_our_plan_file_item_for_item(importer, plan, tmp_path):
    check_plan_file(importer, plan, write_plan(plan, tmp_path / f"{plan.name}.plan"))


def test_mavsdk_imports_our_waypoints_file_item_for_item(importer, plan, tmp_path):
    check_waypoints_file(importer, plan, write_waypoints(plan, tmp_path / f"{plan.name}.waypoints"))


def test_mavsdk_inserts_home_only_for_an_ardupilot_heartbeat(importer, make_plan, home, tmp_path):
    plan = make_plan(Firmware.PX4)
    data = importer.mission_raw.import_qgroundcontrol_mission(str(write_plan(plan, tmp_path / "uav1.plan")))
    first = data.mission_items[0]
    if importer.firmware is Firmware.ARDUPILOT:
        assert len(data.mission_items) == len(plan.mission) + 1
        assert (first.command, first.frame, first.x, first.y) == (
            mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_FRAME_GLOBAL_INT, round(home[0] * 1e7), round(home[1] * 1e7))
        assert abs(first.z - home[2]) < 0.01
    else:
        assert len(data.mission_items) == len(plan.mission)
        assert first.command == mavlink.MAV_CMD_NAV_TAKEOFF


def test_mavsdk_gives_fence_frame_global_and_rally_frame_relative(importer, plan, tmp_path):
    data = importer.mission_raw.import_qgroundcontrol_mission(str(write_plan(plan, tmp_path / "uav1.plan")))
    assert {i.frame for i in data.geofence_items} == {MAVSDK_FENCE_FRAME}
    assert {i.frame for i in data.rally_items} == {MAVSDK_RALLY_FRAME}


@pytest.mark.parametrize("firmware", ["ardupilot", "px4"])
def test_mavsdk_imports_every_exported_mission_of_a_solution(importer, weaving_paper_solution, paper_scenario,
                                                             tmp_path, firmware):
    result = export_solution(weaving_paper_solution, paper_scenario, firmware=firmware, out_dir=tmp_path)
    assert len(result.missions) == 2
    for built in result.missions:
        check_plan_file(importer, built.plan, tmp_path / f"{built.name}.plan")
        check_waypoints_file(importer, built.plan, tmp_path / f"{built.name}.waypoints")


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_mavsdk_imports_random_plans_and_waypoints(importer, random_plans, tmp_path, data):
    plan = data.draw(random_plans)
    check_plan_file(importer, plan, write_plan(plan, tmp_path / "random.plan"))
    check_waypoints_file(importer, plan, write_waypoints(plan, tmp_path / "random.waypoints"))
