"""The fault relay's sockets: bytes passed between a ground station and a vehicle, silenced on schedule.

One :class:`FaultRelay` stands between one ground station and one vehicle,
TCP or UDP on either side.  It forwards the bytes as they come (MAVLink
signing and sequence numbers pass untouched), parses the vehicle's stream to
follow its clock (:class:`~mavplan.link.relay.schedule.VehicleClock`) and,
while an :class:`~mavplan.link.relay.schedule.Outage` is on, drops everything
in both directions.  ``delay_s`` adds a fixed latency (wall seconds, each
direction).  Each outage as it happened is kept (:class:`OutageRecord`).

Sides, as pymavlink URLs:

* vehicle: ``tcp:HOST:PORT`` (ArduPilot SITL's 5760), ``udpout:HOST:PORT``
  (a vehicle that listens, as the mock vehicle does) or ``udpin:HOST:PORT``
  (a vehicle that sends to that port, as PX4 SITL does);
* ground station: ``tcpin:HOST:PORT`` (the station opens ``tcp:HOST:PORT``),
  ``udpin:HOST:PORT`` (it opens ``udpout:HOST:PORT``) or ``udpout:HOST:PORT``
  (it listens there with ``udpin``).  Port 0: a free port, see :attr:`FaultRelay.url`.
"""

from __future__ import annotations

import heapq
import select
import socket
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from mavplan.errors import InputError, Problem
from mavplan.link.connection import mavlink
from mavplan.link.relay.schedule import Outage, VehicleClock

VEHICLE_SCHEMES = ("tcp", "udpout", "udpin")
GCS_SCHEMES = ("tcpin", "udpin", "udpout")
#: Seconds between attempts to (re)connect to a TCP vehicle.
RECONNECT_S = 0.5


@dataclass(frozen=True)
class OutageRecord:
    """One silence as it happened: vehicle boot seconds and wall (UNIX) seconds; end None while it lasts."""

    text: str
    start_boot_s: float | None
    start_wall: float
    end_boot_s: float | None = None
    end_wall: float | None = None

    def to_json(self) -> dict:
        return {"outage": self.text, "start_boot_s": self.start_boot_s, "end_boot_s": self.end_boot_s,
                "start_wall": self.start_wall, "end_wall": self.end_wall}


def split_url(url: str, schemes: Sequence[str], option: str) -> tuple[str, str, int]:
    """(scheme, host, port) of ``url``; InputError naming ``option`` unless its scheme is one of ``schemes``."""
    scheme, _, rest = url.strip().replace("://", ":").partition(":")
    host, _, port = rest.rpartition(":")
    if scheme not in schemes or not host or not port.isdigit() or not 0 <= int(port) < 65536:
        raise InputError(Problem(option, url, " or ".join(f"{s}:HOST:PORT" for s in schemes)))
    return scheme, host, int(port)


class FaultRelay:
    """A relay between a ground station and a vehicle that silences the link on the vehicle's clock.

    A context manager (``start`` / ``stop``); one thread.  ``outages``: the
    schedule; ``release_seq``: the mission item an ``release`` instant means;
    ``on_event``: one line per outage start and end (from the relay's thread).
    """

    def __init__(self, vehicle_url: str, listen_url: str = "udpin:127.0.0.1:0", *, outages: Sequence[Outage] = (),
                 delay_s: float = 0.0, release_seq: int | None = None,
                 on_event: Callable[[str], None] | None = None, name: str = "vehicle"):
        if delay_s < 0:
            raise InputError(Problem("--delay", delay_s, "a latency >= 0 s"))
        self.vehicle = split_url(vehicle_url, VEHICLE_SCHEMES, "--vehicle")
        self.gcs = split_url(listen_url, GCS_SCHEMES, "--listen")
        self.outages = list(outages)
        self.delay_s = float(delay_s)
        self.release_seq = release_seq
        self.name = name
        self.clock = VehicleClock()
        self.forwarded = {"to_gcs": 0, "to_vehicle": 0, "dropped": 0}  # packets (UDP) / reads (TCP)
        self._on_event = on_event
        self._records: list[OutageRecord] = []
        self._silent_by: int | None = None  # index of the outage silencing the link now
        self._lock = threading.Lock()
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self._queue: list[tuple[float, int, str, bytes]] = []
        self._n = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"fault relay {name}", daemon=True)
        # ground station side
        scheme, host, port = self.gcs
        self._gcs_listen: socket.socket | None = None
        self._gcs_tcp: socket.socket | None = None
        self._gcs_udp: socket.socket | None = None
        self._gcs_addr: tuple[str, int] | None = None
        if scheme == "tcpin":
            self._gcs_listen = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            self._gcs_listen.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            self._gcs_listen.bind((host, port))
            self._gcs_listen.listen(1)
            self._gcs_listen.setblocking(False)
            self.url = f"tcp:{host}:{self._gcs_listen.getsockname()[1]}"
        else:
            self._gcs_udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            if scheme == "udpin":
                self._gcs_udp.bind((host, port))
                self.url = f"udpout:{host}:{self._gcs_udp.getsockname()[1]}"
            else:
                self._gcs_udp.bind(("127.0.0.1" if host in ("127.0.0.1", "localhost") else "0.0.0.0", 0))
                self._gcs_addr = (host, port)
                self.url = f"udpin:{host}:{port}"
            self._gcs_udp.setblocking(False)
        # vehicle side
        vscheme, vhost, vport = self.vehicle
        self._veh_tcp: socket.socket | None = None
        self._veh_udp: socket.socket | None = None
        self._veh_addr: tuple[str, int] | None = None
        self._next_connect = 0.0
        if vscheme != "tcp":
            self._veh_udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            if vscheme == "udpin":
                self._veh_udp.bind((vhost, vport))
            else:
                self._veh_addr = (vhost, vport)
            self._veh_udp.setblocking(False)

    # ------------------------------------------------------------------ lifecycle

    def start(self) -> FaultRelay:
        if not self._thread.is_alive():
            self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5.0)
        with self._lock:
            if self._silent_by is not None:
                self._end_record()
        for s in (self._gcs_listen, self._gcs_tcp, self._gcs_udp, self._veh_tcp, self._veh_udp):
            if s is not None:
                s.close()

    def __enter__(self) -> FaultRelay:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # ------------------------------------------------------------------ views (any thread)

    @property
    def silenced(self) -> bool:
        return self._silent_by is not None

    def records(self) -> list[OutageRecord]:
        """Every outage so far, in order (the last one's end None while it lasts)."""
        with self._lock:
            return list(self._records)

    # ------------------------------------------------------------------ schedule

    def _update_silence(self) -> None:
        boot = self.clock.boot_s
        active = None
        if boot is not None:
            for i, outage in enumerate(self.outages):
                window = outage.window(self.clock.seq_boot, self.release_seq)
                if window is not None and window[0] <= boot < window[1]:
                    active = i
                    break
        if active == self._silent_by:
            return
        with self._lock:
            if self._silent_by is not None:
                self._end_record()
            if active is not None:
                rec = OutageRecord(self.outages[active].text, boot, time.time())
                self._records.append(rec)
                self._say(f"{self.name}: link silenced at vehicle time {boot:.1f} s ({rec.text})")
            self._silent_by = active

    def _end_record(self) -> None:
        rec = self._records[-1]
        boot = self.clock.boot_s
        self._records[-1] = OutageRecord(rec.text, rec.start_boot_s, rec.start_wall, boot, time.time())
        lasted = "" if boot is None or rec.start_boot_s is None else f" after {boot - rec.start_boot_s:.1f} s"
        self._say(f"{self.name}: link restored at vehicle time {boot if boot is not None else float('nan'):.1f} s{lasted}")
        self._silent_by = None

    def _say(self, text: str) -> None:
        if self._on_event is not None:
            self._on_event(text)

    # ------------------------------------------------------------------ forwarding

    def _pass(self, direction: str, data: bytes, now: float) -> None:
        if self._silent_by is not None:
            self.forwarded["dropped"] += 1
            return
        if self.delay_s <= 0:
            self._write(direction, data)
            return
        self._n += 1
        heapq.heappush(self._queue, (now + self.delay_s, self._n, direction, data))

    def _write(self, direction: str, data: bytes) -> None:
        try:
            if direction == "to_gcs":
                if self._gcs_tcp is not None:
                    self._gcs_tcp.sendall(data)
                elif self._gcs_udp is not None and self._gcs_addr is not None:
                    self._gcs_udp.sendto(data, self._gcs_addr)
                else:
                    return
            else:
                if self._veh_tcp is not None:
                    self._veh_tcp.sendall(data)
                elif self._veh_udp is not None and self._veh_addr is not None:
                    self._veh_udp.sendto(data, self._veh_addr)
                else:
                    return
        except OSError:
            return  # the far side went away; the reading side notices
        self.forwarded[direction] += 1

    def _from_vehicle(self, data: bytes, now: float) -> None:
        try:
            msgs = self._parser.parse_buffer(data) or []
        except Exception:  # noqa: BLE001 - a malformed byte never stops the relay
            msgs = []
        for msg in msgs:
            if msg.get_type() != "BAD_DATA":
                self.clock.on_message(msg)
        self._update_silence()
        self._pass("to_gcs", data, now)

    def _connect_vehicle(self, now: float) -> None:
        if self._veh_tcp is not None or self.vehicle[0] != "tcp" or now < self._next_connect:
            return
        self._next_connect = now + RECONNECT_S
        try:
            s = socket.create_connection(self.vehicle[1:], timeout=RECONNECT_S)
        except OSError:
            return
        s.setblocking(False)
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._veh_tcp = s

    def _run(self) -> None:
        while not self._stop.is_set():
            now = time.monotonic()
            self._connect_vehicle(now)
            readable = [s for s in (self._gcs_listen, self._gcs_tcp, self._gcs_udp, self._veh_tcp, self._veh_udp) if s is not None]
            wait = 0.05
            if self._queue:
                wait = max(0.0, min(wait, self._queue[0][0] - now))
            try:
                ready, _, _ = select.select(readable, [], [], wait)
            except (OSError, ValueError):
                if self._stop.is_set():
                    return
                continue
            now = time.monotonic()
            for s in ready:
                self._read(s, now)
            self._update_silence()  # schedules on "boot" instants end even when the vehicle says nothing new
            while self._queue and self._queue[0][0] <= now:
                _, _, direction, data = heapq.heappop(self._queue)
                if self._silent_by is None:
                    self._write(direction, data)
                else:
                    self.forwarded["dropped"] += 1

    def _read(self, s: socket.socket, now: float) -> None:
        if s is self._gcs_listen:
            try:
                conn, _ = s.accept()
            except OSError:
                return
            conn.setblocking(False)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            if self._gcs_tcp is not None:
                self._gcs_tcp.close()
            self._gcs_tcp = conn
            return
        try:
            if s.type == socket.SOCK_DGRAM:
                data, addr = s.recvfrom(65536)
            else:
                data, addr = s.recv(65536), None
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            data, addr = b"", None
        if not data and s.type == socket.SOCK_STREAM:  # the peer closed
            s.close()
            if s is self._gcs_tcp:
                self._gcs_tcp = None
            else:
                self._veh_tcp = None
            return
        if s is self._veh_udp or s is self._veh_tcp:
            if s is self._veh_udp and self.vehicle[0] == "udpin":
                self._veh_addr = addr
            self._from_vehicle(data, now)
        else:
            if s is self._gcs_udp and self.gcs[0] == "udpin":
                self._gcs_addr = addr
            self._update_silence()
            self._pass("to_vehicle", data, now)
