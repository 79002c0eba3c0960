"""What the vehicle's reader thread meets in a flight, without a socket: real MAVLink, framed and parsed.

:class:`QueueLink` is the subscription side of :class:`mavplan.link.client.Link` (one queue per
vehicle) and records what is sent; :func:`parsed` packs a message with pymavlink and parses it back
byte by byte, as the link delivers it.
"""

from __future__ import annotations

import queue
import time
from collections.abc import Callable
from typing import Any

from mavplan.link.connection import mavlink


class QueueLink:
    """The link's subscription side: the test puts messages in ``q``; ``sent`` holds (name, args) sent."""

    def __init__(self, answer: Callable[[str, tuple], list[Any]] | None = None) -> None:
        self.q: queue.Queue = queue.Queue()
        self.sent: list[tuple[str, tuple]] = []
        self._answer = answer

    def subscribe(self, sysid):
        return self.q

    def unsubscribe(self, q) -> None:
        pass

    def send(self, name: str, *args) -> None:
        self.sent.append((name, args))
        for reply in self._answer(name, args) if self._answer else []:
            self.q.put(reply)


def parsed(msg):
    """``msg`` as pymavlink parses it off the wire (system 1, component 1)."""
    enc = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    parser = mavlink.MAVLink(None)
    out = None
    for byte in msg.pack(enc):
        out = parser.parse_char(bytes([byte])) or out
    assert out is not None
    return out


def wait_for(condition: Callable[[], bool], what: str, timeout_s: float = 5.0) -> None:
    """Wait (at most ``timeout_s`` wall s) until the reader thread has done ``what``."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, f"the vehicle's reader never {what} in {timeout_s:g} s"
        time.sleep(0.01)
