"""``export_solution`` and ``mavplan export``: every file written, read back equal to the built missions."""

from __future__ import annotations

import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from pymavlink.dialects.v20 import common as mavlink

from mavplan.cli import cli
from mavplan.errors import InputError, JobError
from mavplan.mission import builder
from mavplan.mission.export import export_solution
from mavplan.mission.geojson import read_trajectories
from mavplan.mission.items import Firmware
from mavplan.mission.plan_file import plan_differences, read_plan
from mavplan.mission.schedule_csv import read_schedule_csv
from mavplan.mission.wpl import read_waypoints
from mavplan.model import NO_GT
from mavplan.scenario import load_scenario, parse_scenario
from mavplan.solution import Solution, write_solution

ALL_FILES = {"uav1.plan", "uav2.plan", "uav1.waypoints", "uav2.waypoints", "mission.geojson",
             "schedule.csv", "power.csv", "flyability.txt", "flyability.json"}


def _nan_to_zero(plan):
    def fix(item):
        return replace(item, **{f"param{i}": 0.0 for i, p in enumerate(item.params, start=1) if math.isnan(p)})
    return replace(plan, mission=[fix(i) for i in plan.mission], fence=[], rally=[])


@pytest.mark.parametrize("firmware", ["ardupilot", "px4"])
def test_every_file_is_written_and_missions_read_back_item_for_item(
        weaving_paper_solution, paper_scenario, tmp_path, firmware):
    result = export_solution(weaving_paper_solution, paper_scenario, firmware=firmware, out_dir=tmp_path)
    # ArduPlane: each UAV's timing table for the on-board clock keeper too (docs/onboard.md)
    expected = ALL_FILES | ({"uav1.clock.txt", "uav2.clock.txt"} if firmware == "ardupilot" else set())
    assert {p.name for p in result.files} == expected == {p.name for p in tmp_path.iterdir()}
    assert result.firmware is Firmware(firmware)
    for built in result.missions:
        assert plan_differences(built.plan, read_plan(tmp_path / f"{built.name}.plan")) == []
        back = read_waypoints(tmp_path / f"{built.name}.waypoints", firmware=firmware)
        assert plan_differences(_nan_to_zero(built.plan), back, home_exact=False) == []


def test_schedule_rows_name_the_waypoint_flown_in_each_slot(weaving_paper_solution, paper_scenario, tmp_path):
    result = export_solution(weaving_paper_solution, paper_scenario, firmware="px4", out_dir=tmp_path)
    rows = read_schedule_csv(tmp_path / "schedule.csv")
    assert len(rows) == weaving_paper_solution.n_slots * 2
    for built in result.missions:
        seqs = [r.mission_seq for r in rows if r.uav == built.name]
        assert seqs == list(built.slot_to_seq)
        assert all(built.plan.mission[s].command == mavlink.MAV_CMD_NAV_WAYPOINT for s in seqs)
        assert seqs == sorted(seqs) and len(set(seqs)) > 2


def test_geojson_holds_the_optimized_and_mission_lines(weaving_paper_solution, paper_scenario, tmp_path):
    export_solution(weaving_paper_solution, paper_scenario, formats=["geojson"], out_dir=tmp_path)
    doc = json.loads((tmp_path / "mission.geojson").read_text())
    missions = [f for f in doc["features"] if f["properties"]["kind"] == "mission"]
    assert [m["properties"]["uav"] for m in missions] == ["uav1", "uav2"]
    assert all(m["properties"]["firmware"] == "ardupilot" for m in missions)
    back = read_trajectories(tmp_path / "mission.geojson", paper_scenario.origin)
    assert abs(back["uav2"] - weaving_paper_solution.trajectories[1]).max() < 1e-3


def test_formats_choose_the_files_and_flyability_is_always_written(paper_solution, paper_scenario, tmp_path):
    result = export_solution(paper_solution, paper_scenario, formats=["csv"], out_dir=tmp_path)
    assert {p.name for p in result.files} == {"schedule.csv", "power.csv", "flyability.txt", "flyability.json"}
    report = json.loads((tmp_path / "flyability.json").read_text())
    assert [u["summary"]["uav"] for u in report["uavs"]] == ["uav1", "uav2"]
    assert "flyability uav1" in (tmp_path / "flyability.txt").read_text()


def test_unknown_format_or_firmware_is_bad_input(paper_solution, paper_scenario, tmp_path):
    with pytest.raises(InputError, match="--format"):
        export_solution(paper_solution, paper_scenario, formats=["kml"], out_dir=tmp_path)
    with pytest.raises(InputError, match="--firmware"):
        export_solution(paper_solution, paper_scenario, firmware="inav", out_dir=tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_too_many_items_fails_before_anything_is_written(paper_solution, paper_scenario, tmp_path, monkeypatch):
    monkeypatch.setitem(builder.MAX_ITEMS, Firmware.PX4, 5)
    keep = tmp_path / "uav1.plan"
    keep.write_text("the previous export")
    with pytest.raises(JobError, match="at most 5 items"):
        export_solution(paper_solution, paper_scenario, firmware="px4", out_dir=tmp_path)
    assert [p.name for p in tmp_path.iterdir()] == ["uav1.plan"] and keep.read_text() == "the previous export"


def test_strict_makes_a_flagged_leg_an_error_before_writing(weaving_paper_solution, paper_scenario, tmp_path):
    loose = export_solution(weaving_paper_solution, paper_scenario, firmware="ardupilot", out_dir=tmp_path / "loose")
    assert any(m.flyability.flagged_legs for m in loose.missions)
    with pytest.raises(JobError, match="over the airframe's limits"):
        export_solution(weaving_paper_solution, paper_scenario, firmware="ardupilot", out_dir=tmp_path / "strict",
                        strict=True)
    assert not (tmp_path / "strict").exists()


# --------------------------------------------------------------------------- the command line


@pytest.fixture
def solution_file(paper_solution, tmp_path):
    return write_solution(paper_solution, tmp_path / "run" / "solution.json")


def test_cli_writes_next_to_the_solution_by_default(solution_file):
    result = CliRunner().invoke(cli, ["export", str(solution_file.parent), "--firmware", "px4"])
    assert result.exit_code == 0, result.output
    assert ALL_FILES <= {p.name for p in solution_file.parent.iterdir()}
    assert read_plan(solution_file.parent / "uav1.plan").firmware is Firmware.PX4
    assert "uav1" in result.output and "wrote" in result.output


def test_cli_repeated_format_and_out_dir(solution_file, tmp_path):
    out = tmp_path / "only-plans"
    result = CliRunner().invoke(cli, ["export", str(solution_file), "--format", "plan", "--format", "waypoints",
                                      "-o", str(out), "--tolerance", "2"])
    assert result.exit_code == 0, result.output
    assert {p.name for p in out.iterdir()} == {"uav1.plan", "uav2.plan", "uav1.waypoints", "uav2.waypoints",
                                               "uav1.clock.txt", "uav2.clock.txt", "flyability.txt", "flyability.json"}
    assert read_waypoints(out / "uav2.waypoints").firmware is Firmware.ARDUPILOT  # the scenario's firmware


@pytest.mark.parametrize("args", [["--format", "kml"], ["--firmware", "inav"], ["--tolerance", "0"]])
def test_cli_bad_option_exits_2(solution_file, args):
    result = CliRunner().invoke(cli, ["export", str(solution_file), *args])
    assert result.exit_code == 2


def test_cli_missing_solution_exits_2_without_traceback(tmp_path):
    result = CliRunner().invoke(cli, ["export", str(tmp_path / "nothing.json")])
    assert result.exit_code == 2 and "Traceback" not in result.output
    assert "solution.json" in result.output


def test_cli_strict_flagged_leg_exits_1(weaving_paper_solution, tmp_path):
    path = write_solution(weaving_paper_solution, tmp_path / "w" / "solution.json")
    result = CliRunner().invoke(cli, ["export", str(path), "--strict", "--firmware", "ardupilot"])
    assert result.exit_code == 1, result.output
    assert {p.name for p in path.parent.iterdir()} == {"solution.json"}
    assert "over the airframe's limits" in result.output


def test_cli_groundspeed_ratio_divides_every_commanded_speed(solution_file, tmp_path):
    plain, sitl = tmp_path / "ratio-1", tmp_path / "ratio-1.066"
    for out, ratio in ((plain, "1"), (sitl, "1.066")):
        result = CliRunner().invoke(cli, ["export", str(solution_file), "--format", "plan", "-o", str(out),
                                          "--groundspeed-ratio", ratio])
        assert result.exit_code == 0, result.output

    def speeds(out):
        return [i.param2 for i in read_plan(out / "uav1.plan").mission if i.command == mavlink.MAV_CMD_DO_CHANGE_SPEED]

    # the timed part's speed (planned ground speed 22.36 m/s) is commanded as airspeed = ground / ratio;
    # the last command is cruise_speed, an airspeed already
    assert speeds(plain)[:-1] == pytest.approx([22.3607], abs=1e-3)
    assert speeds(sitl)[:-1] == pytest.approx([22.3607 / 1.066], abs=1e-3)
    assert speeds(plain)[-1] == speeds(sitl)[-1] == 22.0


def _long_weave(scenario, n_slots: int):
    """plane_sitl's airframe, n_slots of 2 s flown east at 20 m/s weaving +-60 m every 40 s: many waypoints."""
    doc = json.loads(json.dumps(scenario.document))
    doc["time"] = {"horizon": 2.0 * n_slots, "slot": 2.0}
    long = parse_scenario(doc)
    t = np.arange(n_slots + 1) * 2.0
    traj = np.array([np.column_stack([-1200.0 + 20.0 * t, y0 + 60.0 * np.sin(2 * np.pi * t / 40.0), np.full_like(t, 120.0)])
                     for y0 in (600.0, -600.0)])
    return Solution(scenario_name=long.name, scheme="joint", slot_s=2.0, uav_names=list(long.uav_names),
                    trajectories=traj, gt_names=list(long.gt_names), schedule=np.full((n_slots, 2), NO_GT),
                    power_w=np.zeros((long.n_gts, n_slots)), throughput_bits_per_hz=0.0,
                    scenario_document=long.document)


def test_cli_mission_over_the_firmwares_item_limit_exits_1_before_writing_anything(tmp_path):
    scenario = load_scenario(Path(__file__).resolve().parents[2] / "missions" / "plane_sitl.yaml")
    path = write_solution(_long_weave(scenario, 2000), tmp_path / "long" / "solution.json")  # ~640 / ~800 items
    out = tmp_path / "out"
    for firmware, limit in (("px4", 500), ("ardupilot", 700)):
        result = CliRunner().invoke(cli, ["export", str(path), "--firmware", firmware, "-o", str(out)])
        assert result.exit_code == 1, result.output
        assert f"mission too long for {firmware} (at most {limit} items): uav1: " in result.output
        assert "--tolerance" in result.output and "Traceback" not in result.output
        assert not out.exists()
    # the same solution fits once the tolerance lets fewer waypoints through
    loose = CliRunner().invoke(cli, ["export", str(path), "--firmware", "px4", "-o", str(out), "--tolerance", "30"])
    assert loose.exit_code == 0, loose.output
    assert 100 < len(read_plan(out / "uav1.plan").mission) <= 500
