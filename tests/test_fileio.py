"""Outputs are written atomically: a reader sees the old file or the new one, never a torn one."""

import json
import os

import pytest

from mavplan.fileio import atomic_open, write_json, write_text


def test_write_text_creates_parents_and_leaves_no_temporary(tmp_path):
    target = tmp_path / "a" / "b" / "out.txt"
    write_text(target, "hello\n")
    assert target.read_text() == "hello\n"
    assert os.listdir(target.parent) == ["out.txt"]


def test_a_failure_while_writing_keeps_the_old_file(tmp_path):
    target = tmp_path / "solution.json"
    write_json(target, {"version": 1})
    with pytest.raises(RuntimeError):
        with atomic_open(target, "w") as handle:
            handle.write('{"version": 2, "trunc')
            raise RuntimeError("disk full")
    assert json.loads(target.read_text()) == {"version": 1}
    assert os.listdir(tmp_path) == ["solution.json"]


def test_nan_is_refused_in_json(tmp_path):
    with pytest.raises(ValueError):
        write_json(tmp_path / "x.json", {"p": float("nan")})
    assert not (tmp_path / "x.json").exists()
