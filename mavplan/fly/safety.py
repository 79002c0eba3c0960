"""Safety watch: separation of every pair, link silence, and what is done when either fails.

* Separation (:class:`SeparationWatch`): each pair's 3-D distance now, and the
  smallest distance over the next ``horizon_s`` vehicle seconds along each
  vehicle's *own path*: a constant turn-rate and speed model (CTRV) fitted to
  its last ``window_s`` seconds of velocity reports (:func:`estimate_motion`,
  :func:`predict_ctrv`), so a UAV on its hold circle is predicted on that
  circle, not on its tangent.  Positions are the vehicles' own reports
  (GLOBAL_POSITION_INT latitude, longitude and AMSL altitude) in one frame:
  ENU metres about the plan's origin.  The response is graded:

  - **warn** when the pair is, or is predicted to be, closer than ``d_min``
    (the plan's separation constraint) within ``horizon_s``: said once per
    episode, with an avoidance step (:data:`STEPS`) chosen from the two
    vehicles' states (:func:`avoidance_step`);
  - **abort** only when the pair is closer than the hard minimum
    ``abort_m`` (``--abort-separation``, default ``d_min / 2``) now, or has
    been predicted for ``confirm_s`` to be within ``abort_horizon_s``.
    ``d_min`` alone never aborts.

  A pair is watched once both vehicles are past their take-off.
* Link: a vehicle silent for more than ``link_timeout_s`` wall seconds.
* The operator: Ctrl-C.

The action for an abort (:data:`ACTIONS`): every vehicle is told to loiter
where it is (LOITER mode), or with ``--on-abort rtl`` to return to launch
(RTL); the trigger and each command are logged, and ``mavplan fly`` exits 1
naming each vehicle's state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

ACTIONS = {"loiter": "LOITER", "rtl": "RTL"}

#: The avoidance steps of a warning (docs/fly.md, Safety):
#: DELAY_LAUNCH: no vehicle is launched while the warning stands;
#: HOLD_LONGER: the synchronized start is not chosen while it stands (the holding UAVs keep circling);
#: LOITER_HERE: a UAV still flying to its hold is switched to LOITER where it is, and back to AUTO
#: (on to its hold) once the warning has been clear for ``clear_s``;
#: KEEP_PLAN: in the timed part nothing is changed (the plan's schedule keeps d_min; a manoeuvre would
#: throw every UAV off the plan's clock): the warning is said, the hard minimum still aborts.
STEPS = ("DELAY_LAUNCH", "HOLD_LONGER", "LOITER_HERE", "KEEP_PLAN")
#: States of a vehicle still flying to its hold (LOITER_HERE applies to it).
CLIMBING = {"takeoff", "to hold"}
#: States of a vehicle on its hold (HOLD_LONGER applies to it).
HOLDING = {"holding", "waiting release"}
#: Largest turn rate (rad/s) believed from a fit: 45 deg bank at 12 m/s ground speed is 0.82 rad/s.
MAX_TURN_RATE = 0.9
#: Below this ground speed (m/s) no turn rate is fitted (on the ground, the course is noise).
MIN_TURN_SPEED = 3.0


@dataclass(frozen=True)
class Motion:
    """A vehicle's motion for prediction (ENU m, m/s, rad, rad/s), at its last report.

    ``course_rad`` is the math angle of the horizontal velocity (from east,
    counter-clockwise); ``turn_rate`` its time derivative (> 0 turning left);
    ``level_z``: the altitude (ENU z) its mission levels off at (its hold's,
    its start point's), where a climb or descent toward it is predicted to
    stop; None: the climb rate is kept.
    """

    position: np.ndarray
    speed_m_s: float
    course_rad: float
    turn_rate: float
    climb_m_s: float
    level_z: float | None = None


def estimate_motion(boot_s, enu, vel_enu, window_s: float = 3.0, level_z: float | None = None) -> Motion:
    """CTRV :class:`Motion` from a vehicle's recent reports (``boot_s`` (K,), ``enu`` and ``vel_enu`` (K, 3)).

    The turn rate is the least-squares slope of the unwrapped course over
    the last ``window_s`` vehicle seconds (0 with fewer than 3 reports, a
    span under 0.5 s or a ground speed under :data:`MIN_TURN_SPEED`), clipped
    to :data:`MAX_TURN_RATE`; the speed and climb rate are the last report's;
    ``level_z`` as :class:`Motion`.
    """
    t = np.asarray(boot_s, dtype=float).reshape(-1)
    p = np.asarray(enu, dtype=float).reshape(-1, 3)
    v = np.asarray(vel_enu, dtype=float).reshape(-1, 3)
    last = v[-1]
    speed = float(np.hypot(last[0], last[1]))
    course = float(math.atan2(last[1], last[0]))
    keep = t >= t[-1] - window_s
    tk, vk = t[keep], v[keep]
    omega = 0.0
    if len(tk) >= 3 and tk[-1] - tk[0] >= 0.5 and speed >= MIN_TURN_SPEED:
        fast = np.hypot(vk[:, 0], vk[:, 1]) >= MIN_TURN_SPEED
        if int(fast.sum()) >= 3:
            ang = np.unwrap(np.arctan2(vk[fast, 1], vk[fast, 0]))
            tt = tk[fast] - tk[fast].mean()
            den = float(np.dot(tt, tt))
            if den > 1e-9:
                omega = float(np.clip(np.dot(tt, ang - ang.mean()) / den, -MAX_TURN_RATE, MAX_TURN_RATE))
    return Motion(p[-1].copy(), speed, course, omega, float(last[2]), level_z)


def predict_ctrv(m: Motion, times_s) -> np.ndarray:
    """Positions (len(times_s), 3) ENU m at ``times_s`` vehicle seconds after ``m``'s report (constant turn rate and speed)."""
    t = np.asarray(times_s, dtype=float).reshape(-1)
    w = m.turn_rate
    if abs(w) < 1e-6:
        dx = m.speed_m_s * t * math.cos(m.course_rad)
        dy = m.speed_m_s * t * math.sin(m.course_rad)
    else:
        r = m.speed_m_s / w
        dx = r * (np.sin(m.course_rad + w * t) - math.sin(m.course_rad))
        dy = -r * (np.cos(m.course_rad + w * t) - math.cos(m.course_rad))
    dz = m.climb_m_s * t
    if m.level_z is not None:
        to_level = m.level_z - float(m.position[2])
        if to_level * m.climb_m_s > 0:  # climbing (descending) toward the level: it stops there
            dz = np.clip(dz, min(0.0, to_level), max(0.0, to_level))
    return m.position + np.column_stack([dx, dy, dz])


def predicted_approach(ma: Motion, age_a_s: float, mb: Motion, age_b_s: float, horizon_s: float,
                       step_s: float = 0.1) -> tuple[float, float, float]:
    """(distance now m, smallest predicted distance m, its time s from now) over ``[0, horizon_s]``.

    ``age_*_s``: how old each motion's report is now (vehicle seconds), so
    both are predicted to the same instants.
    """
    tau = np.arange(0.0, horizon_s + 0.5 * step_s, step_s)
    pa = predict_ctrv(ma, tau + age_a_s)
    pb = predict_ctrv(mb, tau + age_b_s)
    d = np.linalg.norm(pa - pb, axis=1)
    k = int(np.argmin(d))
    return float(d[0]), float(d[k]), float(tau[k])


def closest_approach(p1, v1, p2, v2, horizon_s: float) -> tuple[float, float]:
    """(distance m, time s) of the closest approach within ``[0, horizon_s]`` at constant velocities."""
    dp = np.asarray(p2, dtype=float) - np.asarray(p1, dtype=float)
    dv = np.asarray(v2, dtype=float) - np.asarray(v1, dtype=float)
    vv = float(np.dot(dv, dv))
    t = 0.0 if vv < 1e-12 else float(np.clip(-np.dot(dp, dv) / vv, 0.0, horizon_s))
    return float(np.linalg.norm(dp + dv * t)), t


@dataclass(frozen=True)
class Alarm:
    """Why the flight is being aborted, in a sentence, and which vehicles it concerns."""

    reason: str
    vehicles: tuple[str, ...]


@dataclass(frozen=True)
class SeparationWarning:
    """A pair predicted (or found) closer than d_min but not below the hard minimum, and the step taken."""

    text: str
    vehicles: tuple[str, str]
    step: str  # one of STEPS
    target: str | None  # the vehicle the step applies to (None: the fleet / nobody)


def avoidance_step(name_a: str, state_a: str, name_b: str, state_b: str) -> tuple[str, str | None]:
    """(step, vehicle) for a warning between two vehicles in ``state_a`` / ``state_b`` (see :data:`STEPS`).

    A UAV still climbing to its hold while the other holds or flies loiters
    where it is (the one climbing is the newcomer); two climbing, the later
    named one; a pair on their holds delays the start; anything in the timed
    part keeps the plan.
    """
    if state_a in CLIMBING and state_b not in CLIMBING:
        return "LOITER_HERE", name_a
    if state_b in CLIMBING and state_a not in CLIMBING:
        return "LOITER_HERE", name_b
    if state_a in CLIMBING and state_b in CLIMBING:
        return "LOITER_HERE", max(name_a, name_b)
    if state_a in HOLDING or state_b in HOLDING:
        return "HOLD_LONGER", None
    return "KEEP_PLAN", None


@dataclass
class SeparationWatch:
    """The graded separation watch (module docstring); one per flight, fed every cycle.

    ``d_min``: the plan's separation (m), the warning level; ``abort_m``:
    the hard minimum (m), the only separation abort; ``horizon_s`` /
    ``abort_horizon_s``: prediction horizons (vehicle s) of the warning and
    of the abort; ``clear_s``: how long (vehicle s) a pair must be predicted
    clear before its warning ends; ``confirm_s``: how long (vehicle s) a
    predicted approach below the hard minimum must stand before it aborts
    (a distance below it aborts at once).  ArduPlane SITL in 6 m/s wind: one
    cycle's turn-rate fit predicted 19.9 m in 3 s for a pair 139 m apart that
    then passed 36.5 m apart, and the fleet was aborted; true approaches stand
    for seconds.
    """

    d_min: float
    abort_m: float
    horizon_s: float = 8.0
    abort_horizon_s: float = 3.0
    window_s: float = 3.0
    clear_s: float = 3.0
    confirm_s: float = 1.0
    active: dict[tuple[str, str], SeparationWarning] = field(default_factory=dict)
    _clear_since: dict[tuple[str, str], float] = field(default_factory=dict)
    _predicted_since: dict[tuple[str, str], float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.abort_m) and 0 < self.abort_m <= self.d_min):
            raise ValueError(f"abort separation {self.abort_m!r} m: expected a distance in (0, d_min = {self.d_min:g}] m")

    def assess(self, name_a: str, ma: Motion, age_a: float, state_a: str, name_b: str, mb: Motion, age_b: float,
               state_b: str, now_s: float) -> Alarm | SeparationWarning | None:
        """The pair's :class:`Alarm` (abort), new :class:`SeparationWarning` (said once per episode) or None.

        ``now_s``: any clock in vehicle seconds, only for the ``clear_s`` hysteresis.
        """
        key = (name_a, name_b)
        now, ahead, at = predicted_approach(ma, age_a, mb, age_b, self.horizon_s)
        _, soon, soon_at = predicted_approach(ma, age_a, mb, age_b, min(self.abort_horizon_s, self.horizon_s))
        pair = f"{name_a} and {name_b}"
        if now < self.abort_m:
            return Alarm(f"{pair} are {now:.0f} m apart, below the hard minimum {self.abort_m:g} m "
                         f"(--abort-separation; d_min {self.d_min:g} m)", key)
        if soon < self.abort_m:
            since = self._predicted_since.setdefault(key, now_s)
            if now_s - since >= self.confirm_s:
                return Alarm(f"{pair} would be {soon:.0f} m apart in {soon_at:.1f} s along their paths (turn rates "
                             f"{math.degrees(ma.turn_rate):.1f} / {math.degrees(mb.turn_rate):.1f} deg/s, predicted "
                             f"for {now_s - since:.1f} s), below the hard minimum {self.abort_m:g} m "
                             f"(--abort-separation; d_min {self.d_min:g} m)", key)
        else:
            self._predicted_since.pop(key, None)
        if min(now, ahead) < self.d_min:
            self._clear_since.pop(key, None)
            if key in self.active:
                return None
            step, target = avoidance_step(name_a, state_a, name_b, state_b)
            where = f"are {now:.0f} m apart" if now < self.d_min else f"would be {ahead:.0f} m apart in {at:.1f} s"
            w = SeparationWarning(f"SEPARATION WARNING: {pair} {where} along their paths, below d_min {self.d_min:g} m "
                        f"(hard minimum {self.abort_m:g} m): {step}{f' {target}' if target else ''}", key, step, target)
            self.active[key] = w
            return w
        if key in self.active:
            since = self._clear_since.setdefault(key, now_s)
            if now_s - since >= self.clear_s:
                del self.active[key]
                del self._clear_since[key]
        return None

    def steps(self) -> set[str]:
        """The avoidance steps of every warning standing now."""
        return {w.step for w in self.active.values()}

    def loitering(self) -> set[str]:
        """The vehicles a standing LOITER_HERE applies to."""
        return {w.target for w in self.active.values() if w.step == "LOITER_HERE" and w.target}


def separation_alarm(name1: str, p1, v1, name2: str, p2, v2, d_min: float, horizon_s: float) -> Alarm | None:
    """An :class:`Alarm` when the pair is closer than ``d_min`` now or within ``horizon_s`` at constant velocities.

    The straight-line check of earlier versions, kept for comparisons (bench, tests); the flight uses
    :class:`SeparationWatch`.
    """
    now = float(np.linalg.norm(np.asarray(p2, dtype=float) - np.asarray(p1, dtype=float)))
    if now < d_min:
        return Alarm(f"{name1} and {name2} are {now:.0f} m apart, below d_min {d_min:g} m", (name1, name2))
    ahead, t = closest_approach(p1, v1, p2, v2, horizon_s)
    if ahead < d_min:
        return Alarm(f"{name1} and {name2} would be {ahead:.0f} m apart in {t:.1f} s, below d_min {d_min:g} m",
                     (name1, name2))
    return None


def link_alarm(name: str, silent_s: float, timeout_s: float) -> Alarm | None:
    if silent_s > timeout_s:
        what = "never heard" if math.isinf(silent_s) else f"silent for {silent_s:.1f} s"
        return Alarm(f"link to {name} {what} (timeout {timeout_s:g} s)", (name,))
    return None
