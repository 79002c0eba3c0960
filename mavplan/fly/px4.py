"""The PX4 fixed-wing adapter of :class:`~mavplan.fly.firmware.Autopilot`.

What PX4 does, as measured in PX4 v1.17-dev SITL with its SIH fixed wing
(tuned airframe, speed factor 4; docs/px4.md has the whole list):

* modes: HEARTBEAT ``custom_mode`` carries the main mode in bits 16-23 and
  the sub mode in bits 24-31 (PX4 ``px4_custom_mode.h``); AUTO.MISSION is
  main 4 / sub 4, AUTO.LOITER 4 / 3, AUTO.RTL 4 / 5, set with
  MAV_CMD_DO_SET_MODE (param1 MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, param2 main,
  param3 sub), acked ACCEPTED.  A fresh vehicle sits in AUTO.LOITER;
* arming: MAV_CMD_COMPONENT_ARM_DISARM is refused with a "Preflight Fail: ..."
  STATUSTEXT while the estimator settles after boot ("heading estimate not
  stable"); in AUTO.MISSION the armed vehicle takes off at once ("Takeoff
  detected", runway take-off along the NAV_TAKEOFF item's course, climbing
  about 7 m/s) and disarms by itself after the landing ("Disarmed by landing");
* release: MAV_CMD_DO_SET_MISSION_CURRENT answers UNSUPPORTED (3); the
  MISSION_SET_CURRENT message moves the vehicle off a NAV_LOITER_UNLIM hold;
* speed: MAV_CMD_DO_CHANGE_SPEED type 0 (airspeed) is ACCEPTED at any value
  and clamped to FW_AIRSPD_MIN..MAX (25 m/s flew 19.4 with MAX 20); -1 and -2
  return to FW_AIRSPD_TRIM; the airspeed settles in about 16 vehicle seconds;
  ground speed = 1.005 x airspeed in still air (SIH has no wind model);
* waypoints: switched at NAV_ACC_RAD whatever the item's param2 (39.5 m with
  NAV_ACC_RAD 40), so the switch distance the mission was built for must be
  the vehicle's NAV_ACC_RAD (:mod:`mavplan.mission.preflight` checks it);
* missions: a fixed-wing mission needs a landing (MIS_TKO_LAND_REQ 2); after
  a finished mission, uploading the same mission again keeps its end index
  (PX4 skips re-activation when the mission's CRC is unchanged) and arming
  then reports "Mission finished, landed": clear the mission before upload;
* integer parameters (MIS_TKO_LAND_REQ, ...) arrive byte-wise in PARAM_VALUE's
  float (MAV_PARAM_TYPE_INT32): decoded here;
* time: ``time_boot_ms`` runs at the speed factor (3.83-3.93 x the wall clock
  at factor 4), and every instance has its own boot clock;
* links: each instance's UDP links answer only the *first* address:port that
  sent to them after boot (later clients from other ports get nothing), so a
  ground station that reconnects must keep its port: listen with
  ``udpin:127.0.0.1:14540+N`` (the API link sends there from boot) rather
  than ``udpout`` from a fresh port;
* heights (issue 16; PX4's fixed-wing mode manager and navigator): a
  waypoint counts as reached only within NAV_FW_ALT_RAD (10 m) of its
  height, and a UAV laterally within its switch distance of the current
  waypoint but more than NAV_FW_ALT_RAD off in height is switched to a
  *loiter about that waypoint* (radius NAV_LOITER_RAD, 80 m) until the
  height is reached.  In the campaign (seeds 2412/2413) 6 of 8 flights did
  that in the first 3-35 s of the schedule, in the plan's descent from the
  start height (ORBIT_EXECUTION_STATUS about a timed waypoint; up to 60 m
  cross-track, 83 m clock error), because TECS descends at only
  FW_T_SINK_R_SP (2 m/s) in AUTO where the plan asks up to 2.7 m/s (8 deg at
  19 m/s) and lags 10-13 m.  ``fly`` therefore sets NAV_FW_ALT_RAD
  (:data:`ALT_ACCEPTANCE_M`) and FW_T_SINK_R_SP / FW_T_CLMB_R_SP (the
  mission's steepest timed leg where that is more, up to FW_T_SINK_MAX /
  FW_T_CLMB_MAX: :data:`VERTICAL_RATE_MARGIN`) for the flight and restores them after
  (:meth:`Px4.flight_parameters`); the landing is not affected (PX4 uses
  NAV_FW_ALTL_RAD before a landing, and a fixed-wing take-off completes on its
  height alone);
* airspeed response: the airspeed follows a DO_CHANGE_SPEED as a first-order
  lag of about 5 s (fitted to 16 campaign flights, rms 0.8 m/s; TECS's
  FW_T_TAS_TC 5 s behind a 1 m/s^2 setpoint slew), i.e. an 8 m/s step of the
  plan takes about 10 s: the clock keeper follows the plan averaged over
  that (:attr:`Px4.speed_change_m_s2`) and commands 4 s ahead
  (:attr:`Px4.command_lead_s`).  Replayed on the 16 campaign plans with that
  response, the along-track clock error p95 falls from 13.6 m (mean; the law
  before: the plan's steps, 6 s ahead) to 10.0 m.
* a hold that ends on board (``--timed-hold``, issue 17; measured stop 24,
  one SIH at factor 4 on its NAV_LOITER_UNLIM hold): the mission uploaded
  again in flight with the hold as NAV_LOITER_TIME (param1 seconds, param3
  the radius, param4 1) *and that item's ``current`` flag set* keeps the
  current index, and the timer starts about 2.2 vehicle seconds after the
  upload's ack (the UAV left 42.2 s after the ack of a 40 s hold).  Without
  the flag PX4 restarts the mission at item 0 (it went 2 -> 0 -> 2 within
  1 s, airborne).  At the timer's end the UAV leaves at once toward the next
  item from wherever it is on the circle (no wait for the tangent): the timer
  must end where the release point is passed.
"""

from __future__ import annotations

import struct
from dataclasses import replace

from mavplan.fly.firmware import Autopilot, Command, FlightParameter, Limits, ParameterVerdict
from mavplan.fly.link_loss import PX4_PARAMETERS as LINK_LOSS_PARAMETERS
from mavplan.fly.link_loss import LinkLossVerdict, px4_link_loss
from mavplan.link.connection import mavlink
from mavplan.mission.items import Firmware, MissionItem
from mavplan.mission.preflight import (
    PX4_PARAMETERS,
    SWITCH_DISTANCE_TOLERANCE_M,
    px4_mission_problems,
    switch_distance_of,
)

#: PX4 main modes (px4_custom_mode.h, PX4_CUSTOM_MAIN_MODE_*).
MAIN_MODES = {1: "MANUAL", 2: "ALTCTL", 3: "POSCTL", 4: "AUTO", 5: "ACRO", 6: "OFFBOARD", 7: "STABILIZED", 8: "RATTITUDE"}
#: AUTO sub modes (PX4_CUSTOM_SUB_MODE_AUTO_*); the names mavplan fly uses for the three it commands.
AUTO_SUB_MODES = {1: "READY", 2: "TAKEOFF", 3: "LOITER", 4: "AUTO", 5: "RTL", 6: "LAND", 8: "FOLLOW", 9: "PRECLAND"}
_SET = {"AUTO": (4, 4), "LOITER": (4, 3), "RTL": (4, 5)}
#: PX4 parameters ``fly`` may set for the flight (:func:`px4_flight_parameters`), read in the preflight.
FLIGHT_PARAMETERS = ("NAV_FW_ALT_RAD", "FW_T_SINK_R_SP", "FW_T_CLMB_R_SP")
#: NAV_FW_ALT_RAD (m) for the flight: far more than the 10-13 m a descent lagged in the campaign, so a height
#: error never makes PX4 loiter about a timed waypoint or hold on to it (its heights are still flown by TECS).
ALT_ACCEPTANCE_M = 50.0
#: FW_T_SINK_R_SP / FW_T_CLMB_R_SP for the flight: this times the steepest sink / climb of the mission's timed
#: and lead-in legs (m/s), so TECS's height reference keeps up with the plan's.  Not more: SIH flights with
#: 1.5 times it (sinks of 3.3-4.6 m/s) lost 1-3 m/s of airspeed in the descent (throttle swinging 33-93 %,
#: 14.4-20.5 m/s at 20 commanded) where 2 m/s cost 0.5-2 (16.7-18.3 m/s), and fell 27-28 m behind.
VERTICAL_RATE_MARGIN = 1.0
#: PX4 parameters that are INT32 (sent byte-wise in PARAM_VALUE.param_value).
INT_PARAMETERS = frozenset({"MIS_TKO_LAND_REQ", "NAV_DLL_ACT", "COM_DL_LOSS_T", "COM_DLL_EXCEPT"})


def split_custom_mode(custom_mode: int) -> tuple[int, int]:
    """(main mode, sub mode) of a PX4 HEARTBEAT ``custom_mode``."""
    return (int(custom_mode) >> 16) & 0xFF, (int(custom_mode) >> 24) & 0xFF


def decode_int_parameter(value: float) -> int:
    """The INT32 a PX4 PARAM_VALUE carries byte-wise in its float field."""
    return int(struct.unpack("<i", struct.pack("<f", float(value)))[0])


class Px4(Autopilot):
    """PX4 fixed wing (MAV_AUTOPILOT_PX4, MAV_TYPE_FIXED_WING); see the module docstring."""

    firmware = Firmware.PX4
    #: The airspeed lags a DO_CHANGE_SPEED by a first-order ~5 s (module docstring): 8 m/s in ~10 s.
    speed_change_m_s2 = 0.8
    #: Seconds ahead the keeper commands the plan's speed (best of 3-6 s replayed with that response).
    command_lead_s = 4.0
    #: The averaged plan's speed falls to 0 past T: 4 s ahead the command sank to FW_AIRSPD_MIN for the last
    #: 4 s (mock: arrival +0.6/+0.8 s); the plan's last speed instead
    end_feedforward = True
    #: Vehicle seconds from a flight upload's ack to the start of a NAV_LOITER_TIME's timer (module docstring)
    timed_hold_lag_s = 2.2

    def timed_hold_mission(self, items: list[MissionItem], hold_seq: int, duration_s: float) -> list[MissionItem]:
        """``items`` with the NAV_LOITER_UNLIM ``hold_seq`` as a NAV_LOITER_TIME of ``duration_s`` (s), marked current.

        The same centre, height and radius (param3, signed: the direction), so the circle flown does not change;
        param4 1 (cross-track exit); ``current`` 1 keeps PX4 on this item when the mission is taken in flight.
        """
        hold = items[hold_seq]
        if hold.command != mavlink.MAV_CMD_NAV_LOITER_UNLIM:
            raise ValueError(f"item {hold_seq} is {hold.command_name()}, not the NAV_LOITER_UNLIM hold")
        if not duration_s > 0:
            raise ValueError(f"a timed hold needs a positive duration, not {duration_s!r} s")
        timed = replace(hold, command=mavlink.MAV_CMD_NAV_LOITER_TIME, param1=float(duration_s), param2=0.0,
                        param4=1.0, current=1)
        return [replace(it, current=0) for it in items[:hold_seq]] + [timed] + \
            [replace(it, current=0) for it in items[hold_seq + 1:]]

    def mode_name(self, custom_mode: int, base_mode: int) -> str:
        if not base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return "UNKNOWN"
        main, sub = split_custom_mode(custom_mode)
        if main == 4:
            return AUTO_SUB_MODES.get(sub, f"AUTO{sub}")
        return MAIN_MODES.get(main, f"MODE{main}")

    def set_mode(self, mode: str) -> Command:
        main, sub = _SET[mode]
        return Command(mavlink.MAV_CMD_DO_SET_MODE,
                       (float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(main), float(sub), 0, 0, 0, 0),
                       f"mode {mode} ({main}/{sub})")

    def change_airspeed(self, airspeed_m_s: float) -> Command:
        # param1 0 = airspeed, param2 m/s, param3 -1 = throttle unchanged (PX4 clamps to FW_AIRSPD_MIN..MAX).
        return Command(mavlink.MAV_CMD_DO_CHANGE_SPEED, (0.0, float(airspeed_m_s), -1.0, 0, 0, 0, 0),
                       f"airspeed {airspeed_m_s:.1f}")

    @property
    def clear_before_upload(self) -> bool:
        return True  # a finished mission uploaded again keeps its end index

    def stream_rates_hz(self) -> dict[int, float]:
        """What ``mavplan fly`` reads, and 0 (stop) for the API link's heavy defaults.

        PX4 SITL's API link streams ~1600 messages per wall second at speed factor 4 (ATTITUDE 376,
        HIGHRES_IMU 197, ATTITUDE_QUATERNION 188, GLOBAL_POSITION_INT 179, LOCAL_POSITION_NED and
        ODOMETRY 118 each, ...): more than a Python ground station parses for two vehicles on a
        loaded machine, so its queue and its view of the vehicle's time fall behind.
        """
        m = mavlink
        off = (m.MAVLINK_MSG_ID_ATTITUDE, m.MAVLINK_MSG_ID_HIGHRES_IMU, m.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
               m.MAVLINK_MSG_ID_LOCAL_POSITION_NED, m.MAVLINK_MSG_ID_ODOMETRY, m.MAVLINK_MSG_ID_ALTITUDE,
               m.MAVLINK_MSG_ID_DISTANCE_SENSOR, m.MAVLINK_MSG_ID_ATTITUDE_TARGET,
               m.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED, m.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,
               m.MAVLINK_MSG_ID_OPEN_DRONE_ID_LOCATION, m.MAVLINK_MSG_ID_OPEN_DRONE_ID_SYSTEM)
        return {msg_id: 0.0 for msg_id in off} | {
            m.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 5.0,
            m.MAVLINK_MSG_ID_VFR_HUD: 5.0,
            m.MAVLINK_MSG_ID_MISSION_CURRENT: 2.0,
            m.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT: 2.0,
            m.MAVLINK_MSG_ID_GPS_RAW_INT: 1.0,
            m.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
            m.MAVLINK_MSG_ID_SYSTEM_TIME: 1.0,
            m.MAVLINK_MSG_ID_HOME_POSITION: 0.5,
            m.MAVLINK_MSG_ID_WIND_COV: 1.0,  # the estimator's wind, against the plan's wind margin (mavplan.fly.wind)
        }

    def parameter_names(self) -> list[str]:
        return [*PX4_PARAMETERS, *LINK_LOSS_PARAMETERS, *FLIGHT_PARAMETERS]

    def judge_link_loss(self, values: dict[str, float]) -> LinkLossVerdict:
        """NAV_DLL_ACT after COM_DL_LOSS_T, unless COM_DLL_EXCEPT bit 0 exempts mission mode (mavplan.fly.link_loss)."""
        return px4_link_loss(values)

    def int_parameter(self, name: str) -> bool:
        return name in INT_PARAMETERS

    def judge_parameters(self, values: dict[str, float], mission, vehicle_settings) -> ParameterVerdict:
        """:func:`mavplan.mission.preflight.px4_mission_problems` on the decoded values; limits for clock keeping."""
        decoded = {k: (float(decode_int_parameter(v)) if k in INT_PARAMETERS else float(v)) for k, v in values.items()}
        verdict = ParameterVerdict(values=decoded)
        verdict.problems += [f"{p.parameter} = {'not read' if p.value is None else f'{p.value:g}'}, "
                             f"the mission needs {p.needed}" for p in px4_mission_problems(mission, decoded)]
        if verdict.problems:
            return verdict
        lo, hi = decoded["FW_AIRSPD_MIN"], decoded["FW_AIRSPD_MAX"]
        verdict.notes.append(f"hold radius {mission.release.hold_radius_m:.0f} m from the mission item "
                             f"(NAV_LOITER_RAD {decoded.get('NAV_LOITER_RAD', float('nan')):g} m is not used)")
        verdict.limits = Limits(
            airspeed_min=max(lo, float(vehicle_settings.airspeed_min)),
            airspeed_max=min(hi, float(vehicle_settings.airspeed_max)),
            switch_distance_m=float(switch_distance_of(mission) or decoded["NAV_ACC_RAD"]),
            loiter_radius_m=mission.release.hold_radius_m,
            roll_limit_deg=decoded.get("FW_R_LIM"),
        )
        return verdict

    def rebuild_options(self, values: dict[str, float], mission) -> dict[str, float]:
        """PX4 switches waypoints at NAV_ACC_RAD whatever the item says: a mission built for another switch
        distance is rebuilt for the vehicle's (its speed commands then trigger that far early)."""
        acc, built_for = values.get("NAV_ACC_RAD"), switch_distance_of(mission)
        if acc is None or built_for is None or abs(float(acc) - built_for) <= SWITCH_DISTANCE_TOLERANCE_M:
            return {}
        return {"switch_distance_m": float(acc)}

    def flight_parameters(self, values: dict[str, float], mission) -> list[FlightParameter]:
        """:func:`px4_flight_parameters` (the module docstring's heights)."""
        return px4_flight_parameters(values, mission)

    def booting(self, status_text: str) -> bool:
        text = status_text.lower()
        return any(w in text for w in ("preflight fail", "estimate not stable", "ekf", "gps", "not ready", "calibrat"))


def steepest_rates(mission) -> tuple[float, float]:
    """(climb, sink) m/s, both >= 0: the steepest of ``mission``'s timed and lead-in legs (its flyability legs)."""
    legs = [leg for leg in mission.flyability.legs if leg.kind in ("timed", "lead-in")]
    climb = max((leg.climb_rate_m_s for leg in legs), default=0.0)
    sink = -min((leg.climb_rate_m_s for leg in legs), default=0.0)
    return max(climb, 0.0), max(sink, 0.0)


def px4_flight_parameters(values: dict[str, float], mission) -> list[FlightParameter]:
    """What a PX4 fixed wing flies ``mission`` with, from its decoded parameters ``values`` (restored after).

    * NAV_FW_ALT_RAD raised to :data:`ALT_ACCEPTANCE_M` (m) where it is smaller;
    * FW_T_SINK_R_SP / FW_T_CLMB_R_SP raised to :data:`VERTICAL_RATE_MARGIN` times the mission's steepest sink /
      climb (:func:`steepest_rates`), at most FW_T_SINK_MAX / FW_T_CLMB_MAX, where they are smaller.

    A parameter not read is left alone (nothing to restore it to); none is ever lowered.
    """
    out: list[FlightParameter] = []
    alt = values.get("NAV_FW_ALT_RAD")
    if alt is not None and alt < ALT_ACCEPTANCE_M:
        out.append(FlightParameter("NAV_FW_ALT_RAD", ALT_ACCEPTANCE_M,
                                   "a height error over it makes PX4 loiter about a timed waypoint"))
    climb, sink = steepest_rates(mission)
    for name, cap_name, needed, what in (("FW_T_SINK_R_SP", "FW_T_SINK_MAX", sink, "sink"),
                                         ("FW_T_CLMB_R_SP", "FW_T_CLMB_MAX", climb, "climb")):
        own, cap = values.get(name), values.get(cap_name)
        if own is None or cap is None or needed <= 0:
            continue
        want = round(min(VERTICAL_RATE_MARGIN * needed, cap), 2)
        if want > own + 1e-3:
            out.append(FlightParameter(name, want, f"the plan's steepest {what} is {needed:.2f} m/s; TECS flies "
                                                   f"AUTO heights at {own:g} m/s"))
    return out
