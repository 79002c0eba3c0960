"""Figures of a flown hold circle (radius, period, phase drift) from a recorded track.

Used to hold the mock vehicle's loiters against recordings of the real
firmware (``tests/link/mock_vehicle/recordings/``, ``sitl_tests/test_hold_vs_mock.py``):
the same functions judge both, from positions only (what a ground station sees).

A track is the vehicle's own clock (s) and its position, metres north / east
of any fixed point.  The circle's centre and radius are a least-squares fit
(Kasa's algebraic fit); the period comes from a straight line fitted to the
unwrapped angle of the aircraft about that centre against time, so it is the
mean over every circle recorded, not one circle's.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np


@dataclass(frozen=True)
class HoldFigures:
    """One recorded hold: ``radius_m`` (mean distance from the fitted centre), its 5th / 95th
    percentiles, ``period_s`` (vehicle seconds per circle), ``circles`` (how many were recorded),
    ``center_ne`` (m) and ``groundspeed_m_s`` (mean)."""

    radius_m: float
    radius_p5_m: float
    radius_p95_m: float
    period_s: float
    circles: float
    center_ne: tuple[float, float]
    groundspeed_m_s: float

    def to_json(self) -> dict:
        out = asdict(self)
        out["center_ne"] = list(self.center_ne)
        return {k: (round(v, 3) if isinstance(v, float) else [round(x, 2) for x in v] if isinstance(v, list) else v)
                for k, v in out.items()}


def fit_circle(north: np.ndarray, east: np.ndarray) -> tuple[float, float, float]:
    """(centre north, centre east, radius) m of the least-squares circle through the points."""
    a = np.column_stack([2.0 * north, 2.0 * east, np.ones_like(north)])
    b = north**2 + east**2
    (cn, ce, c), *_ = np.linalg.lstsq(a, b, rcond=None)
    return float(cn), float(ce), float(math.sqrt(max(c + cn * cn + ce * ce, 0.0)))


def hold_figures(t_s: np.ndarray, north: np.ndarray, east: np.ndarray) -> HoldFigures:
    """Figures of a track that circles one hold (at least one full circle; seconds and metres)."""
    t_s, north, east = (np.asarray(x, dtype=float) for x in (t_s, north, east))
    if len(t_s) < 20:
        raise ValueError(f"a hold track of {len(t_s)} points: expected at least 20")
    cn, ce, _ = fit_circle(north, east)
    dist = np.hypot(north - cn, east - ce)
    angle = np.unwrap(np.arctan2(east - ce, north - cn))
    turned = abs(angle[-1] - angle[0]) / (2 * math.pi)
    if turned < 1.0:
        raise ValueError(f"the track turns {turned:.2f} circles about its centre: expected at least one")
    slope, _ = np.polyfit(t_s, angle, 1)
    step = np.hypot(np.diff(north), np.diff(east))
    dt = np.diff(t_s)
    speed = float(step.sum() / dt.sum()) if dt.sum() > 0 else 0.0
    return HoldFigures(
        radius_m=float(dist.mean()), radius_p5_m=float(np.percentile(dist, 5)), radius_p95_m=float(np.percentile(dist, 95)),
        period_s=float(2 * math.pi / abs(slope)), circles=float(turned), center_ne=(cn, ce), groundspeed_m_s=speed,
    )


def phase_drift_s_per_circle(a: HoldFigures, b: HoldFigures) -> float:
    """How far two holds' passes drift apart per circle, s: the difference of their periods."""
    return abs(a.period_s - b.period_s)
