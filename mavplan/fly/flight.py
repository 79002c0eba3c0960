"""``mavplan fly``: fly the whole fleet on the plan's clock.

Phases (each vehicle's state in brackets; see docs/fly.md):

1. connect: one :class:`~mavplan.link.client.Link` per URL, each vehicle found
   by its heartbeat [connected];
2. preflight, all vehicles at once (:mod:`mavplan.fly.preflight`); any
   failure stops here, nothing armed, exit 1 [preflight ok];
3. launch in the launch plan's order (:mod:`mavplan.fly.launch`): a vehicle is
   armed (retrying while refused, the refusal text shown) and switched to AUTO
   once the one before it is past its take-off and its climb-out route is
   clear [arming, takeoff, to hold, holding];
4. synchronized start (:mod:`mavplan.fly.sync`) once every vehicle holds
   [waiting release, lead-in];
5. the timed part with clock keeping (:mod:`mavplan.fly.clock`) [timed] up to
   T, then the mission's own end [done];
6. throughout: the safety watch (:mod:`mavplan.fly.safety`): a separation
   warning takes an avoidance step; below the hard minimum, on a silent link
   or Ctrl-C every vehicle is sent LOITER (or RTL) [aborted: MODE].
7. every wait of 1.-5. (heartbeat, boot, launch turn, arming, take-off, hold,
   start, release, end) is bounded and said on a
   :class:`~mavplan.fly.waits.WaitBoard`; a time-out is an alarm of 6.

Heights are judged in the mission's own frame (:mod:`mavplan.fly.vehicle`):
above each vehicle's home for the builder's relative-altitude missions.

Outputs in the output directory: ``<uav>.tlog`` per vehicle, ``flight.json``
and the figures (:mod:`mavplan.fly.figures`).
"""

from __future__ import annotations

import contextlib
import functools
import math
import re
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from mavplan.check import closest_approach, separation_note
from mavplan.errors import JobError
from mavplan.fly.analysis import evaluate_fleet
from mavplan.fly.ardupilot import L1_PERIOD_ADVICE_S
from mavplan.fly.clock import ClockKeeper, RatioEstimator, wind_triangle_airspeed
from mavplan.fly.firmware import Limits, autopilot_for
from mavplan.fly.launch import Airborne, LaunchPlan, plan_launch
from mavplan.fly.plan import FleetPlan
from mavplan.fly.preflight import PreflightResult, run_preflight
from mavplan.fly.record import TlogWriter, record_sent
from mavplan.fly.safety import (
    ACTIONS,
    CLIMBING,
    Alarm,
    Motion,
    SeparationWarning,
    SeparationWatch,
    estimate_motion,
    link_alarm,
)
from mavplan.fly.sync import (
    AUTHORITY_USED,
    HoldState,
    HoldTracker,
    PhaseKeeper,
    StartChoice,
    angle_of,
    choose_start,
    followed_t0,
    lead_in_window,
    paces_apart,
    silent_pace,
)
from mavplan.fly.vehicle import CommandFailed, FleetClock, Vehicle
from mavplan.fly.waits import Wait, WaitAborted, WaitBoard, Waiting, WaitTimeout
from mavplan.fly.wind import WindReading, WindWatch, wind_margin
from mavplan.link.client import Link, MissionClient, MissionError
from mavplan.link.connection import mavlink
from mavplan.link.verify import compare_plans
from mavplan.mission.builder import BuiltMission, build_vehicle_plans
from mavplan.mission.items import Firmware

#: Ground speeds the clock keeper may ask for, as fractions of the plan's v_min / v_max: room to catch
#: up (the airspeed stays inside the vehicle's and the scenario's airspeed limits in any case).
CATCH_UP_LOW, CATCH_UP_HIGH = 0.8, 1.2
#: The longest window (s) of the plan the clock keeper averages: (v_max - v_min) / the firmware adapter's
#: ``speed_change_m_s2`` (ArduPlane: 0.8 m/s^2; mavplan.fly.clock, ``smooth_s``)
SMOOTH_MAX_S = 20.0
#: How often (wall s) a launch held by its gate says what it waits for.
LAUNCH_SAY_EVERY_S = 10.0
#: The longest a launch waits (vehicle s, from its turn) for its climb-out to be clear before it goes anyway.
LAUNCH_GATE_MAX_BOOT_S = 120.0
#: The ArduPlane guidance parameter ``--tune-guidance`` sets for the flight (L1 period, s).
GUIDANCE_PARAMETER = "NAVL1_PERIOD"
#: States after which a vehicle is past its take-off (the separation watch covers it).
AIRBORNE = {"to hold", "holding", "waiting release", "lead-in", "timed", "done"}
#: Vehicle seconds recorded after a UAV leaves its last timed item before it is done: it leaves it
#: at the firmware's switch distance (PX4: NAV_ACC_RAD, 40 m) before the pass through q_N that its
#: arrival is measured at.
END_RECORD_S = 5.0
#: Wall seconds between the lines that say how the start is coming on (the start section, docs/fly.md).
START_REPORT_S = 10.0
#: Hold circles of slack the start may take beyond ``--start-circles`` before the flight gives up on it.
START_SLACK_CIRCLES = 2.0
#: Hold circles the start's choice keeps short of ``--start-circles`` when it can: a release sent late by a
#: loaded ground station must still come within the bound (mock campaign seed 2480: 3.03 and 3.07 circles)
START_MARGIN_CIRCLES = 0.2
#: The start is chosen on clocks that keep pace with each other: two vehicles whose paces changed by more
#: than this fraction apart over their clocks' window (:meth:`~mavplan.fly.vehicle.BootClock.pace_change`,
#: :func:`~mavplan.fly.sync.paces_apart`; a simulator still catching up with its speed-up beside one that
#: keeps it) would put the start's instant seconds apart on their clocks.  The start waits for that for at
#: most CLOCK_STEADY_WAIT_CIRCLES hold circles after the last UAV held (PX4 SIH at factor 4 beside an
#: ArduPlane SITL took 5.5); ``--start-circles`` count from the end of the wait.
CLOCK_STEADY_TOLERANCE = 0.05
CLOCK_STEADY_WAIT_CIRCLES = 6.0
#: Vehicle seconds out of AUTO on the way to the hold (a firmware failsafe) before the flight says so and stops.
LEFT_AUTO_S = 5.0
#: Vehicle seconds after the end of its schedule a UAV may stay out of contact before the fleet is made safe.
OUT_PAST_END_S = 60.0
#: States in which the wind is judged against the plan's margin (at the plan's height, before and during the timed part).
WIND_JUDGED = {"holding", "waiting release", "lead-in", "timed"}
#: Vehicle seconds a release may come after the instant the start chose for it before the wait gives up.
RELEASE_SLACK_S = 30.0
#: --timed-hold: the shortest timer (vehicle s) worth uploading; a release nearer than this is left to the ground.
TIMED_HOLD_MIN_S = 10.0
#: --timed-hold: how far (vehicle s) the timer's end may be from the release instant; uploads tried at most.
TIMED_HOLD_TOLERANCE_S = 1.0
TIMED_HOLD_UPLOADS = 4


@dataclass
class FlyOptions:
    """Options of ``mavplan fly`` (times in wall seconds unless named *_boot or said to be vehicle seconds).

    The waits' bounds (mavplan.fly.waits; defaults in docs/cli.md): ``heartbeat_timeout_s`` and
    ``boot_wait_s`` in wall seconds (before a vehicle's clock is known), the others in the vehicle's
    own seconds (a SITL at speed-up S gets them S times faster in wall time).
    """

    out_dir: Path
    on_abort: str = "loiter"
    signing_key: bytes | None = None
    clock_keeping: bool = True
    home_tolerance_m: float = 50.0
    link_timeout_s: float = 5.0
    heartbeat_timeout_s: float = 60.0
    boot_wait_s: float = 60.0
    arm_timeout_s: float = 180.0  # vehicle s: arming accepted (refusals retried and shown)
    launch_timeout_s: float = 900.0  # vehicle s per vehicle ahead in the launch order: this vehicle's launch turn
    takeoff_timeout_s: float = 240.0  # vehicle s: from AUTO until the mission's hold item is current
    hold_timeout_s: float = 300.0  # vehicle s: from the hold item until holding (on the circle and settled)
    end_timeout_s: float = 60.0  # vehicle s: from T until the last timed item is passed
    home_alt_warn_m: float = 10.0  # the preflight notes a home altitude this far (m) from the plan's
    home_alt_max_m: float = 100.0  # and refuses one farther
    separation_horizon_s: float = 8.0  # the separation watch's warning horizon (vehicle s; mavplan.fly.safety)
    abort_separation_m: float | None = None  # --abort-separation: the hard minimum (m); None: d_min / 2
    hold_settle_boot_s: float = 25.0
    live: bool = True
    figures: bool = True
    wind: tuple[float, float, float] | None = None  # SITL only: speed m/s, from deg, turbulence m/s
    max_wall_s: float = 3600.0
    #: --tune-guidance SECONDS: NAVL1_PERIOD (s) set on every ArduPlane before take-off, restored after the flight
    l1_period_s: float | None = None
    #: --tune-guidance auto (the default, when l1_period_s is None): an ArduPlane whose NAVL1_PERIOD is slower
    #: than L1_PERIOD_ADVICE_S flies with that period for the flight, restored after; False (off): left alone
    auto_guidance: bool = True
    #: --start-circles: every UAV is released within this many of the fleet's longest hold circle after the last
    #: one holds (the flight aborts when START_SLACK_CIRCLES more go by without the start)
    start_circles: float = 3.0
    #: --onboard-clock: the applet mavplan_clock.lua (put in each ArduPlane's scripts/ by the preflight, with its
    #: table) releases the hold and keeps the clock; the ground gives it t0 as a GPS instant and only watches
    onboard_clock: bool = False
    #: --timed-hold (PX4): once the start is chosen, each mission is uploaded again with its hold as a
    #: NAV_LOITER_TIME that ends at the UAV's release instant, so the release happens on board when the link is
    #: gone then; the ground still releases it when the link is up (the timer is the fallback)
    timed_hold: bool = False
    #: --on-link-loss: "continue" (a flying UAV out of contact flies on, each outage recorded) or "abort"
    #: (a link silent for link_timeout_s aborts the fleet, the behaviour before issue 17)
    on_link_loss: str = "continue"
    #: --reacquire-timeout: wall seconds the fleet waits, when it is made safe, for a vehicle out of contact
    reacquire_timeout_s: float = 300.0
    #: the vehicles' own link-loss failsafe: "refuse" one that ends the mission, "suspend" it for the flight
    #: (--link-loss-continue, restored after), "keep" it (--keep-link-failsafe)
    link_failsafe: str = "refuse"


@dataclass
class FlightResult:
    ok: bool
    reason: str
    states: dict[str, str]
    summary: dict = field(default_factory=dict)


class Flight:
    """One run of ``mavplan fly`` (see the module docstring)."""

    def __init__(self, fleet: FleetPlan, options: FlyOptions, console=None):
        self.fleet = fleet
        self.opt = options
        self.console = console
        self.autopilot = autopilot_for(fleet.firmware)  # the fleet default; each Vehicle has its own (mixed fleets)
        self.links: dict[str, Link] = {}
        self.vehicles: list[Vehicle] = []
        self.clients: dict[str, MissionClient] = {}
        self.tlogs: dict[str, TlogWriter] = {}
        self.keepers: dict[str, ClockKeeper] = {}
        self.trackers: dict[str, HoldTracker] = {}
        self.ratios: dict[str, RatioEstimator] = {}
        self.winds: dict[str, WindWatch] = {}
        self._wind_seen: dict[str, tuple[int, int]] = {}  # vehicle -> (samples, wind reports) fed to its WindWatch
        self.preflight: dict[str, PreflightResult] = {}
        self.limits: dict[str, Limits] = {}
        self.clock = FleetClock()
        self.release_boot: dict[str, float] = {}
        #: --timed-hold: vehicle -> what was set on board (flight.json "timed_hold"; :meth:`_set_timed_hold`)
        self.timed_holds: dict[str, dict] = {}
        self.start_choice: StartChoice | None = None
        self.phase_keepers: dict[str, PhaseKeeper] = {}
        self.holding_wall: dict[str, float] = {}  # vehicle -> local monotonic time it was declared holding
        #: vehicle -> its own boot time when the last UAV was declared holding
        self.last_hold_boot: dict[str, float] = {}
        #: vehicle -> its own boot time when every clock kept its pace after the last hold (CLOCK_STEADY_TOLERANCE);
        #: the start's bound counts from it
        self.steady_boot: dict[str, float] = {}
        self.clock_wait_s = 0.0  # vehicle s the start waited for steady clocks after the last hold
        self._clocks_waited = False
        self.start_info: dict[str, Any] = {}
        self._start_said = -math.inf
        self.nearest: dict[str, float] = {}
        self.min_separation: tuple[float, float] = (math.inf, math.nan)
        self.phase = "connecting"
        self.abort = threading.Event()
        self.alarm: Alarm | None = None
        self.launch_go: dict[str, threading.Event] = {}
        self.start_set = threading.Event()
        self.errors: dict[str, str] = {}
        self.tuned: dict[str, dict[str, float]] = {}  # vehicle -> {parameter: the user's value} to restore
        self.set_for_flight: dict[str, dict[str, float]] = {}  # vehicle -> {parameter: the value set for the flight}
        self.events: list[dict] = []
        #: each vehicle's outages: a link silent for link_timeout_s while it flies (see _watch_links)
        self.outages: dict[str, list[dict]] = {}
        self._outage_open: dict[str, dict] = {}
        self._threads: list[threading.Thread] = []
        self._order: list[Vehicle] = []
        self.board = WaitBoard(self.say, self.states_text, abort=self.abort)
        self.launch_plan: LaunchPlan | None = None
        hard = options.abort_separation_m if options.abort_separation_m is not None else fleet.d_min / 2.0
        self.watch = SeparationWatch(d_min=fleet.d_min, abort_m=hard, horizon_s=options.separation_horizon_s)
        self._gate_said: dict[str, tuple[str, float]] = {}  # vehicle -> (what its launch waited for, wall s said)
        self._gate_since: dict[str, float] = {}  # vehicle -> wall s its launch turn came

    # ------------------------------------------------------------------ helpers

    def say(self, text: str) -> None:
        self.events.append({"wall": time.time(), "text": text})
        if self.console is not None:
            self.console.print(text, markup=False, highlight=False)

    def _vehicle(self, name: str) -> Vehicle:
        return next(v for v in self.vehicles if v.name == name)

    def states_text(self) -> str:
        """Every vehicle's state, mode, arming and item, in one line (what a time-out names)."""
        return "; ".join(v.describe() for v in self.vehicles)

    def _vehicle_wait(self, v: Vehicle, what: str, bound_s: float, option: str | None, sees) -> Wait:
        """A wait of ``v`` bounded in its own seconds (wall seconds x its measured speed-up)."""
        return Wait(f"{v.name} {what}", bound_s, "vehicle", sees=sees, option=option, rate=lambda: self._pace(v))

    def _pace(self, v: Vehicle) -> float:
        """``v``'s vehicle seconds per wall second for its waits: as measured, or while it is out of contact
        (its clock not measured, Vehicle.clock_measured) at most the heard vehicles' (:func:`~mavplan.fly.sync.silent_pace`)."""
        if v.clock_measured():
            return v.clock.rate
        return silent_pace(v.clock.rate, [u.clock.rate for u in self.vehicles
                                          if u is not v and u.clock.ready and u.clock_measured()])

    # ------------------------------------------------------------------ connect + preflight

    def connect(self) -> None:
        self.opt.out_dir.mkdir(parents=True, exist_ok=True)
        for u in self.fleet.uavs:
            assert u.link is not None
            if u.link.url not in self.links:
                try:
                    self.links[u.link.url] = Link(u.link.url, signing_key=self.opt.signing_key)
                except OSError as exc:
                    raise JobError(f"{u.name}: cannot open {u.link.url}: {exc}") from None
        for u in self.fleet.uavs:
            assert u.link is not None
            link = self.links[u.link.url]
            client = MissionClient(link, target_system=u.link.sysid, target_component=u.link.compid)
            info = self._heartbeat(u.name, u.link.url, client)
            tlog = TlogWriter(self.opt.out_dir / f"{u.name}.tlog")
            self.tlogs[u.name] = tlog
            v = Vehicle(u, link, autopilot_for(u.mission.firmware), self.fleet.origin, sysid=info.system_id, compid=info.component_id, tlog=tlog)
            v.telemetry.autopilot, v.telemetry.vehicle_type = info.autopilot, info.vehicle_type
            self.vehicles.append(v)
            self.clients[u.name] = client
            self.say(f"{u.name}: {info.autopilot_name} system {info.system_id} on {u.link.url}")
        for url, link in self.links.items():
            record_sent(link, {v.sysid: self.tlogs[v.name] for v in self.vehicles if v.plan.link and v.plan.link.url == url})

    def _heartbeat(self, name: str, url: str, client: MissionClient):
        """The first heartbeat of UAV ``name`` (a wait of ``--heartbeat-timeout`` wall seconds); JobError without."""
        got: dict[str, Any] = {"seen": "no heartbeat yet"}
        slice_s = min(1.0, max(0.1, self.opt.heartbeat_timeout_s / 5))  # one listen; the wait ticks between them

        def heard() -> bool:
            try:
                got["info"] = client.wait_heartbeat(slice_s)
                return True
            except MissionError as exc:
                got["seen"] = str(exc).replace(f" within {slice_s:g} s", "")
                return False

        wait = Wait(f"{name}'s heartbeat on {url}", self.opt.heartbeat_timeout_s, "wall",
                    sees=lambda: got["seen"], option="--heartbeat-timeout")
        try:
            self.board.wait(wait, heard, poll_s=0.0)
        except WaitTimeout as exc:
            raise JobError(f"{name}: {exc}") from None
        return got["info"]

    def _rebuilt(self, v: Vehicle, options: dict[str, Any]) -> BuiltMission:
        """``v``'s mission built again from the plan with mission-builder ``options`` (the vehicle's parameters)."""
        fleet = self.fleet
        return build_vehicle_plans(fleet.solution, fleet.scenario, None, **options)[v.plan.index]

    def run_preflight(self) -> None:
        self.phase = "preflight"
        vs = self.fleet.scenario.vehicle  # type: ignore[attr-defined]

        def one(v: Vehicle) -> None:
            def rebuild(options: dict[str, float]) -> BuiltMission:
                return self._rebuilt(v, options)

            if self.opt.onboard_clock and v.plan.mission.firmware is not Firmware.ARDUPILOT:
                self.preflight[v.name] = PreflightResult(v.name, problems=[
                    f"--onboard-clock: {v.plan.mission.firmware.value} has no Lua scripting: the on-board clock keeper "
                    "runs on ArduPlane only (fly without --onboard-clock)"])
                return
            try:
                self.preflight[v.name] = run_preflight(v, self.clients[v.name], v.plan.mission, vs,
                                                       home_tolerance_m=self.opt.home_tolerance_m,
                                                       gps_wait_s=self.opt.boot_wait_s, boot_wait_s=self.opt.boot_wait_s,
                                                       rebuild=rebuild, board=self.board,
                                                       home_alt_warn_m=self.opt.home_alt_warn_m,
                                                       home_alt_max_m=self.opt.home_alt_max_m,
                                                       link_failsafe=self.opt.link_failsafe)
                if self.opt.onboard_clock and self.preflight[v.name].ok:
                    self._install_applet(v)
                if self.opt.timed_hold and v.autopilot.timed_hold_lag_s is None:
                    self.preflight[v.name].notes.append(
                        f"--timed-hold: {v.plan.mission.firmware.value} has no timed hold mavplan sets in flight: "
                        "released from the ground (on ArduPlane --onboard-clock releases on board)")
            except Exception as exc:  # a vehicle's failure is reported, never a traceback
                self.preflight[v.name] = PreflightResult(v.name, problems=[f"{type(exc).__name__}: {exc}"])

        threads = [threading.Thread(target=one, args=(v,), daemon=True) for v in self.vehicles]
        for th in threads:
            th.start()
        for th in threads:
            th.join()
        failed = []
        for v in self.vehicles:
            res = self.preflight[v.name]
            for note in res.notes:
                self.say(f"{v.name}: note: {note}")
            if res.ok and self.opt.l1_period_s is not None and GUIDANCE_PARAMETER not in res.parameters:
                res.problems.append(f"--tune-guidance: {GUIDANCE_PARAMETER} could not be read (ArduPlane only)")
            if res.ok:
                assert res.limits is not None
                self.limits[v.name] = res.limits
                self.winds[v.name] = self._wind_watch(res.limits)
                v.set_state("preflight ok")
                self.say(f"{v.name}: preflight ok (home {res.home_offset_m:.1f} m from the plan's, altitude "
                         f"{res.home_alt_offset_m:+.1f} m; heights judged {v.height_frame}; "
                         f"upload verified after {res.upload_attempts} attempt(s))")
            else:
                v.set_state("preflight failed")
                failed += [f"{v.name}: {p}" for p in res.problems]
        if failed:
            raise JobError("preflight failed, nothing armed: " + "; ".join(failed))
        # a plan without vehicle.separation_margin and close to d_min: say so
        close = separation_note(closest_approach(np.array([u.trajectory for u in self.fleet.uavs]),
                                                 [u.name for u in self.fleet.uavs], self.fleet.d_min,
                                                 self.fleet.scenario.vehicle.separation_margin))  # type: ignore[attr-defined]
        if close is not None:
            self.say(f"note: {close}")
        if self.opt.on_link_loss == "continue":
            self.say("on a link loss a UAV flies on, out of contact: its separation from the others rests on every UAV "
                     "keeping the plan's clock (the plan keeps d_min); --on-link-loss abort aborts the fleet instead")

    # ------------------------------------------------------------------ wind

    def _wind_watch(self, lim: Limits) -> WindWatch:
        """The wind watch of a vehicle with airspeed limits ``lim``: the plan's margin (mavplan.fly.wind)."""
        sc: Any = self.fleet.scenario
        ratio = float(sc.vehicle.groundspeed_ratio)
        margin = wind_margin(sc.limits.v_min, sc.limits.v_max, lim.airspeed_min, lim.airspeed_max, ratio)
        return WindWatch(margin, float(getattr(sc.vehicle, "wind_max", 0.0)), ratio)

    def _watch_wind(self) -> None:
        """Feed each vehicle's new reports to its wind watch; say when the wind first exceeds the plan's margin."""
        for v in self.vehicles:
            watch = self.winds.get(v.name)
            if watch is None:
                continue
            n_samples, n_reports = self._wind_seen.get(v.name, (0, 0))
            samples, reports = v.samples[n_samples:], v.wind_reports[n_reports:]
            self._wind_seen[v.name] = (n_samples + len(samples), n_reports + len(reports))
            if v.state not in WIND_JUDGED:
                continue
            watch.arm()
            for boot_s, east, north, source in reports:
                self._wind_said(v, watch, watch.add_firmware(boot_s, east, north, source))
            for smp in samples:
                self._wind_said(v, watch, watch.add_position(smp.boot_s, float(smp.vel_enu[0]), float(smp.vel_enu[1]),
                                                             smp.airspeed, smp.heading_deg))

    def _wind_said(self, v: Vehicle, watch: WindWatch, reading: WindReading | None) -> None:
        if reading is None:
            return
        plan = (f"vehicle.wind_max {watch.wind_max_m_s:g} m/s" if watch.wind_max_m_s > 0
                else "planned without vehicle.wind_max")
        text = (f"{v.name}: WIND {reading.speed_m_s:.1f} m/s from {reading.from_deg:.0f} deg ({reading.source}, "
                f"{watch.window_s:g}-s average, while {v.state}) exceeds the plan's wind margin {watch.margin_m_s:.1f} m/s "
                f"({plan}): its slow slots with a tailwind or fast ones into a headwind need airspeeds beyond "
                f"the vehicle's limits, so the plan's clock may not hold; plan with vehicle.wind_max "
                f">= {math.ceil(reading.speed_m_s):d} to fly in this wind")
        v.log("wind", text)
        self.say(text)

    # ------------------------------------------------------------------ per-vehicle pilot

    def _wait(self, wait: Wait, done) -> None:
        """Wait on the board (a line at the start and every 10 s; WaitTimeout past the bound)."""
        try:
            self.board.wait(wait, done)
        except WaitAborted:
            raise _Aborted() from None

    def _record_end(self, v: Vehicle, from_boot_s: float) -> None:
        """Keep recording ``END_RECORD_S`` of the vehicle's time after ``from_boot_s`` before the flight is judged."""
        wait = self._vehicle_wait(v, "recording the end", END_RECORD_S + 5.0 * max(v.clock.rate, 1.0), None,
                                  lambda: f"{v.samples[-1].boot_s - from_boot_s:.1f} of {END_RECORD_S:g} s recorded")
        wait.announce = False  # 5 wall seconds more than the record
        with contextlib.suppress(WaitTimeout, _Aborted):  # a short record is judged as it is
            self._wait(wait, lambda: v.samples[-1].boot_s >= from_boot_s + END_RECORD_S)

    def _arm(self, v: Vehicle) -> None:
        v.set_state("arming")
        seen: dict[str, Any] = {"shown": "", "tries": 0}

        def sees() -> str:
            refused = f", refused: {seen['shown']}" if seen["shown"] else (", refused without a reason" if seen["tries"] else "")
            return f"{'armed' if v.telemetry.armed else 'disarmed'} in {v.telemetry.mode}{refused} ({seen['tries']} tries)"

        waiting = self.board.open(self._vehicle_wait(v, "armed", self.opt.arm_timeout_s, "--arm-timeout", sees))
        try:
            while not v.telemetry.armed:
                waiting.tick()
                seen["tries"] += 1
                result = v.command(v.autopilot.arm(), timeout_s=2.0, retries=1)
                if result == mavlink.MAV_RESULT_ACCEPTED:
                    echo = self._vehicle_wait(v, "armed in its heartbeat", 5.0 * max(v.clock.rate, 1.0), None, sees)
                    echo.announce = False  # 5 wall seconds
                    self._wait(echo, lambda: v.telemetry.armed)
                    break
                texts = [t for t in list(v.status_texts) if "arm" in t.lower()]
                if texts and texts[-1] != seen["shown"]:
                    seen["shown"] = texts[-1]
                    self.say(f"{v.name}: arming refused: {seen['shown']} (retrying)")
                time.sleep(1.0)
        except WaitAborted:
            raise _Aborted() from None
        finally:
            waiting.close()
        self.say(f"{v.name}: armed")

    def _mode(self, v: Vehicle, mode: str, attempts: int = 5) -> None:
        """Switch ``v`` to ``mode``: done when its HEARTBEAT reports the mode (a lost COMMAND_ACK is not a failure:
        the campaign saw vehicles already in LOITER called "abort failed" for want of an ACK)."""
        last: Exception | None = None
        for _ in range(attempts):
            if v.telemetry.mode == mode:
                return
            try:
                v.command(v.autopilot.set_mode(mode), timeout_s=2.0, retries=2)
            except CommandFailed as exc:
                last = exc
            t_end = time.monotonic() + 3.0
            while time.monotonic() < t_end:
                if v.telemetry.mode == mode:
                    return
                time.sleep(0.05)
        why = f" ({last})" if last is not None else ""
        raise CommandFailed(f"{v.name}: mode {mode} not reported after {attempts} requests (mode {v.telemetry.mode}){why}")

    def _pilot(self, v: Vehicle) -> None:
        try:
            self._fly(v)
        except (_Aborted, WaitAborted):
            pass
        except (CommandFailed, MissionError, WaitTimeout) as exc:
            self.errors[v.name] = str(exc)
            self.trigger(Alarm(str(exc), (v.name,)))
        except Exception as exc:  # pragma: no cover - reported, and the fleet is made safe
            self.errors[v.name] = f"{type(exc).__name__}: {exc}"
            self.trigger(Alarm(f"{v.name}: internal error {type(exc).__name__}: {exc}", (v.name,)))

    def _fly(self, v: Vehicle) -> None:
        m = v.plan.mission
        rel = m.release
        ahead = max(1, next((k for k, o in enumerate(self._order) if o is v), 0))  # vehicles launching before it
        self._wait(self._vehicle_wait(v, "launch turn", ahead * self.opt.launch_timeout_s, "--launch-timeout x "
                                      f"{ahead} ahead", lambda: self._launch_sees(v)), self.launch_go[v.name].is_set)
        if self.opt.wind is not None:
            spd, frm, turb = self.opt.wind
            for name, value in (("SIM_WIND_SPD", spd), ("SIM_WIND_DIR", frm), ("SIM_WIND_TURB", turb)):
                if not v.set_parameter(name, value):
                    raise CommandFailed(f"{v.name}: {name} could not be set (not a simulator?)")
        period, why = self._guidance_for(v)
        if period is not None:
            self._set_for_flight(v, GUIDANCE_PARAMETER, period, said=f" s for this flight ({why})")
        for name, value in self.preflight[v.name].for_flight.items():  # --link-loss-continue
            self._set_for_flight(v, name, value, failed=" (--link-loss-continue)",
                                 said=" for this flight: a link loss does not end its mission (--link-loss-continue)")
        for fp in v.autopilot.flight_parameters(self.preflight[v.name].parameters, m):  # PX4: heights (mavplan.fly.px4)
            self._set_for_flight(v, fp.name, fp.value, said=f" for this flight ({fp.why})")
        if self.opt.onboard_clock:
            self._enable_applet(v)
        self._arm(v)
        self._mode(v, "AUTO")
        v.set_state("takeoff")
        self.say(f"{v.name}: AUTO, taking off")
        def climb_sees() -> str:
            t = v.telemetry
            height = f"{t.enu[2]:.0f} m" if t.enu is not None else "no position"
            return (f"item {t.seq} of hold item {rel.hold_seq}, {t.mode}, height {height} "
                    f"(hold {float(rel.hold_centre_enu[2]):.0f} m)")

        self._wait(self._vehicle_wait(v, "past its take-off to the hold item", self.opt.takeoff_timeout_s,
                                      "--takeoff-timeout", climb_sees),
                   lambda: (v.telemetry.seq or 0) >= rel.hold_seq)
        v.set_state("to hold")
        tracker = HoldTracker(rel.hold_centre_enu)
        self.trackers[v.name] = tracker
        ratio = RatioEstimator(tau_s=10.0)
        self.ratios[v.name] = ratio
        n_seen = len(v.samples)
        settled_since: float | None = None
        alt = float(rel.hold_centre_enu[2])

        def hold_sees() -> str:
            s = v.samples[-1] if v.samples else None
            if s is None:
                return "no position"
            r = float(np.linalg.norm((s.enu - rel.hold_centre_enu)[:2]))
            on = 0.0 if settled_since is None else s.boot_s - settled_since
            return (f"r {r:.0f} m (hold {rel.hold_radius_m:.0f} m, +-{0.35 * rel.hold_radius_m:.0f}), height "
                    f"{s.enu[2]:.0f} m (hold {alt:.0f} m, +-10, {v.height_frame}), "
                    f"on the circle {on:.0f} of {self.opt.hold_settle_boot_s:g} s, {v.telemetry.mode}")

        left_auto_since: float | None = None

        waiting = self.board.open(self._vehicle_wait(v, "holding", self.opt.hold_timeout_s, "--hold-timeout", hold_sees))
        while True:
            try:
                waiting.tick()
            except WaitAborted:
                raise _Aborted() from None
            if len(v.samples) == n_seen:
                time.sleep(0.02)
                continue
            for s in v.samples[n_seen:]:
                r = float(np.linalg.norm((s.enu - rel.hold_centre_enu)[:2]))
                near = abs(r - rel.hold_radius_m) < 0.35 * rel.hold_radius_m and abs(s.enu[2] - alt) < 10.0
                if near:
                    tracker.add(s.boot_s, s.enu, s.airspeed)
                    ratio.add(s.boot_s, float(np.linalg.norm(s.vel_enu)), s.airspeed)
                    settled_since = s.boot_s if settled_since is None else settled_since
                else:
                    settled_since = None
                    tracker = HoldTracker(rel.hold_centre_enu)
                    self.trackers[v.name] = tracker
            n_seen = len(v.samples)
            # a firmware failsafe on the way (PX4's geofence: Hold) never reaches the hold: said at once
            now_boot = v.samples[-1].boot_s
            ours = v.name in self.watch.loitering()  # our own LOITER_HERE (a separation warning)
            left_auto_since = None if v.telemetry.mode == "AUTO" or ours else (left_auto_since or now_boot)
            if left_auto_since is not None and now_boot - left_auto_since >= LEFT_AUTO_S:
                # why, in the texts around the mode change: a firmware says it just before its heartbeat
                # shows the new mode, which may be seconds before this loop saw it on a busy machine
                changed = v.telemetry.mode_since_boot_s
                since = (left_auto_since if changed is None else min(changed, left_auto_since)) - LEFT_AUTO_S
                said = "; ".join(e.text for e in v.events if e.kind == "statustext" and (e.boot_s or 0.0) >= since)
                raise CommandFailed(f"{v.name} left AUTO for {v.telemetry.mode} on its way to the hold, "
                                    f"{now_boot - left_auto_since:.0f} s ago (vehicle time), without a command from "
                                    f"mavplan; the vehicle said: {said or 'nothing'}")
            if settled_since is not None and v.samples[-1].boot_s - settled_since >= self.opt.hold_settle_boot_s:
                break
        waiting.close()
        v.set_state("holding")
        self.holding_wall[v.name] = time.monotonic()
        if len(self.holding_wall) == len(self.vehicles):  # the last one: every clock's reading of this moment
            self.last_hold_boot = {u.name: u.now_boot_s() for u in self.vehicles}
        self.say(f"{v.name}: holding (radius {tracker.radius:.0f} m, {2 * math.pi / abs(tracker.omega):.1f} s per circle, "
                 f"ground/air speed ratio {ratio.value:.3f})")
        while not self.start_set.is_set():
            if self.abort.is_set():
                raise _Aborted()
            for s in v.samples[n_seen:]:
                tracker.add(s.boot_s, s.enu, s.airspeed)
                ratio.add(s.boot_s, float(np.linalg.norm(s.vel_enu)), s.airspeed)
            n_seen = len(v.samples)
            time.sleep(0.02)
        v.set_state("waiting release")
        if self.opt.timed_hold:
            self._set_timed_hold(v)
        if self.opt.onboard_clock:
            self._give_t0(v, self.start_choice.release_boot[v.name] if self.start_choice else v.now_boot_s())
        n_seen = self._align(v, tracker, ratio, n_seen)
        if self.opt.onboard_clock:
            n_before = len(v.samples)
            self._wait_onboard_release(v)
            self.release_boot[v.name] = v.now_boot_s()
            v.set_state("lead-in")
            self._keep_clock(v, n_before)
            return
        client = self.clients[v.name]
        n_before = len(v.samples)
        if self.abort.is_set():  # made safe while the release came due
            raise _Aborted()
        if v.name in self.timed_holds and self._out_of_contact(v):
            self._wait_timed_release(v)
            v.set_state("lead-in")
            self._keep_clock(v, n_before)
            return
        held = self.timed_holds.get(v.name)
        if held is not None and (v.telemetry.seq or 0) > rel.hold_seq:  # the timer came first: nothing to send
            held["released_by"] = "timer, seen"
            self.release_boot[v.name] = v.now_boot_s()
            v.log("command", f"released on board by the timed hold: current item {v.telemetry.seq}")
            v.set_state("lead-in")
            self._keep_clock(v, n_before)
            return
        try:
            client.set_current(rel.release_seq)
            self.release_boot[v.name] = v.now_boot_s()
            if held is not None:
                held["released_by"] = "ground"
            v.log("command", f"release: current item {rel.release_seq} via {client.set_current_via}")
        except MissionError as exc:
            if not self._out_of_contact(v):
                raise
            self.say(f"{v.name}: release not confirmed ({exc}): out of contact; sent again once it is heard")
        if self.abort.is_set():
            # the fleet was made safe while the release went out (a new current item leaves LOITER as it is):
            # its state stays the abort's, not "lead-in" (PX4 SIH x3 ended "uav1: lead-in" in an aborted flight)
            raise _Aborted()
        v.set_state("lead-in")
        self._keep_clock(v, n_before)

    def _align(self, v: Vehicle, tracker: HoldTracker, ratio: RatioEstimator, n_seen: int) -> int:
        """Fly ``v``'s hold airspeed by its PhaseKeeper until its release is due (mavplan.fly.sync); the samples seen.

        The release is sent a little early: the command's trip and the firmware's reaction (vehicle seconds;
        released before the tangent point it only keeps turning a little longer, after it it must turn back).
        Bounded by the fleet's start time-out (:meth:`_start_overdue`).
        """
        keeper = self.phase_keepers[v.name]
        latency_boot = 1.0 + 0.15 * v.clock.rate
        while True:
            if self.abort.is_set():
                raise _Aborted()
            if (self.opt.onboard_clock or v.name in self.timed_holds) and self._out_of_contact(v):
                return n_seen  # out of reach: its applet or timed hold releases on board at its instant
            new = v.samples[n_seen:]
            n_seen += len(new)
            for s in new:
                tracker.add(s.boot_s, s.enu, s.airspeed)
                ratio.add(s.boot_s, float(np.linalg.norm(s.vel_enu)), s.airspeed)
            latest = tracker.latest()
            if not new or latest is None:
                time.sleep(0.02)
                continue
            b, angle = latest
            air = new[-1].airspeed
            # the report's age from its arrival, not from the clock fit: a simulator slowing down (PX4 SIH
            # 10x -> 4x in a mock, 2.9 -> 1.0 on a loaded machine) bends its clock under the fit's line until
            # the fit catches up, and now - b read off a 20-s fit released a UAV 13.5 s early
            age_boot = max(0.0, time.monotonic() - new[-1].wall) * v.clock.rate
            if keeper.release_due(b, angle, air, latency_boot + age_boot):
                return n_seen
            cmd = keeper.update(b, angle, air)
            if cmd is not None:
                v.change_airspeed(cmd)

    def _install_applet(self, v: Vehicle) -> None:
        """--onboard-clock preflight (PX4 is refused before it): the applet and ``v``'s table put by MAVFTP, verified, scripting
        restarted and the applet heard ready (mavplan.fly.onboard.install); a refusal is a preflight problem."""
        from mavplan.fly.onboard.install import InstallRefused, install_applet
        from mavplan.fly.onboard.table import table_text
        from mavplan.link.ftp import FtpError
        from mavplan.link.params import ParamError

        res = self.preflight[v.name]
        try:
            done = install_applet(v.link, v.sysid, v.compid, v.name, table_text(self.fleet, v.plan), say=self.say)
        except (InstallRefused, FtpError, ParamError) as exc:
            res.problems.append(str(exc).removeprefix(f"{v.name}: "))
            return
        self.say(done.said())

    def _enable_applet(self, v: Vehicle) -> None:
        """--onboard-clock: the applet must be running (its MVP_ parameters exist); MVP_ENABLE 1, MVP_MODE 1 (lead)."""
        from mavplan.fly.onboard.table import APPLET_PARAMETERS

        found = v.read_parameters(list(APPLET_PARAMETERS))
        missing = [n for n in APPLET_PARAMETERS if n not in found]
        if missing:
            raise CommandFailed(f"{v.name}: --onboard-clock: no on-board clock keeper ({', '.join(missing)} unknown) "
                                "although the preflight put it and heard it ready: has scripting been restarted "
                                "since? (docs/onboard.md)")
        # every parameter the flight writes goes back: MVP_ENABLE / MVP_MODE here, t0 and release in _give_t0
        self.tuned.setdefault(v.name, {}).update({n: found[n] for n in ("MVP_ENABLE", "MVP_MODE", "MVP_T0_WK", "MVP_T0_S",
                                                                        "MVP_T0_MS", "MVP_REL_S") if n in found})
        for name, value in (("MVP_ENABLE", 1.0), ("MVP_MODE", 1.0)):
            if not v.set_parameter(name, value):
                raise CommandFailed(f"{v.name}: {name} could not be set to {value:g}")
            self.set_for_flight.setdefault(v.name, {})[name] = value
        self.say(f"{v.name}: on-board clock keeper leads (MVP_MODE 1): it releases the hold and keeps the clock; "
                 "the ground watches")

    def _give_t0(self, v: Vehicle, release_boot: float) -> None:
        """--onboard-clock: give the applet t0 as a GPS instant and its release instant (vehicle s after boot)."""
        from mavplan.fly.onboard.table import t0_parameters

        t0_boot = self.clock.t0_boot[v.name]
        offset = v.telemetry.unix_minus_boot_s
        if offset is None:
            raise CommandFailed(f"{v.name}: --onboard-clock: no SYSTEM_TIME with a GPS time heard: t0 cannot be given "
                                "as a GPS instant")
        params = {**t0_parameters(t0_boot + offset), "MVP_REL_S": release_boot - t0_boot}
        # MVP_T0_WK 0 first and last its value: the applet (t0 unknown while MVP_T0_WK is 0) never reads half a t0
        order = [("MVP_T0_WK", 0.0)] + [(n, params[n]) for n in ("MVP_REL_S", "MVP_T0_MS", "MVP_T0_S", "MVP_T0_WK")]
        for name, value in order:
            if not v.set_parameter(name, value):
                raise CommandFailed(f"{v.name}: {name} could not be set to {value:g}")
        self.say(f"{v.name}: t0 GPS week {params['MVP_T0_WK']:.0f} {params['MVP_T0_S']:.0f}.{params['MVP_T0_MS']:03.0f} s, "
                 f"release {params['MVP_REL_S']:.1f} s, on board")

    def _wait_onboard_release(self, v: Vehicle) -> None:
        """--onboard-clock: the ground's phase control is done; wait (bounded: two hold circles) for the applet's release."""
        t0_boot = self.clock.t0_boot[v.name]
        planned = self.start_choice.release_boot[v.name] if self.start_choice is not None else t0_boot
        if self._wait_release_on_board(v, "the applet's release", planned, bound_from=t0_boot):
            v.log("command", f"released on board: current item {v.telemetry.seq}")
        else:
            self.say(f"{v.name}: out of contact at its release: its applet releases on board at {planned:.1f} s "
                     "(vehicle time); the ground hears it again when the link is back")

    def _wait_release_on_board(self, v: Vehicle, what: str, planned_boot: float, *, bound_from: float) -> bool:
        """Wait (bounded: until ``bound_from`` plus two hold circles) for a release made on board; True when seen.

        A vehicle out of contact past ``planned_boot`` (its vehicle seconds) counts as released (the link may be
        jammed at the release): False then.
        """
        rel = v.plan.mission.release
        period = 2 * math.pi / max(abs(self.trackers[v.name].omega), 1e-3)
        bound = max(0.0, bound_from - v.now_boot_s()) + 2 * period
        unseen = lambda: self._out_of_contact(v) and v.now_boot_s() >= planned_boot  # noqa: E731
        self._wait(self._vehicle_wait(v, f"{what} (the mission item after the hold)", bound, None,
                                      lambda: f"current item {v.telemetry.seq}, hold item {rel.hold_seq}"),
                   lambda: (v.telemetry.seq or 0) > rel.hold_seq or unseen())
        return (v.telemetry.seq or 0) > rel.hold_seq

    def _set_timed_hold(self, v: Vehicle) -> None:
        """--timed-hold: upload ``v``'s mission again with its hold ending on board at its release instant.

        The firmware's timer starts :attr:`~mavplan.fly.firmware.Autopilot.timed_hold_lag_s` after the
        upload's ack, so the timer's length is the release instant less the ack's (the upload's time, guessed
        at 0.1 s of wall time, then as the last upload took) less that lag.  An upload whose timer would end
        more than TIMED_HOLD_TOLERANCE_S off the release instant is sent again (up to TIMED_HOLD_UPLOADS in
        all); when none lands, the plain hold is put back and the ground releases ``v`` as without the
        option.  Every upload is read back and compared.
        """
        rel = v.plan.mission.release
        if self.start_choice is None or v.name not in self.start_choice.release_boot:
            return
        planned = float(self.start_choice.release_boot[v.name])
        lag = float(v.autopilot.timed_hold_lag_s or 0.0)
        client = self.clients[v.name]
        base = list(v.plan.mission.plan.mission)
        firmware_id = v.plan.mission.firmware.mav_autopilot
        upload_boot = 0.1 * v.clock.rate  # a first guess: a mission on a local link takes about 0.1 s of wall time
        tried: list[str] = []
        try:
            for _attempt in range(TIMED_HOLD_UPLOADS):
                duration = planned - (v.now_boot_s() + upload_boot + lag)
                if duration < TIMED_HOLD_MIN_S:
                    tried.append(f"release {planned - v.now_boot_s():.0f} s away, under {TIMED_HOLD_MIN_S:g} s of timer")
                    break
                items = v.autopilot.timed_hold_mission(base, rel.hold_seq, duration)
                sent_boot = v.now_boot_s()
                report = client.upload(items)
                ack_boot = v.clock.boot_at(report.acked_wall) if report.acked_wall is not None else v.now_boot_s()
                upload_boot = max(0.0, ack_boot - sent_boot)
                end = ack_boot + lag + duration
                if abs(end - planned) > TIMED_HOLD_TOLERANCE_S:
                    tried.append(f"upload took {upload_boot:.1f} s, timer {end - planned:+.1f} s off")
                    continue
                problems = compare_plans(items, client.download(), firmware_id)
                if problems:
                    tried.append(f"read back: {'; '.join(problems[:3])}")
                    break
                self.timed_holds[v.name] = {
                    "hold_seq": rel.hold_seq, "duration_s": round(duration, 3), "sent_boot_s": round(sent_boot, 3),
                    "ack_boot_s": round(ack_boot, 3), "lag_s": lag, "expected_release_boot_s": round(end, 3),
                    "planned_release_boot_s": round(planned, 3), "uploads": len(tried) + 1, "released_by": None}
                v.log("command", f"timed hold: item {rel.hold_seq} NAV_LOITER_TIME {duration:.1f} s, uploaded and read back")
                self.say(f"{v.name}: timed hold set: item {rel.hold_seq} ends on board at {end:.1f} s (vehicle time, "
                         f"{end - planned:+.1f} s from its release instant) if the link is gone then")
                return
            if tried and any("timer" in t or "read back" in t for t in tried):
                self._put_back_hold(v, base)
        except MissionError as exc:
            tried.append(str(exc))
            with contextlib.suppress(MissionError):
                self._put_back_hold(v, base)
        self.say(f"{v.name}: timed hold NOT set ({'; '.join(tried)}): the ground releases it")

    def _put_back_hold(self, v: Vehicle, base: list) -> None:
        """The plan's own mission again, its unlimited hold marked current (no timer on board)."""
        items = [replace(it, current=int(it.seq == v.plan.mission.release.hold_seq)) for it in base]
        self.clients[v.name].upload(items)
        v.log("command", "timed hold taken back: the plan's hold uploaded again")

    def _wait_timed_release(self, v: Vehicle) -> None:
        """--timed-hold, out of contact at the release: the timer releases ``v``; wait (bounded) to see it or its instant."""
        held = self.timed_holds[v.name]
        end = float(held["expected_release_boot_s"])
        self.say(f"{v.name}: out of contact at its release: its timed hold releases it on board at {end:.1f} s "
                 "(vehicle time); the ground hears it again when the link is back")
        if self._wait_release_on_board(v, "the timed hold's release", end, bound_from=end):
            held["released_by"] = "timer, seen"
            v.log("command", f"released on board by the timed hold: current item {v.telemetry.seq}")
            self.release_boot[v.name] = v.now_boot_s()
        else:
            held["released_by"] = "timer, unseen"
            self.release_boot[v.name] = end

    def _keep_clock(self, v: Vehicle, n_before: int) -> None:
        m = v.plan.mission
        rel = m.release
        lim = self.limits[v.name]
        sc = self.fleet.scenario.limits  # type: ignore[attr-defined]
        rate = v.autopilot.speed_change_m_s2
        smooth_s = 0.0 if not rate else min(SMOOTH_MAX_S, max(0.0, (sc.v_max - sc.v_min) / rate))
        keeper = ClockKeeper(v.plan, airspeed_min=lim.airspeed_min, airspeed_max=lim.airspeed_max,
                             v_min=CATCH_UP_LOW * sc.v_min, v_max=CATCH_UP_HIGH * sc.v_max, ratio=self.ratios[v.name],
                             lead_s=v.autopilot.command_lead_s, smooth_s=smooth_s, end_feedforward=v.autopilot.end_feedforward,
                             still_ratio=float(self.fleet.scenario.vehicle.groundspeed_ratio)  # type: ignore[attr-defined]
                             if v.autopilot.airspeed_from_wind else None)
        watch = self.winds.get(v.name)
        self.keepers[v.name] = keeper
        t0 = self.clock.t0_boot[v.name]
        last_timed = m.timed_seqs[-1]
        # the first position after the release: a link lost here is an outage (--on-link-loss continue)
        # (continue: bounded by the end of its schedule + OUT_PAST_END_S, as any outage in flight)
        if self.opt.on_link_loss == "abort":
            first = Wait(f"{v.name} position after the release", 10.0, "wall", option=None,
                         sees=lambda: f"silent for {v.silent_for_s():.1f} s", announce=False)
        else:
            to_end = max(10.0, t0 + v.plan.horizon_s + OUT_PAST_END_S - v.now_boot_s())
            first = Wait(f"{v.name} position after the release", to_end, "vehicle", option=None,
                         sees=lambda: f"silent for {v.silent_for_s():.1f} s", announce=False, rate=lambda: self._pace(v))
        self._wait(first, lambda: len(v.samples) > n_before)
        s0 = v.samples[-1]
        keeper.set_lead_in(s0.boot_s - t0, keeper.remaining_lead_in_m(s0.enu, past_a=False))
        n_seen = len(v.samples)
        handed_over = False
        retry_release_at = time.monotonic() + 5.0
        T = v.plan.horizon_s
        end: Waiting | None = None  # open from T on: the last timed item is passed within --end-timeout
        while True:
            if self.abort.is_set():
                raise _Aborted()
            if end is not None:
                try:
                    end.tick()
                except WaitAborted:
                    raise _Aborted() from None
            if len(v.samples) == n_seen:
                time.sleep(0.02)
                continue
            s = v.samples[-1]
            n_seen = len(v.samples)
            if not self.opt.onboard_clock and (s.seq or 0) < rel.release_seq and time.monotonic() >= retry_release_at:
                retry_release_at = time.monotonic() + 5.0  # the release was lost in an outage: again, said
                with contextlib.suppress(MissionError):
                    self.clients[v.name].set_current(rel.release_seq)
                    self.say(f"{v.name}: released late, after its outage (item {rel.release_seq})")
            if self.start_choice is not None and time.monotonic() < self.start_choice.wall and not self.opt.onboard_clock:
                # until the start, follow the start's wall instant as the vehicles' clocks drift apart
                # (mavplan.fly.sync.followed_t0); fixed from t0 on
                t0 = self._followed_t0(v)
                self.clock.t0_boot[v.name] = t0
            t = s.boot_s - t0
            past_a = (s.seq if s.seq is not None else 0) > rel.release_seq
            ground = float(np.linalg.norm(s.vel_enu))
            if t >= 0 and v.state == "lead-in":
                v.set_state("timed")
            if watch is not None:
                keeper.wind_ne = watch.estimate_ne
            if not self.opt.onboard_clock and (self.opt.clock_keeping or t < 0):
                cmd = keeper.update(s.boot_s, t, s.enu, ground, s.airspeed, past_a=past_a, ground_velocity=s.vel_enu)
                if cmd is not None:
                    v.change_airspeed(cmd)
            else:
                keeper.ratio.add(s.boot_s, ground, s.airspeed)
                keeper.measure(t, s.enu, past_a=past_a)
                if not handed_over and not self.opt.onboard_clock:  # missions alone: the mission's first speed
                    v.change_airspeed(float(m.speed.commands[0].airspeed_m_s))
                    handed_over = True
            if t >= T and (s.seq or 0) <= last_timed and end is None:
                end = self.board.open(self._vehicle_wait(
                    v, f"past its last timed item {last_timed}", self.opt.end_timeout_s, "--end-timeout",
                    lambda t_end=t0 + T: f"item {v.telemetry.seq}, {v.now_boot_s() - t_end:.0f} s after T"))
            if t >= T and (s.seq or 0) > last_timed:
                if end is not None:
                    end.close()
                if self.opt.clock_keeping and not self.opt.onboard_clock:
                    end_speed = [it.param2 for it in m.plan.mission if it.command == mavlink.MAV_CMD_DO_CHANGE_SPEED][-1]
                    v.change_airspeed(float(end_speed))
                self._record_end(v, s.boot_s)
                v.set_state("done")
                return

    # ------------------------------------------------------------------ fleet level

    def trigger(self, alarm: Alarm) -> None:
        if self.abort.is_set():
            return
        self.alarm = alarm
        self.abort.set()
        self.say(f"ABORT: {alarm.reason}; every vehicle: {ACTIONS[self.opt.on_abort]}")

    def _make_safe(self) -> None:
        """Every vehicle to the abort mode; those out of contact are waited for (bounded) and then made safe.

        ``fly`` never returns while a vehicle it commands is out of reach and not in a safe state, unless
        ``--reacquire-timeout`` passes: the mode is sent again every 2 s, the wait said every 10 s.
        """
        mode = ACTIONS[self.opt.on_abort]
        unreachable = []
        for v in self.vehicles:
            if not v.telemetry.armed and v.state in ("preflight ok", "arming", "connected"):
                v.set_state("not launched (disarmed)")
                continue
            if v.silent_for_s() > min(1.5, self.opt.link_timeout_s) and v.telemetry.mode != mode:
                unreachable.append(v)
                continue
            self._switch_safe(v, mode, attempts=5)
        if unreachable:
            self._reacquire(unreachable, mode)

    def _switch_safe(self, v: Vehicle, mode: str, attempts: int) -> None:
        try:
            self._mode(v, mode, attempts=attempts)
            v.set_state(f"aborted: {mode}")
        except (CommandFailed, MissionError) as exc:
            v.set_state(f"abort failed: {v.telemetry.mode}")
            self.say(f"{v.name}: could not switch to {mode}: {exc}")

    def _reacquire(self, vehicles: list[Vehicle], mode: str) -> None:
        """Wait up to ``reacquire_timeout_s`` for each of ``vehicles`` to be heard again, then switch it to ``mode``."""
        timeout = self.opt.reacquire_timeout_s
        started = time.monotonic()
        pending = list(vehicles)
        next_say = started
        next_send = started
        while pending:
            now = time.monotonic()
            for v in list(pending):
                if v.silent_for_s() < 1.0:
                    pending.remove(v)
                    self.say(f"{v.name}: heard again after {now - started:.0f} s of waiting: switching to {mode}")
                    self._switch_safe(v, mode, attempts=3)
            if not pending:
                return
            if now - started > timeout:
                for v in pending:
                    v.set_state(f"out of reach: last {v.telemetry.mode}")
                    self.say(f"{v.name}: NOT MADE SAFE: out of contact for {v.silent_for_s():.0f} s, last mode "
                             f"{v.telemetry.mode}, item {v.telemetry.seq}; --reacquire-timeout {timeout:g} s passed. "
                             f"It flies on its own: reach it another way")
                return
            if now >= next_send:
                next_send = now + 2.0
                for v in pending:
                    v.send_command(v.autopilot.set_mode(mode))  # blind: it takes as soon as the link is back
            if now >= next_say:
                next_say = now + 10.0
                for v in pending:
                    self.say(f"{v.name}: out of contact for {v.silent_for_s():.0f} s (last {v.telemetry.mode}, item "
                             f"{v.telemetry.seq}): waiting to reach it and switch it to {mode}, "
                             f"{timeout - (now - started):.0f} s left of --reacquire-timeout {timeout:g} s")
            time.sleep(0.1)

    def _out_of_contact(self, v: Vehicle) -> bool:
        return v.name in self._outage_open or v.silent_for_s() > self.opt.link_timeout_s

    def _watch_links(self) -> Alarm | None:
        """The link watch: an alarm (``--on-link-loss abort``, or a vehicle not flying, or never heard), else
        each flying vehicle's outages opened and closed, said and recorded."""
        for v in self.vehicles:
            silent = v.silent_for_s()
            flying = v.telemetry.armed and v.state in AIRBORNE | {"takeoff"}
            if self.opt.on_link_loss == "abort" or math.isinf(silent) or (not flying and v.name not in self._outage_open):
                a = link_alarm(v.name, silent, self.opt.link_timeout_s)
                if a:
                    return a
                continue
            t = v.telemetry
            out = self._outage_open.get(v.name)
            if out is None and silent > self.opt.link_timeout_s:
                out = {"state": v.state, "mode": t.mode, "seq": t.seq, "start_boot_s": t.boot_s,
                       "start_plan_s": self.clock.plan_time(v, t.boot_s) if t.boot_s is not None else None,
                       "start_wall": time.time() - silent, "end_boot_s": None, "end_plan_s": None, "end_wall": None,
                       "duration_s": None, "_detected": time.monotonic()}
                self._outage_open[v.name] = out
                self.outages.setdefault(v.name, []).append(out)
                v.log("link", f"out of contact since vehicle time {_s(t.boot_s)} s")
                self.say(f"{v.name}: OUT OF CONTACT (silent {silent:.1f} s, {v.state}, {t.mode}): it flies on, on its "
                         f"own; separation with it is not watched until it is heard (--on-link-loss continue)")
            elif out is not None and t.last_position_wall is not None and t.last_position_wall > out["_detected"]:
                out["end_boot_s"], out["end_wall"] = t.boot_s, time.time()
                out["end_plan_s"] = self.clock.plan_time(v, t.boot_s) if t.boot_s is not None else None
                if out["start_boot_s"] is not None and t.boot_s is not None:
                    out["duration_s"] = t.boot_s - out["start_boot_s"]
                del out["_detected"]
                del self._outage_open[v.name]
                v.log("link", f"heard again at vehicle time {_s(t.boot_s)} s")
                self.say(f"{v.name}: link back after {_s(out['duration_s'])} s of vehicle time out of contact "
                         f"(vehicle time {_s(out['start_boot_s'])}-{_s(out['end_boot_s'])} s, {v.state}, {t.mode}, "
                         f"item {t.seq})")
            elif out is not None and (tp := self.clock.plan_time(v)) is not None and tp > v.plan.horizon_s + OUT_PAST_END_S:
                if not out.get("_past_end"):
                    out["_past_end"] = True
                    return Alarm(f"{v.name} is still out of contact {tp - v.plan.horizon_s:.0f} s (vehicle time) after the "
                                 f"end of its schedule", (v.name,))
        return None

    def _coast_silent_clocks(self) -> None:
        """A vehicle out of contact reads its clock at the heard vehicles' pace (Vehicle.now_boot_s): one
        machine's load slows every simulator on it, and a frozen fit overcounted a silent PX4 SIH's seconds
        by half (2.9 against 1.0-1.9): fly reckoned its schedule over and made the fleet safe while it flew."""
        for v in self.vehicles:
            v.coast(None if v.clock_measured() else self._pace(v))

    def _safety(self) -> None:
        self._coast_silent_clocks()
        a = self._watch_links()
        if a:
            self.trigger(a)
            return
        now = time.monotonic()
        # the separation of a UAV it cannot hear rests on the plan's clock (docs/fly.md, Link loss)
        have = [v for v in self.vehicles if v.samples and v.name not in self._outage_open]
        self.nearest = {}
        for i, va in enumerate(have):
            for vb in have[i + 1 :]:
                na, nb = va.name, vb.name
                ma, age_a, pa = self._motion_now(va, now)
                mb, age_b, pb = self._motion_now(vb, now)
                d = float(np.linalg.norm(pa - pb))
                self.nearest[na] = min(self.nearest.get(na, math.inf), d)
                self.nearest[nb] = min(self.nearest.get(nb, math.inf), d)
                if not (va.state in AIRBORNE and vb.state in AIRBORNE):
                    continue
                if d < self.min_separation[0]:
                    self.min_separation = (d, now)
                # (the watch's clock: uav a's last report, in its vehicle seconds)
                result = self.watch.assess(na, ma, age_a, va.state, nb, mb, age_b, vb.state, va.samples[-1].boot_s)
                if isinstance(result, Alarm):
                    self.trigger(result)
                    return
                if isinstance(result, SeparationWarning):
                    self.say(result.text)
                    for v in (va, vb):
                        v.log("separation", result.text)
                    if result.step == "LOITER_HERE" and result.target is not None:
                        target = self._vehicle(result.target)
                        if target.state in CLIMBING:
                            threading.Thread(target=self._loiter_here, args=(target,), daemon=True).start()

    def _motion_now(self, v: Vehicle, now: float) -> tuple[Motion, float, np.ndarray]:
        """(CTRV Motion from ``v``'s last reports, their age (vehicle s) at wall time ``now``, the position now).

        One wall-clock instant for every vehicle (docs/fly.md, Safety): the ground station's picture.
        """
        recent = v.samples[-60:]
        s = recent[-1]
        rel = v.plan.mission.release
        level = (float(rel.hold_centre_enu[2]) if v.state in CLIMBING or v.state in ("holding", "waiting release")
                 else float(rel.start_enu[2]) if v.state == "lead-in" else None)
        m = estimate_motion([r.boot_s for r in recent], [r.enu for r in recent], [r.vel_enu for r in recent],
                            self.watch.window_s, level_z=level)
        age = max(0.0, (now - s.wall) * v.clock.rate)
        return m, age, s.enu + s.vel_enu * age

    def _loiter_here(self, v: Vehicle) -> None:
        """LOITER_HERE: ``v`` circles where it is until its warning has cleared, then AUTO on to its hold."""
        try:
            self._mode(v, "LOITER", attempts=2)
            self.say(f"{v.name}: LOITER here until the separation warning clears")
            deadline = time.monotonic() + self.opt.max_wall_s
            while v.name in self.watch.loitering() and not self.abort.is_set() and time.monotonic() < deadline:
                time.sleep(0.2)
            if not self.abort.is_set():
                self._mode(v, "AUTO", attempts=3)
                self.say(f"{v.name}: separation clear, AUTO on to its hold")
        except (CommandFailed, MissionError) as exc:
            self.say(f"{v.name}: LOITER_HERE failed: {exc}")

    def launch_order(self) -> list[Vehicle]:
        """The vehicles in the launch plan's order (:mod:`mavplan.fly.launch`), the plan printed.

        An ArduPlane's climb-out is drawn from its heading now (it climbs out on it);
        a PX4's from its mission's take-off item.
        """

        headings = {v.name: v.telemetry.heading_deg for v in self.vehicles if v.plan.mission.firmware is Firmware.ARDUPILOT}
        self.launch_plan = plan_launch([(v.name, v.plan.home_enu, v.plan.mission.release) for v in self.vehicles],
                                       self.fleet.d_min, headings)
        for line in self.launch_plan.lines():
            self.say(line)
        return [self._vehicle(n) for n in self.launch_plan.order]

    def _launch_turns(self) -> None:
        """Let the next vehicle launch once its gate opens (launch plan) and no separation warning stands (DELAY_LAUNCH)."""
        for v in self._order:
            go = self.launch_go[v.name]
            if go.is_set():
                continue
            if self.launch_plan is None or self.launch_plan.order[0] == v.name:
                go.set()
                continue
            now = time.monotonic()
            ok, why = self.launch_plan.turn(v.name, {u.name: u.state for u in self.vehicles})
            if ok:
                since = self._gate_since.setdefault(v.name, now)
                ok, why = self.launch_plan.clear(v.name, self._airborne())
                if ok and self.watch.active:
                    ok, why = False, "the separation warning to clear (DELAY_LAUNCH)"
                if not ok and (now - since) * v.clock.rate > LAUNCH_GATE_MAX_BOOT_S:
                    go.set()
                    self.say(f"{v.name}: launching after {LAUNCH_GATE_MAX_BOOT_S:g} s of its turn although not clear "
                             f"({why}); the separation watch guards it")
                    return
            if ok:
                go.set()
                self.say(f"{v.name}: launch gate open")
            else:
                said, at = self._gate_said.get(v.name, ("", -math.inf))
                kind = re.sub(r"[-+]?\d+", "#", why)  # what it waits for, without the figures that change
                if kind != said or now - at >= LAUNCH_SAY_EVERY_S:
                    self.say(f"{v.name}: launch waits for {why}")
                    self._gate_said[v.name] = (kind, now)
            return

    def _launch_sees(self, v: Vehicle) -> str:
        """What ``v``'s launch turn waits on: the launch plan's gate as last said (mavplan.fly.launch)."""
        if self.launch_plan is None:
            return "the launch plan"
        return self._gate_said.get(v.name, ("its turn in the launch plan", 0.0))[0]

    def _airborne(self) -> list[Airborne]:
        out = []
        for u in self.vehicles:
            if u.telemetry.enu is None:
                continue
            tr = self.trackers.get(u.name)
            rel = u.plan.mission.release
            radius = None
            if u.state in ("holding", "waiting release"):
                radius = max(rel.hold_radius_m, tr.radius if tr is not None and math.isfinite(tr.radius) else 0.0)
            out.append(Airborne(u.name, u.state, np.asarray(u.telemetry.enu, dtype=float), rel.hold_centre_enu, radius))
        return out

    def _hold_states(self, now: float) -> list[HoldState] | None:
        """Every holding UAV as the start choice sees it (mavplan.fly.sync); None until each has a whole measured turn."""
        sc = self.fleet.scenario.limits  # type: ignore[attr-defined]
        holds = []
        for v in self.vehicles:
            rel = v.plan.mission.release
            tr = self.trackers[v.name]
            prof = tr.profile(1.0)
            if prof is None:
                return None
            lim = self.limits[v.name]
            ratio = self.ratios[v.name].value or 1.0
            theta = angle_of(rel.release_point_enu, rel.hold_centre_enu)
            on_circle = rel.hold_centre_enu[:2] + prof.radius_m * np.array([math.cos(theta), math.sin(theta)])
            p_rel = np.array([on_circle[0], on_circle[1], rel.hold_centre_enu[2]])
            to_a = rel.lead_in_start_enu - p_rel
            lead = float(np.linalg.norm(to_a)) + rel.lead_in_m
            watch = self.winds.get(v.name)
            course = to_a[:2] / max(float(np.linalg.norm(to_a[:2])), 1e-9)
            v_lo, v_hi = lead_in_window(sc.v_min, sc.v_max, lim.airspeed_min, lim.airspeed_max, ratio, course_ne=course,
                                        wind_ne=watch.estimate_ne if watch is not None else None,
                                        still_ratio=watch.ratio if watch is not None else None)
            v_nom = float(np.clip(rel.ground_speed_m_s, v_lo, v_hi))
            air = v.commanded_airspeed if v.commanded_airspeed is not None else float(v.plan.mission.speed.commands[0].airspeed_m_s)
            # the lead-in's airspeed for a ground speed: the wind triangle, else the hold's ground/air ratio
            wind_ne, still = ((watch.estimate_ne, watch.ratio)
                              if watch is not None and watch.estimate_ne is not None and watch.ratio
                              else ((0.0, 0.0), max(ratio, 1e-3)))
            lead_air = functools.partial(wind_triangle_airspeed, course=(float(course[0]), float(course[1]), 0.0),
                                         wind_ne=wind_ne, still_ratio=still)
            holds.append(HoldState(v.name, prof, theta, lead, v_nom, v_lo, v_hi, air, lim.airspeed_min, lim.airspeed_max,
                                   v.clock.boot_at, v.clock.rate, lead_air))
        return holds

    def _followed_t0(self, v: Vehicle) -> float:
        """``v``'s t0 (boot s) before the start: :func:`~mavplan.fly.sync.followed_t0` over the fleet's clocks."""
        choice = self.start_choice
        assert choice is not None
        fleet = [u for u in self.vehicles if u.name in choice.t0_boot]
        heard = {u.name for u in fleet if u.clock_measured()}
        t0 = followed_t0({u.name: choice.t0_boot[u.name] for u in fleet},
                         {u.name: u.clock.boot_at(choice.wall) for u in fleet}, {u.name: u.clock.rate for u in fleet},
                         heard)
        return t0[v.name]

    def _period_boot_s(self, v: Vehicle) -> float:
        """``v``'s hold circle (vehicle s): as measured, else as planned."""
        prof = self.trackers[v.name].profile(1.0) if v.name in self.trackers else None
        if prof is not None:
            return prof.period_s
        rel = v.plan.mission.release
        return 2 * math.pi * rel.hold_radius_m / max(rel.ground_speed_m_s, 1.0)

    def _start_overdue(self, now: float) -> None:
        """Abort when the start has not come within ``start_circles`` + START_SLACK_CIRCLES circles of the last hold."""
        if len(self.holding_wall) < len(self.vehicles) or all(
                v.name in self.release_boot or ((self.opt.onboard_clock or v.name in self.timed_holds)
                                                and self.start_set.is_set() and self._out_of_contact(v))
                for v in self.vehicles):
            return  # (an on-board keeper or timed hold out of contact after the start's choice releases itself)
        circle = max(self._period_boot_s(v) for v in self.vehicles)
        bound = (self.opt.start_circles + START_SLACK_CIRCLES) * circle
        if not self.steady_boot:  # (the wait for steady clocks is bounded by CLOCK_STEADY_WAIT_CIRCLES)
            bound += CLOCK_STEADY_WAIT_CIRCLES * circle
        since = self._since_last_hold_s()
        if since <= bound:
            return
        states = "; ".join(f"{v.name} {v.state}" + (f", {self._align_text(v)}" if v.name in self.phase_keepers else "")
                           for v in self.vehicles)
        self.trigger(Alarm(f"no synchronized start within {self.opt.start_circles:g} + {START_SLACK_CIRCLES:g} hold circles "
                           f"({bound:.0f} s of vehicle time) after the last UAV held: {states}", ()))

    def _since_last_hold_s(self) -> float:
        """Vehicle seconds since the start's count began: the last UAV declared holding, or, once known, the
        fleet's clocks found steady after it (:meth:`_clocks_steady`).  The least any vehicle's own clock has
        run (wall seconds times a fitted rate overcount when a loaded simulator slows down: a mock fleet at
        nice 15 beside four PX4 SIH was aborted at '5 circles' while its clocks had run under 4)."""
        return self._least_run_since(self.steady_boot or self.last_hold_boot)

    def _least_run_since(self, ref: dict[str, float]) -> float:
        """The least any vehicle's clock has run since its own reading ``ref`` of one moment (vehicle s; 0 without)."""
        return min((v.now_boot_s() - ref[v.name] for v in self.vehicles if v.name in ref), default=0.0) if ref else 0.0

    def _clocks_steady(self, circle_s: float, now: float) -> bool:
        """Whether the start may be chosen on the vehicles' clocks: their paces do not change apart
        (:func:`~mavplan.fly.sync.paces_apart`, CLOCK_STEADY_TOLERANCE), or CLOCK_STEADY_WAIT_CIRCLES hold
        circles of ``circle_s`` (vehicle s) have passed since the last hold.  Said while it waits, and when
        the wait ends without them; the start's circles count from then on."""
        if self.steady_boot:
            return True
        changes = {v.name: v.clock.pace_change() for v in self.vehicles}
        apart = paces_apart(changes, CLOCK_STEADY_TOLERANCE)
        waited = self._least_run_since(self.last_hold_boot)
        paces = ", ".join(f"{n} {100 * c:+.0f} % (now {self._vehicle(n).clock.rate:.2f} vehicle s per wall s)"
                          for n, c in changes.items() if c is not None)
        if apart and waited < CLOCK_STEADY_WAIT_CIRCLES * circle_s:
            if now - self._start_said >= START_REPORT_S:
                self._start_said = now
                self.say(f"start waits for clocks that keep pace with each other (up to {CLOCK_STEADY_WAIT_CIRCLES:g} "
                         f"hold circles, {CLOCK_STEADY_WAIT_CIRCLES * circle_s:.0f} s of vehicle time; {waited:.0f} s so "
                         f"far): pace changed over the last {self.vehicles[0].clock.window_s:.0f} wall s: {paces}")
            self._clocks_waited = True
            return False
        if apart:
            self.say(f"start: clocks still changing pace apart after {CLOCK_STEADY_WAIT_CIRCLES:g} hold circles "
                     f"({paces}): chosen on them; the lead-ins absorb what the start's instant moves")
        if self._clocks_waited or apart:
            self.steady_boot = {v.name: v.now_boot_s() for v in self.vehicles}
            self.clock_wait_s = waited
        else:  # steady at the first look: the count began at the last hold
            self.steady_boot = dict(self.last_hold_boot)
        return True

    def _align_text(self, v: Vehicle) -> str:
        """How ``v``'s alignment stands: its radius, phase gap and circles (for the start's progress lines)."""
        keeper = self.phase_keepers[v.name]
        tr = self.trackers[v.name]
        latest = tr.latest()
        if latest is None or self.start_choice is None:
            return "no position"
        b, angle = latest
        total = self.start_choice.circles[v.name]
        done = max(0.0, total - keeper.circles_to_go(angle))
        cmd = f", airspeed {keeper.command:.1f} m/s" if keeper.command is not None else ""
        return (f"r {tr.radius:.0f} m, phase gap {keeper.phase_gap_s(b, angle):+.1f} s, "
                f"aligning: {min(done, total):.0f} of {math.ceil(total - 1e-6):d} circles{cmd}")

    def _say_start(self, now: float) -> None:
        """A line per vehicle on how the start is coming on, at most every START_REPORT_S wall seconds."""
        if now - self._start_said < START_REPORT_S:
            return
        self._start_said = now
        for v in self.vehicles:
            if v.name in self.release_boot:
                continue
            if v.name in self.phase_keepers:
                self.say(f"{v.name} holding at {self._align_text(v)}")
            else:
                tr = self.trackers.get(v.name)
                seen = f"{tr.turns:.1f} of 1 turn measured" if tr is not None else "no hold yet"
                self.say(f"{v.name} {v.state}: start waits for every UAV to hold a measured turn ({seen})")

    def _try_start(self) -> None:
        now = time.monotonic()
        self._start_overdue(now)
        if self.start_set.is_set():
            if not all(v.name in self.release_boot for v in self.vehicles):
                self._say_start(now)
            return
        if not all(v.state == "holding" for v in self.vehicles):
            if self.holding_wall:
                self._say_start(now)
            return
        if "HOLD_LONGER" in self.watch.steps():
            self._say_start(now)
            return  # a separation warning between holding UAVs: they keep circling until it clears
        holds = self._hold_states(now)
        if holds is None:
            self._say_start(now)
            return
        # the bound counts from the last UAV holding, not from this choice (a turn may have gone to measuring)
        circle = max(h.profile.period_s for h in holds)
        if not self._clocks_steady(circle, now):
            return
        elapsed = self._since_last_hold_s() / circle
        within = self.opt.start_circles - elapsed
        choice = None
        for bound in (within - START_MARGIN_CIRCLES, within):  # the margin first, then the bound itself
            choice = choose_start(holds, now, max_circles=bound) if bound > 0 else None
            if choice is not None:
                break
        if choice is None:  # not within the planned authority: the slack, a circle short of the time-out
            slack = self.opt.start_circles + START_SLACK_CIRCLES - elapsed - 1.0
            choice = choose_start(holds, now, max_circles=slack) if slack > 0 else None
            if choice is None:
                self._say_start(now)
                return
            self.say(f"start: no release within {self.opt.start_circles:g} circles of the last hold at "
                     f"{100 * AUTHORITY_USED:.0f} % of the airspeed authority; within {slack + elapsed:.1f} (the slack)")
        for h in holds:
            lo, hi = h.band()
            # leave the hold at the lead-in's airspeed (sync.SETTLE_S)
            end = h.lead_in_airspeed(choice.lead_in_speed[h.name]) if h.lead_in_airspeed is not None else None
            self.phase_keepers[h.name] = PhaseKeeper(h.profile, choice.release_angle[h.name], choice.release_boot[h.name],
                                                     airspeed_ref=h.airspeed_ref, airspeed_lo=lo, airspeed_hi=hi,
                                                     reported_ref=h.profile.airspeed_m_s, end_airspeed=end)
        self.start_choice = choice
        self.clock.t0_boot.update(choice.t0_boot)
        self.start_info = {"usage": round(choice.usage, 3), "max_circles": self.opt.start_circles,
                           "chosen_after_last_hold_s": (now - max(self.holding_wall.values())) * self.vehicles[0].clock.rate,
                           "clock_wait_s": round(self.clock_wait_s, 1),
                           "release_target_boot_s": choice.release_boot, "hold_shift_s": choice.hold_shift_s,
                           # t0 as chosen; each vehicle's t0_boot_s says where it ended (mavplan.fly.sync.followed_t0)
                           "t0_chosen_boot_s": dict(choice.t0_boot),
                           "circles": choice.circles, "lead_in_speed_m_s": choice.lead_in_speed,
                           "longest_circle_s": max(h.profile.period_s for h in holds),
                           # how far each release pass had to move from its natural one: the hold's part plus the lead-in's
                           "needed_shift_s": {h.name: choice.hold_shift_s[h.name] + h.lead_in_m / choice.lead_in_speed[h.name]
                                              - h.lead_in_m / h.v_nominal for h in holds}}
        self.start_set.set()
        speeds = ", ".join(f"{n} {s:.1f} m/s" for n, s in choice.lead_in_speed.items())
        shifts = ", ".join(f"{n} {choice.hold_shift_s[n]:+.1f} s in {choice.circles[n]:.1f} circles" for n in choice.circles)
        self.say(f"start chosen: t0 in {(choice.wall - now) * self.vehicles[0].clock.rate:.1f} s (vehicle time); "
                 f"hold passes moved {shifts} ({100 * choice.usage:.0f} % of the planned airspeed authority); "
                 f"lead-in ground speeds {speeds}")
        self._start_said = -math.inf
        self.phase = "synchronized start"

    def fly(self) -> FlightResult:
        """Connect, preflight, launch, start together, keep the clock, record; never leaves a vehicle unnamed."""
        try:
            self.connect()
            self.run_preflight()
        except JobError:
            self._close()
            raise
        except KeyboardInterrupt:
            self._close()
            raise JobError("interrupted (Ctrl-C or SIGTERM) before the launch: nothing armed, every vehicle as it was") from None
        self.phase = "launch"
        self._order = self.launch_order()
        for v in self.vehicles:
            self.launch_go[v.name] = threading.Event()
        self.launch_go[self._order[0].name].set()  # the first launches at once
        for v in self.vehicles:
            th = threading.Thread(target=self._pilot, args=(v,), name=f"pilot {v.name}", daemon=True)
            self._threads.append(th)
            th.start()
        live = None
        if self.opt.live and self.console is not None:
            from rich.live import Live

            from mavplan.fly.live import fleet_table

            live = Live(fleet_table(self), console=self.console, refresh_per_second=2, transient=False)
            live.start()
        started = time.monotonic()
        interrupted = False
        try:
            while not self.abort.is_set():
                try:
                    self._launch_turns()
                    self._safety()
                    self._watch_wind()
                    self._try_start()
                    if all(v.state == "done" for v in self.vehicles):
                        self.phase = "done"
                        break
                    if time.monotonic() - started > self.opt.max_wall_s:
                        self.trigger(Alarm(f"the flight took longer than {self.opt.max_wall_s:g} s", ()))
                    if self.start_set.is_set() and self.phase != "timed" and any(v.state == "timed" for v in self.vehicles):
                        self.phase = "timed"
                    if live is not None:
                        from mavplan.fly.live import fleet_table

                        live.update(fleet_table(self))
                    time.sleep(0.1)
                except KeyboardInterrupt as exc:
                    interrupted = True
                    what = str(exc) or "Ctrl-C"  # "SIGTERM" when the CLI's handler raised it
                    self.trigger(Alarm(f"{what} from the operator", ()))
        finally:
            if live is not None:
                live.stop()
            if self.abort.is_set():
                try:
                    self._make_safe()
                except KeyboardInterrupt:  # a second Ctrl-C: still report the states
                    pass
            for th in self._threads:
                th.join(timeout=3.0)
            self._restore_tuning()
        summary = self.summarize()
        self._close()
        states = {v.name: v.state for v in self.vehicles}
        if self.abort.is_set():
            reason = self.alarm.reason if self.alarm else ("interrupted" if interrupted else "aborted")
            return FlightResult(False, reason, states, summary)
        return FlightResult(True, "flown", states, summary)

    def _guidance_for(self, v: Vehicle) -> tuple[float | None, str]:
        """The L1 period (s) ``v`` flies with for this flight, and why; None: its own is kept.

        ``--tune-guidance SECONDS`` sets it on every ArduPlane. By default (``auto``) an ArduPlane whose
        NAVL1_PERIOD is slower than L1_PERIOD_ADVICE_S gets that period: the plan's 80 m turns are overshot
        with a slow L1 loop (SITL: cross-track p95 about 20-25 m at 15 s, 11-12 m at 9 s), and the flight's
        targets should not hang on the user knowing it. A vehicle without the parameter (PX4) is left alone.
        """
        if self.opt.l1_period_s is not None:
            return self.opt.l1_period_s, "--tune-guidance"
        own = self.preflight[v.name].parameters.get(GUIDANCE_PARAMETER) if v.name in self.preflight else None
        if self.opt.auto_guidance and own is not None and own > L1_PERIOD_ADVICE_S + 1e-6:
            return L1_PERIOD_ADVICE_S, "--tune-guidance auto: a slower L1 loop overshoots the plan's turns; off keeps it"
        return None, ""

    def _set_for_flight(self, v: Vehicle, name: str, value: float, *, said: str, failed: str = "") -> None:
        """Set parameter ``name`` to ``value`` for this flight only: the user's value is kept for
        :meth:`_restore_tuning`, the change said (``said`` follows ``user -> value``)."""
        user_value = self.preflight[v.name].parameters[name]
        self.tuned.setdefault(v.name, {})[name] = user_value
        self.set_for_flight.setdefault(v.name, {})[name] = value
        if not v.set_parameter(name, value):
            raise CommandFailed(f"{v.name}: {name} could not be set to {value:g}{failed}")
        self.say(f"{v.name}: {name} {user_value:g} -> {value:g}{said}")

    def _restore_tuning(self) -> None:
        """Give every vehicle back the parameters set for the flight (--tune-guidance, --link-loss-continue, the
        adapter's flight_parameters); said when it fails."""
        for v in self.vehicles:
            for name, value in self.tuned.get(v.name, {}).items():
                if v.set_parameter(name, value):
                    self.say(f"{v.name}: {name} restored to {value:g}")
                else:
                    self.say(f"{v.name}: {name} could NOT be restored to {value:g}: set it by hand")

    # ------------------------------------------------------------------ outputs

    def tracks(self, snapshots: dict[str, list] | None = None) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Each started vehicle's reports on the plan's clock (its own seconds since its t0).

        ``snapshots``: each vehicle's samples as already copied (the reader threads keep appending);
        copied now when not given.
        """
        snapshots = snapshots if snapshots is not None else self._snapshots()
        out = {}
        for v in self.vehicles:
            samples = snapshots.get(v.name, [])
            if v.name not in self.clock.t0_boot or not samples:
                continue
            t = np.array([s.boot_s for s in samples]) - self.clock.t0_boot[v.name]
            out[v.name] = (t, np.array([s.enu for s in samples]))
        return out

    def _snapshots(self) -> dict[str, list]:
        return {v.name: list(v.samples) for v in self.vehicles}

    def summarize(self) -> dict:
        from mavplan.fileio import write_json

        snapshots = self._snapshots()  # one copy: the evaluation and every column of the track see the same samples
        tracks = self.tracks(snapshots)
        evaluation = evaluate_fleet(self.fleet, tracks) if tracks else {}
        flown = evaluation.pop("flown", None)
        vehicles = {}
        for v in self.vehicles:
            samples = snapshots[v.name]
            t0 = self.clock.t0_boot.get(v.name)
            vehicles[v.name] = {
                "state": v.state,
                "mode": v.telemetry.mode,
                "armed": v.telemetry.armed,
                "sysid": v.sysid,
                "t0_boot_s": t0,
                "release_boot_s": self.release_boot.get(v.name),
                "timed_hold": self.timed_holds.get(v.name),
                "speedup": v.clock.rate,
                "parameters": self.preflight[v.name].parameters if v.name in self.preflight else {},
                "tuned_for_flight": dict(self.set_for_flight.get(v.name, {})),
                "link_loss": (None if v.name not in self.preflight or self.preflight[v.name].link_loss is None
                              else self.preflight[v.name].link_loss.text),  # type: ignore[union-attr]
                "wind": self.winds[v.name].to_json() if v.name in self.winds else None,
                "error": self.errors.get(v.name),
                "outages": [{k: x for k, x in o.items() if not k.startswith("_")} for o in self.outages.get(v.name, [])],
                "track": {
                    "boot_s": [round(s.boot_s, 3) for s in samples],
                    "enu_m": [[round(float(x), 2) for x in s.enu] for s in samples],
                    "airspeed_m_s": [None if not math.isfinite(s.airspeed) else round(s.airspeed, 2) for s in samples],
                    "ground_speed_m_s": [round(float(np.linalg.norm(s.vel_enu)), 2) for s in samples],
                    "airspeed_cmd_m_s": [s.commanded_airspeed for s in samples],
                    "seq": [s.seq for s in samples],
                },
                "events": [{"boot_s": e.boot_s, "kind": e.kind, "text": e.text} for e in v.events],
                "tlog": f"{v.name}.tlog",
            }
        summary = {
            "plan": str(self.fleet.source),
            "ok": not self.abort.is_set(),
            "alarm": self.alarm.reason if self.alarm else None,
            "on_abort": self.opt.on_abort,
            "on_link_loss": self.opt.on_link_loss,
            "outages": [{"uav": n, **{k: x for k, x in o.items() if not k.startswith("_")}}
                        for n, os_ in self.outages.items() for o in os_],
            "clock_keeping": self.opt.clock_keeping,
            "evaluation": evaluation,
            "start": self._start_summary(),
            "vehicles": vehicles,
            "events": self.events,
        }
        write_json(self.opt.out_dir / "flight.json", _finite(summary))
        if self.opt.figures and tracks:
            try:
                from mavplan.fly.figures import write_figures

                write_figures(self, tracks, flown, self.opt.out_dir)
            except Exception as exc:  # figures never fail a flight
                self.say(f"figures not written: {type(exc).__name__}: {exc}")
        return summary

    def _start_summary(self) -> dict:
        """The start in flight.json: the choice, and each release as sent, in circles after the last UAV held."""
        out = dict(self.start_info)
        if self.start_info and self.holding_wall:
            last = max(self.holding_wall.values())
            circle = self.start_info["longest_circle_s"]
            out["release_after_last_hold_circles"] = {
                v.name: round((v.clock.wall_at(self.release_boot[v.name]) - last) * v.clock.rate / circle, 3)
                for v in self.vehicles if v.name in self.release_boot}
            if self.clock_wait_s:  # the start's --start-circles count from steady clocks
                out["release_after_steady_clocks_circles"] = {
                    n: round(c - self.clock_wait_s / circle, 3) for n, c in out["release_after_last_hold_circles"].items()}
        return out

    def _close(self) -> None:
        for v in self.vehicles:
            v.close()
        for c in self.clients.values():
            c.close()
        for link in self.links.values():
            link.close()
        for t in self.tlogs.values():
            t.close()


def _s(x: float | None) -> str:
    return "?" if x is None else f"{x:.1f}"


def _finite(x: Any) -> Any:
    """``x`` with every non-finite float as None (JSON has no inf: a figure nothing was measured for, e.g. the
    separation of a UAV heard only before its t0, must not cost the flight its flight.json)."""
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    return x


class _Aborted(Exception):
    """The fleet is being made safe; a pilot thread stops."""
