"""Is this mission flyable by *this* vehicle?  Its parameters against what the mission commands.

``mavplan fly`` reads the vehicle's parameters before take-off and refuses
(exit 1, before anything moves) when a mission needs more than the vehicle
will do; each refusal names the UAV, the parameter, its value and what the
mission needs.  This module holds the judgement, pure and testable without a
vehicle: the caller reads the parameters (``PX4_PARAMETERS``) and passes them
as a mapping name -> value.

PX4 fixed wing (facts measured in PX4 v1.17 SIH, see docs/px4.md):

* speed: a DO_CHANGE_SPEED outside FW_AIRSPD_MIN..FW_AIRSPD_MAX is ACCEPTED
  and silently clamped (25 m/s commanded, 19.4 flown with MAX 20), so a plan
  whose legs need airspeeds outside the band runs off the schedule's clock
  without any error from the vehicle: refused here instead.  The scenario's
  ``vehicle.airspeed_min/max`` (the band clock keeping commands in) must lie
  inside the vehicle's band too;
* switch distance: PX4 switches waypoints at NAV_ACC_RAD whatever the item's
  param2 says; the mission builder wrote the distance it assumed into every
  NAV_WAYPOINT's param2, so a mismatch means speed triggers that fire at the
  wrong place: rebuild with the vehicle's value;
* turns: the bank a leg needs against FW_R_LIM (deg); climbs and sinks
  against FW_T_CLMB_MAX / FW_T_SINK_MAX (m/s);
* landing: MIS_TKO_LAND_REQ 2 or 3 (the fixed-wing default 2) rejects a
  mission without NAV_LAND, 1 or 3 one without NAV_TAKEOFF; the glide slope
  from the approach loiter's tangent exit to the touchdown must not exceed
  FW_LND_ANG (deg), or PX4 rejects the mission at upload.

Units: m, m/s, degrees.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass

from mavplan.errors import JobError
from mavplan.geodesy import GeodeticOrigin, geodetic_to_enu
from mavplan.mission import mavlink_ids as mavlink

#: The PX4 parameters the judgement reads (``mavplan fly`` requests each with PARAM_REQUEST_READ).
PX4_PARAMETERS = (
    "FW_AIRSPD_MIN", "FW_AIRSPD_TRIM", "FW_AIRSPD_MAX", "NAV_ACC_RAD", "NAV_LOITER_RAD", "FW_R_LIM",
    "FW_T_CLMB_MAX", "FW_T_SINK_MAX", "FW_LND_ANG", "MIS_TKO_LAND_REQ",
)
#: A switch distance differing by more than this (m) from the mission's is a mismatch.
SWITCH_DISTANCE_TOLERANCE_M = 1.0


@dataclass(frozen=True)
class PreflightProblem:
    """One reason a vehicle cannot fly its mission as planned."""

    uav: str
    parameter: str
    value: float | None
    needed: str

    def __str__(self) -> str:
        shown = "not read" if self.value is None else f"{self.value:g}"
        return f"{self.uav}: {self.parameter} = {shown}, the mission needs {self.needed}"


def _items(built, command: int) -> list:
    return [it for it in built.plan.mission if it.command == command]


def switch_distance_of(built) -> float | None:
    """The PX4 switch distance (m) a mission was built for: its NAV_WAYPOINTs' param2 (None if none)."""
    values = {round(float(it.param2), 3) for it in _items(built, mavlink.MAV_CMD_NAV_WAYPOINT)}
    return max(values) if values else None


def _landing_slope_deg(built) -> float | None:
    """Glide slope (deg) from the approach loiter's tangent exit to NAV_LAND, as PX4 checks it."""
    mission = built.plan.mission
    lands = [k for k, it in enumerate(mission) if it.command == mavlink.MAV_CMD_NAV_LAND]
    if not lands or lands[0] == 0:
        return None
    land, before = mission[lands[0]], mission[lands[0] - 1]
    if before.command != mavlink.MAV_CMD_NAV_LOITER_TO_ALT:
        return None
    origin = GeodeticOrigin(land.x / 1e7, land.y / 1e7, 0.0)
    e, n, _u = geodetic_to_enu(before.x / 1e7, before.y / 1e7, 0.0, origin)
    distance = math.hypot(float(e), float(n))
    radius = abs(float(before.param2))
    run = math.sqrt(max(distance**2 - radius**2, 1e-9))
    return math.degrees(math.atan2(float(before.z) - float(land.z), run))


def px4_mission_problems(built, params: Mapping[str, float]) -> list[PreflightProblem]:
    """Every reason the PX4 vehicle with ``params`` cannot fly ``built`` (a BuiltMission) as planned."""
    name = built.name
    out: list[PreflightProblem] = []

    def get(key: str) -> float | None:
        v = params.get(key)
        if v is None or not math.isfinite(float(v)):
            out.append(PreflightProblem(name, key, None, "a value (parameter read failed)"))
            return None
        return float(v)

    lo, hi = get("FW_AIRSPD_MIN"), get("FW_AIRSPD_MAX")
    if lo is not None and hi is not None:
        for it in _items(built, mavlink.MAV_CMD_DO_CHANGE_SPEED):
            if int(it.param1) == mavlink.SPEED_TYPE_AIRSPEED and it.param2 > 0 and not lo - 1e-3 <= it.param2 <= hi + 1e-3:
                key = "FW_AIRSPD_MIN" if it.param2 < lo else "FW_AIRSPD_MAX"
                out.append(PreflightProblem(name, key, lo if it.param2 < lo else hi,
                                            f"airspeed {it.param2:.1f} m/s (DO_CHANGE_SPEED seq {it.seq}); PX4 would clamp it"))
        for leg in built.flyability.legs:
            if leg.kind in ("timed", "lead-in", "hold") and not lo - 1e-3 <= leg.airspeed_needed_m_s <= hi + 1e-3:
                key = "FW_AIRSPD_MIN" if leg.airspeed_needed_m_s < lo else "FW_AIRSPD_MAX"
                out.append(PreflightProblem(name, key, lo if key == "FW_AIRSPD_MIN" else hi,
                                            f"airspeed {leg.airspeed_needed_m_s:.1f} m/s on {leg.label} to keep the clock"))
        limits = built.flyability.limits
        if limits.airspeed_min < lo - 1e-3:
            out.append(PreflightProblem(name, "FW_AIRSPD_MIN", lo, f"<= vehicle.airspeed_min {limits.airspeed_min:g} m/s of the scenario"))
        if limits.airspeed_max > hi + 1e-3:
            out.append(PreflightProblem(name, "FW_AIRSPD_MAX", hi, f">= vehicle.airspeed_max {limits.airspeed_max:g} m/s of the scenario"))

    acc = get("NAV_ACC_RAD")
    built_for = switch_distance_of(built)
    if acc is not None and built_for is not None and abs(acc - built_for) > SWITCH_DISTANCE_TOLERANCE_M:
        out.append(PreflightProblem(name, "NAV_ACC_RAD", acc,
                                    f"{built_for:g} m, the switch distance it was built for "
                                    f"(rebuild with --acceptance-radius {acc:g})"))

    roll = get("FW_R_LIM")
    if roll is not None:
        worst = max(built.flyability.legs, key=lambda leg: leg.bank_deg, default=None)
        if worst is not None and worst.bank_deg > roll + 1e-3:
            out.append(PreflightProblem(name, "FW_R_LIM", roll, f"a bank of {worst.bank_deg:.1f} deg on {worst.label}"))
    climb, sink = get("FW_T_CLMB_MAX"), get("FW_T_SINK_MAX")
    if built.flyability.legs:
        up = max(built.flyability.legs, key=lambda leg: leg.climb_rate_m_s)
        down = min(built.flyability.legs, key=lambda leg: leg.climb_rate_m_s)
        if climb is not None and up.climb_rate_m_s > climb + 1e-3:
            out.append(PreflightProblem(name, "FW_T_CLMB_MAX", climb, f"a climb of {up.climb_rate_m_s:.2f} m/s on {up.label}"))
        if sink is not None and -down.climb_rate_m_s > sink + 1e-3:
            out.append(PreflightProblem(name, "FW_T_SINK_MAX", sink, f"a sink of {-down.climb_rate_m_s:.2f} m/s on {down.label}"))

    req = get("MIS_TKO_LAND_REQ")
    if req is not None:
        if int(req) in (2, 3) and not _items(built, mavlink.MAV_CMD_NAV_LAND):
            out.append(PreflightProblem(name, "MIS_TKO_LAND_REQ", req, "no landing (it has no NAV_LAND)"))
        if int(req) in (1, 3) and not _items(built, mavlink.MAV_CMD_NAV_TAKEOFF):
            out.append(PreflightProblem(name, "MIS_TKO_LAND_REQ", req, "no take-off (it has no NAV_TAKEOFF)"))
    slope = _landing_slope_deg(built)
    angle = get("FW_LND_ANG")
    if slope is not None and angle is not None and slope > angle + 1e-3:
        out.append(PreflightProblem(name, "FW_LND_ANG", angle, f"a glide slope of {slope:.2f} deg to NAV_LAND"))
    return out


def require_flyable(problems: list[PreflightProblem]) -> None:
    """JobError (exit 1) naming every problem, or nothing."""
    if problems:
        raise JobError("refused before take-off: " + "; ".join(str(p) for p in problems))
