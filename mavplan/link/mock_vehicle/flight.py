"""Kinematic fixed-wing flight model of the mock vehicle, and the guidance laws that steer it.

This is a *kinematic* model, not a flight dynamics model: the aircraft is a
point mass whose

* airspeed follows the commanded airspeed with a first-order lag
  (``Airframe.airspeed_tau_s``), inside ``airspeed_min .. airspeed_max``;
* heading turns at ``turn_response * g tan(bank) / V`` (a coordinated turn
  when ``turn_response`` is 1; ArduPlane SITL's plane turns at 0.75 of it,
  measured), with the bank following the guidance's demand (first-order lag
  ``bank_tau_s``) and bounded by ``bank_max_deg`` (the firmware's roll
  limit);
* the airspeeds the guidance commands are equivalent airspeeds (EAS, what
  the firmware's AIRSPEED_* parameters and VFR_HUD mean); the aircraft flies
  the true airspeed ``tas_per_eas`` times that (``isa_eas2tas`` of the
  altitude, and for ArduPlane SITL a measured factor of its airspeed model);
* climb rate follows the altitude demand, bounded by ``climb_max`` /
  ``sink_max`` (TECS limits; a demand may bound it tighter, as PX4's TECS
  does in AUTO with FW_T_CLMB_R_SP / FW_T_SINK_R_SP);
* ground velocity is the horizontal air velocity plus the wind: a steady
  wind (``Wind``: speed, the direction it blows *from*, like ArduPilot's
  SIM_WIND_DIR) scaled linearly from 0 on the ground to full strength at
  ``full_above_m``, plus turbulence as ArduPilot's SITL makes it: a gust of
  rms ``turbulence`` m/s (horizontal), first-order Gauss-Markov with a
  correlation time of 0.042 s (SITL filters it with 0.98 per 1200 Hz physics
  tick and draws its direction afresh every tick), so it shakes the aircraft
  but, averaged over a circle, neither slows nor speeds it.

There are no forces, no stall, no sideslip, no pitch dynamics, no engine:
what it gets right is where the aircraft goes and how fast, within the
airframe's limits, which is what a mission-level ground station can see.
Lateral guidance: for ArduPilot a port of its L1 controller
(``L1Controller``: legs, loiters with the capture / circle switch, L1 from
NAVL1_PERIOD and NAVL1_DAMPING); for PX4 the simpler L1 law ``2 V^2
sin(eta) / L1`` toward a point ``L1`` ahead on the leg (``leg_accel``), or
onto a circle (``loiter_accel``).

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


def isa_eas2tas(alt_amsl_m: float) -> float:
    """True / equivalent airspeed in the standard atmosphere at ``alt_amsl_m``: sqrt(rho0 / rho).

    ISA troposphere: T = 288.15 - 0.0065 h K, p = p0 (T / T0)^5.2559, so rho / rho0 = (T / T0)^4.2559.
    1.034 at 704 m (ArduPlane SITL's 120 m holds above its 584 m home).
    """
    ratio = max(1.0 - 2.25577e-5 * min(max(alt_amsl_m, -500.0), 11000.0), 0.1)
    return math.sqrt(1.0 / ratio**4.2559)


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
    turn_response: float = 1.0  # lateral acceleration flown / g tan(bank)
    tas_per_eas: float = 1.0  # true airspeed flown per equivalent airspeed commanded

    def __post_init__(self) -> None:
        if not 0 < self.airspeed_min <= self.airspeed_max:
            raise ValueError(f"airspeed limits {self.airspeed_min}..{self.airspeed_max}: expected 0 < min <= max")
        if not 0 < self.bank_max_deg < 90:
            raise ValueError(f"bank_max_deg = {self.bank_max_deg}: expected 0 < bank < 90")
        if self.climb_max <= 0 or self.sink_max <= 0:
            raise ValueError("climb_max and sink_max must be > 0 m/s")
        if not 0 < self.turn_response <= 1.5 or not 0.5 <= self.tas_per_eas <= 2.0:
            raise ValueError(f"turn_response {self.turn_response} / tas_per_eas {self.tas_per_eas}: expected 0..1.5 / 0.5..2")

    def max_turn_rate(self, airspeed: float) -> float:
        """rad/s at the bank limit, ``airspeed`` the true airspeed m/s."""
        return self.turn_response * G * math.tan(math.radians(self.bank_max_deg)) / max(airspeed, 1.0)


@dataclass(frozen=True)
class Wind:
    """Steady wind ``speed`` m/s blowing *from* ``direction_deg`` (0 = from north), plus ``turbulence`` m/s (1 sigma)."""

    speed: float = 0.0
    direction_deg: float = 0.0
    turbulence: float = 0.0
    full_above_m: float = 60.0  # ArduPilot SIM_WIND_T_ALT: full strength above this height
    gust_time_s: float = 0.042  # correlation time of the turbulence (SITL: 50 ticks of 1200 Hz)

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
    airspeed: float = 0.0  # true airspeed, m/s (the EAS reported is airspeed / Airframe.tas_per_eas)
    heading: float = 0.0  # rad, clockwise from north (direction of the air velocity)
    climb: float = 0.0  # m/s
    bank: float = 0.0  # rad, positive = right wing down
    bank_demand: float = 0.0  # rad, the guidance's demanded bank (NAV_CONTROLLER_OUTPUT nav_roll)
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

    airspeed: float  # m/s, equivalent airspeed (flown as Airframe.tas_per_eas times it)
    lateral_accel: float = 0.0  # m/s^2, positive = turn right
    up: float | None = None  # target height above home (m); None: hold the climb at 0
    climb_limit: float | None = None  # m/s, overrides Airframe.climb_max (take-off; PX4 AUTO: FW_T_CLMB_R_SP)
    sink_limit: float | None = None  # m/s, overrides Airframe.sink_max (PX4 AUTO: FW_T_SINK_R_SP)
    ground: bool = False  # stay on the ground (roll along the heading, no lift-off)


def step(state: FlightState, demand: Demand, airframe: Airframe, wind: Wind, dt: float,
         rng: random.Random | None = None) -> None:
    """Advance ``state`` by ``dt`` seconds (in place) under ``demand``."""
    # Airspeed: first-order lag toward the (bounded) demand; on the ground it may start from 0.
    k_tas = airframe.tas_per_eas
    target_v = demand.airspeed if demand.ground else min(max(demand.airspeed, airframe.airspeed_min), airframe.airspeed_max)
    state.airspeed += (target_v * k_tas - state.airspeed) * min(1.0, dt / airframe.airspeed_tau_s)
    v = max(state.airspeed, 0.0)

    if state.on_ground:
        state.bank = state.bank_demand = state.turn_rate = state.climb = 0.0
        lift_off = (not demand.ground and v >= airframe.airspeed_min * k_tas - 1e-9 and demand.up is not None
                    and demand.up > state.up)
        if not lift_off:
            vn, ve = state.ground_velocity(wind)
            state.north += vn * dt
            state.east += ve * dt
            return
        state.on_ground = False

    # Lateral: bank toward the demanded lateral acceleration, turn at turn_response g tan(bank) / V.
    bank_max = math.radians(airframe.bank_max_deg)
    state.bank_demand = max(-bank_max, min(bank_max, math.atan2(demand.lateral_accel, G)))
    state.bank += (state.bank_demand - state.bank) * min(1.0, dt / airframe.bank_tau_s)
    state.turn_rate = airframe.turn_response * G * math.tan(state.bank) / max(v, 1.0)
    state.heading = (state.heading + state.turn_rate * dt) % (2.0 * math.pi)

    # Vertical: climb toward the altitude demand inside the climb / sink limits.
    climb_max = demand.climb_limit if demand.climb_limit is not None else airframe.climb_max
    climb_demand = 0.0 if demand.up is None else airframe.altitude_gain * (demand.up - state.up)
    sink_max = demand.sink_limit if demand.sink_limit is not None else airframe.sink_max
    climb_demand = max(-sink_max, min(climb_max, climb_demand, v * 0.9))
    state.climb += (climb_demand - state.climb) * min(1.0, dt / airframe.climb_tau_s)

    # Turbulence: first-order Gauss-Markov gusts, stationary rms wind.turbulence (turbulence / sqrt 2 per axis).
    if wind.turbulence > 0 and rng is not None:
        a = math.exp(-dt / max(wind.gust_time_s, 1e-6))
        s = wind.turbulence / math.sqrt(2.0) * math.sqrt(1.0 - a * a)
        state.gust_n = a * state.gust_n + s * rng.gauss(0.0, 1.0)
        state.gust_e = a * state.gust_e + s * rng.gauss(0.0, 1.0)

    vn, ve = state.ground_velocity(wind)
    state.north += vn * dt
    state.east += ve * dt
    state.up += state.climb * dt
    if state.up <= 0.0 and state.climb <= 0.0:  # touch-down
        state.up, state.climb, state.bank, state.bank_demand, state.on_ground = 0.0, 0.0, 0.0, 0.0, True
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


# --------------------------------------------------------------------------- ArduPlane's L1 controller


def _cross(a: tuple[float, float], b: tuple[float, float]) -> float:
    """2-D cross product a x b with (north, east) components (ArduPilot's Vector2f ``%``)."""
    return a[0] * b[1] - a[1] * b[0]


@dataclass
class L1Controller:
    """ArduPilot's L1 lateral guidance (libraries/AP_L1_Control, update_waypoint / update_loiter), in our words.

    ``period_s`` / ``damping`` are NAVL1_PERIOD / NAVL1_DAMPING, ``xtrack_i_gain`` NAVL1_XTRACK_I.
    Inputs are the aircraft's position and *ground* velocity (north, east; m and m/s), as the
    firmware takes them from its EKF; the output is the lateral acceleration demand, m/s^2,
    positive = turn right.  The controller keeps the firmware's two pieces of state: the last
    bearing error (its "indecision" guard) and the cross-track integrator.

    * L1 distance ``damping * period * V / pi`` with V the ground speed.
    * Legs: aim at the point L1 ahead on the line a -> b, the approach angle limited to 45 deg
      (``asin(0.7071)``); behind a (beyond 135 deg from the leg, further than L1): fly to a;
      3 s past b: fly to b.  Demand ``4 damping^2 V^2 / L1 sin(Nu)``, ``Nu`` limited to +-90 deg.
    * Loiters: a 'capture' demand (the L1 law toward the centre) and a 'circle' demand
      (centripetal ``V_t^2 / (radius + error)`` plus a PD law on the radial error with
      ``Kx = (2 pi / period)^2``, ``Kv = 2 damping 2 pi / period``); the capture demand is
      used only outside the circle and while it turns less toward the circle than the circle
      demand does, so the switch is seamless.  The radius is scaled by ``eas2tas^2``
      (NAVL1_LIM_BANK 0: "scale the loiter radius directly").
    """

    period_s: float = 15.0
    damping: float = 0.75
    xtrack_i_gain: float = 0.02
    last_nu: float = 0.0
    xtrack_i: float = 0.0
    on_circle: bool = False  # the last loiter demand was the 'circle' one (the firmware's reached_loiter_target)

    def l1_distance(self, groundspeed: float) -> float:
        return self.damping * self.period_s * groundspeed / math.pi

    def _k_l1(self) -> float:
        return 4.0 * self.damping * self.damping

    def _prevent_indecision(self, nu: float, velocity: tuple[float, float], target_bearing: float,
                            heading: float) -> float:
        limit = 0.9 * math.pi
        if (abs(nu) > limit and abs(self.last_nu) > limit and abs(wrap_pi(target_bearing - heading)) > math.radians(120)
                and nu * self.last_nu < 0.0):
            return self.last_nu
        return nu

    def waypoint(self, pos: tuple[float, float], velocity: tuple[float, float], a: tuple[float, float],
                 b: tuple[float, float], heading: float, dt: float) -> float:
        """Follow the leg a -> b: lateral acceleration demand, m/s^2 (positive right)."""
        v = math.hypot(*velocity)
        if v < 0.1:
            v = 0.1
            velocity = (v * math.cos(heading), v * math.sin(heading))
        l1 = self.l1_distance(v)
        ab = (b[0] - a[0], b[1] - a[1])
        ab_len = math.hypot(*ab)
        if ab_len < 1e-6:
            ab = (b[0] - pos[0], b[1] - pos[1])
            if math.hypot(*ab) < 1e-6:
                ab = (math.cos(heading), math.sin(heading))
        norm = math.hypot(*ab)
        ab = (ab[0] / norm, ab[1] / norm)
        a_air = (pos[0] - a[0], pos[1] - a[1])
        a_dist = math.hypot(*a_air)
        along = a_air[0] * ab[0] + a_air[1] * ab[1]
        target_bearing = math.atan2(b[1] - pos[1], b[0] - pos[0])
        if a_dist > l1 and along / max(a_dist, 1.0) < -0.7071:
            unit = (-a_air[0] / a_dist, -a_air[1] / a_dist)  # toward a
            nu = math.atan2(_cross(velocity, unit), velocity[0] * unit[0] + velocity[1] * unit[1])
        elif along > ab_len + 3.0 * v:
            b_air = (pos[0] - b[0], pos[1] - b[1])
            d = max(math.hypot(*b_air), 1e-6)
            unit = (-b_air[0] / d, -b_air[1] / d)  # toward b
            nu = math.atan2(_cross(velocity, unit), velocity[0] * unit[0] + velocity[1] * unit[1])
        else:
            nu2 = math.atan2(_cross(velocity, ab), velocity[0] * ab[0] + velocity[1] * ab[1])
            cross_track = _cross(a_air, ab)
            nu1 = math.asin(max(-0.7071, min(0.7071, cross_track / max(l1, 0.1))))
            if self.xtrack_i_gain <= 0:
                self.xtrack_i = 0.0
            elif abs(nu1) < math.radians(5):
                self.xtrack_i = max(-0.1, min(0.1, self.xtrack_i + nu1 * self.xtrack_i_gain * min(dt, 0.1)))
            nu = nu1 + self.xtrack_i + nu2
        nu = self._prevent_indecision(nu, velocity, target_bearing, heading)
        self.last_nu = nu
        nu = max(-math.pi / 2, min(math.pi / 2, nu))
        self.on_circle = False
        return self._k_l1() * v * v / l1 * math.sin(nu)

    def loiter(self, pos: tuple[float, float], velocity: tuple[float, float], center: tuple[float, float],
               radius: float, clockwise: bool, heading: float, eas2tas: float = 1.0) -> float:
        """Join and hold the circle: lateral acceleration demand, m/s^2 (positive right)."""
        radius = radius * eas2tas * eas2tas
        direction = 1.0 if clockwise else -1.0
        omega = 2.0 * math.pi / self.period_s
        kx, kv = omega * omega, 2.0 * self.damping * omega
        v = max(math.hypot(*velocity), 1.0)
        l1 = self.l1_distance(v)
        rel = (pos[0] - center[0], pos[1] - center[1])
        d = math.hypot(*rel)
        if d > 0.1:
            unit = (rel[0] / d, rel[1] / d)
        elif math.hypot(*velocity) >= 0.1:
            s = math.hypot(*velocity)
            unit = (velocity[0] / s, velocity[1] / s)
        else:
            unit = (math.cos(heading), math.sin(heading))
        xtrack_vel_cap = _cross(unit, velocity)  # across the radial line
        ltrack_vel_cap = -(velocity[0] * unit[0] + velocity[1] * unit[1])  # inbound along it
        nu = math.atan2(xtrack_vel_cap, ltrack_vel_cap)
        nu = self._prevent_indecision(nu, velocity, math.atan2(-rel[1], -rel[0]), heading)
        self.last_nu = nu
        nu = max(-math.pi / 2, min(math.pi / 2, nu))
        capture = self._k_l1() * v * v / l1 * math.sin(nu)
        error = d - radius
        pd = error * kx - ltrack_vel_cap * kv
        tangent = xtrack_vel_cap * direction
        if ltrack_vel_cap < 0.0 and tangent < 0.0:
            pd = max(pd, 0.0)
        centripetal = tangent * tangent / max(0.5 * radius, radius + error)
        circle = direction * (pd + centripetal)
        if error > 0.0 and direction * capture < direction * circle:
            self.on_circle = False
            return capture
        self.on_circle = True
        return circle
