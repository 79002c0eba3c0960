"""A whole plan to one vehicle: mission, fence and rally uploaded, then verified by read-back."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from mavplan.link.connection import mavlink
from mavplan.link.discovery import state_name
from mavplan.link.errors import MissionError, mission_type_name, result_name
from mavplan.link.verify import readback_problems
from mavplan.mission.items import MissionItem, MissionType, VehiclePlan

if TYPE_CHECKING:
    from mavplan.link.transfer import MissionClient, TransferReport

#: What a vehicle that is still booting answers MISSION_COUNT with: ArduPlane NO_SPACE
#: ("Only 0 items are supported") until its mission storage is set up, UNSUPPORTED before that.
BOOT_REFUSALS = frozenset({mavlink.MAV_MISSION_NO_SPACE, mavlink.MAV_MISSION_UNSUPPORTED})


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


def upload_plan(client: MissionClient, plan: VehiclePlan, *, verify: bool = True) -> UploadResult:
    """Upload mission, fence and rally of ``plan`` with ``client``, read them back and compare.

    Empty fence and rally lists are uploaded as 0 items, which clears
    what an earlier plan left there.  Never raises :class:`MissionError`:
    the result carries the error.
    """
    started = time.monotonic()
    uploading: MissionType | None = None  # the plan type being uploaded when an error struck
    items = {t: len(plan.items_of(t)) for t in MissionType}
    result = UploadResult(vehicle=plan.name, target=client.describe_target(), items=items)
    try:
        vehicle = client.require_vehicle()
        result.system_id = vehicle.system_id
        result.autopilot = vehicle.autopilot_name
        result.target = client.describe_target()
        client.check_firmware(plan.firmware)
        for mission_type in MissionType:
            uploading = mission_type
            report = _upload_after_boot(client, plan.items_of(mission_type), mission_type, result)
            uploading = None
            if report.tolerated_acks:
                result.notes.append(
                    f"{mission_type_name(mission_type)}: ignored {len(report.tolerated_acks)} "
                    f"spurious {report.tolerated_acks[0]} ack(s)"
                )
            if not report.acked:
                result.notes.append(f"{mission_type_name(mission_type)}: no final MISSION_ACK; checked by read-back")
        if verify:
            problems = readback_problems(plan, client.download, vehicle.autopilot)
            if problems:
                shown = "; ".join(problems[:3]) + (f"; ... {len(problems) - 3} more" if len(problems) > 3 else "")
                acks = [f"{mission_type_name(r.mission_type)} upload ended with {r.unconfirmed_error}"
                        for r in client.reports[-3:] if r.unconfirmed_error]
                result.error = "; ".join(acks + [f"read-back differs from the upload: {shown}"])
            else:
                result.verified = True
    except MissionError as exc:
        result.error = str(exc)
        ardupilot = client.vehicle is not None and client.vehicle.autopilot == mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
        # ArduPilot cuts its plan when it accepts MISSION_COUNT and then requests item 0 (again every
        # second): without a single request the count was refused or never arrived, nothing changed.
        touched = bool(client.reports) and client.reports[-1].mission_type == uploading and client.reports[-1].requests > 0
        if ardupilot and touched and uploading in (MissionType.MISSION, MissionType.RALLY):  # fence: written whole
            result.error += (
                f"; ArduPilot uploads are not atomic: its {mission_type_name(uploading)} plan may now mix "
                "old and new items, upload again before flying"
            )
    finally:
        result.seconds = time.monotonic() - started
    return result


def _upload_after_boot(
    client: MissionClient, items: list[MissionItem], mission_type: MissionType, result: UploadResult
) -> TransferReport:
    """``client.upload``, waiting and trying again when a vehicle that is still booting refused it.

    A refusal counts as "still booting" only when it came at MISSION_COUNT
    (no item was requested: nothing on the vehicle changed), is one of
    :data:`BOOT_REFUSALS`, and the vehicle's latest HEARTBEAT says it is
    starting up (MAV_STATE_BOOT, CALIBRATING or UNINIT).  A vehicle in STANDBY
    that answers NO_SPACE is full: that error stands.  The wait is bounded by
    ``timing.boot_timeout`` and said on the console (``on_note``) and in the
    result's notes.
    """
    kind = mission_type_name(mission_type)
    for _attempt in range(client.timing.retries + 1):
        try:
            return client.upload(items, mission_type)
        except MissionError as exc:
            refusal = exc.result
            refused_at_count = bool(client.reports) and client.reports[-1].requests == 0
            if refusal is None or refusal not in BOOT_REFUSALS or not refused_at_count or not client.is_booting():
                raise
            state = state_name(client.system_status())
            client.note(
                f"vehicle still booting ({state}; it refused the {kind} upload with {result_name(refusal)}), "
                f"waiting up to {client.timing.boot_timeout:g} s ..."
            )
            waited = client.wait_until_booted()
            result.notes.append(
                f"vehicle still booting ({state}, {kind} upload refused with {result_name(refusal)}): "
                f"waited {waited:.1f} s until {state_name(client.system_status())}, then uploaded again"
            )
    return client.upload(items, mission_type)
