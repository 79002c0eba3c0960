"""Put the on-board clock keeper on a vehicle: the applet and its UAV's timing table, by MAVFTP, verified.

:func:`install_applet` checks that the vehicle runs Lua scripts (SCR_ENABLE 1,
SCR_HEAP_SIZE at least :data:`MIN_HEAP_BYTES`), puts ``mavplan_clock.lua`` and
the table (as ``mavplan_clock.txt``) into its scripts directory with MAVFTP,
each verified by size, CRC32 and a read-back (:meth:`~mavplan.link.ftp.FtpClient.put`),
restarts scripting (MAV_CMD_SCRIPTING) and waits, bounded, for the applet's
MVP_ parameters, then sets MVP_ENABLE 1 (the applet reads its table only when
enabled) until its ready STATUSTEXT ``MVP: v1: <uav>, N rows, ...`` and puts
MVP_ENABLE back.  It changes no SCR_ parameter:
where scripting is off or its heap too small it refuses, naming the parameter
and what to do (setting SCR_ENABLE takes a reboot, which is the user's call).
``mavplan fly --onboard-clock`` runs it in the preflight, ``mavplan upload
--onboard-clock`` after the verified upload (docs/onboard.md).
"""

from __future__ import annotations

import queue
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from mavplan.fly.onboard import APPLET, TABLE_NAME
from mavplan.link.bus import Link
from mavplan.link.ftp import FtpClient, PutResult
from mavplan.link.params import ParamClient, restart_scripting

#: The smallest SCR_HEAP_SIZE (bytes) the applet is given to run in.  Not measured on a vehicle yet: the
#: applet holds the whole trajectory table (81 rows for the bundled plans) in Lua tables; ArduPlane SITL's
#: default (204800 bytes here) runs it.
MIN_HEAP_BYTES = 150_000
#: Wall seconds to wait for the applet's ready STATUSTEXT after the scripting restart (x the vehicle's speed-up
#: does not apply: the applet loads a few rows per update, some tenths of a second of vehicle time).
READY_TIMEOUT_S = 20.0


class InstallRefused(Exception):
    """The vehicle cannot take the applet now (the reason and what to do in the message)."""


@dataclass
class Installed:
    """The applet on one vehicle: the files put and verified, and the applet's ready text (None: not waited)."""

    uav: str
    files: list[PutResult] = field(default_factory=list)
    ready_text: str | None = None
    ready_s: float = 0.0

    def said(self) -> str:
        """One line: each file's name and size, the CRC32s, the ready text."""
        names = ", ".join(f"{p.path.rsplit('/', 1)[-1]} {p.size} B" for p in self.files)
        crcs = ", ".join(f"0x{p.crc32:08x}" for p in self.files)
        back = " and read back" if all(p.read_back for p in self.files) else ""
        text = f"{self.uav}: on-board clock: {names} put and verified (size, CRC32 {crcs}{back})"
        if self.ready_text is not None:
            text += f"; scripting restarted, the applet is ready after {self.ready_s:.1f} s: {self.ready_text!r}"
        return text


def check_scripting(values: dict[str, float], name: str, *, min_heap_bytes: int = MIN_HEAP_BYTES) -> None:
    """Refuse (:class:`InstallRefused`) unless ``values`` (SCR_ENABLE, SCR_HEAP_SIZE as read) let the applet run."""
    if "SCR_ENABLE" not in values:
        raise InstallRefused(f"{name}: --onboard-clock: this firmware has no Lua scripting (no SCR_ENABLE parameter; "
                             "PX4 and boards with 1 MB of flash have none): fly without --onboard-clock")
    if int(values["SCR_ENABLE"]) != 1:
        raise InstallRefused(f"{name}: --onboard-clock: Lua scripting is off (SCR_ENABLE {values['SCR_ENABLE']:g}): set "
                             "SCR_ENABLE 1 and reboot the vehicle (scripting starts at boot), then run again")
    heap = values.get("SCR_HEAP_SIZE")
    if heap is not None and heap < min_heap_bytes:
        raise InstallRefused(f"{name}: --onboard-clock: SCR_HEAP_SIZE {heap:g} bytes is too little for the applet "
                             f"(at least {min_heap_bytes}): set SCR_HEAP_SIZE {min_heap_bytes} or more and reboot")


def install_applet(link: Link, target_system: int, target_component: int, name: str, table: str, *,
                   restart: bool = True, ready_timeout_s: float = READY_TIMEOUT_S,
                   say: Callable[[str], None] | None = None) -> Installed:
    """Put the applet and ``table`` (the UAV's ``<uav>.clock.txt`` text) on vehicle ``name``, verified; with
    ``restart`` restart scripting and wait (at most ``ready_timeout_s`` wall s) for the applet's ready text.

    Raises InstallRefused (scripting off, too little heap, the applet not ready and why), FtpError / ParamError
    on a transfer that failed.
    """
    with ParamClient(link, target_system, target_component) as params:
        check_scripting(params.read(["SCR_ENABLE", "SCR_HEAP_SIZE"]), name)
    out = Installed(name)
    with FtpClient(link, target_system, target_component) as ftp:
        folder = ftp.scripts_dir()
        out.files.append(ftp.put(f"{folder}/{TABLE_NAME}", table.encode("utf-8")))
        out.files.append(ftp.put(f"{folder}/{APPLET.name}", APPLET.read_bytes()))
    if not restart:
        return out
    texts = link.subscribe(target_system)
    params = ParamClient(link, target_system, target_component)
    enable: float | None = None
    try:
        started = time.monotonic()
        if not restart_scripting(link, target_system, target_component):
            raise InstallRefused(f"{name}: --onboard-clock: MAV_CMD_SCRIPTING (restart) not accepted: reboot the "
                                 "vehicle to start the applet")
        if say:
            say(f"{name}: scripting restarted (MAV_CMD_SCRIPTING); waiting up to {ready_timeout_s:g} s for the applet: "
                "its MVP_ parameters, then (MVP_ENABLE 1 for the check, put back after) its 'MVP: v1: ...' STATUSTEXT")
        while enable is None:  # the applet's chunk ran: it made its parameters (the table is read once enabled)
            if time.monotonic() - started > ready_timeout_s:
                raise InstallRefused(f"{name}: --onboard-clock: no MVP_ENABLE parameter within {ready_timeout_s:g} s "
                                     "of the scripting restart: the applet does not run (its STATUSTEXTs say why)")
            enable = params.read(["MVP_ENABLE"]).get("MVP_ENABLE")
        if enable < 0.5:
            params.set("MVP_ENABLE", 1.0)
        seen: list[str] = []
        while (left := started + ready_timeout_s - time.monotonic()) > 0:
            try:
                msg = texts.get(timeout=min(0.2, left))
            except queue.Empty:
                continue
            if msg.get_type() != "STATUSTEXT":
                continue
            text = str(msg.text).rstrip("\0")
            if text.startswith("MVP: v1: not running") or text.startswith("MVP: error") or text.startswith("Lua: "):
                raise InstallRefused(f"{name}: --onboard-clock: the applet does not run: {text!r}")
            if text.startswith(f"MVP: v1: {name},"):
                out.ready_text, out.ready_s = text, time.monotonic() - started
                return out
            if text.startswith("MVP: v1: "):
                raise InstallRefused(f"{name}: --onboard-clock: the applet read another UAV's table: {text!r}")
            seen.append(text)
        last = f" (last STATUSTEXT {seen[-1]!r})" if seen else " (no STATUSTEXT heard)"
        raise InstallRefused(f"{name}: --onboard-clock: no 'MVP: v1: {name}, ...' from the applet within "
                             f"{ready_timeout_s:g} s of the scripting restart{last}")
    finally:
        if enable is not None and enable < 0.5:
            params.set("MVP_ENABLE", enable)  # off again: the flight (or the user) turns it on
        params.close()
        link.unsubscribe(texts)
