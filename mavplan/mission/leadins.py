"""Lead-ins deconflicted by construction: how close two UAVs' lead-ins can come, and the turn at q0 that keeps them apart.

Every UAV leaves its hold at its release point and flies one straight line,
release point -> A -> q0, to reach q0 at t = 0 of the schedule; all of them
at once.  The line is the first optimized segment extended backwards, so two
plans whose first segments converge (paths from a shared home that fan out,
say) have lead-ins that cross before t = 0, where the plan's separation
constraint says nothing.  Campaign flight ap-2480-2 flew two of them 28 m
apart at d_min 40, 15 s before the start.

The rule:

* a lead-in is flown at any ground speed of the start's window
  ``[v_lo, v_hi]`` (:func:`speed_window`: the fly stage's lead-in window, as
  wide as the wind may make it), so the distance between two lead-ins
  (:func:`clearance_m`) is the least over the window's speeds and the time
  before t = 0, each UAV at q0's height;
* when two lead-ins come closer than ``clear_m`` (d_min plus
  :data:`LEAD_IN_MARGIN_M`), the lead-in of one or both is turned about q0 by
  a few multiples of :data:`TURN_STEP_DEG`, at most :data:`MAX_TURN_DEG`, so
  the UAV arrives at q0 from another direction and turns onto its first
  segment there (:func:`choose_turns`).  The turns are the smallest that
  clear every pair, else those that leave the least shortfall;
* a plan whose lead-ins are already clear is left as it was: every turn 0.

Pure functions on :class:`LeadIn` (ENU m, m/s, s, deg); the mission builder
applies the turns.
"""

from __future__ import annotations

import functools
import itertools
import math
from dataclasses import dataclass

import numpy as np

#: Metres kept beyond d_min between two lead-ins: each may fly up to 15 m off its line (the campaign's cross-track target).
LEAD_IN_MARGIN_M = 30.0
#: The turn at q0 is a multiple of this (deg) ...
TURN_STEP_DEG = 10.0
#: ... of at most this (deg).
MAX_TURN_DEG = 30.0
#: Ground speed (m/s) the start keeps in hand at each end of its lead-in window, for the clock keeper's trim.
LEAD_IN_AUTHORITY_M_S = 1.5
#: Time step (s) of the clearance's bound (it is conservative by up to the two speeds times this).
TIME_STEP_S = 0.25
#: Sweeps of the coordinate search over the UAVs.
MAX_SWEEPS = 10


@dataclass(frozen=True)
class LeadIn:
    """One UAV's lead-in before any turn: q0 (ENU m), the first segment's course (unit, horizontal), the legs' lengths."""

    name: str
    start_enu: np.ndarray  # q0
    course: np.ndarray  # unit (3,), z = 0: the first optimized segment's horizontal direction
    lead_in_m: float  # A -> q0
    release_leg_m: float  # release point -> A
    speed_lo_m_s: float
    speed_hi_m_s: float

    @classmethod
    def from_line(cls, name: str, release_point_enu, a_enu, start_enu, speed_lo_m_s: float,
                  speed_hi_m_s: float) -> LeadIn:
        """The lead-in a mission flies, from its release point, A and q0 (ENU m; a built mission's ``Release``)."""
        q0, a, rel = (np.asarray(x, dtype=float) for x in (start_enu, a_enu, release_point_enu))
        lead = q0[:2] - a[:2]
        n = float(np.hypot(*lead))
        course = np.array([lead[0] / n, lead[1] / n, 0.0]) if n > 1e-9 else np.array([1.0, 0.0, 0.0])
        return cls(name, q0, course, n, float(np.hypot(*(a - rel)[:2])), speed_lo_m_s, speed_hi_m_s)

    def turned_course(self, turn_deg: float) -> np.ndarray:
        """The lead-in's course turned ``turn_deg`` counter-clockwise (seen from above) about q0."""
        c, s = math.cos(math.radians(turn_deg)), math.sin(math.radians(turn_deg))
        x, y = float(self.course[0]), float(self.course[1])
        return np.array([c * x - s * y, s * x + c * y, 0.0])

    def position(self, turn_deg: float, speed_m_s: float, t: float) -> np.ndarray | None:
        """ENU m at plan time ``t`` (<= 0) flying the lead-in at ``speed_m_s``; None while still on the hold."""
        to_go = -t * speed_m_s
        if to_go > self.length_m + 1e-9:
            return None
        p = np.asarray(self.start_enu, dtype=float) - to_go * self.turned_course(turn_deg)
        p[2] = float(self.start_enu[2])
        return p

    @property
    def length_m(self) -> float:
        """Release point -> q0 (m): one straight line."""
        return self.lead_in_m + self.release_leg_m

    def duration_s(self) -> float:
        """Longest time (s) on the lead-in: the whole line at the window's lowest speed."""
        return self.length_m / max(self.speed_lo_m_s, 1e-3)


def speed_window(v_min: float, v_max: float, airspeed_min: float, airspeed_max: float, ratio: float,
                 wind_max: float) -> tuple[float, float]:
    """Ground speeds (m/s) the start may fly a lead-in at: the plan's band met with the airframe's, in any wind up to ``wind_max``.

    The fly stage's window (mavplan.fly.sync.lead_in_window) for the worst
    course in the wind: the airspeeds times the still-air ground/air ratio,
    widened by the wind, met with ``v_min..v_max``, less the authority the
    start keeps at each end.
    """
    return window(v_min, v_max, airspeed_min * ratio - wind_max, airspeed_max * ratio + wind_max)


def window(v_min: float, v_max: float, ground_lo: float, ground_hi: float) -> tuple[float, float]:
    """The lead-in window (m/s): the plan's band ``v_min..v_max`` met with the ground speeds the airframe makes,
    :data:`LEAD_IN_AUTHORITY_M_S` kept at each end; a window that closes shrinks to 0.5 m/s around its middle.

    Shared by the builder (:func:`speed_window`) and the flight's start (mavplan.fly.sync.lead_in_window).
    """
    lo = max(v_min, ground_lo) + LEAD_IN_AUTHORITY_M_S
    hi = min(v_max, ground_hi) - LEAD_IN_AUTHORITY_M_S
    if hi - lo < 0.5:
        mid = 0.5 * (lo + hi)
        lo, hi = mid - 0.25, mid + 0.25
    return lo, hi


def clearance_m(a: LeadIn, turn_a: float, b: LeadIn, turn_b: float) -> float:
    """The least 3-D distance (m) two lead-ins, turned as given, can come at any window speeds, before t = 0.

    A lower bound, not a sample: time is cut into steps of
    :data:`TIME_STEP_S`, and over a step each UAV may be anywhere along its
    line between the distance to go at its lowest speed at the step's end and
    at its highest at the step's start (off its hold).  The least distance
    between two such pieces of line is a convex quadratic over a box, solved
    exactly (the interior stationary point, else the best of the four edges).
    """
    longest = max(a.duration_s(), b.duration_s())
    t_hi = np.arange(0.0, -longest - TIME_STEP_S, -TIME_STEP_S)  # step k covers [t_hi[k+1], t_hi[k]]
    near, far = -t_hi[:-1], -t_hi[1:]  # time to go (s) at each step's ends
    a0, a1 = near * a.speed_lo_m_s, np.minimum(far * a.speed_hi_m_s, a.length_m)
    b0, b1 = near * b.speed_lo_m_s, np.minimum(far * b.speed_hi_m_s, b.length_m)
    live = (a0 <= a1) & (b0 <= b1)
    if not live.any():
        return math.inf
    a0, a1, b0, b1 = a0[live], a1[live], b0[live], b1[live]
    # position of a: qa - sa da; of b: qb - sb db; difference w + sa u - sb v with u = -da, v = -db
    u, v = -a.turned_course(turn_a), -b.turned_course(turn_b)
    w = np.asarray(a.start_enu, dtype=float) - np.asarray(b.start_enu, dtype=float)
    c, wu, wv = float(u @ v), float(w @ u), float(w @ v)

    def dist2(sa, sb):
        return float(w @ w) + sa * sa + sb * sb + 2 * sa * wu - 2 * sb * wv - 2 * c * sa * sb

    cands = []
    for sa in (a0, a1):
        cands.append(dist2(sa, np.clip(wv + c * sa, b0, b1)))
    for sb in (b0, b1):
        cands.append(dist2(np.clip(c * sb - wu, a0, a1), sb))
    det = 1.0 - c * c
    if det > 1e-9:
        sa_i, sb_i = (-wu + c * wv) / det, (wv - c * wu) / det
        inside = (sa_i >= a0) & (sa_i <= a1) & (sb_i >= b0) & (sb_i <= b1)
        cands.append(np.where(inside, dist2(sa_i, sb_i), np.inf))
    return float(math.sqrt(max(0.0, float(np.min(np.minimum.reduce(cands))))))


def turn_candidates(max_turn_deg: float = MAX_TURN_DEG, step_deg: float = TURN_STEP_DEG) -> list[float]:
    """0, then +-step, +-2 step, ... up to ``max_turn_deg``: in the order the search prefers them."""
    out = [0.0]
    k = 1
    while k * step_deg <= max_turn_deg + 1e-9:
        out += [k * step_deg, -k * step_deg]
        k += 1
    return out


@dataclass(frozen=True)
class TurnChoice:
    """The turns (deg, per lead-in, in input order) and each pair's clearance (m) before and after."""

    turns_deg: tuple[float, ...]
    before_m: dict[tuple[int, int], float]
    after_m: dict[tuple[int, int], float]
    clear_m: float

    def short_pairs(self) -> list[tuple[int, int]]:
        """Pairs still closer than ``clear_m`` after the turns."""
        return [p for p, c in self.after_m.items() if c < self.clear_m]


def choose_turns(lead_ins: list[LeadIn], clear_m: float, allowed: list[list[float]] | None = None) -> TurnChoice:
    """The turn at q0 of each lead-in (deg) that keeps every pair at least ``clear_m`` apart, with the least turning.

    ``allowed[i]`` lists the turns lead-in ``i`` may take (default
    :func:`turn_candidates`; the builder drops those the first segment is too
    short to turn onto).  Only UAVs of a pair closer than ``clear_m`` are
    turned.  Coordinate search from all-zero: each sweep gives each UAV the
    turn that least leaves the pairs it is in short (then the smallest turn),
    the others held, until nothing changes.
    """
    n = len(lead_ins)
    options = [list(allowed[i]) if allowed is not None else turn_candidates() for i in range(n)]
    for o in options:
        if 0.0 not in o:
            o.insert(0, 0.0)
    cache: dict[tuple[int, int, float, float], float] = {}

    def clear(i: int, ti: float, j: int, tj: float) -> float:
        if i > j:
            i, ti, j, tj = j, tj, i, ti
        key = (i, j, ti, tj)
        if key not in cache:
            cache[key] = clearance_m(lead_ins[i], ti, lead_ins[j], tj)
        return cache[key]

    def cost(i: int, ti: float) -> tuple[float, float]:
        """(how far the pairs ``i`` is in fall short of ``clear_m`` in all, m; the turn) with ``i`` turned ``ti``."""
        short = sum(max(0.0, clear_m - clear(i, ti, j, turns[j])) for j in range(n) if j != i)
        return (round(short, 6), abs(ti))

    pairs = list(itertools.combinations(range(n), 2))
    turns = [0.0] * n
    before = {(i, j): clear(i, 0.0, j, 0.0) for i, j in pairs}
    involved = {k for (i, j), c in before.items() if c < clear_m for k in (i, j)}
    for _ in range(MAX_SWEEPS):
        changed = False
        for i in sorted(involved):
            best = min(options[i], key=functools.partial(cost, i))
            if cost(i, best) < cost(i, turns[i]):
                turns[i], changed = best, True
        if not changed:
            break
    after = {(i, j): clear(i, turns[i], j, turns[j]) for i, j in pairs}
    return TurnChoice(tuple(turns), before, after, clear_m)
