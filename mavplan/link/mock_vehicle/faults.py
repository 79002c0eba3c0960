"""Fault injection of the mock vehicle's link: loss, duplication, reordering, delay, rejections.

``LinkFaults`` says what happens to the messages of one direction,
``FaultInjector`` makes the seeded per-message decisions, ``Rejection`` makes
the vehicle answer an upload with a chosen MAV_MISSION_RESULT.  Reboots,
silence and signing are vehicle behaviour (``MockVehicleConfig.reboot_at``,
``silent``, ``signing_key``), applied by ``protocol.MockVehicle`` and
``server`` respectively.
"""

from __future__ import annotations

import random
from dataclasses import dataclass


@dataclass(frozen=True)
class LinkFaults:
    """Faults applied to every MAVLink message going one way.

    ``loss``, ``duplicate`` and ``reorder`` are probabilities per message;
    ``delay_s`` delays every message by that many seconds; a reordered message
    is held back a further ``reorder_hold_s`` so the messages after it overtake.
    """

    loss: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    delay_s: float = 0.0
    reorder_hold_s: float = 0.05

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate", "reorder"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"LinkFaults.{name} = {value!r}, expected a probability in [0, 1]")
        if self.delay_s < 0 or self.reorder_hold_s < 0:
            raise ValueError("LinkFaults delays must be >= 0 s")

    @property
    def active(self) -> bool:
        return bool(self.loss or self.duplicate or self.reorder or self.delay_s)


@dataclass(frozen=True)
class Rejection:
    """Answer uploads with ``result`` (a MAV_MISSION_RESULT).

    ``seq=None`` rejects the MISSION_COUNT; otherwise the item with that seq.
    ``mission_type=None`` applies to every plan type; ``times=None`` to every
    upload, else only to the first ``times`` uploads it matches.
    """

    result: int
    seq: int | None = None
    mission_type: int | None = None
    times: int | None = None




class FaultInjector:
    """Seeded per-message decisions: drop, duplicate, reorder, delay.

    ``decide(name)`` returns the delays (seconds from now) at which copies of
    the message are released: ``[]`` drops it, two entries duplicate it.  The
    same seed and the same message sequence give the same decisions.
    """

    def __init__(self, faults: LinkFaults, seed: int):
        self.faults = faults
        self._rng = random.Random(seed)
        self.log: list[tuple[str, str]] = []  # (message name, action)

    def decide(self, name: str) -> list[float]:
        f = self.faults
        if not f.active:
            return [0.0]
        # Always draw the same number of random values so one decision does not shift the next.
        r_loss, r_dup, r_reorder = self._rng.random(), self._rng.random(), self._rng.random()
        if r_loss < f.loss:
            self.log.append((name, "drop"))
            return []
        first = f.delay_s + (f.reorder_hold_s if r_reorder < f.reorder else 0.0)
        copies = [first]
        action = "reorder" if r_reorder < f.reorder else ("delay" if f.delay_s else "pass")
        if r_dup < f.duplicate:
            copies.append(f.delay_s)
            action += "+duplicate"
        self.log.append((name, action))
        return copies
