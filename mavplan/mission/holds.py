"""Holds and climb-outs deconflicted by construction: the geometry, the launch precedence, the stacking rule.

Every UAV climbs out from its home along its *climb-out route* (home ->
take-off point -> its turn there, drawn at 1.25 hold radii -> the point
where it joins its hold circle) and then circles
its hold until the synchronized start.  Both firmwares fly the route about as
drawn (PX4 takes the take-off course toward the hold, ArduPlane climbs out on
its heading at arming and then turns toward the hold; ``mavplan fly`` checks
that heading in its launch plan).  The route is taken to occupy every altitude
from the home up to its hold's, so nothing is assumed about where along it
the UAV gains height.

The rule (``clear_m`` = 2 d_min, ``stack_m`` = d_min + :data:`HOLD_ALT_TOLERANCE_M`):

* a route *crosses* a hold when it comes within ``clear_m`` horizontally of
  the hold's circle and the hold is less than ``stack_m`` above the route's
  top (its own hold altitude);
* two holds are *apart* when their circles are at least ``clear_m`` apart
  horizontally, else *stacked*: their altitudes differ by at least ``stack_m``;
* launch order (:func:`launch_order`): a UAV whose route crosses another's
  hold launches before that one (it has passed before the hold is flown);
  otherwise in plan order; a cycle is broken in plan order;
* then (:func:`stack_altitudes`), walking the launch order backwards, a
  hold that a *later* UAV's route crosses, or that is not apart from a later
  UAV's hold, is raised to ``stack_m`` above that UAV's hold.  Later UAVs
  therefore climb out below every hold already flown near their route, and
  no two holds near each other share an altitude.  Holds are only raised
  (never below the plan's altitude, so never nearer the ground or a jammer).

A raised hold is left at its release point at the raised height; the UAV
descends to the start altitude on the straight leg release -> A (three hold
radii), which the flyability check judges like any other leg.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: How far (m) a UAV on its hold may be from the hold's altitude (the flight's hold test allows 10 m).
HOLD_ALT_TOLERANCE_M = 10.0
#: Horizontal clearance of routes and holds, in d_min.
CLEAR_D_MIN = 2.0
#: The climb-out's turn at its take-off point is drawn at this many hold radii.  The mock flew one at
#: about 1.2 in 3.8 m/s of wind (campaign flight mo-2471-11, stop 25: the straight route was clear of
#: another hold by 80 m, the turn's swing came 21 m from its ring); ArduPlane at its bank limit turns tighter.
CLIMB_OUT_TURN_RADII = 1.25
#: The turn is drawn in steps of this (deg).
TURN_STEP_DEG = 10.0


def climb_out_turn(home, takeoff, join, radius_m: float) -> np.ndarray:
    """Points (K, 3) ENU m of the turn at ``takeoff`` from the climb-out's course toward ``join`` (K = 0: no turn).

    The UAV reaches its take-off point on the course home -> take-off point,
    then turns at ``radius_m`` toward the point where it joins its hold (the
    turn's swing lies beyond the corner, on the side it turns to), and flies
    straight on from where it points there.  At the take-off point's height.
    """
    h0, to, j = (np.asarray(x, dtype=float) for x in (home, takeoff, join))
    course = to[:2] - h0[:2]
    if float(np.hypot(*course)) < 1e-6 or radius_m <= 0:
        return np.zeros((0, 3))
    course = course / float(np.hypot(*course))

    def side(heading: np.ndarray, p: np.ndarray) -> float:  # + : join to the left of heading, - : right
        v = j[:2] - p
        return float(heading[0] * v[1] - heading[1] * v[0])

    sign = 1.0 if side(course, to[:2]) >= 0 else -1.0
    centre = to[:2] + sign * radius_m * np.array([-course[1], course[0]])
    points = []
    for k in range(1, int(round(180.0 / TURN_STEP_DEG)) + 1):
        a = sign * math.radians(k * TURN_STEP_DEG)
        rot = np.array([[math.cos(a), -math.sin(a)], [math.sin(a), math.cos(a)]])
        p = centre + rot @ (to[:2] - centre)
        heading = rot @ course
        if float(np.hypot(*(j[:2] - centre))) <= radius_m or sign * side(heading, p) <= 0:
            break  # pointing at the join point (or it lies inside the turn)
        points.append([p[0], p[1], to[2]])
    return np.array(points).reshape(-1, 3)


@dataclass(frozen=True)
class HoldSpec:
    """One UAV's climb-out and hold (ENU m): home, take-off point, hold centre (z = hold altitude) and radius."""

    name: str
    home_enu: np.ndarray
    takeoff_enu: np.ndarray
    centre_enu: np.ndarray
    radius_m: float

    @property
    def altitude(self) -> float:
        return float(self.centre_enu[2])

    def route(self) -> np.ndarray:
        """The climb-out route (K, 3): home, take-off point, the turn there (:func:`climb_out_turn`), the point it joins its hold."""
        to = np.asarray(self.takeoff_enu, dtype=float)
        c = np.asarray(self.centre_enu, dtype=float)
        d = c[:2] - to[:2]
        n = float(np.hypot(*d))
        join = c.copy() if n < 1e-6 else np.array([*(c[:2] - self.radius_m * d / n), c[2]])
        home = np.asarray(self.home_enu, dtype=float)
        turn = climb_out_turn(home, to, join, CLIMB_OUT_TURN_RADII * self.radius_m)
        return np.vstack([home, to, turn, join])

    def with_altitude(self, z: float) -> HoldSpec:
        c = np.asarray(self.centre_enu, dtype=float).copy()
        c[2] = z
        return HoldSpec(self.name, self.home_enu, self.takeoff_enu, c, self.radius_m)


def point_to_segment_xy_m(p, a, b) -> float:
    p, a, b = (np.asarray(x, dtype=float)[:2] for x in (p, a, b))
    ab = b - a
    den = float(np.dot(ab, ab))
    t = 0.0 if den < 1e-12 else float(np.clip(np.dot(p - a, ab) / den, 0.0, 1.0))
    return float(np.linalg.norm(p - (a + t * ab)))


def route_to_ring_m(route, centre, radius: float) -> float:
    """Horizontal distance (m) from a polyline to a circle's ring: 0 when the polyline crosses or touches it."""
    pts = np.asarray(route, dtype=float)
    c = np.asarray(centre, dtype=float)
    near = min(point_to_segment_xy_m(c, pts[k], pts[k + 1]) for k in range(len(pts) - 1))
    far = max(float(np.hypot(*(p - c)[:2])) for p in pts)  # the polyline's farthest point (a vertex)
    if near <= radius <= far:
        return 0.0
    return near - radius if near > radius else radius - far


def ring_gap_m(a: HoldSpec, b: HoldSpec) -> float:
    """Horizontal gap (m) between two hold circles (negative when they overlap)."""
    return float(np.hypot(*(np.asarray(a.centre_enu) - np.asarray(b.centre_enu))[:2])) - a.radius_m - b.radius_m


def near_route(a: HoldSpec, b: HoldSpec, clear_m: float) -> bool:
    """``a``'s route comes within ``clear_m`` horizontally of ``b``'s hold circle (``a`` is not ``b``)."""
    return route_to_ring_m(a.route(), b.centre_enu, b.radius_m) < clear_m


def crosses(a: HoldSpec, b: HoldSpec, clear_m: float, stack_m: float) -> bool:
    """``a``'s climb-out route crosses ``b``'s hold: near it horizontally and ``b`` less than ``stack_m`` above ``a``'s top."""
    return near_route(a, b, clear_m) and b.altitude < a.altitude + stack_m


def holds_apart(a: HoldSpec, b: HoldSpec, clear_m: float, stack_m: float) -> bool:
    """Apart horizontally (ring gap >= ``clear_m``) or stacked (altitudes ``stack_m`` apart)."""
    return ring_gap_m(a, b) >= clear_m or abs(a.altitude - b.altitude) >= stack_m - 1e-6


def launch_order(specs: list[HoldSpec], clear_m: float, stack_m: float) -> list[int]:
    """Indices of ``specs`` in launch order (module docstring): crossing routes first, else plan order."""
    n = len(specs)
    before = {j: {i for i in range(n) if i != j and crosses(specs[i], specs[j], clear_m, stack_m)} for j in range(n)}
    order: list[int] = []
    left = list(range(n))
    while left:
        ready = [j for j in left if not (before[j] & set(left))]
        j = ready[0] if ready else left[0]  # a cycle: broken in plan order
        order.append(j)
        left.remove(j)
    return order


def stack_altitudes(specs: list[HoldSpec], order: list[int], clear_m: float, stack_m: float) -> list[float]:
    """Hold altitudes (ENU z, m; index as ``specs``) after the stacking rule for launch ``order``; never lowered."""
    z = [s.altitude for s in specs]
    for k in range(len(order) - 1, -1, -1):
        u = order[k]
        changed = True
        while changed:  # raised above one later hold, it may now share another's altitude: until none
            changed = False
            for b in order[k + 1 :]:
                sb, su = specs[b].with_altitude(z[b]), specs[u].with_altitude(z[u])
                low = near_route(sb, su, clear_m) and z[u] < z[b] + stack_m - 1e-6
                if low or not holds_apart(su, sb, clear_m, stack_m):
                    z[u] = z[b] + stack_m
                    changed = True
    return z


def check(specs: list[HoldSpec], order: list[int], clear_m: float, stack_m: float) -> list[str]:
    """What the rule does not achieve for ``specs`` launched in ``order`` (empty: deconflicted)."""
    out = []
    pos = {u: k for k, u in enumerate(order)}
    for i, a in enumerate(specs):
        for j, b in enumerate(specs):
            if i == j:
                continue
            if pos[i] > pos[j] and crosses(a, b, clear_m, stack_m):
                out.append(f"{a.name}'s climb-out crosses {b.name}'s hold, which is flown before {a.name} launches")
            if i < j and not holds_apart(a, b, clear_m, stack_m):
                out.append(f"the holds of {a.name} and {b.name} are {ring_gap_m(a, b):.0f} m apart at "
                           f"{abs(a.altitude - b.altitude):.0f} m altitude difference (need {clear_m:g} m or {stack_m:g} m)")
    return out
