"""Opening MAVLink connections: MAVLink 2 from the first byte, optional signing.

pymavlink starts in MAVLink 1 unless ``MAVLINK20`` is set before ``mavutil`` is
imported (MAVLINK.md 7.4): a fence upload from a fresh connection then loses
its ``mission_type`` extension and lands in the mission slot.  This module sets
the variable before the import, and checks the result.

URLs follow pymavlink/MAVProxy: ``udpin:HOST:PORT`` (listen, as a ground
station does for SITL), ``udpout:HOST:PORT``, ``tcp:HOST:PORT``,
``tcpin:HOST:PORT``, or a serial device path with a baud rate.
"""

from __future__ import annotations

import hashlib
import os
import re

os.environ.setdefault("MAVLINK20", "1")
os.environ["MAVLINK20"] = "1"

from pymavlink import mavutil  # noqa: E402  (must follow MAVLINK20)

from mavplan.errors import InputError, Problem  # noqa: E402

if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":  # pragma: no cover - import order guard
    raise ImportError(
        "pymavlink was imported before mavplan.link.connection and speaks MAVLink 1; "
        "import mavplan.link first or set MAVLINK20=1"
    )

mavlink = mavutil.mavlink

#: Default ground-station ids: MAVSDK/QGC use 245/190 or 255/190; we take 255/190 (MISSIONPLANNER).
GCS_SYSTEM_ID = 255
GCS_COMPONENT_ID = mavlink.MAV_COMP_ID_MISSIONPLANNER

_URL = re.compile(r"^(udpin|udpout|udp|tcp|tcpin):([^:]*):(\d+)$")


def parse_signing_key(text: str, *, option: str = "--signing-key") -> bytes:
    """A 32-byte MAVLink 2 signing key from 64 hex digits, or SHA-256 of a passphrase (as MAVProxy)."""
    candidate = text.strip()
    if re.fullmatch(r"[0-9a-fA-F]{64}", candidate):
        return bytes.fromhex(candidate)
    if not candidate:
        raise InputError(Problem(option, text, "64 hex digits or a non-empty passphrase"))
    return hashlib.sha256(candidate.encode("utf-8")).digest()


def normalize_url(url: str, *, option: str = "link") -> str:
    """Check a connection URL and return it in pymavlink's form (``udpin:127.0.0.1:14550``)."""
    url = url.strip()
    url = url.replace("://", ":")
    if _URL.match(url):
        return url
    if url.startswith("/dev/") or url.upper().startswith("COM"):
        return url
    raise InputError(
        Problem(option, url, "udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT or a serial device")
    )


def open_connection(
    url: str,
    *,
    source_system: int = GCS_SYSTEM_ID,
    source_component: int = GCS_COMPONENT_ID,
    baud: int = 57600,
    signing_key: bytes | None = None,
    allow_unsigned: bool = False,
) -> mavutil.mavfile:
    """Open ``url`` speaking MAVLink 2; with ``signing_key``, sign everything sent and drop unsigned input.

    ``allow_unsigned`` keeps unsigned input (RADIO_STATUS is always let through,
    as MAVProxy and ArduPilot do).
    """
    url = normalize_url(url)
    conn = mavutil.mavlink_connection(
        url, baud=baud, source_system=source_system, source_component=source_component
    )
    if conn.WIRE_PROTOCOL_VERSION != "2.0":  # pragma: no cover - guarded at import
        raise RuntimeError("pymavlink connection is not MAVLink 2")
    if signing_key is not None:
        if len(signing_key) != 32:
            raise InputError(Problem("signing key", len(signing_key), "32 bytes"))
        always_allowed = {mavlink.MAVLINK_MSG_ID_RADIO_STATUS}

        def _allow_unsigned(_mav, msg_id: int) -> bool:
            return allow_unsigned or msg_id in always_allowed

        conn.setup_signing(signing_key, sign_outgoing=True, allow_unsigned_callback=_allow_unsigned)
    return conn
