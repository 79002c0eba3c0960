"""Can the airframe fly the mission as built?  A per-leg report against the vehicle's limits.

For every leg of the *flown* mission (the hold circle, the lead-in, the
simplified timed path and the end), the report gives the turn angle at the
leg's start, the turn radius that turn implies, the bank angle needed at the
planned speed, the climb angle and rate, and the speeds, and flags each limit
of ``scenario.vehicle`` that the leg exceeds (with the numbers):

* speed: the airspeed the plan needs, ``planned ground speed / groundspeed
  ratio``, against ``airspeed_min..airspeed_max`` (the mission's
  DO_CHANGE_SPEED is clamped to that range, so a flagged leg runs off the
  schedule's clock);
* bank: a turn of ``theta`` at a waypoint is flown as an arc tangent to both
  legs that must end within half of the shorter leg, so its radius is
  ``R = (min(s_in, s_out) / 2) / tan(theta / 2)``; a circle (hold, end
  loiter) has its own radius.  Bank ``= atan(v^2 / (g R))`` against
  ``max_bank_deg``;
* climb: ``|dz| / leg time`` against ``max_climb_rate`` (climbing and sinking).

Angles in degrees, lengths m, speeds m/s.  ``strict=True`` in
:func:`check_flyability` turns a flagged leg into a :class:`JobError`.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

from mavplan.errors import JobError

G = 9.80665  # m/s^2
STRAIGHT_DEG = 1e-3  # a smaller turn is a straight leg (its arc would be > 1000 km for 10 m legs)


@dataclass(frozen=True)
class VehicleLimits:
    """The airframe limits a leg is held against (scenario.vehicle)."""

    airspeed_min: float
    airspeed_max: float
    max_bank_deg: float
    max_climb_rate: float
    groundspeed_ratio: float = 1.0


@dataclass(frozen=True)
class Leg:
    """One leg of the flown mission, with what flying it takes."""

    kind: str  # "hold", "lead-in", "timed", "end", "landing"
    label: str  # e.g. "seq 7 -> 8" or "loiter seq 3"
    length_m: float
    ground_speed_m_s: float  # planned
    airspeed_needed_m_s: float  # planned ground speed / ratio
    airspeed_commanded_m_s: float
    turn_deg: float  # at the leg's start (0 for circles and first legs)
    turn_radius_m: float  # implied (inf for a straight leg without a turn)
    bank_deg: float
    climb_deg: float  # positive up
    climb_rate_m_s: float  # positive up
    flags: tuple[str, ...] = ()

    @property
    def flagged(self) -> bool:
        return bool(self.flags)


def bank_for_radius(speed_m_s: float, radius_m: float) -> float:
    """Bank angle (deg) of a coordinated level turn of ``radius_m`` at ``speed_m_s``."""
    if not math.isfinite(radius_m) or radius_m <= 0:
        return 0.0 if not math.isfinite(radius_m) else 90.0
    return math.degrees(math.atan(speed_m_s**2 / (G * radius_m)))


def turn_radius_for_bank(speed_m_s: float, bank_deg: float) -> float:
    """Radius (m) of a coordinated level turn at ``speed_m_s`` and ``bank_deg``."""
    return speed_m_s**2 / (G * math.tan(math.radians(bank_deg)))


def fillet_radius(turn_deg: float, s_in_m: float, s_out_m: float) -> float:
    """Radius (m) of the arc that turns ``turn_deg`` within half of the shorter adjacent leg.

    Turns under ``STRAIGHT_DEG`` (floating-point noise of collinear legs) are straight: inf.
    """
    if turn_deg < STRAIGHT_DEG:
        return math.inf
    return (min(s_in_m, s_out_m) / 2.0) / math.tan(math.radians(turn_deg) / 2.0)


def make_leg(
    kind: str,
    label: str,
    *,
    length_m: float,
    ground_speed_m_s: float,
    commanded_airspeed_m_s: float,
    turn_deg: float,
    turn_radius_m: float,
    dz_m: float,
    horizontal_m: float,
    limits: VehicleLimits,
    turn_speed_m_s: float | None = None,
) -> Leg:
    """A :class:`Leg` with its derived numbers and its flags against ``limits``.

    The bank of the turn at the leg's start is taken at ``turn_speed_m_s``
    (default: the leg's own speed; the builder passes the faster of the two
    legs meeting at the waypoint).
    """
    v_turn = max(ground_speed_m_s, turn_speed_m_s or 0.0)
    bank = bank_for_radius(v_turn, turn_radius_m)
    climb_deg = math.degrees(math.atan2(dz_m, horizontal_m)) if (horizontal_m > 0 or dz_m != 0) else 0.0
    duration = length_m / ground_speed_m_s if ground_speed_m_s > 0 else math.inf
    climb_rate = dz_m / duration if math.isfinite(duration) and duration > 0 else (0.0 if dz_m == 0 else math.inf)
    needed = ground_speed_m_s / limits.groundspeed_ratio
    flags: list[str] = []
    if needed < limits.airspeed_min - 1e-6:
        flags.append(f"airspeed {needed:.1f} < airspeed_min {limits.airspeed_min:g} m/s")
    if needed > limits.airspeed_max + 1e-6:
        flags.append(f"airspeed {needed:.1f} > airspeed_max {limits.airspeed_max:g} m/s")
    if bank > limits.max_bank_deg + 1e-6:
        flags.append(f"bank {bank:.1f} > max_bank {limits.max_bank_deg:g} deg "
                     f"(turn {turn_deg:.1f} deg, R {turn_radius_m:.0f} m at {v_turn:.1f} m/s)")
    if abs(climb_rate) > limits.max_climb_rate + 1e-6:
        flags.append(f"climb rate {climb_rate:+.1f} beyond +-{limits.max_climb_rate:g} m/s ({climb_deg:+.1f} deg)")
    return Leg(
        kind=kind,
        label=label,
        length_m=length_m,
        ground_speed_m_s=ground_speed_m_s,
        airspeed_needed_m_s=needed,
        airspeed_commanded_m_s=commanded_airspeed_m_s,
        turn_deg=turn_deg,
        turn_radius_m=turn_radius_m,
        bank_deg=bank,
        climb_deg=climb_deg,
        climb_rate_m_s=climb_rate,
        flags=tuple(flags),
    )


@dataclass
class FlyabilityReport:
    """Every flown leg of one UAV's mission against its airframe limits."""

    uav: str
    limits: VehicleLimits
    legs: list[Leg] = field(default_factory=list)

    @property
    def flagged_legs(self) -> list[Leg]:
        return [leg for leg in self.legs if leg.flagged]

    @property
    def ok(self) -> bool:
        return not self.flagged_legs

    def summary(self) -> dict:
        """Extremes over the legs (the numbers a reader checks first)."""
        timed = [leg for leg in self.legs if leg.kind in ("timed", "lead-in", "hold")] or self.legs
        return {
            "legs": len(self.legs),
            "flagged": len(self.flagged_legs),
            "airspeed_needed_min_m_s": min((l.airspeed_needed_m_s for l in timed), default=0.0),
            "airspeed_needed_max_m_s": max((l.airspeed_needed_m_s for l in timed), default=0.0),
            "max_bank_deg": max((l.bank_deg for l in self.legs), default=0.0),
            "max_turn_deg": max((l.turn_deg for l in self.legs), default=0.0),
            "max_abs_climb_rate_m_s": max((abs(l.climb_rate_m_s) for l in self.legs), default=0.0),
        }

    def to_json(self) -> dict:
        def clean(v):
            return None if isinstance(v, float) and not math.isfinite(v) else v

        return {
            "uav": self.uav,
            "ok": self.ok,
            "limits": asdict(self.limits),
            "summary": self.summary(),
            "legs": [{k: clean(v) if not isinstance(v, tuple) else list(v) for k, v in asdict(leg).items()} for leg in self.legs],
        }

    def render(self, *, only_flagged: bool = False) -> str:
        """Plain-text table (one line per leg), then the flags."""
        rows = self.flagged_legs if only_flagged else self.legs
        head = f"{'leg':<22}{'kind':<9}{'len m':>8}{'gs m/s':>8}{'as need':>8}{'as cmd':>8}{'turn':>7}{'R m':>8}{'bank':>7}{'climb':>7}{'m/s':>7}  flags"
        lines = [f"flyability {self.uav}: {len(self.flagged_legs)} of {len(self.legs)} legs over a limit "
                 f"(airspeed {self.limits.airspeed_min:g}-{self.limits.airspeed_max:g} m/s, bank {self.limits.max_bank_deg:g} deg, "
                 f"climb {self.limits.max_climb_rate:g} m/s)", head]
        for l in rows:
            radius = f"{l.turn_radius_m:8.0f}" if math.isfinite(l.turn_radius_m) else f"{'-':>8}"
            lines.append(
                f"{l.label:<22}{l.kind:<9}{l.length_m:8.1f}{l.ground_speed_m_s:8.1f}{l.airspeed_needed_m_s:8.1f}"
                f"{l.airspeed_commanded_m_s:8.1f}{l.turn_deg:7.1f}{radius}{l.bank_deg:7.1f}{l.climb_deg:7.1f}"
                f"{l.climb_rate_m_s:7.2f}  {'; '.join(l.flags)}"
            )
        return "\n".join(lines)

    def rich_table(self):
        """The same as a rich Table (for the CLI)."""
        from rich.table import Table

        table = Table(title=f"flyability {self.uav}")
        for col in ("leg", "kind", "len m", "gs m/s", "as need", "as cmd", "turn", "R m", "bank", "climb m/s", "flags"):
            table.add_column(col)
        for l in self.legs:
            table.add_row(
                l.label, l.kind, f"{l.length_m:.0f}", f"{l.ground_speed_m_s:.1f}", f"{l.airspeed_needed_m_s:.1f}",
                f"{l.airspeed_commanded_m_s:.1f}", f"{l.turn_deg:.1f}",
                f"{l.turn_radius_m:.0f}" if math.isfinite(l.turn_radius_m) else "-",
                f"{l.bank_deg:.1f}", f"{l.climb_rate_m_s:+.2f}", "; ".join(l.flags),
                style="red" if l.flagged else None,
            )
        return table


def check_flyability(report: FlyabilityReport, *, strict: bool = False) -> FlyabilityReport:
    """Return ``report``; with ``strict`` raise JobError naming each flagged leg instead."""
    if strict and not report.ok:
        detail = "; ".join(f"{l.label}: {', '.join(l.flags)}" for l in report.flagged_legs[:5])
        more = "" if len(report.flagged_legs) <= 5 else f" (+{len(report.flagged_legs) - 5} more)"
        raise JobError(f"{report.uav}: {len(report.flagged_legs)} legs over the airframe's limits: {detail}{more}")
    return report
