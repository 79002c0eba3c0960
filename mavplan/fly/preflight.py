"""Preflight of one vehicle: everything that must hold before anything moves.

In order, each failure a sentence naming the vehicle (and the flight stops
with exit 1 before any vehicle is armed):

1. autopilot and type: the plan's firmware, MAV_TYPE_FIXED_WING;
2. GPS: a 3-D fix (GPS_RAW_INT fix_type >= 3) within ``gps_wait_s``;
3. home: HOME_POSITION within ``home_tolerance_m`` (horizontal) of the plan's
   home, since every mission item's relative altitude and the hold are laid
   out around it; its altitude's offset from the plan's home altitude is
   reported (``home_alt_offset_m``, + above), noted beyond ``home_alt_warn_m``
   and refused beyond ``home_alt_max_m`` (a relative-altitude mission flies
   its heights above the vehicle's home, and the flight judges them there:
   mavplan.fly.vehicle);
4. parameters: the adapter reads those that decide whether the mission is
   flyable and judges them against what the mission commands
   (:meth:`~mavplan.fly.firmware.Autopilot.judge_parameters`);
5. mission, fence and rally uploaded and verified by read-back
   (:meth:`MissionClient.upload_plan`).  A vehicle that is still booting
   (ArduPlane SITL answers MAV_MISSION_NO_SPACE for its first seconds, before
   its storage is up) is retried every ``boot_retry_s`` for up to
   ``boot_wait_s`` wall seconds; any other failure is final.

Both waits (GPS and home, a booting vehicle's storage) run on a
:class:`~mavplan.fly.waits.WaitBoard`: said when they start and every 10 s.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from mavplan.fly.firmware import Limits
from mavplan.fly.link_loss import LinkLossVerdict, describe_fix
from mavplan.fly.vehicle import Vehicle
from mavplan.fly.waits import Wait, WaitBoard, Waiting, WaitTimeout
from mavplan.link.client import MissionClient, MissionError, Timing
from mavplan.link.connection import mavlink
from mavplan.mission.builder import BuiltMission
from mavplan.mission.items import MissionType


@dataclass
class PreflightResult:
    """What preflight found on one vehicle; ``ok`` only without problems."""

    name: str
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    parameters: dict[str, float] = field(default_factory=dict)
    limits: Limits | None = None
    home_offset_m: float | None = None
    home_alt_offset_m: float | None = None  # the vehicle's home altitude minus the plan's (m)
    upload_attempts: int = 0
    #: what the vehicle does if the link drops in AUTO (None: not known for this firmware)
    link_loss: LinkLossVerdict | None = None
    #: parameter -> value to set for this flight only (restored after): --link-loss-continue
    for_flight: dict[str, float] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return not self.problems


_BOOT_STATES = {mavlink.MAV_STATE_UNINIT, mavlink.MAV_STATE_BOOT, mavlink.MAV_STATE_CALIBRATING}


#: Uploads tried again, said, after a failure that a busy vehicle also gives (:func:`_transient`).
TRANSIENT_UPLOAD_RETRIES = 2


def _transient(error: str) -> bool:
    """An upload failure a starved or busy vehicle gives as well as a broken one: PX4's generic MAV_MISSION_ERROR
    (its transfer timed out) or a transfer the vehicle stopped requesting."""
    return "MAV_MISSION_ERROR" in error or "stopped requesting" in error


def looks_booting(error: str, system_status: int | None, boot_s: float | None) -> bool:
    """True when an upload failure means "not ready yet": the vehicle says it is booting, or it is
    in its first minute and answers NO_SPACE / nothing (ArduPlane's storage is not up yet)."""
    if system_status in _BOOT_STATES:
        return True
    early = boot_s is not None and boot_s < 60.0
    return early and any(w in error for w in ("MAV_MISSION_NO_SPACE", "never requested", "no MISSION_ACK", "silent"))


def run_preflight(vehicle: Vehicle, client: MissionClient, mission, vehicle_settings, *, home_tolerance_m: float,
                  gps_wait_s: float = 60.0, boot_wait_s: float = 60.0, boot_retry_s: float = 3.0,
                  rebuild: Callable[[dict[str, float]], BuiltMission] | None = None,
                  board: WaitBoard | None = None, home_alt_warn_m: float = 10.0,
                  home_alt_max_m: float = 100.0,
                  link_failsafe: str = "refuse") -> PreflightResult:
    """Run the checks of the module docstring on ``vehicle``; never raises for a vehicle's failure.

    ``rebuild(options)`` builds this UAV's mission again with mission-builder options: where the
    vehicle's parameters ask for it (:meth:`~mavplan.fly.firmware.Autopilot.rebuild_options`, PX4's
    NAV_ACC_RAD) the rebuilt mission replaces ``vehicle.plan.mission`` before it is judged and uploaded.
    """
    res = PreflightResult(vehicle.name)
    try:
        _checks(res, vehicle, client, mission, vehicle_settings, home_tolerance_m=home_tolerance_m,
                gps_wait_s=gps_wait_s, boot_wait_s=boot_wait_s, boot_retry_s=boot_retry_s, rebuild=rebuild,
                board=board if board is not None else WaitBoard(lambda text: vehicle.log("wait", text)),
                home_alt_warn_m=home_alt_warn_m, home_alt_max_m=home_alt_max_m, link_failsafe=link_failsafe)
    except WaitTimeout as exc:
        res.problems.append(str(exc))
    return res


def _checks(res: PreflightResult, vehicle: Vehicle, client: MissionClient, mission, vehicle_settings, *,
            home_tolerance_m: float, gps_wait_s: float, boot_wait_s: float, boot_retry_s: float,
            rebuild: Callable[[dict[str, float]], BuiltMission] | None, board: WaitBoard,
            home_alt_warn_m: float, home_alt_max_m: float, link_failsafe: str) -> PreflightResult:
    t = vehicle.telemetry
    ap = vehicle.autopilot
    if t.autopilot is not None and t.autopilot != ap.firmware.mav_autopilot:
        entry = mavlink.enums["MAV_AUTOPILOT"].get(t.autopilot)
        res.problems.append(f"autopilot is {entry.name if entry else t.autopilot}, the plan is for {ap.firmware.value}")
        return res
    if t.vehicle_type is not None and t.vehicle_type != mavlink.MAV_TYPE_FIXED_WING:
        entry = mavlink.enums["MAV_TYPE"].get(t.vehicle_type)
        res.problems.append(f"vehicle type is {entry.name if entry else t.vehicle_type}, not MAV_TYPE_FIXED_WING")
        return res
    vehicle.request_streams()

    def gps_sees() -> str:
        if t.gps_fix is None:
            return "no GPS_RAW_INT yet"
        what = "no 3-D GPS fix" if t.gps_fix < 3 else "a 3-D fix, no HOME_POSITION"
        return f"{what} (GPS fix type {t.gps_fix}, {t.satellites} satellites)"

    waiting = board.open(Wait(f"{vehicle.name}'s 3-D GPS fix and home", gps_wait_s, "wall", sees=gps_sees,
                              option="--boot-wait"))
    while (t.gps_fix or 0) < 3 or t.home_enu is None:
        waiting.tick()
        if t.home_enu is None:
            vehicle.request_streams()
        time.sleep(0.5)
    waiting.close()
    assert t.home_enu is not None and t.home_lla is not None
    offset = float(np.linalg.norm((t.home_enu - vehicle.plan.home_enu)[:2]))
    res.home_offset_m = offset
    if offset > home_tolerance_m:
        res.problems.append(
            f"home is {offset:.0f} m from the plan's home (tolerance {home_tolerance_m:g} m, --home-tolerance): "
            "the mission's relative altitudes and hold are laid out around the plan's home"
        )
        return res
    plan_alt = vehicle.plan_home_alt_m
    res.home_alt_offset_m = dz = round(float(t.home_lla[2]) - plan_alt, 2) + 0.0  # + 0.0: no "-0.0"
    side = "above" if dz >= 0 else "below"
    said = (f"home altitude {t.home_lla[2]:.1f} m AMSL, {abs(dz):.1f} m {side} the plan's home ({plan_alt:.1f} m)")
    if abs(dz) > home_alt_max_m:
        res.problems.append(f"{said}: more than --home-alt-max {home_alt_max_m:g} m (a wrong home, or a plan for another "
                            "place: check the vehicle's GPS altitude and the scenario's vehicle.home; a larger "
                            "--home-alt-max flies it, its heights above the vehicle's home)")
        return res
    if abs(dz) > home_alt_warn_m:
        where = ("its heights are flown and judged above the vehicle's home" if vehicle.relative_heights
                 else "the mission's heights are AMSL: flown as planned, its height above this ground differs")
        res.notes.append(f"{said}, more than --home-alt-warn {home_alt_warn_m:g} m: {where}")

    values = vehicle.read_parameters(ap.parameter_names())
    options = ap.rebuild_options(values, mission) if rebuild is not None else {}
    if options and rebuild is not None:
        mission = rebuild(options)
        vehicle.plan.mission = mission
        said = ", ".join(f"{key} {value:g}" for key, value in options.items())
        res.notes.append(f"mission rebuilt for the vehicle's parameters ({said}), then judged and uploaded")
    verdict = ap.judge_parameters(values, mission, vehicle_settings)
    res.parameters, res.limits = verdict.values, verdict.limits
    res.notes += verdict.notes
    if verdict.problems:
        res.problems += verdict.problems
        return res
    if not judge_link_loss(res, ap.judge_link_loss(verdict.values), link_failsafe):
        return res

    deadline = time.monotonic() + boot_wait_s
    booting: Waiting | None = None
    seen: dict[str, str] = {}
    while True:
        res.upload_attempts += 1
        if ap.clear_before_upload:
            try:
                client.clear(MissionType.MISSION)
            except MissionError as exc:
                vehicle.log("upload", f"clearing the old mission failed ({exc}); uploading anyway")
        result = client.upload_plan(mission.plan)
        if result.verified:
            if booting is not None:
                booting.close()
            res.notes += result.notes
            vehicle.log("upload", f"mission, fence, rally verified ({result.seconds:.1f} s, attempt {res.upload_attempts})")
            return res
        error = result.error or "not verified"
        if looks_booting(error, t.system_status, t.boot_s) and time.monotonic() + boot_retry_s < deadline:
            vehicle.log("upload", f"vehicle still booting ({error}); retrying in {boot_retry_s:g} s")
            seen["upload"] = f"attempt {res.upload_attempts}: {error}"
            if booting is None:
                booting = board.open(Wait(f"{vehicle.name}'s mission storage (still booting)", boot_wait_s, "wall",
                                          sees=lambda: seen["upload"], option="--boot-wait"))
            booting.tick()
            time.sleep(boot_retry_s)
            continue
        if _transient(error) and res.upload_attempts <= TRANSIENT_UPLOAD_RETRIES:
            # PX4 answers MAV_MISSION_ERROR when its transfer times out (4 PX4 SIH on 2 cores did, at other
            # items each time); a stalled transfer is the same on ArduPilot: again, said, at most twice
            vehicle.log("upload", f"attempt {res.upload_attempts} failed ({error}); uploading again")
            board.say(f"{vehicle.name}: upload attempt {res.upload_attempts} failed ({error}); uploading again")
            time.sleep(1.0)
            continue
        res.problems.append(f"upload failed: {error}")
        return res


#: What ``link_failsafe`` may be: refuse a failsafe that would end the mission, suspend it for the flight
#: (--link-loss-continue), or keep it as it is (--keep-link-failsafe).
LINK_FAILSAFE_CHOICES = ("refuse", "suspend", "keep")


def judge_link_loss(res: PreflightResult, verdict: LinkLossVerdict | None, link_failsafe: str) -> bool:
    """Say what the vehicle does if the link drops in AUTO; False (a problem added) when that ends its mission
    mid-schedule and neither --link-loss-continue nor --keep-link-failsafe says what to do."""
    if verdict is None:
        return True
    res.link_loss = verdict
    res.notes.append(f"link loss in AUTO: {verdict.text}")
    if verdict.continues:
        return True
    if link_failsafe == "keep":
        res.notes.append(f"--keep-link-failsafe: a link loss ends its mission ({verdict.action}); the fleet's schedule "
                         "is not kept by a UAV that leaves it")
        return True
    if link_failsafe == "suspend" and verdict.fix:
        res.for_flight.update(verdict.fix)
        res.notes.append(f"--link-loss-continue: {describe_fix(verdict.fix, res.parameters)} for this flight only, "
                         "restored after it")
        return True
    fix = describe_fix(verdict.fix, res.parameters) if verdict.fix else "nothing known to set"
    res.problems.append(f"{verdict.text}: a link loss (a jammer's first target) would end its mission in the middle of "
                        f"the schedule. --link-loss-continue sets {fix} for this flight only and restores it after; "
                        "--keep-link-failsafe flies with the failsafe as it is")
    return False


def mission_client(vehicle: Vehicle) -> MissionClient:
    """A mission client for ``vehicle`` on its link (the vehicle's ids already known)."""
    client = MissionClient(vehicle.link, target_system=vehicle.sysid, target_component=vehicle.compid, timing=Timing())
    return client
