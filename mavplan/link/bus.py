"""The link: one MAVLink 2 connection shared by the clients of every system reached through it.

Several clients may share one link (several SITL instances sending to one UDP
port): a :class:`Link` owns the socket, reads it on one thread and hands every
message to the subscribers of the system that sent it, so a second system on
the same port can never be mistaken for the target.
"""

from __future__ import annotations

import contextlib
import queue
import threading
from typing import Any

from mavplan.link.connection import GCS_COMPONENT_ID, GCS_SYSTEM_ID, mavlink, open_connection


class Link:
    """One MAVLink 2 connection, shared by the clients of the systems reached through it.

    A reader thread receives every message and puts it on the queue of each
    subscriber of the message's source system (and of the wildcard
    subscribers); a heartbeat thread announces us as a ground station once a
    second (MAVSDK forgets a peer that stays silent for 10 s).  Sending is
    serialised by a lock, since pymavlink's sequence numbers and signing
    timestamps are not thread-safe.
    """

    def __init__(
        self,
        url: str,
        *,
        baud: int = 57600,
        signing_key: bytes | None = None,
        source_system: int = GCS_SYSTEM_ID,
        source_component: int = GCS_COMPONENT_ID,
        heartbeat_period: float = 1.0,
        autoreconnect: bool = False,
    ):
        self.url = url
        self.signing_key = signing_key
        self.conn = open_connection(
            url,
            baud=baud,
            signing_key=signing_key,
            source_system=source_system,
            source_component=source_component,
        )
        self._open_args: dict[str, Any] = {"baud": baud, "signing_key": signing_key, "source_system": source_system,
                           "source_component": source_component}
        #: TCP: open the connection again when the peer closes it (ArduPilot SITL re-executes itself on a reboot)
        self.autoreconnect = autoreconnect and url.strip().startswith("tcp:")
        self.reconnects = 0
        if self.autoreconnect:
            self._watch_close(self.conn)
        self.source_system = source_system
        self.source_component = source_component
        self._lock = threading.Lock()
        self._subscribers: dict[int | None, list[queue.Queue]] = {}
        self._subscribers_lock = threading.Lock()
        self._stop = threading.Event()
        #: Last HEARTBEAT seen per (sysid, compid), to name the systems on the link in errors.
        self.heard: dict[tuple[int, int], Any] = {}  # (sysid, compid) -> last HEARTBEAT
        self._heartbeat_period = heartbeat_period
        self._reader = threading.Thread(target=self._read_loop, name=f"mavlink-reader {url}", daemon=True)
        self._beater = threading.Thread(target=self._heartbeat_loop, name=f"gcs-heartbeat {url}", daemon=True)
        self._reader.start()
        self._beater.start()

    # -- lifecycle

    def close(self) -> None:
        self._stop.set()
        for thread in (self._reader, self._beater):
            if thread.is_alive() and thread is not threading.current_thread():
                thread.join(timeout=2.0)
        try:
            self.conn.close()
        except OSError:  # pragma: no cover - closing a dead socket
            pass

    def __enter__(self) -> Link:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- reconnecting (TCP)

    @staticmethod
    def _watch_close(conn) -> None:
        """Make pymavlink's TCP connection raise on EOF / reset instead of returning nothing forever."""
        def closed() -> None:
            raise _PeerClosed("the peer closed the TCP connection")

        conn.handle_eof = closed
        conn.handle_disconnect = closed

    def reconnect_now(self) -> None:
        """Drop the TCP connection so that the reader opens it again (a peer that restarted without closing
        it: ArduPilot SITL keeps its old socket open across the re-execution of a reboot)."""
        if self.autoreconnect:
            with contextlib.suppress(OSError):
                self.conn.close()

    def _reconnect(self) -> None:
        """Open the link again (every 0.5 s until it connects or the link is closed)."""
        with contextlib.suppress(OSError):
            self.conn.close()
        while not self._stop.is_set():
            try:
                conn = open_connection(self.url, **self._open_args)
            except OSError:
                self._stop.wait(0.5)
                continue
            self._watch_close(conn)
            with self._lock:
                self.conn = conn
            self.reconnects += 1
            return

    # -- sending

    def send(self, name: str, *args, **kwargs) -> None:
        """Send message ``name`` (``"mission_count"`` -> ``mav.mission_count_send``)."""
        if self._stop.is_set():
            return
        with self._lock:
            try:
                getattr(self.conn.mav, f"{name}_send")(*args, **kwargs)
            except _PeerClosed:
                pass  # the reader reconnects

    def send_heartbeat(self) -> None:
        self.send(
            "heartbeat",
            mavlink.MAV_TYPE_GCS,
            mavlink.MAV_AUTOPILOT_INVALID,
            0,
            0,
            mavlink.MAV_STATE_ACTIVE,
        )

    # -- receiving

    def subscribe(self, system_id: int | None) -> queue.Queue:
        """A queue of every message from ``system_id`` (None: from every system)."""
        q: queue.Queue = queue.Queue()
        with self._subscribers_lock:
            self._subscribers.setdefault(system_id, []).append(q)
        return q

    def unsubscribe(self, q: queue.Queue) -> None:
        with self._subscribers_lock:
            for queues in self._subscribers.values():
                if q in queues:
                    queues.remove(q)

    @property
    def rejected_signatures(self) -> int:
        """Packets dropped because they were unsigned or wrongly signed (0 without a key)."""
        signing = self.conn.mav.signing
        return signing.reject_count if signing.secret_key is not None else 0

    def _read_loop(self) -> None:
        while not self._stop.is_set():
            try:
                self._read(self.conn)
                return
            except (_PeerClosed, OSError, ValueError):
                if self._stop.is_set() or not self.autoreconnect:
                    return
                self._reconnect()

    def _read(self, conn) -> None:
        """Read ``conn`` until the link is closed; raises when a reconnecting link's peer goes away."""
        # Receiving and sending share pymavlink state through signing (timestamps) and, on a udpin
        # link, its set of peer addresses (recv adds to it while write iterates over it): lock then.
        # The socket is non-blocking, so the lock is held only while a packet is parsed.
        shared = self.signing_key is not None or getattr(conn, "udp_server", False)
        lock = self._lock if shared else contextlib.nullcontext()
        while not self._stop.is_set():
            try:
                with lock:
                    msg = conn.recv_msg()
            except (OSError, ValueError):
                if self._stop.is_set():
                    return
                if self.autoreconnect:
                    raise
                msg = None
            if msg is None:
                try:
                    conn.select(0.05)
                except (OSError, ValueError):  # pragma: no cover - socket closed under us
                    if self.autoreconnect and not self._stop.is_set():
                        raise
                    return
                continue
            if msg.get_type() == "BAD_DATA":
                continue
            src = msg.get_srcSystem()
            if msg.get_type() == "HEARTBEAT":
                self.heard[(src, msg.get_srcComponent())] = msg
            with self._subscribers_lock:
                targets = list(self._subscribers.get(src, ())) + list(self._subscribers.get(None, ()))
            for q in targets:
                q.put(msg)

    def _heartbeat_loop(self) -> None:
        while not self._stop.is_set():
            try:
                self.send_heartbeat()
            except OSError:  # pragma: no cover - e.g. serial unplugged
                pass
            self._stop.wait(self._heartbeat_period)

    def systems_heard(self) -> list[tuple[int, int, int]]:
        """(sysid, compid, MAV_AUTOPILOT) of every system that sent a heartbeat here."""
        return sorted((s, c, hb.autopilot) for (s, c), hb in list(self.heard.items()))


class _PeerClosed(OSError):
    """A TCP peer closed the connection (raised from pymavlink's EOF / reset handlers on a reconnecting link)."""

