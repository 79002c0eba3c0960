"""The launch plan: who launches first, along which climb-out, to which hold, and when each launch may go.

Built from the missions (each UAV's home, take-off point and hold, from its
:class:`~mavplan.mission.builder.Release`) with the rule of
:mod:`mavplan.mission.holds`: a UAV whose climb-out route crosses another's
hold launches before it; the builder has already stacked the holds so that
no later route crosses a hold flown before it and no two holds near each
other share an altitude.  An ArduPlane climbs out on its heading at arming
(it ignores the take-off item's position), so its route is drawn from its
heading as the preflight read it, not from the mission.

The gate (:meth:`LaunchPlan.gate`): a UAV launches when the one before it in
the order is past its take-off, and every vehicle already in the air is
clear of its climb-out route: a UAV on its hold with its whole circle as
flown at least d_min + 10 m from the route horizontally, any other at least
2 d_min from it, or either at least d_min above the route's top (its hold
altitude).  The gate is looser than the construction (2 d_min, d_min + 10 m),
so a plan deconflicted by construction opens it even when the firmware flies
its hold wider than asked (ArduPlane: 96-101 m for 80 m).  ``mavplan fly``
bounds the wait (:data:`~mavplan.fly.flight.LAUNCH_GATE_MAX_BOOT_S`) and
then launches anyway, saying so; the separation watch still guards.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mavplan.mission import holds
from mavplan.mission.builder import Release
from mavplan.mission.holds import HoldSpec

#: States of a vehicle in the air (for the gate): climbing, flying to its hold, on it, or further.
IN_THE_AIR = {"takeoff", "to hold", "holding", "waiting release", "lead-in", "timed", "done"}
#: States past the take-off: the next UAV's turn may come.
PAST_TAKEOFF = {"to hold", "holding", "waiting release", "lead-in", "timed", "done"}


@dataclass(frozen=True)
class Airborne:
    """What the gate needs of a vehicle in the air (ENU m): its position, and its hold when it is on it."""

    name: str
    state: str
    position_enu: np.ndarray
    hold_centre_enu: np.ndarray | None = None
    hold_radius_m: float | None = None  # the radius it flies (measured), when holding


@dataclass
class LaunchPlan:
    """The fleet's launch plan (module docstring); ``order`` names the UAVs, first to launch first."""

    order: list[str]
    specs: dict[str, HoldSpec]
    clear_m: float
    stack_m: float
    problems: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def route_top(self, name: str) -> float:
        return self.specs[name].altitude

    def clearance(self, name: str, other: Airborne) -> tuple[bool, str]:
        """(clear, why) of ``other`` against ``name``'s climb-out route (the gate's thresholds, module docstring)."""
        route = self.specs[name].route()
        above = float(other.position_enu[2]) - self.route_top(name)
        holding = other.state in ("holding", "waiting release")
        if holding and other.hold_centre_enu is not None and other.hold_radius_m is not None:
            gap = holds.route_to_ring_m(route, other.hold_centre_enu, other.hold_radius_m)
            what, need = f"{other.name}'s hold (r {other.hold_radius_m:.0f} m as flown)", self.hold_clear_m
        else:
            gap = min(holds.point_to_segment_xy_m(other.position_enu, route[k], route[k + 1]) for k in range(len(route) - 1))
            what, need = other.name, self.clear_m
        ok = gap >= need or above >= self.above_m
        return ok, (f"{what} {gap:.0f} m from {name}'s climb-out (needs {need:.0f} m) "
                    f"and {above:+.0f} m above its top (or {self.above_m:.0f} m)")

    @property
    def hold_clear_m(self) -> float:
        """Horizontal clearance (m) of a hold circle as flown from a route: d_min + the hold's altitude tolerance."""
        return self.stack_m

    @property
    def above_m(self) -> float:
        """Height (m) above a route's top that clears it: d_min."""
        return self.stack_m - holds.HOLD_ALT_TOLERANCE_M

    def turn(self, name: str, states: dict[str, str]) -> tuple[bool, str]:
        """(ready, what it waits for): the UAV before ``name`` in the order is past its take-off."""
        k = self.order.index(name)
        if k > 0:
            prev = self.order[k - 1]
            if states.get(prev) not in PAST_TAKEOFF:
                return False, f"{prev} to be past its take-off (it is {states.get(prev, '?')})"
        return True, "its turn"

    def clear(self, name: str, airborne: list[Airborne]) -> tuple[bool, str]:
        """(clear, what it waits for): every vehicle in the air clear of ``name``'s climb-out route."""
        for a in airborne:
            if a.name == name or a.state not in IN_THE_AIR:
                continue
            ok, why = self.clearance(name, a)
            if not ok:
                return False, f"its climb-out to be clear: {why}"
        return True, "clear"

    def gate(self, name: str, states: dict[str, str], airborne: list[Airborne]) -> tuple[bool, str]:
        """(go, what it waits for) for ``name``'s launch: its turn, and its route clear."""
        ok, why = self.turn(name, states)
        return self.clear(name, airborne) if ok else (ok, why)

    def lines(self) -> list[str]:
        """The plan as the preflight prints it."""
        out = ["launch plan (" + " -> ".join(self.order) + f"; routes clear of holds by {self.clear_m:.0f} m "
               f"or {self.stack_m:.0f} m below them, holds apart by {self.clear_m:.0f} m or stacked {self.stack_m:.0f} m):"]
        for k, n in enumerate(self.order, 1):
            s = self.specs[n]
            r = s.route()
            length = float(sum(np.hypot(*(r[i + 1] - r[i])[:2]) for i in range(len(r) - 1)))
            gate = "first" if k == 1 else (f"after {self.order[k - 2]} is past its take-off and clear of this route")
            out.append(f"  {k}. {n}: {gate}; climb-out {_xy(r[0])} -> take-off {_xy(r[1])} -> hold at {_xy(r[-1])}, "
                       f"{length:.0f} m; hold centre {_xy(s.centre_enu)} r {s.radius_m:.0f} m at {s.altitude:.0f} m")
        names = list(self.specs)
        for i, a in enumerate(names):
            for b in names[i + 1 :]:
                sa, sb = self.specs[a], self.specs[b]
                gap, dz = holds.ring_gap_m(sa, sb), abs(sa.altitude - sb.altitude)
                how = ("apart" if gap >= self.clear_m else "stacked" if dz >= self.stack_m - 1e-6 else "NOT deconflicted")
                out.append(f"  holds {a}/{b}: {gap:.0f} m apart horizontally, {dz:.0f} m in altitude: {how}")
        out += [f"  note: {t}" for t in self.notes]
        out += [f"  PROBLEM: {t} (the gate and the separation watch guard it)" for t in self.problems]
        return out


def _xy(p) -> str:
    return f"({float(p[0]):.0f}, {float(p[1]):.0f})"


def heading_takeoff(home_enu, planned_takeoff_enu, heading_deg: float) -> np.ndarray:
    """Where a climb-out on ``heading_deg`` (deg from north) ends, as far from home as the planned take-off point."""
    home = np.asarray(home_enu, dtype=float)
    to = np.asarray(planned_takeoff_enu, dtype=float)
    dist = max(float(np.hypot(*(to - home)[:2])), 1.0)
    h = math.radians(heading_deg)
    return np.array([home[0] + dist * math.sin(h), home[1] + dist * math.cos(h), to[2]])


def plan_launch(uavs: list[tuple[str, np.ndarray, Release]], d_min: float,
                headings: dict[str, float | None] | None = None) -> LaunchPlan:
    """The :class:`LaunchPlan` of ``uavs`` = [(name, home ENU, Release)], with ``d_min`` of the plan (m).

    ``headings``: UAVs that climb out on their heading at arming (ArduPlane) -> that heading
    (deg from north; None when not known, then the mission's route is used).
    """
    headings = headings or {}
    clear_m, stack_m = holds.CLEAR_D_MIN * d_min, d_min + holds.HOLD_ALT_TOLERANCE_M
    specs, notes = [], []
    for name, home, rel in uavs:
        home = np.asarray(home, dtype=float)
        centre = np.asarray(rel.hold_centre_enu, dtype=float)
        takeoff = home.copy() if rel.takeoff_enu is None else np.asarray(rel.takeoff_enu, dtype=float)
        heading = headings.get(name)
        if heading is not None:
            planned = _course_deg(np.asarray(takeoff) - home)
            takeoff = heading_takeoff(home, takeoff, heading)
            if planned is not None and abs((heading - planned + 180.0) % 360.0 - 180.0) > 30.0:
                notes.append(f"{name} climbs out on its heading {heading:.0f} deg (ArduPlane), not toward its hold "
                             f"({planned:.0f} deg): the launch plan follows the heading")
        specs.append(HoldSpec(name, home, np.asarray(takeoff, dtype=float), centre, float(rel.hold_radius_m)))
    idx = holds.launch_order(specs, clear_m, stack_m)
    order = [specs[i].name for i in idx]
    return LaunchPlan(order, {s.name: s for s in specs}, clear_m, stack_m, holds.check(specs, idx, clear_m, stack_m), notes)


def _course_deg(d) -> float | None:
    d = np.asarray(d, dtype=float)
    if float(np.hypot(d[0], d[1])) < 1e-6:
        return None
    return math.degrees(math.atan2(float(d[0]), float(d[1]))) % 360.0
