"""The vehicle at the other end: found by its heartbeat, and the messages to and from it.

A :class:`VehicleChannel` is one vehicle, the *target*, on a shared
:class:`~mavplan.link.bus.Link`, identified by its system and component id.
It finds the target by its HEARTBEAT (asking for one at once with
MAV_CMD_REQUEST_MESSAGE), checks its autopilot against the plan's firmware,
and gives the transfers built on it (:mod:`mavplan.link.transfer`) what they
wait on: the target's messages, addressed to us, each wait bounded by a
deadline (no polling with sleeps), and a cancel that wakes any wait.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass

from mavplan.link.bus import Link
from mavplan.link.connection import mavlink
from mavplan.link.errors import MissionCancelled, MissionError, autopilot_name
from mavplan.link.timing import DEFAULT_TIMING, Timing
from mavplan.mission.items import Firmware, MissionType

_WAKE = object()  # put on a channel's queue to wake it (cancel)

#: HEARTBEAT ``system_status`` of a vehicle that has not finished starting up.  ArduPlane
#: sends MAV_STATE_CALIBRATING until "ArduPilot Ready" (then STANDBY) and, meanwhile,
#: answers MISSION_COUNT with MAV_MISSION_NO_SPACE ("Only 0 items are supported"):
#: its mission storage is not set up yet.
BOOTING_STATES = frozenset({mavlink.MAV_STATE_UNINIT, mavlink.MAV_STATE_BOOT, mavlink.MAV_STATE_CALIBRATING})


def state_name(system_status: int | None) -> str:
    """``MAV_STATE_STANDBY`` for 3, etc. (``no heartbeat`` for None)."""
    if system_status is None:
        return "no heartbeat"
    entry = mavlink.enums["MAV_STATE"].get(system_status)
    return entry.name if entry else f"MAV_STATE({system_status})"


@dataclass(frozen=True)
class VehicleInfo:
    """What the target's HEARTBEAT said."""

    system_id: int
    component_id: int
    autopilot: int
    vehicle_type: int
    signed: bool

    @property
    def autopilot_name(self) -> str:
        return autopilot_name(self.autopilot)



class VehicleChannel:
    """One vehicle on a :class:`Link`: its heartbeat, its firmware, and the messages it sends us.

    ``target_system`` None means "the first autopilot that sends a heartbeat"
    (a single vehicle on the link); ``target_component`` None means any
    component whose heartbeat names an autopilot (usually 1, MAV_COMP_ID_AUTOPILOT1).
    """

    def __init__(
        self,
        link: Link,
        *,
        target_system: int | None = None,
        target_component: int | None = None,
        timing: Timing = DEFAULT_TIMING,
    ):
        self.link = link
        self.target_system = target_system
        self.target_component = target_component
        self.timing = timing
        self.vehicle: VehicleInfo | None = None
        self._queue = link.subscribe(target_system)
        self._cancelled = threading.Event()
        #: The plan type of the transfer running, told OPERATION_CANCELLED on cancel.
        self._active_type: MissionType | None = None
        #: Called with a line for the operator when something takes a while (a booting vehicle).
        self.on_note: Callable[[str], None] | None = None

    def note(self, text: str) -> None:
        """Tell the operator ``text`` now (through ``on_note``, if set)."""
        if self.on_note is not None:
            self.on_note(text)

    def close(self) -> None:
        self.link.unsubscribe(self._queue)

    # -- cancelling

    def cancel(self) -> None:
        """Stop the running transfer: the vehicle is told OPERATION_CANCELLED, the call raises."""
        self._cancelled.set()
        self._queue.put(_WAKE)

    def _check_cancel(self) -> None:
        if self._cancelled.is_set():
            if self._active_type is not None and self.vehicle is not None:
                self._send("mission_ack", mavlink.MAV_MISSION_OPERATION_CANCELLED, int(self._active_type))
            raise MissionCancelled("cancelled by the operator")

    # -- heartbeat

    def wait_heartbeat(self, timeout: float | None = None) -> VehicleInfo:
        """Wait for the target's HEARTBEAT and remember its ids and autopilot."""
        timeout = self.timing.heartbeat_timeout if timeout is None else timeout
        deadline = time.monotonic() + timeout
        self.link.send_heartbeat()  # a udpin vehicle learns our address from it
        self.request_heartbeat()
        while True:
            msg = self._receive(deadline, {"HEARTBEAT"}, filter_target=False)
            if msg is None:
                raise MissionError(self._no_heartbeat_message(timeout))
            if self.target_component is not None and msg.get_srcComponent() != self.target_component:
                continue
            if msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID or msg.type == mavlink.MAV_TYPE_GCS:
                continue  # another ground station, a gimbal, a companion computer
            self.vehicle = VehicleInfo(
                system_id=msg.get_srcSystem(),
                component_id=msg.get_srcComponent(),
                autopilot=msg.autopilot,
                vehicle_type=msg.type,
                signed=bool(getattr(msg._header, "incompat_flags", 0) & mavlink.MAVLINK_IFLAG_SIGNED),
            )
            if self.target_system is None:
                # From now on listen to that system only.
                self.link.unsubscribe(self._queue)
                self._queue = self.link.subscribe(self.vehicle.system_id)
                self.target_system = self.vehicle.system_id
            self.target_component = self.vehicle.component_id
            return self.vehicle

    def request_heartbeat(self) -> None:
        """Ask the target for a HEARTBEAT now (MAV_CMD_REQUEST_MESSAGE) instead of waiting up to 1 s.

        Autopilots send HEARTBEAT at 1 Hz; REQUEST_MESSAGE is the protocol's way
        to get a message at once (the mock vehicle answers it; that ArduPilot and
        PX4 do is expected, not yet seen here in SITL).  Without a known target
        the request is broadcast (system 0).  A vehicle that ignores it is still
        found by its next regular heartbeat, as before.
        """
        target = self.target_system if self.target_system is not None else 0
        component = self.target_component if self.target_component is not None else 0
        self.link.send(
            "command_long", target, component, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
            mavlink.MAVLINK_MSG_ID_HEARTBEAT, 0, 0, 0, 0, 0, 0,
        )

    def _no_heartbeat_message(self, timeout: float) -> str:
        who = f"system {self.target_system}" if self.target_system is not None else "any autopilot"
        if self.target_component is not None:
            who += f" component {self.target_component}"
        text = f"no heartbeat from {who} on {self.link.url} within {timeout:g} s"
        heard = [s for s in self.link.systems_heard() if s[2] != mavlink.MAV_AUTOPILOT_INVALID]
        if heard:
            text += "; heard " + ", ".join(f"system {s} component {c} ({autopilot_name(a)})" for s, c, a in heard)
        rejected = self.link.rejected_signatures
        if rejected:
            text += f"; {rejected} packets dropped for a missing or wrong signature (check --signing-key)"
        return text

    def system_status(self) -> int | None:
        """The MAV_STATE of the target's latest HEARTBEAT (None before the first)."""
        if self.vehicle is None:
            return None
        heartbeat = self.link.heard.get((self.vehicle.system_id, self.vehicle.component_id))
        return None if heartbeat is None else int(heartbeat.system_status)

    def is_booting(self) -> bool:
        """Whether the target's latest HEARTBEAT says it is still starting up (:data:`BOOTING_STATES`)."""
        return self.system_status() in BOOTING_STATES

    def wait_until_booted(self, timeout: float | None = None) -> float:
        """Wait until a HEARTBEAT of the target says it finished booting; return the seconds waited.

        ``timeout`` (None: ``timing.boot_timeout``) bounds the wait; past it
        :class:`MissionError` names the state the vehicle is stuck in.
        """
        timeout = self.timing.boot_timeout if timeout is None else timeout
        started = time.monotonic()
        deadline = started + timeout
        while self.is_booting():
            msg = self._receive(deadline, {"HEARTBEAT"})
            if msg is None:
                raise MissionError(
                    f"vehicle still booting after {timeout:g} s (HEARTBEAT system_status "
                    f"{state_name(self.system_status())})"
                )
        return time.monotonic() - started

    def check_firmware(self, firmware: Firmware) -> None:
        """Refuse a vehicle whose autopilot is the other firmware than the plan's."""
        vehicle = self.require_vehicle()
        known = {f.mav_autopilot: f for f in Firmware}
        if vehicle.autopilot == mavlink.MAV_AUTOPILOT_GENERIC:
            return  # MAVSDK's MissionRawServer and other generic peers take the mission as the plan has it
        if vehicle.autopilot not in known:
            raise MissionError(
                f"system {vehicle.system_id} is a {vehicle.autopilot_name} autopilot; "
                f"the plan is for {firmware.value}"
            )
        if known[vehicle.autopilot] is not firmware:
            raise MissionError(
                f"system {vehicle.system_id} runs {known[vehicle.autopilot].value} ({vehicle.autopilot_name}) "
                f"but the plan was built for {firmware.value}; rebuild it with --firmware "
                f"{known[vehicle.autopilot].value}"
            )

    # -- plumbing

    def require_vehicle(self) -> VehicleInfo:
        """The target's :class:`VehicleInfo`, waiting for its heartbeat the first time."""
        if self.vehicle is None:
            self.wait_heartbeat()
        assert self.vehicle is not None
        return self.vehicle

    def _send(self, name: str, *args) -> None:
        vehicle = self.require_vehicle()
        self.link.send(name, vehicle.system_id, vehicle.component_id, *args)

    def _drain(self) -> None:
        """Forget replies of earlier transfers still queued (late duplicates)."""
        while True:
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                return
            if item is _WAKE:
                self._queue.put(_WAKE)
                return

    def _receive(self, deadline: float, types: set[str], *, filter_target: bool = True):
        """The next message of one of ``types`` from the target, or None at ``deadline``."""
        while True:
            self._check_cancel()
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            try:
                msg = self._queue.get(timeout=remaining)
            except queue.Empty:
                return None
            if msg is _WAKE:
                continue
            if msg.get_type() not in types:
                continue
            if filter_target:
                if self.target_component is not None and msg.get_srcComponent() != self.target_component:
                    continue
                to_sys = getattr(msg, "target_system", 0)
                to_comp = getattr(msg, "target_component", 0)
                if to_sys not in (0, self.link.source_system) or to_comp not in (0, self.link.source_component):
                    continue  # addressed to another ground station
            return msg

    def describe_target(self) -> str:
        sysid = self.target_system if self.target_system is not None else "?"
        return f"{self.link.url} sysid {sysid}"
