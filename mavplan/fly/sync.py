"""Synchronized start: every UAV passes its start point q_u[0] at the same instant t0.

Each UAV waits on its hold circle (a clockwise NAV_LOITER_UNLIM).  Its
*release point* is the circle point whose tangent runs along the lead-in
course; released there, it flies one straight line: release -> lead-in start
A -> q0, a distance ``D_u`` (m) measured from where it actually flies the
circle.  It passes its release point once per circle, at times predicted from
its measured angular rate (:class:`HoldTracker`, the vehicle's own seconds,
so wind and the firmware's actual loiter radius are in it).

The start instant is a wall instant ``W0`` (each vehicle's boot time at ``W0``
is its own ``t0``; :class:`~mavplan.fly.vehicle.BootClock` converts).  A UAV
released at its pass ``t_k`` must fly ``D_u`` in ``t0 - t_k`` seconds, i.e. at
an average ground speed inside ``[v_lo, v_hi]`` (the plan's and the vehicle's
limits).  :func:`choose_start` picks the earliest ``W0`` at which every UAV has
such a pass, preferring lead-in speeds near the plan's (the nominal speed);
each UAV is then released at its *latest* feasible pass, so it flies as close
to the nominal lead-in speed as it can, and the clock keeper trims its
airspeed on the lead-in (:mod:`mavplan.fly.clock`) to arrive at t0.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from dataclasses import dataclass

import numpy as np


def angle_of(p, centre) -> float:
    """Angle (rad, counter-clockwise from east) of ``p`` around ``centre`` (horizontal)."""
    d = np.asarray(p, dtype=float)[:2] - np.asarray(centre, dtype=float)[:2]
    return math.atan2(float(d[1]), float(d[0]))


class HoldTracker:
    """Angular rate (rad/s, negative clockwise) and radius of a vehicle on its hold circle.

    The rate is the unwrapped angle's change over the last ``window_s``
    vehicle seconds (a whole circle averages the wind out).  Thread-safe: the
    vehicle's pilot adds samples while the fleet reads the passes.
    """

    def __init__(self, centre, window_s: float = 40.0):
        self.centre = np.asarray(centre, dtype=float)
        self.window_s = window_s
        self._samples: deque[tuple[float, float, float]] = deque()  # boot s, unwrapped angle, radius
        self._unwrap = 0.0
        self._last: float | None = None
        self._lock = threading.RLock()

    def add(self, boot_s: float, p) -> None:
        with self._lock:
            self._add(boot_s, p)

    def _add(self, boot_s: float, p) -> None:
        a = angle_of(p, self.centre)
        if self._last is not None:
            da = (a - self._last + math.pi) % (2 * math.pi) - math.pi
            self._unwrap += da
        else:
            self._unwrap = a
        self._last = a
        r = float(np.linalg.norm(np.asarray(p, dtype=float)[:2] - self.centre[:2]))
        self._samples.append((boot_s, self._unwrap, r))
        while self._samples and self._samples[0][0] < boot_s - self.window_s:
            self._samples.popleft()

    @property
    def span_s(self) -> float:
        with self._lock:
            return self._samples[-1][0] - self._samples[0][0] if len(self._samples) > 1 else 0.0

    @property
    def omega(self) -> float:
        with self._lock:
            if len(self._samples) < 2 or self._samples[-1][0] <= self._samples[0][0]:
                return 0.0
            (t0, a0, _), (t1, a1, _) = self._samples[0], self._samples[-1]
            return (a1 - a0) / (t1 - t0)

    @property
    def radius(self) -> float:
        with self._lock:
            return float(np.mean([s[2] for s in self._samples])) if self._samples else math.nan

    def _time_of(self, unwrapped: float) -> float | None:
        """When the vehicle was at ``unwrapped`` angle (interpolated), None if outside the history."""
        t = np.array([s[0] for s in self._samples])
        a = np.array([s[1] for s in self._samples])
        if self.omega < 0:
            a, t = -a, t
            unwrapped = -unwrapped
        if not a[0] <= unwrapped <= a[-1]:
            return None
        return float(np.interp(unwrapped, a, t))

    def passes(self, release_angle: float, count: int = 6) -> list[float]:
        """Boot times (s) of the next ``count`` passes of ``release_angle``, from the last sample.

        With a whole circle of history, the next pass is one measured circle
        period after the vehicle was last at that angle: exact in a steady
        wind, where the angular rate varies around the circle.  Otherwise the
        mean angular rate extrapolates.
        """
        with self._lock:
            return self._passes(release_angle, count)

    def _passes(self, release_angle: float, count: int) -> list[float]:
        if not self._samples or self.omega == 0:
            return []
        t, a = self._samples[-1][0], self._samples[-1][1]
        w = self.omega
        sign = 1.0 if w > 0 else -1.0
        # angle still to turn (in the direction of flight) to reach the release angle
        delta = ((release_angle - a) * sign) % (2 * math.pi)
        period = 2 * math.pi / abs(w)
        first = t + delta / abs(w)
        t_circle = self._time_of(a - sign * 2 * math.pi)
        t_before = self._time_of(a + sign * delta - sign * 2 * math.pi)
        if t_circle is not None and t_before is not None:
            period = t - t_circle
            first = t_before + period
        return [first + k * period for k in range(count)]


@dataclass(frozen=True)
class Candidate:
    """What :func:`choose_start` needs from one UAV (boot seconds of that vehicle, m, m/s)."""

    name: str
    passes_boot_s: list[float]  # next passes of its release point
    lead_in_m: float  # D_u: release point -> q0 as flown
    v_nominal: float  # the plan's lead-in ground speed
    v_lo: float
    v_hi: float
    boot_at_wall: object  # callable: wall -> this vehicle's boot seconds
    rate: float  # vehicle seconds per wall second


@dataclass(frozen=True)
class StartChoice:
    """The chosen start: wall instant, each UAV's t0 on its own clock, its release pass and lead-in speed."""

    wall: float
    t0_boot: dict[str, float]
    release_boot: dict[str, float]
    lead_in_speed: dict[str, float]


def choose_start(cands: list[Candidate], now_wall: float, *, margin_s: float = 2.0, step_s: float = 0.1,
                 span_s: float = 120.0) -> StartChoice | None:
    """The earliest start feasible for all (see the module docstring); None if none within ``span_s``.

    Times on a grid of ``step_s`` vehicle seconds from ``now + margin_s``.  At
    each candidate instant every UAV takes its latest pass that leaves at
    least ``D / v_hi`` to t0; the instant is feasible when that lead-in speed is
    ``>= v_lo`` for everyone.  Among the feasible instants of the first
    ``span`` after the earliest one, the one with the smallest worst relative
    departure from the nominal speeds wins (ties: earliest).
    """
    rate = max(c.rate for c in cands)
    best: tuple[float, float, dict, dict, dict] | None = None
    first_feasible: float | None = None
    steps = int(span_s / step_s)
    for i in range(steps):
        w = now_wall + (margin_s + i * step_s) / rate
        t0s, rel, speeds, cost = {}, {}, {}, 0.0
        ok = True
        for c in cands:
            t0 = float(c.boot_at_wall(w))  # type: ignore[operator]
            now_boot = float(c.boot_at_wall(now_wall))  # type: ignore[operator]
            usable = [t for t in c.passes_boot_s if t >= now_boot + margin_s and t0 - t >= c.lead_in_m / c.v_hi]
            if not usable:
                ok = False
                break
            t_pass = max(usable)
            v = c.lead_in_m / (t0 - t_pass)
            if v < c.v_lo:
                ok = False
                break
            t0s[c.name], rel[c.name], speeds[c.name] = t0, t_pass, v
            cost = max(cost, abs(v - c.v_nominal) / c.v_nominal)
        if not ok:
            continue
        if first_feasible is None:
            first_feasible = w
        if best is None or cost < best[1] - 1e-9:
            best = (w, cost, t0s, rel, speeds)
        period_guess = 40.0
        if (w - first_feasible) * rate > period_guess:
            break
    if best is None:
        return None
    return StartChoice(wall=best[0], t0_boot=best[2], release_boot=best[3], lead_in_speed=best[4])
