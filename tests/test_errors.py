"""Bad input is named in one line: where, what was found, what was expected (mavplan/errors.py)."""

from __future__ import annotations

from mavplan.errors import InputError, Problem


def test_a_problem_names_the_key_the_value_and_what_was_expected():
    assert str(Problem("vehicle.v_max", -3.0, "a speed > 0 m/s")) == "vehicle.v_max: got -3.0, expected a speed > 0 m/s"
    assert str(InputError(Problem("", "x", "a mapping"), source="a.yaml")) == "a.yaml: <top>: got 'x', expected a mapping"


def test_a_long_path_keeps_its_file_name_when_it_is_shortened():
    path = "/tmp/" + "deep/" * 60 + "uav1.clock.txt"
    text = str(Problem("--onboard-clock", path, "the UAV's timing table"))
    shown = text.split("got ")[1].split(", expected")[0]
    assert len(shown) <= 160 and "..." in shown
    assert shown.startswith("'/tmp/deep/") and shown.endswith("uav1.clock.txt'")


def test_a_path_of_ordinary_length_is_shown_whole():
    path = "/tmp/pytest-of-root/pytest-159/popen-gw2/test_an_output_directory_that_0/a_file/out"
    assert repr(path) in str(Problem("--out", path, "a directory"))
