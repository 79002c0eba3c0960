"""The ``mavplan`` command line: one subcommand per stage of the flow.

Exit status: 0 success, 1 a failure of the job (solver, link, verification),
2 bad input or usage.  Bad input prints one line per problem (key path, value,
expectation) and never a traceback.

Each command parses its options, calls one function of the stage's module and
prints; the work itself lives in the modules.
"""

from __future__ import annotations

import contextlib
import math
import signal
from pathlib import Path
from typing import TYPE_CHECKING

import click

from mavplan.errors import InputError, JobError

if TYPE_CHECKING:
    from rich.console import Console


_CONSOLES: dict[bool, Console] = {}


def _console(stderr: bool = False) -> Console:
    """The rich ``Console`` of stdout (or stderr), made on first use.

    rich costs ~50 ms to import, which ``--help`` and bad usage do without;
    every command that prints gets the same Console for the process's life.
    """
    made = _CONSOLES.get(stderr)
    if made is None:
        from rich.console import Console

        made = _CONSOLES[stderr] = Console(stderr=stderr, highlight=False)
    return made


def _err_console() -> Console:
    return _console(stderr=True)


def escape(text: str) -> str:
    """rich's markup escape (rich imported on use)."""
    from rich.markup import escape as rich_escape

    return rich_escape(text)


class _Group(click.Group):
    """Turns InputError into exit 2 and JobError into exit 1, with plain messages; lists commands in flow order."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return list(self.commands)

    def invoke(self, ctx: click.Context):
        try:
            return super().invoke(ctx)
        except InputError as exc:
            for line in exc.render().splitlines():
                _err_console().print(f"[red]error:[/red] {escape(line)}", markup=True, highlight=False, soft_wrap=True)
            ctx.exit(2)
        except JobError as exc:
            _err_console().print(f"[red]failed:[/red] {escape(str(exc))}", markup=True, highlight=False, soft_wrap=True)
            ctx.exit(1)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="mavplan")
def cli() -> None:
    """Plan robust anti-jamming UAV trajectories and fly them as MAVLink missions."""


# --------------------------------------------------------------------------- plan


def _interrupt_on_sigint_and_sigterm() -> None:
    """Make Ctrl-C (SIGINT) and SIGTERM raise ``KeyboardInterrupt`` in the main thread.

    A command started in the background by a non-interactive shell inherits
    SIGINT *ignored*, and Python then installs no ``KeyboardInterrupt`` handler;
    SIGTERM (what ``kill`` and service managers send) would end the process at
    once.  Commands that command vehicles, or keep work a restart resumes, let
    both reach the code that leaves every vehicle (or point) in a named state.
    """
    def terminated(signum: int, frame: object) -> None:
        raise KeyboardInterrupt("SIGTERM")

    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, terminated)


@contextlib.contextmanager
def _output_errors_as_job_errors():
    """An output that cannot be written (no such directory, no permission, disk full) fails the job in one line."""
    try:
        yield
    except OSError as exc:
        what = f"cannot write the outputs: {exc}" if exc.filename else f"{type(exc).__name__}: {exc}"
        raise JobError(what) from None


def _print_iteration(record) -> None:
    change = "" if record.relative_change is None else f"{record.relative_change:+.2e}"
    _console().print(
        f"  iter {record.iteration:>3} {record.start:<8.8} {record.throughput_bits_per_hz:10.4f} bit/Hz"
        f"  change {change:>9}  sca {record.sca_steps:>2} {record.seconds:6.2f} s"
    )


@cli.command()
@click.argument("scenario_file", metavar="SCENARIO", type=click.Path(dir_okay=False, path_type=Path))
@click.option("-o", "--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Output directory [default: out/<scenario name>/].")
@click.option("--scheme", type=click.Choice(["joint", "no-opt", "only-traj"]), default="joint", show_default=True,
              help="Joint (Algorithm 1), No opt. (initial point) or Only Tra. (trajectory only).")
@click.option("--radius-scale", type=float, default=1.0, show_default=True,
              help="Multiply every jammer uncertainty radius Q_j (0 = No error exists).")
@click.option("--no-angle", is_flag=True, help="Drop the turning and climbing limits (180 / 90 deg).")
@click.option("--firmware", type=click.Choice(["ardupilot", "px4"]), default=None,
              help="Firmware of the missions [default: the scenario's vehicle.firmware].")
@click.option("--monte-carlo", type=click.IntRange(min=0), default=200, show_default=True,
              help="Jammer-position draws for the checker's Monte Carlo.")
@click.option("--no-figures", is_flag=True, help="Skip the figures.")
@click.option("--no-missions", is_flag=True, help="Skip mission building and export.")
@click.option("--upload-mock", is_flag=True,
              help="Start a mock vehicle per UAV on loopback, upload the missions over MAVLink and verify them.")
@click.option("--bound", "bound", type=click.Choice(["auto", "reachable", "path", "heading", "none"]), default="auto",
              show_default=True,
              help="Upper bound on the throughput beside the plan (docs/model.md); auto = reachable for small problems; "
                   "path = also the slower speed-coupled bound, the smaller kept; heading = the speed-coupled bound "
                   "with the fixed wing's turning and minimum speed kept (seconds more).")
@click.option("--effort", type=click.Choice(["quick", "thorough"]), default="quick", show_default=True,
              help="quick: today's optimizer; thorough: also search the associations and loiter placements (joint only).")
@click.option("--scheduler", metavar="ADDRESS", default=None,
              help="With --effort thorough: score and refine the candidates on this Dask scheduler (tcp://host:8786).")
def plan(scenario_file: Path, out_dir: Path | None, scheme: str, radius_scale: float, no_angle: bool,
         firmware: str | None, monte_carlo: int, no_figures: bool, no_missions: bool, upload_mock: bool,
         bound: str, effort: str, scheduler: str | None) -> None:
    """Optimize SCENARIO and write solution.json, schedule.csv, missions and figures."""
    from mavplan.pipeline import run_plan

    with _output_errors_as_job_errors():
        run_plan(
            scenario_file,
            out_dir=out_dir,
            scheme=scheme,
            radius_scale=radius_scale,
            no_angle=no_angle,
            firmware=firmware,
            monte_carlo=monte_carlo,
            figures=not no_figures,
            missions=not no_missions,
            upload_mock=upload_mock,
            console=_console(),
            on_iteration=_print_iteration,
            bound=bound,
            effort=effort,
            scheduler=scheduler,
        )


# --------------------------------------------------------------------------- check


@cli.command("check")
@click.argument("solution_path", metavar="SOLUTION", type=click.Path(path_type=Path))
@click.option("--monte-carlo", "monte_carlo", type=click.IntRange(min=0), default=1000, show_default=True,
              help="Random actual jammer positions (uniform in each uncertainty half-ball) to realize the throughput for; 0 = none.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the Monte Carlo draws.")
@click.option("--json", "as_json", is_flag=True, help="Print the report as JSON (the solution.json 'check' block) instead of a table.")
@click.option("--bound", "bound", type=click.Choice(["auto", "reachable", "path", "heading", "none"]), default="auto",
              show_default=True,
              help="Also compute the upper bound on the throughput and the plan's gap to it (docs/model.md); "
                   "auto = reachable for small problems.")
def check_command(solution_path, monte_carlo, seed, as_json, bound) -> None:
    """Re-verify every constraint (C1-C10) and the worst-case throughput of SOLUTION exactly.

    SOLUTION is a solution.json (or a directory holding one); its embedded
    scenario is the one checked against.  Exit status 0 when feasible and
    consistent, 1 when a violation is found, 2 for bad input.
    """
    import json as _json

    from mavplan.check import check_solution
    from mavplan.solution import read_solution, scenario_of

    solution = read_solution(solution_path)
    scenario = scenario_of(solution, source=f"{solution_path}:scenario_document")
    report = check_solution(solution, scenario, monte_carlo=monte_carlo, seed=seed)
    from mavplan.bound import skipped_note, throughput_bound

    found = throughput_bound(scenario, bound)
    if as_json:
        out = report.to_json()
        out["bound"] = found.to_json(solution.throughput_bits_per_hz) if found is not None else None
        click.echo(_json.dumps(out, indent=2))
    else:
        _console().print(report.render())
        if found is not None:
            _console().print(f"upper bound ({found.method}): {found.bits_per_hz:.4f} bit/Hz; the plan's "
                             f"{solution.throughput_bits_per_hz:.4f} bit/Hz is {100 * found.gap(solution.throughput_bits_per_hz):.1f} % "
                             f"below it (1 - plan/bound; {found.seconds:.2f} s)")
        elif skipped_note(scenario, bound):
            _console().print(f"note: {skipped_note(scenario, bound)}")
    if not report.feasible:
        click.get_current_context().exit(1)


# --------------------------------------------------------------------------- export


@cli.command("export")
@click.argument("solution_path", metavar="SOLUTION", type=click.Path(path_type=Path))
@click.option("--format", "formats", type=click.Choice(["plan", "waypoints", "geojson", "csv"]), multiple=True,
              help="File format to write; repeat for several [default: all]. plan = <uav>.plan (QGroundControl, "
                   "MAVSDK), waypoints = <uav>.waypoints (Mission Planner, MAVProxy), geojson = mission.geojson, "
                   "csv = schedule.csv + power.csv.")
@click.option("--firmware", type=click.Choice(["px4", "ardupilot"]), default=None,
              help="Firmware of the missions [default: the scenario's vehicle.firmware].")
@click.option("-o", "--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Output directory [default: the solution's directory].")
@click.option("--tolerance", "tolerance_m", type=click.FloatRange(min=0.0, min_open=True), default=5.0, show_default=True,
              metavar="M", help="Largest distance (m) of the simplified mission path from the optimized trajectory; "
                                "merging legs shorter than the firmware's spacing (ArduPilot 20 m; PX4 merges none) can add "
                                "to it: 'max dev m' in the table is what is flown.")
@click.option("--groundspeed-ratio", "groundspeed_ratio", type=click.FloatRange(min=0.5, max=2.0), default=None,
              metavar="R",
              help="Ground speed / commanded airspeed with no wind (ArduPlane SITL 1.066, a real airframe ~1.03): "
                   "DO_CHANGE_SPEED commands the planned ground speed / R [default: the scenario's "
                   "vehicle.groundspeed_ratio, else 1.0].")
@click.option("--acceptance-radius", "acceptance_radius_m", type=click.FloatRange(min=0.0, max=255.0), default=None,
              metavar="M",
              help="How far (m) before a waypoint the vehicle counts it reached. PX4: its waypoint switch "
                   "distance NAV_ACC_RAD [default 40 m; give the vehicle's value, `mavplan fly` reads it]; "
                   "ArduPilot: NAV_WAYPOINT param2 [default 0: ArduPlane's own turn anticipation; the finish keeps <= 3 m].")
@click.option("--strict", is_flag=True, help="A leg over the airframe's limits (flyability report) is an error; nothing is written.")
def export_command(solution_path: Path, formats: tuple[str, ...], firmware: str | None, out_dir: Path | None,
                   tolerance_m: float, groundspeed_ratio: float, acceptance_radius_m: float | None, strict: bool) -> None:
    """(Re)write the mission files of SOLUTION (solution.json or its directory) for a firmware.

    Always writes flyability.txt and flyability.json beside the chosen formats.
    Exit status 1 when a mission would exceed the firmware's item limit or,
    with --strict, a leg exceeds the airframe's limits: then nothing is written.
    """
    from rich.table import Table

    from mavplan.mission.export import FORMATS, export_solution
    from mavplan.solution import read_solution, scenario_of

    solution = read_solution(solution_path)
    scenario = scenario_of(solution, source=f"{solution_path}:scenario_document")
    home = solution_path if solution_path.is_dir() else solution_path.parent
    result = export_solution(
        solution, scenario, formats=formats or FORMATS, firmware=firmware,
        out_dir=out_dir if out_dir is not None else home, tolerance_m=tolerance_m,
        groundspeed_ratio=groundspeed_ratio, strict=strict, acceptance_radius_m=acceptance_radius_m,
    )
    table = Table(title=f"{solution.scenario_name}: {result.firmware.value} missions", title_justify="left")
    for column in ("UAV", "items", "fence", "rally", "timed WPs", "max dev m", "flagged legs"):
        table.add_column(column, justify="left" if column == "UAV" else "right")
    for m in result.missions:
        table.add_row(m.name, str(len(m.plan.mission)), str(len(m.plan.fence)), str(len(m.plan.rally)),
                      str(len(m.timed_seqs)), f"{m.max_deviation_m:.2f}", str(len(m.flyability.flagged_legs)))
    _console().print(table)
    for note in result.notes:
        _console().print(f"  note: {note}")
    for path in result.files:
        _console().print(f"  wrote {path}")


# --------------------------------------------------------------------------- upload


@cli.command("upload")
@click.argument("path", metavar="DIR|FILE", type=click.Path(path_type=Path))
@click.option("--udp", "udp", metavar="[HOST:]PORT", help="Listen for the vehicles on UDP (udpin), as a GCS does for SITL and radios; HOST defaults to 0.0.0.0.")
@click.option("--udp-out", "udp_out", metavar="HOST:PORT", help="Send to a vehicle listening on UDP (udpout).")
@click.option("--tcp", "tcp", metavar="HOST:PORT", help="Connect over TCP (ArduPilot SITL: 127.0.0.1:5760).")
@click.option("--serial", "serial", metavar="DEV", help="Serial device of a telemetry radio or USB link.")
@click.option("--baud", type=click.IntRange(min=1), default=57600, show_default=True, help="Serial baud rate.")
@click.option("--sysid", type=click.IntRange(1, 255), help="MAVLink system id of the single target vehicle.")
@click.option("--dry-run", is_flag=True, help="Read the plans and show what would be sent, without a link.")
@click.option("--timeout", type=click.FloatRange(min=0.1), default=5.0, show_default=True, help="Seconds to wait for each vehicle's heartbeat.")
@click.option("--retries", type=click.IntRange(min=0), default=5, show_default=True, help="Re-sends of a lost MISSION_COUNT or request (QGC: 5).")
@click.option("--signing-key", "signing_key", metavar="HEX|PASSPHRASE", help="MAVLink 2 signing: 64 hex digits, or a passphrase hashed with SHA-256 as MAVProxy does.")
@click.option("--firmware", "waypoints_firmware", type=click.Choice(["ardupilot", "px4"]), help="Firmware of .waypoints files, which do not name it (default: the scenario's, else ardupilot); .plan files carry their own.")
@click.option("--onboard-clock", is_flag=True,
              help="Also put the on-board clock keeper (mavplan_clock.lua and the UAV's <uav>.clock.txt from DIR) into each "
                   "ArduPlane's scripts/ by MAVFTP, verified, restart scripting and hear it ready (docs/onboard.md).")
def upload_command(path, udp, udp_out, tcp, serial, baud, sysid, dry_run, timeout, retries, signing_key, waypoints_firmware,
                   onboard_clock) -> None:
    """Upload each UAV's mission, fence and rally from DIR (or one FILE), read them back and compare.

    Exit status 0 only when every vehicle's read-back matched what was sent.
    """
    from mavplan.errors import Problem
    from mavplan.link.connection import parse_signing_key
    from mavplan.link.upload import (
        load_plans,
        require_verified,
        scenario_links,
        targets_for,
        upload_plans,
    )
    from mavplan.mission.items import Firmware

    given = [(name, value) for name, value in (("--udp", udp), ("--udp-out", udp_out), ("--tcp", tcp), ("--serial", serial)) if value]
    if len(given) > 1:
        raise InputError(Problem(" ".join(n for n, _ in given), " ".join(v for _, v in given), "at most one of --udp, --udp-out, --tcp, --serial"))
    url = None
    if udp:
        host, _, port = udp.rpartition(":")
        url = f"udpin:{host or '0.0.0.0'}:{port}"
    elif udp_out:
        url = f"udpout:{udp_out}"
    elif tcp:
        url = f"tcp:{tcp}"
    elif serial:
        url = serial
    if url is not None and not serial:
        _host, _, port = url.rpartition(":")
        if not port.isdigit() or not 0 < int(port) < 65536:
            raise InputError(Problem(given[0][0], given[0][1], "[HOST:]PORT with a port 1..65535"))
    key = parse_signing_key(signing_key) if signing_key is not None else None
    directory = path if path.is_dir() else path.parent
    scenario = scenario_links(directory)
    firmware = Firmware(waypoints_firmware) if waypoints_firmware else scenario.firmware
    plans = load_plans(path, waypoints_firmware=firmware)
    targets = targets_for(plans, url=url, baud=baud, sysid=sysid, scenario=scenario.targets)
    after = _onboard_clock_installer(plans, directory) if onboard_clock else None
    results = upload_plans(
        plans, targets, signing_key=key, timeout=timeout, retries=retries, progress=True, dry_run=dry_run, console=_console(),
        after_verified=after,
    )
    require_verified(results)


def _onboard_clock_installer(plans, directory: Path):
    """``upload --onboard-clock``: each plan's table ``<uav>.clock.txt`` from ``directory`` (InputError when a plan is
    PX4's or its table missing), and the function that puts the applet and it on a vehicle (mavplan.fly.onboard.install)."""
    from mavplan.errors import Problem
    from mavplan.fly.onboard.install import install_applet
    from mavplan.mission.items import Firmware

    problems, tables = [], {}
    for plan in plans:
        table = directory / f"{plan.name}.clock.txt"
        if plan.firmware is not Firmware.ARDUPILOT:
            problems.append(Problem("--onboard-clock", plan.name, f"an ArduPilot plan ({plan.firmware.value} has no Lua scripting)"))
        elif not table.is_file():
            problems.append(Problem("--onboard-clock", str(table), "the UAV's timing table (mavplan plan writes <uav>.clock.txt "
                                    "beside ArduPilot missions)"))
        else:
            tables[plan.name] = table.read_text(encoding="utf-8")
    if problems:
        raise InputError(problems)

    def after(name: str, link, sysid: int, compid: int) -> str:
        return install_applet(link, sysid, compid, name, tables[name]).said()

    return after


# --------------------------------------------------------------------------- fly


@cli.command("fly")
@click.argument("path", metavar="DIR", type=click.Path(path_type=Path))
@click.option("--link", "links", metavar="NAME=URL[@SYSID]", multiple=True,
              help="The link of UAV NAME (pymavlink URL: tcp:HOST:PORT, udpin:HOST:PORT, udpout:HOST:PORT, serial device), "
                   "@SYSID its MAVLink system id (needed when several UAVs share one URL); repeat per UAV. "
                   "Default: the scenario's uavs[i].link.")
@click.option("--on-abort", type=click.Choice(["loiter", "rtl"]), default="loiter", show_default=True,
              help="What every vehicle is told on an alarm or Ctrl-C: loiter where it is, or return to launch.")
@click.option("--signing-key", "signing_key", metavar="HEX|PASSPHRASE", help="MAVLink 2 signing: 64 hex digits, or a passphrase (SHA-256, as MAVProxy).")
@click.option("--no-clock-keeping", is_flag=True, help="After the synchronized start fly the missions' own speed items only (a bench comparison).")
@click.option("--home-tolerance", "home_tolerance_m", type=click.FloatRange(min=0.0), default=50.0, show_default=True,
              help="Largest distance (m) of a vehicle's home from the plan's home.")
@click.option("--link-timeout", "link_timeout_s", type=click.FloatRange(min=0.5), default=5.0, show_default=True,
              help="Seconds a vehicle may stay silent before it is out of contact (see --on-link-loss; before take-off the flight is aborted).")
@click.option("--on-link-loss", "on_link_loss", type=click.Choice(["continue", "abort"]), default="continue", show_default=True,
              help="A flying UAV silent for --link-timeout: it flies on and the outage is recorded (continue), or the fleet is aborted (abort).")
@click.option("--reacquire-timeout", "reacquire_timeout_s", type=click.FloatRange(min=0.0), default=300.0, show_default=True,
              help="When the fleet is made safe: wall seconds to wait for a UAV out of contact to answer again (said every 10 s).")
@click.option("--link-loss-continue", is_flag=True,
              help="Where a vehicle's own link-loss failsafe would end its mission (ArduPlane FS_GCS_ENABL with FS_LONG_ACTN "
                   "RTL/glide, PX4 NAV_DLL_ACT without COM_DLL_EXCEPT bit 0): set the parameter that lets the mission go on "
                   "for this flight only (FS_GCS_ENABL 0, COM_DLL_EXCEPT bit 0) and restore it after.")
@click.option("--keep-link-failsafe", is_flag=True,
              help="Fly with such a failsafe as it is (a link loss then ends that UAV's mission); without this or "
                   "--link-loss-continue the preflight refuses it.")
@click.option("--abort-separation", "abort_separation_m", type=click.FloatRange(min=0.0, min_open=True), default=None,
              metavar="M", help="The hard minimum separation (m): the fleet is aborted only when two UAVs are, or are "
                                "predicted within 3 s along their paths to be, closer than this. Below the plan's d_min "
                                "the watch warns and takes an avoidance step. Default: d_min / 2.")
@click.option("--heartbeat-timeout", "heartbeat_timeout_s", type=click.FloatRange(min=0.5), default=60.0, show_default=True,
              help="Seconds to wait for each vehicle's first heartbeat.")
@click.option("--boot-wait", "boot_wait_s", type=click.FloatRange(min=1.0), default=60.0, show_default=True,
              help="Wall seconds to wait for each vehicle's GPS fix and home, and for a booting vehicle's mission storage.")
@click.option("--arm-timeout", "arm_timeout_s", type=click.FloatRange(min=1.0), default=180.0, show_default=True,
              help="Vehicle seconds to wait for arming to be accepted (refusals retried and shown).")
@click.option("--launch-timeout", "launch_timeout_s", type=click.FloatRange(min=1.0), default=900.0, show_default=True,
              help="Vehicle seconds a vehicle waits for its launch turn (the one before it holding or clear of its home), per vehicle ahead of it in the launch order.")
@click.option("--takeoff-timeout", "takeoff_timeout_s", type=click.FloatRange(min=1.0), default=240.0, show_default=True,
              help="Vehicle seconds from AUTO until the mission's hold item is current.")
@click.option("--hold-timeout", "hold_timeout_s", type=click.FloatRange(min=1.0), default=300.0, show_default=True,
              help="Vehicle seconds from the hold item until the vehicle is holding (on its circle and settled).")
@click.option("--end-timeout", "end_timeout_s", type=click.FloatRange(min=1.0), default=60.0, show_default=True,
              help="Vehicle seconds from the plan's end T until each vehicle has passed its last timed item.")
@click.option("--home-alt-warn", "home_alt_warn_m", type=click.FloatRange(min=0.0), default=10.0, show_default=True,
              help="The preflight notes a vehicle whose home altitude is more than this (m) from the plan's.")
@click.option("--home-alt-max", "home_alt_max_m", type=click.FloatRange(min=0.0), default=100.0, show_default=True,
              help="The preflight refuses a vehicle whose home altitude is more than this (m) from the plan's.")
@click.option("--sim-wind", "sim_wind", metavar="SPEED,FROM_DEG,TURB", default=None,
              help="Simulators only: set SIM_WIND_SPD/DIR/TURB on each vehicle before take-off (m/s, deg, m/s).")
@click.option("-o", "--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Where the tlogs, flight.json and figures go (default: DIR/flight).")
@click.option("--tune-guidance", "tune_guidance", default="auto", show_default=True, metavar="auto|off|SECONDS",
              help="ArduPlane only: NAVL1_PERIOD for this flight, each vehicle's own value restored after. auto: 9 s "
                   "(the SITL bench's best) on a vehicle whose own is slower; SECONDS (5-30): that on every vehicle; off: leave it.")
@click.option("--start-circles", "start_circles", type=click.FloatRange(min=1.0, max=20.0), default=3.0, show_default=True,
              help="The start's bound: every UAV leaves its hold within this many of the fleet's longest hold circle "
                   "after the last UAV holds (its hold airspeed moves its phase); 2 circles more without a start abort the flight.")
@click.option("--onboard-clock", is_flag=True,
              help="ArduPlane with mavplan_clock.lua in its scripts/: the applet releases the hold at t0's pass and keeps "
                   "the clock on board; the ground gives it t0 as a GPS instant and only watches (docs/onboard.md).")
@click.option("--timed-hold", is_flag=True,
              help="PX4: once the start is chosen, upload each mission again (read back) with its hold as a NAV_LOITER_TIME "
                   "that ends at the UAV's release instant, so a UAV whose link is gone then still leaves on time; "
                   "the ground releases it when the link is up (docs/fly.md).")
@click.option("--no-live", is_flag=True, help="No live table (log lines only).")
@click.option("--no-figures", is_flag=True, help="Skip the figures.")
def fly_command(path, links, on_abort, signing_key, no_clock_keeping, home_tolerance_m, link_timeout_s,
                abort_separation_m, heartbeat_timeout_s, boot_wait_s, arm_timeout_s, launch_timeout_s, takeoff_timeout_s, hold_timeout_s,
                start_circles, end_timeout_s, home_alt_warn_m, home_alt_max_m,
                on_link_loss, reacquire_timeout_s, link_loss_continue, keep_link_failsafe,
                sim_wind, out_dir, tune_guidance, onboard_clock, timed_hold, no_live, no_figures) -> None:
    """Fly DIR (what `mavplan plan` wrote) with the whole fleet, on the plan's clock.

    Preflight, launch, synchronized start from the holds, clock keeping by
    airspeed, separation and link watch.  Every wait is bounded and said (a
    line when it starts and every 10 s); on a time-out every vehicle gets the
    --on-abort action.  Exit 0 flown, 1 aborted or failed (each vehicle's
    state printed), 2 bad input.
    """
    _interrupt_on_sigint_and_sigterm()
    from mavplan.errors import Problem
    from mavplan.fileio import ensure_writable_dir
    from mavplan.fly.flight import Flight, FlyOptions
    from mavplan.fly.plan import load_fleet_plan
    from mavplan.link.connection import parse_signing_key
    from mavplan.mission.items import Firmware

    link_map: dict[str, str] = {}
    for text in links:
        name, sep, url = text.partition("=")
        if not sep or not name or not url:
            raise InputError(Problem("--link", text, "NAME=URL[@SYSID], e.g. uav1=tcp:127.0.0.1:5760"))
        link_map[name] = url
    wind = None
    if sim_wind is not None:
        try:
            parts = [float(x) for x in sim_wind.split(",")]
            if len(parts) != 3 or parts[0] < 0 or parts[2] < 0:
                raise ValueError
            wind = (parts[0], parts[1] % 360.0, parts[2])
        except ValueError:
            raise InputError(Problem("--sim-wind", sim_wind, "SPEED,FROM_DEG,TURB with SPEED, TURB >= 0 (m/s)")) from None
    l1_period_s: float | None = None
    if tune_guidance not in ("auto", "off"):
        try:
            l1_period_s = float(tune_guidance)
            if not 5.0 <= l1_period_s <= 30.0:
                raise ValueError
        except ValueError:
            raise InputError(Problem("--tune-guidance", tune_guidance, "auto, off, or a period in seconds from 5 to 30")) from None
    if link_loss_continue and keep_link_failsafe:
        raise InputError(Problem("--keep-link-failsafe", True, "either --link-loss-continue or --keep-link-failsafe, not both"))
    link_failsafe = "suspend" if link_loss_continue else ("keep" if keep_link_failsafe else "refuse")
    if timed_hold and onboard_clock:
        raise InputError(Problem("--timed-hold", True, "either --timed-hold (PX4) or --onboard-clock (ArduPlane), not both"))
    key = parse_signing_key(signing_key) if signing_key is not None else None
    fleet = load_fleet_plan(path, links=link_map)
    if timed_hold and all(u.mission.firmware is not Firmware.PX4 for u in fleet.uavs):
        raise InputError(Problem("--timed-hold", True, "a plan with a PX4 UAV (the timed hold is PX4's; on ArduPlane "
                                 "--onboard-clock releases on board)"))
    if abort_separation_m is not None and abort_separation_m > fleet.d_min:
        raise InputError(Problem("--abort-separation", abort_separation_m,
                                 f"a distance in (0, d_min = {fleet.d_min:g}] m (the plan's separation)"))
    out = out_dir if out_dir is not None else fleet.source.parent / "flight"
    ensure_writable_dir(out, option="--out")
    options = FlyOptions(out_dir=out, on_abort=on_abort, signing_key=key, clock_keeping=not no_clock_keeping,
                         home_tolerance_m=home_tolerance_m, link_timeout_s=link_timeout_s,
                         heartbeat_timeout_s=heartbeat_timeout_s, boot_wait_s=boot_wait_s, arm_timeout_s=arm_timeout_s,
                         launch_timeout_s=launch_timeout_s, takeoff_timeout_s=takeoff_timeout_s,
                         hold_timeout_s=hold_timeout_s, start_circles=start_circles, end_timeout_s=end_timeout_s,
                         home_alt_warn_m=home_alt_warn_m, home_alt_max_m=home_alt_max_m,
                         live=not no_live, figures=not no_figures, wind=wind, l1_period_s=l1_period_s,
                         auto_guidance=tune_guidance == "auto",
                         abort_separation_m=abort_separation_m, onboard_clock=onboard_clock, timed_hold=timed_hold,
                         on_link_loss=on_link_loss, reacquire_timeout_s=reacquire_timeout_s, link_failsafe=link_failsafe)
    flight = Flight(fleet, options, console=_console())
    result = flight.fly()
    ev = result.summary.get("evaluation", {})
    for name, r in ev.get("uavs", {}).items():
        xt, ce = r["cross_track_m"], r["clock_error_m"]
        arr = r["arrival_error_s"]
        _console().print(f"{name}: cross-track p95 {_num(xt['p95'])} m, clock error p95 {_num(ce['p95'])} m, "
                      f"arrival {_num(arr, '+.1f')} s", highlight=False)
    if ev:
        _console().print(f"start spread {_num(ev.get('start_spread_s'), '.2f')} s, min separation "
                      f"{_num(ev.get('min_separation_m'))} m (d_min {ev.get('d_min_m'):g}), worst-case throughput "
                      f"{_num(ev.get('throughput_realized_bits_per_hz'), '.3f')} flown vs "
                      f"{_num(ev.get('throughput_planned_bits_per_hz'), '.3f')} planned bit/Hz", highlight=False)
    for o in result.summary.get("outages", []):
        _console().print(f"{o['uav']}: out of contact from vehicle time {_num(o['start_boot_s'])} to {_num(o['end_boot_s'])} s "
                         f"(plan time {_num(o['start_plan_s'])} to {_num(o['end_plan_s'])} s, {_num(o['duration_s'])} s)",
                         highlight=False)
    _console().print(f"outputs: {out}", highlight=False)
    for name, state in result.states.items():
        _console().print(f"  {name}: {state}", highlight=False)
    if not result.ok:
        raise JobError(f"flight aborted: {result.reason}; " + ", ".join(f"{n}: {s}" for n, s in result.states.items()))


def _num(x, fmt: str = ".1f") -> str:
    return "-" if x is None else format(x, fmt)


# --------------------------------------------------------------------------- mock-vehicle


def _host_port(option: str, text: str) -> tuple[str, int]:
    from mavplan.errors import Problem

    host, _, port = text.rpartition(":")
    if not host or not port.isdigit() or not 0 <= int(port) < 65536:
        raise InputError(Problem(option, text, "HOST:PORT with a port 0..65535 (0: any free port)"))
    return host, int(port)


def _floats(option: str, text: str, counts: tuple[int, ...], expected: str) -> list[float]:
    from mavplan.errors import Problem

    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) not in counts or not all(map(math.isfinite, values)):
        raise InputError(Problem(option, text, expected))
    return values


def _mock_flight_options(fly, speedup, wind, homes, arm_delay, params, n: int, firmware) -> list[dict]:
    """Per-vehicle MockVehicleConfig keywords of mock-vehicle's flight options (InputError on bad input)."""
    from mavplan.errors import Problem
    from mavplan.link.mock_vehicle import SITL_HOME
    from mavplan.link.mock_vehicle.flight import Wind
    from mavplan.link.mock_vehicle.params import Params

    if not fly and (wind or arm_delay is not None or params or speedup != 1.0):
        raise InputError(Problem("--fly", False, "--fly with --speedup, --wind, --arm-delay or --param"))
    if len(homes) not in (0, 1, n):
        raise InputError(Problem("--home", list(homes), f"once for all vehicles or once per vehicle ({n})"))
    home_list = []
    for text in homes:
        lat, lon, alt = _floats("--home", text, (3,), "LAT,LON,ALT in degrees and m AMSL, e.g. -35.363261,149.16523,584")
        if not (-90 <= lat <= 90 and -180 <= lon <= 180):
            raise InputError(Problem("--home", text, "latitude in -90..90 and longitude in -180..180 degrees"))
        home_list.append((lat, lon, alt))
    extra: dict = {}
    if fly:
        extra = {"fly": True, "speedup": speedup, "arm_delay_s": arm_delay}
        if wind:
            w = _floats("--wind", wind, (2, 3), "SPD,DIR[,TURB]: m/s, degrees the wind comes from, m/s (all >= 0)")
            if w[0] < 0 or (len(w) == 3 and w[2] < 0):
                raise InputError(Problem("--wind", wind, "SPD,DIR[,TURB] with SPD and TURB >= 0 m/s"))
            extra["wind"] = Wind(w[0], w[1] % 360.0, w[2] if len(w) == 3 else 0.0)
        overrides = {}
        for text in params:
            name, _, value = text.partition("=")
            try:
                overrides[name.strip().upper()] = float(value)
            except ValueError:
                raise InputError(Problem("--param", text, "NAME=VALUE with a number, e.g. WP_RADIUS=30")) from None
        try:
            Params(firmware, overrides)
        except ValueError as exc:
            raise InputError(Problem("--param", list(params), str(exc))) from None
        extra["params"] = overrides
    out = []
    for i in range(n):
        home = home_list[i] if len(home_list) == n else (home_list[0] if home_list else SITL_HOME)
        out.append({**extra, "home": home})
    return out


@cli.command("mock-vehicle")
@click.option("--udp", "udp", metavar="HOST:PORT", help="Vehicle listens on UDP (GCS: udpout:HOST:PORT). Default 127.0.0.1:0 (a free port).")
@click.option("--udp-out", "udp_out", metavar="HOST:PORT", help="Vehicle sends to a GCS listening on UDP (GCS: udpin:HOST:PORT).")
@click.option("--tcp", "tcp", metavar="HOST:PORT", help="Vehicle listens on TCP, like SITL's 5760 (GCS: tcp:HOST:PORT).")
@click.option("--firmware", type=click.Choice(["ardupilot", "px4"]), default="ardupilot", show_default=True)
@click.option("--sysid", "sysids", type=click.IntRange(1, 255), multiple=True, help="System id; repeat for several vehicles (default 1).")
@click.option("--count", type=click.IntRange(1, 255), help="Run K vehicles, sysids from the first --sysid (default 1) upwards.")
@click.option("--separate-ports", is_flag=True, help="One port per vehicle (PORT, PORT+1, ...; free ports for 0) instead of all on one port.")
@click.option("--loss", type=click.FloatRange(0, 1), default=0.0, show_default=True, help="Probability a message is dropped, each way.")
@click.option("--dup", type=click.FloatRange(0, 1), default=0.0, show_default=True, help="Probability a message is duplicated, each way.")
@click.option("--reorder", type=click.FloatRange(0, 1), default=0.0, show_default=True, help="Probability a message is held back behind the next ones, each way.")
@click.option("--delay", "delay_ms", type=click.FloatRange(min=0), default=0.0, show_default=True, help="Delay of every message, ms, each way.")
@click.option("--reject", metavar="RESULT[@SEQ]", help="Answer uploads with this MAV_MISSION_RESULT (e.g. NO_SPACE, INVALID_PARAM7@3) on MISSION_COUNT or at item SEQ.")
@click.option("--reboot-at", "reboot_at", type=click.IntRange(min=0), help="Reboot when upload item SEQ arrives (once): transfer state lost, silent for --reboot-s.")
@click.option("--reboot-s", "reboot_s", type=click.FloatRange(min=0), default=2.0, show_default=True, help="Seconds a reboot keeps the vehicle silent.")
@click.option("--max-items", "max_items", type=click.IntRange(min=0), help="Item limit per plan (default 700 ArduPilot, 65534 PX4 SITL).")
@click.option("--signing-key", "signing_key", metavar="HEX|PASSPHRASE", help="Require MAVLink 2 signing with this key (64 hex digits or a passphrase).")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the fault injection.")
@click.option("--silent", is_flag=True, help="Send heartbeats but never answer (for GCS timeout tests).")
@click.option("--duration", type=click.FloatRange(min=0), help="Seconds to run (default: until Ctrl-C).")
@click.option("--fly", is_flag=True, help="Fly: arming, modes, telemetry, parameters and the mission, with a kinematic fixed-wing model.")
@click.option("--speedup", type=click.FloatRange(min=0, min_open=True), default=1.0, show_default=True,
              help="With --fly: sim seconds per wall second (each vehicle's boot clock, time_boot_ms, stream rates).")
@click.option("--wind", metavar="SPD,DIR[,TURB]", help="With --fly: steady wind SPD m/s from DIR degrees, TURB m/s turbulence.")
@click.option("--home", "homes", metavar="LAT,LON,ALT", multiple=True,
              help="Home (degrees, m AMSL); once for all vehicles or once per vehicle [default: ArduPlane SITL's].")
@click.option("--gps-alt-offset", "gps_alt_offset", type=float, default=0.0, show_default=True, metavar="M",
              help="GPS altitude error: the vehicle's home (and every altitude it reports AMSL) is M m above --home's "
                   "(a plan's home). PX4 SITL's SIH airframe itself: --param SIH_LOC_H0=0 (its home at 0 m AMSL).")
@click.option("--arm-delay", "arm_delay", type=click.FloatRange(min=0), help="With --fly: sim seconds before arming is accepted [default: the firmware's, 23 / 4.6].")
@click.option("--param", "params", metavar="NAME=VALUE", multiple=True, help="With --fly: parameter default (e.g. WP_RADIUS=30); repeat.")
@click.option("--plans", "plans_path", type=click.Path(exists=True, path_type=Path), metavar="DIR|FILE",
              help="One vehicle per plan in DIR (what `mavplan plan` wrote) or FILE: its firmware and home, its own port.")
@click.option("--lua-script", "lua_scripts", type=click.Path(exists=True, dir_okay=False, path_type=Path), multiple=True,
              metavar="PATH", help="With --fly (ArduPilot): run this ArduPilot Lua script (e.g. mavplan_clock.lua) on the "
                                  "vehicle; its directory is the vehicle's scripts/. Once for all vehicles or once per vehicle.")
def mock_vehicle_command(udp, udp_out, tcp, firmware, sysids, count, separate_ports, loss, dup, reorder, delay_ms,
                         reject, reboot_at, reboot_s, max_items, signing_key, seed, silent, duration,
                         fly, speedup, wind, homes, gps_alt_offset, arm_delay, params, plans_path, lua_scripts) -> None:
    """Run mock fixed-wing vehicles: the vehicle side of the MAVLink mission protocol, for tests and demos.

    Prints one line per vehicle (the URL a ground station opens) and one line per finished transfer.
    With --fly each vehicle also flies (kinematic point-mass model; see mavplan.link.mock_vehicle.flight):
    several vehicles, one port each, e.g. --fly --count 2 --separate-ports --udp 127.0.0.1:14600 --speedup 10.
    """
    _interrupt_on_sigint_and_sigterm()
    from mavplan.errors import Problem
    from mavplan.link.connection import parse_signing_key
    from mavplan.link.mock_vehicle import (
        LinkFaults,
        LinkMode,
        MockFleet,
        MockVehicleConfig,
        Rejection,
        Transport,
        parse_mission_result,
        serve,
    )
    from mavplan.mission.items import Firmware

    given = [(n, v) for n, v in (("--udp", udp), ("--udp-out", udp_out), ("--tcp", tcp)) if v]
    if len(given) > 1:
        raise InputError(Problem(" ".join(n for n, _ in given), " ".join(v for _, v in given), "at most one of --udp, --udp-out, --tcp"))
    option, text = given[0] if given else ("--udp", "127.0.0.1:0")
    host, port = _host_port(option, text)
    mode = LinkMode.CONNECT if option == "--udp-out" else LinkMode.LISTEN
    transport = Transport.TCP if option == "--tcp" else Transport.UDP
    if mode is LinkMode.CONNECT and port == 0:
        raise InputError(Problem(option, text, "the port the ground station listens on (1..65535)"))
    first = sysids[0] if sysids else 1
    if count is not None:
        if len(sysids) > 1:
            raise InputError(Problem("--count", count, "either --count or several --sysid, not both"))
        if first + count - 1 > 255:
            raise InputError(Problem("--count", count, f"sysids {first}..{first + count - 1} within 1..255"))
        ids = list(range(first, first + count))
    else:
        ids = list(dict.fromkeys(sysids)) or [1]
    rejection = None
    if reject:
        result_text, _, seq_text = reject.partition("@")
        try:
            result = parse_mission_result(result_text)
        except ValueError:
            raise InputError(Problem("--reject", reject, "a MAV_MISSION_RESULT name or number, e.g. NO_SPACE or INVALID_PARAM7@3")) from None
        if seq_text and not seq_text.isdigit():
            raise InputError(Problem("--reject", reject, "RESULT@SEQ with SEQ a whole number"))
        rejection = Rejection(result=result, seq=int(seq_text) if seq_text else None)
    key = parse_signing_key(signing_key) if signing_key is not None else None
    faults = LinkFaults(loss=loss, duplicate=dup, reorder=reorder, delay_s=delay_ms / 1000.0)
    if separate_ports and mode is LinkMode.CONNECT and len(ids) > 1:
        raise InputError(Problem("--separate-ports", True, "listen mode (--udp/--tcp); with --udp-out all vehicles send to one GCS port"))
    firmwares = [Firmware(firmware)] * len(ids)
    plan_homes: list = []
    if plans_path is not None:
        from mavplan.link.upload import load_plans

        plans = load_plans(plans_path)
        if count is not None or len(sysids) > 1:
            raise InputError(Problem("--plans", str(plans_path), "--plans alone (one vehicle per plan), without --count or several --sysid"))
        if mode is LinkMode.CONNECT and len(plans) > 1:
            raise InputError(Problem("--plans", str(plans_path), "listen mode (--udp/--tcp) for several vehicles"))
        ids = list(range(first, first + len(plans)))
        firmwares = [plan.firmware for plan in plans]
        plan_homes = [plan.home_lat_lon_alt for plan in plans]
        separate_ports = True
    flight = _mock_flight_options(fly, speedup, wind, homes, arm_delay, params, len(ids), firmwares[0])
    for i, home in enumerate(plan_homes):
        if home is not None and not homes:
            flight[i]["home"] = home
    if not math.isfinite(gps_alt_offset):
        raise InputError(Problem("--gps-alt-offset", gps_alt_offset, "a finite number of metres"))
    if lua_scripts and (not fly or len(lua_scripts) not in (1, len(ids))):
        raise InputError(Problem("--lua-script", ", ".join(map(str, lua_scripts)),
                                 f"with --fly, once for all vehicles or once per vehicle ({len(ids)})"))
    for i in range(len(ids)):
        if lua_scripts:
            flight[i]["lua_script"] = str(lua_scripts[i if len(lua_scripts) > 1 else 0])
    configs = [
        MockVehicleConfig(
            sysid=sysid, firmware=firmwares[i], host=host, gps_alt_offset_m=gps_alt_offset,
            port=(port + i if port and separate_ports else port), mode=mode, transport=transport,
            max_items=max_items, signing_key=key, faults_in=faults, faults_out=faults, seed=seed,
            reject=rejection, reboot_at=reboot_at, reboot_s=reboot_s, silent=silent, **flight[i],
        )
        for i, sysid in enumerate(ids)
    ]
    try:
        fleet = MockFleet(configs, share_port=not separate_ports, on_event=lambda line: click.echo(line))
    except OSError as exc:
        raise JobError(f"cannot open {option} {text}: {exc}") from None
    for vehicle in fleet.vehicles:
        where = "sends to" if mode is LinkMode.CONNECT else f"listens on {transport.value}"
        flying = f", flying at speed-up {speedup:g}" if fly else ""
        click.echo(
            f"mock vehicle sysid {vehicle.sysid} {vehicle.firmware.value} fixed wing {where} "
            f"{vehicle.url.split(':', 1)[1]}{flying}: connect a ground station with {vehicle.url}"
        )
    serve(fleet, duration)


# --------------------------------------------------------------------------- relay


@cli.command("relay")
@click.option("--vehicle", "vehicle_url", required=True, metavar="URL",
              help="The vehicle: tcp:HOST:PORT (SITL 5760), udpout:HOST:PORT (it listens) or udpin:HOST:PORT (it sends there).")
@click.option("--listen", "listen_url", default="udpin:127.0.0.1:14650", show_default=True, metavar="URL",
              help="The ground station's side: tcpin:HOST:PORT, udpin:HOST:PORT or udpout:HOST:PORT (it listens there).")
@click.option("--outage", "outages", metavar="FROM[,TO]", multiple=True,
              help="Silence the link both ways on the vehicle's clock: FROM boot:S, seq:N or release (+S/-S vehicle "
                   "seconds), TO one of those, +S or nothing (to the end); e.g. seq:5+20,+60. Repeat.")
@click.option("--release-seq", type=click.IntRange(min=0), default=None, help="The mission item a 'release' instant means (the plan's release item).")
@click.option("--delay", "delay_s", type=click.FloatRange(min=0.0), default=0.0, show_default=True, help="Latency added each way (wall s).")
@click.option("--name", default="vehicle", show_default=True, help="The name in the lines printed.")
@click.option("--duration", type=click.FloatRange(min=0.0), default=None, help="Stop after this many wall seconds [default: Ctrl-C].")
@click.option("--json", "json_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Write the outages as they happened (vehicle and wall seconds) to this file on exit.")
def relay_command(vehicle_url, listen_url, outages, release_seq, delay_s, name, duration, json_path) -> None:
    """A fault relay between `mavplan fly` and one vehicle: silences the link on a schedule of the vehicle's time."""
    import threading

    from mavplan.fileio import write_json
    from mavplan.link.relay import FaultRelay, parse_outage

    _interrupt_on_sigint_and_sigterm()

    schedule = [parse_outage(text) for text in outages]
    try:
        relay = FaultRelay(vehicle_url, listen_url, outages=schedule, delay_s=delay_s, release_seq=release_seq,
                           on_event=lambda line: click.echo(line), name=name)
    except OSError as exc:
        raise JobError(f"cannot open --listen {listen_url}: {exc}") from None
    click.echo(f"relay {name}: ground station connects with {relay.url}, vehicle {vehicle_url}, "
               f"{len(schedule)} outage(s), latency {delay_s:g} s")
    stop = threading.Event()
    with relay:
        try:
            stop.wait(duration)
        except KeyboardInterrupt:
            pass
    if json_path is not None:
        write_json(json_path, {"vehicle": vehicle_url, "outages": [r.to_json() for r in relay.records()]})


# --------------------------------------------------------------------------- report


@cli.command("report")
@click.argument("solution_path", metavar="SOLUTION", type=click.Path(path_type=Path))
@click.option("-o", "--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Directory of the PNG figures [default: the solution's directory / figures].")
@click.option("--firmware", type=click.Choice(["ardupilot", "px4"]), default=None,
              help="Firmware of the missions drawn over the path [default: the scenario's vehicle.firmware].")
@click.option("--no-missions", is_flag=True, help="Skip the mission-waypoints figure (no mission building).")
def report_command(solution_path: Path, out_dir: Path | None, firmware: str | None, no_missions: bool) -> None:
    """Draw the paper's figures of SOLUTION (solution.json or its directory) as PNG files."""
    from mavplan.report import write_figures
    from mavplan.solution import read_solution, scenario_of

    solution = read_solution(solution_path)
    scenario = scenario_of(solution, source=f"{solution_path}:scenario_document")
    home = solution_path if solution_path.is_dir() else solution_path.parent
    out_dir = out_dir if out_dir is not None else home / "figures"
    missions = None
    if not no_missions:
        from mavplan.mission.builder import build_vehicle_plans

        missions = build_vehicle_plans(solution, scenario, firmware)
    with _output_errors_as_job_errors():
        paths = write_figures(solution, scenario, out_dir, missions=missions)
    for path in paths:
        _console().print(f"  wrote {path}")
    _console().print(f"{len(paths)} figures in {out_dir}")


# --------------------------------------------------------------------------- sweep


@cli.command("sweep")
@click.argument("sweep_file", metavar="SWEEP.yaml", type=click.Path(dir_okay=False, path_type=Path))
@click.option("-o", "--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Directory of <name>.csv and <name>.png [default: out/sweeps/<name>/].")
@click.option("--scheduler", metavar="ADDRESS", default=None,
              help="Run on the Dask cluster whose scheduler is at ADDRESS (e.g. tcp://127.0.0.1:8786) "
                   "[default: a local cluster of worker processes].")
@click.option("--workers", type=click.IntRange(min=1), default=None,
              help="Worker processes of the local cluster [default: min(cores, points)].")
@click.option("--limit", type=click.IntRange(min=0), default=None,
              help="Run at most this many of the missing points now (the rest on the next run).")
@click.option("--retry-failed", is_flag=True, help="Run again the points whose CSV row records an error.")
@click.option("--fresh", is_flag=True, help="Ignore the existing CSV and run every point again (e.g. after an optimizer change).")
@click.option("--no-progress", is_flag=True, help="No progress bar.")
def sweep_command(sweep_file: Path, out_dir: Path | None, scheduler: str | None, workers: int | None,
                  limit: int | None, retry_failed: bool, fresh: bool, no_progress: bool) -> None:
    """Solve a grid of scenario variants in parallel; write one CSV and a throughput figure.

    Points already in the CSV are not run again.  Exit status 1 when a point failed
    (its error is in the CSV's error column), 2 for a bad sweep file.
    """
    _interrupt_on_sigint_and_sigterm()
    from mavplan.errors import Problem
    from mavplan.sweep import load_sweep, run_sweep

    if scheduler is not None and workers is not None:
        raise InputError(Problem("--workers", workers, "no --workers with --scheduler (the cluster has its own)"))
    spec = load_sweep(sweep_file)
    out_dir = out_dir if out_dir is not None else Path("out") / "sweeps" / spec.name
    _console().print(
        f"[bold]sweep {spec.name}[/bold]: {len(spec.points())} points "
        f"({len(spec.variants)} variants x {len(spec.points()) // len(spec.variants)} grid points), "
        f"base {spec.base_path}"
    )
    with _output_errors_as_job_errors():
        outcome = run_sweep(spec, out_dir, scheduler=scheduler, workers=workers, limit=limit,
                            retry_failed=retry_failed, fresh=fresh, progress=not no_progress)
    missing = outcome.total - len([p for p in spec.points() if p.point_id in outcome.rows])
    _console().print(
        f"{len(outcome.executed)} points run now, {outcome.already_done} already done, "
        f"{len(outcome.failed)} failed, {missing} not run yet"
    )
    _console().print(f"  results {outcome.csv_path}")
    _console().print(f"  figure  {outcome.figure_path}")
    for point_id in outcome.failed:
        row = outcome.rows[point_id]
        _err_console().print(f"  point {point_id} ({row['variant']}): {row['error']}", highlight=False, markup=False)
    if outcome.failed:
        raise JobError(f"{len(outcome.failed)} of {outcome.total} points failed (see the error column of {outcome.csv_path})")


def main() -> None:
    """Console-script entry point."""
    cli(prog_name="mavplan")
