"""Parameters and reboots over a shared link: a small ParamClient, a bounded reboot, Lua scripting made ready.

* :class:`ParamClient` -- PARAM_REQUEST_READ / PARAM_SET with the echo
  checked (a set counts only when the vehicle reports the new value); PX4
  integer parameters travel bit for bit in PARAM_VALUE's float
  (MAV_PARAM_TYPE_INT32), ArduPilot sends every value as a plain float.
* :func:`reboot` -- MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN (param1 1), acked, then
  the vehicle is waited for until it is heard again from a fresh boot (its
  boot time starts again, or it was silent and beats again), bounded, and the
  wait said every 10 s.  ArduPilot SITL re-executes itself on a reboot: its
  TCP port closes and opens again, so a TCP link must reconnect
  (``Link(..., autoreconnect=True)``), and one started with ``--wipe`` comes
  back with its defaults file's parameters.
* :func:`prepare_scripting` -- ArduPilot Lua scripting on: ``SCR_ENABLE`` 1 and
  ``SCR_HEAP_SIZE`` at least what is asked, set with a reboot when needed
  (scripting starts only at boot); refused with the reason where the firmware
  has no scripting (no ``SCR_ENABLE``) or the heap cannot be had
  ("Unable to allocate scripting memory" after the reboot).
"""

from __future__ import annotations

import queue
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from mavplan.link.bus import Link
from mavplan.link.connection import mavlink

#: Wall seconds between the lines that say a reboot is still being waited for.
_SAY_EVERY_S = 10.0
#: Wall seconds without any message that count as the reboot's silence (a vehicle without a boot clock).
_SILENT_S = 3.0


class ParamError(Exception):
    """A parameter that could not be read or set (the name and what happened in the message)."""


def _param_id(msg) -> str:
    pid = msg.param_id
    return (pid if isinstance(pid, str) else pid.decode("ascii", "replace")).rstrip("\x00")


class ParamClient:
    """Parameters of one vehicle on ``link``; ``bytewise_ints``: PX4's INT32 encoding (module docstring)."""

    def __init__(self, link: Link, target_system: int, target_component: int = 1, *, bytewise_ints: bool = False,
                 timeout_s: float = 1.5, retries: int = 3):
        self.link = link
        self.target_system = target_system
        self.target_component = target_component
        self.bytewise_ints = bytewise_ints
        self.timeout_s = timeout_s
        self.retries = retries
        self.types: dict[str, int] = {}  # name -> MAV_PARAM_TYPE as the vehicle reported it
        self._queue = link.subscribe(target_system)

    def close(self) -> None:
        self.link.unsubscribe(self._queue)

    def __enter__(self) -> ParamClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _decode(self, msg) -> float:
        if self.bytewise_ints and msg.param_type in (mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_TYPE_UINT32,
                                                      mavlink.MAV_PARAM_TYPE_INT16, mavlink.MAV_PARAM_TYPE_INT8,
                                                      mavlink.MAV_PARAM_TYPE_UINT8, mavlink.MAV_PARAM_TYPE_UINT16):
            return float(struct.unpack("<i", struct.pack("<f", msg.param_value))[0])
        return float(msg.param_value)

    def _values(self, deadline: float):
        """PARAM_VALUE messages from the vehicle until ``deadline`` (monotonic)."""
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return
            try:
                msg = self._queue.get(timeout=remaining)
            except queue.Empty:
                return
            if msg.get_type() == "PARAM_VALUE" and msg.get_srcComponent() == self.target_component:
                yield msg

    def read(self, names: list[str] | tuple[str, ...]) -> dict[str, float]:
        """Each of ``names`` the vehicle has (the missing left out), every request re-sent up to ``retries`` times."""
        got: dict[str, float] = {}
        wanted = set(names)
        for _attempt in range(self.retries + 1):
            for name in sorted(wanted - set(got)):
                self.link.send("param_request_read", self.target_system, self.target_component, name.encode(), -1)
            for msg in self._values(time.monotonic() + self.timeout_s):
                name = _param_id(msg)
                if name in wanted:
                    got[name] = self._decode(msg)
                    self.types[name] = int(msg.param_type)
                if not wanted - set(got):
                    return got
        return got

    def get(self, name: str) -> float | None:
        """One parameter's value, None when the vehicle has no such parameter (no answer after the retries)."""
        return self.read([name]).get(name)

    def set(self, name: str, value: float) -> float:
        """Set ``name`` to ``value`` and return the value the vehicle reports back (equal within 1e-3 relative);
        ParamError when it never does."""
        kind = self.types.get(name)
        if kind is None:
            if self.get(name) is None:
                raise ParamError(f"{name}: the vehicle has no such parameter")
            kind = self.types[name]
        as_int = self.bytewise_ints and kind != mavlink.MAV_PARAM_TYPE_REAL32
        wire = struct.unpack("<f", struct.pack("<i", int(round(value))))[0] if as_int else float(value)
        seen = None
        for _attempt in range(self.retries + 1):
            self.link.send("param_set", self.target_system, self.target_component, name.encode(), wire, kind)
            for msg in self._values(time.monotonic() + self.timeout_s):
                if _param_id(msg) != name:
                    continue
                seen = self._decode(msg)
                if abs(seen - value) <= 1e-3 * max(1.0, abs(value)):
                    return seen
        raise ParamError(f"{name}: set to {value:g} but the vehicle reports {'nothing' if seen is None else f'{seen:g}'}")

    def set_many(self, values: dict[str, float]) -> dict[str, float]:
        """Set each parameter of ``values``; the previous values (for restoring them), read first."""
        before = self.read(list(values))
        missing = sorted(set(values) - set(before))
        if missing:
            raise ParamError(f"the vehicle has no parameter {', '.join(missing)}")
        for name, value in values.items():
            self.set(name, value)
        return before


@dataclass
class RebootResult:
    """A reboot as it went: wall seconds until the vehicle was heard again from a fresh boot."""

    seconds: float
    how: str  # what showed the fresh boot: "boot time restarted" / "heartbeat after silence"


def reboot(link: Link, target_system: int, target_component: int = 1, *, timeout_s: float = 90.0,
           say: Callable[[str], None] | None = None, name: str = "vehicle") -> RebootResult:
    """Reboot the vehicle and wait (at most ``timeout_s`` wall s, said every 10 s) until it is heard again.

    Raises ParamError when the reboot is refused (e.g. armed) or the vehicle does not come back in time.
    """
    q = link.subscribe(target_system)
    started = time.monotonic()
    try:
        last_boot: float | None = None
        accepted = False
        link.send("command_long", target_system, target_component, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                  float(mavlink.MAVLINK_MSG_ID_SYSTEM_TIME), 0, 0, 0, 0, 0, 0)
        for _attempt in range(4):
            link.send("command_long", target_system, target_component, mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 0,
                      1, 0, 0, 0, 0, 0, 0)
            deadline = time.monotonic() + 2.0
            while time.monotonic() < deadline:
                try:
                    msg = q.get(timeout=max(0.01, deadline - time.monotonic()))
                except queue.Empty:
                    break
                if getattr(msg, "time_boot_ms", None) is not None:
                    last_boot = msg.time_boot_ms / 1000.0
                if msg.get_type() == "COMMAND_ACK" and msg.command == mavlink.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN:
                    if msg.result != mavlink.MAV_RESULT_ACCEPTED:
                        entry = mavlink.enums["MAV_RESULT"].get(msg.result)
                        raise ParamError(f"{name}: reboot refused ({entry.name if entry else msg.result}; armed?)")
                    accepted = True
                    break
            if accepted:
                break
        if not accepted:
            raise ParamError(f"{name}: no COMMAND_ACK to MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN (4 tries)")
        if say:
            say(f"{name}: rebooting (MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN accepted); waiting up to {timeout_s:g} s for it")
        last_heard = time.monotonic()
        silent_seen = False
        next_say = time.monotonic() + _SAY_EVERY_S
        next_ask = 0.0
        while True:
            now = time.monotonic()
            if now - started > timeout_s:
                raise ParamError(f"{name}: not heard back from its reboot within {timeout_s:g} s")
            if say and now >= next_say:
                next_say = now + _SAY_EVERY_S
                say(f"{name}: still rebooting ({now - started:.0f} s, up to {timeout_s:g} s)")
            if now >= next_ask:  # its boot clock, asked for: a fresh boot answers with a smaller one
                next_ask = now + 0.5
                link.send("command_long", target_system, target_component, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                          float(mavlink.MAVLINK_MSG_ID_SYSTEM_TIME), 0, 0, 0, 0, 0, 0)
            try:
                msg = q.get(timeout=0.2)
            except queue.Empty:
                if time.monotonic() - last_heard > _SILENT_S:
                    if not silent_seen and link.autoreconnect:
                        link.reconnect_now()  # a TCP peer that came back on a new connection (SITL)
                        if say:
                            say(f"{name}: silent for {_SILENT_S:g} s after the reboot command: reconnecting {link.url}")
                    silent_seen = True
                continue
            last_heard = time.monotonic()
            boot = getattr(msg, "time_boot_ms", None)
            if boot is not None:
                if last_boot is not None and boot / 1000.0 < last_boot - 0.05:  # a boot clock never runs back
                    return RebootResult(time.monotonic() - started, "boot time restarted")
                last_boot = boot / 1000.0
            if msg.get_type() == "HEARTBEAT" and silent_seen and msg.type != mavlink.MAV_TYPE_GCS:
                return RebootResult(time.monotonic() - started, "heartbeat after silence")
    finally:
        link.unsubscribe(q)


def restart_scripting(link: Link, target_system: int, target_component: int = 1, *, timeout_s: float = 3.0) -> bool:
    """MAV_CMD_SCRIPTING STOP_AND_RESTART: scripting reloads its scripts directory without a reboot (new scripts
    uploaded while SCR_ENABLE was already 1); True when ACCEPTED."""
    q = link.subscribe(target_system)
    try:
        link.send("command_long", target_system, target_component, mavlink.MAV_CMD_SCRIPTING, 0,
                  float(mavlink.SCRIPTING_CMD_STOP_AND_RESTART), 0, 0, 0, 0, 0, 0)
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                msg = q.get(timeout=max(0.01, deadline - time.monotonic()))
            except queue.Empty:
                break
            if msg.get_type() == "COMMAND_ACK" and msg.command == mavlink.MAV_CMD_SCRIPTING:
                return bool(msg.result == mavlink.MAV_RESULT_ACCEPTED)
        return False
    finally:
        link.unsubscribe(q)


@dataclass
class ScriptingState:
    """What :func:`prepare_scripting` found and did; ``restore`` holds the values it changed (to put back)."""

    rebooted: bool = False
    restore: dict[str, float] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


class ScriptingRefused(Exception):
    """The vehicle cannot run Lua scripts (the reason in the message)."""


def prepare_scripting(params: ParamClient, *, heap_bytes: int = 100_000, reboot_ok: bool = True, reboot_timeout_s: float = 90.0,
                      say: Callable[[str], None] | None = None, name: str = "vehicle") -> ScriptingState:
    """Make the vehicle run Lua scripts at its next boot, rebooting it now when something had to change.

    ``heap_bytes``: the SCR_HEAP_SIZE the scripts need at least.  Raises :class:`ScriptingRefused` where
    the firmware has no scripting or refuses the heap, ParamError where a set or the reboot fails.
    """
    state = ScriptingState()
    values = params.read(["SCR_ENABLE", "SCR_HEAP_SIZE"])
    if "SCR_ENABLE" not in values:
        raise ScriptingRefused(f"{name}: this firmware has no Lua scripting (no SCR_ENABLE parameter; boards with "
                               "1 MB of flash are built without it)")
    change: dict[str, float] = {}
    if int(values["SCR_ENABLE"]) != 1:
        change["SCR_ENABLE"] = 1.0
    heap = values.get("SCR_HEAP_SIZE")
    if heap is not None and heap < heap_bytes:
        change["SCR_HEAP_SIZE"] = float(heap_bytes)
    if not change:
        state.notes.append(f"scripting on (SCR_ENABLE 1, SCR_HEAP_SIZE {heap:g} >= {heap_bytes} bytes)")
        return state
    state.restore = params.set_many(change)
    said = ", ".join(f"{k} {state.restore[k]:g} -> {v:g}" for k, v in change.items())
    state.notes.append(f"scripting: {said}")
    if say:
        say(f"{name}: {said}; scripting starts at boot: rebooting")
    if not reboot_ok:
        state.notes.append("scripting starts at the next boot (no reboot now)")
        return state
    texts = params.link.subscribe(params.target_system)
    try:
        result = reboot(params.link, params.target_system, params.target_component, timeout_s=reboot_timeout_s, say=say,
                        name=name)
        state.rebooted = True
        state.notes.append(f"rebooted in {result.seconds:.1f} s ({result.how})")
        deadline = time.monotonic() + 3.0
        while time.monotonic() < deadline:
            try:
                msg = texts.get(timeout=0.2)
            except queue.Empty:
                continue
            if msg.get_type() == "STATUSTEXT" and "Unable to allocate scripting memory" in msg.text:
                raise ScriptingRefused(f"{name}: too little memory for SCR_HEAP_SIZE {change.get('SCR_HEAP_SIZE', heap):g} "
                                       f"bytes (the vehicle says: {msg.text.rstrip(chr(0))})")
    finally:
        params.link.unsubscribe(texts)
    after = params.read(["SCR_ENABLE", "SCR_HEAP_SIZE"])
    for k, v in change.items():
        if abs(after.get(k, float("nan")) - v) > 1e-3 * max(1.0, v):
            raise ParamError(f"{name}: {k} is {after.get(k)} after the reboot, {v:g} was set (a SITL started with "
                             "--wipe takes its defaults file again on every reboot)")
    return state
