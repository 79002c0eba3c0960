"""Clock keeping: airspeed commands that keep a UAV where the plan is *when* the plan is there.

At every position report (>= 2 Hz of the vehicle's time) the keeper compares
the UAV's progress with the plan on the plan's clock ``t`` (vehicle seconds
since its own t0):

* along-track error ``e = s_plan(t) - s_uav`` (m, positive: behind), with
  ``s`` the arc length along the planned trajectory (:meth:`UavPlan.locate`).
  Before t0 (the lead-in) a virtual plan runs along the lead-in line from
  the release to q0 (:meth:`ClockKeeper.set_lead_in`: a constant speed, then
  a ramp to the first slot's speed), so the same law brings the UAV to q0 at
  t0 and at the plan's speed;
* wanted ground speed ``v = v_plan(t + lead_s) + (e + int e dt / integral_s) / tau_s``:
  the plan's speed a little ahead (DO_CHANGE_SPEED takes seconds to settle)
  plus a proportional correction with time constant ``tau_s`` and a slow
  integral one (an airframe that does not quite reach its commanded airspeed
  would otherwise stay behind), clipped to ``v_min..v_max`` (the plan's range
  with a margin to catch up, set by the caller); the integral stops while a
  limit holds the command;
* with ``smooth_s`` > 0 (``mavplan fly`` on ArduPlane; the firmware adapter's
  ``speed_change_m_s2``) the plan the keeper
  follows is the planned arc length averaged over a window of ``smooth_s``
  seconds centred on ``t`` (:meth:`ClockKeeper.reference`), and its speed
  the planned speed averaged over the same window: a step of the plan's speed
  by ``dv`` becomes a ramp over ``smooth_s`` seconds that starts half of it
  early and ends half of it late, which an airframe that changes its speed at
  only ``a`` m/s^2 follows when ``smooth_s >= dv / a`` (ArduPlane SITL: about
  0.8 m/s^2 either way).  The ramp leaves at most ``dv smooth_s / 8``
  metres from the plan at the step and none once past it (the same arc
  length); following the step itself, the airframe overshot by several times
  that.  ``e`` and ``v_plan`` above are then taken against this averaged plan;
  the window shrinks to fit inside [0, T] (exactly the plan at t0 and T);
* airspeed from the wind triangle when the wind is known (``wind_ne``, the
  flight's average over 20 s, :mod:`mavplan.fly.wind`): the air must move
  the UAV at ``|v d - w|`` with ``d`` the planned course a moment ahead and
  ``w`` the wind, in the vehicle's still-air ground units, so the command is
  ``|v d - w| / r0`` with ``r0`` the still-air ground/air ratio
  (``vehicle.groundspeed_ratio``).  On a loiter in wind the tailwind and
  headwind parts follow the course around the circle instead of lagging it.
  Without a wind (or ``r0``): ``v / r`` with ``r`` the ground/air speed
  ratio *measured in flight*: an exponential average (time constant
  ``ratio_tau_s``) of ground speed / airspeed over the last seconds, so wind
  along the track and the airframe's (or simulator's) airspeed calibration
  are both in it.  It starts from what was measured on the hold circle,
  never from an assumption;
* clipped to the vehicle's AIRSPEED_MIN..MAX (and the scenario's airspeed
  limits), rounded to 0.1 m/s, and sent when it changes by ``min_change`` or
  every ``refresh_s`` (a mission DO_CHANGE_SPEED item may have overridden it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mavplan.fly.plan import UavPlan

#: With ``end_feedforward``: the latest plan time (s before T) the feed-forward reads; the averaged plan's
#: speed there is still the last slot's (its window, at most 1.5 s, stays inside a slot of 2 s or more).
END_FEEDFORWARD_S = 0.5


@dataclass
class ClockState:
    """The keeper's latest view (for the live table and the record)."""

    t_plan: float = math.nan
    along_error_m: float = math.nan  # + behind
    clock_error_m: float = math.nan  # distance to the plan's position at t
    clock_error_s: float = math.nan
    cross_track_m: float = math.nan
    ratio: float = math.nan
    wanted_ground: float = math.nan
    airspeed_cmd: float | None = None


class RatioEstimator:
    """Exponential average of ground speed / airspeed over vehicle time (time constant ``tau_s``)."""

    def __init__(self, tau_s: float = 6.0):
        self.tau_s = tau_s
        self.value: float | None = None
        self._t: float | None = None

    def add(self, boot_s: float, ground: float, air: float) -> None:
        if not (air > 3.0 and math.isfinite(ground)):
            return
        r = ground / air
        if self.value is None or self._t is None:
            self.value, self._t = r, boot_s
            return
        dt = max(0.0, boot_s - self._t)
        self._t = boot_s
        a = 1.0 - math.exp(-dt / self.tau_s)
        self.value += a * (r - self.value)


class ClockKeeper:
    """The law of the module docstring for one UAV."""

    def __init__(self, plan: UavPlan, *, airspeed_min: float, airspeed_max: float, v_min: float, v_max: float,
                 tau_s: float = 6.0, lead_s: float = 6.0, integral_s: float = 40.0, min_change: float = 0.3,
                 refresh_s: float = 2.0, ratio: RatioEstimator | None = None, smooth_s: float = 0.0,
                 still_ratio: float | None = None, end_feedforward: bool = False):
        self.plan = plan
        self.smooth_s = smooth_s
        #: True: the feed-forward looks no further than the schedule's end, so in its last ``lead_s`` seconds
        #: it is the plan's last speed; False (ArduPlane, as its on-board applet): the averaged plan's speed
        #: there, which falls to 0 past T (the command then drops toward v_min for the last ``lead_s``)
        self.end_feedforward = end_feedforward
        self.still_ratio = still_ratio
        #: the wind (east, north m/s the air moves toward), set by the flight as it measures it; None: unknown
        self.wind_ne: tuple[float, float] | None = None
        self.airspeed_min, self.airspeed_max = airspeed_min, airspeed_max
        self.v_min, self.v_max = v_min, v_max
        self.tau_s, self.lead_s, self.integral_s = tau_s, lead_s, integral_s
        self._integral = 0.0  # m s: the along-track error integrated over the vehicle's time
        self._last_t: float | None = None
        self._lead: tuple[float, float, float, float] | None = None
        self.min_change, self.refresh_s = min_change, refresh_s
        self.ratio = ratio or RatioEstimator()
        self.state = ClockState()
        self._last_sent: tuple[float, float] | None = None  # boot s, airspeed
        rel = plan.mission.release
        self._a = np.asarray(rel.lead_in_start_enu, dtype=float)
        self._q0 = np.asarray(plan.trajectory[0], dtype=float)
        self._lead_in_m = float(np.linalg.norm(self._q0 - self._a))

    def set_lead_in(self, t_release: float, distance_m: float, ramp_s: float = 10.0) -> None:
        """The lead-in's own clock: from plan time ``t_release`` (< 0) fly ``distance_m`` to q0 by t = 0.

        The virtual plan flies a constant speed ``v_a``, then ramps linearly to
        the first slot's speed ``v0`` over the last ``ramp_s`` seconds, so the
        UAV reaches q0 at t0 *and* at the plan's speed; ``v_a`` makes the
        distance come out right.  Without it the lead-in plan is the first
        slot's speed extended backwards.
        """
        T = -float(t_release)
        if not T > 0:
            return
        v0 = self.plan.speed_at(0.0)
        tr = min(ramp_s, T / 2)
        v_a = (distance_m - v0 * tr / 2) / (T - tr / 2)
        self._lead = (T, tr, v_a, v0)

    def _lead_remaining(self, t: float) -> tuple[float, float]:
        """(distance still to fly m, speed m/s) of the virtual lead-in plan at plan time ``t`` <= 0."""
        if self._lead is None:
            v0 = self.plan.speed_at(0.0)
            return -v0 * t, v0
        _T, tr, v_a, v0 = self._lead
        u = -t
        if u <= tr:
            return v0 * u - (v0 - v_a) * u * u / (2 * tr), v0 - (v0 - v_a) * u / tr
        return v0 * tr - (v0 - v_a) * tr / 2 + v_a * (u - tr), v_a

    def _window(self, t: float) -> float:
        """The averaging window (s) at plan time ``t``: ``smooth_s``, shrunk to stay inside [0, T]."""
        return max(0.0, min(self.smooth_s, 2.0 * t, 2.0 * (self.plan.horizon_s - t)))

    def _ref_arc(self, t: float) -> float:
        """The planned arc length (m) averaged over the window centred on ``t`` (the plan's where it is 0)."""
        w = self._window(t)
        if w < 1e-6:
            return self.plan.arc_at(min(max(t, 0.0), self.plan.horizon_s))
        return (self.plan.arc_integral(t + w / 2) - self.plan.arc_integral(t - w / 2)) / w

    def reference(self, t: float) -> tuple[float, float]:
        """(arc length m, speed m/s) of the plan the keeper follows at plan time ``t`` >= 0.

        The planned arc length averaged over the window centred on ``t``
        (:meth:`_window`), and its rate of change (the planned speed averaged
        the same way, where the window is whole).  The plan itself with
        ``smooth_s`` 0.
        """
        if self.smooth_s <= 0:
            return self.plan.arc_at(t), self.plan.speed_at(t)
        h = 0.25
        return self._ref_arc(t), max(0.0, (self._ref_arc(t + h) - self._ref_arc(t - h)) / (2 * h))

    def remaining_lead_in_m(self, p, past_a: bool) -> float:
        """Distance (m) still to fly to q0: via A while A is ahead, else along A -> q0."""
        p = np.asarray(p, dtype=float)
        if not past_a:
            return float(np.linalg.norm(self._a - p)) + self._lead_in_m
        d = (self._q0 - self._a) / max(self._lead_in_m, 1e-9)
        return float(np.dot(self._q0 - p, d))

    def measure(self, t: float, p, *, past_a: bool = True) -> ClockState:
        """Update :attr:`state` for plan time ``t`` (s) and position ``p`` (ENU m), without commanding."""
        st = self.state
        st.t_plan = t
        if t < 0:
            s_uav = -self.remaining_lead_in_m(p, past_a)
            s_plan = -self._lead_remaining(t)[0]
            st.cross_track_m = math.nan
            st.clock_error_m = abs(s_plan - s_uav)
        else:
            s_uav, st.cross_track_m = self.plan.locate(p, t)
            s_plan = self.plan.arc_at(t)
            st.clock_error_m = float(np.linalg.norm(np.asarray(p, dtype=float) - self.plan.position_at(t)))
        st.along_error_m = s_plan - s_uav
        v = self.plan.speed_at(t) if t >= 0 else self._lead_remaining(t)[1]
        st.clock_error_s = st.along_error_m / max(v, 1e-3)
        return st

    def course_for(self, t: float, ground_velocity=None) -> tuple[float, float, float] | None:
        """The unit course (ENU) the wind triangle uses at plan time ``t``; None where there is none.

        The plan's 1 s ahead once timed (the command takes that long to act),
        the UAV's own horizontal velocity in the lead-in (None below 3 m/s).
        """
        if t >= 0:
            d = self.plan.course_at(t + 1.0)
            return float(d[0]), float(d[1]), float(d[2])
        if ground_velocity is None:
            return None
        n = math.hypot(float(ground_velocity[0]), float(ground_velocity[1]))
        if n < 3.0:
            return None
        return float(ground_velocity[0]) / n, float(ground_velocity[1]) / n, 0.0

    def airspeed_for(self, ground: float, t: float, ground_velocity=None) -> float | None:
        """The airspeed (m/s) that makes ``ground`` m/s along the course in the known wind; None without one."""
        course = self.course_for(t, ground_velocity)
        if self.wind_ne is None or not self.still_ratio or course is None:
            return None
        return wind_triangle_airspeed(ground, course, self.wind_ne, self.still_ratio)

    def update(self, boot_s: float, t: float, p, ground_speed: float, airspeed: float, *, past_a: bool = True,
               ground_velocity=None) -> float | None:
        """Measure, then return the airspeed to command now (None: nothing to send).

        ``ground_velocity`` (ENU m/s, optional) gives the course in the lead-in for the wind triangle.
        The command itself is :func:`along_track_rule`'s (the rule the on-board applet shares).
        """
        self.ratio.add(boot_s, ground_speed, airspeed)
        st = self.measure(t, p, past_a=past_a)
        r = self.ratio.value or 1.0
        st.ratio = r
        ahead = t + self.lead_s
        if self.end_feedforward and t >= 0:
            ahead = min(ahead, self.plan.horizon_s - END_FEEDFORWARD_S)
        v_ff = self.reference(ahead)[1] if ahead >= 0 else self._lead_remaining(ahead)[1]
        error = st.along_error_m
        if t >= 0 and self.smooth_s > 0:
            error += self.reference(t)[0] - self.plan.arc_at(t)  # behind the smoothed plan, not the plan itself
        dt = 0.0 if self._last_t is None else max(0.0, min(boot_s - self._last_t, 2.0))
        self._last_t = boot_s
        out = along_track_rule(
            error, self._integral, v_ff, r, RuleLimits(self.tau_s, self.integral_s, self.v_min, self.v_max,
                                                       self.airspeed_min, self.airspeed_max),
            course=self.course_for(t, ground_velocity), wind_ne=self.wind_ne, still_ratio=self.still_ratio)
        if out.integrate:
            self._integral += error * dt  # no wind-up while a limit holds the command
        st.wanted_ground = out.wanted_ground
        cmd = round(out.airspeed, 1)
        if self._last_sent is not None:
            last_t, last_v = self._last_sent
            if abs(cmd - last_v) < self.min_change and boot_s - last_t < self.refresh_s:
                return None
        self._last_sent = (boot_s, cmd)
        st.airspeed_cmd = cmd
        return cmd


@dataclass(frozen=True)
class RuleLimits:
    """The along-track rule's gains and bands (s, m/s).

    ``v_min..v_max`` bound the wanted ground speed (the plan's range with
    room to catch up), ``airspeed_min..airspeed_max`` the command (the
    vehicle's AIRSPEED_MIN..MAX and the scenario's limits).
    """

    tau_s: float
    integral_s: float
    v_min: float
    v_max: float
    airspeed_min: float
    airspeed_max: float


@dataclass(frozen=True)
class RuleOutput:
    """What :func:`along_track_rule` decides.

    ``airspeed`` is clipped to the airspeed band but not rounded;
    ``integrate`` is False while a limit holds the command (the caller's
    integral of the error must then not grow: no wind-up).
    """

    wanted_ground: float
    airspeed: float
    integrate: bool


def wind_triangle_airspeed(ground: float, course, wind_ne, still_ratio: float) -> float:
    """Airspeed (m/s) that moves the UAV at ``ground`` m/s along the unit ENU ``course`` in wind ``wind_ne``.

    ``|ground * course - (w_e, w_n, 0)| / still_ratio`` (still-air ground/air ratio).
    """
    ce, cn, cu = (float(c) for c in course)
    we, wn = float(wind_ne[0]), float(wind_ne[1])
    return math.sqrt((ground * ce - we) ** 2 + (ground * cn - wn) ** 2 + (ground * cu) ** 2) / still_ratio


def wind_triangle_ground_speed(airspeed: float, course_ne, wind_ne, still_ratio: float) -> float:
    """Ground speed (m/s) along the unit horizontal ``course_ne`` (east, north) at ``airspeed`` (command units).

    The inverse of :func:`wind_triangle_airspeed` in the horizontal plane: with
    true airspeed ``A = still_ratio * airspeed`` and the wind split into ``w_a``
    along the course and ``w_c`` across it, ``w_a + sqrt(A^2 - w_c^2)``; 0 when
    the wind across the course is stronger than ``A`` (the course cannot be held).
    """
    ce, cn = (float(c) for c in course_ne)
    we, wn = float(wind_ne[0]), float(wind_ne[1])
    along = we * ce + wn * cn
    across = we * cn - wn * ce
    air = still_ratio * airspeed
    if air <= abs(across):
        return 0.0
    return max(0.0, along + math.sqrt(air * air - across * across))


def along_track_rule(error_m: float, integral_m_s: float, v_ff: float, ratio: float, limits: RuleLimits, *,
                     course=None, wind_ne=None, still_ratio: float | None = None) -> RuleOutput:
    """The clock keeper's command, a pure function (the on-board applet mavplan_clock.lua has the same).

    * wanted ground speed ``v = clip(v_ff + (error_m + integral_m_s / integral_s) / tau_s, v_min, v_max)``:
      ``v_ff`` the plan's speed a little ahead (m/s), ``error_m`` the along-track error (m, + behind),
      ``integral_m_s`` its integral over time (m s);
    * airspeed: the wind triangle (:func:`wind_triangle_airspeed`) when ``course`` (unit ENU),
      ``wind_ne`` (m/s toward east, north) and ``still_ratio`` are all given, else ``v / ratio`` (the
      measured ground/air speed ratio, 1 when not positive); clipped to ``airspeed_min..airspeed_max``;
    * ``integrate``: neither clip acted (strictly inside the airspeed band).

    Both implementations are checked against tests/fly/onboard/rule_cases.json.
    """
    lim = limits
    raw = v_ff + (error_m + integral_m_s / lim.integral_s) / lim.tau_s
    wanted = min(max(raw, lim.v_min), lim.v_max)
    if course is not None and wind_ne is not None and still_ratio:
        air = wind_triangle_airspeed(wanted, course, wind_ne, still_ratio)
    else:
        air = wanted / (ratio if ratio > 0 else 1.0)
    clipped = min(max(air, lim.airspeed_min), lim.airspeed_max)
    integrate = wanted == raw and lim.airspeed_min < clipped < lim.airspeed_max
    return RuleOutput(wanted, clipped, integrate)
