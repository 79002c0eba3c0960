"""``mavplan plan`` end to end: progress and summary on the terminal, files only for a feasible plan.

The paper's scenario is planned once through the command line for the whole
module; the failure cases replace the optimizer so that no solve is needed.
"""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

import mavplan.optimize
from mavplan.cli import cli
from mavplan.optimize import optimize as real_optimize
from mavplan.optimize.feasibility import true_throughput

MISSIONS = Path(__file__).resolve().parents[1] / "missions"
PAPER = MISSIONS / "paper.yaml"


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    """``mavplan plan missions/paper.yaml`` (no missions, no figures): the CLI result and its directory."""
    out = tmp_path_factory.mktemp("plan") / "paper"
    result = CliRunner().invoke(
        cli, ["plan", str(PAPER), "-o", str(out), "--no-missions", "--no-figures", "--monte-carlo", "50"],
        terminal_width=120,
    )
    return result, out


def test_plan_exits_0_and_writes_a_checked_solution_and_the_schedule(planned):
    result, out = planned
    assert result.exit_code == 0, result.output
    solution = json.loads((out / "solution.json").read_text())
    assert solution["version"] == 1 and solution["scheme"] == "joint"
    assert solution["check"]["feasible"] is True and solution["check"]["violations"] == []
    assert solution["check"]["monte_carlo"]["below_worst_case"] == 0
    with (out / "schedule.csv").open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert {int(r["slot"]) for r in rows} == set(range(1, 41))
    assert not (out / "solution.infeasible.json").exists()


def test_plan_prints_one_progress_line_per_bcd_iteration_with_throughput_change_and_time(planned):
    result, out = planned
    history = json.loads((out / "solution.json").read_text())["history"]
    pattern = re.compile(r"^\s*iter\s+(\d+)\s+(\S+)\s+([\d.]+) bit/Hz\s+change\s+(\S*)\s+sca\s+\d+\s+([\d.]+) s$")
    lines = [line for line in result.output.splitlines() if line.lstrip().startswith("iter ")]
    matches = [pattern.search(line) for line in lines]
    assert lines and all(matches), lines
    # joint races several starts, each line labelled with its start; the kept start's lines are the history
    runs: dict[str, list] = {}
    for m in matches:
        runs.setdefault(m.group(2), []).append(m)
    assert len(runs) >= 2 and all(int(run[0].group(1)) == 0 for run in runs.values())
    kept = [run for run in runs.values() if len(run) == len(history)
            and all(float(m.group(3)) == pytest.approx(r["throughput_bits_per_hz"], abs=1e-4) for m, r in zip(run, history))]
    assert len(history) >= 3 and len(kept) == 1, lines
    for m, record in zip(kept[0], history):
        assert int(m.group(1)) == record["iteration"]
        assert float(m.group(3)) == pytest.approx(record["throughput_bits_per_hz"], abs=1e-4)
        if record["iteration"] > 0:
            assert float(m.group(4)) == pytest.approx(record["relative_change"], rel=1e-2)
        assert float(m.group(5)) == pytest.approx(record["seconds"], abs=0.01)


def test_plan_ends_with_a_summary_table_and_prints_no_warning(planned):
    result, out = planned
    solution = json.loads((out / "solution.json").read_text())
    text = result.output
    assert f"{solution['throughput_bits_per_hz']:.4f} bit/Hz" in text.split("worst-case throughput")[-1]
    for row in ("recomputed by the checker", "Monte Carlo realized min / mean", "BCD iterations", "converged",
                "SCA solves", "solver seconds (all starts) / wall", "feasible (independent check)"):
        assert row in text, row
    assert "Warning" not in text and "Traceback" not in text


def _crossing_plan(scenario):
    """The No opt. plan with the separating tent removed: the straight lines meet at (250, 0, 200) (C8)."""
    solution = real_optimize(scenario, "no-opt")
    f = np.linspace(0.0, 1.0, scenario.n_slots + 1)[None, :, None]
    solution.trajectories = scenario.starts[:, None, :] + f * (scenario.ends - scenario.starts)[:, None, :]
    solution.throughput_bits_per_hz = true_throughput(scenario, solution.trajectories, solution.schedule, solution.power_w)
    return solution


def test_an_infeasible_plan_exits_1_and_is_written_only_as_a_diagnosis(tmp_path, monkeypatch):
    monkeypatch.setattr(mavplan.optimize, "optimize", lambda scenario, scheme, **kw: _crossing_plan(scenario))
    out = tmp_path / "out"
    result = CliRunner().invoke(cli, ["plan", str(PAPER), "-o", str(out), "--no-figures", "--monte-carlo", "0"])
    assert result.exit_code == 1, result.output
    assert isinstance(result.exception, SystemExit) and "Traceback" not in result.output
    assert "failed:" in result.output and "C8" in result.output
    assert not (out / "solution.json").exists() and not (out / "schedule.csv").exists()
    assert not list(out.glob("*.plan")) and not list(out.glob("*.waypoints"))
    diagnosis = json.loads((out / "solution.infeasible.json").read_text())
    assert diagnosis["check"]["feasible"] is False
    assert diagnosis["check"]["violation_counts"] == {"C8": 1}


def test_an_infeasible_rerun_keeps_the_earlier_good_plan_and_says_so(tmp_path, monkeypatch):
    out = tmp_path / "out"
    out.mkdir()
    (out / "solution.json").write_text('{"earlier": true}')
    monkeypatch.setattr(mavplan.optimize, "optimize", lambda scenario, scheme, **kw: _crossing_plan(scenario))
    result = CliRunner().invoke(cli, ["plan", str(PAPER), "-o", str(out), "--no-figures", "--monte-carlo", "0"],
                                terminal_width=300)
    assert result.exit_code == 1, result.output
    assert (out / "solution.json").read_text() == '{"earlier": true}'
    assert "the solution.json already there is from an earlier run, left as it was" in result.output


def test_a_feasible_rerun_removes_the_earlier_runs_diagnosis(tmp_path, monkeypatch):
    out = tmp_path / "out"
    with monkeypatch.context() as m:
        m.setattr(mavplan.optimize, "optimize", lambda scenario, scheme, **kw: _crossing_plan(scenario))
        failed = CliRunner().invoke(cli, ["plan", str(PAPER), "-o", str(out), "--no-figures", "--monte-carlo", "0"])
    assert failed.exit_code == 1 and (out / "solution.infeasible.json").exists()
    good = CliRunner().invoke(cli, ["plan", str(PAPER), "-o", str(out), "--scheme", "no-opt", "--no-figures", "--monte-carlo", "0"])
    assert good.exit_code == 0, good.output
    assert json.loads((out / "solution.json").read_text())["check"]["feasible"] is True
    assert not (out / "solution.infeasible.json").exists()


def test_mission_notes_of_an_earlier_run_do_not_outlive_a_run_without_notes(tmp_path, monkeypatch):
    import mavplan.mission.export as export

    out = tmp_path / "out"
    args = ["plan", str(PAPER), "-o", str(out), "--scheme", "no-opt", "--no-figures", "--monte-carlo", "0"]
    first = CliRunner().invoke(cli, args)
    assert first.exit_code == 0, first.output
    assert (out / "mission_notes.txt").read_text().strip()  # the paper's 60 m/s legs are clamped: there are notes

    real_export = export.export_solution

    def without_notes(*a, **kw):
        result = real_export(*a, **kw)
        result.notes = []
        return result

    monkeypatch.setattr(export, "export_solution", without_notes)
    second = CliRunner().invoke(cli, args)
    assert second.exit_code == 0, second.output
    assert not (out / "mission_notes.txt").exists()
    assert (out / "uav1.plan").exists()


def _must_not_solve(*args, **kwargs):
    raise AssertionError("the optimizer ran on a scenario that should have been rejected")


@pytest.mark.parametrize(
    "edit, args, expected",
    [
        (lambda d: d["uavs"][0].update(start=[50, 100, 250]), [], "uavs[0].start: got [50.0, 100.0, 250.0], expected altitude within"),
        (lambda d: d["uavs"][1].update(end=[2000, 100, 200]), [], "uavs[1].end: got [2000.0, 100.0, 200.0], expected reachable"),
        (lambda d: None, ["--radius-scale", "5"], "with --radius-scale 5: uavs[0].end: got [450.0, -100.0, 200.0], expected at least 300 m from jammer j2"),
    ],
    ids=["start-above-h_max", "end-out-of-reach", "radius-scale-swallows-the-ends"],
)
def test_data_that_break_a_constraint_exit_2_before_any_solve(tmp_path, monkeypatch, edit, args, expected):
    monkeypatch.setattr(mavplan.optimize, "optimize", _must_not_solve)
    doc = yaml.safe_load(PAPER.read_text())
    edit(doc)
    path = tmp_path / "scenario.yaml"
    path.write_text(yaml.safe_dump(doc))
    result = CliRunner().invoke(cli, ["plan", str(path), "-o", str(tmp_path / "out"), *args], terminal_width=200)
    assert result.exit_code == 2, result.output
    assert isinstance(result.exception, SystemExit) and "Traceback" not in result.output
    errors = [line for line in result.output.splitlines() if line.startswith("error:")]
    assert errors and any(expected in line for line in errors), errors
    assert not (tmp_path / "out").exists()



def test_an_output_directory_that_cannot_be_created_is_bad_input_before_any_solve(tmp_path, monkeypatch):
    def must_not_solve(*args, **kwargs):
        raise AssertionError("the optimizer ran although the output directory is unusable")

    monkeypatch.setattr(mavplan.optimize, "optimize", must_not_solve)
    blocker = tmp_path / "a_file"
    blocker.write_text("not a directory")
    result = CliRunner().invoke(cli, ["plan", str(PAPER), "-o", str(blocker / "out"), "--no-figures", "--monte-carlo", "0"],
                                terminal_width=200)
    assert result.exit_code == 2, result.output
    assert isinstance(result.exception, SystemExit) and "Traceback" not in result.output
    lines = [line for line in result.output.splitlines() if line.startswith("error:")]
    assert lines == [f"error: --out: got '{blocker / 'out'}', expected a directory that can be created and written (Not a directory)"]


def test_fixed_wings_crossing_at_the_same_time_with_little_altitude_room_get_a_feasible_plan(tmp_path):
    """missions/crossing.yaml: one UAV alone cannot leave 1.25 d_min of height (issue 11: it used to exit 1)."""
    out = tmp_path / "crossing"
    result = CliRunner().invoke(
        cli, ["plan", str(MISSIONS / "crossing.yaml"), "-o", str(out), "--no-missions", "--no-figures", "--monte-carlo", "20"],
        terminal_width=120,
    )
    assert result.exit_code == 0, result.output
    solution = json.loads((out / "solution.json").read_text())
    assert solution["check"]["feasible"] is True and solution["check"]["violations"] == []
