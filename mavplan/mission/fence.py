"""Jammer keep-out fences and rally points, from the geometry a UAV actually flies.

Fence (``mission_type`` FENCE): each jammer's uncertainty region, grown by
``limits.jammer_margin``, becomes an exclusion circle
(``MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION``, param1 = radius ``Q_j + margin``) --
but only where the UAV's whole flown path (takeoff, transit, hold circle,
lead-in, timed legs, end) stays out of the circle's *vertical cylinder*: a
fence reaches from the ground up, while the optimizer only keeps UAVs out of
the half-ball (MODEL.md C10), so a path may legally pass over a region.  A
circle the path enters is left out and a note says which UAV came how close.
On PX4 a circle is also left out where the path passes within 2 loiter
radii of it: with GF_PREDICT (default on) PX4 tests its fence that far ahead
of a fixed wing and goes to Hold on a predicted breach.
Frames: ``MAV_FRAME_GLOBAL_INT`` for ArduPilot (accepted by its fence loader),
``MAV_FRAME_GLOBAL`` for PX4, which is what QGC and MAVSDK write for fence
items (MAVLINK.md 3.1); x/y are degE7 in both.  ArduPilot only enforces them
with FENCE_ENABLE=1 and the polygon bit in FENCE_TYPE.

Rally (``mission_type`` RALLY): one ``MAV_CMD_NAV_RALLY_POINT`` at the UAV's
hold point, at hold altitude relative to home (``MAV_FRAME_GLOBAL_RELATIVE_ALT_INT``,
the frame ArduPilot's rally loader requires).  An RTL then returns to the
hold, which is clear of the jammers and of the other UAVs' holds, instead of
flying home through the mission area.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from mavplan.geodesy import GeodeticOrigin, enu_points_to_geodetic, relative_altitude
from mavplan.mission import mavlink_ids as mavlink
from mavplan.mission.items import Firmware, MissionItem, MissionType, deg_to_e7
from mavplan.mission.simplify import point_segment_distances


@dataclass
class FlownGeometry:
    """What a UAV flies, for clearance checks: straight segments, circles and disks (ENU m).

    A loiter entered from outside is flown on its circle; a loiter that starts
    at its own centre (the end loiter at the last trajectory point) spirals out
    to the circle in a direction the builder does not know, so it counts as the
    whole disk.
    """

    segments: list[tuple[str, np.ndarray, np.ndarray]] = field(default_factory=list)  # (part, a, b)
    circles: list[tuple[str, np.ndarray, float]] = field(default_factory=list)  # (part, centre, radius)
    disks: list[tuple[str, np.ndarray, float]] = field(default_factory=list)  # (part, centre, radius)

    def add_polyline(self, part: str, points: np.ndarray) -> None:
        pts = np.asarray(points, dtype=float)
        for a, b in zip(pts[:-1], pts[1:]):
            self.segments.append((part, a, b))

    def horizontal_clearance(self, centre: np.ndarray) -> tuple[float, str]:
        """Least horizontal distance (m) from ``centre`` to anything flown, and which part it is."""
        c = np.asarray(centre, dtype=float)[:2]
        best, where = np.inf, ""
        for part, a, b in self.segments:
            d = float(point_segment_distances(c[None, :], a[:2], b[:2])[0])
            if d < best:
                best, where = d, part
        for part, centre_k, radius in self.circles:
            d = abs(float(np.linalg.norm(c - centre_k[:2])) - radius)
            if d < best:
                best, where = d, part
        for part, centre_k, radius in self.disks:
            d = max(0.0, float(np.linalg.norm(c - centre_k[:2])) - radius)
            if d < best:
                best, where = d, part
        return best, where


@dataclass(frozen=True)
class FenceDecision:
    """Whether jammer ``name``'s circle went into a UAV's fence, and why not."""

    jammer: str
    radius_m: float
    included: bool
    clearance_m: float  # least horizontal distance of the flown path from the centre
    closest_part: str
    predict_m: float = 0.0  # how far ahead the firmware tests its fence (PX4 GF_PREDICT: 2 loiter radii)

    def note(self, uav: str) -> str:
        if self.included:
            return f"fence: jammer {self.jammer} exclusion circle r={self.radius_m:g} m included ({uav} stays {self.clearance_m - self.radius_m:.1f} m outside)"
        if self.clearance_m > self.radius_m:
            return (
                f"fence: jammer {self.jammer} exclusion circle r={self.radius_m:g} m left out: {uav}'s flown path "
                f"({self.closest_part}) passes {self.clearance_m - self.radius_m:.1f} m outside it, within the "
                f"{self.predict_m:.0f} m ahead where PX4 predicts a breach (2 x the loiter radius): it would go to Hold there"
            )
        return (
            f"fence: jammer {self.jammer} exclusion circle r={self.radius_m:g} m left out: {uav}'s flown path "
            f"({self.closest_part}) comes within {self.clearance_m:.1f} m of its centre, "
            f"{self.radius_m - self.clearance_m:.1f} m inside the cylinder"
        )


def jammer_fence(
    geometry: FlownGeometry,
    jammer_names: tuple[str, ...],
    jammer_positions: np.ndarray,
    jammer_radii: np.ndarray,
    margin_m: float,
    origin: GeodeticOrigin,
    firmware: Firmware,
    predict_m: float = 0.0,
) -> tuple[list[MissionItem], list[FenceDecision]]:
    """Exclusion circles for the jammers whose cylinder the flown path never enters, nor comes within
    ``predict_m`` of: PX4 with GF_PREDICT tests a point 2 loiter radii ahead of a fixed wing along its course
    (navigator's geofence_breach_check) and goes to Hold when that point is inside (PX4 SIH did, on a route
    that passed 12 m outside a circle)."""
    frame = mavlink.MAV_FRAME_GLOBAL_INT if firmware is Firmware.ARDUPILOT else mavlink.MAV_FRAME_GLOBAL
    items: list[MissionItem] = []
    decisions: list[FenceDecision] = []
    for name, pos, q in zip(jammer_names, np.asarray(jammer_positions).reshape(-1, 3), np.asarray(jammer_radii)):
        radius = float(q) + float(margin_m)
        clearance, part = geometry.horizontal_clearance(pos)
        included = clearance > radius + predict_m
        decisions.append(FenceDecision(name, radius, included, clearance, part, predict_m))
        if included:
            lat, lon, _h = enu_points_to_geodetic(pos, origin)[0]
            items.append(
                MissionItem(
                    seq=len(items),
                    frame=frame,
                    command=mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
                    param1=radius,
                    x=deg_to_e7(lat),
                    y=deg_to_e7(lon),
                    z=0.0,
                    mission_type=MissionType.FENCE,
                )
            )
    return items, decisions


def rally_at(point_enu: np.ndarray, home_enu: np.ndarray, origin: GeodeticOrigin, z: float | None = None) -> list[MissionItem]:
    """One rally point at ``point_enu`` (the hold), ``z`` m above home (default: the point's own height)."""
    lat, lon, _h = enu_points_to_geodetic(point_enu, origin)[0]
    if z is None:
        z = float(relative_altitude(np.asarray(point_enu).reshape(1, 3), home_enu, origin)[0])
    return [
        MissionItem(
            seq=0,
            frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
            command=mavlink.MAV_CMD_NAV_RALLY_POINT,
            x=deg_to_e7(lat),
            y=deg_to_e7(lon),
            z=z,
            mission_type=MissionType.RALLY,
        )
    ]
