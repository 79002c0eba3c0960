"""The wind a UAV meets in flight, against the wind its plan was made for.

A plan keeps its ground speeds inside the band the airframe flies in any
wind up to ``vehicle.wind_max`` (:func:`mavplan.scenario.speed_band`).  Its
*wind margin* is how much wind the planned band really leaves room for with
the vehicle's airspeed limits (AIRSPEED_MIN..MAX as read in preflight, within
the scenario's) and the still-air ground/air ratio ``r``:

    margin = min(v_min - r * airspeed_min, r * airspeed_max - v_max)   (m/s)

(at least ``wind_max`` when the plan was made with it; a plan without it has
whatever room its limits happen to leave).  A stronger wind means a tailwind
slot would need an airspeed below the minimum (the UAV runs early) or a
headwind slot one above the maximum (it falls behind): clock keeping cannot
hold the plan's clock there, and the operator is told.

The measured wind is the firmware's own estimate when it sends one
(ArduPilot WIND, PX4 WIND_COV), else this module's: the ground velocity
minus the air velocity ``r * airspeed`` along the reported heading.  Either
is averaged over ``window_s`` vehicle seconds (turbulence and gusts are not
what a plan's margin is for), and said once it is more than ``tolerance_m_s``
above the margin (the estimates' own error: a plan made for 6 m/s flown in a
6 m/s wind reads 6.2 now and then).  Units: m/s, degrees the wind comes FROM
(meteorological, 0 = from the north), vehicle seconds.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass


def wind_margin(v_min: float, v_max: float, airspeed_min: float, airspeed_max: float, ratio: float) -> float:
    """The strongest wind (m/s) from any direction in which every ground speed of ``v_min..v_max`` is flyable."""
    return min(v_min - ratio * airspeed_min, ratio * airspeed_max - v_max)


def from_deg(wind_e: float, wind_n: float) -> float:
    """The direction (deg, 0..360) a wind blowing *toward* (east, north) comes from."""
    return math.degrees(math.atan2(-wind_e, -wind_n)) % 360.0


@dataclass
class WindReading:
    """The averaged wind: speed m/s, direction it comes from (deg), and where it came from."""

    speed_m_s: float
    from_deg: float
    source: str  # "WIND" (ArduPilot), "WIND_COV" (PX4) or "estimate" (ground - air velocity)


class WindWatch:
    """Average the wind over ``window_s`` vehicle seconds and tell when it exceeds the plan's margin.

    The firmware's reports win over the estimate once one is heard (they see
    the autopilot's own airspeed calibration and sideslip); until then the
    estimate from position reports stands in.
    """

    def __init__(self, margin_m_s: float, wind_max_m_s: float, ratio: float, window_s: float = 20.0,
                 tolerance_m_s: float = 0.5):
        self.margin_m_s = margin_m_s
        self.tolerance_m_s = tolerance_m_s
        self.wind_max_m_s = wind_max_m_s
        self.ratio = ratio
        self.window_s = window_s
        self._firmware: deque[tuple[float, float, float]] = deque()  # boot s, east, north (m/s, toward)
        self._estimate: deque[tuple[float, float, float]] = deque()
        self.source: str | None = None
        self.strongest: WindReading | None = None  # the strongest average seen since :meth:`arm`
        self.exceeded_at_boot_s: float | None = None
        self._armed = False
        #: this module's own estimate (east, north m/s toward), averaged over a full-enough window; None before.
        #: Clock keeping uses it: it is made with the same still-air ratio the airspeed commands are.
        self.estimate_ne: tuple[float, float] | None = None

    def arm(self) -> None:
        """Start judging (from the hold on: the climb-out's wind at low height is not the plan's)."""
        self._armed = True

    @staticmethod
    def _add(buf: deque, boot_s: float, east: float, north: float, window_s: float) -> None:
        if buf and boot_s < buf[-1][0]:
            buf.clear()  # the vehicle's clock went back (a reboot): start again
        buf.append((boot_s, east, north))
        while buf and buf[0][0] < boot_s - window_s:
            buf.popleft()

    def add_firmware(self, boot_s: float, east: float, north: float, source: str) -> WindReading | None:
        """A firmware wind report (velocity the air moves *toward*, m/s); returns a new exceedance or None."""
        if not (math.isfinite(east) and math.isfinite(north)):
            return None
        self.source = source
        self._add(self._firmware, boot_s, east, north, self.window_s)
        return self._judge(boot_s)

    def add_position(self, boot_s: float, vel_east: float, vel_north: float, airspeed: float,
                     heading_deg: float | None) -> WindReading | None:
        """A position report: ground velocity (m/s), airspeed (m/s), heading (deg); returns a new exceedance or None."""
        if heading_deg is None or not (airspeed > 3.0 and math.isfinite(vel_east) and math.isfinite(vel_north)):
            return None
        h = math.radians(heading_deg)
        air = self.ratio * airspeed
        self._add(self._estimate, boot_s, vel_east - air * math.sin(h), vel_north - air * math.cos(h), self.window_s)
        buf = self._estimate
        if buf[-1][0] - buf[0][0] >= 0.5 * self.window_s:
            n = len(buf)
            self.estimate_ne = (sum(x[1] for x in buf) / n, sum(x[2] for x in buf) / n)
        return self._judge(boot_s) if self.source is None else None

    def current(self) -> WindReading | None:
        """The average over the window (the firmware's when heard, else the estimate); None before any."""
        buf, source = (self._firmware, self.source) if self._firmware else (self._estimate, "estimate")
        if not buf or source is None:
            return None
        n = len(buf)
        e = sum(x[1] for x in buf) / n
        north = sum(x[2] for x in buf) / n
        return WindReading(math.hypot(e, north), from_deg(e, north), source)

    def _judge(self, boot_s: float) -> WindReading | None:
        buf = self._firmware if self._firmware else self._estimate
        if not self._armed or buf[-1][0] - buf[0][0] < 0.5 * self.window_s:
            return None  # a full-enough window only
        now = self.current()
        if now is None:
            return None
        if self.strongest is None or now.speed_m_s > self.strongest.speed_m_s:
            self.strongest = now
        if self.exceeded_at_boot_s is None and self.is_beyond(now):
            self.exceeded_at_boot_s = boot_s
            return now
        return None

    def is_beyond(self, reading: WindReading) -> bool:
        """True when ``reading`` is stronger than the margin (by more than the tolerance)."""
        return reading.speed_m_s > self.margin_m_s + self.tolerance_m_s

    @property
    def exceeded(self) -> bool:
        return self.exceeded_at_boot_s is not None

    def to_json(self) -> dict:
        """For flight.json: the margin, the strongest average wind, and whether (when) it exceeded the margin."""
        s = self.strongest
        return {
            "margin_m_s": round(self.margin_m_s, 2),
            "plan_wind_max_m_s": self.wind_max_m_s,
            "source": s.source if s else self.source,
            "strongest_m_s": None if s is None else round(s.speed_m_s, 2),
            "strongest_from_deg": None if s is None else round(s.from_deg, 1),
            "exceeded": self.exceeded,
            "exceeded_at_boot_s": self.exceeded_at_boot_s,
        }
