"""The timing table of one UAV for the on-board clock keeper (``mavplan_clock.lua``).

A line-oriented text file, ``<uav>.clock.txt`` beside the missions (on the
vehicle: ``scripts/mavplan_clock.txt``), that Lua reads with ``io.open`` and
``string.gmatch``: one record per line, a key and whitespace-separated
numbers.  Positions are latitude / longitude in 1e-7 degrees (integers, as
ArduPilot's ``Location``) and height in metres above the scenario origin, so
the applet puts the plan and the aircraft in the same frame (ArduPilot's own
``Location:get_distance_NE``).

=============  ==============================================================
key            values
=============  ==============================================================
mavplan-clock  format version (1)
uav            the UAV's name
origin         lat_e7 lon_e7 alt_amsl_m of the scenario origin
slot           slot length dt (s); the trajectory point n is at t = n dt
hold           hold_seq lat_e7 lon_e7 up_m planned_radius_m
release        release_seq (the item the applet makes current to end the hold)
release_point  lat_e7 lon_e7 up_m (where the clockwise hold heads along the lead-in)
lead_in        lat_e7 lon_e7 up_m of A, then the lead-in length |A - q0| (m)
last_timed     seq of the last timed mission item
band           ground speeds v_min v_max the keeper may ask for (the plan's, with room to catch up)
plan_speeds    the scenario's v_min v_max (the lead-in's feasible speeds)
airspeed       the scenario's airspeed_min airspeed_max (the vehicle's AIRSPEED_* clip further)
gains          tau_s lead_s integral_s smooth_s min_change_m_s refresh_s (mavplan.fly.clock)
still_ratio    the still-air ground/air speed ratio (0: no wind triangle)
end_airspeed   airspeed (m/s) after the last timed item (the mission's last DO_CHANGE_SPEED)
item           seq t_s: each timed mission item and its planned time from t0
p              lat_e7 lon_e7 up_m: trajectory point n (rows in order, n = 0 .. N)
end            the last line (a table without it was cut short)
=============  ==============================================================
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from mavplan.geodesy import GeodeticOrigin, enu_to_geodetic
from mavplan.mission import mavlink_ids as mavlink
from mavplan.mission.items import Firmware

if TYPE_CHECKING:
    from mavplan.fly.plan import FleetPlan, UavPlan
    from mavplan.mission.builder import BuiltMission

FORMAT_VERSION = 1
#: The parameters the applet creates (param:add_table, prefix MVP_).
APPLET_PARAMETERS = ("MVP_ENABLE", "MVP_MODE", "MVP_T0_WK", "MVP_T0_S", "MVP_T0_MS", "MVP_REL_S", "MVP_GCS_S")
#: GPS time started 1980-01-06 00:00:00 UTC (Unix 315964800 s); GPS is ahead of UTC by the leap seconds (18 s since 2017).
GPS_EPOCH_UNIX_S = 315964800
GPS_LEAP_S = 18
WEEK_S = 604800


@dataclass(frozen=True)
class KeeperSettings:
    """The ground keeper's settings for one UAV that the applet uses too (m/s, s)."""

    v_min: float
    v_max: float
    tau_s: float = 6.0
    lead_s: float = 3.0
    integral_s: float = 40.0
    smooth_s: float = 0.0
    min_change: float = 0.3
    refresh_s: float = 2.0
    still_ratio: float = 0.0


def keeper_settings(fleet: FleetPlan, uav: UavPlan) -> KeeperSettings:
    """What ``mavplan fly`` gives the ground keeper of ``uav`` (mavplan.fly.flight._keep_clock), for its firmware."""
    from mavplan.fly.firmware import autopilot_for
    from mavplan.fly.flight import CATCH_UP_HIGH, CATCH_UP_LOW, SMOOTH_MAX_S

    sc = fleet.scenario
    lim = sc.limits  # type: ignore[attr-defined]
    ap = autopilot_for(uav.mission.firmware)
    rate = ap.speed_change_m_s2
    smooth = 0.0 if not rate else min(SMOOTH_MAX_S, max(0.0, (lim.v_max - lim.v_min) / rate))
    still = float(sc.vehicle.groundspeed_ratio) if ap.airspeed_from_wind else 0.0  # type: ignore[attr-defined]
    return KeeperSettings(v_min=CATCH_UP_LOW * lim.v_min, v_max=CATCH_UP_HIGH * lim.v_max, lead_s=ap.command_lead_s,
                          smooth_s=smooth, still_ratio=still)


def arduplane_keeper_settings(scenario: Any) -> KeeperSettings:
    """:func:`keeper_settings` for an ArduPlane, without the flight's modules (``mavplan plan`` writes the tables).

    mavplan.fly.flight's catch-up band (0.8 v_min .. 1.2 v_max) and smoothing window (at most 20 s of
    (v_max - v_min) / 0.8 m/s^2), the ArduPlane adapter's 3-s command lead and wind triangle;
    tests/fly/onboard/test_applet.py checks that the two agree.
    """
    lim = scenario.limits
    return KeeperSettings(v_min=0.8 * lim.v_min, v_max=1.2 * lim.v_max, lead_s=3.0,
                          smooth_s=min(20.0, max(0.0, (lim.v_max - lim.v_min) / 0.8)),
                          still_ratio=float(scenario.vehicle.groundspeed_ratio))


def _ll(p, origin: GeodeticOrigin) -> str:
    lat, lon, _h = enu_to_geodetic(float(p[0]), float(p[1]), float(p[2]), origin)
    return f"{int(round(float(lat) * 1e7))} {int(round(float(lon) * 1e7))} {float(p[2]):.2f}"


def table_text(fleet: FleetPlan, uav: UavPlan, settings: KeeperSettings | None = None) -> str:
    """The table of ``uav`` (module docstring), as text."""
    return clock_table_text(fleet.scenario, uav.name, uav.trajectory, uav.slot_s, uav.mission,
                            settings or keeper_settings(fleet, uav))


def clock_table_text(scenario: Any, name: str, trajectory, slot_s: float, m: BuiltMission, s: KeeperSettings) -> str:
    """The table of one UAV: its ``trajectory`` ((N+1, 3) ENU m, one row per slot of ``slot_s``) and mission."""
    o = scenario.origin
    rel = m.release
    sc = scenario
    lim = sc.limits
    veh = sc.vehicle
    speeds = [it.param2 for it in m.plan.mission if it.command == mavlink.MAV_CMD_DO_CHANGE_SPEED]
    lines = [
        f"mavplan-clock {FORMAT_VERSION}",
        f"uav {name}",
        f"origin {int(round(o.lat_deg * 1e7))} {int(round(o.lon_deg * 1e7))} {o.height_m:.2f}",
        f"slot {slot_s:g}",
        f"hold {rel.hold_seq} {_ll(rel.hold_centre_enu, o)} {rel.hold_radius_m:.1f}",
        f"release {rel.release_seq}",
        f"release_point {_ll(rel.release_point_enu, o)}",
        f"lead_in {_ll(rel.lead_in_start_enu, o)} {rel.lead_in_m:.2f}",
        f"last_timed {m.timed_seqs[-1]}",
        f"band {s.v_min:.3f} {s.v_max:.3f}",
        f"plan_speeds {float(lim.v_min):.3f} {float(lim.v_max):.3f}",
        f"airspeed {float(veh.airspeed_min):.2f} {float(veh.airspeed_max):.2f}",
        f"gains {s.tau_s:g} {s.lead_s:g} {s.integral_s:g} {s.smooth_s:g} {s.min_change:g} {s.refresh_s:g}",
        f"still_ratio {s.still_ratio:.4f}",
        f"end_airspeed {float(speeds[-1]) if speeds else 0.0:.2f}",
    ]
    for seq, row in zip(m.timed_seqs, m.speed.trajectory_index):
        lines.append(f"item {seq} {float(row) * slot_s:.3f}")
    for p in np.asarray(trajectory, dtype=float):
        lines.append(f"p {_ll(p, o)}")
    lines.append("end")
    return "\n".join(lines) + "\n"


def clock_tables(solution: Any, scenario: Any, missions: list[BuiltMission]) -> dict[str, str]:
    """``{file name: text}`` of ``<uav>.clock.txt`` for each ArduPilot mission (``mavplan plan`` writes them)."""
    out = {}
    for u, m in enumerate(missions):
        if m.firmware is Firmware.ARDUPILOT:
            out[f"{m.name}.clock.txt"] = clock_table_text(scenario, m.name, np.asarray(solution.trajectories[u], dtype=float),
                                                          float(solution.slot_s), m, arduplane_keeper_settings(scenario))
    return out


def write_tables(fleet: FleetPlan, out_dir: Path) -> list[Path]:
    """Write ``<uav>.clock.txt`` for every ArduPilot UAV of the fleet into ``out_dir``; the paths written."""
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    for u in fleet.uavs:
        if u.mission.firmware is not Firmware.ARDUPILOT:
            continue  # PX4 has no scripting
        path = out_dir / f"{u.name}.clock.txt"
        path.write_text(table_text(fleet, u), encoding="ascii")
        paths.append(path)
    return paths


def gps_time_of_unix(unix_s: float) -> tuple[int, int, int]:
    """(GPS week, seconds of the week, milliseconds) of Unix time ``unix_s``: the applet's MVP_T0_WK/S/MS.

    Split so that every part is an integer a float parameter carries exactly.
    """
    total_ms = int(round((unix_s - GPS_EPOCH_UNIX_S + GPS_LEAP_S) * 1000.0))
    week, ms_of_week = divmod(total_ms, WEEK_S * 1000)
    return int(week), int(ms_of_week // 1000), int(ms_of_week % 1000)


def t0_parameters(unix_s: float) -> dict[str, float]:
    """The MVP_T0_* parameters that put the applet's t0 at Unix time ``unix_s`` (the vehicle's GPS clock)."""
    week, sec, ms = gps_time_of_unix(unix_s)
    return {"MVP_T0_WK": float(week), "MVP_T0_S": float(sec), "MVP_T0_MS": float(ms)}
