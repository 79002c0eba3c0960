"""Mission transfers with one vehicle: upload, download, clear and set-current over MAVLink 2.

:class:`MissionClient` speaks the MAVLink mission protocol (MAVLINK.md
section 1) to the vehicle of its :class:`~mavplan.link.discovery.VehicleChannel`.
What it does on the wire, and why (sources in MAVLINK.md):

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
  (:mod:`mavplan.link.verify`, by :func:`~mavplan.link.plan_upload.upload_plan`).  Only a verified upload counts: uploads to
  ArduPilot are not atomic, and a lost final ack proves nothing either way.
* **Cancel** (1.4): :meth:`MissionClient.cancel` answers the vehicle with
  ``MISSION_ACK(OPERATION_CANCELLED)``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

from mavplan.link.bus import Link
from mavplan.link.connection import mavlink
from mavplan.link.discovery import VehicleChannel
from mavplan.link.errors import DownloadAborted, MissionError, mission_type_name, result_name
from mavplan.link.plan_upload import UploadResult, upload_plan
from mavplan.link.timing import DEFAULT_TIMING, Timing
from mavplan.mission.items import MissionItem, MissionType, VehiclePlan


def _wire_frame(item: MissionItem, mission_type: MissionType, autopilot: int | None) -> int:
    """The frame an item is sent in: PX4 rally points in GLOBAL_RELATIVE_ALT (3), not its _INT twin (6).

    PX4's RTL reads safe points only in frames GLOBAL (0) and GLOBAL_RELATIVE_ALT (3); one stored as 6 is
    skipped with "RTL: unsupported MAV_FRAME", several times a second in flight (PX4 v1.17 SITL).
    The read-back compares 3 and 6 as one frame (``mavplan.link.verify``).
    """
    if (autopilot == mavlink.MAV_AUTOPILOT_PX4 and mission_type == MissionType.RALLY
            and item.frame == mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
        return mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT
    return item.frame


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
    #: local monotonic time (s) the final ack arrived at the link's reader (before this client's thread took it)
    acked_wall: float | None = None



def _arrival_monotonic(msg) -> float:
    """When ``msg`` was parsed by the link's reader thread, on the local monotonic clock (pymavlink stamps time.time())."""
    stamp = getattr(msg, "_timestamp", None)
    now = time.monotonic()
    if not isinstance(stamp, float):
        return now
    return min(now, now - (time.time() - stamp))


_UPLOAD_REPLIES = {"MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"}
_BUSY_RESULTS = {mavlink.MAV_MISSION_ERROR, mavlink.MAV_MISSION_DENIED}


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



class MissionClient(VehicleChannel):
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
        timing: Timing = DEFAULT_TIMING,
    ):
        super().__init__(link, target_system=target_system, target_component=target_component, timing=timing)
        self.reports: list[TransferReport] = []
        #: Called once per item first sent (upload) or received (download), for progress bars.
        self.on_item: Callable[[], None] | None = None
        #: What the last set_current used: "MAV_CMD_DO_SET_MISSION_CURRENT" or "MISSION_SET_CURRENT".
        self.set_current_via: str | None = None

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
        vehicle = self.require_vehicle()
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
                            report.acked_wall = _arrival_monotonic(msg)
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
                    _wire_frame(item, mission_type, self.vehicle.autopilot if self.vehicle else None),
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
        self.require_vehicle()
        aborted: MissionError | None = None
        for _attempt in range(self.timing.retries + 1):
            try:
                return self._download_once(mission_type)
            except DownloadAborted as exc:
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
                    raise DownloadAborted(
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
                    raise DownloadAborted(
                        f"vehicle aborted the {mission_type_name(mission_type)} download at item {seq}: "
                        f"{result_name(msg.type)}",
                        result=msg.type,
                    )
                if msg.seq == seq:
                    if self.on_item is not None:
                        self.on_item()
                    return _item_from_message(msg)
        # PX4 ends a download silently when its error ack is lost: start again.
        raise DownloadAborted(
            f"{mission_type_name(mission_type)} item {seq} of {count} not received "
            f"({self.timing.retries + 1} requests, {self.timing.item_timeout:g} s apart)"
        )

    # -- clear and set current

    def clear(self, mission_type: MissionType = MissionType.MISSION) -> None:
        """MISSION_CLEAR_ALL for one plan type; raises unless the vehicle acks ACCEPTED."""
        mission_type = MissionType(mission_type)
        self.require_vehicle()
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
        self.require_vehicle()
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
        the result carries the error (see :func:`mavplan.link.plan_upload.upload_plan`).
        """
        return upload_plan(self, plan, verify=verify)


def connect(
    url: str,
    *,
    target_system: int | None = None,
    target_component: int | None = None,
    signing_key: bytes | None = None,
    baud: int = 57600,
    timing: Timing = DEFAULT_TIMING,
) -> tuple[Link, MissionClient]:
    """Open a link to ``url`` and a client for one vehicle on it (close the link when done)."""
    link = Link(url, baud=baud, signing_key=signing_key)
    return link, MissionClient(link, target_system=target_system, target_component=target_component, timing=timing)
