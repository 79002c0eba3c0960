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


def test_read_yaml_gives_the_pure_python_loaders_documents():
    """libyaml's parser (used when PyYAML has it) yields exactly SafeLoader's document for every example file."""
    from pathlib import Path

    import yaml

    from mavplan.fileio import read_yaml

    files = sorted((Path(__file__).resolve().parents[1] / "missions").glob("*.yaml"))
    assert files
    for path in files:
        expected = yaml.load(path.read_text(encoding="utf-8"), Loader=yaml.SafeLoader)
        assert read_yaml(path, argument="SCENARIO", what="scenario") == expected, path.name


def test_read_yaml_error_names_line_and_column(tmp_path):
    """Bad YAML: the pure-Python SafeLoader's line, column and problem, whichever parser ran first."""
    import yaml

    from mavplan.errors import InputError
    from mavplan.fileio import read_yaml

    bad = tmp_path / "bad.yaml"
    bad.write_text("name: x\nlimits: {v_max: 1\nuavs: [\n", encoding="utf-8")
    with pytest.raises(yaml.YAMLError) as pure:
        yaml.load(bad.read_text(encoding="utf-8"), Loader=yaml.SafeLoader)
    mark = pure.value.problem_mark
    with pytest.raises(InputError) as err:
        read_yaml(bad, argument="SCENARIO", what="scenario")
    text = err.value.render()
    assert f"line {mark.line + 1}, column {mark.column + 1}" in text
    assert pure.value.problem in text


def test_write_texts_writes_each_file_atomically_in_order(tmp_path):
    from mavplan.fileio import write_texts

    files = [(tmp_path / f"sub{i % 2}" / f"f{i}.txt", f"text {i}\n" * (i + 1)) for i in range(7)]
    assert write_texts(files) == [p for p, _ in files]
    for path, text in files:
        assert path.read_text() == text
    assert not [p for p in tmp_path.rglob(".*.tmp")]


def test_write_texts_raises_the_first_failure_and_writes_the_rest(tmp_path):
    from mavplan.fileio import write_texts

    blocker = tmp_path / "not_a_dir"
    blocker.write_text("x")
    files = [(tmp_path / "a.txt", "a"), (blocker / "b.txt", "b"), (tmp_path / "c.txt", "c")]
    with pytest.raises(OSError):
        write_texts(files)
    assert (tmp_path / "a.txt").read_text() == "a" and (tmp_path / "c.txt").read_text() == "c"
