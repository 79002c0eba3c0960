"""Keep the schedule's clock: speed commands for the timed part, and a check of the timing.

The timed part of a mission is a polyline of waypoints ``P[0..M-1]`` with the
times ``t[k]`` (s, 0 at the first trajectory point) the plan passes them.  A
leg flown at its *leg speed* ``|P[k+1] - P[k]| / (t[k+1] - t[k])`` arrives on
time.  A fixed wing cannot change speed per leg, and ArduPlane SITL took 7-20 s
to settle after a DO_CHANGE_SPEED (MAVLINK.md 9.1), so:

* legs are grouped into *speed blocks*: one commanded speed per block (the
  block's length over its duration, so the block ends on time), a new block
  only where the leg speed differs from the block's by more than
  ``speed_step_m_s`` or the clock inside the block would drift by more than
  ``drift_budget_s``;
* each block's command is issued ``lead_s`` *ahead* of the block's first leg.
  The speed response is modelled as first order with time constant ``tau_s``;
  a step commanded ``tau_s`` early covers, once settled, exactly the distance
  an instant step at the needed time would;
* a command takes effect when the waypoint before it is *reached*: a DO item
  right after NAV item X starts when X completes, on ArduPilot
  (``AP_Mission::advance_current_nav_cmd`` starts the DO items found before the
  next NAV item) and on PX4 (items run in sequence).  ArduPlane completes a
  waypoint at its small acceptance radius or on crossing its finish line
  (``reach_m`` ~ the acceptance radius); PX4 switches at its
  NAV_ACC_RAD before it (``reach_m`` = the switch distance, 40 m by default).  Where no
  waypoint sits at the right place, a *trigger waypoint* is inserted on the
  leg: it lies on the flown polyline, so it changes no geometry;
* commands are airspeeds, ``planned ground speed / groundspeed_ratio``
  (ArduPlane SITL flies 1.066 x the commanded airspeed with no wind, a real
  airframe ~1.03), clamped to the airframe's ``airspeed_min..airspeed_max``.

:func:`simulate_arrivals` then flies the polyline at the commanded speeds with
the first-order response and reports each waypoint's arrival against the plan.
Units: m, s, m/s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SpeedSettings:
    """How speed commands are chosen and modelled (defaults from ArduPlane SITL, MAVLINK.md 9.1)."""

    airspeed_min: float
    airspeed_max: float
    groundspeed_ratio: float = 1.0  # ground speed / commanded airspeed (no wind)
    speed_step_m_s: float = 2.0  # a smaller change of the leg speed gets no new command
    drift_budget_s: float = 0.5  # max clock drift allowed inside one block (before the lag)
    tau_s: float = 4.0  # first-order speed response (95 % in 3 tau = 12 s)
    lead_s: float = 4.0  # command this far ahead of where the plan needs it
    reach_m: float = 3.0  # a waypoint counts as reached this far before it
    snap_m: float = 3.0  # use an existing waypoint within this distance instead of inserting one


@dataclass(frozen=True)
class SpeedCommand:
    """One DO_CHANGE_SPEED: which waypoint triggers it, what it commands and why."""

    trigger_index: int  # index into the timed waypoints: takes effect when this one is reached
    airspeed_m_s: float  # what is commanded (clamped)
    wanted_airspeed_m_s: float  # what the block needs, before clamping
    needed_at_s: float  # planned time the block starts
    trigger_time_s: float  # planned time the trigger waypoint is reached (minus reach)
    first_leg: int  # block's first and last leg index (into the final waypoint list)
    last_leg: int

    @property
    def clamped(self) -> bool:
        return abs(self.airspeed_m_s - self.wanted_airspeed_m_s) > 1e-9


@dataclass
class SpeedPlan:
    """The timed waypoints (after trigger insertion) and the speed commands along them.

    ``commands[0]`` is the speed for the lead-in and the first block; it is
    issued before the timed part (trigger_index -1).
    """

    points: np.ndarray  # (M, 3) ENU m
    times_s: np.ndarray  # (M,) planned time at each waypoint
    trajectory_index: list[float]  # (M,) index into the optimized trajectory (fractional if inserted)
    inserted: list[bool]
    commands: list[SpeedCommand]
    settings: SpeedSettings

    @property
    def leg_lengths_m(self) -> np.ndarray:
        return np.linalg.norm(np.diff(self.points, axis=0), axis=1)

    @property
    def leg_speeds_m_s(self) -> np.ndarray:
        """Planned ground speed of each leg (m/s)."""
        return self.leg_lengths_m / np.diff(self.times_s)

    def commanded_airspeed_of_leg(self) -> np.ndarray:
        """The airspeed in command while each leg is flown (ignoring the lag)."""
        out = np.empty(len(self.points) - 1)
        for c in self.commands:
            out[c.first_leg : c.last_leg + 1] = c.airspeed_m_s
        return out


def _blocks(lengths: np.ndarray, durations: np.ndarray, s: SpeedSettings) -> list[tuple[int, int, float]]:
    """Greedy speed blocks ``(first_leg, last_leg, ground speed)``; see the module docstring."""
    speeds = lengths / durations
    out: list[tuple[int, int, float]] = []
    a, n = 0, len(lengths)
    while a < n:
        best_b, best_c = a, float(speeds[a])
        for b in range(a + 1, n):
            c = float(lengths[a : b + 1].sum() / durations[a : b + 1].sum())
            if c <= 0 or np.any(np.abs(speeds[a : b + 1] - c) > s.speed_step_m_s):
                break
            drift = np.cumsum(lengths[a : b + 1]) / c - np.cumsum(durations[a : b + 1])
            if np.max(np.abs(drift)) > s.drift_budget_s:
                break
            best_b, best_c = b, c
        out.append((a, best_b, best_c))
        a = best_b + 1
    return out


def _clamp(ground_m_s: float, s: SpeedSettings) -> float:
    return min(max(ground_m_s / s.groundspeed_ratio, s.airspeed_min), s.airspeed_max)


def _merge_equal_commands(blocks, lengths, durations, s: SpeedSettings) -> list[tuple[int, int, float]]:
    """Join neighbouring blocks whose clamped commands agree within 0.05 m/s (no DO item for a non-change)."""
    out: list[tuple[int, int, float]] = []
    for first, last, c in blocks:
        if out and abs(_clamp(out[-1][2], s) - _clamp(c, s)) < 0.05:
            f0 = out[-1][0]
            out[-1] = (f0, last, float(lengths[f0 : last + 1].sum() / durations[f0 : last + 1].sum()))
        else:
            out.append((first, last, c))
    return out


def plan_speeds(points: np.ndarray, times_s: np.ndarray, trajectory_index: list[float], s: SpeedSettings) -> SpeedPlan:
    """Speed blocks, their DO_CHANGE_SPEED triggers (inserting waypoints where needed)."""
    p = np.asarray(points, dtype=float)
    t = np.asarray(times_s, dtype=float)
    idx = list(trajectory_index)
    inserted = [False] * len(p)
    lengths = np.linalg.norm(np.diff(p, axis=0), axis=1)
    blocks = _merge_equal_commands(_blocks(lengths, np.diff(t), s), lengths, np.diff(t), s)

    # Trigger position of each later block on the planned clock: the arc
    # length at time (start - lead), pushed ``reach`` further along.
    arc = np.concatenate([[0.0], np.cumsum(lengths)])
    wanted: list[tuple[float, int]] = []  # (arc position of trigger waypoint, block number)
    for b, (first, _last, _c) in enumerate(blocks[1:], start=1):
        t_cmd = max(t[first] - s.lead_s, t[0])
        s_cmd = float(np.interp(t_cmd, t, arc)) + s.reach_m
        wanted.append((min(s_cmd, arc[-1]), b))  # may lie past the block's start when reach > lead distance

    # Insert trigger waypoints (from the back so earlier indices stay valid).
    trigger_arc: dict[int, float] = {}
    for s_trig, b in wanted:
        trigger_arc[b] = s_trig
    for s_trig, _b in sorted(wanted, reverse=True):
        near = int(np.argmin(np.abs(arc - s_trig)))
        if abs(arc[near] - s_trig) <= s.snap_m:
            continue
        k = int(np.searchsorted(arc, s_trig)) - 1  # leg k contains it
        f = (s_trig - arc[k]) / (arc[k + 1] - arc[k])
        p = np.insert(p, k + 1, p[k] + f * (p[k + 1] - p[k]), axis=0)
        t = np.insert(t, k + 1, t[k] + f * (t[k + 1] - t[k]))
        idx.insert(k + 1, idx[k] + f * (idx[k + 1] - idx[k]))
        inserted.insert(k + 1, True)
        arc = np.insert(arc, k + 1, s_trig)

    # Map blocks onto the final waypoint list (a block starts at a waypoint that kept its time).
    commands: list[SpeedCommand] = []
    prev_trigger = -1
    starts = [int(np.argmin(np.abs(t - t_first))) for t_first in [times_s[first] for first, _, _ in blocks]]
    ends = starts[1:] + [len(p) - 1]
    for b, (_first, _last, c_ground) in enumerate(blocks):
        wanted_air = c_ground / s.groundspeed_ratio
        air = _clamp(c_ground, s)
        if b == 0:
            trig = -1
        else:
            trig = int(np.argmin(np.abs(arc - trigger_arc[b])))
            trig = min(max(trig, prev_trigger + 1), len(p) - 1)
        t_trig = float(np.interp(max(arc[trig] - s.reach_m, 0.0), arc, t)) if trig >= 0 else float("-inf")
        commands.append(
            SpeedCommand(
                trigger_index=trig,
                airspeed_m_s=air,
                wanted_airspeed_m_s=wanted_air,
                needed_at_s=float(t[starts[b]]),
                trigger_time_s=t_trig,
                first_leg=starts[b],
                last_leg=ends[b] - 1,
            )
        )
        prev_trigger = trig
    return SpeedPlan(points=p, times_s=t, trajectory_index=idx, inserted=inserted, commands=commands, settings=s)


def _time_to_cover(distance: float, v0: float, c: float, tau: float) -> float:
    """Time (s) to fly ``distance`` starting at speed ``v0`` with speed relaxing to ``c`` (time constant tau)."""
    if distance <= 0:
        return 0.0
    if abs(v0 - c) < 1e-12:
        return distance / c
    # s(t) = c t + (v0 - c) tau (1 - exp(-t/tau)) is increasing for v0, c > 0: Newton from the mean.
    x = distance / max(0.5 * (v0 + c), 1e-6)
    for _ in range(50):
        e = math.exp(-x / tau)
        f = c * x + (v0 - c) * tau * (1 - e) - distance
        df = c + (v0 - c) * e
        step = f / df
        x -= step
        if x < 0:
            x = 1e-9
        if abs(step) < 1e-9:
            break
    return x


@dataclass
class TimingCheck:
    """Arrival at each timed waypoint, flown at the commanded speeds, against the schedule's clock."""

    planned_s: np.ndarray  # (M,)
    simulated_s: np.ndarray  # (M,)
    slot_s: float
    lead_in_m: float

    @property
    def errors_s(self) -> np.ndarray:
        """Simulated minus planned (s): positive = late."""
        return self.simulated_s - self.planned_s

    @property
    def max_abs_error_s(self) -> float:
        return float(np.max(np.abs(self.errors_s))) if len(self.errors_s) else 0.0

    @property
    def within_one_slot(self) -> bool:
        return self.max_abs_error_s <= self.slot_s

    def to_json(self) -> dict:
        return {
            "planned_s": np.round(self.planned_s, 3).tolist(),
            "simulated_s": np.round(self.simulated_s, 3).tolist(),
            "max_abs_error_s": round(self.max_abs_error_s, 3),
            "slot_s": self.slot_s,
            "within_one_slot": self.within_one_slot,
        }


def simulate_arrivals(plan: SpeedPlan, lead_in_m: float, slot_s: float) -> TimingCheck:
    """Fly the timed waypoints at the commanded speeds; the clock reads 0 at ``P[0]`` if on plan.

    The UAV enters the lead-in (``lead_in_m`` before ``P[0]``) settled at the
    first command, released so that at that constant speed it would reach
    ``P[0]`` at t = 0.  Each later command switches at its trigger waypoint's
    arc position minus ``reach_m``; the ground speed relaxes to
    ``groundspeed_ratio x command`` with time constant ``tau_s``.
    """
    s = plan.settings
    ratio = s.groundspeed_ratio
    arc = np.concatenate([[0.0], np.cumsum(plan.leg_lengths_m)])
    events: list[tuple[float, int, float]] = [(a, 0, 0.0) for a in arc]  # (arc, kind 0=waypoint, value)
    for c in plan.commands[1:]:
        events.append((arc[c.trigger_index] - s.reach_m, 1, ratio * c.airspeed_m_s))
    events.sort(key=lambda e: (e[0], -e[1]))  # a switch at a waypoint applies before leaving it
    v = ratio * plan.commands[0].airspeed_m_s
    command = v
    time = -lead_in_m / v
    pos = -lead_in_m
    arrivals: list[float] = []
    for a, kind, value in events:
        dist = a - pos
        if dist > 0:
            dt = _time_to_cover(dist, v, command, s.tau_s)
            v = command + (v - command) * math.exp(-dt / s.tau_s)
            time += dt
            pos = a
        if kind == 1:
            command = value
        else:
            arrivals.append(time)
    return TimingCheck(planned_s=plan.times_s.copy(), simulated_s=np.array(arrivals), slot_s=slot_s, lead_in_m=lead_in_m)
