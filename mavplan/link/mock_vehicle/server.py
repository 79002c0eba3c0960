"""The socket side: endpoints (one socket, one thread, one or more vehicles), ``MockFleet`` and ``serve``."""

from __future__ import annotations

import heapq
import select
import socket
import threading
import time
from collections.abc import Callable, Iterable

from mavplan.link.connection import mavlink, open_connection  # first: forces MAVLink 2
from mavplan.link.mock_vehicle.config import (
    AUTOPILOT_COMPONENT,
    LinkMode,
    MockVehicleConfig,
    Transport,
)
from mavplan.link.mock_vehicle.faults import FaultInjector
from mavplan.link.mock_vehicle.protocol import MockVehicle


def _free_udp_port(host: str) -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return s.getsockname()[1]


class _Endpoint:
    """One socket (one pymavlink connection) serving one or more vehicles, in one thread."""

    def __init__(self, configs: list[MockVehicleConfig], on_event: Callable[[str], None] | None):
        first = configs[0]
        for c in configs[1:]:
            if (c.host, c.mode, c.transport, c.signing_key, c.faults_in, c.faults_out, c.seed) != (
                first.host, first.mode, first.transport, first.signing_key, first.faults_in, first.faults_out, first.seed
            ):
                raise ValueError("vehicles sharing a port must share host, mode, transport, signing and faults")
        self.config = first
        if first.mode is LinkMode.LISTEN:
            scheme = "udpin" if first.transport is Transport.UDP else "tcpin"
            local_url = f"{scheme}:{first.host}:{first.port}"
        else:
            self.gcs_port = first.port or _free_udp_port(first.host)
            local_url = f"udpout:{first.host}:{self.gcs_port}"
        self.conn = open_connection(local_url, source_system=first.sysid, source_component=AUTOPILOT_COMPONENT,
                                    signing_key=first.signing_key)
        if first.mode is LinkMode.LISTEN:
            sock = self.conn.port if first.transport is Transport.UDP else self.conn.listen
            port = sock.getsockname()[1]
            self.gcs_url = f"{'udpout' if first.transport is Transport.UDP else 'tcp'}:{first.host}:{port}"
        else:
            self.gcs_url = f"udpin:{first.host}:{self.gcs_port}"
        self._inbound = FaultInjector(first.faults_in, first.seed)
        self._outbound = FaultInjector(first.faults_out, first.seed + 1_000_003)
        self._queue: list[tuple[float, int, str, object]] = []  # (release time, n, "in"/"out", payload)
        self._queue_n = 0
        self._seqs: dict[int, int] = {}
        self._send_lock = threading.Lock()
        self.vehicles: dict[int, MockVehicle] = {}
        for c in configs:
            if c.sysid in self.vehicles:
                raise ValueError(f"two vehicles with sysid {c.sysid} on one port")
            v = MockVehicle(c, self._send, on_event)
            v.url = self.gcs_url
            v._fault_logs = [self._inbound.log, self._outbound.log]
            self.vehicles[c.sysid] = v
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=f"mock-vehicle-{first.sysid}", daemon=True)

    # -- lifecycle

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=5)
        self.conn.close()

    # -- outgoing

    def _send(self, sysid: int, msg) -> None:
        """Pack ``msg`` as vehicle ``sysid`` (signed if configured) and release it through the faults."""
        with self._send_lock:
            mav = self.conn.mav
            mav.srcSystem, mav.srcComponent = sysid, AUTOPILOT_COMPONENT
            mav.seq = self._seqs.get(sysid, 0)
            buf = msg.pack(mav)
            self._seqs[sysid] = (mav.seq + 1) % 256
            delays = self._outbound.decide(msg.get_type())
            now = time.monotonic()
            for d in delays:
                if d <= 0:
                    self.conn.write(buf)
                else:
                    self._push(now + d, "out", buf)

    def _push(self, when: float, direction: str, payload) -> None:
        self._queue_n += 1
        heapq.heappush(self._queue, (when, self._queue_n, direction, payload))

    # -- incoming

    def _dispatch(self, msg, now: float) -> None:
        mavlink2 = msg.get_msgbuf()[0] == mavlink.PROTOCOL_MARKER_V2
        target = getattr(msg, "target_system", 0)
        target_comp = getattr(msg, "target_component", 0)
        if target_comp not in (0, AUTOPILOT_COMPONENT, mavlink.MAV_COMP_ID_MISSIONPLANNER):
            return
        for v in self.vehicles.values():
            if target in (0, v.sysid):
                v.handle(msg, now, mavlink2)

    def _receive(self, now: float) -> None:
        while True:
            msg = self.conn.recv_msg()
            if msg is None:
                return
            name = msg.get_type()
            if name == "BAD_DATA":
                if "signature" in str(getattr(msg, "reason", "")).lower():
                    for v in self.vehicles.values():
                        v.rejected_signatures += 1
                continue
            delays = self._inbound.decide(name)
            with self._send_lock:
                for d in delays:
                    self._push(now + d, "in", msg)

    def _tcp_peer_closed(self) -> bool:
        """mavtcpin never notices a closed client; peek, and fall back to accepting a new one."""
        port = getattr(self.conn, "port", None)
        if self.config.transport is not Transport.TCP or port is None:
            return False
        try:
            data = port.recv(1, socket.MSG_PEEK | socket.MSG_DONTWAIT)
        except BlockingIOError:
            return False
        except OSError:
            data = b""
        if data:
            return False
        port.close()
        self.conn.port = None
        self.conn.fd = self.conn.listen.fileno()
        return True

    def _run(self) -> None:
        while not self._stop.is_set():
            now = time.monotonic()
            wait = min([0.05] + [v.next_deadline(now) for v in self.vehicles.values()])
            with self._send_lock:
                if self._queue:
                    wait = min(wait, max(0.0, self._queue[0][0] - now))
            try:
                readable, _, _ = select.select([self.conn.fd], [], [], wait)
            except (OSError, ValueError):
                if self._stop.is_set():
                    return
                raise
            now = time.monotonic()
            if readable and not self._tcp_peer_closed():
                self._receive(now)
            due: list[tuple[str, object]] = []
            with self._send_lock:
                while self._queue and self._queue[0][0] <= now:
                    _, _, direction, payload = heapq.heappop(self._queue)
                    due.append((direction, payload))
            for direction, payload in due:
                if direction == "in":
                    self._dispatch(payload, now)
                else:
                    self.conn.write(payload)
            for v in self.vehicles.values():
                v.tick(now)


class MockFleet:
    """Runs mock vehicles in background threads; a context manager.

    Each config gets its own socket unless ``share_port`` is set (then all
    vehicles, with distinct sysids, answer on one socket) or several configs
    name the same non-zero ``port``.  ``on_event`` receives one line per
    finished transfer (from the vehicle thread).
    """

    def __init__(self, configs: Iterable[MockVehicleConfig], *, share_port: bool = False,
                 on_event: Callable[[str], None] | None = None):
        self.configs = list(configs)
        if not self.configs:
            raise ValueError("MockFleet needs at least one MockVehicleConfig")
        groups: dict[object, list[MockVehicleConfig]] = {}
        for i, c in enumerate(self.configs):
            key: object = "shared" if share_port else ((c.host, c.port, c.mode, c.transport) if c.port else i)
            groups.setdefault(key, []).append(c)
        self._endpoints: list[_Endpoint] = []
        try:
            for group in groups.values():
                self._endpoints.append(_Endpoint(group, on_event))
        except Exception:
            for ep in self._endpoints:
                ep.conn.close()
            raise
        by_sysid: dict[int, MockVehicle] = {}
        for ep in self._endpoints:
            for sysid, v in ep.vehicles.items():
                if sysid in by_sysid:
                    raise ValueError(f"sysid {sysid} used twice in the fleet")
                by_sysid[sysid] = v
        self.vehicles: list[MockVehicle] = [by_sysid[c.sysid] for c in self.configs]
        self._started = False

    @property
    def urls(self) -> list[str]:
        """For each config, in order: the URL a ground station opens to reach that vehicle."""
        return [v.url for v in self.vehicles]

    def vehicle(self, sysid: int) -> MockVehicle:
        for v in self.vehicles:
            if v.sysid == sysid:
                return v
        raise KeyError(sysid)

    def url(self, sysid: int) -> str:
        return self.vehicle(sysid).url

    def start(self) -> MockFleet:
        if not self._started:
            for ep in self._endpoints:
                ep.start()
            self._started = True
        return self

    def stop(self) -> None:
        for ep in self._endpoints:
            ep.stop()
        self._started = False

    def __enter__(self) -> MockFleet:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()


def serve(fleet: MockFleet, duration_s: float | None = None, stop: threading.Event | None = None) -> None:
    """Run ``fleet`` until ``duration_s`` has passed, ``stop`` is set, or Ctrl-C."""
    stop = stop or threading.Event()
    with fleet:
        try:
            stop.wait(duration_s)
        except KeyboardInterrupt:
            pass
