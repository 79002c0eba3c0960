"""Recording a flight: one ``.tlog`` per vehicle and the flight summary ``flight.json``.

A telemetry log (``.tlog``) is the format of MAVProxy, QGroundControl and
Mission Planner: each MAVLink packet as sent on the wire, preceded by its
receive time as a big-endian 64-bit count of microseconds since the Unix
epoch.  pymavlink's ``mavutil.mavlink_connection("x.tlog")`` reads it back,
MAVExplorer and QGC replay it.  Every message the vehicle sent and every
message we sent to it (commands, mission transfers, our heartbeats) is there.
"""

from __future__ import annotations

import struct
import threading
import time
from pathlib import Path


class TlogWriter:
    """Append MAVLink packets to a ``.tlog`` with their wall time (thread-safe)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file = open(self.path, "wb")  # noqa: SIM115 - closed by close()
        self._lock = threading.Lock()
        self.packets = 0

    def write(self, msg) -> None:
        buf = msg.get_msgbuf()
        if not buf:
            return
        stamp = struct.pack(">Q", int(time.time() * 1e6))
        with self._lock:
            if self._file.closed:
                return
            self._file.write(stamp + bytes(buf))
            self.packets += 1

    def close(self) -> None:
        with self._lock:
            if not self._file.closed:
                self._file.flush()
                self._file.close()


def record_sent(link, writers: dict[int, TlogWriter]) -> None:
    """Copy every message sent on ``link`` to the tlog of its target system (all tlogs: broadcasts).

    Uses pymavlink's ``send_callback``, called with each packed message.
    """

    def _sent(msg, *_args, **_kwargs) -> None:
        target = getattr(msg, "target_system", 0)
        for sysid, writer in writers.items():
            if target in (0, sysid):
                writer.write(msg)

    link.conn.mav.set_send_callback(_sent)
