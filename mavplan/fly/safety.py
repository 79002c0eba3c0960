"""Safety watch: separation of every pair, link silence, and what is done when either fails.

* Separation: each pair's 3-D distance now, and the smallest distance over the
  next ``horizon_s`` vehicle seconds if both kept their velocity
  (:func:`closest_approach`), against the scenario's ``d_min``.  A pair is
  watched once both vehicles are past their take-off (every vehicle of
  ``plane_sitl`` shares one home; the launch is staggered instead).
* Link: a vehicle silent for more than ``link_timeout_s`` wall seconds.
* The operator: Ctrl-C.

The action for any of them (:data:`ACTIONS`): every vehicle is told to
loiter where it is (LOITER mode), or with ``--on-abort rtl`` to return to
launch (RTL); the trigger and each command are logged, and ``mavplan fly``
exits 1 naming each vehicle's state.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

ACTIONS = {"loiter": "LOITER", "rtl": "RTL"}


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


def separation_alarm(name1: str, p1, v1, name2: str, p2, v2, d_min: float, horizon_s: float) -> Alarm | None:
    """An :class:`Alarm` when the pair is closer than ``d_min`` now or within ``horizon_s``."""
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
