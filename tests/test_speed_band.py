"""``vehicle.wind_max``: the ground-speed band a plan keeps so that the airframe flies it in wind.

The band is derived from the wind triangle, so the tests check it against the
triangle itself: for every ground speed of the band and every wind direction
up to ``wind_max``, the airspeed needed lies within the airframe's limits, and
just outside the band some direction needs more (or less) than the airframe has.
"""

from __future__ import annotations

import copy
import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from mavplan.cli import cli
from mavplan.errors import InputError
from mavplan.scenario import load_scenario, parse_scenario, speed_band, wind_max_allowed

MISSIONS = Path(__file__).resolve().parents[1] / "missions"
PLANE = yaml.safe_load((MISSIONS / "plane_sitl.yaml").read_text())


def plane(**vehicle) -> dict:
    doc = copy.deepcopy(PLANE)
    doc["vehicle"].update(vehicle)
    return doc


def airspeed_needed(ground: float, wind: float, wind_to_course_deg: np.ndarray, ratio: float) -> np.ndarray:
    """Commanded airspeed (m/s) that makes ``ground`` m/s along a course with a wind of ``wind`` m/s at the angle
    given (0: tailwind): the air-relative vector ``g d - w`` in still-air ground units, divided by ``ratio``."""
    a = np.radians(wind_to_course_deg)
    gx, gy = ground - wind * np.cos(a), -wind * np.sin(a)
    return np.hypot(gx, gy) / ratio


ANGLES = np.linspace(0.0, 360.0, 721)


@pytest.mark.parametrize("wind", [2.0, 6.0, 9.0])
def test_every_speed_of_the_band_is_flyable_in_every_wind_direction(wind):
    ratio, a_min, a_max = 1.066, 10.0, 30.0
    lo, hi = speed_band(0.0, 100.0, a_min, a_max, ratio, wind)
    assert lo < hi
    for g in np.linspace(lo, hi, 25):
        need = airspeed_needed(g, wind, ANGLES, ratio)
        assert need.min() >= a_min - 1e-9 and need.max() <= a_max + 1e-9
    # and the band is the widest such: 1 cm/s outside it some direction needs what the airframe lacks
    assert airspeed_needed(lo - 0.01, wind, ANGLES, ratio).min() < a_min
    assert airspeed_needed(hi + 0.01, wind, ANGLES, ratio).max() > a_max


def test_the_scenario_limits_stay_inside_the_band_they_are_narrowed_to():
    assert speed_band(14.0, 26.0, 10.0, 30.0, 1.066, 6.0) == pytest.approx((16.66, 25.98))
    assert speed_band(20.0, 22.0, 10.0, 30.0, 1.066, 6.0) == (20.0, 22.0)  # already inside: unchanged


def test_no_wind_max_keeps_the_limits_as_written():
    s = parse_scenario(plane())
    assert (s.limits.v_min, s.limits.v_max, s.limits.wind_max) == (14.0, 26.0, 0.0)
    assert s.notes == [] and not s.limits.narrowed_by_wind
    # even where the airspeed limits alone would narrow it (today's meaning kept)
    s = parse_scenario(plane(airspeed_max=20.0))
    assert s.limits.v_max == 26.0


def test_wind_max_narrows_what_the_optimizer_and_the_checker_use():
    s = load_scenario(MISSIONS / "plane_sitl_wind.yaml")
    lim = s.limits
    assert lim.wind_max == 6.0 and lim.narrowed_by_wind
    assert (lim.v_min_set, lim.v_max_set) == (14.0, 26.0)
    assert lim.v_min == pytest.approx(10.0 * 1.066 + 6.0) and lim.v_max == pytest.approx(30.0 * 1.066 - 6.0)
    assert len(s.notes) == 1 and "16.66..25.98 m/s" in s.notes[0] and "wind_max 6" in s.notes[0]
    # the rest is plane_sitl.yaml's
    base = load_scenario(MISSIONS / "plane_sitl.yaml")
    np.testing.assert_array_equal(s.starts, base.starts)
    np.testing.assert_array_equal(s.gt_positions, base.gt_positions)


def test_the_band_survives_the_embedded_document():
    s = parse_scenario(plane(wind_max=4.0))
    again = parse_scenario(s.document)
    assert (again.limits.v_min, again.limits.v_max) == (s.limits.v_min, s.limits.v_max)
    assert again.without_angle_limits().limits.v_min == s.limits.v_min


def test_an_empty_band_names_wind_max_its_value_and_the_largest_that_fits():
    allowed = wind_max_allowed(14.0, 26.0, 10.0, 30.0, 1.066)
    assert allowed == pytest.approx(1.066 * (30.0 - 10.0) / 2)  # the two airspeed ends meet first
    lo, hi = speed_band(14.0, 26.0, 10.0, 30.0, 1.066, allowed)
    assert lo == pytest.approx(hi)
    with pytest.raises(InputError) as info:
        parse_scenario(plane(wind_max=16.0))
    lines = info.value.render().splitlines()
    assert len(lines) == 1, lines
    line = lines[0]
    assert line.startswith("vehicle.wind_max: got 16.0, expected at most 10.66 m/s")
    assert "is empty" in line and "limits.v_max=26" in line and "26.66..15.98 m/s" in line


def test_an_airframe_too_narrow_for_any_margin_says_so():
    with pytest.raises(InputError) as info:
        parse_scenario(plane(airspeed_min=25.0, airspeed_max=26.0, wind_max=1.0))
    assert "expected 0 (no wind margin fits these limits)" in info.value.render()


def test_a_negative_wind_max_is_a_schema_error():
    with pytest.raises(InputError) as info:
        parse_scenario(plane(wind_max=-1.0))
    assert info.value.render().startswith("vehicle.wind_max: got -1.0, expected")


def test_the_plan_command_exits_2_on_an_empty_band_without_a_traceback(tmp_path):
    path = tmp_path / "windy.yaml"
    path.write_text(yaml.safe_dump(plane(wind_max=20.0)))
    result = CliRunner().invoke(cli, ["plan", str(path), "-o", str(tmp_path / "out")])
    assert result.exit_code == 2, result.output
    assert isinstance(result.exception, SystemExit)
    assert "vehicle.wind_max" in result.output and "Traceback" not in result.output
    assert not (tmp_path / "out").exists()


def test_math_of_the_band_edges():
    # the edges are exactly the tailwind and headwind cases of the triangle
    ratio, wind = 1.066, 6.0
    lo, hi = speed_band(0.0, 100.0, 10.0, 30.0, ratio, wind)
    assert airspeed_needed(lo, wind, np.array([0.0]), ratio)[0] == pytest.approx(10.0)
    assert airspeed_needed(hi, wind, np.array([180.0]), ratio)[0] == pytest.approx(30.0)
    assert math.isclose(hi - lo, ratio * 20.0 - 2 * wind)
