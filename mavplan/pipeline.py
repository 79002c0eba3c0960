"""The whole flow behind ``mavplan plan``: scenario -> optimize -> check -> files -> (upload).

Each stage is its own module; this one only strings them together in order and
decides what is written.  The rule that matters: a plan the independent
checker rejects is never written as ``solution.json`` (nor exported as
missions); it goes to ``solution.infeasible.json`` for diagnosis and the
command fails with exit status 1.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from rich.console import Console
from rich.table import Table

from mavplan.errors import JobError
from mavplan.fileio import ensure_writable_dir, write_text
from mavplan.scenario import Scenario, load_scenario
from mavplan.solution import Solution, write_solution

if TYPE_CHECKING:
    from mavplan.check import CheckReport

MISSION_NOTES_SHOWN = 6  # the rest go to mission_notes.txt


@dataclass
class PlanResult:
    """What ``run_plan`` produced: the solution, the checker's verdict and the files written."""

    scenario: Scenario
    solution: Solution
    check: CheckReport
    out_dir: Path
    files: list[Path] = field(default_factory=list)
    uploads: list = field(default_factory=list)


def prepare_scenario(path: Path, *, radius_scale: float = 1.0, no_angle: bool = False) -> Scenario:
    """Load a scenario and apply the benchmark switches (radius scale, no angle limits)."""
    scenario = load_scenario(path)
    if radius_scale != 1.0:
        scenario = scenario.with_radius_scale(radius_scale)
    if no_angle:
        scenario = scenario.without_angle_limits()
    return scenario


def run_plan(
    scenario_file: Path,
    *,
    out_dir: Path | None = None,
    scheme: str = "joint",
    radius_scale: float = 1.0,
    no_angle: bool = False,
    firmware: str | None = None,
    monte_carlo: int = 200,
    figures: bool = True,
    missions: bool = True,
    upload_mock: bool = False,
    console: Console | None = None,
    on_iteration: Callable | None = None,
    bound: str = "auto",
    effort: str = "quick",
    scheduler: str | None = None,
) -> PlanResult:
    """Plan ``scenario_file`` end to end; raises JobError when the plan is infeasible or a stage fails."""
    console = console or Console()
    started = time.perf_counter()
    scenario = prepare_scenario(scenario_file, radius_scale=radius_scale, no_angle=no_angle)

    from mavplan.check import check_solution, separation_note
    from mavplan.optimize import optimize

    out_dir = ensure_writable_dir(Path(out_dir) if out_dir is not None else Path("out") / scenario.name)
    console.print(
        f"[bold]{scenario.name}[/bold]: {scenario.n_uavs} UAVs, {scenario.n_gts} ground terminals, "
        f"{scenario.n_jammers} jammers, N = {scenario.n_slots} slots of {scenario.slot_s:g} s; scheme {scheme}"
    )
    # the bound does not depend on the plan: it runs beside the optimizer, on a core the optimizer leaves idle
    # most of the time (numpy releases the GIL), and is collected after the check
    from concurrent.futures import ThreadPoolExecutor

    from mavplan.bound import throughput_bound

    bound_pool = ThreadPoolExecutor(1, thread_name_prefix="bound")
    bound_future = bound_pool.submit(throughput_bound, scenario, bound)
    if effort == "thorough" and scheme == "joint":
        from mavplan.optimize.search import search

        solution = search(scenario, scheduler=scheduler, on_iteration=on_iteration, console=console)
    else:
        solution = optimize(scenario, scheme, on_iteration=on_iteration)
    solution.effort = effort if scheme == "joint" else None
    solution.notes[:0] = scenario.notes  # derived settings first (vehicle.wind_max's ground-speed band)
    for note in solution.notes:
        console.print(f"  note: {note}")

    report = check_solution(solution, scenario, monte_carlo=monte_carlo)
    close = separation_note(report.separation)
    if close is not None:
        solution.notes.append(close)
        console.print(f"  note: {close}")
    solution.check = report.to_json()
    _attach_bound(solution, scenario, bound, bound_future.result(), console)
    bound_pool.shutdown()
    result = PlanResult(scenario=scenario, solution=solution, check=report, out_dir=out_dir)
    if not report.feasible:
        bad = out_dir / "solution.infeasible.json"
        write_solution(solution, bad)
        console.print(report.render())
        stale = " (the solution.json already there is from an earlier run, left as it was)" if (
            out_dir / "solution.json").exists() else ""
        raise JobError(
            f"the plan breaks {len(report.violations)} constraint(s); nothing was exported "
            f"(diagnosis written to {bad}){stale}"
        )

    result.files.append(write_solution(solution, out_dir / "solution.json"))
    # an earlier run's diagnosis beside a good plan would say the directory holds a failure
    (out_dir / "solution.infeasible.json").unlink(missing_ok=True)
    built = None
    if missions:
        from mavplan.mission.export import export_solution

        exported = export_solution(solution, scenario, firmware=firmware, out_dir=out_dir, slot_rates=report.slot_rates)
        result.files.extend(exported.files)
        built = exported.missions
        if exported.notes:
            result.files.append(write_text(out_dir / "mission_notes.txt", "\n".join(exported.notes) + "\n"))
            for note in exported.notes[:MISSION_NOTES_SHOWN]:
                console.print(f"  mission note: {note}")
            if len(exported.notes) > MISSION_NOTES_SHOWN:
                console.print(f"  ... {len(exported.notes) - MISSION_NOTES_SHOWN} more mission notes in {out_dir / 'mission_notes.txt'}")
        else:
            (out_dir / "mission_notes.txt").unlink(missing_ok=True)  # an earlier run's notes are not this mission's
    else:
        from mavplan.mission.schedule_csv import write_schedule_csv

        result.files.append(write_schedule_csv(solution, scenario, out_dir / "schedule.csv", rates=report.slot_rates))
    if figures:
        from mavplan.report import write_figures

        result.files.extend(write_figures(solution, scenario, out_dir / "figures", missions=built))

    _print_summary(console, result, time.perf_counter() - started)

    if upload_mock:
        if built is None:
            raise JobError("--upload-mock needs the missions (drop --no-missions)")
        from mavplan.link.demo import upload_to_mock_fleet

        result.uploads = upload_to_mock_fleet([m.plan for m in built], console=console)
        failed = [f"{r.vehicle}: {r.error or 'not verified'}" for r in result.uploads if not r.verified]
        if failed:
            raise JobError("upload not verified for " + "; ".join(failed))
    return result


def _attach_bound(solution: Solution, scenario: Scenario, method: str, found, console: Console) -> None:
    """The upper bound beside the plan (mavplan.bound): into ``solution.bound``, or a note why it was skipped."""
    from mavplan.bound import skipped_note

    if found is not None:
        solution.bound = found.to_json(solution.throughput_bits_per_hz)
    else:
        note = skipped_note(scenario, method)
        if note:
            solution.notes.append(note)
            console.print(f"  note: {note}")


def _print_summary(console: Console, result: PlanResult, wall_s: float) -> None:
    sol, report = result.solution, result.check
    table = Table(title=f"{sol.scenario_name} ({sol.scheme})", show_header=False)
    table.add_column("what")
    table.add_column("value", justify="right")
    table.add_row("worst-case throughput", f"{sol.throughput_bits_per_hz:.4f} bit/Hz")
    if sol.bound is not None:
        table.add_row(f"upper bound ({sol.bound['method']}, {sol.bound['seconds']:.2f} s)",
                      f"{sol.bound['bits_per_hz']:.4f} bit/Hz")
        table.add_row("gap to the bound (1 - plan/bound)", f"{100 * sol.bound['gap']:.1f} %")
    if sol.effort is not None:
        table.add_row("effort", sol.effort)
    if report.throughput_recomputed is not None:
        table.add_row("recomputed by the checker", f"{report.throughput_recomputed:.4f} bit/Hz")
    mc = report.monte_carlo
    if mc is not None:
        table.add_row(
            "Monte Carlo realized min / mean",
            f"{mc.min:.4f} / {mc.mean:.4f} bit/Hz ({mc.draws} draws, {mc.below_worst_case} below worst case)",
        )
    table.add_row("BCD iterations", str(max((h.iteration for h in sol.history), default=0)))
    table.add_row("converged", str(sol.converged))
    table.add_row("SCA solves", str(sol.solver.get("solves", "-")))
    table.add_row("solver seconds (all starts) / wall", f"{sol.solver.get('seconds', 0.0):.2f} / {wall_s:.2f} s")
    table.add_row("feasible (independent check)", "yes" if report.feasible else "NO")
    table.add_row("output", str(result.out_dir))
    console.print(table)
