"""Link relays for the campaign: a one-way latency and a late first contact between ``mavplan fly`` and a simulator.

* :class:`TcpRelay` (ArduPlane SITL): listens on a free loopback port for
  ``mavplan fly`` and connects to the simulator's SERIAL0 only after
  ``connect_after_s`` wall seconds.  ArduPlane SITL does not run until its
  first client connects, so this is also how a launch delay is given to it:
  that vehicle boots (and can arm) later.
* :class:`UdpRelay` (PX4 SIH): takes the instance's API link (PX4 sends to
  UDP 14540+N), and passes it on to ``mavplan fly`` listening on another
  port; what ``fly`` sends back goes to where PX4 sent from.

Every byte is held ``delay_s`` (wall) in each direction, in order.  Threads
are daemons; :meth:`close` ends them.
"""

from __future__ import annotations

import queue
import socket
import threading
import time


class _DelayedSender(threading.Thread):
    """Sends what :meth:`put` got ``delay_s`` later, in order, with ``send(data)``."""

    def __init__(self, send, delay_s: float, stop: threading.Event):
        super().__init__(daemon=True)
        self._send, self._delay, self._stop = send, delay_s, stop
        self._queue: queue.Queue = queue.Queue()

    def put(self, data: bytes) -> None:
        self._queue.put((time.monotonic() + self._delay, data))

    def run(self) -> None:
        while not self._stop.is_set():
            try:
                due, data = self._queue.get(timeout=0.2)
            except queue.Empty:
                continue
            wait = due - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            try:
                self._send(data)
            except OSError:
                if self._stop.is_set():
                    return


class TcpRelay:
    """``tcp:127.0.0.1:<port>`` for ``mavplan fly``, relayed to ``upstream_port`` (see the module docstring)."""

    def __init__(self, upstream_port: int, *, delay_s: float = 0.0, connect_after_s: float = 0.0):
        self.upstream_port = upstream_port
        self.delay_s, self.connect_after_s = delay_s, connect_after_s
        self._stop = threading.Event()
        self._listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._listener.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self._listener.bind(("127.0.0.1", 0))
        self._listener.listen(1)
        self._listener.settimeout(0.5)
        self.port = self._listener.getsockname()[1]
        self._sockets: list[socket.socket] = [self._listener]
        self.connected_at: float | None = None  # monotonic time of the upstream connection
        threading.Thread(target=self._serve, daemon=True).start()

    @property
    def url(self) -> str:
        return f"tcp:127.0.0.1:{self.port}"

    def _serve(self) -> None:
        started = time.monotonic()
        client = None
        while not self._stop.is_set() and client is None:
            try:
                client, _ = self._listener.accept()
            except (TimeoutError, OSError):
                continue
        if client is None:
            return
        client.settimeout(None)
        self._sockets.append(client)
        wait = self.connect_after_s - (time.monotonic() - started)
        if wait > 0:
            self._stop.wait(wait)
        upstream = None
        deadline = time.monotonic() + 20.0
        while upstream is None and not self._stop.is_set():
            try:
                upstream = socket.create_connection(("127.0.0.1", self.upstream_port), timeout=2.0)
            except OSError:
                if time.monotonic() > deadline:
                    client.close()
                    return
                time.sleep(0.2)
        if upstream is None:
            return
        upstream.settimeout(None)
        self._sockets.append(upstream)
        self.connected_at = time.monotonic()
        for src, dst in ((client, upstream), (upstream, client)):
            sender = _DelayedSender(dst.sendall, self.delay_s, self._stop)
            sender.start()
            threading.Thread(target=self._pump, args=(src, sender), daemon=True).start()

    def _pump(self, src: socket.socket, sender: _DelayedSender) -> None:
        while not self._stop.is_set():
            try:
                data = src.recv(65536)
            except OSError:
                return
            if not data:
                return
            sender.put(data)

    def close(self) -> None:
        self._stop.set()
        for s in self._sockets:
            try:
                s.close()
            except OSError:
                pass


class UdpRelay:
    """PX4's API link from ``vehicle_port`` to ``udpin:127.0.0.1:<port>`` for ``mavplan fly``, both ways delayed."""

    def __init__(self, vehicle_port: int, *, delay_s: float = 0.0):
        self.delay_s = delay_s
        self._stop = threading.Event()
        self._vehicle_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._vehicle_side.bind(("127.0.0.1", vehicle_port))
        self._vehicle_side.settimeout(0.5)
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        probe.bind(("127.0.0.1", 0))
        self.port = probe.getsockname()[1]  # where mavplan fly listens
        probe.close()
        self._fly_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._fly_side.bind(("127.0.0.1", 0))
        self._fly_side.settimeout(0.5)
        self._vehicle_addr: tuple[str, int] | None = None
        to_fly = _DelayedSender(lambda d: self._fly_side.sendto(d, ("127.0.0.1", self.port)), delay_s, self._stop)
        to_vehicle = _DelayedSender(self._to_vehicle, delay_s, self._stop)
        for t in (to_fly, to_vehicle):
            t.start()
        threading.Thread(target=self._pump, args=(self._vehicle_side, to_fly, True), daemon=True).start()
        threading.Thread(target=self._pump, args=(self._fly_side, to_vehicle, False), daemon=True).start()

    @property
    def url(self) -> str:
        return f"udpin:127.0.0.1:{self.port}"

    def _to_vehicle(self, data: bytes) -> None:
        if self._vehicle_addr is not None:
            self._vehicle_side.sendto(data, self._vehicle_addr)

    def _pump(self, sock: socket.socket, sender: _DelayedSender, from_vehicle: bool) -> None:
        while not self._stop.is_set():
            try:
                data, addr = sock.recvfrom(65536)
            except (TimeoutError, OSError):
                continue
            if from_vehicle:
                self._vehicle_addr = addr
            sender.put(data)

    def close(self) -> None:
        self._stop.set()
        for s in (self._vehicle_side, self._fly_side):
            try:
                s.close()
            except OSError:
                pass
