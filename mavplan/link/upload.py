"""Uploading the plans of a whole team: one thread per UAV, a progress bar each, a table at the end.

Each UAV's :class:`~mavplan.mission.items.VehiclePlan` goes to a
:class:`Target`: a link URL and a MAVLink system id.  Targets that share a URL
share one :class:`~mavplan.link.client.Link` (several SITL instances sending
to one ground-station port), and must then have distinct system ids; the link
routes each vehicle's messages to its own client, so they upload concurrently
without seeing each other's traffic.

An upload counts only when it was read back and compared item by item
(:meth:`MissionClient.upload_plan`); :func:`require_verified` turns anything
less into a :class:`~mavplan.errors.JobError` (exit status 1).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from rich.console import Console, Group
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn
from rich.table import Table
from rich.text import Text

from mavplan.errors import InputError, JobError, Problem
from mavplan.link.client import Link, MissionClient, Timing, UploadResult
from mavplan.link.connection import normalize_url
from mavplan.mission.items import Firmware, MissionType, VehiclePlan


@dataclass(frozen=True)
class Target:
    """Where one UAV's autopilot is reached: a pymavlink URL and its MAVLink ids.

    ``system_id`` None means "the only autopilot on this link".
    """

    url: str
    system_id: int | None = None
    component_id: int | None = None
    baud: int = 57600

    def describe(self) -> str:
        sysid = self.system_id if self.system_id is not None else "any"
        return f"{self.url} sysid {sysid}"


def check_targets(plans: Sequence[VehiclePlan], targets: Sequence[Target]) -> None:
    """One target per plan; on a shared link every target has its own system id."""
    problems: list[Problem] = []
    if len(plans) != len(targets):
        problems.append(Problem("targets", len(targets), f"one target per plan ({len(plans)})"))
    by_url: dict[str, list[tuple[VehiclePlan, Target]]] = {}
    for plan, target in zip(plans, targets):
        by_url.setdefault(normalize_url(target.url), []).append((plan, target))
    for url, members in by_url.items():
        if len(members) < 2:
            continue
        seen: dict[int | None, str] = {}
        for plan, target in members:
            if target.system_id is None:
                problems.append(
                    Problem(f"{plan.name}.sysid", None, f"a system id: {len(members)} UAVs share {url}")
                )
            elif target.system_id in seen:
                problems.append(
                    Problem(
                        f"{plan.name}.sysid",
                        target.system_id,
                        f"a system id not used by {seen[target.system_id]} on {url}",
                    )
                )
            else:
                seen[target.system_id] = plan.name
    if problems:
        raise InputError(problems)


def upload_plans(
    plans: Sequence[VehiclePlan],
    targets: Sequence[Target],
    *,
    signing_key: bytes | None = None,
    timeout: float = 5.0,
    retries: int = 5,
    progress: bool = True,
    dry_run: bool = False,
    timing: Timing | None = None,
    console: Console | None = None,
    after_verified: Callable[[str, Link, int, int], str] | None = None,
) -> list[UploadResult]:
    """Upload every plan to its target concurrently; return one result per plan, in order.

    ``timeout`` (s) is how long to wait for each vehicle's heartbeat;
    ``retries`` how often a lost MISSION_COUNT / request is re-sent (QGC: 5).
    ``timing`` overrides all protocol timeouts (tests use short ones).
    With ``progress`` a bar per vehicle and the final table are printed on
    ``console``.  Ctrl-C cancels every running transfer (the vehicles are
    told OPERATION_CANCELLED) and returns what was reached.
    ``after_verified(name, link, sysid, compid)`` runs for each plan the vehicle has verified, on its link
    (``upload --onboard-clock``: the applet by MAVFTP); its text is a note, an exception the plan's error.
    """
    check_targets(plans, targets)
    console = console or Console(stderr=True, highlight=False)
    if dry_run:
        planned = [
            UploadResult(
                vehicle=plan.name,
                target=target.describe(),
                items={t: len(plan.items_of(t)) for t in MissionType},
                system_id=target.system_id,
                dry_run=True,
                notes=[f"dry run: nothing sent; would go to {target.describe()}"],
            )
            for plan, target in zip(plans, targets)
        ]
        if progress:
            console.print(results_table(planned))
        return planned

    timing = timing or Timing(heartbeat_timeout=timeout, retries=retries)
    results: list[UploadResult | None] = [None] * len(plans)
    links: dict[tuple[str, int], Link] = {}
    clients: list[MissionClient] = []
    try:
        for target in targets:
            key = (normalize_url(target.url), target.baud)
            if key not in links:
                try:
                    links[key] = Link(key[0], baud=target.baud, signing_key=signing_key)
                except OSError as exc:
                    raise JobError(f"cannot open {target.url}: {exc}") from exc
        for target in targets:
            link = links[(normalize_url(target.url), target.baud)]
            clients.append(
                MissionClient(
                    link,
                    target_system=target.system_id,
                    target_component=target.component_id,
                    timing=timing,
                )
            )
        bars = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            console=console,
            disable=not progress,
            transient=False,
        )
        with bars:
            for plan, client in zip(plans, clients):
                total = 2 * sum(len(plan.items_of(t)) for t in MissionType)
                task = bars.add_task(f"{plan.name} -> {client.describe_target()}", total=max(total, 1))
                client.on_item = lambda task=task: bars.advance(task)
                if progress:
                    client.on_note = lambda text, name=plan.name: bars.console.print(f"{name}: {text}")

            def run(index: int) -> None:
                try:
                    result = results[index] = clients[index].upload_plan(plans[index])
                    if after_verified is not None and result.verified:
                        client = clients[index]
                        sysid = result.system_id if result.system_id is not None else client.target_system
                        try:
                            note = after_verified(plans[index].name, client.link, int(sysid or 1),
                                                  int(client.target_component or 1))
                            result.notes.append(note)
                            if progress:
                                bars.console.print(note)
                        except Exception as exc:  # the mission is on board, what came after it is not
                            result.error = str(exc)
                            result.verified = False
                except Exception as exc:  # a socket or library failure: report it, claim nothing
                    results[index] = UploadResult(
                        vehicle=plans[index].name,
                        target=targets[index].describe(),
                        items={t: len(plans[index].items_of(t)) for t in MissionType},
                        error=f"upload stopped by an unexpected error: {exc!r}",
                    )

            threads = [
                threading.Thread(target=run, args=(i,), name=f"upload {plans[i].name}", daemon=True)
                for i in range(len(plans))
            ]
            for thread in threads:
                thread.start()
            try:
                for thread in threads:
                    thread.join()
            except KeyboardInterrupt:
                for client in clients:
                    client.cancel()
                for thread in threads:
                    thread.join(timeout=5.0)
    finally:
        for client in clients:
            client.close()
        for link in links.values():
            link.close()
    final = [
        r
        if r is not None
        else UploadResult(
            vehicle=plan.name,
            target=target.describe(),
            items={t: len(plan.items_of(t)) for t in MissionType},
            error="cancelled before it finished",
        )
        for r, plan, target in zip(results, plans, targets)
    ]
    if progress:
        console.print(results_table(final))
    return final


def results_table(results: Sequence[UploadResult]) -> Group:
    """The final per-vehicle table (vehicle, sysid, items, mission/fence/rally, verified, seconds),
    then one line per vehicle that failed (what failed) or has notes.

    ``seconds`` runs from the heartbeat wait to the end of the read-back.  The
    messages go below the table, not in a column, so that they stay readable
    on an 80-column terminal.
    """
    table = Table(title="upload")
    table.add_column("vehicle", no_wrap=True)
    table.add_column("sysid", justify="right", no_wrap=True)
    table.add_column("items", justify="right", no_wrap=True)
    table.add_column("mission/fence/rally", justify="right", no_wrap=True)
    table.add_column("verified", no_wrap=True)
    table.add_column("seconds", justify="right", no_wrap=True)
    lines: list[Text] = []
    for r in results:
        counts = "/".join(str(r.items.get(t, 0)) for t in MissionType)
        if r.dry_run:
            status = "dry run"
        else:
            status = "[green]yes[/green]" if r.verified else "[red]NO[/red]"
        sysid = str(r.system_id) if r.system_id is not None else "-"
        table.add_row(r.vehicle, sysid, str(sum(r.items.values())), counts, status, f"{r.seconds:.2f}")
        if r.error:
            lines.append(Text.assemble((f"{r.vehicle}: ", "bold"), ("not verified: ", "red"), r.error))
        elif r.notes:
            lines.append(Text.assemble((f"{r.vehicle}: ", "bold"), "; ".join(r.notes)))
    return Group(table, *lines)


def require_verified(results: Sequence[UploadResult]) -> None:
    """Raise :class:`JobError` unless every vehicle verified (dry runs count when error-free)."""
    failed = [r for r in results if not r.ok]
    if failed:
        raise JobError(
            f"{len(failed)} of {len(results)} uploads not verified: "
            + "; ".join(f"{r.vehicle}: {r.error or 'not verified'}" for r in failed)
        )


# --------------------------------------------------------------------------- plan files

PLAN_SUFFIXES = (".plan", ".waypoints")


def _reader(suffix: str):
    """The reader for a mission file type (mavplan.mission.plan_file / .wpl)."""
    if suffix == ".plan":
        from mavplan.mission.plan_file import read_plan

        return read_plan
    from mavplan.mission.wpl import read_waypoints

    return read_waypoints


def load_plans(path: str | Path, *, waypoints_firmware: Firmware | None = None) -> list[VehiclePlan]:
    """The plans in ``path``: one ``.plan`` or ``.waypoints`` file, or a directory of them.

    In a directory a UAV with both a ``.plan`` and a ``.waypoints`` file is
    read from the ``.plan`` (it also carries fence and rally).  A
    ``.waypoints`` file does not name its firmware: ``waypoints_firmware``
    (the scenario's) or else ArduPilot, whose convention the format follows.
    """
    path = Path(path)

    def read(file: Path) -> VehiclePlan:
        if file.suffix == ".waypoints":
            return _reader(".waypoints")(file, firmware=waypoints_firmware or Firmware.ARDUPILOT)
        return _reader(file.suffix)(file)

    if path.is_file():
        if path.suffix not in PLAN_SUFFIXES:
            raise InputError(Problem("DIR|FILE", str(path), "a .plan or .waypoints file, or a directory of them"))
        return [read(path)]
    if not path.is_dir():
        raise InputError(Problem("DIR|FILE", str(path), "an existing directory or mission file"))
    chosen: dict[str, Path] = {}
    for suffix in PLAN_SUFFIXES:  # .plan first: it wins over .waypoints
        for file in sorted(path.glob(f"*{suffix}")):
            chosen.setdefault(file.stem, file)
    if not chosen:
        raise InputError(Problem("DIR", str(path), "a directory holding <uav>.plan or <uav>.waypoints files"))
    return [read(file) for _stem, file in sorted(chosen.items())]


@dataclass(frozen=True)
class ScenarioLinks:
    """What the scenario embedded in ``solution.json`` says about uploading: links and firmware."""

    targets: dict[str, Target]
    firmware: Firmware | None


def scenario_links(directory: Path) -> ScenarioLinks:
    """Each UAV's ``link`` (and the firmware) from ``directory/solution.json``; empty if there is none."""
    solution_path = Path(directory) / "solution.json"
    if not solution_path.is_file():
        return ScenarioLinks({}, None)
    from mavplan.solution import read_solution, scenario_of

    scenario = scenario_of(read_solution(solution_path), source=str(solution_path))
    targets: dict[str, Target] = {}
    for name, link in zip(scenario.uav_names, scenario.uav_links):
        if link is not None:
            targets[name] = Target(url=link.url, system_id=link.sysid, component_id=link.compid)
    return ScenarioLinks(targets, Firmware(scenario.vehicle.firmware))


def targets_for(
    plans: Sequence[VehiclePlan],
    *,
    url: str | None,
    baud: int = 57600,
    sysid: int | None = None,
    scenario: dict[str, Target] | None = None,
) -> list[Target]:
    """The target of each plan, from one link given on the command line or the scenario's links.

    With ``url`` every plan goes over that link: a single plan to ``sysid``
    (or the scenario's sysid for that UAV, or whichever autopilot answers);
    several plans to the scenario's sysids, else to 1, 2, ... in order.
    Without ``url`` each UAV's ``link`` from the scenario is used.
    """
    scenario = scenario or {}
    if url is not None:
        url = normalize_url(url, option="link")
        if len(plans) == 1:
            known = scenario.get(plans[0].name)
            chosen = sysid if sysid is not None else (known.system_id if known else None)
            return [Target(url, chosen, known.component_id if known else None, baud)]
        if sysid is not None:
            raise InputError(
                Problem("--sysid", sysid, f"a single plan ({len(plans)} given); several UAVs take their ids from the scenario or 1, 2, ...")
            )
        targets = []
        for index, plan in enumerate(plans):
            known = scenario.get(plan.name)
            targets.append(
                Target(url, known.system_id if known else index + 1, known.component_id if known else None, baud)
            )
        return targets
    problems = [
        Problem(f"uavs[{plan.name}].link", None, "a link in the scenario, or --udp/--udp-out/--tcp/--serial")
        for plan in plans
        if plan.name not in scenario
    ]
    if problems:
        raise InputError(problems)
    targets = []
    for plan in plans:
        known = scenario[plan.name]
        system_id = sysid if (sysid is not None and len(plans) == 1) else known.system_id
        targets.append(Target(normalize_url(known.url, option=f"uavs[{plan.name}].link.url"), system_id, known.component_id, baud))
    return targets
