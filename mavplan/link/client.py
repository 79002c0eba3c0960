"""A ground-station mission client: upload, download, clear and set-current over MAVLink 2.

This module is the client's front door: it re-exports the public names of the
modules the client is made of, one idea each, so ``from mavplan.link.client
import MissionClient`` keeps working:

* :mod:`mavplan.link.errors` -- MAVLink enum names in messages; ``MissionError``, ``MissionCancelled``.
* :mod:`mavplan.link.timing` -- ``Timing``: the protocol's timeouts and retries.
* :mod:`mavplan.link.bus` -- ``Link``: one connection shared by the clients of every system on it.
* :mod:`mavplan.link.discovery` -- ``VehicleChannel``, ``VehicleInfo``: the target found by
  its heartbeat, its firmware checked, and the messages to and from it.
* :mod:`mavplan.link.transfer` -- ``MissionClient``: upload, download, clear, set-current;
  ``TransferReport``; ``connect``.
* :mod:`mavplan.link.verify` -- the read-back comparison (``readback_differences``,
  ``compare_plans``): what each firmware's storage changes and what it must not.
* :mod:`mavplan.link.plan_upload` -- ``UploadResult`` and the whole-plan upload with read-back.
"""

from __future__ import annotations

from mavplan.link.bus import Link
from mavplan.link.discovery import VehicleChannel, VehicleInfo
from mavplan.link.errors import (
    DownloadAborted,
    MissionCancelled,
    MissionError,
    autopilot_name,
    mission_type_name,
    result_name,
)
from mavplan.link.plan_upload import UploadResult, upload_plan
from mavplan.link.timing import DEFAULT_TIMING, Timing
from mavplan.link.transfer import MissionClient, TransferReport, connect
from mavplan.link.verify import compare_plans, readback_differences, readback_problems

__all__ = [
    "DEFAULT_TIMING",
    "DownloadAborted",
    "Link",
    "MissionCancelled",
    "MissionClient",
    "MissionError",
    "Timing",
    "TransferReport",
    "UploadResult",
    "VehicleChannel",
    "VehicleInfo",
    "autopilot_name",
    "compare_plans",
    "connect",
    "mission_type_name",
    "readback_differences",
    "readback_problems",
    "result_name",
    "upload_plan",
]
