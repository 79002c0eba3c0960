"""Synchronized start: every UAV passes its start point q_u[0] at the same instant t0.

Each UAV waits on its hold circle (a clockwise NAV_LOITER_UNLIM).  Its
*release point* is the circle point whose tangent runs along the lead-in
course; released there, it flies one straight line: release -> lead-in start
A -> q0, a distance ``D_u`` (m) measured from where it actually flies the
circle (:class:`HoldTracker`: ArduPlane flies an 80 m hold at 96-101 m in a
5 m/s wind).

Waiting for the holds' phases to drift is not a start: two identical
airframes in the same wind hold with the same period (ArduPlane SITL: 25.74 s
and 25.72 s), and their release passes stay apart circle after circle.  So
the start *controls* each UAV's phase on its hold:

1. :func:`choose_start`, once every UAV holds: for each UAV the release pass
   ``k`` within ``max_circles`` circles of the fleet's longest circle, and one
   wall instant ``W0`` (each vehicle's boot time at ``W0`` is its own t0;
   :class:`~mavplan.fly.vehicle.BootClock` converts), chosen to minimize the
   largest *usage* over the UAVs: the hold-time shift ``delta`` of its pass
   (flown by a hold airspeed away from the reference one) as a fraction of
   what :data:`AUTHORITY_USED` of its airspeed band allows over the time left,
   balanced against the lead-in's ground-speed departure from the plan's as a
   fraction of the lead-in window ``[v_lo, v_hi]``;
2. a :class:`PhaseKeeper` per UAV flies its pass to the chosen instant:
   time-to-go guidance of the hold airspeed (the air distance still to fly at
   the profile's pace over the time left, with a first-order model of the
   airspeed's response, :data:`RESPONSE_TAU_S`), clipped to the band, frozen
   in the last :data:`FREEZE_S`; :meth:`PhaseKeeper.release_due` says when to
   send the release (MAV_CMD_DO_SET_MISSION_CURRENT to the item after the
   hold);
3. what is left at the release is absorbed on the lead-in by the clock keeper
   (:mod:`mavplan.fly.clock`).

Any phases and any periods, equal ones included, reach a start within
``max_circles`` circles: a pass can be moved by a fraction of the time left
before it, and the fleet's t0 sits where every UAV's move is smallest.  (Two
draws of the start's model are known to miss: tests/fly/test_sync.py
``KNOWN_MISSES``; the flight's slack is there for such a case.)
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from mavplan.fly.clock import wind_triangle_ground_speed
from mavplan.mission import leadins

TWO_PI = 2.0 * math.pi
#: The fraction of the airspeed band (hold airspeed to AIRSPEED_MIN, and to AIRSPEED_MAX) the start plans to use.
AUTHORITY_USED = 0.6
#: First-order time constant (s, vehicle time) of the airspeed's response to DO_CHANGE_SPEED the guidance
#: assumes (ArduPlane SITL: steps settle in 7-20 s, about 1.2 m/s^2 up and 0.5 m/s^2 down).
RESPONSE_TAU_S = 6.0
#: The hold airspeed command is frozen in the last seconds (vehicle time) before the release pass.
FREEZE_S = 4.0
#: With a lead-in airspeed to end at, the hold's last seconds (vehicle time) before the release pass fly that
#: airspeed instead (planned for by the guidance before them): campaign flight ap-2490-2's uav3 met its release at
#: 26 m/s (the phase guidance's last command, 27.7) for a 17.5 m/s lead-in, slowed at ArduPlane's 0.5 m/s^2
#: for 20 s and passed q0 1.08 s early (start spread 1.20 s).
SETTLE_S = 8.0
#: How much of a relative airspeed change shows in the hold's angular rate (the firmware flies a faster hold on a
#: wider circle: ArduPlane's L1 loiter, about 80 + 0.9 v m for an 80 m hold, gives 0.8); planned with, and steered by.
SPEED_SENSITIVITY = 0.75
#: A start using at most this fraction of the planned authority is taken as early as it comes (else the least used).
EASY_USAGE = 0.25
#: Turns of samples a :class:`HoldTracker` keeps.
KEEP_TURNS = 1.3


def angle_of(p, centre) -> float:
    """Angle (rad, counter-clockwise from east) of ``p`` around ``centre`` (horizontal)."""
    d = np.asarray(p, dtype=float)[:2] - np.asarray(centre, dtype=float)[:2]
    return math.atan2(float(d[1]), float(d[0]))


@dataclass(frozen=True)
class HoldProfile:
    """One whole turn of a hold as flown: the time (s) against the angle turned (rad, 0..2 pi).

    ``turned`` runs in the direction of flight from the angle one turn before
    ``end_angle`` (unwrapped, rad) to it; ``time_s`` from 0 to the period.  In
    a steady wind the angular rate varies around the circle and the profile
    keeps that.  ``airspeed_m_s`` is the mean airspeed reported over the turn
    (NaN if none).
    """

    turned: np.ndarray
    time_s: np.ndarray
    radius_m: float
    airspeed_m_s: float
    direction: float  # +1 counter-clockwise, -1 clockwise
    end_boot_s: float
    end_angle: float

    @property
    def period_s(self) -> float:
        return float(self.time_s[-1])

    @property
    def omega(self) -> float:
        """Mean angular rate (rad/s, negative clockwise)."""
        return self.direction * TWO_PI / self.period_s

    def _cumulative(self, s: float) -> float:
        n, rem = divmod(s, TWO_PI)
        return n * self.period_s + float(np.interp(rem, self.turned, self.time_s))

    def position(self, angle: float) -> float:
        """Where unwrapped ``angle`` is within the turn (rad, 0..2 pi in the direction of flight)."""
        return (self.direction * (angle - self.end_angle)) % TWO_PI

    def time_to_turn(self, from_angle: float, turn: float) -> float:
        """Seconds to turn ``turn`` rad (>= 0) from unwrapped ``from_angle`` at the profile's pace."""
        s0 = self.position(from_angle)
        return self._cumulative(s0 + max(0.0, turn)) - self._cumulative(s0)


class HoldTracker:
    """A vehicle on its hold circle: angular rate (rad/s, negative clockwise), radius, phase and pace.

    Keeps at least ``keep_turns`` turns of samples (and at most ``max_s``
    vehicle seconds).  Angles are measured around the commanded centre; the
    radius is the one flown (which may be well above the commanded one).
    Thread-safe: the vehicle's pilot adds samples while the fleet reads.
    """

    def __init__(self, centre, keep_turns: float = KEEP_TURNS, max_s: float = 400.0):
        self.centre = np.asarray(centre, dtype=float)
        self.keep_turns = keep_turns
        self.max_s = max_s
        self._samples: deque[tuple[float, float, float, float]] = deque()  # boot s, unwrapped, radius, airspeed
        self._unwrap = 0.0
        self._last: float | None = None
        self._lock = threading.RLock()

    def add(self, boot_s: float, p, airspeed: float = math.nan) -> None:
        with self._lock:
            if self._samples and boot_s <= self._samples[-1][0]:
                return  # a repeat or out of order
            a = angle_of(p, self.centre)
            if self._last is not None:
                self._unwrap += (a - self._last + math.pi) % TWO_PI - math.pi
            else:
                self._unwrap = a
            self._last = a
            r = float(np.linalg.norm(np.asarray(p, dtype=float)[:2] - self.centre[:2]))
            self._samples.append((boot_s, self._unwrap, r, float(airspeed)))
            s = self._samples
            while len(s) > 2 and (abs(s[-1][1] - s[1][1]) >= self.keep_turns * TWO_PI or s[-1][0] - s[1][0] > self.max_s):
                s.popleft()

    @property
    def span_s(self) -> float:
        with self._lock:
            return self._samples[-1][0] - self._samples[0][0] if len(self._samples) > 1 else 0.0

    @property
    def turns(self) -> float:
        """Turns (angle / 2 pi) the samples cover."""
        with self._lock:
            return abs(self._samples[-1][1] - self._samples[0][1]) / TWO_PI if len(self._samples) > 1 else 0.0

    def latest(self) -> tuple[float, float] | None:
        """(boot s, unwrapped angle rad) of the last sample."""
        with self._lock:
            return (self._samples[-1][0], self._samples[-1][1]) if self._samples else None

    @property
    def omega(self) -> float:
        """Mean angular rate (rad/s): over the last whole turn, else the line through the samples."""
        prof = self.profile(1.0)
        if prof is not None:
            return prof.omega
        with self._lock:
            if len(self._samples) < 2 or self._samples[-1][0] <= self._samples[0][0]:
                return 0.0
            t = np.array([s[0] for s in self._samples])
            a = np.array([s[1] for s in self._samples])
        return float(np.polyfit(t - t[0], a, 1)[0])

    @property
    def radius(self) -> float:
        """Mean distance flown from the centre (m) over the last turn (or what there is)."""
        prof = self.profile(1.0)
        if prof is not None:
            return prof.radius_m
        with self._lock:
            return float(np.mean([s[2] for s in self._samples])) if self._samples else math.nan

    def profile(self, min_turns: float = 1.0) -> HoldProfile | None:
        """The last whole turn as flown (:class:`HoldProfile`); None with fewer than ``min_turns`` turns of samples."""
        with self._lock:
            if len(self._samples) < 8 or self.turns < max(1.0, min_turns):
                return None
            arr = np.array(self._samples)
        t, a = arr[:, 0], arr[:, 1]
        direction = 1.0 if a[-1] > a[0] else -1.0
        s = direction * (a - a[-1]) + TWO_PI  # turned within the last turn: 2 pi at the end, 0 one turn before
        s = np.maximum.accumulate(s)  # noise: keep it monotonic
        t_start = float(np.interp(0.0, s, t))
        keep = s > 0.0
        turned = np.concatenate([[0.0], s[keep]])
        time_s = np.concatenate([[t_start], t[keep]]) - t_start
        uniq = np.concatenate([[True], np.diff(turned) > 1e-9])
        turned, time_s = turned[uniq], time_s[uniq]
        turned[-1] = TWO_PI
        sel = arr[t >= t_start]
        air = sel[:, 3][np.isfinite(sel[:, 3])]
        return HoldProfile(turned=turned, time_s=time_s, radius_m=float(np.mean(sel[:, 2])),
                           airspeed_m_s=float(np.mean(air)) if air.size else math.nan, direction=direction,
                           end_boot_s=float(t[-1]), end_angle=float(a[-1]))

    def passes(self, release_angle: float, count: int = 6) -> list[float]:
        """Boot times (s) of the next ``count`` passes of ``release_angle`` at the pace of the last turn."""
        prof = self.profile(1.0)
        if prof is None:
            return []
        turn0 = prof.position(release_angle)  # forward from the last sample to the release angle
        return [prof.end_boot_s + prof.time_to_turn(prof.end_angle, turn0 + TWO_PI * k) for k in range(count)]


def lead_in_window(v_min: float, v_max: float, airspeed_min: float, airspeed_max: float, ratio: float, *,
                   course_ne=None, wind_ne=None, still_ratio: float | None = None) -> tuple[float, float]:
    """The lead-in ground speeds ``(v_lo, v_hi)`` (m/s) the start may plan with.

    The plan's band ``v_min..v_max`` met with what the airframe can fly along
    the lead-in's course: the wind triangle at ``airspeed_min`` and
    ``airspeed_max`` when the course, the wind (m/s toward east, north) and the
    still-air ratio are known, else the airspeeds times the measured
    ground/air ``ratio`` (a hold's average, blind to which way the lead-in
    points: a UAV planned at the top of that window into a headwind arrives
    late).  :data:`~mavplan.mission.leadins.LEAD_IN_AUTHORITY_M_S` is kept at each end; a window the
    wind closes shrinks to 0.5 m/s around its middle.
    """
    if course_ne is not None and wind_ne is not None and still_ratio:
        g_lo = wind_triangle_ground_speed(airspeed_min, course_ne, wind_ne, still_ratio)
        g_hi = wind_triangle_ground_speed(airspeed_max, course_ne, wind_ne, still_ratio)
    else:
        g_lo, g_hi = airspeed_min * ratio, airspeed_max * ratio
    return leadins.window(v_min, v_max, g_lo, g_hi)


@dataclass(frozen=True)
class HoldState:
    """One holding UAV as :func:`choose_start` sees it (the vehicle's own seconds, rad, m, m/s).

    ``airspeed_ref`` is the airspeed (command units) the profile was flown at;
    ``airspeed_lo..airspeed_hi`` the vehicle's and the plan's band, of which
    :data:`AUTHORITY_USED` is planned; ``v_lo..v_hi`` the lead-in ground speeds.
    """

    name: str
    profile: HoldProfile
    release_angle: float
    lead_in_m: float
    v_nominal: float
    v_lo: float
    v_hi: float
    airspeed_ref: float
    airspeed_lo: float
    airspeed_hi: float
    boot_at: Callable[[float], float]  # wall -> this vehicle's boot seconds
    rate: float  # vehicle seconds per wall second
    lead_in_airspeed: Callable[[float], float] | None = None  # lead-in ground speed m/s -> airspeed (command units)

    def band(self) -> tuple[float, float]:
        """The hold airspeeds the start plans with (:data:`AUTHORITY_USED` of each side of the band)."""
        a = self.airspeed_ref
        return (a - AUTHORITY_USED * max(0.0, a - self.airspeed_lo), a + AUTHORITY_USED * max(0.0, self.airspeed_hi - a))


@dataclass(frozen=True)
class StartChoice:
    """The chosen start: the wall instant and, per UAV on its own clock, its t0 and its release pass.

    ``release_boot``: when the UAV is to pass its release point (its pass moved
    by ``hold_shift_s``); ``release_angle``: that pass as an unwrapped angle of
    its :class:`HoldTracker`; ``circles``: hold circles from the choice to the
    pass; ``usage``: the largest fraction of the planned authority used.
    """

    wall: float
    t0_boot: dict[str, float]
    release_boot: dict[str, float]
    release_angle: dict[str, float]
    lead_in_speed: dict[str, float]
    hold_shift_s: dict[str, float]
    circles: dict[str, float]
    usage: float


def _positive_root(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
    """The root ``x >= 0`` of ``a x^2 + b x - c = 0`` for ``a, c >= 0``, without cancellation (``c / b`` when ``a`` is 0)."""
    root = np.sqrt(np.maximum(b * b + 4.0 * a * c, 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        x = np.where(b >= 0, 2.0 * c / (b + root), (root - b) / (2.0 * a))
    return np.nan_to_num(x, nan=0.0, posinf=0.0)


def _usage(h: HoldState, now_boot: float, t0: np.ndarray, p_k: float, margin_s: float, horizon_s: float):
    """(usage, hold shift s) of releasing ``h`` at pass ``p_k`` (moved) for t0 ``t0`` (array, its boot s).

    The pass may move by ``d`` (s): later by up to ``later`` (a slower hold), earlier by up to
    ``earlier``; what the move leaves of ``e``, the shift that would need no lead-in change, the
    lead-in makes up.  The hold's usage grows linearly in ``|d|`` and the lead-in's falls to 0 at
    ``d = e``, so the largest of the two is least where they cross: a quadratic in ``d``, solved in
    closed form (a pass moved later stays within ``horizon_s`` of now).  In closed form because
    the search runs beside busy telemetry threads, where each numpy call can wait a whole GIL
    switch interval: the bisection this replaced took 40 times as many calls and seconds of wall time.
    """
    a_lo, a_hi = h.band()
    a = h.airspeed_ref
    trim = max(0.0, p_k - now_boot - RESPONSE_TAU_S - FREEZE_S)
    # the pace at airspeed x: 1 - S + S x / a (S = SPEED_SENSITIVITY); the pass moves by trim (1 / pace - 1)
    slow = 1.0 - SPEED_SENSITIVITY * (1.0 - a_lo / a)
    fast = 1.0 + SPEED_SENSITIVITY * (a_hi / a - 1.0)
    later = min(trim * (1.0 / slow - 1.0) if slow > 0 else 0.0, max(0.0, now_boot + horizon_s - p_k))
    earlier = trim * (1.0 - 1.0 / fast)
    L, vn = h.lead_in_m, h.v_nominal
    below, above = max(vn - h.v_lo, 1e-9), max(h.v_hi - vn, 1e-9)
    e = (t0 - L / vn) - p_k
    lead_s = e + L / vn  # the lead-in's time if the pass does not move
    # e >= 0, d in [0, e]:  d / later = (vn - L / (lead_s - d)) / below
    #   <=>  below d^2 - (below lead_s + later vn) d + later vn e = 0, the smaller root
    # e < 0, x = -d in [0, -e]:  x / earlier = (L / (lead_s + x) - vn) / above
    #   <=>  above x^2 + (above lead_s + earlier vn) x - earlier (L - vn lead_s) = 0, the positive root
    b_late = below * lead_s + later * vn
    disc = np.maximum(b_late * b_late - 4.0 * below * later * vn * np.maximum(e, 0.0), 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        d_late = np.nan_to_num(2.0 * later * vn * np.maximum(e, 0.0) / (b_late + np.sqrt(disc)), nan=0.0)
    x_early = _positive_root(np.full_like(e, above), above * lead_s + earlier * vn, earlier * np.maximum(-vn * e, 0.0))
    d = np.where(e >= 0, np.minimum(d_late, e), -np.minimum(x_early, -e))
    with np.errstate(divide="ignore", invalid="ignore"):
        hold_u = np.where(d >= 0, d / later if later > 0 else np.where(d > 0, np.inf, 0.0),
                          -d / earlier if earlier > 0 else np.where(d < 0, np.inf, 0.0))
        tau = lead_s - d
        v = np.where(tau > 0, L / np.maximum(tau, 1e-9), np.inf)
        lead_u = np.where(v >= vn, (v - vn) / above, (vn - v) / below)
    u = np.maximum(np.nan_to_num(hold_u, nan=0.0, posinf=1e9), np.nan_to_num(lead_u, nan=1e9, posinf=1e9))
    # a pass the hold cannot move toward e is not used, even where the lead-in alone could absorb e: so a
    # pass in the next RESPONSE_TAU_S + FREEZE_S is never taken (as with the bisection this replaced)
    u = np.where(((e > 0) & (later <= 0)) | ((e < 0) & (earlier <= 0)), 1e9, u)
    u = np.where(p_k - now_boot >= margin_s, u, 1e9)
    return u, d


def choose_start(holds: list[HoldState], now_wall: float, *, max_circles: float = 3.0, margin_s: float = 3.0,
                 step_s: float = 0.1) -> StartChoice | None:
    """The start of the module docstring; None when no t0 keeps every UAV within the planned authority.

    Candidate t0 on a grid of ``step_s`` vehicle seconds; a UAV's release
    pass must come within ``max_circles`` of the fleet's longest circle from
    now and at least ``margin_s`` from now.  The smallest largest usage wins
    (the earliest instant within 0.05 of it), or the earliest instant at or
    below :data:`EASY_USAGE`, so an easy start is not delayed.
    """
    rate = max(h.rate for h in holds)
    p_max = max(h.profile.period_s for h in holds)
    horizon = max_circles * p_max
    lead_max = max(h.lead_in_m / h.v_lo for h in holds)
    lead_min = min(h.lead_in_m / h.v_hi for h in holds)
    n = int((horizon + lead_max - lead_min) / step_s) + 2
    walls = now_wall + (lead_min + margin_s + step_s * np.arange(n)) / rate
    worst = np.zeros(n)
    per: list[tuple[np.ndarray, np.ndarray, np.ndarray, list[tuple[float, float]]]] = []
    for h in holds:
        prof = h.profile
        now_boot = float(h.boot_at(now_wall))
        t0 = np.array([float(h.boot_at(w)) for w in (walls[0], walls[-1])])
        t0 = np.linspace(t0[0], t0[1], n)
        turn0 = prof.position(h.release_angle)
        best_u = np.full(n, np.inf)
        best_d = np.zeros(n)
        best_k = np.zeros(n, dtype=int)
        passes = []
        for k in range(int(max_circles) + 3):
            turn = turn0 + TWO_PI * k
            p_k = prof.end_boot_s + prof.time_to_turn(prof.end_angle, turn)
            if p_k - now_boot > horizon:
                break
            passes.append((p_k, prof.end_angle + prof.direction * turn))
            u, d = _usage(h, now_boot, t0, p_k, margin_s, horizon)
            better = u < best_u
            best_u, best_d, best_k = np.where(better, u, best_u), np.where(better, d, best_d), np.where(better, len(passes) - 1, best_k)
        if not passes:
            return None
        worst = np.maximum(worst, best_u)
        per.append((t0, best_d, best_k, passes))
    best = float(np.min(worst))
    if not best <= 1.0:
        return None
    # never past the planned authority: within 0.05 of a best of 0.97 would be 1.02 (n=5-6 equal holds did)
    i = int(np.argmax(worst <= min(1.0, max(best + 0.05, EASY_USAGE))))
    out: dict[str, dict[str, float]] = {key: {} for key in ("t0", "rel", "ang", "v", "d", "c")}
    for h, (t0, d, ks, passes) in zip(holds, per):
        p_k, angle = passes[int(ks[i])]
        rel = p_k + float(d[i])
        now_boot = float(h.boot_at(now_wall))
        out["t0"][h.name] = float(t0[i])
        out["rel"][h.name] = rel
        out["ang"][h.name] = angle
        out["v"][h.name] = h.lead_in_m / (float(t0[i]) - rel)
        out["d"][h.name] = float(d[i])
        out["c"][h.name] = (p_k - now_boot) / h.profile.period_s
    return StartChoice(wall=float(walls[i]), t0_boot=out["t0"], release_boot=out["rel"], release_angle=out["ang"],
                       lead_in_speed=out["v"], hold_shift_s=out["d"], circles=out["c"], usage=float(worst[i]))


def paces_apart(changes: dict[str, float | None], tolerance: float) -> bool:
    """Whether the vehicles' clocks are changing their paces *apart*: the largest less the smallest pace
    change (:meth:`~mavplan.fly.vehicle.BootClock.pace_change`; None, not known yet, is left out) is over
    ``tolerance``.  A change every clock shares (one machine's load on simulators alike: two PX4 SIH at
    factor 4 sped up and slowed together) moves no UAV against another, and :func:`followed_t0` leaves it
    out; a PX4 speeding up 20 % beside an ArduPlane that keeps its speed-up moves the start's instant
    seconds apart on their clocks."""
    known = [c for c in changes.values() if c is not None]
    return len(known) >= 2 and max(known) - min(known) > tolerance


def followed_t0(chosen: dict[str, float], now_at_wall: dict[str, float], rates: dict[str, float],
                heard: set[str] | None = None) -> dict[str, float]:
    """Each vehicle's t0 (its boot s) until the start, following only how the vehicles' clocks drift *apart*.

    ``chosen``: t0 as chosen, the boot time each vehicle's clock fit gave the
    start's wall instant then; ``now_at_wall``: what the fit gives that wall
    instant now; ``rates``: vehicle seconds per wall second.  A simulator's
    speed moves with the machine's load, so the wall instant drifts on every
    vehicle's clock; ``delta_u = (now_at_wall_u - chosen_u) / rate_u`` is that
    drift in wall seconds.  What the fleet shares (the mean drift) is left out:
    the UAVs fly their lead-ins on their own clocks, so a drift they share
    changes nothing between them, while following it moved t0 away from the
    lead-in the UAVs were flying (two PX4 SIH that sped up together from a
    loaded start: t0 followed the wall 49 s of vehicle time later and both
    passed q0 34 s early).  What differs between them (a PX4 beside an
    ArduPlane, each slowed by the load its own way) is followed, so the fleet
    still passes q0 at one wall instant.  One vehicle keeps its t0 as chosen.

    ``heard``: the vehicles whose clocks are measured now (default: all).  A
    vehicle out of contact keeps its t0 (its timer or applet releases it on
    its own clock) and its frozen clock fit says nothing of its pace: it
    counts as drifting with the fleet.  Counted as keeping its last pace, it
    moved the other PX4's t0 26.7 s later (both SIH sped up together, the
    heard one alone was seen to) and that UAV arrived 21.7 s late.
    """
    known = [n for n in chosen if heard is None or n in heard]
    drift = {n: (now_at_wall[n] - chosen[n]) / max(rates[n], 1e-9) for n in known}
    shared = sum(drift.values()) / len(drift) if drift else 0.0
    return {n: chosen[n] + (drift.get(n, shared) - shared) * rates[n] for n in chosen}


def silent_pace(last_rate: float, heard_rates: list[float]) -> float:
    """Vehicle seconds per wall second that a wait on a vehicle out of contact may count.

    Its clock fit stopped at its last report, so ``last_rate`` is its pace then.  A simulator's pace
    falls with the machine's load, and vehicles on one machine fall together: PX4 SIH at factor 3, its
    link silenced, ran 1.0-1.9 vehicle s per wall s while its fit still said 2.9, and a wait bounded
    in its seconds gave up 86 wall s in, before the vehicle had flown what it waited for (the heard
    SIH beside it showed the fall).  So the slowest heard vehicle's pace counts when it is lower: a
    bound never ends before the silent vehicle's own clock can have run it (it may end later).
    """
    return min([last_rate, *heard_rates])


class PhaseKeeper:
    """Hold airspeed commands that bring one UAV to its release pass at ``target_boot`` (vehicle s).

    Time-to-go guidance: with ``T`` the time left and ``T_ref`` the time the
    profile's pace needs for the angle left, and the pace at airspeed ``x``
    taken as ``1 - S + S x / a_ref`` (``S`` = ``sensitivity``), the airspeed
    must integrate to ``A = a_ref (T_ref - (1 - S) T) / S`` over ``T``; an airspeed that moves from ``a_now`` to ``a`` with time
    constant ``tau`` covers ``a T - (a - a_now) tau (1 - exp(-T / tau))`` in
    ``T``, which set to ``A`` gives ``a``, clipped to ``airspeed_lo..airspeed_hi``.  Sent
    when it changes by ``min_change`` (or every ``refresh_s``), never in the
    last ``freeze_s``.  Airspeeds in command units: a reported airspeed is
    scaled by ``airspeed_ref / reported_ref`` (the profile's mean report).

    With ``end_airspeed`` (the lead-in's airspeed), the last ``settle_s``
    before the release pass command it instead of freezing, so the UAV
    leaves its hold at about the lead-in's speed; the guidance before them
    plans for that: commanding ``a`` until ``T - settle_s`` and
    ``end_airspeed`` after covers ``a (T1 - L1) + a_now L1 + L2 (a (1 - e1)
    + a_now e1) + end (S - L2)`` (``T1 = T - S``, ``e1 = exp(-T1 / tau)``,
    ``L1 = tau (1 - e1)``, ``L2 = tau (1 - exp(-S / tau))``), set to ``A``.
    """

    def __init__(self, profile: HoldProfile, target_angle: float, target_boot: float, *, airspeed_ref: float,
                 airspeed_lo: float, airspeed_hi: float, reported_ref: float = math.nan, tau_s: float = RESPONSE_TAU_S,
                 freeze_s: float = FREEZE_S, min_change: float = 0.2, refresh_s: float = 2.0,
                 sensitivity: float = SPEED_SENSITIVITY, end_airspeed: float | None = None, settle_s: float = SETTLE_S):
        self.profile = profile
        self.target_angle = target_angle
        self.target_boot = target_boot
        self.airspeed_ref = airspeed_ref
        self.airspeed_lo, self.airspeed_hi = airspeed_lo, airspeed_hi
        self.scale = airspeed_ref / reported_ref if reported_ref > 0 and math.isfinite(reported_ref) else 1.0
        self.tau_s, self.freeze_s = tau_s, freeze_s
        self.sensitivity = sensitivity
        self.min_change, self.refresh_s = min_change, refresh_s
        self.end_airspeed = (None if end_airspeed is None or not math.isfinite(end_airspeed)
                             else float(np.clip(end_airspeed, airspeed_lo, airspeed_hi)))
        self.settle_s = settle_s if self.end_airspeed is not None else 0.0
        self.command: float | None = None
        self._sent: tuple[float, float] | None = None

    def angle_to_go(self, angle: float) -> float:
        """Angle (rad) still to turn to the release pass (negative once past it)."""
        return self.profile.direction * (self.target_angle - angle)

    def circles_to_go(self, angle: float) -> float:
        return self.angle_to_go(angle) / TWO_PI

    def time_to_go_ref(self, angle: float) -> float:
        """Seconds the profile's pace (at ``airspeed_ref``) needs from ``angle`` to the release pass."""
        return self.profile.time_to_turn(angle, self.angle_to_go(angle))

    def phase_gap_s(self, boot_s: float, angle: float) -> float:
        """How late (s, + late) the UAV would pass at ``airspeed_ref``: what the airspeed still has to make up."""
        return self.time_to_go_ref(angle) - (self.target_boot - boot_s)

    def _now(self, reported: float) -> float:
        return reported * self.scale if math.isfinite(reported) and reported > 0 else (self.command or self.airspeed_ref)

    def airspeed_for(self, boot_s: float, angle: float, reported: float) -> float:
        """The airspeed (command units) the guidance wants now (see the class docstring)."""
        T = self.target_boot - boot_s
        a_now = self._now(reported)
        if self.end_airspeed is not None and T <= self.settle_s:
            return self.end_airspeed
        if T <= 1e-3:
            return a_now
        S = self.sensitivity
        need = self.airspeed_ref * (self.time_to_go_ref(angle) - (1.0 - S) * T) / S
        settle, end = self.settle_s, (self.end_airspeed if self.end_airspeed is not None else 0.0)
        T1 = T - settle
        e1 = math.exp(-T1 / self.tau_s)
        lag1 = self.tau_s * (1.0 - e1)
        lag2 = self.tau_s * (1.0 - math.exp(-settle / self.tau_s))
        a = (need - a_now * (lag1 + lag2 * e1) - end * (settle - lag2)) / ((T1 - lag1) + lag2 * (1.0 - e1))
        return float(np.clip(a, self.airspeed_lo, self.airspeed_hi))

    def update(self, boot_s: float, angle: float, reported: float) -> float | None:
        """The airspeed to send now (m/s, rounded to 0.1), None: nothing to send (unchanged, or frozen)."""
        if self.end_airspeed is None and self.target_boot - boot_s <= self.freeze_s:
            return None
        cmd = round(self.airspeed_for(boot_s, angle, reported), 1)
        if self._sent is not None:
            last_t, last_v = self._sent
            if abs(cmd - last_v) < self.min_change and boot_s - last_t < self.refresh_s:
                return None
        self._sent = (boot_s, cmd)
        self.command = cmd
        return cmd

    def release_due(self, boot_s: float, angle: float, reported: float, lead_s: float) -> bool:
        """True when the release pass is less than ``lead_s`` (vehicle s) ahead at the present pace, or past."""
        togo = self.angle_to_go(angle)
        if togo <= 0:
            return True
        if togo > math.pi:
            return False
        t_go = self.time_to_go_ref(angle) * self.airspeed_ref / max(self._now(reported), 1.0)
        return t_go <= lead_s
