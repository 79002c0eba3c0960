"""Kinematic fixed-wing flight model of the mock vehicle, and the guidance laws that steer it.

This is a *kinematic* model, not a flight dynamics model: the aircraft is a
point mass whose

* airspeed follows the commanded airspeed with a first-order lag
  (``Airframe.airspeed_tau_s``), inside ``airspeed_min .. airspeed_max``;
* heading turns at the rate a coordinated turn gives, ``g tan(bank) / V``,
  with the bank following the guidance's demand (first-order lag
  ``bank_tau_s``) and bounded by ``bank_max_deg`` (the firmware's roll
  limit);
* climb rate follows the altitude demand, bounded by ``climb_max`` /
  ``sink_max`` (TECS limits);
* ground velocity is the horizontal air velocity plus the wind: a steady
  wind (``Wind``: speed, the direction it blows *from*, like ArduPilot's
  SIM_WIND_DIR) scaled linearly from 0 on the ground to full strength at
  ``full_above_m``, plus turbulence as a first-order Gauss-Markov gust of
  standard deviation ``turbulence`` m/s on each horizontal axis.

There are no forces, no stall, no sideslip, no pitch dynamics, no engine:
what it gets right is where the aircraft goes and how fast, within the
airframe's limits, which is what a mission-level ground station can see.
Lateral guidance is ArduPilot's L1 law (lateral acceleration
``2 V^2 sin(eta) / L1``) toward a point ``L1`` ahead on the leg, or onto a
circle for loiters.

Positions are local: metres north / east of home and height above home
(``up``).  ``LocalFrame`` converts to latitude / longitude with a
spherical-earth tangent plane about home, exact both ways, so a waypoint's
latitude / longitude comes back unchanged after a round trip through it.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

G = 9.80665  # m/s^2
EARTH_RADIUS_M = 6_378_137.0


def wrap_pi(angle: float) -> float:
    """``angle`` (rad) wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class LocalFrame:
    """Tangent plane about home (lat, lon in degrees, alt in m AMSL): north / east metres <-> degrees."""

    lat0: float
    lon0: float
    alt0: float

    def to_ne(self, lat: float, lon: float) -> tuple[float, float]:
        north = math.radians(lat - self.lat0) * EARTH_RADIUS_M
        east = math.radians(lon - self.lon0) * EARTH_RADIUS_M * math.cos(math.radians(self.lat0))
        return north, east

    def to_lat_lon(self, north: float, east: float) -> tuple[float, float]:
        lat = self.lat0 + math.degrees(north / EARTH_RADIUS_M)
        lon = self.lon0 + math.degrees(east / (EARTH_RADIUS_M * math.cos(math.radians(self.lat0))))
        return lat, lon


@dataclass(frozen=True)
class Airframe:
    """The limits the kinematic model flies inside (m/s, degrees, seconds)."""

    airspeed_min: float = 10.0
    airspeed_max: float = 30.0
    bank_max_deg: float = 65.0
    climb_max: float = 5.0
    sink_max: float = 5.0
    airspeed_tau_s: float = 4.0  # SITL's DO_CHANGE_SPEED steps settle in 7-20 s
    bank_tau_s: float = 0.6
    climb_tau_s: float = 1.5
    altitude_gain: float = 0.4  # 1/s: climb demand per metre of altitude error

    def __post_init__(self) -> None:
        if not 0 < self.airspeed_min <= self.airspeed_max:
            raise ValueError(f"airspeed limits {self.airspeed_min}..{self.airspeed_max}: expected 0 < min <= max")
        if not 0 < self.bank_max_deg < 90:
            raise ValueError(f"bank_max_deg = {self.bank_max_deg}: expected 0 < bank < 90")
        if self.climb_max <= 0 or self.sink_max <= 0:
            raise ValueError("climb_max and sink_max must be > 0 m/s")

    def max_turn_rate(self, airspeed: float) -> float:
        """rad/s at the bank limit (coordinated turn)."""
        return G * math.tan(math.radians(self.bank_max_deg)) / max(airspeed, 1.0)


@dataclass(frozen=True)
class Wind:
    """Steady wind ``speed`` m/s blowing *from* ``direction_deg`` (0 = from north), plus ``turbulence`` m/s (1 sigma)."""

    speed: float = 0.0
    direction_deg: float = 0.0
    turbulence: float = 0.0
    full_above_m: float = 60.0  # ArduPilot SIM_WIND_T_ALT: full strength above this height
    gust_time_s: float = 5.0  # correlation time of the turbulence

    def __post_init__(self) -> None:
        if self.speed < 0 or self.turbulence < 0:
            raise ValueError(f"wind speed {self.speed} / turbulence {self.turbulence}: expected >= 0 m/s")

    def velocity_ne(self, up: float) -> tuple[float, float]:
        """Mean wind velocity (north, east) m/s at height ``up`` above home."""
        scale = 1.0 if self.full_above_m <= 0 else min(1.0, max(0.0, up / self.full_above_m))
        to = math.radians(self.direction_deg) + math.pi  # it blows toward the opposite direction
        return self.speed * scale * math.cos(to), self.speed * scale * math.sin(to)


@dataclass
class FlightState:
    """The aircraft: local position (m), air-relative motion, and whether it is on the ground."""

    north: float = 0.0
    east: float = 0.0
    up: float = 0.0  # height above home, m
    airspeed: float = 0.0  # true airspeed, m/s
    heading: float = 0.0  # rad, clockwise from north (direction of the air velocity)
    climb: float = 0.0  # m/s
    bank: float = 0.0  # rad, positive = right wing down
    on_ground: bool = True
    gust_n: float = 0.0
    gust_e: float = 0.0
    turn_rate: float = 0.0  # rad/s, last step

    def ground_velocity(self, wind: Wind) -> tuple[float, float]:
        """(north, east) m/s over the ground: air velocity plus wind (none while on the ground)."""
        horizontal = math.sqrt(max(self.airspeed**2 - self.climb**2, 0.0))
        vn, ve = horizontal * math.cos(self.heading), horizontal * math.sin(self.heading)
        if self.on_ground:
            return vn, ve
        wn, we = wind.velocity_ne(self.up)
        return vn + wn + self.gust_n, ve + we + self.gust_e

    def groundspeed(self, wind: Wind) -> float:
        vn, ve = self.ground_velocity(wind)
        return math.hypot(vn, ve)

    def course(self, wind: Wind) -> float:
        """Direction of travel over the ground, rad clockwise from north."""
        vn, ve = self.ground_velocity(wind)
        return math.atan2(ve, vn) if (vn or ve) else self.heading


@dataclass(frozen=True)
class Demand:
    """What the guidance asks of the airframe for one step."""

    airspeed: float  # m/s
    lateral_accel: float = 0.0  # m/s^2, positive = turn right
    up: float | None = None  # target height above home (m); None: hold the climb at 0
    climb_limit: float | None = None  # m/s, overrides Airframe.climb_max (take-off)
    ground: bool = False  # stay on the ground (roll along the heading, no lift-off)


def step(state: FlightState, demand: Demand, airframe: Airframe, wind: Wind, dt: float,
         rng: random.Random | None = None) -> None:
    """Advance ``state`` by ``dt`` seconds (in place) under ``demand``."""
    # Airspeed: first-order lag toward the (bounded) demand; on the ground it may start from 0.
    target_v = demand.airspeed if demand.ground else min(max(demand.airspeed, airframe.airspeed_min), airframe.airspeed_max)
    state.airspeed += (target_v - state.airspeed) * min(1.0, dt / airframe.airspeed_tau_s)
    v = max(state.airspeed, 0.0)

    if state.on_ground:
        state.bank = state.turn_rate = state.climb = 0.0
        lift_off = not demand.ground and v >= airframe.airspeed_min and demand.up is not None and demand.up > state.up
        if not lift_off:
            vn, ve = state.ground_velocity(wind)
            state.north += vn * dt
            state.east += ve * dt
            return
        state.on_ground = False

    # Lateral: bank toward the demanded lateral acceleration, turn at g tan(bank) / V.
    bank_max = math.radians(airframe.bank_max_deg)
    bank_demand = max(-bank_max, min(bank_max, math.atan2(demand.lateral_accel, G)))
    state.bank += (bank_demand - state.bank) * min(1.0, dt / airframe.bank_tau_s)
    state.turn_rate = G * math.tan(state.bank) / max(v, 1.0)
    state.heading = (state.heading + state.turn_rate * dt) % (2.0 * math.pi)

    # Vertical: climb toward the altitude demand inside the climb / sink limits.
    climb_max = demand.climb_limit if demand.climb_limit is not None else airframe.climb_max
    climb_demand = 0.0 if demand.up is None else airframe.altitude_gain * (demand.up - state.up)
    climb_demand = max(-airframe.sink_max, min(climb_max, climb_demand, v * 0.9))
    state.climb += (climb_demand - state.climb) * min(1.0, dt / airframe.climb_tau_s)

    # Turbulence: first-order Gauss-Markov gusts, stationary standard deviation wind.turbulence.
    if wind.turbulence > 0 and rng is not None:
        a = math.exp(-dt / wind.gust_time_s)
        s = wind.turbulence * math.sqrt(1.0 - a * a)
        state.gust_n = a * state.gust_n + s * rng.gauss(0.0, 1.0)
        state.gust_e = a * state.gust_e + s * rng.gauss(0.0, 1.0)

    vn, ve = state.ground_velocity(wind)
    state.north += vn * dt
    state.east += ve * dt
    state.up += state.climb * dt
    if state.up <= 0.0 and state.climb <= 0.0:  # touch-down
        state.up, state.climb, state.bank, state.on_ground = 0.0, 0.0, 0.0, True
        state.gust_n = state.gust_e = 0.0


# --------------------------------------------------------------------------- guidance


@dataclass(frozen=True)
class LegTrack:
    """Where the aircraft is relative to a leg a -> b (metres)."""

    along: float  # distance along the leg from a (may exceed its length)
    length: float
    cross: float  # cross-track error, positive = right of the leg
    to_b: float  # straight-line distance to b
    bearing_b: float  # rad, bearing to b


def leg_track(n: float, e: float, a: tuple[float, float], b: tuple[float, float]) -> LegTrack:
    dn, de = b[0] - a[0], b[1] - a[1]
    length = math.hypot(dn, de)
    to_b = math.hypot(b[0] - n, b[1] - e)
    bearing_b = math.atan2(b[1] - e, b[0] - n)
    if length < 1e-6:
        return LegTrack(0.0, 0.0, 0.0, to_b, bearing_b)
    un, ue = dn / length, de / length
    rn, re = n - a[0], e - a[1]
    return LegTrack(rn * un + re * ue, length, rn * ue - re * un, to_b, bearing_b)


def l1_accel(v: float, velocity_bearing: float, target_bearing: float, distance: float) -> float:
    """L1 lateral acceleration (m/s^2) toward a point ``distance`` m away at ``target_bearing``."""
    eta = wrap_pi(target_bearing - velocity_bearing)
    if abs(eta) >= math.pi / 2:
        return math.copysign(1e3, eta)  # behind us: turn as hard as allowed
    return 2.0 * v * v * math.sin(eta) / max(distance, 1.0)


def leg_accel(n: float, e: float, a: tuple[float, float], b: tuple[float, float], v: float,
              course: float, l1: float) -> float:
    """Follow the line a -> b (and its extension beyond b): aim at the point ``l1`` m ahead on it."""
    track = leg_track(n, e, a, b)
    if track.length < 1e-6:
        return l1_accel(v, course, track.bearing_b, l1)
    un, ue = (b[0] - a[0]) / track.length, (b[1] - a[1]) / track.length
    foot = track.along
    ahead = math.sqrt(max(l1 * l1 - track.cross * track.cross, 0.0))
    tn, te = a[0] + un * (foot + ahead), a[1] + ue * (foot + ahead)
    return l1_accel(v, course, math.atan2(te - e, tn - n), max(math.hypot(tn - n, te - e), 1.0))


def loiter_accel(n: float, e: float, center: tuple[float, float], radius: float, clockwise: bool, v: float,
                 course: float, l1: float) -> float:
    """Join and hold a circle: centripetal acceleration plus an L1 correction onto the circle."""
    dn, de = n - center[0], e - center[1]
    d = math.hypot(dn, de)
    sign = 1.0 if clockwise else -1.0
    if d > radius + 2.0 * l1:  # far away: head for the tangent point that joins the circle's direction
        return l1_accel(v, course, math.atan2(-de, -dn) - sign * math.asin(min(1.0, radius / d)), l1)
    bearing_out = math.atan2(de, dn)
    desired = bearing_out + sign * (math.pi / 2 + math.atan((d - radius) / max(l1 * 0.5, 1.0)))
    centripetal = sign * v * v / max(radius, 1.0)
    eta = wrap_pi(desired - course)
    return centripetal + 2.0 * v * v * math.sin(max(-math.pi / 2, min(math.pi / 2, eta))) / max(l1, 1.0)
