"""What ``mavplan fly`` needs to know about an autopilot firmware: one :class:`Autopilot` per firmware.

The flight logic (preflight, launch, synchronized start, clock keeping,
safety) is written once against this interface; ``mavplan.fly.ardupilot``
implements it for ArduPlane, and a PX4 adapter slots in beside it.  An
adapter never blocks on the link itself: it says *what* to send
(:class:`Command`) and how to read what the vehicle reports; the
:class:`~mavplan.fly.vehicle.Vehicle` sends and waits.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

from mavplan.fly.link_loss import LinkLossVerdict
from mavplan.mission.items import Firmware


@dataclass(frozen=True)
class Command:
    """One MAV_CMD as COMMAND_LONG: the command id and its seven params."""

    command: int
    params: tuple[float, float, float, float, float, float, float] = (0, 0, 0, 0, 0, 0, 0)
    name: str = ""


@dataclass(frozen=True)
class Limits:
    """The vehicle's own limits that bound what the controller may command (m/s, m, deg)."""

    airspeed_min: float
    airspeed_max: float
    switch_distance_m: float  # how far before a waypoint the firmware moves to the next one
    loiter_radius_m: float | None = None
    roll_limit_deg: float | None = None


@dataclass(frozen=True)
class FlightParameter:
    """A vehicle parameter ``mavplan fly`` sets before take-off and restores after the flight (its unit's)."""

    name: str
    value: float
    why: str


@dataclass
class ParameterVerdict:
    """The parameters read from one vehicle and what is wrong with them for this mission."""

    values: dict[str, float]
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    limits: Limits | None = None


class Autopilot(ABC):
    """A firmware's modes, commands and parameters, as far as flying a mavplan mission needs them."""

    firmware: Firmware

    # -- modes

    # The flight uses three mode names whatever the firmware calls them: "AUTO" (fly the mission),
    # "LOITER" (circle where it is) and "RTL"; an adapter maps them both ways.  The hold is released
    # by MissionClient.set_current, which tries DO_SET_MISSION_CURRENT and falls back to the
    # MISSION_SET_CURRENT message (PX4 answers the command UNSUPPORTED).

    @abstractmethod
    def mode_name(self, custom_mode: int, base_mode: int) -> str:
        """The name of a HEARTBEAT mode: "AUTO", "LOITER", "RTL" for those three, else the firmware's own."""

    @abstractmethod
    def set_mode(self, mode: str) -> Command:
        """The command that switches to ``mode`` ("AUTO", "LOITER", "RTL")."""

    def is_mode(self, mode: str, custom_mode: int, base_mode: int) -> bool:
        return self.mode_name(custom_mode, base_mode) == mode

    # -- commands

    def arm(self) -> Command:
        from mavplan.link.connection import mavlink

        return Command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, (1, 0, 0, 0, 0, 0, 0), "arm")

    @abstractmethod
    def change_airspeed(self, airspeed_m_s: float) -> Command:
        """MAV_CMD_DO_CHANGE_SPEED as the firmware takes it for an airspeed target."""

    @property
    def clear_before_upload(self) -> bool:
        """True: MISSION_CLEAR_ALL before each upload (PX4 keeps a finished mission's end index when the
        same mission is uploaded again, and then refuses to arm: "Mission finished, landed")."""
        return False

    # -- clock keeping (mavplan.fly.clock)

    #: How fast the airframe changes its speed under this firmware (m/s^2), for the clock keeper's averaged
    #: plan (``smooth_s`` = (v_max - v_min) / it); None: not measured, the plan is followed as it is.
    speed_change_m_s2: float | None = None
    #: How far ahead (s of the vehicle's time) the clock keeper commands the plan's speed.
    command_lead_s: float = 6.0
    #: True: airspeed commands from the wind triangle with the measured wind (else ground speed / measured ratio)
    airspeed_from_wind: bool = False
    #: True: the keeper's feed-forward stops at the schedule's end (the plan's last speed; ClockKeeper.end_feedforward)
    end_feedforward: bool = False
    #: --timed-hold: vehicle seconds from the ack of a mission uploaded in flight until the firmware's timer of a
    #: NAV_LOITER_TIME hold starts (None: the firmware has no timed hold ``fly`` can use)
    timed_hold_lag_s: float | None = None

    def timed_hold_mission(self, items: list, hold_seq: int, duration_s: float) -> list:
        """``items`` with the hold ``hold_seq`` made a hold that ends on board after ``duration_s`` (--timed-hold)."""
        raise NotImplementedError(f"{self.firmware.value} has no timed hold")

    # -- telemetry

    @abstractmethod
    def stream_rates_hz(self) -> dict[int, float]:
        """MAVLink message id -> rate (Hz, in the vehicle's time) to request with SET_MESSAGE_INTERVAL."""

    # -- parameters

    @abstractmethod
    def parameter_names(self) -> list[str]:
        """The parameters that decide whether a mission is flyable (read before flight)."""

    @abstractmethod
    def judge_parameters(self, values: dict[str, float], mission, vehicle_settings) -> ParameterVerdict:
        """Compare the parameters with what ``mission`` (a BuiltMission) commands; problems stop the flight."""

    def rebuild_options(self, values: dict[str, float], mission) -> dict[str, float]:
        """Mission-builder options that make ``mission`` match the vehicle's parameters ``values``, where it
        was built for other values the builder can follow (empty: fly it as built)."""
        return {}

    def flight_parameters(self, values: dict[str, float], mission) -> list[FlightParameter]:
        """Parameters to set for this flight only (restored after it), from the vehicle's decoded ``values`` and
        ``mission`` (a BuiltMission); none by default."""
        return []

    def booting(self, status_text: str) -> bool:
        """True when a refusal text means "not ready yet" (retry), not "refused" (stop)."""
        return False

    # -- link loss (mavplan.fly.link_loss)

    def judge_link_loss(self, values: dict[str, float]) -> LinkLossVerdict | None:
        """What the vehicle does if the ground link drops in AUTO, from its (decoded) parameters; None: not known
        for this firmware."""
        return None

    def int_parameter(self, name: str) -> bool:
        """True for a parameter the firmware sends and takes as an INT32 bit pattern in PARAM_VALUE's float (PX4)."""
        return False


def autopilot_for(firmware: Firmware) -> Autopilot:
    """The adapter of ``firmware``."""
    if firmware is Firmware.ARDUPILOT:
        from mavplan.fly.ardupilot import ArduPilot

        return ArduPilot()
    try:  # the PX4 adapter lives in mavplan.fly.px4 once written
        from mavplan.fly import px4  # type: ignore[attr-defined,unused-ignore]
    except ImportError:
        from mavplan.errors import InputError, Problem

        raise InputError(Problem("vehicle.firmware", firmware.value, "ardupilot (PX4 flight is not built yet)")) from None
    return px4.Px4()  # type: ignore[no-any-return,unused-ignore]
