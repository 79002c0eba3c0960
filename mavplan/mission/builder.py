"""Build one MAVLink mission per UAV, for PX4 or ArduPilot, from an optimized :class:`Solution`.

API (stable; the exporters and ``mavplan export`` build on it)::

    from mavplan.mission.builder import build_vehicle_plans, BuiltMission
    built: list[BuiltMission] = build_vehicle_plans(solution, scenario, firmware=None, tolerance_m=5.0)
    b = built[0]
    b.plan               # VehiclePlan: .mission/.fence/.rally MissionItems, .home_lat_lon_alt (deg, deg, m AMSL), .notes
    b.waypoint_indices   # trajectory rows kept by the simplification (0 .. N)
    b.max_deviation_m    # flown polyline vs optimized polyline (m), see mavplan.mission.simplify
    b.slot_to_seq        # slot_to_seq[n-1] = seq of the NAV_WAYPOINT the UAV flies toward in slot n
    b.seq_for_slot(n)    # the same, for slot n = 1..N
    b.release_seq        # MISSION_SET_CURRENT(release_seq) ends the hold and starts the lead-in
    b.release            # hold centre/radius, release point, lead-in length and time (Release)
    b.timing             # planned vs simulated arrival per timed waypoint (TimingCheck)
    b.speed              # the timed waypoints with planned times and the speed commands (SpeedPlan)
    b.timed_seqs         # seq of each timed waypoint (same order as b.speed.points, incl. inserted
                         # speed-trigger waypoints, b.speed.inserted[k] True)
    b.seq_of_row         # {trajectory row: seq} for the kept rows
    b.flyability         # FlyabilityReport (render(), to_json())
    b.fence_decisions    # per jammer: included or why not
    b.notes              # everything a user should read (also in b.plan.notes)
    b.path_enu           # (P, 3) ENU m of the positional mission items, in mission order

Keyword options of :func:`build_vehicle_plans` (all with defaults): ``time_tolerance_s``, ``min_spacing_m``,
``acceptance_radius_m``, ``switch_distance_m``, ``groundspeed_ratio``, ``speed_step_m_s``, ``tau_s``,
``lead_s``, ``lead_in_min_m``, ``hold_radius_min_m``, ``takeoff_pitch_deg``,
``landing_alt_m``, ``landing_slope_deg``, ``max_items``, ``strict``.

Mission layout (seq numbers for ArduPilot; PX4 has no home item, so subtract 1)::

    0  NAV_WAYPOINT         home; GLOBAL_INT, z = home AMSL             (ArduPilot only; current=1)
    1  NAV_TAKEOFF          param1 = min pitch 15 deg, z = takeoff_alt   (AP ignores lat/lon and climbs
                            out on its heading at arming; PX4 uses lat/lon as the takeoff course,
                            here toward the hold, param4 = NaN "keep yaw")
    2  DO_CHANGE_SPEED      param1 0 (airspeed), param2 lead-in speed, param3 -1 (throttle unchanged)
    3  NAV_LOITER_UNLIM     the hold: a clockwise circle tangent to the lead-in line extended
                            backwards (3 radii before A, centre one radius to its right),
                            param3 = radius (+ = clockwise), at the altitude of the first trajectory point
    4  NAV_WAYPOINT         lead-in start A = q0 - L d (release_seq)
    5  NAV_WAYPOINT         q0, the first trajectory point (planned time 0)
    .. NAV_WAYPOINT ...     the simplified timed trajectory, DO_CHANGE_SPEED after the waypoint
                            whose completion must trigger it
    .. NAV_WAYPOINT         PX4 only: run-out, one switch distance beyond qN on the last course
    .. DO_CHANGE_SPEED      back to cruise_speed after the last timed waypoint
    .. end: NAV_LOITER_UNLIM at the end point | NAV_RETURN_TO_LAUNCH |
            land: ArduPilot DO_LAND_START (with the approach location), NAV_LOITER_TO_ALT
            (descend), NAV_WAYPOINT approach, NAV_LAND at home; PX4 DO_LAND_START,
            NAV_LOITER_TO_ALT approach, NAV_LAND at home

Frames: positional items ``MAV_FRAME_GLOBAL_RELATIVE_ALT_INT`` (z = height above
home, ellipsoidal difference, not the ENU up coordinate: they differ by d^2/2R),
non-positional ones ``MAV_FRAME_MISSION`` with x = y = 0 (required by PX4;
ArduPilot reads them back as frame 0).  No NaN on ArduPilot.  The first item
has ``current=1``, no other.

Why this shape (MAVLINK.md 9.1: a naive mission arrived 20 m low, on the runway
heading, and overshot the first turn by 84 m):

* the hold is flown at the first trajectory point's altitude and at the
  lead-in speed, so after the release the UAV needs no climb and no speed
  change; the lead-in leg ``A -> q0`` is aligned with the first optimized
  segment ``d`` and at least ``max(lead_in_min_m, 3 hold radii)`` long, so the
  UAV arrives at q0 at altitude and on heading.  The release point (where the
  clockwise loiter heads along ``d``) lies on that line, 3 radii before A, so
  from the release on the UAV flies one straight line: release -> A -> q0;
* all UAVs get the same lead-in *time* ``L_u / v_u``: released together, each
  from its release point (the circle point where its loiter heading equals
  ``d``), they reach their q0 together, at t = 0 of the schedule.
  ``release.time_to_start_s(p)`` gives the time from any position, for
  staggered releases;
* the hold radius is at least ``hold_radius_min_m`` (80 m = WP_LOITER_RAD) and
  25 % above the turn radius at the lead-in speed and ``max_bank_deg``;
* lead-ins that could come closer than d_min + 30 m at the start's speeds are
  turned about q0 by at most 30 deg (mavplan.mission.leadins); the hold, the
  release point and A turn with them, and the UAV turns onto ``d`` at q0.

Releasing a team so the schedule starts for all at wall-clock time T0: while
each UAV loiters, send it ``MISSION_SET_CURRENT(release_seq)`` (or
``MAV_CMD_DO_SET_MISSION_CURRENT``) at the first moment ``now +
release.time_to_start_s(position) >= T0``, with T0 later than every UAV's
``time_to_start_s`` from anywhere on its circle (``release_to_start_s`` +
``2 pi r / v`` is a safe bound).  ``time_to_start_s`` assumes a straight
flight to A at the lead-in speed: exact from the release point (heading along
the course), short by up to about ``pi r / v`` from the far side of the circle,
where the UAV first turns back toward A -- so release near the release point.

Simplification (:mod:`mavplan.mission.simplify`): Douglas-Peucker in 3-D keeps
every optimized point within ``tolerance_m`` of its flown leg, and, with the
planned times, within ``time_tolerance_s`` (a quarter slot) of the clock when
its leg is flown at one speed, so a speed change on a straight line keeps its
waypoint.  ``max_deviation_m`` is the true largest distance of any optimized
point or segment from its flown leg (an upper bound of the two-sided distance
of the polylines).

Waypoint spacing and acceptance: ArduPlane completes a waypoint inside
param2 or on crossing the line through the waypoint perpendicular to the leg,
so close waypoints are completed in order (SITL: all of 50 at 25 m).  With
param2 = 0 (the ArduPilot default of ``acceptance_radius_m``,
:data:`ARDUPILOT_ACCEPTANCE_RADIUS_M`) it uses its own turn anticipation
``min(WP_RADIUS, L1) x turn / 90 deg`` (11 m for a 20-degree turn) and starts
the turn before the corner; a small param2 (3 m, the former default) starts
each turn at the waypoint and overshoots by about ``R (1 - cos turn)`` on the
outside.  SITL (missions/plane_sitl.yaml, still air, bench/fly_bench.py):
cross-track p95 25.6/19.4 m with 3 m, 21.5/15.8 m with 0.  The finish q_N
keeps at most :data:`FINISH_ACCEPTANCE_M`, so it is flown through rather than
completed early before the end loiter.
PX4 switches to the next waypoint when it comes within its *switch distance*
of the current one: NAV_ACC_RAD in PX4 v1.15-v1.17 (the NPFG switch distance
is computed but not used for fixed wings there, upstream PR #27571), whatever
the item's param2 says (measured in PX4 SIH: 39.5 m with NAV_ACC_RAD 40 and
param2 0, 1, 5, 15 or 40).  It then tracks the line from the waypoint just
switched from to the new one, so it starts each turn one switch distance
early and rejoins the next leg close to its start (SIH, 30-degree turns, 150 m
legs, NAV_ACC_RAD 40: cross-track 0.7 / 2.0 / 8.4 m median / p95 / max).  A
waypoint closer than that when it becomes current is passed at once; its
line is still flown, so nothing is merged (``min_spacing_m`` 0 for PX4).  The
builder takes the switch distance as ``switch_distance_m`` (default
:data:`PX4_SWITCH_DISTANCE_M`; ``mavplan fly`` reads NAV_ACC_RAD from the
vehicle), writes it into every NAV_WAYPOINT's param2 (the item's acceptance
radius, honoured by PX4 builds that use it, and a record of what the mission
was built for: :mod:`mavplan.mission.preflight` compares it with the
vehicle's NAV_ACC_RAD), and triggers speed commands that far early.
Trigger waypoints inserted for speed commands lie on
the flown legs, so they change no geometry.

Speed (see :mod:`mavplan.mission.timing`): DO_CHANGE_SPEED only where the
leg speed changes by more than ``speed_step_m_s``, issued ``lead_s`` ahead,
clamped to ``airspeed_min..airspeed_max`` (noted); ``timing`` says whether the
arrivals stay within one slot of the schedule's clock.  A DO item placed right
after NAV item X starts when X completes, on both firmwares (ArduPilot's
``AP_Mission::advance_current_nav_cmd`` starts the DO items it meets on the way
to the next NAV item; PX4 runs items in sequence), so each speed command sits
after the waypoint whose completion should trigger it.  Commands are airspeed;
``groundspeed_ratio`` (ground speed / commanded airspeed, 1.066 in ArduPlane
SITL) converts the plan's ground speeds.

Yaw: NAV_WAYPOINT param4 is NaN on PX4 (keep the yaw mode, what QGC writes)
and 0 on ArduPilot (which ignores it for planes and rejects NaN elsewhere).

PX4 and the end behaviour: PX4 rejects a fixed-wing mission without a landing
by default (MIS_TKO_LAND_REQ = 2), so for ``end: loiter`` and ``end: rtl`` a
landing sequence (DO_LAND_START, NAV_LOITER_TO_ALT, NAV_LAND) is appended
after the loiter / RTL item: the mission still ends as asked, the landing is
flown only when the operator moves on (MISSION_SET_CURRENT to the
DO_LAND_START seq, or RTL with RTL_TYPE = 1).  A note says so.

Item count over the firmware's limit (ArduPilot ~700 on Pixhawk-class
boards, PX4 500 on NuttX; ``max_items``) raises :class:`JobError` naming the
UAV, the count and what to change, before anything is written.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from mavplan.errors import InputError, JobError, Problem
from mavplan.geodesy import GeodeticOrigin, enu_points_to_geodetic, relative_altitude
from mavplan.mission import holds, leadins
from mavplan.mission import mavlink_ids as mavlink
from mavplan.mission.fence import FenceDecision, FlownGeometry, jammer_fence, rally_at
from mavplan.mission.flyability import (
    FlyabilityReport,
    Leg,
    VehicleLimits,
    check_flyability,
    fillet_radius,
    make_leg,
    turn_radius_for_bank,
)
from mavplan.mission.items import Firmware, MissionItem, VehiclePlan, deg_to_e7
from mavplan.mission.simplify import Simplification, simplify_trajectory
from mavplan.mission.timing import (
    SpeedPlan,
    SpeedSettings,
    TimingCheck,
    plan_speeds,
    simulate_arrivals,
)


@dataclass(frozen=True)
class FirmwareRules:
    """What differs between the firmwares when building a fixed-wing mission (MAVLINK.md 2.1-2.3)."""

    firmware: Firmware
    max_items: int  # most mission items stored (incl. ArduPilot's home item)
    min_spacing_m: float  # shorter legs are merged
    switch_distance_m: float | None  # how far before a waypoint it counts as reached; None: param2
    home_item: bool  # home as seq 0
    takeoff_uses_position: bool  # NAV_TAKEOFF lat/lon give the takeoff course
    waypoint_yaw: float  # NAV_WAYPOINT param4
    landing_required: bool  # a fixed-wing mission without a landing is rejected


RULES = {
    # ArduPlane: ~700 items on Pixhawk-class boards; completes close waypoints in order
    # (finish line); ignores takeoff lat/lon; NaN only in param4 of WP/LAND/TAKEOFF.
    Firmware.ARDUPILOT: FirmwareRules(Firmware.ARDUPILOT, 700, 20.0, None, True, False, 0.0, False),
    # PX4: 500 items on NuttX; switches at NAV_ACC_RAD (switch_distance_m) and passes closer
    # waypoints at once, flying their lines (no merging); NaN yaw = keep;
    # MIS_TKO_LAND_REQ = 2 wants a landing in every fixed-wing mission.
    Firmware.PX4: FirmwareRules(Firmware.PX4, 500, 0.0, None, False, True, math.nan, True),
}
#: PX4's waypoint switch distance (m) when none is given: NAV_ACC_RAD of a fixed wing tuned to fly
#: missions at 15-18 m/s (about NPFG's own switch distance there; the stock default is 10 m, which
#: overshoots 90-degree corners by ~30 m).  ``mavplan fly`` reads the vehicle's NAV_ACC_RAD instead.
PX4_SWITCH_DISTANCE_M = 40.0
#: ArduPilot's NAV_WAYPOINT param2 (m) when none is given: 0, ArduPlane's own turn anticipation.
ARDUPILOT_ACCEPTANCE_RADIUS_M = 0.0
#: ArduPilot's last timed waypoint's param2 (m) at most: the finish is flown through, not anticipated.
FINISH_ACCEPTANCE_M = 3.0
#: The item limit and minimum spacing per firmware (the defaults of ``max_items`` / ``min_spacing_m``).
MAX_ITEMS = {fw: r.max_items for fw, r in RULES.items()}
MIN_SPACING_M = {fw: r.min_spacing_m for fw, r in RULES.items()}

_POSITIONAL_FRAME = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
_NONPOSITIONAL_FRAME = mavlink.MAV_FRAME_MISSION


@dataclass(frozen=True)
class Release:
    """The hold and the lead-in of one UAV (ENU m, m/s, s)."""

    hold_seq: int
    release_seq: int  # first NAV item after the hold: MISSION_SET_CURRENT target
    hold_centre_enu: np.ndarray
    hold_radius_m: float
    release_point_enu: np.ndarray  # where the clockwise loiter heads along the lead-in course
    course_deg: float  # lead-in course, degrees clockwise from north
    lead_in_start_enu: np.ndarray  # waypoint A
    start_enu: np.ndarray  # q0
    lead_in_m: float  # |A - q0|
    ground_speed_m_s: float  # hold and lead-in ground speed (planned)
    release_to_start_s: float  # from the release point to q0
    takeoff_enu: np.ndarray | None = None  # where the take-off is expected to complete (the climb-out route's corner)
    hold_raise_m: float = 0.0  # how far the hold is stacked above the start altitude (mavplan.mission.holds)

    def time_to_start_s(self, position_enu) -> float:
        """Time (s) from ``position_enu`` to q0 flying straight to A, then the lead-in, at the lead-in speed."""
        p = np.asarray(position_enu, dtype=float)
        d = float(np.linalg.norm((self.lead_in_start_enu - p)[:2])) + self.lead_in_m
        return d / self.ground_speed_m_s


@dataclass
class BuiltMission:
    """One UAV's mission for one firmware, with how it relates to the optimized plan."""

    name: str
    uav_index: int
    plan: VehiclePlan
    waypoint_indices: tuple[int, ...]
    max_deviation_m: float
    simplification: Simplification
    timed_seqs: tuple[int, ...]
    slot_to_seq: tuple[int, ...]
    release: Release
    speed: SpeedPlan
    timing: TimingCheck
    flyability: FlyabilityReport
    fence_decisions: list[FenceDecision]
    path_enu: np.ndarray
    notes: list[str] = field(default_factory=list)

    @property
    def release_seq(self) -> int:
        return self.release.release_seq

    @property
    def firmware(self) -> Firmware:
        return self.plan.firmware

    @property
    def seq_of_row(self) -> dict[int, int]:
        """Mission seq of each kept trajectory row (``waypoint_indices``); inserted trigger waypoints have none."""
        rows = self.speed.trajectory_index
        return {int(round(r)): s for r, s, ins in zip(rows, self.timed_seqs, self.speed.inserted) if not ins}

    def seq_for_slot(self, n: int) -> int:
        """Seq of the NAV_WAYPOINT the UAV is flying toward in slot ``n`` (1..N), judged at mid-slot."""
        if not 1 <= n <= len(self.slot_to_seq):
            raise IndexError(f"slot {n} outside 1..{len(self.slot_to_seq)}")
        return self.slot_to_seq[n - 1]

    def summary(self) -> dict:
        """Small JSON-able digest (counts, deviations, timing, flags) for reports."""
        return {
            "uav": self.name,
            "firmware": self.firmware.value,
            "mission_items": len(self.plan.mission),
            "fence_items": len(self.plan.fence),
            "rally_items": len(self.plan.rally),
            "timed_waypoints": len(self.timed_seqs),
            "trajectory_points": int(self.waypoint_indices[-1]) + 1 if self.waypoint_indices else 0,
            "max_deviation_m": round(self.max_deviation_m, 3),
            "release_seq": self.release_seq,
            "release_to_start_s": round(self.release.release_to_start_s, 3),
            "speed_commands": len(self.speed.commands),
            "timing_max_abs_error_s": round(self.timing.max_abs_error_s, 3),
            "timing_within_one_slot": self.timing.within_one_slot,
            "flyability_flagged_legs": len(self.flyability.flagged_legs),
            "notes": list(self.notes),
        }


# --------------------------------------------------------------------------- geometry helpers


def _unit_xy(v) -> np.ndarray | None:
    v = np.asarray(v, dtype=float)
    n = float(np.hypot(v[0], v[1]))
    return None if n < 1e-6 else np.array([v[0] / n, v[1] / n, 0.0])


def _first_course(q: np.ndarray, home: np.ndarray) -> np.ndarray:
    """Horizontal unit direction of the first optimized segment that moves (fallbacks: from home, east)."""
    for a, b in zip(q[:-1], q[1:]):
        d = _unit_xy(b - a)
        if d is not None:
            return d
    from_home = _unit_xy(q[0] - home)
    return from_home if from_home is not None else np.array([1.0, 0.0, 0.0])


def _turn_deg(a_dir, b_dir) -> float:
    """Horizontal angle (deg) between two direction vectors; 0 if either has no horizontal part."""
    a, b = _unit_xy(a_dir), _unit_xy(b_dir)
    if a is None or b is None:
        return 0.0
    return math.degrees(math.acos(max(-1.0, min(1.0, float(a @ b)))))


def _course_deg(d: np.ndarray) -> float:
    return math.degrees(math.atan2(d[0], d[1])) % 360.0


# --------------------------------------------------------------------------- item construction


class _ItemList:
    """Mission items in order, with the ENU point of each positional one (seq assigned at the end)."""

    def __init__(self, origin: GeodeticOrigin, home_enu: np.ndarray):
        self.origin = origin
        self.home = np.asarray(home_enu, dtype=float)
        self.items: list[MissionItem] = []
        self.points: list[np.ndarray] = []

    @property
    def next_seq(self) -> int:
        return len(self.items)

    def nav(self, command: int, point_enu, *, p1=0.0, p2=0.0, p3=0.0, p4=0.0, z: float | None = None) -> int:
        p = np.asarray(point_enu, dtype=float)
        lat, lon, _h = enu_points_to_geodetic(p, self.origin)[0]
        if z is None:
            z = float(relative_altitude(p.reshape(1, 3), self.home, self.origin)[0])
        self.items.append(
            MissionItem(
                seq=self.next_seq, frame=_POSITIONAL_FRAME, command=command,
                param1=float(p1), param2=float(p2), param3=float(p3), param4=float(p4),
                x=deg_to_e7(lat), y=deg_to_e7(lon), z=float(z),
            )
        )
        self.points.append(p)
        return self.next_seq - 1

    def command(self, command: int, *, p1=0.0, p2=0.0, p3=0.0, p4=0.0) -> int:
        self.items.append(
            MissionItem(
                seq=self.next_seq, frame=_NONPOSITIONAL_FRAME, command=command,
                param1=float(p1), param2=float(p2), param3=float(p3), param4=float(p4),
            )
        )
        return self.next_seq - 1

    def change_speed(self, airspeed_m_s: float) -> int:
        return self.command(
            mavlink.MAV_CMD_DO_CHANGE_SPEED, p1=mavlink.SPEED_TYPE_AIRSPEED, p2=airspeed_m_s, p3=-1.0, p4=0.0
        )

    def home_item(self, lat: float, lon: float, alt_amsl: float) -> int:
        self.items.append(
            MissionItem(
                seq=self.next_seq, frame=mavlink.MAV_FRAME_GLOBAL_INT, command=mavlink.MAV_CMD_NAV_WAYPOINT,
                x=deg_to_e7(lat), y=deg_to_e7(lon), z=float(alt_amsl),
            )
        )
        self.points.append(self.home.copy())
        return self.next_seq - 1

    def finished(self) -> list[MissionItem]:
        """Items numbered from 0, ``current=1`` on the first only."""
        return [replace(it, seq=i, current=1 if i == 0 else 0) for i, it in enumerate(self.items)]


# --------------------------------------------------------------------------- options


@dataclass(frozen=True)
class BuildOptions:
    """Everything tunable about mission building (m, m/s, s, deg); see the module docstring."""

    tolerance_m: float = 5.0
    time_tolerance_s: float | None = None  # None: a quarter slot (a dropped point's clock error at one speed)
    min_spacing_m: float | None = None  # None: MIN_SPACING_M[firmware]
    acceptance_radius_m: float | None = None  # ArduPilot NAV_WAYPOINT param2; None: ARDUPILOT_ACCEPTANCE_RADIUS_M
    switch_distance_m: float | None = None  # PX4: NAV_ACC_RAD (m); None: PX4_SWITCH_DISTANCE_M
    groundspeed_ratio: float = 1.0
    speed_step_m_s: float = 2.0
    tau_s: float = 4.0
    lead_s: float | None = None  # None: tau_s
    lead_in_min_m: float = 300.0
    hold_radius_min_m: float = 80.0
    takeoff_pitch_deg: float = 15.0
    landing_alt_m: float = 40.0
    landing_slope_deg: float = 4.0
    max_items: int | None = None  # None: MAX_ITEMS[firmware]
    strict: bool = False

    def problems(self) -> list[Problem]:
        out = []
        positive = ("tolerance_m", "groundspeed_ratio", "speed_step_m_s", "tau_s", "hold_radius_min_m", "landing_alt_m")
        for name in positive:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                out.append(Problem(name, v, "a finite number > 0"))
        for name in ("acceptance_radius_m", "switch_distance_m", "lead_in_min_m", "min_spacing_m", "lead_s", "time_tolerance_s"):
            v = getattr(self, name)
            if v is not None and not (math.isfinite(v) and v >= 0):
                out.append(Problem(name, v, "a finite number >= 0"))
        if not 0 < self.landing_slope_deg < 15:
            out.append(Problem("landing_slope_deg", self.landing_slope_deg, "a glide slope in (0, 15) deg"))
        if not 0 <= self.takeoff_pitch_deg <= 45:
            out.append(Problem("takeoff_pitch_deg", self.takeoff_pitch_deg, "a pitch in [0, 45] deg"))
        if self.acceptance_radius_m is not None and self.acceptance_radius_m > 255:
            out.append(Problem("acceptance_radius_m", self.acceptance_radius_m, "<= 255 m (ArduPilot stores one byte)"))
        if self.switch_distance_m is not None and self.switch_distance_m > 1000:
            out.append(Problem("switch_distance_m", self.switch_distance_m, "a switch distance <= 1000 m (PX4 NAV_ACC_RAD)"))
        if self.max_items is not None and self.max_items < 1:
            out.append(Problem("max_items", self.max_items, "an integer >= 1"))
        return out


# --------------------------------------------------------------------------- per UAV


def _waypoint_param2(fw: Firmware, opt: BuildOptions) -> float:
    """NAV_WAYPOINT param2 (m), also how far before a waypoint the firmware counts it reached.

    ArduPilot: the acceptance radius (``acceptance_radius_m``, its finish line
    does the rest); PX4: its switch distance NAV_ACC_RAD (``switch_distance_m``).
    """
    if fw is Firmware.PX4:
        return PX4_SWITCH_DISTANCE_M if opt.switch_distance_m is None else float(opt.switch_distance_m)
    return ARDUPILOT_ACCEPTANCE_RADIUS_M if opt.acceptance_radius_m is None else float(opt.acceptance_radius_m)


@dataclass
class _Prepared:
    """First pass per UAV: simplified path and speeds, needed for the common lead-in time."""

    u: int
    name: str
    q: np.ndarray
    simplification: Simplification
    speed: SpeedPlan
    lead_ground_speed: float
    hold_radius: float
    lead_in_min: float
    notes: list[str]


def _prepare(u: int, name: str, q: np.ndarray, slot_s: float, scenario, fw: Firmware, opt: BuildOptions) -> _Prepared:
    v = scenario.vehicle
    min_spacing = MIN_SPACING_M[fw] if opt.min_spacing_m is None else opt.min_spacing_m
    time_tol = 0.25 * slot_s if opt.time_tolerance_s is None else opt.time_tolerance_s
    simp = simplify_trajectory(q, opt.tolerance_m, min_spacing, np.arange(len(q)) * slot_s, time_tol)
    notes: list[str] = []
    if simp.merged_indices:
        notes.append(
            f"spacing: {len(simp.merged_indices)} waypoints closer than {min_spacing:g} m merged "
            f"(trajectory rows {list(simp.merged_indices)[:12]}{'...' if len(simp.merged_indices) > 12 else ''}); "
            f"deviation {simp.tolerance_deviation_m:.2f} -> {simp.max_deviation_m:.2f} m "
            f"(+{simp.extra_deviation_m:.2f} m over the tolerance pass)"
        )
    idx = np.asarray(simp.indices)
    settings = SpeedSettings(
        airspeed_min=v.airspeed_min,
        airspeed_max=v.airspeed_max,
        groundspeed_ratio=opt.groundspeed_ratio,
        speed_step_m_s=opt.speed_step_m_s,
        drift_budget_s=0.25 * slot_s,
        tau_s=opt.tau_s,
        lead_s=opt.tau_s if opt.lead_s is None else opt.lead_s,
        reach_m=_waypoint_param2(fw, opt),
        snap_m=3.0,
    )
    speed = plan_speeds(q[idx], idx * slot_s, [float(i) for i in idx], settings)
    for c in speed.commands:
        if c.clamped:
            notes.append(
                f"speed: block from t={c.needed_at_s:.1f} s needs airspeed {c.wanted_airspeed_m_s:.1f} m/s, "
                f"commanded {c.airspeed_m_s:.1f} (clamped to {v.airspeed_min:g}..{v.airspeed_max:g}); the UAV runs off the clock there"
            )
    lead_ground = opt.groundspeed_ratio * speed.commands[0].airspeed_m_s
    radius_bank = turn_radius_for_bank(max(lead_ground, opt.groundspeed_ratio * v.cruise_speed), v.max_bank_deg)
    hold_radius = float(max(opt.hold_radius_min_m, math.ceil(1.25 * radius_bank)))
    lead_min = max(opt.lead_in_min_m, 3.0 * hold_radius)
    return _Prepared(u, name, q, simp, speed, lead_ground, hold_radius, lead_min, notes)


def _landing(items: _ItemList, fw: Firmware, end_enu: np.ndarray, home: np.ndarray, radius: float,
             opt: BuildOptions, cruise_air: float, geometry: FlownGeometry, legs: list[Leg],
             limits: VehicleLimits) -> int:
    """Append the landing sequence; returns the DO_LAND_START seq."""
    u_dir = _unit_xy(end_enu - home)
    if u_dir is None:
        u_dir = np.array([1.0, 0.0, 0.0])
    h_a = opt.landing_alt_m
    glide = h_a / math.tan(math.radians(opt.landing_slope_deg))
    cruise_ground = opt.groundspeed_ratio * cruise_air
    touchdown = home.copy()
    if fw is Firmware.ARDUPILOT:
        approach = home + glide * u_dir
        approach[2] = home[2] + h_a
        descend = approach + 3.0 * radius * u_dir
        start = items.nav(mavlink.MAV_CMD_DO_LAND_START, approach, z=h_a)
        items.nav(mavlink.MAV_CMD_NAV_LOITER_TO_ALT, descend, p2=radius, z=h_a)
        items.nav(mavlink.MAV_CMD_NAV_WAYPOINT, approach, p2=_waypoint_param2(fw, opt), z=h_a)
        items.nav(mavlink.MAV_CMD_NAV_LAND, touchdown, z=0.0)
        geometry.add_polyline("landing", np.array([end_enu, descend]))
        geometry.circles.append(("landing loiter", descend, radius))
        geometry.add_polyline("landing", np.array([descend, approach, touchdown]))
        approach_len = glide
    else:
        # PX4 checks the slope from the loiter's tangent exit point: sqrt(D^2 - R^2) = glide.
        d = math.sqrt(glide**2 + radius**2)
        approach = home + d * u_dir
        approach[2] = home[2] + h_a
        start = items.command(mavlink.MAV_CMD_DO_LAND_START)
        items.nav(mavlink.MAV_CMD_NAV_LOITER_TO_ALT, approach, p1=1.0, p2=radius, z=h_a)
        items.nav(mavlink.MAV_CMD_NAV_LAND, touchdown, z=0.0, p4=math.nan)
        geometry.add_polyline("landing", np.array([end_enu, approach]))
        geometry.circles.append(("landing loiter", approach, radius))
        geometry.add_polyline("landing", np.array([approach, touchdown]))
        approach_len = glide
    legs.append(make_leg("landing", "landing loiter", length_m=2 * math.pi * radius, ground_speed_m_s=cruise_ground,
                         commanded_airspeed_m_s=cruise_air, turn_deg=0.0, turn_radius_m=radius, dz_m=0.0,
                         horizontal_m=2 * math.pi * radius, limits=limits))
    legs.append(make_leg("landing", "final approach", length_m=math.hypot(approach_len, h_a), ground_speed_m_s=cruise_ground,
                         commanded_airspeed_m_s=cruise_air, turn_deg=0.0, turn_radius_m=math.inf, dz_m=-h_a,
                         horizontal_m=approach_len, limits=limits))
    return start


def _px4_run_out(points: np.ndarray, switch_m: float) -> np.ndarray | None:
    """PX4's run-out waypoint: ``switch_m`` beyond the last timed point along the last leg (None: no leg)."""
    if len(points) < 2 or switch_m <= 0:
        return None
    last = points[-1] - points[-2]
    norm = float(np.linalg.norm(last[:2]))
    if norm < 1e-6:
        return None
    out = points[-1].copy()
    out[:2] += switch_m * last[:2] / norm
    return out


def _lead_in_legs(v_lead: float, c0: float, hold_seq: int, radius: float, release_seq: int,
                  release_point: np.ndarray, a_point: np.ndarray, q0: np.ndarray, q0_seq: int,
                  limits: VehicleLimits) -> list[Leg]:
    """The hold circle, release point -> A, and A -> q0, all at the lead-in speed ``v_lead``."""
    s_rel = float(np.linalg.norm((a_point - release_point)[:2]))
    lead_in = float(np.linalg.norm((q0 - a_point)[:2]))
    turn_a = _turn_deg(a_point - release_point, q0 - a_point)
    return [
        make_leg("hold", f"loiter seq {hold_seq}", length_m=2 * math.pi * radius, ground_speed_m_s=v_lead,
                 commanded_airspeed_m_s=c0, turn_deg=0.0, turn_radius_m=radius, dz_m=0.0,
                 horizontal_m=2 * math.pi * radius, limits=limits),
        make_leg("lead-in", f"release -> seq {release_seq}", length_m=s_rel, ground_speed_m_s=v_lead,
                 commanded_airspeed_m_s=c0, turn_deg=0.0, turn_radius_m=math.inf,
                 dz_m=float(a_point[2] - release_point[2]),  # a stacked hold's descent
                 horizontal_m=s_rel, limits=limits),
        make_leg("lead-in", f"seq {release_seq} -> {q0_seq}", length_m=lead_in, ground_speed_m_s=v_lead,
                 commanded_airspeed_m_s=c0, turn_deg=turn_a, turn_radius_m=fillet_radius(turn_a, s_rel, lead_in),
                 dz_m=float(q0[2] - a_point[2]), horizontal_m=lead_in, limits=limits),
    ]


def _timed_legs(speed: SpeedPlan, timed_seqs: list[int], a_point: np.ndarray, v_lead: float,
                limits: VehicleLimits) -> list[Leg]:
    """One leg per pair of timed waypoints; turns only at kept trajectory points (inserted
    trigger waypoints lie on straight legs), the arc radius from the straight legs either side."""
    pts = speed.points
    lengths = speed.leg_lengths_m
    gspeeds = speed.leg_speeds_m_s
    commanded = speed.commanded_airspeed_of_leg()
    vertices = [k for k in range(len(pts)) if not speed.inserted[k]]
    legs: list[Leg] = []
    for k in range(len(pts) - 1):
        turn, r = 0.0, math.inf
        if not speed.inserted[k]:
            before = [j for j in vertices if j < k]
            after = [j for j in vertices if j > k]
            prev_point = pts[before[-1]] if before else a_point
            next_point = pts[after[0]]
            turn = _turn_deg(pts[k] - prev_point, next_point - pts[k])
            r = fillet_radius(turn, float(np.linalg.norm(pts[k] - prev_point)), float(np.linalg.norm(next_point - pts[k])))
        legs.append(make_leg(
            "timed", f"seq {timed_seqs[k]} -> {timed_seqs[k + 1]}", length_m=float(lengths[k]),
            ground_speed_m_s=float(gspeeds[k]), commanded_airspeed_m_s=float(commanded[k]), turn_deg=turn,
            turn_radius_m=r, dz_m=float(pts[k + 1][2] - pts[k][2]),
            horizontal_m=float(np.hypot(*(pts[k + 1] - pts[k])[:2])), limits=limits,
            turn_speed_m_s=float(gspeeds[k - 1]) if k > 0 else v_lead,
        ))
    return legs


@dataclass(frozen=True)
class _HoldGeometry:
    """Where a UAV's hold, lead-in and take-off lie (ENU m) at the start altitude."""

    course: np.ndarray  # unit lead-in course d
    q0: np.ndarray
    lead_in_m: float
    a_point: np.ndarray
    release_point: np.ndarray
    hold: np.ndarray
    takeoff_point: np.ndarray


def _hold_geometry(p: _Prepared, scenario, lead_time_s: float, turn_deg: float = 0.0) -> _HoldGeometry:
    v = scenario.vehicle
    home = np.asarray(scenario.uav_homes[p.u], dtype=float)
    d = _lead_in_spec(p, scenario, lead_time_s).turned_course(turn_deg)
    left = np.array([-d[1], d[0], 0.0])
    q0 = p.q[0].copy()
    radius = p.hold_radius
    lead_in = p.lead_ground_speed * lead_time_s
    a_point = q0 - lead_in * d
    release_point = a_point - 3.0 * radius * d  # on the lead-in line, extended backwards
    hold = release_point - radius * left  # clockwise loiter tangent to that line, heading d there
    to_hold = _unit_xy(hold - home)
    course = to_hold if to_hold is not None else d
    climb_out = v.takeoff_alt / v.max_climb_rate * v.cruise_speed
    dist_hold = float(np.hypot(*(hold - home)[:2]))
    takeoff_dist = min(max(climb_out, 100.0), max(dist_hold - radius, 100.0))
    takeoff_point = home + takeoff_dist * course
    takeoff_point[2] = home[2] + v.takeoff_alt
    return _HoldGeometry(d, q0, lead_in, a_point, release_point, hold, takeoff_point)


def _lead_in_spec(p: _Prepared, scenario, lead_time_s: float) -> leadins.LeadIn:
    """``p``'s lead-in before any turn, with the start's lead-in speed window (mavplan.mission.leadins)."""
    v, lim = scenario.vehicle, scenario.limits
    lo, hi = leadins.speed_window(lim.v_min, lim.v_max, v.airspeed_min, v.airspeed_max, v.groundspeed_ratio,
                                  float(getattr(v, "wind_max", 0.0) or 0.0))
    home = np.asarray(scenario.uav_homes[p.u], dtype=float)
    return leadins.LeadIn(p.name, p.q[0].copy(), _first_course(p.q, home), p.lead_ground_speed * lead_time_s,
                          3.0 * p.hold_radius, lo, hi)


def _in_jammer_cylinder(p: _Prepared, scenario, lead_time_s: float, turn_deg: float) -> bool:
    """Whether ``p``'s hold circle or its line release point -> q0, turned ``turn_deg``, comes within a jammer's
    radius + ``jammer_margin`` horizontally."""
    g = _hold_geometry(p, scenario, lead_time_s, turn_deg)
    flown = FlownGeometry(disks=[("hold", g.hold, p.hold_radius)])
    flown.add_polyline("lead-in", np.array([g.release_point, g.q0]))
    margin = float(scenario.limits.jammer_margin)
    return any(flown.horizontal_clearance(pos)[0] <= float(radius) + margin
               for pos, radius in zip(np.asarray(scenario.jammer_positions, dtype=float).reshape(-1, 3),
                                      scenario.jammer_radii))


def _lead_in_turns(prepared: list[_Prepared], scenario, lead_time_s: float) -> dict[int, float]:
    """The turn at q0 (deg) of each UAV's lead-in that keeps lead-ins d_min + LEAD_IN_MARGIN_M apart (mavplan.mission.leadins).

    A turn is allowed where the fillet onto the first segment, at the top of
    the lead-in window and ``max_bank_deg``, fits in half the first timed leg
    and half the lead-in, and where it does not bring a lead-in or hold that
    was clear of every jammer's cylinder into one.  Notes what was turned,
    and any pair left short.
    """
    specs = [_lead_in_spec(p, scenario, lead_time_s) for p in prepared]
    allowed = []
    for p, sp in zip(prepared, specs):
        r = turn_radius_for_bank(max(sp.speed_hi_m_s, p.lead_ground_speed), scenario.vehicle.max_bank_deg)
        pts = np.asarray(p.speed.points, dtype=float)
        first_leg = float(np.hypot(*(pts[1] - pts[0])[:2])) if len(pts) > 1 else 0.0
        room = 0.5 * min(first_leg, sp.lead_in_m)
        fits = [a for a in leadins.turn_candidates() if r * math.tan(math.radians(abs(a)) / 2) <= room]
        # a lead-in and hold clear of every jammer's cylinder stay clear when turned (the fence keeps its circles)
        inside = _in_jammer_cylinder(p, scenario, lead_time_s, 0.0)
        allowed.append([a for a in fits if inside or not _in_jammer_cylinder(p, scenario, lead_time_s, a)])
    clear_m = float(scenario.limits.d_min) + leadins.LEAD_IN_MARGIN_M
    choice = leadins.choose_turns(specs, clear_m, allowed)
    for (i, j), after in choice.after_m.items():
        before = choice.before_m[(i, j)]
        if before >= clear_m and after >= clear_m:
            continue
        a, b = prepared[i], prepared[j]
        turned = ", ".join(f"{prepared[k].name} {choice.turns_deg[k]:+.0f} deg" for k in (i, j) if choice.turns_deg[k])
        if after >= clear_m:
            text = (f"lead-in: turned at q0 off the first segment ({turned}) so the lead-ins of {a.name} and {b.name} "
                    f"stay {after:.0f} m apart at any lead-in speed (else {before:.0f} m; need d_min + "
                    f"{leadins.LEAD_IN_MARGIN_M:g} = {clear_m:g} m)")
        else:
            text = (f"lead-in: the lead-ins of {a.name} and {b.name} may come {after:.0f} m apart before the start "
                    f"(need {clear_m:g} m; {turned or 'no turn'} at q0 is the best within {leadins.MAX_TURN_DEG:g} deg)")
        a.notes.append(text)
        b.notes.append(text)
    return {p.u: choice.turns_deg[k] for k, p in enumerate(prepared)}


def _stacked_holds(prepared: list[_Prepared], scenario, lead_time_s: float, turns: dict[int, float]) -> dict[int, float]:
    """How far (m) each UAV's hold is raised above its start altitude by the stacking rule (mavplan.mission.holds)."""
    specs = []
    for p in prepared:
        g = _hold_geometry(p, scenario, lead_time_s, turns[p.u])
        specs.append(holds.HoldSpec(p.name, np.asarray(scenario.uav_homes[p.u], dtype=float), g.takeoff_point, g.hold,
                                    p.hold_radius))
    d_min = float(scenario.limits.d_min)
    clear_m, stack_m = holds.CLEAR_D_MIN * d_min, d_min + holds.HOLD_ALT_TOLERANCE_M
    order = holds.launch_order(specs, clear_m, stack_m)
    z = holds.stack_altitudes(specs, order, clear_m, stack_m)
    return {p.u: float(z[k] - specs[k].altitude) for k, p in enumerate(prepared)}


def _build_one(p: _Prepared, scenario, solution_slot: float, fw: Firmware, opt: BuildOptions, lead_time_s: float,
               hold_raise_m: float = 0.0, turn_deg: float = 0.0) -> BuiltMission:
    v = scenario.vehicle
    origin = scenario.origin
    home = np.asarray(scenario.uav_homes[p.u], dtype=float)
    q = p.q
    speed = p.speed
    notes = list(p.notes)
    rules = RULES[fw]
    limits = VehicleLimits(v.airspeed_min, v.airspeed_max, v.max_bank_deg, v.max_climb_rate, opt.groundspeed_ratio)
    cruise_air = min(max(v.cruise_speed, v.airspeed_min), v.airspeed_max)

    # Geometry of the hold and the lead-in.
    g = _hold_geometry(p, scenario, lead_time_s, turn_deg)
    d, q0, radius, lead_in, a_point = g.course, g.q0, p.hold_radius, g.lead_in_m, g.a_point
    release_point, hold, takeoff_point = g.release_point.copy(), g.hold.copy(), g.takeoff_point
    # a hold stacked above the start altitude (mavplan.mission.holds): the UAV glides down from its
    # release point to q0 on one slope, over release -> A -> q0 (at least 6 hold radii)
    release_point[2] += hold_raise_m
    hold[2] += hold_raise_m
    s_rel = 3.0 * radius
    a_raise = hold_raise_m * lead_in / (s_rel + lead_in) if hold_raise_m > 0 else 0.0
    a_point = a_point.copy()
    a_point[2] += a_raise
    release_to_start = (float(np.linalg.norm((a_point - release_point)[:2])) + lead_in) / p.lead_ground_speed

    home_geo = enu_points_to_geodetic(home, origin)[0]
    items = _ItemList(origin, home)
    if rules.home_item:
        items.home_item(home_geo[0], home_geo[1], home_geo[2])

    # Takeoff: ArduPilot ignores lat/lon (put home there); PX4 takes them as the course.
    if rules.takeoff_uses_position:
        items.nav(mavlink.MAV_CMD_NAV_TAKEOFF, takeoff_point, p1=opt.takeoff_pitch_deg, p4=math.nan, z=v.takeoff_alt)
    else:
        items.nav(mavlink.MAV_CMD_NAV_TAKEOFF, home, p1=opt.takeoff_pitch_deg, z=v.takeoff_alt)
        items.points[-1] = takeoff_point  # where it is expected to be when the takeoff completes
    items.change_speed(speed.commands[0].airspeed_m_s)
    # Hold and lead-in at q0's height above home (level flight; the ENU up axis tilts away from
    # the vertical by d/R, so equal ENU z would not be equal altitude).
    z0 = float(relative_altitude(q0.reshape(1, 3), home, origin)[0])
    hold_seq = items.nav(mavlink.MAV_CMD_NAV_LOITER_UNLIM, hold, p3=radius, z=z0 + hold_raise_m)
    if hold_raise_m > 0:
        notes.append(f"hold: stacked {hold_raise_m:.0f} m above the start altitude (at {z0 + hold_raise_m:.0f} m above "
                     f"home) clear of another UAV's climb-out or hold; it glides down to {z0:.0f} m over the "
                     f"{s_rel + lead_in:.0f} m from its release point to q0 (A at {z0 + a_raise:.0f} m)")
    wp_yaw = rules.waypoint_yaw
    wp_p2 = _waypoint_param2(fw, opt)
    release_seq = items.nav(mavlink.MAV_CMD_NAV_WAYPOINT, a_point, p2=wp_p2, p4=wp_yaw, z=z0 + a_raise)

    # The timed part.
    triggers: dict[int, list[float]] = {}
    for c in speed.commands[1:]:
        triggers.setdefault(c.trigger_index, []).append(c.airspeed_m_s)
    timed_seqs: list[int] = []
    for k, point in enumerate(speed.points):
        reach = wp_p2
        if fw is Firmware.ARDUPILOT and k == len(speed.points) - 1:
            # the finish q_N at most 3 m: ArduPlane's anticipation would complete it up to
            # min(WP_RADIUS, L1) early, before the next item (the end loiter), and cut the finish line
            reach = min(wp_p2 or FINISH_ACCEPTANCE_M, FINISH_ACCEPTANCE_M)
        timed_seqs.append(items.nav(mavlink.MAV_CMD_NAV_WAYPOINT, point, p2=reach, p4=wp_yaw))
        for air in triggers.get(k, []):
            items.change_speed(air)
    run_out = _px4_run_out(speed.points, wp_p2) if fw is Firmware.PX4 else None
    if run_out is not None:
        # PX4 leaves a waypoint `switch` before it: one that far beyond the end makes it pass q_N
        # on course and at the plan's speed, switching exactly there (SIH turned back 40 m early).
        items.nav(mavlink.MAV_CMD_NAV_WAYPOINT, run_out, p2=wp_p2, p4=wp_yaw)
    if abs(speed.commands[-1].airspeed_m_s - cruise_air) > 0.05:
        items.change_speed(cruise_air)

    # Flown geometry (fence) and legs (flyability) so far.
    geometry = FlownGeometry()
    geometry.add_polyline("takeoff and transit", np.array([home, takeoff_point, hold]))
    geometry.circles.append(("hold", hold, radius))
    geometry.add_polyline("lead-in", np.array([release_point, a_point, q0]))
    geometry.add_polyline("timed path", speed.points)
    if run_out is not None:
        geometry.add_polyline("run-out", np.array([speed.points[-1], run_out]))
    legs = _lead_in_legs(p.lead_ground_speed, speed.commands[0].airspeed_m_s, hold_seq, radius, release_seq,
                         release_point, a_point, q0, timed_seqs[0], limits)
    legs += _timed_legs(speed, timed_seqs, a_point, p.lead_ground_speed, limits)

    # The end.
    end = q[-1].copy()
    cruise_ground = opt.groundspeed_ratio * cruise_air
    end_radius = float(max(opt.hold_radius_min_m, math.ceil(1.25 * turn_radius_for_bank(cruise_ground, v.max_bank_deg))))
    land_note_needed = False
    if v.end == "loiter":
        s_end = items.nav(mavlink.MAV_CMD_NAV_LOITER_UNLIM, end, p3=end_radius)
        geometry.disks.append(("end loiter", end, end_radius))  # entered at its centre: spirals out
        legs.append(make_leg("end", f"loiter seq {s_end}", length_m=2 * math.pi * end_radius, ground_speed_m_s=cruise_ground,
                             commanded_airspeed_m_s=cruise_air, turn_deg=0.0, turn_radius_m=end_radius, dz_m=0.0,
                             horizontal_m=2 * math.pi * end_radius, limits=limits))
        land_note_needed = rules.landing_required
    elif v.end == "rtl":
        items.command(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH)
        geometry.add_polyline("return to launch", np.array([end, home]))
        land_note_needed = rules.landing_required
    if v.end == "land" or land_note_needed:
        start_land = _landing(items, fw, end, home, end_radius, opt, cruise_air, geometry, legs, limits)
        if land_note_needed:
            notes.append(
                f"PX4 requires a landing in a fixed-wing mission by default (MIS_TKO_LAND_REQ=2): a landing sequence "
                f"(DO_LAND_START seq {start_land}) follows the {v.end} item; it is flown only on "
                f"MISSION_SET_CURRENT {start_land} or RTL with RTL_TYPE=1"
            )
    if not rules.takeoff_uses_position:
        notes.append("ArduPilot ignores NAV_TAKEOFF lat/lon: it climbs out on its heading at arming; "
                     "point it toward the hold before launch")

    mission = items.finished()
    report = FlyabilityReport(p.name, limits, legs)  # strict is applied once every UAV is built

    fence_items, decisions = jammer_fence(
        geometry, scenario.jammer_names, scenario.jammer_positions, scenario.jammer_radii,
        scenario.limits.jammer_margin, origin, fw,
        predict_m=2.0 * radius if fw is Firmware.PX4 else 0.0,
    )
    for dcs in decisions:
        if not dcs.included:
            notes.append(dcs.note(p.name))
    rally = rally_at(hold, home, origin, z=z0 + hold_raise_m)

    timing = simulate_arrivals(speed, lead_in, solution_slot)
    if not timing.within_one_slot:
        worst = int(np.argmax(np.abs(timing.errors_s)))
        notes.append(
            f"timing: at the commanded speeds the UAV is {timing.errors_s[worst]:+.2f} s off the schedule's clock "
            f"at seq {timed_seqs[worst]} (planned t={timing.planned_s[worst]:.1f} s), more than one slot ({solution_slot:g} s)"
        )

    n_slots = q.shape[0] - 1
    times = speed.times_s
    slot_to_seq = []
    for n in range(1, n_slots + 1):
        k = int(np.searchsorted(times, (n - 0.5) * solution_slot, side="right"))
        slot_to_seq.append(timed_seqs[min(k, len(timed_seqs) - 1)])

    plan = VehiclePlan(
        name=p.name, firmware=fw, mission=mission, fence=fence_items, rally=rally,
        home_lat_lon_alt=(float(home_geo[0]), float(home_geo[1]), float(home_geo[2])), notes=notes,
    )
    release = Release(
        hold_seq=hold_seq, release_seq=release_seq, hold_centre_enu=hold, hold_radius_m=radius,
        release_point_enu=release_point, course_deg=_course_deg(d), lead_in_start_enu=a_point, start_enu=q0,
        lead_in_m=lead_in, ground_speed_m_s=p.lead_ground_speed, release_to_start_s=release_to_start,
        takeoff_enu=takeoff_point, hold_raise_m=hold_raise_m,
    )
    return BuiltMission(
        name=p.name, uav_index=p.u, plan=plan, waypoint_indices=tuple(int(i) for i in p.simplification.indices),
        max_deviation_m=p.simplification.max_deviation_m, simplification=p.simplification,
        timed_seqs=tuple(timed_seqs), slot_to_seq=tuple(slot_to_seq), release=release, speed=speed,
        timing=timing, flyability=report, fence_decisions=decisions, path_enu=np.array(items.points), notes=notes,
    )


# --------------------------------------------------------------------------- public


def build_vehicle_plans(
    solution,
    scenario,
    firmware: Firmware | str | None = None,
    *,
    tolerance_m: float = 5.0,
    **options,
) -> list[BuiltMission]:
    """One :class:`BuiltMission` per UAV of ``solution``, for ``firmware``.

    Without ``firmware`` each UAV gets its own (``uavs[i].firmware``, else
    ``vehicle.firmware``: a mixed fleet of PX4 and ArduPilot vehicles).

    Raises InputError for unusable options or a solution that does not fit
    the scenario, JobError when a mission would exceed the firmware's item
    limit (or, with ``strict=True``, a leg exceeds the airframe's limits).
    Writes nothing.
    """
    options.setdefault("groundspeed_ratio", scenario.vehicle.groundspeed_ratio)
    try:
        opt = BuildOptions(tolerance_m=tolerance_m, **options)
    except TypeError as exc:
        raise InputError(Problem("options", sorted(options), f"options of BuildOptions ({exc})")) from None
    problems = opt.problems()
    try:
        fw = Firmware(firmware if firmware is not None else scenario.vehicle.firmware)
    except ValueError:
        problems.append(Problem("--firmware", firmware, "px4 or ardupilot"))
        fw = None
    if list(solution.uav_names) != list(scenario.uav_names):
        problems.append(Problem("uavs", list(solution.uav_names), f"the scenario's UAVs {list(scenario.uav_names)}"))
    traj = np.asarray(solution.trajectories, dtype=float)
    if traj.ndim != 3 or traj.shape[2] != 3 or traj.shape[1] < 2 or not np.all(np.isfinite(traj)):
        problems.append(Problem("trajectories", f"shape {traj.shape}", "(U, N+1, 3) finite ENU metres, N >= 1"))
    if not (solution.slot_s > 0 and math.isfinite(solution.slot_s)):
        problems.append(Problem("slot_s", solution.slot_s, "a slot length > 0 s"))
    elif abs(solution.slot_s - scenario.slot_s) > 1e-9 * max(1.0, scenario.slot_s):
        problems.append(Problem("slot_s", solution.slot_s, f"the scenario's slot {scenario.slot_s:g} s"))
    if problems:
        raise InputError(problems)
    assert fw is not None  # a bad firmware added a Problem, raised above

    assert fw is not None
    per_uav = getattr(scenario, "firmware_of", None)
    fws = [fw if firmware is not None or per_uav is None else Firmware(per_uav(u)) for u in range(len(solution.uav_names))]
    prepared = [_prepare(u, name, traj[u], solution.slot_s, scenario, fws[u], opt) for u, name in enumerate(solution.uav_names)]
    # Same lead-in time for every UAV: released together, they start the schedule together.
    lead_time = max(p.lead_in_min / p.lead_ground_speed for p in prepared)
    turns = _lead_in_turns(prepared, scenario, lead_time)
    raise_m = _stacked_holds(prepared, scenario, lead_time, turns)
    built = [_build_one(p, scenario, solution.slot_s, fws[p.u], opt, lead_time, raise_m[p.u], turns[p.u])
             for p in prepared]

    _note_hold_conflicts(built, scenario.limits.d_min)
    over = [b for b in built if len(b.plan.mission) > (opt.max_items if opt.max_items is not None else MAX_ITEMS[b.firmware])]
    if over:
        limit = opt.max_items if opt.max_items is not None else MAX_ITEMS[over[0].firmware]
        detail = ", ".join(f"{b.name}: {len(b.plan.mission)} items" for b in over)
        raise JobError(
            f"mission too long for {over[0].firmware.value} (at most {limit} items): {detail}; "
            f"raise the tolerance (--tolerance, now {opt.tolerance_m:g} m) to keep fewer waypoints"
        )
    if opt.strict:
        _raise_if_unflyable(built)
    return built


def _raise_if_unflyable(built: list[BuiltMission]) -> None:
    """JobError naming every UAV with a leg over the airframe's limits (``strict``), each as check_flyability words it."""
    failures = []
    for b in built:
        try:
            check_flyability(b.flyability, strict=True)
        except JobError as exc:
            failures.append(str(exc))
    if failures:
        raise JobError(" | ".join(failures))


def _note_hold_conflicts(built: list[BuiltMission], d_min: float) -> None:
    """Note pairs of UAVs whose hold circles come within d_min of each other at similar altitude."""
    for i, a in enumerate(built):
        for b in built[i + 1 :]:
            ra, rb = a.release, b.release
            gap = float(np.linalg.norm((ra.hold_centre_enu - rb.hold_centre_enu)[:2])) - ra.hold_radius_m - rb.hold_radius_m
            dz = abs(float(ra.hold_centre_enu[2] - rb.hold_centre_enu[2]))
            if gap < max(d_min, 1.0) and dz < max(d_min, 1.0):
                text = (f"hold: the hold circles of {a.name} and {b.name} come within {gap:.1f} m horizontally "
                        f"at {dz:.1f} m altitude difference; release one first or separate them")
                a.notes.append(text)
                b.notes.append(text)
