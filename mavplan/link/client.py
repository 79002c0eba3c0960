"""A ground-station mission client: upload, download, clear and set-current over MAVLink 2.

The client speaks the MAVLink mission protocol (MAVLINK.md section 1) to one
vehicle, the *target*, identified by its system and component id on a link.
Several clients may share one link (several SITL instances sending to one UDP
port): a :class:`Link` owns the socket, reads it on one thread and hands every
message to the client of the system that sent it, so a second system on the
same port can never be mistaken for the target.

What the client does on the wire, and why (sources in MAVLINK.md):

* **Upload** (1.2, 1.5): ``MISSION_COUNT``; the vehicle drives the transfer by
  requesting items, and every ``MISSION_REQUEST`` *and* ``MISSION_REQUEST_INT``
  is answered with ``MISSION_ITEM_INT`` (ArduPilot requests with the float
  message, 2.1).  ``MISSION_COUNT`` is re-sent when item 0 was never requested
  (1.5 s, 5 retries, as QGC); duplicated requests are answered again.  An
  error ack is believed only when the vehicle stops making progress after it:
  ArduPilot sends INVALID_SEQUENCE for a duplicated item, and DENIED for a
  late request of an earlier download, while the upload goes on.  A believed
  error ends the upload with its MAV_MISSION_RESULT name; silence longer than
  the vehicle's own timeout (ArduPilot 8 s, PX4 5 s) ends it too; a "busy"
  answer to MISSION_COUNT (PX4 ERROR, ArduPilot DENIED) is retried.
* **Download** (1.3): ``MISSION_REQUEST_LIST`` -> ``MISSION_COUNT`` ->
  ``MISSION_REQUEST_INT`` per item (re-requested after 250 ms, 5 retries) ->
  final ``MISSION_ACK``.  A download the vehicle aborts (PX4 does on a late
  duplicate request) is started again, up to 5 times.
* **Verification**: after an upload the client reads every plan type back and
  compares item by item, with the tolerances the firmware's storage implies
  (:func:`readback_differences`).  Only a verified upload counts: uploads to
  ArduPilot are not atomic, and a lost final ack proves nothing either way.
* **Cancel** (1.4): :meth:`MissionClient.cancel` answers the vehicle with
  ``MISSION_ACK(OPERATION_CANCELLED)``.

All waits block on a queue fed by the link's reader thread, with the remaining
time as timeout: no polling with sleeps.
"""

from __future__ import annotations

import contextlib
import math
import queue
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

from mavplan.link.connection import GCS_COMPONENT_ID, GCS_SYSTEM_ID, mavlink, open_connection
from mavplan.mission.items import Firmware, MissionItem, MissionType, VehiclePlan

# --------------------------------------------------------------------------- names and errors


def result_name(code: int) -> str:
    """``MAV_MISSION_DENIED`` for 14, etc."""
    entry = mavlink.enums["MAV_MISSION_RESULT"].get(code)
    return entry.name if entry else f"MAV_MISSION_RESULT({code})"


def autopilot_name(code: int) -> str:
    entry = mavlink.enums["MAV_AUTOPILOT"].get(code)
    return entry.name if entry else f"MAV_AUTOPILOT({code})"


def mission_type_name(mission_type: int) -> str:
    return MissionType(mission_type).name.lower()


class MissionError(Exception):
    """A mission transfer failed; ``result`` is the vehicle's MAV_MISSION_RESULT when it sent one."""

    def __init__(self, message: str, result: int | None = None):
        super().__init__(message)
        self.result = result


class MissionCancelled(MissionError):
    """The transfer was cancelled from our side (``MissionClient.cancel``)."""


class _DownloadAborted(MissionError):
    """The vehicle ended a download with an error ack; the download may be started again."""


# --------------------------------------------------------------------------- timing


@dataclass(frozen=True)
class Timing:
    """Timeouts (s) and retry counts of the protocol; defaults are QGC's (MAVLINK.md 1.5).

    ``ack_timeout`` bounds each wait for a reply to MISSION_COUNT, REQUEST_LIST,
    CLEAR_ALL, SET_CURRENT and the final ack; ``item_timeout`` is the download
    re-request period; ``retries`` is how often a lost message is re-sent;
    ``vehicle_timeout`` (None: the firmware's own, 8 s ArduPilot / 5 s PX4)
    is how long an upload waits for the vehicle's next request before giving up.
    """

    ack_timeout: float = 1.5
    item_timeout: float = 0.25
    retries: int = 5
    vehicle_timeout: float | None = None
    heartbeat_timeout: float = 5.0

    def upload_silence(self, autopilot: int | None) -> float:
        if self.vehicle_timeout is not None:
            return self.vehicle_timeout
        if autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA:
            return 8.0
        return 5.0


# --------------------------------------------------------------------------- the link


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
        self.source_system = source_system
        self.source_component = source_component
        self._lock = threading.Lock()
        self._subscribers: dict[int | None, list[queue.Queue]] = {}
        self._subscribers_lock = threading.Lock()
        self._stop = threading.Event()
        #: Last HEARTBEAT seen per (sysid, compid), to name the systems on the link in errors.
        self.heard: dict[tuple[int, int], object] = {}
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

    # -- sending

    def send(self, name: str, *args, **kwargs) -> None:
        """Send message ``name`` (``"mission_count"`` -> ``mav.mission_count_send``)."""
        if self._stop.is_set():
            return
        with self._lock:
            getattr(self.conn.mav, f"{name}_send")(*args, **kwargs)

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
        conn = self.conn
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
                msg = None
            if msg is None:
                try:
                    conn.select(0.05)
                except (OSError, ValueError):  # pragma: no cover - socket closed under us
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


# --------------------------------------------------------------------------- results


@dataclass(frozen=True)
class VehicleInfo:
    """What the target's HEARTBEAT said."""

    system_id: int
    component_id: int
    autopilot: int
    vehicle_type: int
    signed: bool

    @property
    def autopilot_name(self) -> str:
        return autopilot_name(self.autopilot)


@dataclass
class TransferReport:
    """What one upload of one plan type saw on the wire (for notes and tests)."""

    mission_type: MissionType
    count: int
    count_sends: int = 0
    requests: int = 0
    duplicate_requests: int = 0
    tolerated_acks: list[str] = field(default_factory=list)
    acked: bool = False
    unconfirmed_error: str | None = None  # an error ack after the last item, left to the read-back


@dataclass
class UploadResult:
    """The outcome of uploading one UAV's plan: only ``verified`` means the vehicle has it.

    ``items`` counts the items per plan type that were to be uploaded;
    ``seconds`` is wall time from the first heartbeat wait to the end of the
    read-back; ``error`` says what failed, ``None`` when verified.
    """

    vehicle: str
    target: str
    items: dict[MissionType, int]
    verified: bool = False
    seconds: float = 0.0
    error: str | None = None
    system_id: int | None = None
    autopilot: str | None = None
    notes: list[str] = field(default_factory=list)
    dry_run: bool = False

    @property
    def ok(self) -> bool:
        return self.verified or (self.dry_run and self.error is None)


# --------------------------------------------------------------------------- read-back tolerance
#
# A read-back differs from the upload in ways that change nothing the vehicle
# does: params and z travel as float32, frames come back as the non-_INT twin,
# ArduPilot stores altitudes in whole centimetres and some params as integers,
# and each firmware drops params it ignores (MAVLINK.md 2.1, 2.3, 9).  The
# table below says, per firmware and command, how each of param1..4 is stored;
# both sides are mapped through it before comparing.  A clamped value (an
# ArduPilot acceptance radius over 255 m) is *not* forgiven: the vehicle would
# fly something else than the plan.

_FRAME_NON_INT = {
    mavlink.MAV_FRAME_GLOBAL_INT: mavlink.MAV_FRAME_GLOBAL,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT: mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
}


def _float32(value: float) -> float:
    """``value`` as the float32 a MAVLink param/z field carries."""
    return struct.unpack("<f", struct.pack("<f", value))[0]


def _keep(v: float) -> float:
    return _float32(v)


def _drop(_v: float) -> float:
    return 0.0  # the firmware ignores this param and does not store it


def _int(v: float) -> float:
    v = _float32(v)
    return float(math.trunc(v)) if math.isfinite(v) else v


def _sign(v: float) -> float:
    return -1.0 if v < 0 else 1.0


def _flag(v: float) -> float:
    return 1.0 if v > 0 else 0.0


def _yaw(v: float) -> float:
    """Yaw in degrees, wrapped to 0..360 as PX4 stores it (to 0.01 deg)."""
    return v if not math.isfinite(v) else round(_float32(v) % 360.0, 2) % 360.0


_C = mavlink
_ARDUPILOT_PARAMS = {
    _C.MAV_CMD_NAV_WAYPOINT: (_drop, _int, _int, _drop),
    _C.MAV_CMD_NAV_LOITER_UNLIM: (_drop, _drop, _int, _drop),
    _C.MAV_CMD_NAV_LOITER_TURNS: (_int, _drop, _int, _flag),
    _C.MAV_CMD_NAV_LOITER_TIME: (_int, _drop, _sign, _flag),
    _C.MAV_CMD_NAV_LOITER_TO_ALT: (_drop, _int, _drop, _flag),
    _C.MAV_CMD_NAV_TAKEOFF: (_int, _drop, _drop, _drop),
    _C.MAV_CMD_NAV_LAND: (_int, _drop, _drop, _drop),
    _C.MAV_CMD_NAV_RETURN_TO_LAUNCH: (_drop, _drop, _drop, _drop),
    _C.MAV_CMD_DO_LAND_START: (_drop, _drop, _drop, _drop),
    _C.MAV_CMD_DO_JUMP: (_int, _int, _drop, _drop),
    _C.MAV_CMD_DO_CHANGE_SPEED: (_int, _keep, _keep, _drop),
    _C.MAV_CMD_NAV_DELAY: (_keep, _int, _int, _int),
}
_PX4_PARAMS = {
    _C.MAV_CMD_NAV_WAYPOINT: (_keep, _keep, _drop, _yaw),
    _C.MAV_CMD_NAV_LOITER_UNLIM: (_drop, _drop, _keep, _yaw),
    _C.MAV_CMD_NAV_LOITER_TIME: (_keep, _flag, _keep, _flag),
    _C.MAV_CMD_NAV_LOITER_TO_ALT: (_flag, _keep, _drop, _flag),
    _C.MAV_CMD_NAV_TAKEOFF: (_drop, _drop, _drop, _yaw),
    _C.MAV_CMD_NAV_LAND: (_drop, _keep, _drop, _yaw),
    _C.MAV_CMD_DO_JUMP: (_int, _int, _keep, _keep),
    _C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION: (_int, _drop, _drop, _drop),
    _C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION: (_int, _drop, _drop, _drop),
    _C.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION: (_keep, _drop, _drop, _drop),
    _C.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION: (_keep, _drop, _drop, _drop),
    _C.MAV_CMD_NAV_RALLY_POINT: (_drop, _drop, _drop, _drop),
}
_ARDUPILOT_FENCE_RALLY = {
    _C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION: (_int, _drop, _drop, _drop),
    _C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION: (_int, _drop, _drop, _drop),
    _C.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION: (_keep, _drop, _drop, _drop),
    _C.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION: (_keep, _drop, _drop, _drop),
    _C.MAV_CMD_NAV_FENCE_RETURN_POINT: (_drop, _drop, _drop, _drop),
    _C.MAV_CMD_NAV_RALLY_POINT: (_drop, _drop, _drop, _drop),
}
_KEEP_ALL = (_keep, _keep, _keep, _keep)


def _stored_form(item: MissionItem, autopilot: int) -> MissionItem:
    """``item`` as the firmware keeps it, up to what the comparison tolerates."""
    ardupilot = autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    if autopilot == mavlink.MAV_AUTOPILOT_GENERIC:
        table: dict = {}
    elif ardupilot:
        table = _ARDUPILOT_PARAMS if item.mission_type == MissionType.MISSION else _ARDUPILOT_FENCE_RALLY
    else:
        table = _PX4_PARAMS
    maps = table.get(item.command, _KEEP_ALL)
    params = [f(v) for f, v in zip(maps, item.params)]
    frame = _FRAME_NON_INT.get(item.frame, item.frame)
    x, y, z = item.x, item.y, _float32(item.z)
    autocontinue = item.autocontinue
    if autopilot == mavlink.MAV_AUTOPILOT_PX4 and item.mission_type == MissionType.FENCE:
        autocontinue = 0  # PX4 keeps no autocontinue for fence items: they read back 0 (seen on PX4 SITL)
    if ardupilot:
        autocontinue = 1  # ArduPilot always reports 1
        if item.mission_type == MissionType.MISSION and frame in (mavlink.MAV_FRAME_MISSION, mavlink.MAV_FRAME_GLOBAL) and not (x or y):
            frame = mavlink.MAV_FRAME_GLOBAL  # DO items: frame 2 reads back as 0
        if not item.is_global and item.frame != mavlink.MAV_FRAME_GLOBAL:
            x = y = 0
            z = 0.0
        if item.mission_type == MissionType.FENCE:
            z = 0.0  # fence points carry no altitude
        elif item.mission_type == MissionType.RALLY:
            z = _int(z)  # AP_Rally keeps whole metres
        if item.seq == 0 and item.mission_type == MissionType.MISSION:
            # seq 0 is home and reads back as the vehicle's real home: only the command counts.
            frame, x, y, z, params = mavlink.MAV_FRAME_GLOBAL, 0, 0, 0.0, [0.0] * 4
    return replace(
        item, frame=frame, x=x, y=y, z=z, autocontinue=autocontinue, current=0,
        param1=params[0], param2=params[1], param3=params[2], param4=params[3],
    )


def readback_differences(sent: MissionItem, got: MissionItem, autopilot: int) -> list[str]:
    """Differences between an uploaded item and its read-back, beyond what storage explains.

    ``autopilot`` is the HEARTBEAT's MAV_AUTOPILOT of the vehicle that stored
    the item: ArduPilot and PX4 conventions as in the table above; a generic
    autopilot (MAVSDK's MissionRawServer) must return the item as sent, up to
    float32 transport.  ArduPilot's altitudes are compared to 1 cm (whole cm
    storage), others to 1 mm.
    """
    expected = _stored_form(sent, autopilot)
    observed = _stored_form(got, autopilot)
    z_abs = 0.0105 if autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA else 1e-3
    out = expected.differences(observed, param_rel=1e-6, z_abs=z_abs)
    if expected.autocontinue != observed.autocontinue:
        out.append(f"autocontinue {sent.autocontinue} != {got.autocontinue}")
    return out


def compare_plans(sent: list[MissionItem], got: list[MissionItem], autopilot: int) -> list[str]:
    """Readable differences between two item lists (count first, then item by item)."""
    if len(sent) != len(got):
        return [f"{len(got)} items on the vehicle, {len(sent)} uploaded"]
    problems: list[str] = []
    for a, b in zip(sent, got):
        for diff in readback_differences(a, b, autopilot):
            problems.append(f"seq {a.seq} ({a.command_name()}): {diff}")
    return problems


# --------------------------------------------------------------------------- the client

_UPLOAD_REPLIES = {"MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"}
_BUSY_RESULTS = {mavlink.MAV_MISSION_ERROR, mavlink.MAV_MISSION_DENIED}
_WAKE = object()  # put on a client's queue to wake it (cancel)


def _item_from_message(msg) -> MissionItem:
    return MissionItem(
        seq=msg.seq,
        frame=msg.frame,
        command=msg.command,
        current=msg.current,
        autocontinue=msg.autocontinue,
        param1=msg.param1,
        param2=msg.param2,
        param3=msg.param3,
        param4=msg.param4,
        x=msg.x,
        y=msg.y,
        z=msg.z,
        mission_type=getattr(msg, "mission_type", 0) or 0,
    )


class MissionClient:
    """Mission, fence and rally transfers with one vehicle on a :class:`Link`.

    ``target_system`` None means "the first autopilot that sends a heartbeat"
    (a single vehicle on the link); ``target_component`` None means any
    component whose heartbeat names an autopilot (usually 1, MAV_COMP_ID_AUTOPILOT1).
    """

    def __init__(
        self,
        link: Link,
        *,
        target_system: int | None = None,
        target_component: int | None = None,
        timing: Timing = Timing(),
    ):
        self.link = link
        self.target_system = target_system
        self.target_component = target_component
        self.timing = timing
        self.vehicle: VehicleInfo | None = None
        self.reports: list[TransferReport] = []
        self._queue = link.subscribe(target_system)
        self._cancelled = threading.Event()
        self._active_type: MissionType | None = None
        #: Called once per item first sent (upload) or received (download), for progress bars.
        self.on_item: Callable[[], None] | None = None
        #: What the last set_current used: "MAV_CMD_DO_SET_MISSION_CURRENT" or "MISSION_SET_CURRENT".
        self.set_current_via: str | None = None

    def close(self) -> None:
        self.link.unsubscribe(self._queue)

    # -- cancelling

    def cancel(self) -> None:
        """Stop the running transfer: the vehicle is told OPERATION_CANCELLED, the call raises."""
        self._cancelled.set()
        self._queue.put(_WAKE)

    def _check_cancel(self) -> None:
        if self._cancelled.is_set():
            if self._active_type is not None and self.vehicle is not None:
                self._send("mission_ack", mavlink.MAV_MISSION_OPERATION_CANCELLED, int(self._active_type))
            raise MissionCancelled("cancelled by the operator")

    # -- heartbeat

    def wait_heartbeat(self, timeout: float | None = None) -> VehicleInfo:
        """Wait for the target's HEARTBEAT and remember its ids and autopilot."""
        timeout = self.timing.heartbeat_timeout if timeout is None else timeout
        deadline = time.monotonic() + timeout
        self.link.send_heartbeat()  # a udpin vehicle learns our address from it
        self.request_heartbeat()
        while True:
            msg = self._receive(deadline, {"HEARTBEAT"}, filter_target=False)
            if msg is None:
                raise MissionError(self._no_heartbeat_message(timeout))
            if self.target_component is not None and msg.get_srcComponent() != self.target_component:
                continue
            if msg.autopilot == mavlink.MAV_AUTOPILOT_INVALID or msg.type == mavlink.MAV_TYPE_GCS:
                continue  # another ground station, a gimbal, a companion computer
            self.vehicle = VehicleInfo(
                system_id=msg.get_srcSystem(),
                component_id=msg.get_srcComponent(),
                autopilot=msg.autopilot,
                vehicle_type=msg.type,
                signed=bool(getattr(msg._header, "incompat_flags", 0) & mavlink.MAVLINK_IFLAG_SIGNED),
            )
            if self.target_system is None:
                # From now on listen to that system only.
                self.link.unsubscribe(self._queue)
                self._queue = self.link.subscribe(self.vehicle.system_id)
                self.target_system = self.vehicle.system_id
            self.target_component = self.vehicle.component_id
            return self.vehicle

    def request_heartbeat(self) -> None:
        """Ask the target for a HEARTBEAT now (MAV_CMD_REQUEST_MESSAGE) instead of waiting up to 1 s.

        Autopilots send HEARTBEAT at 1 Hz; REQUEST_MESSAGE is the protocol's way
        to get a message at once (the mock vehicle answers it; that ArduPilot and
        PX4 do is expected, not yet seen here in SITL).  Without a known target
        the request is broadcast (system 0).  A vehicle that ignores it is still
        found by its next regular heartbeat, as before.
        """
        target = self.target_system if self.target_system is not None else 0
        component = self.target_component if self.target_component is not None else 0
        self.link.send(
            "command_long", target, component, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
            mavlink.MAVLINK_MSG_ID_HEARTBEAT, 0, 0, 0, 0, 0, 0,
        )

    def _no_heartbeat_message(self, timeout: float) -> str:
        who = f"system {self.target_system}" if self.target_system is not None else "any autopilot"
        if self.target_component is not None:
            who += f" component {self.target_component}"
        text = f"no heartbeat from {who} on {self.link.url} within {timeout:g} s"
        heard = [s for s in self.link.systems_heard() if s[2] != mavlink.MAV_AUTOPILOT_INVALID]
        if heard:
            text += "; heard " + ", ".join(f"system {s} component {c} ({autopilot_name(a)})" for s, c, a in heard)
        rejected = self.link.rejected_signatures
        if rejected:
            text += f"; {rejected} packets dropped for a missing or wrong signature (check --signing-key)"
        return text

    def check_firmware(self, firmware: Firmware) -> None:
        """Refuse a vehicle whose autopilot is the other firmware than the plan's."""
        vehicle = self._require_vehicle()
        known = {f.mav_autopilot: f for f in Firmware}
        if vehicle.autopilot == mavlink.MAV_AUTOPILOT_GENERIC:
            return  # MAVSDK's MissionRawServer and other generic peers take the mission as the plan has it
        if vehicle.autopilot not in known:
            raise MissionError(
                f"system {vehicle.system_id} is a {vehicle.autopilot_name} autopilot; "
                f"the plan is for {firmware.value}"
            )
        if known[vehicle.autopilot] is not firmware:
            raise MissionError(
                f"system {vehicle.system_id} runs {known[vehicle.autopilot].value} ({vehicle.autopilot_name}) "
                f"but the plan was built for {firmware.value}; rebuild it with --firmware "
                f"{known[vehicle.autopilot].value}"
            )

    # -- plumbing

    def _require_vehicle(self) -> VehicleInfo:
        if self.vehicle is None:
            self.wait_heartbeat()
        assert self.vehicle is not None
        return self.vehicle

    def _send(self, name: str, *args) -> None:
        vehicle = self._require_vehicle()
        self.link.send(name, vehicle.system_id, vehicle.component_id, *args)

    def _drain(self) -> None:
        """Forget replies of earlier transfers still queued (late duplicates)."""
        while True:
            try:
                item = self._queue.get_nowait()
            except queue.Empty:
                return
            if item is _WAKE:
                self._queue.put(_WAKE)
                return

    def _receive(self, deadline: float, types: set[str], *, filter_target: bool = True):
        """The next message of one of ``types`` from the target, or None at ``deadline``."""
        while True:
            self._check_cancel()
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            try:
                msg = self._queue.get(timeout=remaining)
            except queue.Empty:
                return None
            if msg is _WAKE:
                continue
            if msg.get_type() not in types:
                continue
            if filter_target:
                if self.target_component is not None and msg.get_srcComponent() != self.target_component:
                    continue
                to_sys = getattr(msg, "target_system", 0)
                to_comp = getattr(msg, "target_component", 0)
                if to_sys not in (0, self.link.source_system) or to_comp not in (0, self.link.source_component):
                    continue  # addressed to another ground station
            return msg

    # -- upload

    def upload(self, items: list[MissionItem], mission_type: MissionType = MissionType.MISSION) -> TransferReport:
        """Send ``items`` as the vehicle's ``mission_type`` plan; return when the vehicle acked it.

        Raises :class:`MissionError` on an error ack, when item 0 is never
        requested, or when the vehicle falls silent mid-transfer.  A missing
        final ack after the last item was sent is not an error here: the
        caller's read-back decides (``TransferReport.acked`` is False).

        An error ack is only believed when the vehicle stops making progress
        after it: ArduPilot acks a duplicated item with INVALID_SEQUENCE, and
        a late request of an earlier download with DENIED, while the upload
        goes on (MAVLINK.md 2.1, issue list 6.12).  A wrong verdict here costs
        time, never correctness: only the read-back verifies.
        """
        mission_type = MissionType(mission_type)
        vehicle = self._require_vehicle()
        items = [replace(item, mission_type=int(mission_type)) for item in items]
        for i, item in enumerate(items):
            if item.seq != i:
                raise MissionError(f"{mission_type_name(mission_type)} item {i} has seq {item.seq}; seqs must run 0..n-1")
        count = len(items)
        kind = mission_type_name(mission_type)
        report = TransferReport(mission_type=mission_type, count=count)
        self.reports.append(report)
        silence = self.timing.upload_silence(vehicle.autopilot)
        requested: set[int] = set()
        last_seq_sent = -1
        sent_last = False  # an ACCEPTED ack before the last item went out is a stale one
        pending_error: int | None = None  # an error ack not yet confirmed by the vehicle stalling
        count_errors = 0  # error acks while waiting for item 0

        def fail(result: int) -> MissionError:
            where = f" at item {last_seq_sent} ({items[last_seq_sent].command_name()})" if last_seq_sent >= 0 else ""
            return MissionError(f"vehicle rejected the {kind} upload{where}: {result_name(result)}", result=result)

        self._drain()
        self._active_type = mission_type
        try:
            self._send("mission_count", count, int(mission_type))
            report.count_sends = 1
            deadline = time.monotonic() + self.timing.ack_timeout
            while True:
                msg = self._receive(deadline, _UPLOAD_REPLIES)
                now = time.monotonic()
                if msg is None:
                    if pending_error is not None and sent_last:
                        report.unconfirmed_error = result_name(pending_error)
                        return report  # the read-back decides; its error will name this ack
                    if pending_error is not None and requested:
                        raise fail(pending_error)
                    if not requested:
                        if report.count_sends > self.timing.retries:
                            if pending_error is not None:
                                raise fail(pending_error)
                            raise MissionError(self._never_requested_message(report.count_sends, mission_type))
                        self._send("mission_count", count, int(mission_type))
                        report.count_sends += 1
                        deadline = now + self.timing.ack_timeout
                        continue
                    if sent_last:
                        return report  # no final ack: the read-back decides
                    last_ack = f"; its last ack was {report.tolerated_acks[-1]}" if report.tolerated_acks else ""
                    raise MissionError(
                        f"vehicle stopped requesting {kind} items after seq {max(requested)} of {count} "
                        f"(silent for {silence:g} s: rebooted, link lost or transfer abandoned{last_ack})"
                    )
                if getattr(msg, "mission_type", 0) != int(mission_type):
                    continue  # a late message of another plan type's transfer
                if msg.get_type() == "MISSION_ACK":
                    result = msg.type
                    if result == mavlink.MAV_MISSION_ACCEPTED:
                        if count == 0 or sent_last:
                            report.acked = True
                            return report
                        continue  # a stale ack from an earlier transfer
                    report.tolerated_acks.append(result_name(result))
                    if result == mavlink.MAV_MISSION_INVALID_SEQUENCE and requested:
                        continue  # ArduPilot's answer to a duplicated item: the transfer goes on
                    if not requested:
                        if result in _BUSY_RESULTS:
                            # PX4 (ERROR) and ArduPilot (DENIED) are busy with another transfer, e.g.
                            # a download whose final ack was lost: MISSION_COUNT again after ack_timeout.
                            pending_error = result
                            continue
                        # Refused at MISSION_COUNT, or a late ack of something earlier: ask once more.
                        count_errors += 1
                        if count_errors >= 2:
                            report.tolerated_acks.pop()
                            raise fail(result)
                        self._drain()
                        self._send("mission_count", count, int(mission_type))
                        report.count_sends += 1
                        deadline = now + self.timing.ack_timeout
                        continue
                    pending_error = result
                    deadline = min(deadline, now + self.timing.ack_timeout)
                    continue
                seq = msg.seq
                if seq >= count:
                    continue  # a request of an earlier, longer transfer
                report.requests += 1
                if seq in requested:
                    report.duplicate_requests += 1
                else:
                    pending_error = None  # the vehicle made progress: that ack was not about us
                    if self.on_item is not None:
                        self.on_item()
                requested.add(seq)
                item = items[seq]
                self._send(
                    "mission_item_int",
                    item.seq,
                    item.frame,
                    item.command,
                    item.current,
                    item.autocontinue,
                    item.param1,
                    item.param2,
                    item.param3,
                    item.param4,
                    item.x,
                    item.y,
                    item.z,
                    int(mission_type),
                )
                last_seq_sent = seq
                sent_last = sent_last or seq == count - 1
                if pending_error is None:
                    # After the last item wait only for the ack; before it, for the next request.
                    deadline = now + (self.timing.ack_timeout if sent_last else silence)
        finally:
            self._active_type = None

    def _never_requested_message(self, sends: int, mission_type: MissionType) -> str:
        text = (
            f"vehicle never requested {mission_type_name(mission_type)} item 0 "
            f"({sends} MISSION_COUNT sent, {self.timing.ack_timeout:g} s apart)"
        )
        if self.vehicle is not None and self.vehicle.signed and self.link.signing_key is None:
            text += "; the vehicle signs its messages: it probably needs --signing-key"
        rejected = self.link.rejected_signatures
        if rejected:
            text += f"; {rejected} packets dropped for a missing or wrong signature (check --signing-key)"
        return text

    # -- download

    def download(self, mission_type: MissionType = MissionType.MISSION) -> list[MissionItem]:
        """Read the vehicle's ``mission_type`` plan, item by item.

        A download the vehicle aborts (PX4 ends one on a late duplicate
        request; ArduPilot refuses one while an upload is open) is started
        again from MISSION_REQUEST_LIST, up to ``retries`` times.
        """
        mission_type = MissionType(mission_type)
        self._require_vehicle()
        aborted: MissionError | None = None
        for _attempt in range(self.timing.retries + 1):
            try:
                return self._download_once(mission_type)
            except _DownloadAborted as exc:
                aborted = exc
        assert aborted is not None
        raise MissionError(f"{aborted} ({self.timing.retries + 1} attempts)", result=aborted.result)

    def _download_once(self, mission_type: MissionType) -> list[MissionItem]:
        self._drain()
        count = None
        for _attempt in range(self.timing.retries + 1):
            self._send("mission_request_list", int(mission_type))
            deadline = time.monotonic() + self.timing.ack_timeout
            while True:
                msg = self._receive(deadline, {"MISSION_COUNT", "MISSION_ACK"})
                if msg is None:
                    break
                if getattr(msg, "mission_type", 0) != int(mission_type):
                    continue
                if msg.get_type() == "MISSION_ACK":
                    if msg.type == mavlink.MAV_MISSION_ACCEPTED:
                        continue  # a late ack of the upload
                    raise _DownloadAborted(
                        f"vehicle refused to send its {mission_type_name(mission_type)} plan: {result_name(msg.type)}",
                        result=msg.type,
                    )
                count = msg.count
                break
            if count is not None:
                break
        if count is None:
            raise MissionError(
                f"no MISSION_COUNT for the {mission_type_name(mission_type)} plan "
                f"({self.timing.retries + 1} requests, {self.timing.ack_timeout:g} s apart)"
            )
        items: list[MissionItem] = []
        for seq in range(count):
            items.append(self._download_item(seq, count, mission_type))
        # Sent twice: nothing acknowledges this ack, and PX4 stays busy for 5 s when it is lost.
        for _copy in range(2):
            self._send("mission_ack", mavlink.MAV_MISSION_ACCEPTED, int(mission_type))
        return items

    def _download_item(self, seq: int, count: int, mission_type: MissionType) -> MissionItem:
        for _attempt in range(self.timing.retries + 1):
            self._send("mission_request_int", seq, int(mission_type))
            deadline = time.monotonic() + self.timing.item_timeout
            while True:
                msg = self._receive(deadline, {"MISSION_ITEM_INT", "MISSION_ACK"})
                if msg is None:
                    break
                if getattr(msg, "mission_type", 0) != int(mission_type):
                    continue
                if msg.get_type() == "MISSION_ACK":
                    if msg.type in (mavlink.MAV_MISSION_ACCEPTED, mavlink.MAV_MISSION_INVALID_SEQUENCE):
                        continue
                    raise _DownloadAborted(
                        f"vehicle aborted the {mission_type_name(mission_type)} download at item {seq}: "
                        f"{result_name(msg.type)}",
                        result=msg.type,
                    )
                if msg.seq == seq:
                    if self.on_item is not None:
                        self.on_item()
                    return _item_from_message(msg)
        # PX4 ends a download silently when its error ack is lost: start again.
        raise _DownloadAborted(
            f"{mission_type_name(mission_type)} item {seq} of {count} not received "
            f"({self.timing.retries + 1} requests, {self.timing.item_timeout:g} s apart)"
        )

    # -- clear and set current

    def clear(self, mission_type: MissionType = MissionType.MISSION) -> None:
        """MISSION_CLEAR_ALL for one plan type; raises unless the vehicle acks ACCEPTED."""
        mission_type = MissionType(mission_type)
        self._require_vehicle()
        self._drain()
        for _attempt in range(self.timing.retries + 1):
            self._send("mission_clear_all", int(mission_type))
            deadline = time.monotonic() + self.timing.ack_timeout
            while True:
                msg = self._receive(deadline, {"MISSION_ACK"})
                if msg is None:
                    break
                if getattr(msg, "mission_type", 0) != int(mission_type):
                    continue
                if msg.type == mavlink.MAV_MISSION_ACCEPTED:
                    return
                if msg.type == mavlink.MAV_MISSION_INVALID_SEQUENCE:
                    continue  # a late ack of an earlier transfer
                raise MissionError(
                    f"vehicle refused to clear its {mission_type_name(mission_type)} plan: {result_name(msg.type)}",
                    result=msg.type,
                )
        raise MissionError(
            f"no MISSION_ACK to MISSION_CLEAR_ALL ({mission_type_name(mission_type)}, "
            f"{self.timing.retries + 1} requests)"
        )

    def set_current(self, seq: int) -> None:
        """Make mission item ``seq`` the current one; done when MISSION_CURRENT reports it.

        MAV_CMD_DO_SET_MISSION_CURRENT (COMMAND_LONG) first, as the protocol now
        asks; a vehicle that answers it UNSUPPORTED, or does not answer it at
        all, gets the older MISSION_SET_CURRENT message, which ArduPilot, PX4
        and MAVSDK's server all still handle.  ``set_current_via`` then names
        what worked.
        """
        self._require_vehicle()
        self._drain()
        if self.set_current_via != "MISSION_SET_CURRENT" and self._set_current_by_command(seq):
            self.set_current_via = "MAV_CMD_DO_SET_MISSION_CURRENT"
            return
        for _attempt in range(self.timing.retries + 1):
            self._send("mission_set_current", seq)
            deadline = time.monotonic() + self.timing.ack_timeout
            while True:
                msg = self._receive(deadline, {"MISSION_CURRENT", "STATUSTEXT"}, filter_target=False)
                if msg is None:
                    break
                if msg.get_type() == "STATUSTEXT":
                    if msg.severity <= mavlink.MAV_SEVERITY_ERROR:
                        raise MissionError(f"vehicle refused current item {seq}: {msg.text}")
                    continue
                if msg.seq == seq:
                    self.set_current_via = "MISSION_SET_CURRENT"
                    return
        raise MissionError(f"vehicle did not report current item {seq} ({self.timing.retries + 1} requests)")

    def _set_current_by_command(self, seq: int) -> bool:
        """DO_SET_MISSION_CURRENT; True once MISSION_CURRENT reports ``seq``, False to fall back.

        Sent once: a vehicle that does not answer within ``ack_timeout`` may
        not know the command (MAVSDK 4.1's MissionRawServer ignores it), and
        the fallback message does the same job.  An ACCEPTED ack is confirmed
        by MISSION_CURRENT, which vehicles send on the change and stream at >= 1 Hz.
        """
        command = mavlink.MAV_CMD_DO_SET_MISSION_CURRENT
        self._send("command_long", command, 0, float(seq), 0, 0, 0, 0, 0, 0)
        deadline = time.monotonic() + self.timing.ack_timeout
        accepted = False
        while True:
            msg = self._receive(deadline, {"COMMAND_ACK", "MISSION_CURRENT"})
            if msg is None:
                if accepted:
                    raise MissionError(f"vehicle accepted current item {seq} but its MISSION_CURRENT never reported it")
                return False
            if msg.get_type() == "MISSION_CURRENT":
                if msg.seq == seq:
                    return True
                continue
            if msg.command != command or msg.result in (mavlink.MAV_RESULT_IN_PROGRESS, mavlink.MAV_RESULT_TEMPORARILY_REJECTED):
                continue
            if msg.result == mavlink.MAV_RESULT_ACCEPTED:
                # Wait for MISSION_CURRENT; an ACCEPTED may also be the late ack of an earlier
                # set-current (which returned on its MISSION_CURRENT), so a refusal may still follow.
                if not accepted:
                    accepted = True
                    deadline = time.monotonic() + self.timing.ack_timeout * (self.timing.retries + 1)
                continue
            if msg.result == mavlink.MAV_RESULT_UNSUPPORTED and not accepted:
                return False
            entry = mavlink.enums["MAV_RESULT"].get(msg.result)
            raise MissionError(f"vehicle refused current item {seq}: {entry.name if entry else msg.result}")

    # -- the whole plan

    def upload_plan(self, plan: VehiclePlan, *, verify: bool = True) -> UploadResult:
        """Upload mission, fence and rally of ``plan``, read them back and compare.

        Empty fence and rally lists are uploaded as 0 items, which clears
        what an earlier plan left there.  Never raises :class:`MissionError`:
        the result carries the error.
        """
        started = time.monotonic()
        uploading: MissionType | None = None  # the plan type being uploaded when an error struck
        items = {t: len(plan.items_of(t)) for t in MissionType}
        result = UploadResult(vehicle=plan.name, target=self.describe_target(), items=items)
        try:
            vehicle = self._require_vehicle()
            result.system_id = vehicle.system_id
            result.autopilot = vehicle.autopilot_name
            result.target = self.describe_target()
            self.check_firmware(plan.firmware)
            for mission_type in MissionType:
                uploading = mission_type
                report = self.upload(plan.items_of(mission_type), mission_type)
                uploading = None
                if report.tolerated_acks:
                    result.notes.append(
                        f"{mission_type_name(mission_type)}: ignored {len(report.tolerated_acks)} "
                        f"spurious {report.tolerated_acks[0]} ack(s)"
                    )
                if not report.acked:
                    result.notes.append(f"{mission_type_name(mission_type)}: no final MISSION_ACK; checked by read-back")
            if verify:
                problems: list[str] = []
                for mission_type in MissionType:
                    sent = [replace(i, mission_type=int(mission_type)) for i in plan.items_of(mission_type)]
                    got = self.download(mission_type)
                    problems += [f"{mission_type_name(mission_type)} {p}" for p in compare_plans(sent, got, vehicle.autopilot)]
                if problems:
                    shown = "; ".join(problems[:3]) + (f"; ... {len(problems) - 3} more" if len(problems) > 3 else "")
                    acks = [f"{mission_type_name(r.mission_type)} upload ended with {r.unconfirmed_error}"
                            for r in self.reports[-3:] if r.unconfirmed_error]
                    result.error = "; ".join(acks + [f"read-back differs from the upload: {shown}"])
                else:
                    result.verified = True
        except MissionError as exc:
            result.error = str(exc)
            ardupilot = self.vehicle is not None and self.vehicle.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
            # ArduPilot cuts its plan when it accepts MISSION_COUNT and then requests item 0 (again every
            # second): without a single request the count was refused or never arrived, nothing changed.
            touched = bool(self.reports) and self.reports[-1].mission_type == uploading and self.reports[-1].requests > 0
            if ardupilot and touched and uploading in (MissionType.MISSION, MissionType.RALLY):  # fence: written whole
                result.error += (
                    f"; ArduPilot uploads are not atomic: its {mission_type_name(uploading)} plan may now mix "
                    "old and new items, upload again before flying"
                )
        finally:
            result.seconds = time.monotonic() - started
        return result

    def describe_target(self) -> str:
        sysid = self.target_system if self.target_system is not None else "?"
        return f"{self.link.url} sysid {sysid}"


def connect(
    url: str,
    *,
    target_system: int | None = None,
    target_component: int | None = None,
    signing_key: bytes | None = None,
    baud: int = 57600,
    timing: Timing = Timing(),
) -> tuple[Link, MissionClient]:
    """Open a link to ``url`` and a client for one vehicle on it (close the link when done)."""
    link = Link(url, baud=baud, signing_key=signing_key)
    return link, MissionClient(link, target_system=target_system, target_component=target_component, timing=timing)
