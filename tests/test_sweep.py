"""Sweeps: the sweep file's key paths and validation, parallel runs on Dask, resuming, failures."""

from __future__ import annotations

import copy
import csv
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from click.testing import CliRunner

from mavplan.cli import cli
from mavplan.errors import InputError
from mavplan.scenario import load_scenario
from mavplan.sweep import KeyPath, load_sweep, parse_sweep, point_scenario, run_point, run_sweep

MISSIONS = Path(__file__).resolve().parents[1] / "missions"
PAPER = MISSIONS / "paper.yaml"


# --------------------------------------------------------------------------- key paths


@pytest.fixture
def paper_document() -> dict:
    return copy.deepcopy(load_scenario(PAPER).document)


def test_key_path_sets_a_nested_mapping_key(paper_document):
    assert KeyPath.parse("time.horizon").assign(paper_document, 25.0) == 1
    assert paper_document["time"]["horizon"] == 25.0


def test_key_path_wildcard_sets_every_list_element(paper_document):
    assert KeyPath.parse("jammers[*].power").assign(paper_document, 0.9) == 2
    assert [j["power"] for j in paper_document["jammers"]] == [0.9, 0.9]


def test_key_path_selects_list_elements_by_index_or_name(paper_document):
    KeyPath.parse("jammers[j2].radius").assign(paper_document, 90)
    KeyPath.parse("uavs[0].end[2]").assign(paper_document, 150)
    assert [j["radius"] for j in paper_document["jammers"]] == [30.0, 90]
    assert paper_document["uavs"][0]["end"] == [450.0, -100.0, 150]


def test_key_path_reaches_keys_the_base_file_leaves_to_defaults(paper_document):
    KeyPath.parse("vehicle.max_climb_rate").assign(paper_document, 3.0)
    assert paper_document["vehicle"]["max_climb_rate"] == 3.0


@pytest.mark.parametrize(
    "path, message",
    [
        ("time.horizn", "no key 'horizn'"),
        ("jammers[5].radius", "index 5 out of range"),
        ("jammers[j9].radius", "no element named 'j9'"),
        ("time[0]", "not a list"),
    ],
)
def test_key_path_that_does_not_exist_says_where(paper_document, path, message):
    with pytest.raises(LookupError, match=message.replace("[", r"\[")):
        KeyPath.parse(path).assign(paper_document, 1)


@pytest.mark.parametrize("text", ["", "time..horizon", "jammers[-1].radius", "1st.key", "a b"])
def test_key_path_syntax_errors_are_refused(text):
    with pytest.raises(ValueError):
        KeyPath.parse(text)


# --------------------------------------------------------------------------- the sweep file


def _sweep(**keys) -> dict:
    doc = {"base": "paper.yaml", "grid": {"time.horizon": [10, 20]}}
    doc.update(keys)
    return doc


def _problems(document: dict) -> list[str]:
    with pytest.raises(InputError) as info:
        parse_sweep(document, source="s.yaml", base_dir=MISSIONS)
    return [str(p) for p in info.value.problems]


@pytest.mark.parametrize(
    "document, where",
    [
        (_sweep(gird={"time.horizon": [1]}), "gird"),
        ({"grid": {"time.horizon": [10]}}, "base"),
        (_sweep(base="nowhere.yaml"), "base"),
        (_sweep(grid={}), "grid"),
        (_sweep(grid={"time.horizon": []}), "grid.time.horizon"),
        (_sweep(grid={"time.horizn": [10]}), "grid.time.horizn"),
        (_sweep(grid={"scheme": ["joint", "best"]}), "grid.scheme[1]"),
        (_sweep(overrides={"radius_scale": -1}), "overrides.radius_scale"),
        (_sweep(overrides={"no_angle": "yes"}), "overrides.no_angle"),
        (_sweep(overrides={"uavs_count": 3}), "overrides.uavs_count"),
        (_sweep(variants={"A": {"scheme": "fast"}}), "variants.A.scheme"),
        (_sweep(schemes=["joint", "greedy"]), "schemes"),
        (_sweep(x="limits.v_max"), "x"),
        (_sweep(overrides={"time.horizon": 15}), "grid.time.horizon"),
        (_sweep(schemes=["joint"], variants={"A": {"scheme": "joint"}}), "variants.A.scheme"),
        (_sweep(plot={"colour": "red"}), "plot.colour"),
    ],
)
def test_bad_sweep_file_names_the_key_and_what_was_expected(document, where):
    problems = _problems(document)
    assert any(p.startswith(where) for p in problems), problems
    assert all("expected" in p for p in problems)


def test_bad_sweep_file_exits_2_without_traceback(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text(yaml.safe_dump({"base": str(PAPER), "grid": {"time.horizn": [10]}}))
    result = CliRunner().invoke(cli, ["sweep", str(path), "-o", str(tmp_path / "out")])
    assert result.exit_code == 2
    assert "grid.time.horizn" in result.output and "no key 'horizn'" in result.output
    assert "Traceback" not in result.output


def test_fig9_sweep_crosses_five_curves_with_five_horizons_without_angle_limits():
    spec = load_sweep(MISSIONS / "fig9.yaml")
    points = spec.points()
    assert [v.label for v in spec.variants] == ["No error exists", "Joint Q=(30,60)", "Joint Q=(30,90)", "No opt.", "Only Tra."]
    assert len(points) == 25 and len({p.point_id for p in points}) == 25
    by_curve = {(p.variant, p.grid_values["time.horizon"]): p for p in points}
    no_error = point_scenario(spec.base_document, by_curve["No error exists", 10].settings)
    assert no_error.horizon_s == 10 and no_error.n_slots == 20
    assert no_error.jammer_radii.tolist() == [0.0, 0.0]
    q90 = point_scenario(spec.base_document, by_curve["Joint Q=(30,90)", 30].settings)
    assert q90.jammer_radii.tolist() == [30.0, 90.0] and q90.n_slots == 60
    for variant, scheme in [("No opt.", "no-opt"), ("Only Tra.", "only-traj"), ("Joint Q=(30,60)", "joint")]:
        point = by_curve[variant, 20]
        assert point.scheme == scheme
        scenario = point_scenario(spec.base_document, point.settings)
        assert scenario.jammer_radii.tolist() == [30.0, 60.0]
        assert not scenario.limits.has_turn_limit and not scenario.limits.has_climb_limit


def test_fig10_sweep_sets_both_jammers_power():
    spec = load_sweep(MISSIONS / "fig10.yaml")
    assert spec.x == "jammers[*].power" and len(spec.points()) == 30
    point = next(p for p in spec.points() if p.variant == "Only Tra." and p.grid_values["jammers[*].power"] == 1.0)
    scenario = point_scenario(spec.base_document, point.settings)
    assert scenario.jammer_powers.tolist() == [1.0, 1.0] and point.scheme == "only-traj"


def test_schemes_alone_make_one_curve_per_scheme():
    spec = parse_sweep(_sweep(schemes=["joint", "no-opt"]), source="s.yaml", base_dir=MISSIONS)
    assert [(v.label, v.settings) for v in spec.variants] == [("joint", {"scheme": "joint"}), ("no-opt", {"scheme": "no-opt"})]


def test_point_ids_are_stable_and_change_with_any_parameter():
    spec = parse_sweep(_sweep(), source="s.yaml", base_dir=MISSIONS)
    again = parse_sweep(_sweep(), source="other.yaml", base_dir=MISSIONS)
    assert [p.point_id for p in spec.points()] == [p.point_id for p in again.points()]
    changed = parse_sweep(_sweep(grid={"time.horizon": [10, 25]}), source="s.yaml", base_dir=MISSIONS)
    assert spec.points()[0].point_id == changed.points()[0].point_id
    assert spec.points()[1].point_id != changed.points()[1].point_id
    other_base = parse_sweep(_sweep(overrides={"limits.d_min": 12.0}), source="s.yaml", base_dir=MISSIONS)
    assert not {p.point_id for p in spec.points()} & {p.point_id for p in other_base.points()}


def test_uavs_count_keeps_the_first_uavs_and_their_association():
    spec = parse_sweep(_sweep(overrides={"uavs_count": 1}), source="s.yaml", base_dir=MISSIONS)
    scenario = point_scenario(spec.base_document, spec.points()[0].settings)
    assert scenario.uav_names == ("uav1",)
    assert scenario.initial_association == {"uav1": ("gt3", "gt4")}


# --------------------------------------------------------------------------- running points


TINY = {"time.slot": 2.0, "solver.max_iterations": 2, "solver.sca_steps": 1}


def _tiny_sweep(tmp_path: Path, horizons=(10, 12), schemes=("joint", "no-opt"), extra=None) -> Path:
    path = tmp_path / "tiny.yaml"
    doc = {
        "name": "tiny",
        "base": str(PAPER),
        "overrides": dict(TINY),
        "grid": {"time.horizon": list(horizons)},
        "schemes": list(schemes),
    }
    doc.update(extra or {})
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def _results(csv_path: Path) -> list[dict]:
    with csv_path.open(newline="") as handle:
        return list(csv.DictReader(handle))


def _comparable(rows: list[dict]) -> list[tuple]:
    """What must not depend on where a point ran (everything but the wall time)."""
    return sorted((r["point_id"], r["variant"], r["time.horizon"], r["throughput_bits_per_hz"], r["iterations"], r["feasible"], r["error"]) for r in rows)


def test_point_with_a_bad_value_returns_its_error_instead_of_raising():
    base = load_scenario(PAPER).document
    result = run_point("p", base, [("time.horizon", -5.0)])
    assert result.throughput_bits_per_hz is None
    assert "time.horizon" in result.error and "greater than 0" in result.error


@pytest.fixture(scope="module")
def dask_cluster():
    """A real Dask cluster on loopback: scheduler and two worker processes."""
    from dask.distributed import LocalCluster

    cluster = LocalCluster(n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address="127.0.0.1:0")
    yield cluster
    cluster.close()


def test_sweep_gives_the_same_results_on_local_processes_and_on_a_dask_cluster(tmp_path, dask_cluster):
    spec = load_sweep(_tiny_sweep(tmp_path))
    local = run_sweep(spec, tmp_path / "local", workers=2, progress=False)
    remote = run_sweep(spec, tmp_path / "remote", scheduler=dask_cluster.scheduler_address, progress=False)
    assert len(local.executed) == len(remote.executed) == 4
    local_rows, remote_rows = _results(local.csv_path), _results(remote.csv_path)
    assert _comparable(local_rows) == _comparable(remote_rows)
    assert all(r["error"] == "" and float(r["throughput_bits_per_hz"]) > 0 and r["feasible"] == "true" for r in local_rows)
    # the joint scheme beats the initial point it starts from
    thr = {(r["variant"], r["time.horizon"]): float(r["throughput_bits_per_hz"]) for r in local_rows}
    assert thr["joint", "10"] > thr["no-opt", "10"]


def test_interrupted_sweep_runs_only_the_missing_points_on_restart(tmp_path, dask_cluster):
    spec = load_sweep(_tiny_sweep(tmp_path, horizons=(10, 12, 14)))
    first = run_sweep(spec, tmp_path, scheduler=dask_cluster.scheduler_address, limit=2, progress=False)
    assert len(first.executed) == 2 and first.already_done == 0
    before = {r["point_id"]: r for r in _results(first.csv_path)}
    assert set(before) == set(first.executed)

    second = run_sweep(spec, tmp_path, scheduler=dask_cluster.scheduler_address, progress=False)
    assert second.already_done == 2 and len(second.executed) == 4
    assert not set(second.executed) & set(first.executed)
    after = {r["point_id"]: r for r in _results(second.csv_path)}
    assert len(after) == 6
    for point_id, row in before.items():  # finished rows are kept as they were, wall time included
        assert after[point_id] == row

    third = run_sweep(spec, tmp_path, scheduler=dask_cluster.scheduler_address, progress=False)
    assert third.executed == [] and third.already_done == 6


def test_failed_point_is_recorded_with_its_error_and_the_rest_complete(tmp_path, dask_cluster):
    path = _tiny_sweep(tmp_path, horizons=(-10, 10), schemes=("no-opt",))
    result = CliRunner().invoke(cli, ["sweep", str(path), "-o", str(tmp_path), "--scheduler", dask_cluster.scheduler_address])
    assert result.exit_code == 1, result.output
    assert "1 of 2 points failed" in result.output
    rows = {r["time.horizon"]: r for r in _results(tmp_path / "tiny.csv")}
    assert "time.horizon" in rows["-10"]["error"] and rows["-10"]["throughput_bits_per_hz"] == ""
    assert rows["10"]["error"] == "" and float(rows["10"]["throughput_bits_per_hz"]) > 0
    assert (tmp_path / "tiny.png").stat().st_size > 10_000

    spec = load_sweep(path)
    failed_id = rows["-10"]["point_id"]
    again = run_sweep(spec, tmp_path, scheduler=dask_cluster.scheduler_address, progress=False)
    assert again.executed == [] and again.failed == [failed_id]  # a failure counts as finished
    retried = run_sweep(spec, tmp_path, scheduler=dask_cluster.scheduler_address, retry_failed=True, progress=False)
    assert retried.executed == [failed_id]
    fresh = run_sweep(spec, tmp_path, scheduler=dask_cluster.scheduler_address, fresh=True, progress=False)
    assert sorted(fresh.executed) == sorted(r["point_id"] for r in rows.values())


def test_sweep_figure_draws_one_curve_per_variant_over_the_swept_parameter(tmp_path):
    from mavplan.sweep import PointResult, result_row, sweep_figure

    spec = load_sweep(_tiny_sweep(tmp_path, horizons=(10, 12, 14)))
    rows = {}
    for i, point in enumerate(spec.points()):
        failed = point.variant == "no-opt" and point.grid_values["time.horizon"] == 12
        result = PointResult(point.point_id, error="boom") if failed else PointResult(point.point_id, 1.0 + i, 2, 0.1, True)
        rows[point.point_id] = result_row(spec, point, result)
    fig = sweep_figure(spec, rows)
    ax = fig.axes[0]
    curves = {line.get_label(): line for line in ax.get_lines() if not line.get_label().startswith("_")}
    assert set(curves) == {"joint", "no-opt"}
    assert curves["joint"].get_xdata().tolist() == [10, 12, 14]
    assert curves["joint"].get_ydata().tolist() == [1.0, 2.0, 3.0]
    assert curves["no-opt"].get_xdata().tolist() == [10, 14]  # the failed point is left out
    assert ax.get_xlabel() == "time.horizon" and "throughput" in ax.get_ylabel()
    assert "1 failed" in ax.get_title()


def _ctrl_c_then_restart(tmp_path: Path, scheduler: str, monkeypatch) -> None:
    """Stop a 6-point sweep by Ctrl-C as its third point comes in, restart it, check the restart ran the rest."""
    from mavplan import sweep

    tmp_path.mkdir(parents=True, exist_ok=True)
    spec = load_sweep(_tiny_sweep(tmp_path, horizons=(10, 12, 14)))
    real_write = sweep.write_results
    writes = {"n": 0}

    def interrupted_after_two(path, spec, rows):
        writes["n"] += 1
        if writes["n"] == 3:
            raise KeyboardInterrupt  # the user presses Ctrl-C while the third point comes in
        real_write(path, spec, rows)

    monkeypatch.setattr(sweep, "write_results", interrupted_after_two)
    with pytest.raises(KeyboardInterrupt):
        run_sweep(spec, tmp_path, scheduler=scheduler, progress=False)
    monkeypatch.setattr(sweep, "write_results", real_write)
    finished = {r["point_id"] for r in _results(tmp_path / "tiny.csv")}
    assert len(finished) == 2

    restart = run_sweep(spec, tmp_path, scheduler=scheduler, progress=False)
    errors = {pid: row["error"] for pid, row in restart.rows.items() if row["error"]}
    assert errors == {}  # a lost point shows here as "CancelledError ... lost dependencies"
    assert restart.already_done == 2 and len(restart.executed) == 4
    assert not finished & set(restart.executed)
    assert len(_results(restart.csv_path)) == 6 and restart.failed == []


def test_a_sweep_stopped_by_ctrl_c_keeps_its_finished_points_and_a_restart_runs_only_the_rest(tmp_path, dask_cluster, monkeypatch):
    _ctrl_c_then_restart(tmp_path, dask_cluster.scheduler_address, monkeypatch)


def test_a_restart_on_a_busy_machine_loses_no_point(tmp_path, dask_cluster, monkeypatch):
    """The same Ctrl-C and restart, twice, with a CPU hog beside the two workers (a 2-core machine is then
    oversubscribed, which is when the first run's clean-up reaches the workers late)."""
    hog = subprocess.Popen([sys.executable, "-c", "while True: pass"])
    try:
        for attempt in range(2):
            _ctrl_c_then_restart(tmp_path / f"attempt{attempt}", dask_cluster.scheduler_address, monkeypatch)
    finally:
        os.kill(hog.pid, signal.SIGKILL)
        hog.wait()


def test_the_base_scenario_goes_to_the_workers_as_one_value_under_a_key_of_its_own(dask_cluster):
    """Not one future per top-level section (``scatter`` of a dict): those keys ("uavs", "time"...) are
    shared by every sweep on the cluster, so an earlier sweep's clean-up frees them under a restart."""
    from dask.distributed import Client, Future

    from mavplan.sweep import scatter_base

    document = load_scenario(PAPER).document
    with Client(dask_cluster.scheduler_address) as client:
        first, second = scatter_base(client, document), scatter_base(client, document)
        assert isinstance(first, Future) and isinstance(second, Future)
        assert first.key != second.key
        assert not {first.key, second.key} & set(document)
        assert client.gather(first) == document


@pytest.mark.parametrize("address", ["garbage", "tcp://127.0.0.1", "tcp://127.0.0.1:port", "udp://127.0.0.1:8786"])
def test_a_malformed_scheduler_address_exits_2_with_one_line(tmp_path, address):
    path = _tiny_sweep(tmp_path)
    result = CliRunner().invoke(cli, ["sweep", str(path), "-o", str(tmp_path / "out"), "--scheduler", address], terminal_width=200)
    assert result.exit_code == 2, result.output
    assert isinstance(result.exception, SystemExit) and "Traceback" not in result.output
    errors = [line for line in result.output.splitlines() if line.startswith("error:")]
    assert errors == [f"error: --scheduler: got {address!r}, expected a Dask scheduler address such as "
                      "tcp://127.0.0.1:8786 (scheme tcp, tls, ws, wss or inproc, and a port)"]
    assert not (tmp_path / "out" / "tiny.csv").exists()
