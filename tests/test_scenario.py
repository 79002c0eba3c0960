"""Loading scenario files: every kind of bad input is one clear line; good files load exactly."""

from __future__ import annotations

import copy
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pymap3d
import pytest
import yaml
from click.testing import CliRunner

from mavplan.cli import cli
from mavplan.errors import InputError
from mavplan.scenario import load_scenario, parse_scenario

MISSIONS = Path(__file__).resolve().parents[1] / "missions"
PAPER = yaml.safe_load((MISSIONS / "paper.yaml").read_text())


def paper() -> dict:
    """A deep copy of paper.yaml's document."""
    return copy.deepcopy(PAPER)


def problems_of(document: dict) -> list[str]:
    """The lines the loader reports for ``document`` (fails the test when it loads)."""
    with pytest.raises(InputError) as info:
        parse_scenario(document)
    lines = info.value.render().splitlines()
    assert len(lines) == len(info.value.problems)  # one line per problem
    return lines


def only_line(document: dict, path: str) -> str:
    lines = problems_of(document)
    matching = [line for line in lines if line.startswith(path + ":")]
    assert matching, f"no problem reported at {path}: {lines}"
    return matching[0]


# --------------------------------------------------------------------------- good files


@pytest.mark.parametrize("name", ["paper", "paper_noangle", "paper_noerror", "paper_q90", "swarm", "plane_sitl"])
def test_every_example_mission_loads(name):
    s = load_scenario(MISSIONS / f"{name}.yaml")
    assert s.name == name
    assert s.starts.shape == (s.n_uavs, 3) and s.gt_positions.shape == (s.n_gts, 3)


def test_paper_yaml_is_the_papers_section_v_scenario():
    s = load_scenario(MISSIONS / "paper.yaml")
    assert (s.horizon_s, s.slot_s, s.n_slots) == (20.0, 0.5, 40)
    np.testing.assert_array_equal(s.starts, [[50, 100, 200], [50, -100, 200]])
    np.testing.assert_array_equal(s.ends, [[450, -100, 200], [450, 100, 200]])
    np.testing.assert_array_equal(s.gt_positions, [[100, -200, 0], [200, 50, 0], [100, 200, 0], [400, -200, 0]])
    np.testing.assert_array_equal(s.jammer_positions, [[100, -50, 0], [400, 50, 0]])
    np.testing.assert_array_equal(s.jammer_radii, [30, 60])
    np.testing.assert_array_equal(s.jammer_powers, [0.4, 0.4])
    lim = s.limits
    assert (lim.h_min, lim.h_max, lim.v_max, lim.d_min, lim.turn_max_deg, lim.climb_max_deg) == (100, 200, 60, 10, 45, 45)
    assert (s.radio.p_mean_w, s.radio.p_peak_w) == (0.2, 0.5)
    assert s.radio.beta0 == pytest.approx(1e-3)
    assert s.radio.noise_w == pytest.approx(10 ** (-199 / 10))  # -169 dBm/Hz over 1 Hz
    assert s.solver.tolerance == 1e-3
    assert s.initial_association == {"uav1": ("gt3", "gt4"), "uav2": ("gt1", "gt2")}


def test_paper_variants_differ_from_paper_only_where_their_benchmark_says():
    base = load_scenario(MISSIONS / "paper.yaml")
    noangle = load_scenario(MISSIONS / "paper_noangle.yaml")
    noerror = load_scenario(MISSIONS / "paper_noerror.yaml")
    q90 = load_scenario(MISSIONS / "paper_q90.yaml")
    assert (noangle.limits.turn_max_deg, noangle.limits.climb_max_deg) == (180, 90)
    assert not noangle.limits.has_turn_limit and not noangle.limits.has_climb_limit
    np.testing.assert_array_equal(noerror.jammer_radii, [0, 0])
    np.testing.assert_array_equal(q90.jammer_radii, [30, 90])
    for variant in (noangle, noerror, q90):
        np.testing.assert_array_equal(variant.starts, base.starts)
        np.testing.assert_array_equal(variant.gt_positions, base.gt_positions)
        assert variant.radio == base.radio
    assert noerror.limits == base.limits and q90.limits == base.limits


def test_swarm_is_at_least_six_uavs_24_gts_5_jammers_120_slots_with_fixed_wing_limits():
    s = load_scenario(MISSIONS / "swarm.yaml")
    assert s.n_uavs >= 6 and s.n_gts >= 24 and s.n_jammers >= 5 and s.n_slots >= 120
    assert s.limits.v_min > 0 and s.limits.has_turn_limit and s.limits.has_climb_limit


def test_plane_sitl_fits_arduplane_sitl():
    s = load_scenario(MISSIONS / "plane_sitl.yaml")
    lim, v = s.limits, s.vehicle
    assert s.n_uavs == 2 and s.slot_s == pytest.approx(2.0)
    # planned ground speeds, commanded as airspeed = ground / 1.066 (MAVLINK.md 9.1), inside 10..30 m/s
    assert v.airspeed_min <= lim.v_min / 1.066 and lim.v_max / 1.066 <= v.airspeed_max
    # the per-slot turn limit needs at most max_bank_deg at every planned speed
    for speed in (lim.v_min, lim.v_max):
        radius = speed * s.slot_s / math.radians(lim.turn_max_deg)
        bank = math.degrees(math.atan(speed**2 / (9.81 * radius)))
        assert bank <= v.max_bank_deg
    assert lim.climb_max_deg <= 8 and lim.v_max * math.sin(math.radians(lim.climb_max_deg)) <= v.max_climb_rate
    assert (v.firmware, v.takeoff_alt, v.end, v.max_bank_deg) == ("ardupilot", 50.0, "loiter", 45.0)
    assert [(link.url, link.sysid) for link in s.uav_links] == [("tcp:127.0.0.1:5760", 1), ("tcp:127.0.0.1:5770", 2)]
    assert (s.origin.lat_deg, s.origin.lon_deg, s.origin.height_m) == (-35.363261, 149.165230, 584.0)
    assert np.all(np.linalg.norm(s.gt_positions[:, :2], axis=1) < 3000)  # a few km around home


def test_geodetic_positions_are_converted_like_pymap3d_to_within_a_millimetre():
    doc = paper()
    o = doc["origin"]
    points = {
        ("uavs", 0, "start"): (-35.3625, 149.1660, 150.0),
        ("uavs", 1, "end"): (-35.3590, 149.1700, 180.0),
        ("ground_terminals", 2, "position"): (-35.3700, 149.1600, 0.0),
    }
    for (section, i, key), (lat, lon, alt) in points.items():
        doc[section][i][key] = {"lat": lat, "lon": lon, "alt": alt}
    doc["limits"]["v_max"] = 200.0  # keep the far end reachable
    s = parse_scenario(doc)
    got = {
        ("uavs", 0, "start"): s.starts[0],
        ("uavs", 1, "end"): s.ends[1],
        ("ground_terminals", 2, "position"): s.gt_positions[2],
    }
    for where, (lat, lon, alt) in points.items():
        # alt is height above the origin's ellipsoidal height
        expected = pymap3d.geodetic2enu(lat, lon, o["alt_amsl"] + alt, o["lat"], o["lon"], o["alt_amsl"])
        np.testing.assert_allclose(got[where], expected, atol=1e-3, rtol=0)
    assert 100.0 < s.starts[0][2] < 150.0  # the ENU up of a point ~100 m away is just under its alt


# --------------------------------------------------------------------------- schema errors


def test_an_unknown_key_is_named_with_its_path():
    doc = paper()
    doc["limits"]["vmax"] = 60.0
    line = only_line(doc, "limits.vmax")
    assert "60.0" in line and "unknown" in line


def test_an_unknown_top_level_key_is_reported():
    doc = paper()
    doc["jammer"] = []
    assert "unknown" in only_line(doc, "jammer")


@pytest.mark.parametrize("value", ["fast", "60", True])
def test_a_wrong_type_is_reported_not_coerced(value):
    doc = paper()
    doc["limits"]["v_max"] = value
    line = only_line(doc, "limits.v_max")
    assert repr(value) in line and "number" in line


def test_a_position_of_the_wrong_shape_names_the_uav():
    doc = paper()
    doc["uavs"][1]["start"] = [50, -100]
    line = only_line(doc, "uavs[1].start")
    assert "[50, -100]" in line and "[x, y, z]" in line


def test_a_non_number_inside_a_position_names_the_coordinate():
    doc = paper()
    doc["ground_terminals"][3]["position"] = [400, "south", 0]
    assert "'south'" in only_line(doc, "ground_terminals[3].position[1]")


def test_a_missing_required_key_is_reported():
    doc = paper()
    del doc["time"]
    assert "required" in only_line(doc, "time")
    doc = paper()
    del doc["uavs"][0]["end"]
    assert "required" in only_line(doc, "uavs[0].end")


def test_nan_is_rejected_in_numbers_and_positions():
    doc = paper()
    doc["limits"]["h_min"] = float("nan")
    doc["jammers"][1]["position"] = [400, float("inf"), 0]
    lines = problems_of(doc)
    assert any(line.startswith("limits.h_min:") and "nan" in line and "finite" in line for line in lines)
    assert any(line.startswith("jammers[1].position[1]:") and "finite" in line for line in lines)


@pytest.mark.parametrize("key", ["uavs", "ground_terminals"])
def test_an_empty_list_where_one_item_is_needed(key):
    doc = paper()
    doc[key] = []
    assert "at least 1" in only_line(doc, key)


def test_a_value_out_of_range_says_the_range():
    doc = paper()
    doc["jammers"][0]["radius"] = -5
    assert ">= 0" in only_line(doc, "jammers[0].radius").replace("greater than or equal to", ">=")


def test_every_problem_is_reported_at_once_one_line_each():
    doc = paper()
    doc["limits"]["vmax"] = 1
    doc["radio"]["p_peak"] = "high"
    del doc["time"]["slot"]
    lines = problems_of(doc)
    assert {line.split(":")[0] for line in lines} == {"limits.vmax", "radio.p_peak", "time.slot"}


def test_a_document_that_is_not_a_mapping():
    with pytest.raises(InputError) as info:
        parse_scenario([1, 2, 3])
    assert "mapping" in info.value.render()


def test_a_missing_file_and_bad_yaml_are_input_errors(tmp_path):
    with pytest.raises(InputError, match="existing scenario"):
        load_scenario(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("version: 1\nlimits: [1, 2\n")
    with pytest.raises(InputError, match="line 3"):
        load_scenario(bad)


# --------------------------------------------------------------------------- physically impossible data


def test_a_start_or_end_outside_the_altitude_band():
    doc = paper()
    doc["uavs"][0]["start"] = [50, 100, 250]
    doc["uavs"][1]["end"] = [450, 100, 50]
    lines = problems_of(doc)
    assert any(line.startswith("uavs[0].start:") and "[100.0, 200.0]" in line and "C3" in line for line in lines)
    assert any(line.startswith("uavs[1].end:") and "50.0" in line and "C3" in line for line in lines)


def test_starts_or_ends_closer_than_d_min():
    doc = paper()
    doc["uavs"][1]["start"] = [50, 95, 200]  # 5 m from uav1's start
    doc["uavs"][1]["end"] = [450, -100, 195]  # 5 m from uav1's end
    lines = problems_of(doc)
    assert any(line.startswith("uavs[1].start:") and "d_min=10" in line and "5.00 m" in line for line in lines)
    assert any(line.startswith("uavs[1].end:") and "d_min=10" in line for line in lines)


def test_an_end_unreachable_within_v_max_times_horizon():
    doc = paper()
    doc["uavs"][0]["end"] = [1500, -100, 200]  # 1463.7 m away, v_max T = 1200 m
    line = only_line(doc, "uavs[0].end")
    assert "1200" in line and "1463.73" in line and "C2" in line


def test_h_min_above_h_max():
    doc = paper()
    doc["limits"]["h_min"] = 250.0
    assert "h_max=200" in only_line(doc, "limits.h_min")


def test_a_start_inside_an_uncertainty_region():
    doc = paper()
    doc["limits"]["h_min"] = 10.0
    doc["uavs"][0]["start"] = [100, -50, 20]  # 20 m above j1's estimate, Q1 = 30 m
    line = only_line(doc, "uavs[0].start")
    assert "j1" in line and "30" in line and "C10" in line


def test_the_jammer_margin_widens_the_keep_out_of_start_and_end():
    doc = paper()
    doc["limits"]["jammer_margin"] = 200.0  # j1 at (100, -50, 0), Q1 = 30: uav2's start is 206 m away
    line = only_line(doc, "uavs[1].start")
    assert "230" in line and "j1" in line


def test_a_slot_that_does_not_divide_the_horizon():
    doc = paper()
    doc["time"]["slot"] = 0.3
    assert "divides" in only_line(doc, "time.slot")


def test_a_jammer_estimate_above_h_min():
    doc = paper()
    doc["jammers"][0]["position"] = [100, -50, 120]
    assert "h_min" in only_line(doc, "jammers[0].position")


def test_p_mean_above_p_peak():
    doc = paper()
    doc["radio"]["p_mean"] = 0.6
    assert "p_peak=0.5" in only_line(doc, "radio.p_mean")


def test_an_initial_association_naming_an_unknown_uav_or_gt():
    doc = paper()
    doc["initial"]["association"] = {"uav1": ["gt3", "gt9"], "uav7": ["gt1"]}
    lines = problems_of(doc)
    assert any(line.startswith("initial.association.uav1[1]:") and "'gt9'" in line for line in lines)
    assert any(line.startswith("initial.association.uav7:") for line in lines)


def test_repeated_names_are_rejected():
    doc = paper()
    doc["ground_terminals"][1]["name"] = "gt1"
    assert "unique" in only_line(doc, "ground_terminals")


# --------------------------------------------------------------------------- derived scenarios


def test_radius_scale_and_no_angle_survive_the_embedded_document():
    s = load_scenario(MISSIONS / "paper.yaml")
    scaled = parse_scenario(s.with_radius_scale(1.5).document)
    np.testing.assert_array_equal(scaled.jammer_radii, [45, 90])
    free = parse_scenario(s.without_angle_limits().document)
    assert (free.limits.turn_max_deg, free.limits.climb_max_deg) == (180, 90)
    with pytest.raises(InputError):
        s.with_radius_scale(-1)


# --------------------------------------------------------------------------- the command line


def _bad_scenario(tmp_path: Path) -> Path:
    doc = paper()
    doc["limits"]["vmax"] = 60.0
    doc["uavs"][0]["start"] = [50, 100, 250]
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def test_plan_on_a_bad_scenario_exits_2_with_one_line_per_problem(tmp_path):
    path = _bad_scenario(tmp_path)
    result = CliRunner().invoke(cli, ["plan", str(path), "-o", str(tmp_path / "out")])
    assert result.exit_code == 2, result.output
    assert isinstance(result.exception, SystemExit)  # no exception escaped
    assert "limits.vmax" in result.output and "Traceback" not in result.output
    assert not (tmp_path / "out").exists()


def test_the_installed_command_prints_no_traceback_for_a_bad_scenario(tmp_path):
    path = _bad_scenario(tmp_path)
    proc = subprocess.run([sys.executable, "-m", "mavplan", "plan", str(path), "-o", str(tmp_path / "out")],
                          capture_output=True, text=True, timeout=60, cwd=Path(__file__).resolve().parents[1])
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr + proc.stdout
    error_lines = [line for line in proc.stderr.splitlines() if line.startswith("error:")]
    assert len(error_lines) == 1  # the schema pass stops before the physics pass
    assert "limits.vmax: got 60.0, expected no such key" in error_lines[0]
