"""``mavplan fly``: fly the whole fleet on the plan's clock.

Phases (each vehicle's state in brackets; see docs/fly.md):

1. connect: one :class:`~mavplan.link.client.Link` per URL, each vehicle found
   by its heartbeat [connected];
2. preflight, all vehicles at once (:mod:`mavplan.fly.preflight`); any
   failure stops here, nothing armed, exit 1 [preflight ok];
3. launch, staggered: a vehicle is armed (retrying while refused, the refusal
   text shown) and switched to AUTO once the one before it is past its
   take-off or ``10 d_min`` from this one's home [arming, takeoff, to hold,
   holding];
4. synchronized start (:mod:`mavplan.fly.sync`) once every vehicle holds
   [waiting release, lead-in];
5. the timed part with clock keeping (:mod:`mavplan.fly.clock`) [timed] up to
   T, then the mission's own end [done];
6. throughout: the safety watch (:mod:`mavplan.fly.safety`); on an alarm or
   Ctrl-C every vehicle is sent LOITER (or RTL) [aborted: MODE].

Outputs in the output directory: ``<uav>.tlog`` per vehicle, ``flight.json``
and the figures (:mod:`mavplan.fly.figures`).
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mavplan.errors import JobError
from mavplan.fly.analysis import evaluate_fleet
from mavplan.fly.clock import ClockKeeper, RatioEstimator
from mavplan.fly.firmware import Limits, autopilot_for
from mavplan.fly.plan import FleetPlan
from mavplan.fly.preflight import PreflightResult, run_preflight
from mavplan.fly.record import TlogWriter, record_sent
from mavplan.fly.safety import ACTIONS, Alarm, link_alarm, separation_alarm
from mavplan.fly.sync import Candidate, HoldTracker, StartChoice, angle_of, choose_start
from mavplan.fly.vehicle import CommandFailed, FleetClock, Vehicle
from mavplan.fly.wind import WindReading, WindWatch, wind_margin
from mavplan.link.client import Link, MissionClient, MissionError
from mavplan.link.connection import mavlink
from mavplan.mission.builder import BuiltMission, build_vehicle_plans

#: Ground speeds the clock keeper may ask for, as fractions of the plan's v_min / v_max: room to catch
#: up (the airspeed stays inside the vehicle's and the scenario's airspeed limits in any case).
CATCH_UP_LOW, CATCH_UP_HIGH = 0.8, 1.2
#: The longest window (s) of the plan the clock keeper averages: (v_max - v_min) / the firmware adapter's
#: ``speed_change_m_s2`` (ArduPlane: 0.8 m/s^2; mavplan.fly.clock, ``smooth_s``)
SMOOTH_MAX_S = 20.0
#: A vehicle launches when the one before it holds or is this many d_min from its home (shared homes).
LAUNCH_CLEAR_D_MIN = 10.0
#: The ArduPlane guidance parameter ``--tune-guidance`` sets for the flight (L1 period, s).
GUIDANCE_PARAMETER = "NAVL1_PERIOD"
#: States after which a vehicle is past its take-off (the separation watch covers it).
AIRBORNE = {"to hold", "holding", "waiting release", "lead-in", "timed", "done"}
#: Vehicle seconds recorded after a UAV leaves its last timed item before it is done: it leaves it
#: at the firmware's switch distance (PX4: NAV_ACC_RAD, 40 m) before the pass through q_N that its
#: arrival is measured at.
END_RECORD_S = 5.0
#: Vehicle seconds after the end of its schedule a UAV may stay out of contact before the fleet is made safe.
OUT_PAST_END_S = 60.0
#: States in which the wind is judged against the plan's margin (at the plan's height, before and during the timed part).
WIND_JUDGED = {"holding", "waiting release", "lead-in", "timed"}


@dataclass
class FlyOptions:
    """Options of ``mavplan fly`` (times in wall seconds unless named *_boot)."""

    out_dir: Path
    on_abort: str = "loiter"
    signing_key: bytes | None = None
    clock_keeping: bool = True
    home_tolerance_m: float = 50.0
    link_timeout_s: float = 5.0
    heartbeat_timeout_s: float = 60.0
    boot_wait_s: float = 60.0
    arm_timeout_s: float = 180.0
    separation_horizon_s: float = 5.0
    hold_settle_boot_s: float = 25.0
    live: bool = True
    figures: bool = True
    wind: tuple[float, float, float] | None = None  # SITL only: speed m/s, from deg, turbulence m/s
    max_wall_s: float = 3600.0
    #: --tune-guidance: NAVL1_PERIOD (s) set on every ArduPlane before take-off, restored after the flight
    l1_period_s: float | None = None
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
        self.start_choice: StartChoice | None = None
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

    # ------------------------------------------------------------------ helpers

    def say(self, text: str) -> None:
        self.events.append({"wall": time.time(), "text": text})
        if self.console is not None:
            self.console.print(text, markup=False, highlight=False)

    def _vehicle(self, name: str) -> Vehicle:
        return next(v for v in self.vehicles if v.name == name)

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
            try:
                info = client.wait_heartbeat(self.opt.heartbeat_timeout_s)
            except MissionError as exc:
                raise JobError(f"{u.name}: {exc}") from None
            tlog = TlogWriter(self.opt.out_dir / f"{u.name}.tlog")
            self.tlogs[u.name] = tlog
            v = Vehicle(u, link, autopilot_for(u.mission.firmware), self.fleet.origin, sysid=info.system_id, compid=info.component_id, tlog=tlog)
            v.telemetry.autopilot, v.telemetry.vehicle_type = info.autopilot, info.vehicle_type
            self.vehicles.append(v)
            self.clients[u.name] = client
            self.say(f"{u.name}: {info.autopilot_name} system {info.system_id} on {u.link.url}")
        for url, link in self.links.items():
            record_sent(link, {v.sysid: self.tlogs[v.name] for v in self.vehicles if v.plan.link and v.plan.link.url == url})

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

            try:
                self.preflight[v.name] = run_preflight(v, self.clients[v.name], v.plan.mission, vs,
                                                       home_tolerance_m=self.opt.home_tolerance_m,
                                                       boot_wait_s=self.opt.boot_wait_s, rebuild=rebuild,
                                                       link_failsafe=self.opt.link_failsafe)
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
                self.say(f"{v.name}: preflight ok (home {res.home_offset_m:.1f} m from the plan's, "
                         f"upload verified after {res.upload_attempts} attempt(s))")
            else:
                v.set_state("preflight failed")
                failed += [f"{v.name}: {p}" for p in res.problems]
        if failed:
            raise JobError("preflight failed, nothing armed: " + "; ".join(failed))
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

    def _wait(self, predicate, timeout_s: float, what: str, v: Vehicle) -> None:
        deadline = time.monotonic() + timeout_s
        while not predicate():
            if self.abort.is_set():
                raise _Aborted()
            if time.monotonic() > deadline:
                raise CommandFailed(f"{v.name}: {what} not reached within {timeout_s:g} s")
            time.sleep(0.05)

    def _record_end(self, v: Vehicle, from_boot_s: float) -> None:
        """Keep recording ``END_RECORD_S`` of the vehicle's time after ``from_boot_s`` before the flight is judged."""
        timeout_s = 5.0 + END_RECORD_S / max(v.clock.rate, 1e-3)
        with contextlib.suppress(CommandFailed, _Aborted):  # a short record is judged as it is
            self._wait(lambda: v.samples[-1].boot_s >= from_boot_s + END_RECORD_S, timeout_s, "the end of the record", v)

    def _arm(self, v: Vehicle) -> None:
        v.set_state("arming")
        deadline = time.monotonic() + self.opt.arm_timeout_s
        shown = ""
        while not v.telemetry.armed:
            if self.abort.is_set():
                raise _Aborted()
            if time.monotonic() > deadline:
                raise CommandFailed(f"{v.name}: arming refused for {self.opt.arm_timeout_s:g} s: {shown or 'no reason given'}")
            result = v.command(v.autopilot.arm(), timeout_s=2.0, retries=1)
            if result == mavlink.MAV_RESULT_ACCEPTED:
                self._wait(lambda: v.telemetry.armed, 5.0, "armed heartbeat", v)
                break
            texts = [t for t in list(v.status_texts) if "arm" in t.lower()]
            if texts and texts[-1] != shown:
                shown = texts[-1]
                self.say(f"{v.name}: arming refused: {shown} (retrying)")
            time.sleep(1.0)
        self.say(f"{v.name}: armed")

    def _mode(self, v: Vehicle, mode: str, attempts: int = 5) -> None:
        for _ in range(attempts):
            v.command(v.autopilot.set_mode(mode), timeout_s=2.0, retries=2)
            t_end = time.monotonic() + 3.0
            while time.monotonic() < t_end:
                if v.telemetry.mode == mode:
                    return
                time.sleep(0.05)
        raise CommandFailed(f"{v.name}: mode {mode} not reported after {attempts} requests (mode {v.telemetry.mode})")

    def _pilot(self, v: Vehicle) -> None:
        try:
            self._fly(v)
        except _Aborted:
            pass
        except (CommandFailed, MissionError) as exc:
            self.errors[v.name] = str(exc)
            self.trigger(Alarm(str(exc), (v.name,)))
        except Exception as exc:  # pragma: no cover - reported, and the fleet is made safe
            self.errors[v.name] = f"{type(exc).__name__}: {exc}"
            self.trigger(Alarm(f"{v.name}: internal error {type(exc).__name__}: {exc}", (v.name,)))

    def _fly(self, v: Vehicle) -> None:
        m = v.plan.mission
        rel = m.release
        self._wait(lambda: self.launch_go[v.name].is_set(), self.opt.max_wall_s, "launch turn", v)
        if self.opt.wind is not None:
            spd, frm, turb = self.opt.wind
            for name, value in (("SIM_WIND_SPD", spd), ("SIM_WIND_DIR", frm), ("SIM_WIND_TURB", turb)):
                if not v.set_parameter(name, value):
                    raise CommandFailed(f"{v.name}: {name} could not be set (not a simulator?)")
        if self.opt.l1_period_s is not None:
            user_value = self.preflight[v.name].parameters[GUIDANCE_PARAMETER]
            self.tuned.setdefault(v.name, {})[GUIDANCE_PARAMETER] = user_value
            self.set_for_flight.setdefault(v.name, {})[GUIDANCE_PARAMETER] = self.opt.l1_period_s
            if not v.set_parameter(GUIDANCE_PARAMETER, self.opt.l1_period_s):
                raise CommandFailed(f"{v.name}: {GUIDANCE_PARAMETER} could not be set to {self.opt.l1_period_s:g}")
            self.say(f"{v.name}: {GUIDANCE_PARAMETER} {user_value:g} -> {self.opt.l1_period_s:g} s for this flight (--tune-guidance)")
        for name, value in self.preflight[v.name].for_flight.items():  # --link-loss-continue
            user_value = self.preflight[v.name].parameters[name]
            self.tuned.setdefault(v.name, {})[name] = user_value
            self.set_for_flight.setdefault(v.name, {})[name] = value
            if not v.set_parameter(name, value):
                raise CommandFailed(f"{v.name}: {name} could not be set to {value:g} (--link-loss-continue)")
            self.say(f"{v.name}: {name} {user_value:g} -> {value:g} for this flight: a link loss does not end its "
                     "mission (--link-loss-continue)")
        self._arm(v)
        self._mode(v, "AUTO")
        v.set_state("takeoff")
        self.say(f"{v.name}: AUTO, taking off")
        self._wait(lambda: (v.telemetry.seq or 0) >= rel.hold_seq, self.opt.max_wall_s, "hold item", v)
        v.set_state("to hold")
        tracker = HoldTracker(rel.hold_centre_enu)
        self.trackers[v.name] = tracker
        ratio = RatioEstimator(tau_s=10.0)
        self.ratios[v.name] = ratio
        n_seen = len(v.samples)
        settled_since: float | None = None
        alt = float(rel.hold_centre_enu[2])
        while True:
            if self.abort.is_set():
                raise _Aborted()
            if len(v.samples) == n_seen:
                time.sleep(0.02)
                continue
            for s in v.samples[n_seen:]:
                r = float(np.linalg.norm((s.enu - rel.hold_centre_enu)[:2]))
                near = abs(r - rel.hold_radius_m) < 0.35 * rel.hold_radius_m and abs(s.enu[2] - alt) < 10.0
                if near:
                    tracker.add(s.boot_s, s.enu)
                    ratio.add(s.boot_s, float(np.linalg.norm(s.vel_enu)), s.airspeed)
                    settled_since = s.boot_s if settled_since is None else settled_since
                else:
                    settled_since = None
                    tracker = HoldTracker(rel.hold_centre_enu)
                    self.trackers[v.name] = tracker
            n_seen = len(v.samples)
            if settled_since is not None and v.samples[-1].boot_s - settled_since >= self.opt.hold_settle_boot_s:
                break
        v.set_state("holding")
        self.say(f"{v.name}: holding (radius {tracker.radius:.0f} m, {2 * math.pi / abs(tracker.omega):.1f} s per circle, "
                 f"ground/air speed ratio {ratio.value:.3f})")
        while not self.start_set.is_set():
            if self.abort.is_set():
                raise _Aborted()
            for s in v.samples[n_seen:]:
                tracker.add(s.boot_s, s.enu)
                ratio.add(s.boot_s, float(np.linalg.norm(s.vel_enu)), s.airspeed)
            n_seen = len(v.samples)
            time.sleep(0.02)
        v.set_state("waiting release")
        release_at = self.release_boot[v.name]
        # send the release a little early: the command's trip and the firmware's reaction (vehicle seconds)
        # (released before the tangent point it only keeps turning a little longer; after it, it must turn back)
        latency_boot = 1.0 + 0.15 * v.clock.rate
        self._wait(lambda: v.now_boot_s() >= release_at - latency_boot, self.opt.max_wall_s, "release time", v)
        client = self.clients[v.name]
        n_before = len(v.samples)
        try:
            client.set_current(rel.release_seq)
            v.log("command", f"release: current item {rel.release_seq} via {client.set_current_via}")
        except MissionError as exc:
            if not self._out_of_contact(v):
                raise
            self.say(f"{v.name}: release not confirmed ({exc}): out of contact; sent again once it is heard")
        v.set_state("lead-in")
        self._keep_clock(v, n_before)

    def _keep_clock(self, v: Vehicle, n_before: int) -> None:
        m = v.plan.mission
        rel = m.release
        lim = self.limits[v.name]
        sc = self.fleet.scenario.limits  # type: ignore[attr-defined]
        rate = v.autopilot.speed_change_m_s2
        smooth_s = 0.0 if not rate else min(SMOOTH_MAX_S, max(0.0, (sc.v_max - sc.v_min) / rate))
        keeper = ClockKeeper(v.plan, airspeed_min=lim.airspeed_min, airspeed_max=lim.airspeed_max,
                             v_min=CATCH_UP_LOW * sc.v_min, v_max=CATCH_UP_HIGH * sc.v_max, ratio=self.ratios[v.name],
                             lead_s=v.autopilot.command_lead_s, smooth_s=smooth_s,
                             still_ratio=float(self.fleet.scenario.vehicle.groundspeed_ratio)  # type: ignore[attr-defined]
                             if v.autopilot.airspeed_from_wind else None)
        watch = self.winds.get(v.name)
        self.keepers[v.name] = keeper
        t0 = self.clock.t0_boot[v.name]
        last_timed = m.timed_seqs[-1]
        self._wait(lambda: len(v.samples) > n_before, 10.0 if self.opt.on_link_loss == "abort" else self.opt.max_wall_s,
                   "a position after the release", v)
        s0 = v.samples[-1]
        keeper.set_lead_in(s0.boot_s - t0, keeper.remaining_lead_in_m(s0.enu, past_a=False))
        n_seen = len(v.samples)
        handed_over = False
        retry_release_at = time.monotonic() + 5.0
        T = v.plan.horizon_s
        while True:
            if self.abort.is_set():
                raise _Aborted()
            if len(v.samples) == n_seen:
                time.sleep(0.02)
                continue
            s = v.samples[-1]
            n_seen = len(v.samples)
            if (s.seq or 0) < rel.release_seq and time.monotonic() >= retry_release_at:
                retry_release_at = time.monotonic() + 5.0  # the release was lost in an outage: again, said
                with contextlib.suppress(MissionError):
                    self.clients[v.name].set_current(rel.release_seq)
                    self.say(f"{v.name}: released late, after its outage (item {rel.release_seq})")
            if self.start_choice is not None and time.monotonic() < self.start_choice.wall:
                # until the start, follow the start's wall instant on this vehicle's clock as its fit
                # improves (a simulator's speed drifts with the machine's load); fixed from t0 on
                t0 = v.clock.boot_at(self.start_choice.wall)
                self.clock.t0_boot[v.name] = t0
            t = s.boot_s - t0
            past_a = (s.seq if s.seq is not None else 0) > rel.release_seq
            ground = float(np.linalg.norm(s.vel_enu))
            if t >= 0 and v.state == "lead-in":
                v.set_state("timed")
            if watch is not None:
                keeper.wind_ne = watch.estimate_ne
            if self.opt.clock_keeping or t < 0:
                cmd = keeper.update(s.boot_s, t, s.enu, ground, s.airspeed, past_a=past_a, ground_velocity=s.vel_enu)
                if cmd is not None:
                    v.change_airspeed(cmd)
            else:
                keeper.ratio.add(s.boot_s, ground, s.airspeed)
                keeper.measure(t, s.enu, past_a=past_a)
                if not handed_over:  # missions alone: back to the mission's speed of the first block
                    v.change_airspeed(float(m.speed.commands[0].airspeed_m_s))
                    handed_over = True
            if t >= T and ((s.seq or 0) > last_timed or t >= T + 30.0):
                if self.opt.clock_keeping:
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

    def _safety(self) -> None:
        a = self._watch_links()
        if a:
            self.trigger(a)
            return
        now = time.monotonic()
        pos = {}
        for v in self.vehicles:
            s = v.samples[-1] if v.samples else None
            if s is None or v.name in self._outage_open:  # the separation of a UAV it cannot hear: the plan's clock
                continue
            dt = (now - s.wall) * v.clock.rate
            pos[v.name] = (s.enu + s.vel_enu * dt, s.vel_enu, v.state in AIRBORNE)
        names = list(pos)
        self.nearest = {}
        for i, na in enumerate(names):
            for nb in names[i + 1 :]:
                pa, va, aa = pos[na]
                pb, vb, ab = pos[nb]
                d = float(np.linalg.norm(pa - pb))
                self.nearest[na] = min(self.nearest.get(na, math.inf), d)
                self.nearest[nb] = min(self.nearest.get(nb, math.inf), d)
                if not (aa and ab):
                    continue
                if d < self.min_separation[0]:
                    self.min_separation = (d, now)
                alarm = separation_alarm(na, pa, va, nb, pb, vb, self.fleet.d_min, self.opt.separation_horizon_s)
                if alarm:
                    self.trigger(alarm)
                    return

    def launch_order(self) -> list[Vehicle]:
        """The vehicles in launch order: the largest turn from the climb-out heading first.

        ArduPlane climbs out on its heading at arming and then turns toward the
        hold; a UAV that turns further sweeps the airspace the others' holds lie
        in, so it goes first and the later ones, turning less, do not cross its
        circle.  A heuristic for shared homes; the separation watch still guards.
        """
        def turn(v: Vehicle) -> float:
            heading = v.telemetry.heading_deg
            if heading is None:
                return 0.0
            d = v.plan.mission.release.hold_centre_enu - v.plan.home_enu
            bearing = math.degrees(math.atan2(float(d[0]), float(d[1])))
            return abs((bearing - heading + 180.0) % 360.0 - 180.0)

        return sorted(self.vehicles, key=lambda v: -turn(v))

    def _launch_turns(self) -> None:
        """Let the next vehicle launch once the one before holds, or is LAUNCH_CLEAR_D_MIN d_min from its home."""
        for i, v in enumerate(self._order):
            go = self.launch_go[v.name]
            if go.is_set():
                continue
            if i == 0:
                go.set()
                continue
            prev = self._order[i - 1]
            if prev.state in AIRBORNE and prev.telemetry.enu is not None:
                d = float(np.linalg.norm((prev.telemetry.enu - v.plan.home_enu)[:2]))
                if d > LAUNCH_CLEAR_D_MIN * self.fleet.d_min or prev.state not in ("to hold",):
                    go.set()
            return

    def _try_start(self) -> None:
        if self.start_set.is_set() or not all(v.state == "holding" for v in self.vehicles):
            return
        if not all(self.trackers[v.name].span_s > 1.1 * 2 * math.pi / max(abs(self.trackers[v.name].omega), 1e-3)
                   for v in self.vehicles):
            return
        sc = self.fleet.scenario.limits  # type: ignore[attr-defined]
        cands = []
        for v in self.vehicles:
            rel = v.plan.mission.release
            tr = self.trackers[v.name]
            lim = self.limits[v.name]
            ratio = self.ratios[v.name].value or 1.0
            theta = angle_of(rel.release_point_enu, rel.hold_centre_enu)
            on_circle = rel.hold_centre_enu[:2] + tr.radius * np.array([math.cos(theta), math.sin(theta)])
            p_rel = np.array([on_circle[0], on_circle[1], rel.hold_centre_enu[2]])
            lead = float(np.linalg.norm(rel.lead_in_start_enu - p_rel)) + rel.lead_in_m
            # keep 1.5 m/s of authority at both ends for the lead-in trim (wind, release timing)
            v_hi = min(sc.v_max, lim.airspeed_max * ratio) - 1.5
            v_lo = max(sc.v_min, lim.airspeed_min * ratio) + 1.5
            cands.append(Candidate(v.name, tr.passes(theta), lead, rel.ground_speed_m_s, v_lo, v_hi,
                                   v.clock.boot_at, v.clock.rate))
        choice = choose_start(cands, time.monotonic(), margin_s=3.0)
        if choice is None:
            return
        self.start_choice = choice
        self.clock.t0_boot.update(choice.t0_boot)
        self.release_boot.update(choice.release_boot)
        self.start_set.set()
        speeds = ", ".join(f"{n} {s:.1f} m/s" for n, s in choice.lead_in_speed.items())
        self.say(f"start chosen: t0 in {(choice.wall - time.monotonic()) * self.vehicles[0].clock.rate:.1f} s "
                 f"(vehicle time); lead-in ground speeds {speeds}")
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
        self.say("launch order: " + ", ".join(v.name for v in self._order))
        for v in self.vehicles:
            self.launch_go[v.name] = threading.Event()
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

    def _restore_tuning(self) -> None:
        """Give every vehicle back the guidance parameters --tune-guidance changed (said when it fails)."""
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
            "vehicles": vehicles,
            "events": self.events,
        }
        write_json(self.opt.out_dir / "flight.json", summary)
        if self.opt.figures and tracks:
            try:
                from mavplan.fly.figures import write_figures

                write_figures(self, tracks, flown, self.opt.out_dir)
            except Exception as exc:  # figures never fail a flight
                self.say(f"figures not written: {type(exc).__name__}: {exc}")
        return summary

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


class _Aborted(Exception):
    """The fleet is being made safe; a pilot thread stops."""
