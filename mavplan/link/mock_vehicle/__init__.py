"""A mock fixed-wing vehicle: the vehicle side of the MAVLink mission protocol on a real socket.

It is a real MAVLink 2 peer on loopback (pymavlink framing, optional signing),
not a function call: a ground station talks to it exactly as it would talk to
ArduPlane or PX4 SITL, and the tests can then look at what the vehicle *really*
stored.  With ``MockVehicleConfig(fly=True)`` it also flies: a kinematic
fixed-wing model (``flight``) under an autopilot that arms, changes modes,
streams telemetry on its own sim clock (``speedup``) and executes the mission
as ArduPlane or PX4 SITL does at the MAVLink level (``autopilot``).

Modules (one idea each; this package re-exports the public names)
==================================================================

``config``    ``MockVehicleConfig``, link modes, ``TransferRecord``, result names.
``faults``    ``LinkFaults`` / ``FaultInjector`` (loss, duplicates, reordering,
              delay) and ``Rejection``.
``firmware``  ArduPilot's and PX4's item storage rules (what is refused, what
              reads back), usable without a socket.
``protocol``  ``MockVehicle``: the mission-protocol state machines (upload,
              download, clear, set current) and commands of one system id.
``server``    the sockets and threads: ``MockFleet``, ``serve``.
``flight``    the kinematic point-mass model and its guidance (ArduPilot's L1
              controller ported, legs and loiters; docs/holds.md).
``holds``     figures of a flown hold (radius, period, phase drift), to hold
              the mock against recordings of the real firmware.
``params``    the parameters and their real SITL defaults (PARAM_* protocol).
``autopilot`` sim clock, arming, modes, commands, streams, mission execution
              (``fly=True``); its docstring lists what was checked on real SITL.
``lua``       ArduPilot Lua scripts on a flying ArduPilot mock (``lua_script``):
              a fake of the scripting API under lupa (docs/onboard.md).

Flying vehicles for ``mavplan fly`` (one per plan, own port, own boot clock)::

    configs = configs_for_plans(plans, speedup=20, wind=Wind(6, 270, 1))
    with MockFleet(configs) as fleet:
        fleet.urls          # ["udpout:127.0.0.1:PORT1", ...] in plan order, sysids 1, 2, ...
        fleet.vehicles[0].flight()   # the true position / airspeed / mode (tests)

Public API (stable; other modules and tests build on it)
=========================================================

``MockVehicleConfig``  what one vehicle is: ``sysid``, ``firmware``
    (``Firmware.ARDUPILOT`` / ``Firmware.PX4``), link (``host``, ``port``,
    ``mode``, ``transport``), ``home`` (and the home the vehicle itself has,
    ``vehicle_home``: PX4's ``SIH_LOC_H0`` from ``params``, plus
    ``gps_alt_offset_m``), ``max_items``, ``signing_key``, fault
    injection (``faults_in``, ``faults_out``, ``seed``, ``reject``,
    ``reboot_at``, ``reboot_s``, ``silent``) and timing overrides
    (``retry_s``, ``timeout_s``, ``heartbeat_interval_s``).
``MockFleet(configs, share_port=False, on_event=None)``  context manager that
    runs the vehicles in background threads::

        with MockFleet([MockVehicleConfig(sysid=1, firmware=Firmware.PX4)]) as fleet:
            url = fleet.urls[0]                # e.g. "udpout:127.0.0.1:40123"
            ...                                # a GCS connects to url
            items = fleet.vehicles[0].items()  # what is stored on the vehicle

    ``fleet.urls[i]`` is the URL a ground station opens for vehicle ``i``;
    ``fleet.vehicle(sysid)``, ``fleet.url(sysid)`` look one up by system id.
``MockVehicle`` (obtained from the fleet; thread-safe getters):
    ``items(mission_type)`` the plan as a download would return it (ArduPilot:
    seq 0 is the current home), ``current_seq``, ``home``, ``plan_id(type)``, ``rebooting``,
    ``transfers()`` / ``wait_transfer(...)`` completed transfers as
    ``TransferRecord``, ``statustexts()``, ``reboots``, ``rejected_signatures``,
    ``fault_log()``.
``LinkFaults(loss, duplicate, reorder, delay_s)``  faults of one direction.
``Rejection(result, seq=None, mission_type=None, times=None)``  answer an
    upload with a given MAV_MISSION_RESULT on MISSION_COUNT (``seq=None``) or
    on item ``seq``.
``FaultInjector``  the seeded decision maker behind ``LinkFaults`` (public so
    tests can check reproducibility).
``serve(fleet, duration_s=None)``  run a fleet until the time is up or Ctrl-C
    (``mavplan mock-vehicle``).
``ardupilot_mission_item``, ``ardupilot_fence_item``, ``ardupilot_rally_item``,
``px4_item``  the firmware item models: ``item -> (MAV_MISSION_RESULT, item as
    read back)``, usable without a socket.
``MockVehicle.wait_for(predicate)``, ``upload_in_progress()``: for tests that
    must wait for the vehicle thread without sleeping.

Who sends first (``LinkMode``)
------------------------------
* ``LISTEN`` (default): the vehicle binds ``host:port`` (``port=0``: the OS
  picks a free one) like SITL's TCP 5760 or a ``udpin`` serial port; the GCS
  connects with ``udpout:HOST:PORT`` (UDP) or ``tcp:HOST:PORT`` (TCP).  Over
  UDP the vehicle learns the GCS address from the first packet it receives, so
  the GCS must send something first (its HEARTBEAT, or the MISSION_COUNT).
  Every message goes to every GCS address heard (pymavlink's UDP server), so a
  GCS must look at ``target_system`` as real ones do.
* ``CONNECT``: the vehicle sends to a GCS that listens on ``host:port``, like
  ArduPilot ``--serial0 udpclient:127.0.0.1:14550`` or PX4 SITL sending to
  14550/14540; the GCS opens ``udpin:HOST:PORT``.  With ``port=0`` the mock
  picks a free port for the GCS.  UDP only.

Firmware conventions modelled (sources in /work/shared/MAVLINK.md 1, 2, 7, 9)
-----------------------------------------------------------------------------
ArduPilot (ArduPlane): requests items with the float MISSION_REQUEST and accepts
MISSION_ITEM_INT (or MISSION_ITEM, with a statustext) answers; mission seq 0 is
home and reads back as the vehicle's home; uploads are not atomic (MISSION_COUNT
truncates the stored mission, items are stored as they arrive; the fence is the
exception, written on completion, as AP's MissionItemProtocol_Fence does); an
item with the wrong seq gets a MISSION_ACK(INVALID_SEQUENCE) while the transfer
continues; re-request after 1 s, cancel with OPERATION_CANCELLED after 8 s
without an item; more than ``max_items`` (default 700) -> NO_SPACE; a second GCS
during an upload -> DENIED; read-back normalises (frame 5/6 -> 0/3, DO items in
frame 0 with x=y=z=0, autocontinue 1, altitude truncated to whole cm, WP
param2/param3 to whole metres 0..255, LOITER/TAKEOFF/LAND params to integers);
NaN params rejected (INVALID_PARAMn) except param4 of WAYPOINT/LAND/TAKEOFF; fence
and rally need MAVLink 2.  Commands: the AP_Mission list (AP checks the
command list at upload, not whether Plane flies it).  MISSION_CLEAR_ALL with
MAV_MISSION_TYPE_ALL is answered UNSUPPORTED (AP has no protocol handler for
type 255; PX4 clears all three plans).  After a clear, ArduPilot's mission
still holds home at seq 0 (count 1).

PX4: requests with MISSION_REQUEST_INT (float MISSION_REQUEST after the GCS
used the float messages); uploads are atomic (the new plan replaces the old one
only after the last item); positional commands only in frames 0/3 (and 5/6 with
MISSION_ITEM_INT), non-positional commands (DO_CHANGE_SPEED, DO_LAND_START,
NAV_DELAY, DO_JUMP, RTL ...) only in frame 2 (a command in the other kind of
frame -> UNSUPPORTED; any other frame -> UNSUPPORTED_FRAME); no
NAV_LOITER_TURNS (UNSUPPORTED); fence/rally commands inside mission_type 0 and
fence polygons with fewer than 3 vertices -> ERROR; an out-of-order item is
ignored; a re-sent last item after completion is re-ACKed ACCEPTED; a re-sent
MISSION_COUNT while waiting for item 0 re-requests item 0; another GCS during a
transfer -> ERROR; 250 ms re-request, 5 s protocol timeout; ``max_items``
default 65534 (SITL; 500 on NuttX boards).  PX4 itself does not range-check
latitude/longitude at upload (its navigator's feasibility check rejects such
a mission later); the mock reports it at upload as INVALID_PARAM5_X/6_Y so that
the error is visible (``MockVehicleConfig.check_coordinates``).  Read-back: WP
param3 lost, yaw (param4) wrapped to 0..360, frame 5/6 (or 0/3 in float mode).

Both firmwares: set-current by MISSION_SET_CURRENT or MAV_CMD_DO_SET_MISSION_CURRENT
(COMMAND_LONG/INT, ACCEPTED or DENIED), answered by MISSION_CURRENT; MAV_CMD_REQUEST_MESSAGE
for HEARTBEAT (sent at once, so a ground station need not wait for the 1 Hz beat),
HOME_POSITION and AUTOPILOT_VERSION; other commands are acked UNSUPPORTED.

Code read for this: PX4-Autopilot ``src/modules/mavlink/mavlink_mission.cpp``
(parse/format_mavlink_mission_item, handle_mission_*), ArduPilot
``libraries/GCS_MAVLink/MissionItemProtocol.cpp`` and
``libraries/AP_Mission/AP_Mission.cpp`` (sanity_check_params,
mavlink_int_to_mission_cmd).

Not modelled: MAVLink 1 framing of outgoing messages, opaque_id (pymavlink
2.4.50 has no such field), partial lists, terrain frames on PX4, ArduPilot's
byte packing of commands other than those in ``ardupilot_mission_item`` (kept
as sent), flight dynamics (the flight model is kinematic).
"""

from mavplan.link.mock_vehicle.autopilot import FlightSnapshot
from mavplan.link.mock_vehicle.config import (
    AUTOPILOT_COMPONENT,
    PX4_SIH_HOME_ALT,
    SITL_HOME,
    LinkMode,
    MockVehicleConfig,
    TransferRecord,
    Transport,
    configs_for_plans,
    mission_result_name,
    parse_mission_result,
)
from mavplan.link.mock_vehicle.faults import FaultInjector, LinkFaults, Rejection
from mavplan.link.mock_vehicle.firmware import (
    ardupilot_fence_complete,
    ardupilot_fence_item,
    ardupilot_mission_item,
    ardupilot_rally_item,
    px4_check_for_type,
    px4_item,
)
from mavplan.link.mock_vehicle.flight import Wind
from mavplan.link.mock_vehicle.protocol import MockVehicle
from mavplan.link.mock_vehicle.server import MockFleet, serve

__all__ = [
    "AUTOPILOT_COMPONENT",
    "SITL_HOME",
    "PX4_SIH_HOME_ALT",
    "serve",
    "ardupilot_mission_item",
    "ardupilot_fence_item",
    "ardupilot_rally_item",
    "ardupilot_fence_complete",
    "px4_item",
    "px4_check_for_type",
    "LinkMode",
    "Transport",
    "LinkFaults",
    "Rejection",
    "MockVehicleConfig",
    "TransferRecord",
    "FaultInjector",
    "MockVehicle",
    "MockFleet",
    "Wind",
    "configs_for_plans",
    "FlightSnapshot",
    "mission_result_name",
    "parse_mission_result",
]
