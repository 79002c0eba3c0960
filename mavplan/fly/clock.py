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
* airspeed ``v / r`` with ``r`` the ground/air speed ratio *measured in
  flight*: an exponential average (time constant ``ratio_tau_s``) of
  ground speed / airspeed over the last seconds, so wind along the track and
  the airframe's (or simulator's) airspeed calibration are both in it.  It
  starts from what was measured on the hold circle, never from an assumption;
* clipped to the vehicle's AIRSPEED_MIN..MAX (and the scenario's airspeed
  limits), rounded to 0.1 m/s, and sent when it changes by ``min_change`` or
  every ``refresh_s`` (a mission DO_CHANGE_SPEED item may have overridden it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mavplan.fly.plan import UavPlan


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
                 refresh_s: float = 2.0, ratio: RatioEstimator | None = None):
        self.plan = plan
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

    def update(self, boot_s: float, t: float, p, ground_speed: float, airspeed: float, *, past_a: bool = True) -> float | None:
        """Measure, then return the airspeed to command now (None: nothing to send)."""
        self.ratio.add(boot_s, ground_speed, airspeed)
        st = self.measure(t, p, past_a=past_a)
        r = self.ratio.value or 1.0
        st.ratio = r
        ahead = t + self.lead_s
        v_ff = self.plan.speed_at(ahead) if ahead >= 0 else self._lead_remaining(ahead)[1]
        dt = 0.0 if self._last_t is None else max(0.0, min(boot_s - self._last_t, 2.0))
        self._last_t = boot_s
        raw = v_ff + (st.along_error_m + self._integral / self.integral_s) / self.tau_s
        wanted = float(np.clip(raw, self.v_min, self.v_max))
        unclipped = float(np.clip(wanted / r, self.airspeed_min, self.airspeed_max))
        if wanted == raw and self.airspeed_min < unclipped < self.airspeed_max:
            self._integral += st.along_error_m * dt  # no wind-up while a limit holds the command
        st.wanted_ground = wanted
        cmd = round(unclipped, 1)
        if self._last_sent is not None:
            last_t, last_v = self._last_sent
            if abs(cmd - last_v) < self.min_change and boot_s - last_t < self.refresh_s:
                return None
        self._last_sent = (boot_s, cmd)
        st.airspeed_cmd = cmd
        return cmd
