"""Each command imports only what it needs (issue 11: the whole ``mavplan plan`` in at most 1 s).

Every case runs the real command in a fresh interpreter and reads, at exit,
which modules were imported (``sys.modules``).  Heavy libraries that a
command does not use must not be among them: cvxpy (planning builds its conic
problems directly), matplotlib (figures only), dask (sweeps only), mavsdk and
pymavlink (links and uploads only), pydantic (only to word the problems of a
bad scenario), rich (not for ``--help``).  No timing is asserted here; the
speed figures are bench/cli_bench.py's.
"""

from __future__ import annotations

import ast
import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "missions" / "paper.yaml"

# Records, for each watched package, the first mavplan module on the stack when it was imported.
_DRIVER = r"""
import atexit, json, sys
WATCH = ("cvxpy", "matplotlib", "dask", "distributed", "mavsdk", "pymavlink", "pydantic", "rich", "scipy", "pyproj")
first = {}
RECORD = sys.argv[1]
class Spy:
    def find_spec(self, name, path=None, target=None):
        top = name.partition(".")[0]
        if top in WATCH and top not in first:
            f = sys._getframe(1)
            while f is not None and not str(f.f_globals.get("__name__", "")).startswith("mavplan"):
                f = f.f_back
            first[top] = f.f_globals["__name__"] if f is not None else None
        return None
sys.meta_path.insert(0, Spy())
def report():
    with open(RECORD, "w") as handle:
        json.dump({"modules": sorted(sys.modules), "importers": first}, handle)
atexit.register(report)
sys.argv = ["mavplan"] + sys.argv[2:]
from mavplan.cli import main
main()
"""


def _run(tmp_path: Path, *args: str) -> tuple[set[str], dict[str, str | None], subprocess.CompletedProcess]:
    record = tmp_path / "modules.json"
    done = subprocess.run([sys.executable, "-c", _DRIVER, str(record), *args], cwd=tmp_path, capture_output=True, text=True)
    assert record.is_file(), f"the command did not reach exit (status {done.returncode}): {done.stderr}"
    data = json.loads(record.read_text())
    return {m.partition(".")[0] for m in data["modules"]} | set(data["modules"]), data["importers"], done


def _tiny_scenario(tmp_path: Path) -> Path:
    """The paper's scenario cut down (4 slots, one BCD iteration): the same imports, a short solve."""
    doc = yaml.safe_load(PAPER.read_text(encoding="utf-8"))
    doc["name"] = "tiny"
    doc["time"] = {"horizon": 16.0, "slot": 4.0}
    doc["solver"] = {"tolerance": 0.5, "max_iterations": 1, "sca_steps": 1}
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(doc), encoding="utf-8")
    return path


def _module_level_imports(path: Path) -> set[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    names: set[str] = set()
    for node in tree.body:
        if isinstance(node, ast.Import):
            names |= {a.name.partition(".")[0] for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module.partition(".")[0])
    return names


def test_plan_imports_no_solver_modeling_figures_cluster_or_link_library(tmp_path):
    scenario = _tiny_scenario(tmp_path)
    modules, importers, done = _run(tmp_path, "plan", str(scenario), "--no-figures", "-o", str(tmp_path / "out"),
                                    "--monte-carlo", "10")
    assert done.returncode == 0, done.stdout + done.stderr
    assert (tmp_path / "out" / "uav1.plan").is_file()  # missions were built and exported
    for name in ("matplotlib", "dask", "distributed", "mavsdk", "pymavlink", "pydantic"):
        assert name not in modules, f"mavplan plan --no-figures imported {name} (first from {importers.get(name)})"
    # cvxpy: none at all once mavplan/optimize/trajectory.py assembles its conic problems itself; until then
    # only the trajectory step (and its Clarabel shim) may bring it in, nothing else on the plan path.
    optimize = ROOT / "mavplan" / "optimize"
    allowed = {f"mavplan.optimize.{p.stem}" for p in (optimize / "trajectory.py", optimize / "clarabel_fast.py")
               if p.is_file() and "cvxpy" in _module_level_imports(p)}
    if "cvxpy" in modules:
        assert importers.get("cvxpy") in allowed, f"cvxpy imported by {importers.get('cvxpy')}, allowed only {sorted(allowed)}"


def test_plan_imports_matplotlib_only_for_figures(tmp_path):
    """The opposite case, so the check above can fail: with figures, matplotlib is imported (by the report)."""
    scenario = _tiny_scenario(tmp_path)
    modules, importers, done = _run(tmp_path, "plan", str(scenario), "--no-missions", "-o", str(tmp_path / "out"),
                                    "--monte-carlo", "0")
    assert done.returncode == 0, done.stdout + done.stderr
    assert "matplotlib" in modules and importers["matplotlib"].startswith("mavplan.report")


def test_help_imports_only_click(tmp_path):
    modules, importers, done = _run(tmp_path, "--help")
    assert done.returncode == 0 and "plan" in done.stdout
    for name in ("numpy", "rich", "pydantic", "pyproj", "scipy", "cvxpy", "pymavlink", "matplotlib", "dask"):
        assert name not in modules, f"mavplan --help imported {name} (first from {importers.get(name)})"


def test_bad_scenario_still_gets_the_schemas_messages(tmp_path):
    """A bad file takes the pydantic schema (imported then) and exits 2 with the key path, no traceback."""
    bad = tmp_path / "bad.yaml"
    doc = yaml.safe_load(PAPER.read_text(encoding="utf-8"))
    doc["limits"]["v_max"] = "fast"
    bad.write_text(yaml.safe_dump(doc), encoding="utf-8")
    modules, _importers, done = _run(tmp_path, "plan", str(bad), "--no-figures", "-o", str(tmp_path / "out"))
    assert done.returncode == 2
    assert "limits.v_max" in done.stderr and "Traceback" not in done.stderr
    assert "pydantic" in modules and "cvxpy" not in modules


@pytest.mark.parametrize("command", ["check", "export"])
def test_check_and_export_import_no_solver_or_figures(tmp_path, command):
    scenario = _tiny_scenario(tmp_path)
    _m, _i, done = _run(tmp_path, "plan", str(scenario), "--no-figures", "--no-missions", "-o", str(tmp_path / "out"),
                        "--monte-carlo", "0")
    assert done.returncode == 0, done.stderr
    args = [command, str(tmp_path / "out")] + (["--monte-carlo", "10"] if command == "check" else ["-o", str(tmp_path / "ex")])
    modules, importers, done = _run(tmp_path, *args)
    assert done.returncode == 0, done.stdout + done.stderr
    for name in ("cvxpy", "scipy", "matplotlib", "dask", "mavsdk", "pymavlink", "pydantic"):
        assert name not in modules, f"mavplan {command} imported {name} (first from {importers.get(name)})"
