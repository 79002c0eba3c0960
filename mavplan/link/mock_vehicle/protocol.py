"""The vehicle side of the MAVLink mission protocol: one ``MockVehicle`` state machine per system id."""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

from mavplan.link.connection import mavlink  # first: forces MAVLink 2
from mavplan.link.mock_vehicle.autopilot import Autopilot, FlightSnapshot
from mavplan.link.mock_vehicle.config import MockVehicleConfig, TransferRecord
from mavplan.link.mock_vehicle.firmware import (
    _R,
    _check_lat_lon,
    _f32,
    _plan_crc,
    ardupilot_fence_complete,
    ardupilot_fence_item,
    ardupilot_mission_item,
    ardupilot_rally_item,
    px4_check_for_type,
    px4_item,
)
from mavplan.link.mock_vehicle.ftp import FtpServer, VirtualFs
from mavplan.mission.items import GLOBAL_FRAMES, Firmware, MissionItem, MissionType, deg_to_e7

_MISSION_TYPES = (
    mavlink.MAV_MISSION_TYPE_MISSION,
    mavlink.MAV_MISSION_TYPE_FENCE,
    mavlink.MAV_MISSION_TYPE_RALLY,
)
_UINT16_MAX = 65535




@dataclass
class _Upload:
    """A MISSION_COUNT -> items -> ACK transfer in progress (vehicle side)."""

    partner: tuple[int, int]
    mission_type: int
    count: int
    started: float
    next_seq: int = 0
    last_recv: float = 0.0
    last_request: float = 0.0
    buffer: list[MissionItem] = field(default_factory=list)  # atomic uploads only
    current_seq: int = -1
    int_mode: bool = True


@dataclass
class _Download:
    partner: tuple[int, int]
    mission_type: int
    count: int
    started: float
    next_seq: int = 0
    last_recv: float = 0.0


@dataclass
class _Completed:
    """The last finished upload (PX4 re-ACKs a re-sent last item)."""

    partner: tuple[int, int]
    mission_type: int
    count: int


Sender = Callable[[int, object], None]  # (sysid, pymavlink message) -> None


class MockVehicle:
    """The mission-protocol state machine of one vehicle (one system id).

    The endpoint thread calls ``handle`` for each message addressed to it and
    ``tick`` periodically; tests read the getters from any thread.
    """

    def __init__(self, config: MockVehicleConfig, send: Sender, on_event: Callable[[str], None] | None = None):
        self.config = config
        self.sysid = config.sysid
        self.firmware = config.firmware
        self._send_raw = send
        self._on_event = on_event
        self._lock = threading.RLock()
        self._changed = threading.Condition(self._lock)
        self._plans: dict[int, list[MissionItem]] = {t: [] for t in _MISSION_TYPES}
        self._home = config.vehicle_home
        if self.firmware is Firmware.ARDUPILOT:
            self._plans[mavlink.MAV_MISSION_TYPE_MISSION] = [self._home_item()]
        self._current_seq = 0
        self._upload: _Upload | None = None
        self._download: _Download | None = None
        self._completed: _Completed | None = None
        self._px4_int_mode = True
        self._transfers: list[TransferRecord] = []
        self._statustexts: list[str] = []
        self._rejections_used = 0
        self._reboots = 0
        self._rebooting_until: float | None = None
        self._last_heartbeat = -math.inf
        self._last_mission_current = -math.inf
        self._boot_time = time.monotonic()
        self.url = ""  # set by the fleet
        self.rejected_signatures = 0  # set by the endpoint
        self._fault_logs: list[list[tuple[str, str]]] = []  # set by the endpoint
        #: MAVFTP (ftp.py): a virtual filesystem, ``APM/`` on a board's SD card; the Lua scripts seen running
        self.ftp = FtpServer(VirtualFs(dirs=("/APM",) if config.sd_card else ()))
        self.scripts_running: list[str] = []
        #: The flying side (``config.fly``): modes, arming, telemetry, mission execution.
        self.autopilot: Autopilot | None = None
        if config.fly:
            self.autopilot = Autopilot(
                config, self._send, items=lambda: self._plans[mavlink.MAV_MISSION_TYPE_MISSION],
                get_current=lambda: self._current_seq, set_current=self._autopilot_set_current,
                statustext_log=self._statustexts)

    # ------------------------------------------------------------------ getters (thread-safe)

    def items(self, mission_type: int = MissionType.MISSION) -> list[MissionItem]:
        """The stored plan of ``mission_type`` as a download returns it (int form, seq from 0)."""
        with self._lock:
            return [self._read_item(int(mission_type), seq) for seq in range(self._count(int(mission_type)))]

    def flight(self) -> FlightSnapshot:
        """The true state of a flying mock (``config.fly``): position, speeds, mode, armed."""
        with self._lock:
            if self.autopilot is None:
                raise RuntimeError(f"sysid {self.sysid} does not fly (MockVehicleConfig.fly=False)")
            return self.autopilot.snapshot()

    def failsafe(self, text: str) -> None:
        """Fault injection: a firmware failsafe (says ``text``, loiters where it is; see Autopilot.failsafe)."""
        with self._lock:
            if self.autopilot is None:
                raise RuntimeError(f"sysid {self.sysid} does not fly (MockVehicleConfig.fly=False)")
            self.autopilot.failsafe(text)

    def set_speedup(self, speedup: float) -> None:
        """Fault injection: the simulator's pace changes from now on (a loaded machine slows PX4 SIH at
        factor 3 to 1.0-1.9 sim s per wall s); its boot clock stays continuous."""
        with self._lock:
            if self.autopilot is None:
                raise RuntimeError(f"sysid {self.sysid} does not fly (MockVehicleConfig.fly=False)")
            self.autopilot.clock.set_speedup(speedup)

    def set_param(self, name: str, value: float) -> None:
        """Set a parameter as a PARAM_SET would (e.g. SIM_WIND_SPD mid-flight)."""
        with self._lock:
            if self.autopilot is None or not self.autopilot.params.set(name, value):
                raise KeyError(name)

    @property
    def current_seq(self) -> int:
        with self._lock:
            return self._current_seq

    @property
    def home(self) -> tuple[float, float, float]:
        return self._home

    @property
    def reboots(self) -> int:
        with self._lock:
            return self._reboots

    @property
    def rebooting(self) -> bool:
        """True while a reboot (fault injection) keeps the vehicle silent."""
        with self._lock:
            return self._rebooting_until is not None

    def plan_id(self, mission_type: int = MissionType.MISSION) -> int:
        """The plan's identity (CRC32 of its items; 0 = no plan); changes whenever the plan does."""
        with self._lock:
            items = self._plans[int(mission_type)]
            if self.firmware is Firmware.ARDUPILOT and int(mission_type) == mavlink.MAV_MISSION_TYPE_MISSION:
                items = items[1:]  # home is not part of the plan
            return _plan_crc(items) if items else 0

    def transfers(self) -> list[TransferRecord]:
        with self._lock:
            return list(self._transfers)

    def statustexts(self) -> list[str]:
        with self._lock:
            return list(self._statustexts)

    def fault_log(self) -> list[tuple[str, str]]:
        """Fault decisions on this vehicle's link, inbound then outbound: (message name, action)."""
        with self._lock:
            return [entry for log in self._fault_logs for entry in list(log)]

    def upload_in_progress(self) -> bool:
        with self._lock:
            return self._upload is not None

    def wait_transfer(
        self,
        direction: str = "upload",
        mission_type: int | None = None,
        *,
        after: int = 0,
        timeout: float = 5.0,
    ) -> TransferRecord:
        """Block until a transfer of ``direction`` (and type) is recorded at index >= ``after``.

        Raises TimeoutError.  ``after`` is ``len(vehicle.transfers())`` taken
        before starting the operation.
        """
        deadline = time.monotonic() + timeout
        with self._changed:
            while True:
                for record in self._transfers[after:]:
                    if record.direction == direction and (mission_type is None or record.mission_type == mission_type):
                        return record
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise TimeoutError(f"no {direction} transfer recorded on sysid {self.sysid} within {timeout} s")
                self._changed.wait(remaining)

    def wait_for(self, predicate: Callable[[MockVehicle], bool], timeout: float = 5.0) -> None:
        """Block until ``predicate(self)`` holds (checked on every state change); raises TimeoutError."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while not predicate(self):
                remaining = deadline - time.monotonic()
                if remaining <= 0:
                    raise TimeoutError(f"condition not met on sysid {self.sysid} within {timeout} s")
                self._changed.wait(remaining)

    # ------------------------------------------------------------------ plan storage

    def _home_item(self) -> MissionItem:
        lat, lon, alt = self._home
        return MissionItem(
            seq=0, frame=mavlink.MAV_FRAME_GLOBAL, command=mavlink.MAV_CMD_NAV_WAYPOINT, autocontinue=1,
            x=deg_to_e7(lat), y=deg_to_e7(lon), z=_f32(alt),
        )

    def _count(self, mission_type: int) -> int:
        return len(self._plans.get(mission_type, []))

    def _read_item(self, mission_type: int, seq: int) -> MissionItem:
        if self.firmware is Firmware.ARDUPILOT and mission_type == mavlink.MAV_MISSION_TYPE_MISSION and seq == 0:
            item = self._home_item()  # AP: index 0 always reads back as the current home
        else:
            item = self._plans[mission_type][seq]
        current = 0
        if self.firmware is Firmware.PX4:  # PX4 marks the current item; seq 0 of fence and rally (seen on SITL)
            current = int(seq == (self._current_seq if mission_type == mavlink.MAV_MISSION_TYPE_MISSION else 0))
        return replace(item, seq=seq, current=current, mission_type=mission_type)

    def _set_plan(self, mission_type: int, items: list[MissionItem]) -> None:
        self._plans[mission_type] = items
        if self.autopilot is not None and mission_type == mavlink.MAV_MISSION_TYPE_MISSION:
            self.autopilot.on_plan_changed()

    def _mission_total(self) -> int:
        """MISSION_CURRENT.total: items excluding ArduPilot's home; UINT16_MAX when there is none."""
        n = self._count(mavlink.MAV_MISSION_TYPE_MISSION)
        if self.firmware is Firmware.ARDUPILOT:
            n -= 1
        return n if n > 0 else _UINT16_MAX

    # ------------------------------------------------------------------ sending

    def _send(self, msg) -> None:
        self._send_raw(self.sysid, msg)

    def _ack(self, partner: tuple[int, int], result: int, mission_type: int) -> None:
        self._send(mavlink.MAVLink_mission_ack_message(partner[0], partner[1], result, mission_type))

    def _statustext(self, text: str, severity: int = mavlink.MAV_SEVERITY_WARNING) -> None:
        self._statustexts.append(text)
        self._send(mavlink.MAVLink_statustext_message(severity, text.encode("ascii")[:50]))

    def _request(self, up: _Upload, now: float) -> None:
        up.last_request = now
        if self.firmware is Firmware.ARDUPILOT or not up.int_mode:
            msg = mavlink.MAVLink_mission_request_message(up.partner[0], up.partner[1], up.next_seq, up.mission_type)
        else:
            msg = mavlink.MAVLink_mission_request_int_message(up.partner[0], up.partner[1], up.next_seq, up.mission_type)
        self._send(msg)

    def _send_item(self, partner: tuple[int, int], mission_type: int, seq: int, as_int: bool) -> None:
        item = self._read_item(mission_type, seq)
        if as_int:
            self._send(mavlink.MAVLink_mission_item_int_message(
                partner[0], partner[1], seq, item.frame, item.command, item.current, item.autocontinue,
                item.param1, item.param2, item.param3, item.param4, item.x, item.y, item.z, mission_type))
            return
        frame = {mavlink.MAV_FRAME_GLOBAL_INT: mavlink.MAV_FRAME_GLOBAL,
                 mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT: mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT}.get(item.frame, item.frame)
        if item.frame in GLOBAL_FRAMES:
            x, y = item.x / 1e7, item.y / 1e7
        else:
            x, y = float(item.x), float(item.y)
        self._send(mavlink.MAVLink_mission_item_message(
            partner[0], partner[1], seq, frame, item.command, item.current, item.autocontinue,
            item.param1, item.param2, item.param3, item.param4, x, y, item.z, mission_type))

    def _send_mission_current(self) -> None:
        total = self._mission_total()
        if self.autopilot is not None:
            self._send(self.autopilot.mission_current(self._current_seq, total))
            return
        state = mavlink.MISSION_STATE_NO_MISSION if total == _UINT16_MAX else mavlink.MISSION_STATE_NOT_STARTED
        self._send(mavlink.MAVLink_mission_current_message(self._current_seq, total, state, 0))

    def _send_heartbeat(self) -> None:
        if self.autopilot is not None:
            self._send(self.autopilot.heartbeat())
            return
        self._send(mavlink.MAVLink_heartbeat_message(
            mavlink.MAV_TYPE_FIXED_WING, self.firmware.mav_autopilot,
            mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 0, mavlink.MAV_STATE_STANDBY, 3))

    def _record(self, direction: str, mission_type: int, result: int, count: int,
                partner: tuple[int, int], started: float, now: float, detail: str = "") -> None:
        record = TransferRecord(self.sysid, direction, mission_type, result, count, partner, started, now, detail)
        self._transfers.append(record)
        self._changed.notify_all()
        if self._on_event is not None:
            self._on_event(str(record))

    # ------------------------------------------------------------------ entry points (endpoint thread)

    def handle(self, msg, now: float, mavlink2: bool = True) -> None:
        """Process one message addressed to this vehicle (or broadcast)."""
        with self._lock:
            if self.config.silent or self._rebooting_until is not None:
                return
            name = msg.get_type()
            partner = (msg.get_srcSystem(), msg.get_srcComponent())
            if self.autopilot is not None:
                self.autopilot.gcs_seen(partner[0], now)
            handler = {
                "MISSION_COUNT": self._on_count,
                "MISSION_ITEM_INT": self._on_item,
                "MISSION_ITEM": self._on_item,
                "MISSION_REQUEST_LIST": self._on_request_list,
                "MISSION_REQUEST_INT": self._on_request,
                "MISSION_REQUEST": self._on_request,
                "MISSION_ACK": self._on_ack,
                "MISSION_CLEAR_ALL": self._on_clear_all,
                "MISSION_SET_CURRENT": self._on_set_current,
                "COMMAND_LONG": self._on_command,
                "COMMAND_INT": self._on_command,
                "FILE_TRANSFER_PROTOCOL": self._on_ftp,
            }.get(name)
            if self.autopilot is not None and handler is None and self.autopilot.handle(msg, partner, now):
                self._changed.notify_all()
                return
            if handler is not None:
                handler(msg, partner, now, mavlink2)
                self._changed.notify_all()

    def tick(self, now: float) -> None:
        """Timers: heartbeat, MISSION_CURRENT, re-requests, timeouts, end of a reboot."""
        with self._lock:
            if self._rebooting_until is not None:
                if now < self._rebooting_until:
                    return
                self._rebooting_until = None
                self._boot_time = now
                self._last_heartbeat = -math.inf
                if self.autopilot is not None:
                    self.autopilot.reboot()
                    self._start_scripting()
                self._changed.notify_all()
            if self.autopilot is not None:
                if self.config.silent:
                    self.autopilot.streams_only_heartbeat()
                self.autopilot.tick(now, self._send_mission_current)
                self._changed.notify_all()
                if not self.config.silent:
                    self._tick_upload(now)
                    self._tick_download(now)
                return
            if now - self._last_heartbeat >= self.config.heartbeat_interval_s:
                self._last_heartbeat = now
                self._send_heartbeat()
            if self.config.silent:
                return
            if now - self._last_mission_current >= self.config.mission_current_interval_s:
                self._last_mission_current = now
                self._send_mission_current()
            self._tick_upload(now)
            self._tick_download(now)

    def next_deadline(self, now: float) -> float:
        """Seconds until ``tick`` has something to do (for the endpoint's select timeout)."""
        with self._lock:
            times = [self._last_heartbeat + self.config.heartbeat_interval_s,
                     self._last_mission_current + self.config.mission_current_interval_s]
            if self._rebooting_until is not None:
                times = [self._rebooting_until]
            elif self._upload is not None:
                times.append(self._upload.last_request + self.config.retry_interval_s)
                times.append(self._upload.last_recv + self.config.transfer_timeout_s)
            if self.autopilot is not None and self._rebooting_until is None:
                times = times[2:] + [now + self.autopilot.next_deadline(now)]
            return max(0.0, min(times) - now)

    # ------------------------------------------------------------------ upload

    def _reject_now(self, mission_type: int, seq: int | None) -> int | None:
        rej = self.config.reject
        if rej is None or rej.seq != seq:
            return None
        if rej.mission_type is not None and rej.mission_type != mission_type:
            return None
        if rej.times is not None and self._rejections_used >= rej.times:
            return None
        self._rejections_used += 1
        return rej.result

    def _refuse_mission_type(self, mission_type: int, partner, mavlink2: bool) -> bool:
        """Answer a transfer of a plan type this firmware cannot take now; True when refused.

        An unknown type is UNSUPPORTED (ArduPilot) or INVALID (PX4); ArduPilot
        moves fence and rally only over MAVLink 2 (AP-MIP ``mavlink2_requirement_met``).
        """
        ap = self.firmware is Firmware.ARDUPILOT
        if mission_type not in _MISSION_TYPES:
            self._ack(partner, _R.MAV_MISSION_UNSUPPORTED if ap else _R.MAV_MISSION_INVALID, mission_type)
            return True
        if ap and mission_type != mavlink.MAV_MISSION_TYPE_MISSION and not mavlink2:
            self._statustext("Need mavlink2 for item transfer")
            self._ack(partner, _R.MAV_MISSION_UNSUPPORTED, mission_type)
            return True
        return False

    def _on_count(self, msg, partner, now, mavlink2) -> None:
        mt = msg.mission_type
        ap = self.firmware is Firmware.ARDUPILOT
        if self._refuse_mission_type(mt, partner, mavlink2):
            return
        up = self._upload
        if up is not None:
            if partner != up.partner:
                self._ack(partner, _R.MAV_MISSION_DENIED if ap else _R.MAV_MISSION_ERROR, mt)
                return
            if not ap:
                up.last_recv = now
                if up.next_seq == 0:  # our request for item 0 was lost: ask again
                    self._request(up, now)
                else:
                    self._statustext("WPM: REJ. CMD: Busy")
                    self._ack(partner, _R.MAV_MISSION_ERROR, up.mission_type)
                return
            self._upload = None  # ArduPilot lets the same GCS restart its upload
        if not ap and self._download is not None:
            self._statustext("WPM: IGN MISSION_COUNT: Busy")
            self._ack(partner, _R.MAV_MISSION_ERROR, mt)
            return
        if self.autopilot is not None and ap and self.autopilot.refuses_upload(now):
            self._ack(partner, _R.MAV_MISSION_NO_SPACE, mt)  # storage not up yet (seen right after SITL boots)
            self._record("upload", mt, _R.MAV_MISSION_NO_SPACE, msg.count, partner, now, now, "vehicle still booting")
            return
        rejected = self._reject_now(mt, None)
        if rejected is not None:
            self._ack(partner, rejected, mt)
            self._record("upload", mt, rejected, msg.count, partner, now, now, "rejected on MISSION_COUNT (fault injection)")
            return
        if msg.count > self.config.item_limit:
            if ap:
                self._statustext(f"Only {self.config.item_limit} items are supported")
            self._ack(partner, _R.MAV_MISSION_NO_SPACE, mt)
            self._record("upload", mt, _R.MAV_MISSION_NO_SPACE, msg.count, partner, now, now)
            return
        if msg.count == 0:
            self._clear(mt)
            self._ack(partner, _R.MAV_MISSION_ACCEPTED, mt)
            self._record("upload", mt, _R.MAV_MISSION_ACCEPTED, 0, partner, now, now)
            return
        if ap and mt != mavlink.MAV_MISSION_TYPE_FENCE:
            # Not atomic: the stored plan is cut to the new length now; items replace slots as they come.
            self._set_plan(mt, self._plans[mt][: msg.count])
        self._upload = _Upload(partner, mt, msg.count, started=now, last_recv=now, int_mode=self._px4_int_mode)
        self._completed = None
        self._request(self._upload, now)

    def _wire_item(self, msg) -> tuple[MissionItem, bool]:
        """A received MISSION_ITEM(_INT) as a MissionItem in int form, and whether it was _INT."""
        is_int = msg.get_type() == "MISSION_ITEM_INT"
        if is_int:
            x, y = msg.x, msg.y
        elif msg.frame in GLOBAL_FRAMES:
            x, y = deg_to_e7(msg.x), deg_to_e7(msg.y)
        else:
            x, y = int(msg.x), int(msg.y)
        item = MissionItem(
            seq=msg.seq, frame=msg.frame, command=msg.command, current=msg.current,
            autocontinue=msg.autocontinue, param1=msg.param1, param2=msg.param2, param3=msg.param3,
            param4=msg.param4, x=x, y=y, z=msg.z, mission_type=msg.mission_type,
        )
        return item, is_int

    def _on_item(self, msg, partner, now, mavlink2) -> None:
        ap = self.firmware is Firmware.ARDUPILOT
        up = self._upload
        if up is None:
            done = self._completed
            if not ap:
                if done is not None and partner == done.partner and msg.seq == done.count - 1:
                    self._ack(partner, _R.MAV_MISSION_ACCEPTED, done.mission_type)  # our final ACK was lost
                else:
                    self._statustext("IGN MISSION_ITEM: No transfer")
                    self._ack(partner, _R.MAV_MISSION_ERROR, msg.mission_type)
            return  # ArduPilot: no transfer, item ignored
        item, is_int = self._wire_item(msg)
        if ap:
            if item.seq != up.next_seq:
                self._ack(partner, _R.MAV_MISSION_INVALID_SEQUENCE, up.mission_type)  # and carry on
                return
            if partner != up.partner:
                self._ack(partner, _R.MAV_MISSION_DENIED, up.mission_type)
                return
            if not is_int:
                self._statustext("got MISSION_ITEM; GCS should send MISSION_ITEM_INT")
        else:
            if partner != up.partner:
                self._statustext("REJ. MIS ITEM: partner id mismatch")
                return
            if item.mission_type != up.mission_type:
                self._ack(partner, _R.MAV_MISSION_ERROR, up.mission_type)
                return
            up.last_recv = now
            if item.seq != up.next_seq:
                return  # PX4 ignores it; the retry timer asks again
            up.int_mode = is_int
            self._px4_int_mode = is_int

        if self.config.reboot_at is not None and item.seq == self.config.reboot_at and self._reboots == 0:
            self._reboot(now, f"reboot at item {item.seq} (fault injection)")
            return
        rejected = self._reject_now(up.mission_type, item.seq)
        if rejected is not None:
            self._fail_upload(up, rejected, now, f"rejected item {item.seq} (fault injection)")
            return

        result, stored = self._validate(item, up.mission_type, is_int)
        if result != _R.MAV_MISSION_ACCEPTED or stored is None:
            if not ap:
                self._statustext("IGN MISSION_ITEM: Invalid item")
            self._fail_upload(up, result, now, f"item {item.seq} {item.command_name()} frame {item.frame}")
            return
        if item.current:
            up.current_seq = item.seq
        if ap and up.mission_type != mavlink.MAV_MISSION_TYPE_FENCE:
            plan = list(self._plans[up.mission_type])
            if item.seq < len(plan):
                plan[item.seq] = stored
            else:
                plan.append(stored)
            self._set_plan(up.mission_type, plan)
        else:
            up.buffer.append(stored)
        up.next_seq += 1
        up.last_recv = now
        if up.next_seq < up.count:
            self._request(up, now)
            return
        self._finish_upload(up, now)

    def _validate(self, item: MissionItem, mission_type: int, is_int: bool) -> tuple[int, MissionItem | None]:
        if self.firmware is Firmware.ARDUPILOT:
            convert = {
                mavlink.MAV_MISSION_TYPE_MISSION: ardupilot_mission_item,
                mavlink.MAV_MISSION_TYPE_FENCE: ardupilot_fence_item,
                mavlink.MAV_MISSION_TYPE_RALLY: ardupilot_rally_item,
            }[mission_type]
            return convert(item)
        result, stored = px4_item(item, mission_type, is_int)
        if result != _R.MAV_MISSION_ACCEPTED or stored is None:
            return result, None
        if self.config.check_coordinates and stored.frame != mavlink.MAV_FRAME_MISSION:
            result = _check_lat_lon(stored)
            if result != _R.MAV_MISSION_ACCEPTED:
                return result, None
        return px4_check_for_type(stored, mission_type), stored

    def _finish_upload(self, up: _Upload, now: float) -> None:
        ap = self.firmware is Firmware.ARDUPILOT
        result = _R.MAV_MISSION_ACCEPTED
        if ap and up.mission_type == mavlink.MAV_MISSION_TYPE_FENCE:
            result = ardupilot_fence_complete(up.buffer)
            if result == _R.MAV_MISSION_ACCEPTED:
                self._set_plan(up.mission_type, up.buffer)
        keep_end = False
        if not ap:
            # PX4 quirk (its SITL): the same mission uploaded again after it finished keeps its end index.
            keep_end = (self.autopilot is not None and self.autopilot.mission_finished
                        and up.mission_type == mavlink.MAV_MISSION_TYPE_MISSION
                        and _plan_crc(self._plans[up.mission_type]) == _plan_crc(up.buffer))
            self._set_plan(up.mission_type, up.buffer)  # atomic swap
            if keep_end and self.autopilot is not None:
                self.autopilot.mission_finished = True
        if up.mission_type == mavlink.MAV_MISSION_TYPE_MISSION and result == _R.MAV_MISSION_ACCEPTED:
            if not ap and not keep_end:
                self._current_seq = max(up.current_seq, 0)
            elif self._current_seq >= up.count:
                self._current_seq = 0
            self._send_mission_current()
        self._upload = None
        self._completed = _Completed(up.partner, up.mission_type, up.count)
        self._ack(up.partner, result, up.mission_type)
        self._record("upload", up.mission_type, result, up.count, up.partner, up.started, now)

    def _fail_upload(self, up: _Upload, result: int, now: float, detail: str) -> None:
        """An error ends the transfer (both firmwares): PX4 keeps its old plan, ArduPilot what it stored so far."""
        self._upload = None
        self._ack(up.partner, result, up.mission_type)
        self._record("upload", up.mission_type, result, up.count, up.partner, up.started, now, detail)

    def _tick_upload(self, now: float) -> None:
        up = self._upload
        if up is None:
            return
        if now - up.last_recv > self.config.transfer_timeout_s:
            self._upload = None
            if self.firmware is Firmware.ARDUPILOT:
                self._statustext("Mission upload timeout")
                self._ack(up.partner, _R.MAV_MISSION_OPERATION_CANCELLED, up.mission_type)
            else:
                self._statustext("Operation timeout")
            self._record("upload", up.mission_type, _R.MAV_MISSION_OPERATION_CANCELLED, up.count, up.partner,
                         up.started, now, f"timed out waiting for item {up.next_seq}")
            return
        if now - up.last_request >= self.config.retry_interval_s:
            self._request(up, now)

    # ------------------------------------------------------------------ download

    def _on_request_list(self, msg, partner, now, mavlink2) -> None:
        mt = msg.mission_type
        ap = self.firmware is Firmware.ARDUPILOT
        if self._refuse_mission_type(mt, partner, mavlink2):
            return
        if self._upload is not None:
            if ap:
                self._ack(partner, _R.MAV_MISSION_DENIED, mt)
            else:
                self._statustext("Mission download request ignored, already active")
            return
        dl = self._download
        if not ap and dl is not None and not (dl.partner == partner and dl.mission_type == mt) and dl.next_seq < dl.count:
            self._statustext("Mission download request ignored, already active")
            return
        count = self._count(mt)
        self._download = _Download(partner, mt, count, started=now, last_recv=now)
        self._send(mavlink.MAVLink_mission_count_message(partner[0], partner[1], count, mt))

    def _on_request(self, msg, partner, now, mavlink2) -> None:
        as_int = msg.get_type() == "MISSION_REQUEST_INT"
        mt = msg.mission_type
        if self.firmware is Firmware.ARDUPILOT:
            if mt not in _MISSION_TYPES:
                self._ack(partner, _R.MAV_MISSION_UNSUPPORTED, mt)
                return
            if self._upload is not None:
                self._ack(partner, _R.MAV_MISSION_DENIED, mt)
                return
            if msg.seq >= self._count(mt):
                self._ack(partner, _R.MAV_MISSION_INVALID_SEQUENCE, mt)
                return
            if self._download is not None and self._download.partner == partner:
                self._download.last_recv = now
            self._send_item(partner, mt, msg.seq, as_int)
            return
        dl = self._download
        if self._upload is not None:
            self._statustext("WPM: REJ. CMD: Busy")
            return
        if dl is None:
            return  # PX4 silently ignores requests outside a transfer
        if partner != dl.partner:
            self._statustext("WPM: REJ. CMD: partner id mismatch")
            return
        if mt != dl.mission_type:
            return
        dl.last_recv = now
        self._px4_int_mode = as_int
        if msg.seq == dl.next_seq and dl.next_seq < dl.count:
            dl.next_seq += 1
        elif msg.seq != dl.next_seq - 1 or msg.seq >= self._count(mt):
            self._download = None
            self._ack(partner, _R.MAV_MISSION_ERROR, mt)
            self._statustext("WPM: REJ. CMD: Req. WP was unexpected")
            return
        self._send_item(partner, mt, msg.seq, as_int)

    def _on_ack(self, msg, partner, now, mavlink2) -> None:
        dl = self._download
        up = self._upload
        if dl is not None and partner == dl.partner and msg.mission_type == dl.mission_type:
            self._download = None
            self._record("download", dl.mission_type, msg.type, dl.count, partner, dl.started, now)
            return
        if self.firmware is Firmware.PX4 and up is not None and partner == up.partner:
            if msg.type == _R.MAV_MISSION_UNSUPPORTED:  # the GCS does not speak this request: toggle int/float
                up.int_mode = not up.int_mode
                self._request(up, now)
            elif msg.type == _R.MAV_MISSION_OPERATION_CANCELLED:
                self._upload = None
                self._record("upload", up.mission_type, msg.type, up.count, partner, up.started, now, "cancelled by GCS")

    def _tick_download(self, now: float) -> None:
        dl = self._download
        if dl is not None and self.firmware is Firmware.PX4 and now - dl.last_recv > self.config.transfer_timeout_s:
            self._download = None  # PX4: "Operation timeout"; ArduPilot keeps no download state

    # ------------------------------------------------------------------ clear, set current, commands

    def _clear(self, mission_type: int) -> None:
        if mission_type == mavlink.MAV_MISSION_TYPE_MISSION:
            home = [self._home_item()] if self.firmware is Firmware.ARDUPILOT else []
            self._set_plan(mission_type, home)
            self._current_seq = 0
            self._send_mission_current()
        else:
            self._set_plan(mission_type, [])

    def _on_clear_all(self, msg, partner, now, mavlink2) -> None:
        mt = msg.mission_type
        ap = self.firmware is Firmware.ARDUPILOT
        if ap:
            if mt not in _MISSION_TYPES:
                self._ack(partner, _R.MAV_MISSION_UNSUPPORTED, mt)
                return
            if self._upload is not None:
                self._ack(partner, _R.MAV_MISSION_ERROR, mt)
                return
        else:
            if self._upload is not None or self._download is not None:
                self._statustext("WPM: IGN CLEAR CMD: Busy")
                return
            if mt not in _MISSION_TYPES and mt != mavlink.MAV_MISSION_TYPE_ALL:
                self._ack(partner, _R.MAV_MISSION_ERROR, mt)
                return
        for t in (_MISSION_TYPES if mt == mavlink.MAV_MISSION_TYPE_ALL else (mt,)):
            self._clear(t)
        self._ack(partner, _R.MAV_MISSION_ACCEPTED, mt)
        self._record("clear", mt, _R.MAV_MISSION_ACCEPTED, 0, partner, now, now)

    def _set_current(self, seq: int) -> bool:
        count = self._count(mavlink.MAV_MISSION_TYPE_MISSION)
        if self.firmware is Firmware.ARDUPILOT and seq == 0 and count > 1:
            seq = 1  # ArduPilot never makes home the current item
        if not 0 <= seq < count:
            return False
        self._current_seq = seq
        self._send_mission_current()
        if self.autopilot is not None:
            self.autopilot.on_current_changed(seq)
        return True

    def _autopilot_set_current(self, seq: int) -> None:
        """The mission moved on by itself (an item completed): announce it."""
        if seq != self._current_seq:
            self._current_seq = seq
            self._send_mission_current()

    def _on_set_current(self, msg, partner, now, mavlink2) -> None:
        if self.firmware is Firmware.PX4 and (self._upload is not None or self._download is not None):
            self._statustext("WPM: IGN WP CURR CMD: Busy")
            return
        if not self._set_current(msg.seq):
            self._statustext("WPM: WP CURR CMD: Not in list" if self.firmware is Firmware.PX4
                             else f"Mission seq {msg.seq} out of range")

    def _on_command(self, msg, partner, now, mavlink2) -> None:
        C = mavlink
        cmd = msg.command
        result = C.MAV_RESULT_UNSUPPORTED
        reply = None
        owned = self.autopilot.command(msg, partner, now) if self.autopilot is not None else None
        if owned is not None:
            result, reply = owned
        elif cmd == C.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN and int(msg.param1) == 1:
            armed = self.autopilot is not None and self.autopilot.armed
            result = C.MAV_RESULT_FAILED if armed else C.MAV_RESULT_ACCEPTED
            if not armed:
                self._send(C.MAVLink_command_ack_message(cmd, result, 0, 0, partner[0], partner[1]))
                self._reboot(now, "commanded reboot (MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN)")
                return
        elif cmd == C.MAV_CMD_SCRIPTING and int(msg.param1) == C.SCRIPTING_CMD_STOP_AND_RESTART:
            ok = self.autopilot is not None and "SCR_ENABLE" in self.autopilot.params
            result = C.MAV_RESULT_ACCEPTED if ok else C.MAV_RESULT_UNSUPPORTED
            if ok:
                self._send(C.MAVLink_command_ack_message(cmd, result, 0, 0, partner[0], partner[1]))
                self._start_scripting()  # the scripts directory read again, without a reboot
                return
        elif cmd == C.MAV_CMD_DO_SET_MISSION_CURRENT:
            seq = int(msg.param1)
            if seq == -1:
                seq = self._current_seq
            result = C.MAV_RESULT_ACCEPTED if self._set_current(seq) else C.MAV_RESULT_DENIED
        elif cmd == C.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES or (
            cmd == C.MAV_CMD_REQUEST_MESSAGE and int(msg.param1) == C.MAVLINK_MSG_ID_AUTOPILOT_VERSION
        ):
            result, reply = C.MAV_RESULT_ACCEPTED, self._autopilot_version()
        elif cmd == C.MAV_CMD_REQUEST_MESSAGE and int(msg.param1) == C.MAVLINK_MSG_ID_HEARTBEAT:
            result = C.MAV_RESULT_ACCEPTED  # one heartbeat at once, off the 1 Hz beat
            self._send_heartbeat()
        elif cmd == C.MAV_CMD_REQUEST_MESSAGE and int(msg.param1) == C.MAVLINK_MSG_ID_MISSION_CURRENT:
            result = C.MAV_RESULT_ACCEPTED
            self._send_mission_current()
        elif cmd == C.MAV_CMD_REQUEST_MESSAGE and int(msg.param1) == C.MAVLINK_MSG_ID_HOME_POSITION:
            lat, lon, alt = self._home
            result = C.MAV_RESULT_ACCEPTED
            reply = C.MAVLink_home_position_message(
                deg_to_e7(lat), deg_to_e7(lon), int(alt * 1000), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0)
        self._send(C.MAVLink_command_ack_message(cmd, result, 0, 0, partner[0], partner[1]))
        if reply is not None:
            self._send(reply)

    def _on_ftp(self, msg, partner, now, mavlink2) -> None:
        if msg.target_system not in (0, self.sysid):
            return
        self._send(mavlink.MAVLink_file_transfer_protocol_message(0, partner[0], partner[1], self.ftp.handle(msg.payload)))

    def _start_scripting(self) -> None:
        """At boot or MAV_CMD_SCRIPTING restart (ArduPilot, SCR_ENABLE 1): the heap allocated or refused, every
        ``.lua`` of the scripts directory named in a STATUSTEXT (a mock-only text); on a flying mock the first
        one (by name) is run under lupa, its ``scripts/`` files read from the MAVFTP filesystem, replacing any
        script run before (``lua_script`` included), as ArduPilot's restart does."""
        ap = self.autopilot
        if ap is None or self.firmware is not Firmware.ARDUPILOT or "SCR_ENABLE" not in ap.params:
            return
        self.scripts_running = []
        if int(ap.params["SCR_ENABLE"]) != 1:
            return
        if ap.params["SCR_HEAP_SIZE"] > self.config.scripting_heap_max:
            ap.text("Unable to allocate scripting memory", mavlink.MAV_SEVERITY_CRITICAL)
            return
        folder = "/APM/scripts" if self.config.sd_card else "/scripts"
        self.ftp.fs.dirs.add(folder)
        for path in sorted(self.ftp.fs.files):
            if self.ftp.fs.parent(path) == folder and path.endswith(".lua"):
                name = path.rsplit("/", 1)[1]
                self.scripts_running.append(name)
                ap.text(f"Scripting: running {name} (mock)")
        if self.scripts_running and self.autopilot is not None:
            from mavplan.link.mock_vehicle.lua import ScriptRunner, VirtualFsHost

            path = f"{folder}/{self.scripts_running[0]}"
            try:
                ap.script = ScriptRunner(self.ftp.fs.files[path].decode("utf-8"), VirtualFsHost(ap, self.ftp.fs, folder),
                                         name=self.scripts_running[0])
            except Exception as exc:  # a script that does not load: said, as ArduPilot does
                ap.script = None
                ap.text(f"Lua: {self.scripts_running[0]}: {exc}", mavlink.MAV_SEVERITY_ERROR)

    def _autopilot_version(self):
        C = mavlink
        capabilities = (
            C.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT | C.MAV_PROTOCOL_CAPABILITY_MISSION_INT
            | C.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | C.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | C.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE | C.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
        )
        return C.MAVLink_autopilot_version_message(
            capabilities, 0, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0, self.sysid, [0] * 18)

    # ------------------------------------------------------------------ faults

    def _reboot(self, now: float, detail: str) -> None:
        """Drop all transfer state and go quiet for ``reboot_s``; stored plans survive (EEPROM / SD card)."""
        up = self._upload
        self._upload = None
        self._download = None
        self._completed = None
        self._reboots += 1
        self._rebooting_until = now + self.config.reboot_s
        if up is not None:
            self._record("upload", up.mission_type, _R.MAV_MISSION_ERROR, up.count, up.partner, up.started, now, detail)
