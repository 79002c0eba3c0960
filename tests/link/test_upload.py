"""Team uploads and ``mavplan upload``: real mock vehicles on loopback sockets, real plan files."""

from __future__ import annotations

import io
import math
import socket

import pytest
from click.testing import CliRunner
from rich.console import Console

from mavplan.cli import cli
from mavplan.errors import InputError, JobError
from mavplan.link.client import Timing, UploadResult
from mavplan.link.connection import mavlink, parse_signing_key
from mavplan.link.mock_vehicle import LinkMode, MockFleet, MockVehicleConfig, Rejection
from mavplan.link.upload import (
    Target,
    check_targets,
    load_plans,
    require_verified,
    results_table,
    targets_for,
    upload_plans,
)
from mavplan.mission.items import Firmware, MissionItem, MissionType, VehiclePlan
from mavplan.mission.plan_file import FENCE_FRAMES, write_plan
from mavplan.mission.wpl import write_waypoints

FAST = Timing(ack_timeout=0.1, item_timeout=0.03, retries=5, vehicle_timeout=0.5, heartbeat_timeout=2.0)
HOME = (-35.363261, 149.165230, 584.0)


def vehicle(firmware: Firmware, sysid: int = 1, **overrides) -> MockVehicleConfig:
    settings = dict(sysid=sysid, firmware=firmware, heartbeat_interval_s=0.05, retry_s=0.02, timeout_s=0.5)
    settings.update(overrides)
    return MockVehicleConfig(**settings)


def plan(name: str, firmware: Firmware, n: int = 8, alt: float = 100.0) -> VehiclePlan:
    """(home,) takeoff, n waypoints, a speed change, a loiter; an exclusion circle; a rally point."""
    C = mavlink
    lat0, lon0 = -353632610, 1491652300
    items: list[MissionItem] = []
    if firmware is Firmware.ARDUPILOT:
        items.append(MissionItem(seq=0, frame=C.MAV_FRAME_GLOBAL_INT, command=C.MAV_CMD_NAV_WAYPOINT, current=1,
                                 x=lat0, y=lon0, z=HOME[2]))
    items.append(MissionItem(seq=len(items), frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=C.MAV_CMD_NAV_TAKEOFF,
                             current=int(not items), param1=15.0, param4=math.nan, x=lat0, y=lon0, z=60.0))
    for i in range(n):
        items.append(MissionItem(seq=len(items), frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=C.MAV_CMD_NAV_WAYPOINT,
                                 x=lat0 + 2000 * (i + 1), y=lon0 + 1000 * i, z=alt + 2.5 * i))
    items.append(MissionItem(seq=len(items), frame=C.MAV_FRAME_MISSION, command=C.MAV_CMD_DO_CHANGE_SPEED,
                             param1=0, param2=18.0, param3=-1))
    items.append(MissionItem(seq=len(items), frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=C.MAV_CMD_NAV_LOITER_UNLIM,
                             param3=80.0, x=lat0 + 30000, y=lon0 + 9000, z=alt))
    fence = [MissionItem(seq=0, frame=FENCE_FRAMES[firmware], command=C.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, param1=40.0,
                         x=lat0 - 5000, y=lon0 + 5000, mission_type=MissionType.FENCE)]
    rally = [MissionItem(seq=0, frame=C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=C.MAV_CMD_NAV_RALLY_POINT,
                         x=lat0 - 3000, y=lon0 - 3000, z=70.0, mission_type=MissionType.RALLY)]
    return VehiclePlan(name, firmware, items, fence, rally, home_lat_lon_alt=HOME)


def quiet_console() -> tuple[Console, io.StringIO]:
    buffer = io.StringIO()
    return Console(file=buffer, width=200, highlight=False, color_system=None), buffer


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# --------------------------------------------------------------------------- upload_plans


def test_two_uavs_upload_concurrently_each_to_its_own_vehicle_and_the_table_says_so():
    plans = [plan("uav1", Firmware.ARDUPILOT, 6, alt=100), plan("uav2", Firmware.PX4, 9, alt=150)]
    console, out = quiet_console()
    with MockFleet([vehicle(Firmware.ARDUPILOT, 1), vehicle(Firmware.PX4, 2)]) as fleet:
        targets = [Target(fleet.urls[0], 1), Target(fleet.urls[1], 2)]
        results = upload_plans(plans, targets, timing=FAST, console=console)
        stored = [len(fleet.vehicle(s).items(MissionType.MISSION)) for s in (1, 2)]
    assert [r.vehicle for r in results] == ["uav1", "uav2"]
    assert all(r.verified for r in results), [r.error for r in results]
    assert stored == [len(plans[0].mission), len(plans[1].mission)]
    assert results[0].items == {MissionType.MISSION: 10, MissionType.FENCE: 1, MissionType.RALLY: 1}
    require_verified(results)  # does not raise
    table = out.getvalue()
    assert "uav1" in table and "uav2" in table and "10/1/1" in table and "12/1/1" in table
    assert table.count("yes") == 2


def test_uavs_sharing_one_ground_port_are_told_apart_by_system_id():
    plans = [plan("uav1", Firmware.ARDUPILOT, 5), plan("uav2", Firmware.ARDUPILOT, 7)]
    configs = [vehicle(Firmware.ARDUPILOT, s, mode=LinkMode.CONNECT) for s in (1, 2)]
    with MockFleet(configs, share_port=True) as fleet:
        url = fleet.urls[0]
        assert url.startswith("udpin:") and fleet.urls[1] == url
        results = upload_plans(plans, [Target(url, 1), Target(url, 2)], timing=FAST, progress=False)
        stored = [len(fleet.vehicle(s).items(MissionType.MISSION)) for s in (1, 2)]
    assert all(r.verified for r in results), [r.error for r in results]
    assert stored == [len(plans[0].mission), len(plans[1].mission)]


def test_a_failed_vehicle_fails_the_job_but_the_others_are_still_reported():
    plans = [plan("uav1", Firmware.PX4), plan("uav2", Firmware.PX4)]
    configs = [vehicle(Firmware.PX4, 1), vehicle(Firmware.PX4, 2, reject=Rejection(mavlink.MAV_MISSION_INVALID_PARAM7, seq=3))]
    with MockFleet(configs) as fleet:
        results = upload_plans(plans, [Target(fleet.urls[0], 1), Target(fleet.urls[1], 2)], timing=FAST, progress=False)
    assert results[0].verified and not results[1].verified
    with pytest.raises(JobError, match=r"1 of 2 uploads not verified: uav2: .*MAV_MISSION_INVALID_PARAM7"):
        require_verified(results)


def test_dry_run_sends_nothing_and_counts_the_items():
    port = free_udp_port()
    console, out = quiet_console()
    results = upload_plans([plan("uav1", Firmware.PX4, 3)], [Target(f"udpin:127.0.0.1:{port}", 1)], dry_run=True, console=console)
    assert results[0].dry_run and not results[0].verified and results[0].ok
    assert results[0].items[MissionType.MISSION] == 6
    assert "dry run" in out.getvalue() and f"would go to udpin:127.0.0.1:{port} sysid 1" in out.getvalue()
    require_verified(results)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:  # the port was never opened
        s.bind(("127.0.0.1", port))


def test_no_vehicle_on_the_link_is_a_clear_failure():
    port = free_udp_port()
    results = upload_plans([plan("uav1", Firmware.PX4)], [Target(f"udpout:127.0.0.1:{port}", 1)],
                           timing=Timing(heartbeat_timeout=0.3), progress=False)
    assert not results[0].verified
    assert results[0].error.startswith("no heartbeat from system 1")


def test_shared_link_targets_need_distinct_system_ids():
    plans = [plan("uav1", Firmware.PX4), plan("uav2", Firmware.PX4)]
    with pytest.raises(InputError, match=r"uav2.sysid: got 1, expected a system id not used by uav1"):
        check_targets(plans, [Target("udpin:127.0.0.1:14550", 1), Target("udpin:127.0.0.1:14550", 1)])
    with pytest.raises(InputError, match=r"uav1.sysid: got None, expected a system id: 2 UAVs share"):
        check_targets(plans, [Target("udpin:127.0.0.1:14550"), Target("udpin:127.0.0.1:14550", 2)])


def test_targets_come_from_the_scenario_or_one_link_in_order():
    plans = [plan("uav1", Firmware.PX4), plan("uav2", Firmware.PX4)]
    scenario = {"uav2": Target("udpout:127.0.0.1:14560", 7, 1)}
    on_one_link = targets_for(plans, url="udpin:0.0.0.0:14550", scenario=scenario)
    assert [(t.url, t.system_id) for t in on_one_link] == [("udpin:0.0.0.0:14550", 1), ("udpin:0.0.0.0:14550", 7)]
    with pytest.raises(InputError, match=r"uavs\[uav1\].link"):
        targets_for(plans, url=None, scenario=scenario)
    with pytest.raises(InputError, match=r"--sysid"):
        targets_for(plans, url="udpin:0.0.0.0:14550", sysid=3)
    single = targets_for(plans[:1], url="tcp:127.0.0.1:5760", sysid=4)
    assert single == [Target("tcp:127.0.0.1:5760", 4, None, 57600)]


def test_results_table_marks_unverified_uploads_and_says_what_failed_below_it():
    error = "vehicle rejected the mission upload at item 3 (MAV_CMD_NAV_WAYPOINT): MAV_MISSION_INVALID_PARAM7"
    results = [UploadResult("uav1", "x", {t: 1 for t in MissionType}, verified=False, error=error, seconds=1.25),
               UploadResult("uav2", "y", {t: 2 for t in MissionType}, verified=True, seconds=0.5, notes=["a note"])]
    buffer = io.StringIO()
    Console(file=buffer, width=80, highlight=False, color_system=None).print(results_table(results))
    lines = buffer.getvalue().splitlines()
    row1 = next(line for line in lines if line.startswith("│ uav1"))
    assert "NO" in row1 and "1.25" in row1 and "1/1/1" in row1
    assert " ".join(buffer.getvalue().split()).count(f"uav1: not verified: {error}") == 1  # whole, below the table
    assert "uav2: a note" in buffer.getvalue()
    assert max(len(line) for line in lines) <= 80


# --------------------------------------------------------------------------- files


def test_plan_and_waypoints_files_are_read_and_plan_wins(tmp_path):
    ap = plan("uav1", Firmware.ARDUPILOT)
    write_plan(ap, tmp_path / "uav1.plan")
    write_waypoints(ap, tmp_path / "uav1.waypoints")
    write_waypoints(plan("uav2", Firmware.ARDUPILOT, 4), tmp_path / "uav2.waypoints")
    plans = load_plans(tmp_path)
    assert [p.name for p in plans] == ["uav1", "uav2"]
    assert len(plans[0].fence) == 1  # from the .plan: it carries the fence
    assert len(plans[1].mission) == 8 and plans[1].fence == []
    with pytest.raises(InputError, match="DIR"):
        load_plans(tmp_path / "missing")


# --------------------------------------------------------------------------- mavplan upload


def run_cli(*args: str):
    return CliRunner().invoke(cli, ["upload", *args], catch_exceptions=False)


def test_cli_upload_to_a_listening_vehicle_exits_0_and_prints_the_table(tmp_path):
    write_plan(plan("uav1", Firmware.PX4), tmp_path / "uav1.plan")
    with MockFleet([vehicle(Firmware.PX4)]) as fleet:
        port = fleet.urls[0].rsplit(":", 1)[1]
        result = run_cli(str(tmp_path / "uav1.plan"), "--udp-out", f"127.0.0.1:{port}", "--sysid", "1")
        stored = len(fleet.vehicles[0].items(MissionType.MISSION))
    assert result.exit_code == 0, result.output
    assert "uav1" in result.output and "yes" in result.output
    assert stored == len(plan("uav1", Firmware.PX4).mission)


def test_cli_listens_with_udp_for_several_vehicles_with_ids_1_2(tmp_path):
    write_plan(plan("uav1", Firmware.ARDUPILOT, 4), tmp_path / "uav1.plan")
    write_plan(plan("uav2", Firmware.ARDUPILOT, 6), tmp_path / "uav2.plan")
    port = free_udp_port()
    configs = [vehicle(Firmware.ARDUPILOT, s, mode=LinkMode.CONNECT, port=port) for s in (1, 2)]
    with MockFleet(configs, share_port=True) as fleet:
        result = run_cli(str(tmp_path), "--udp", f"127.0.0.1:{port}")
        stored = [len(fleet.vehicle(s).items(MissionType.MISSION)) for s in (1, 2)]
    assert result.exit_code == 0, result.output
    assert stored == [8, 10]


def test_cli_rejected_upload_exits_1_naming_the_result(tmp_path):
    write_plan(plan("uav1", Firmware.ARDUPILOT), tmp_path / "uav1.plan")
    with MockFleet([vehicle(Firmware.ARDUPILOT, reject=Rejection(mavlink.MAV_MISSION_NO_SPACE))]) as fleet:
        port = fleet.urls[0].rsplit(":", 1)[1]
        result = run_cli(str(tmp_path), "--udp-out", f"127.0.0.1:{port}", "--retries", "1")
    assert result.exit_code == 1
    assert "MAV_MISSION_NO_SPACE" in result.output and "not verified" in result.output


def test_cli_wrong_firmware_vehicle_exits_1(tmp_path):
    write_plan(plan("uav1", Firmware.PX4), tmp_path / "uav1.plan")
    with MockFleet([vehicle(Firmware.ARDUPILOT)]) as fleet:
        port = fleet.urls[0].rsplit(":", 1)[1]
        result = run_cli(str(tmp_path), "--udp-out", f"127.0.0.1:{port}")
        transfers = fleet.vehicles[0].transfers()
    assert result.exit_code == 1 and "built for px4" in result.output
    assert transfers == []


def test_cli_signing_key_as_passphrase_is_accepted_and_its_absence_refused(tmp_path):
    write_plan(plan("uav1", Firmware.ARDUPILOT, 3), tmp_path / "uav1.plan")
    key = parse_signing_key("correct horse battery staple")
    with MockFleet([vehicle(Firmware.ARDUPILOT, signing_key=key)]) as fleet:
        port = fleet.urls[0].rsplit(":", 1)[1]
        signed = run_cli(str(tmp_path), "--udp-out", f"127.0.0.1:{port}", "--signing-key", "correct horse battery staple")
        unsigned = run_cli(str(tmp_path), "--udp-out", f"127.0.0.1:{port}", "--retries", "0")
        hex_key = run_cli(str(tmp_path), "--udp-out", f"127.0.0.1:{port}", "--signing-key", key.hex())
    assert signed.exit_code == 0, signed.output
    assert hex_key.exit_code == 0, hex_key.output
    assert unsigned.exit_code == 1 and "needs --signing-key" in unsigned.output


def test_cli_dry_run_exits_0_without_a_vehicle(tmp_path):
    write_plan(plan("uav1", Firmware.PX4), tmp_path / "uav1.plan")
    result = run_cli(str(tmp_path), "--udp", "127.0.0.1:1", "--dry-run")
    assert result.exit_code == 0 and "dry run" in result.output


@pytest.mark.parametrize(
    "args, message",
    [
        (["--udp", "14550", "--tcp", "127.0.0.1:5760"], "at most one of --udp, --udp-out, --tcp, --serial"),
        (["--udp", "127.0.0.1:99999"], "port 1..65535"),
        (["--tcp", "127.0.0.1:abc"], "port 1..65535"),
        (["--signing-key", "  "], "64 hex digits or a non-empty passphrase"),
        ([], "uavs[uav1].link"),
    ],
)
def test_cli_bad_options_exit_2_with_one_line_each(tmp_path, args, message):
    write_plan(plan("uav1", Firmware.PX4), tmp_path / "uav1.plan")
    result = run_cli(str(tmp_path), *args)
    assert result.exit_code == 2
    assert message in result.output and "Traceback" not in result.output


def test_cli_missing_directory_exits_2(tmp_path):
    result = run_cli(str(tmp_path / "nope"), "--udp", "14550", "--dry-run")
    assert result.exit_code == 2 and "nope" in result.output


def test_cli_upload_over_tcp_as_to_sitl(tmp_path):
    from mavplan.link.mock_vehicle import Transport

    write_plan(plan("uav1", Firmware.ARDUPILOT), tmp_path / "uav1.plan")
    with MockFleet([vehicle(Firmware.ARDUPILOT, transport=Transport.TCP)]) as fleet:
        assert fleet.urls[0].startswith("tcp:")
        port = fleet.urls[0].rsplit(":", 1)[1]
        result = run_cli(str(tmp_path), "--tcp", f"127.0.0.1:{port}")
        stored = len(fleet.vehicles[0].items(MissionType.MISSION))
    assert result.exit_code == 0, result.output
    assert stored == len(plan("uav1", Firmware.ARDUPILOT).mission)


def test_signed_uploads_to_two_vehicles_sharing_one_port():
    key = bytes(range(32, 64))
    plans = [plan("uav1", Firmware.PX4, 5), plan("uav2", Firmware.PX4, 9)]
    configs = [vehicle(Firmware.PX4, s, mode=LinkMode.CONNECT, signing_key=key) for s in (1, 2)]
    with MockFleet(configs, share_port=True) as fleet:
        url = fleet.urls[0]
        results = upload_plans(plans, [Target(url, 1), Target(url, 2)], signing_key=key, timing=FAST, progress=False)
        rejected = [fleet.vehicle(s).rejected_signatures for s in (1, 2)]
    assert all(r.verified for r in results), [r.error for r in results]
    assert rejected == [0, 0]


def test_cli_without_a_link_option_uses_each_uav_link_from_the_embedded_scenario(tmp_path):
    """DIR/solution.json carries the scenario; its uavs[i].link (url + sysid) says where each UAV is."""
    from pathlib import Path

    import numpy as np
    import yaml

    from mavplan.model import NO_GT
    from mavplan.scenario import parse_scenario
    from mavplan.solution import Solution, write_solution

    with MockFleet([vehicle(Firmware.ARDUPILOT, 3), vehicle(Firmware.ARDUPILOT, 4)]) as fleet:
        document = yaml.safe_load((Path(__file__).resolve().parents[2] / "missions" / "plane_sitl.yaml").read_text())
        document["uavs"][0]["link"] = {"url": fleet.urls[0], "sysid": 3}
        document["uavs"][1]["link"] = {"url": fleet.urls[1], "sysid": 4}
        scenario = parse_scenario(document)
        n = scenario.n_slots
        t = np.linspace(0.0, 1.0, n + 1)[None, :, None]
        write_solution(Solution(
            scenario_name=scenario.name, scheme="no-opt", slot_s=scenario.slot_s, uav_names=list(scenario.uav_names),
            trajectories=scenario.starts[:, None, :] * (1 - t) + scenario.ends[:, None, :] * t,
            gt_names=list(scenario.gt_names), schedule=np.full((n, scenario.n_uavs), NO_GT, dtype=int),
            power_w=np.full((scenario.n_gts, n), scenario.radio.p_mean_w), throughput_bits_per_hz=0.0,
            scenario_document=scenario.document,
        ), tmp_path / "solution.json")
        write_plan(plan("uav1", Firmware.ARDUPILOT, 4), tmp_path / "uav1.plan")
        write_waypoints(plan("uav2", Firmware.ARDUPILOT, 6), tmp_path / "uav2.waypoints")
        result = run_cli(str(tmp_path))
        stored = [len(fleet.vehicle(s).items(MissionType.MISSION)) for s in (3, 4)]
    assert result.exit_code == 0, result.output
    assert stored == [8, 10]  # uav1 reached sysid 3 at its URL, uav2 (from .waypoints) sysid 4 at its own


def test_cli_waypoints_file_for_px4_needs_firmware_px4(tmp_path):
    write_waypoints(plan("uav1", Firmware.PX4, 5), tmp_path / "uav1.waypoints")
    with MockFleet([vehicle(Firmware.PX4)]) as fleet:
        port = fleet.urls[0].rsplit(":", 1)[1]
        as_ardupilot = run_cli(str(tmp_path / "uav1.waypoints"), "--udp-out", f"127.0.0.1:{port}")
        as_px4 = run_cli(str(tmp_path / "uav1.waypoints"), "--udp-out", f"127.0.0.1:{port}", "--firmware", "px4")
        stored = len(fleet.vehicles[0].items(MissionType.MISSION))
    assert as_ardupilot.exit_code == 1 and "runs px4" in as_ardupilot.output
    assert as_px4.exit_code == 0, as_px4.output
    assert stored == len(plan("uav1", Firmware.PX4, 5).mission)


def test_an_unexpected_error_in_one_upload_is_reported_for_that_vehicle_and_nothing_is_claimed(monkeypatch):
    from mavplan.link.client import MissionClient

    def broken(self, plan):
        raise RuntimeError("socket went away")

    monkeypatch.setattr(MissionClient, "upload_plan", broken)
    with MockFleet([vehicle(Firmware.PX4)]) as fleet:
        results = upload_plans([plan("uav1", Firmware.PX4)], [Target(fleet.urls[0], 1)], timing=FAST, progress=False)
    assert not results[0].verified and "unexpected error: RuntimeError('socket went away')" in results[0].error
    with pytest.raises(JobError, match="uav1: upload stopped by an unexpected error"):
        require_verified(results)


def test_cli_upload_over_a_serial_device(tmp_path):
    """--serial/--baud: pyserial opens a pseudo-terminal; a relay carries its bytes to the mock vehicle's UDP port."""
    import os
    import select
    import threading

    write_plan(plan("uav1", Firmware.PX4, 5), tmp_path / "uav1.plan")
    master, slave = os.openpty()
    stop = threading.Event()
    with MockFleet([vehicle(Firmware.PX4)]) as fleet, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as udp:
        udp.connect(("127.0.0.1", int(fleet.urls[0].rsplit(":", 1)[1])))

        def relay() -> None:  # serial byte stream <-> datagrams; pymavlink reassembles packets on both sides
            while not stop.is_set():
                readable, _, _ = select.select([master, udp], [], [], 0.05)
                try:
                    if master in readable:
                        udp.send(os.read(master, 4096))
                    if udp in readable:
                        os.write(master, udp.recv(4096))
                except OSError:
                    return

        thread = threading.Thread(target=relay, daemon=True)
        thread.start()
        try:
            result = run_cli(str(tmp_path / "uav1.plan"), "--serial", os.ttyname(slave), "--baud", "115200")
            stored = len(fleet.vehicles[0].items(MissionType.MISSION))
        finally:
            stop.set()
            thread.join(2)
            os.close(master)
            os.close(slave)
    assert result.exit_code == 0, result.output
    assert stored == len(plan("uav1", Firmware.PX4, 5).mission)
