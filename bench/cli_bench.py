"""Wall time of the whole ``mavplan plan SCENARIO --no-figures`` command, and where it goes.

Run by hand; prints figures and asserts nothing (issue 11's target: at most 1 s
for ``missions/paper.yaml`` on the project's 2-core machine)::

    python bench/cli_bench.py                       # missions/paper.yaml, 5 runs
    python bench/cli_bench.py missions/crossing.yaml --runs 9
    git archive main mavplan | tar -x -C /tmp/base    # another tree's code, same session:
    python bench/cli_bench.py --tree /tmp/base          # (its mavplan/ on PYTHONPATH)

1. The whole command, each run a fresh process (``python -m mavplan plan ...``
   into a temporary directory): median, min and max wall seconds over
   ``--runs``, the median CPU seconds (user + system) of the child, and the
   median wall with the optimizer's own wall (``solver.wall_seconds`` of the
   solution.json written) subtracted: what the rest of the command costs.
2. A breakdown, in one more fresh process that runs the stages of
   :func:`mavplan.pipeline.run_plan` one by one (same calls, same order),
   timing each stage's first imports apart from its work: interpreter start,
   the command line (click, rich), scenario load, optimizer, checker, export
   (solution.json and the mission files), the summary table ("interpreter
   start" also holds this script's own few standard-library imports).  The stages' sum
   is close to, not exactly, the command's wall (click's parsing, the
   per-iteration lines and the process exit are outside every stage).
3. Imports by package: the command once more under ``python -X importtime``,
   each module's own import time summed by top-level package (numpy, scipy,
   cvxpy, pyproj, rich, mavplan...): what each dependency costs the command.

Bytecode: an installed mavplan (``pip install``) has its modules compiled;
an editable checkout under ``PYTHONDONTWRITEBYTECODE=1`` recompiles every
mavplan module on every run (~0.1 s of CPU).  The bench compiles mavplan's
bytecode first (``compileall``, into the gitignored ``__pycache__``), as an
install would; ``--no-compile`` measures the checkout as it is.

The machine may be shared: the load average is printed before and after;
compare CPU seconds across runs when it is loaded.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def _child_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _env(tree: Path) -> dict[str, str]:
    """The environment of a child: ``tree``'s mavplan first on the path."""
    return {**os.environ, "PYTHONPATH": os.pathsep.join([str(tree), *filter(None, [os.environ.get("PYTHONPATH")])])}


def whole_command(scenario: Path, runs: int, tree: Path) -> dict:
    """``runs`` fresh ``mavplan plan SCENARIO --no-figures`` processes: wall, CPU, optimizer wall."""
    walls, cpus, optimizer = [], [], []
    for _ in range(runs):
        with tempfile.TemporaryDirectory(prefix="cli-bench-") as out:
            cpu0 = _child_cpu()
            t0 = time.perf_counter()
            done = subprocess.run(
                [sys.executable, "-m", "mavplan", "plan", str(scenario), "--no-figures", "-o", out],
                cwd=ROOT, capture_output=True, text=True, env=_env(tree),
            )
            walls.append(time.perf_counter() - t0)
            cpus.append(_child_cpu() - cpu0)
            if done.returncode != 0:
                raise SystemExit(f"mavplan plan failed ({done.returncode}):\n{done.stderr}")
            solution = json.loads((Path(out) / "solution.json").read_text(encoding="utf-8"))
            optimizer.append(float(solution["solver"].get("wall_seconds", solution["solver"].get("seconds", 0.0))))
    rest = [w - o for w, o in zip(walls, optimizer)]
    return {"walls": walls, "cpus": cpus, "optimizer": optimizer, "rest": rest}


def _stages(scenario: str, out: str, spawned: float) -> None:
    """Child side of the breakdown: run_plan's stages one by one, imports timed apart from work."""
    entered = time.time()
    rows: list[tuple[str, float, float, float, float]] = [("interpreter start", 0.0, entered - spawned, 0.0, time.process_time())]

    def stage(name: str, do_import, work):
        t0, c0 = time.perf_counter(), time.process_time()
        mods = do_import()
        t1, c1 = time.perf_counter(), time.process_time()
        value = work(mods)
        rows.append((name, t1 - t0, time.perf_counter() - t1, c1 - c0, time.process_time() - c1))
        return value

    import io

    def cli_imports():
        import mavplan.cli  # click, rich, the command definitions
        return mavplan.cli

    stage("command line (click, rich)", cli_imports, lambda m: None)

    def scenario_imports():
        from mavplan import pipeline
        return pipeline

    scen = stage("scenario load", scenario_imports, lambda p: p.prepare_scenario(Path(scenario)))

    def optimizer_imports():
        from mavplan.optimize import (
            bcd,  # noqa: F401  (the solver stack: the first solve would import it)
            optimize,
        )
        return optimize

    sol = stage("optimizer", optimizer_imports, lambda optimize: optimize(scen, "joint"))

    def check_imports():
        from mavplan.check import check_solution
        return check_solution

    report = stage("checker (200 Monte Carlo draws)", check_imports, lambda check: check(sol, scen, monte_carlo=200))
    sol.check = report.to_json()

    def export_imports():
        from mavplan.fileio import ensure_writable_dir, write_text
        from mavplan.mission.export import export_solution
        from mavplan.solution import write_solution
        return ensure_writable_dir, write_text, export_solution, write_solution

    def export_work(mods):
        ensure_writable_dir, write_text, export_solution, write_solution = mods
        target = ensure_writable_dir(Path(out))
        write_solution(sol, target / "solution.json")
        exported = export_solution(sol, scen, out_dir=target)
        if exported.notes:
            write_text(target / "mission_notes.txt", "\n".join(exported.notes) + "\n")
        return exported

    stage("export (solution.json, missions)", export_imports, export_work)

    def report_imports():
        from rich.console import Console

        from mavplan.pipeline import PlanResult, _print_summary
        return Console, PlanResult, _print_summary

    def report_work(mods):
        console_cls, plan_result, print_summary = mods
        console = console_cls(file=io.StringIO(), width=80)
        print_summary(console, plan_result(scenario=scen, solution=sol, check=report, out_dir=Path(out)), 0.0)

    stage("summary table", report_imports, report_work)
    print(json.dumps({"rows": rows, "optimizer_wall": sol.solver.get("wall_seconds"), "modules": len(sys.modules)}))


def breakdown(scenario: Path, tree: Path) -> dict:
    with tempfile.TemporaryDirectory(prefix="cli-bench-") as out:
        t0 = time.perf_counter()
        done = subprocess.run(
            [sys.executable, str(Path(__file__).resolve()), "--child", str(scenario), out, repr(time.time())],
            cwd=ROOT, capture_output=True, text=True, env=_env(tree),
        )
        wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise SystemExit(f"breakdown child failed ({done.returncode}):\n{done.stderr}")
    data = json.loads(done.stdout.strip().splitlines()[-1])
    data["wall"] = wall
    return data


def imports_by_package(scenario: Path, tree: Path) -> tuple[dict[str, float], int]:
    """Own import seconds per top-level package of one ``mavplan plan`` run (``-X importtime``)."""
    with tempfile.TemporaryDirectory(prefix="cli-bench-") as out:
        done = subprocess.run(
            [sys.executable, "-X", "importtime", "-m", "mavplan", "plan", str(scenario), "--no-figures", "-o", out],
            cwd=ROOT, capture_output=True, text=True, env=_env(tree),
        )
    if done.returncode != 0:
        raise SystemExit(f"importtime run failed ({done.returncode}):\n{done.stderr[-2000:]}")
    totals: dict[str, float] = {}
    count = 0
    for line in done.stderr.splitlines():
        if not line.startswith("import time:") or "self [us]" in line:
            continue
        own, _cumulative, name = line[len("import time:"):].split("|", 2)
        package = name.strip().split(".")[0]
        totals[package] = totals.get(package, 0.0) + int(own) / 1e6
        count += 1
    return totals, count


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario", nargs="?", default="missions/paper.yaml")
    parser.add_argument("--runs", type=int, default=5)
    parser.add_argument("--tree", type=Path, default=ROOT, help="the directory holding the mavplan/ package to run")
    parser.add_argument("--no-compile", action="store_true", help="do not compile mavplan's bytecode first")
    parser.add_argument("--child", nargs=3, metavar=("SCENARIO", "OUT", "SPAWNED"), help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        _stages(args.child[0], args.child[1], float(args.child[2]))
        return

    scenario = (ROOT / args.scenario) if not Path(args.scenario).is_absolute() else Path(args.scenario)
    if not args.no_compile:
        import compileall

        compileall.compile_dir(args.tree.resolve() / "mavplan", quiet=1)
    print(f"mavplan plan {args.scenario} --no-figures ({args.tree.resolve()}/mavplan); {os.cpu_count()} cores; "
          f"load average before: {_load()}")
    print(f"bytecode: {'as the checkout has it' if args.no_compile else 'mavplan compiled first'}; "
          f"PYTHONDONTWRITEBYTECODE={os.environ.get('PYTHONDONTWRITEBYTECODE', '')!r}")
    whole = whole_command(scenario, args.runs, args.tree.resolve())
    med = statistics.median
    print(f"\nwhole command, {args.runs} fresh processes:")
    print(f"  wall s      median {med(whole['walls']):.3f}  min {min(whole['walls']):.3f}  max {max(whole['walls']):.3f}")
    print(f"  CPU s       median {med(whole['cpus']):.3f}  (user + system of the child)")
    print(f"  optimizer   median {med(whole['optimizer']):.3f} s wall (solution.json solver.wall_seconds)")
    print(f"  wall - optimizer   median {med(whole['rest']):.3f} s")

    data = breakdown(scenario, args.tree.resolve())
    print(f"\nbreakdown, one fresh process ({data['wall']:.3f} s wall, {data['modules']} modules loaded):")
    print(f"  {'':38s} {'--------- wall s ---------':>28s}   {'--------- CPU s ----------':>28s}")
    print(f"  {'stage':38s} {'imports':>8s} {'work':>8s} {'sum':>8s}   {'imports':>8s} {'work':>8s} {'sum':>8s}")
    totals = [0.0, 0.0, 0.0, 0.0]
    for name, *figures in data["rows"]:
        totals = [t + x for t, x in zip(totals, figures)]
        wi, ww, ci, cw = figures
        print(f"  {name:38s} {wi:8.3f} {ww:8.3f} {wi + ww:8.3f}   {ci:8.3f} {cw:8.3f} {ci + cw:8.3f}")
    wi, ww, ci, cw = totals
    print(f"  {'total':38s} {wi:8.3f} {ww:8.3f} {wi + ww:8.3f}   {ci:8.3f} {cw:8.3f} {ci + cw:8.3f}")
    totals, count = imports_by_package(scenario, args.tree.resolve())
    stdlib = sum(v for k, v in totals.items() if k in sys.stdlib_module_names or k.startswith("_"))
    rows = sorted(((k, v) for k, v in totals.items() if not (k in sys.stdlib_module_names or k.startswith("_"))),
                  key=lambda kv: -kv[1])
    print(f"\nimports by package, one more run under -X importtime ({count} modules; own time, s):")
    for name, seconds in rows[:14]:
        print(f"  {name:24s} {seconds:7.3f}")
    print(f"  {'(standard library)':24s} {stdlib:7.3f}")
    print(f"  {'total':24s} {sum(totals.values()):7.3f}")
    print(f"\nload average after: {_load()}")


if __name__ == "__main__":
    main()
