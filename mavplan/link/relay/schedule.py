"""When the fault relay silences a link: outages scheduled on the *vehicle's* clock.

The relay reads the vehicle's MAVLink stream as it passes (it keeps reading it
while the link is silenced, as a jammed ground station's radio would not, but
the vehicle still flies on its own clock) and places each outage on two kinds
of instants:

* ``boot:S`` -- the vehicle's boot time S seconds (SYSTEM_TIME /
  GLOBAL_POSITION_INT / ATTITUDE ``time_boot_ms``);
* ``seq:N`` -- the vehicle's boot time when its mission first reported item
  ``N`` or later as current (MISSION_CURRENT); a plan's release is its
  ``release_seq`` (``release`` when the relay is given it);

each with an optional ``+S`` / ``-S`` offset in vehicle seconds.  An outage is
``FROM[,TO]``: ``TO`` is another instant, ``+S`` (a duration from ``FROM``, in
vehicle seconds) or left out (silent until the relay stops).  Example, 60 s of
vehicle time starting 20 s after the release (item 5)::

    seq:5+20,+60

and from before the release (the hold, item 4) to the end::

    seq:4
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

from mavplan.errors import InputError, Problem

_INSTANT = re.compile(r"^(boot|seq|release)(?::(\d+(?:\.\d*)?))?([+-]\d+(?:\.\d*)?)?$")
_DURATION = re.compile(r"^\+(\d+(?:\.\d*)?)$")
EXPECTED = ("FROM[,TO] with FROM boot:S, seq:N or release (each with an optional +S/-S in vehicle seconds) "
            "and TO one of those, +S (a duration) or nothing (to the end)")


@dataclass(frozen=True)
class Instant:
    """A moment on the vehicle's clock: ``kind`` "boot" (``value`` s), "seq" (item ``value`` first current)
    or "release" (the release item, given to the relay), plus ``offset_s`` vehicle seconds."""

    kind: str
    value: float = 0.0
    offset_s: float = 0.0

    def resolve(self, seq_boot: dict[int, float], release_seq: int | None) -> float | None:
        """The vehicle boot time (s) of this instant, None while not known yet (its item not reached)."""
        if self.kind == "boot":
            return self.value + self.offset_s
        seq = release_seq if self.kind == "release" else int(self.value)
        if seq is None:
            return None
        reached = [b for s, b in seq_boot.items() if s >= seq]
        return min(reached) + self.offset_s if reached else None


@dataclass(frozen=True)
class Outage:
    """One scheduled silence: from ``start`` until ``end`` (an instant), or ``duration_s`` after ``start``,
    or (both None) until the relay stops."""

    start: Instant
    end: Instant | None = None
    duration_s: float | None = None
    text: str = ""

    def window(self, seq_boot: dict[int, float], release_seq: int | None) -> tuple[float, float] | None:
        """(start, end) in the vehicle's boot seconds (end inf: to the end); None while the start is not known."""
        t0 = self.start.resolve(seq_boot, release_seq)
        if t0 is None:
            return None
        if self.duration_s is not None:
            return t0, t0 + self.duration_s
        if self.end is not None:
            t1 = self.end.resolve(seq_boot, release_seq)
            return t0, math.inf if t1 is None else t1
        return t0, math.inf


def _instant(text: str, whole: str, option: str) -> Instant:
    m = _INSTANT.match(text.strip())
    if not m:
        raise InputError(Problem(option, whole, EXPECTED))
    kind, value, offset = m.group(1), m.group(2), m.group(3)
    if (kind == "release") != (value is None):
        raise InputError(Problem(option, whole, EXPECTED))
    return Instant(kind, float(value or 0.0), float(offset or 0.0))


def parse_outage(text: str, option: str = "--outage") -> Outage:
    """An :class:`Outage` from ``FROM[,TO]`` (module docstring); InputError naming ``option`` otherwise."""
    head, sep, tail = text.partition(",")
    start = _instant(head, text, option)
    if not sep or not tail.strip():
        return Outage(start, text=text)
    d = _DURATION.match(tail.strip())
    if d:
        return Outage(start, duration_s=float(d.group(1)), text=text)
    return Outage(start, end=_instant(tail, text, option), text=text)


class VehicleClock:
    """What the relay knows of the vehicle's time: its latest boot time and when each item first became current."""

    def __init__(self) -> None:
        self.boot_s: float | None = None
        self.seq: int | None = None
        self.seq_boot: dict[int, float] = {}

    def on_message(self, msg) -> None:
        """Update from one message the vehicle sent (anything without a clock is ignored)."""
        kind = msg.get_type()
        boot_ms = getattr(msg, "time_boot_ms", None) if kind in ("SYSTEM_TIME", "GLOBAL_POSITION_INT", "ATTITUDE") else None
        if boot_ms is not None:
            boot = float(boot_ms) / 1000.0
            if self.boot_s is not None and boot < self.boot_s - 5.0:  # the vehicle rebooted: its items start again
                self.seq_boot.clear()
            self.boot_s = boot
        elif kind == "MISSION_CURRENT" and self.boot_s is not None:
            self.seq = int(msg.seq)
            self.seq_boot.setdefault(self.seq, self.boot_s)
