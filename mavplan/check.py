"""The independent checker: evaluates a solution exactly against MODEL.md.

It shares only the true physics of :mod:`mavplan.model` with the optimizer (no
surrogate, no solver), and checks, for a :class:`~mavplan.solution.Solution`
and the :class:`~mavplan.scenario.Scenario` it was planned for:

- SHAPE: the solution matches the scenario (UAV and GT names, N, slot length,
  finite numbers); nothing else is checked when it does not.
- C1 start/end, C2 speed, C3 altitude, C4 schedule (a GT talks to at most one
  UAV per slot; a UAV hears at most one GT, which the ``(N, U)`` schedule
  encodes by construction; entries must name a GT: SCHEDULE otherwise),
  C5 power (non-negative, peak, mean budget), C6 turning, C7 climbing,
  C8 U2U distance at the waypoints *and* the continuous-time minimum of
  simultaneous straight segments, C9 minimum speed, C10 distance from every
  jammer's uncertainty half-ball (exact :func:`mavplan.model.hemisphere_distance`,
  negative inside) at least ``limits.jammer_margin``.
- THROUGHPUT: the worst-case throughput recomputed from positions, schedule and
  powers equals the reported one, and (optionally) a Monte Carlo over actual
  jammer positions, drawn uniformly in each uncertainty half-ball, never
  realizes less than the reported worst case.

Tolerances (see :class:`Tolerances`; also written into ``to_json()``):

- lengths: 1e-3 m (C1 positions, C2/C9 step lengths, C3 heights, C8, C10);
- angles: 1e-4 rad (C6 turn, C7 climb);
- relative 1e-6 for powers (C5, of ``p_peak`` / ``p_mean``) and throughput.

Steps shorter than the length tolerance have no meaningful direction: C6
skips a turn when either horizontal step is shorter, C7 skips a step whose
3-D length is shorter, consistently with MODEL.md's C6 (``h[n].h[n-1] >=
cos(alpha) |h[n]||h[n-1]|`` holds trivially for a zero step).  With
``v_min = 0`` such stops make the angle limits hollow; the report counts them.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from mavplan import model
from mavplan.scenario import Scenario
from mavplan.solution import Solution

# --------------------------------------------------------------------------- report types


@dataclass(frozen=True)
class Tolerances:
    """How far a value may pass its limit and still count as satisfied."""

    distance_m: float = 1e-3  # positions, step lengths, heights, separations (m)
    angle_rad: float = 1e-4  # turn and climb angles (rad)
    relative: float = 1e-6  # powers (of p_peak, p_mean) and throughput (of its value)

    def to_json(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class Violation:
    """One broken constraint, where it breaks, by how much.

    ``slot`` is 1..N (a step or a served slot), ``waypoint`` is 0..N; ``other``
    names the second UAV (C8) or the jammer (C10).
    """

    constraint: str  # C1..C10, SCHEDULE, SHAPE, THROUGHPUT
    message: str
    value: float | None = None
    limit: float | None = None
    tolerance: float | None = None
    uav: str | None = None
    gt: str | None = None
    slot: int | None = None
    waypoint: int | None = None
    other: str | None = None

    def to_json(self) -> dict:
        return {k: v for k, v in asdict(self).items() if v is not None}

    def __str__(self) -> str:
        return f"{self.constraint}: {self.message}"


@dataclass(frozen=True)
class Margin:
    """The tightest value of one constraint over the whole solution, against its limit.

    ``sense`` is ``"<="`` (value must not exceed limit) or ``">="``.  ``where``
    says where the tightest value occurs.
    """

    constraint: str
    quantity: str
    value: float
    limit: float
    sense: str
    tolerance: float
    unit: str
    where: str = ""
    note: str = ""

    @property
    def ok(self) -> bool:
        if not math.isfinite(self.value):
            return self.sense == ">=" and self.value > 0  # +inf distance is fine
        if self.sense == "<=":
            return self.value <= self.limit + self.tolerance
        return self.value >= self.limit - self.tolerance

    def to_json(self) -> dict:
        d = asdict(self)
        d["ok"] = self.ok
        return {k: (v if not (isinstance(v, float) and not math.isfinite(v)) else str(v)) for k, v in d.items()}


@dataclass(frozen=True)
class MonteCarloSummary:
    """Realized throughput (bit/Hz) over random actual jammer positions."""

    draws: int
    seed: int
    worst_case: float  # the reported worst-case throughput it is compared with
    min: float
    mean: float
    max: float
    below_worst_case: int  # draws realizing less than the worst case: must be 0

    @property
    def mean_ratio(self) -> float:
        return self.mean / self.worst_case if self.worst_case > 0 else math.inf

    @property
    def min_ratio(self) -> float:
        return self.min / self.worst_case if self.worst_case > 0 else math.inf

    def to_json(self) -> dict:
        d = asdict(self)
        d["min_ratio"] = self.min_ratio
        d["mean_ratio"] = self.mean_ratio
        d["max_ratio"] = self.max / self.worst_case if self.worst_case > 0 else None
        return {k: (v if not (isinstance(v, float) and not math.isfinite(v)) else None) for k, v in d.items()}


@dataclass(frozen=True)
class Separation:
    """The plan's closest approach (m) of any two UAVs, in continuous time, against d_min and the margin planned.

    ``margin_planned_m`` is ``vehicle.separation_margin`` (the optimizer kept every pair
    ``d_min + margin`` apart); ``margin_kept_m = closest_approach_m - d_min_m`` is what the
    plan really leaves for flight tracking error (C8 itself is judged against ``d_min_m``).
    """

    d_min_m: float
    margin_planned_m: float
    closest_approach_m: float
    pair: str  # "uav1-uav2"
    slot: int  # 1-based slot of the closest approach

    @property
    def margin_kept_m(self) -> float:
        return self.closest_approach_m - self.d_min_m

    def to_json(self) -> dict:
        d = asdict(self)
        d["margin_kept_m"] = self.margin_kept_m
        return d


#: A plan whose closest approach is within this (m) of d_min, with no separation margin, gets a note.
CLOSE_TO_D_MIN_M = 5.0


def closest_approach(trajectories: np.ndarray, names: list[str] | tuple[str, ...], d_min: float,
                     margin: float = 0.0) -> Separation | None:
    """The :class:`Separation` of trajectories ``(U, N+1, 3)`` m (straight, constant-speed slots); None for one UAV."""
    pairs, between = model.pair_min_distance_between_waypoints(np.asarray(trajectories, dtype=float))
    if not pairs:
        return None
    p, n = _argext(between, largest=False)
    a, b = pairs[p]
    return Separation(float(d_min), float(margin), float(between[p, n]), f"{names[a]}-{names[b]}", int(n + 1))


def separation_note(sep: Separation | None) -> str | None:
    """A note when the plan passes within :data:`CLOSE_TO_D_MIN_M` of d_min with no ``vehicle.separation_margin``."""
    if sep is None or sep.margin_planned_m > 0 or sep.d_min_m <= 0 or sep.margin_kept_m >= CLOSE_TO_D_MIN_M:
        return None
    return (f"{sep.pair} pass {sep.closest_approach_m:.1f} m apart (slot {sep.slot}), {sep.margin_kept_m:.1f} m above "
            f"d_min {sep.d_min_m:g} m, with no separation margin planned: both aircraft's tracking error in flight "
            f"can break d_min (up to 13 m in the SITL campaigns); plan with vehicle.separation_margin (e.g. 20) to keep it")


@dataclass
class CheckReport:
    """Everything the checker found; ``feasible`` is true when there is no violation."""

    violations: list[Violation]
    margins: list[Margin]
    throughput_recomputed: float | None
    throughput_reported: float
    tolerances: Tolerances
    monte_carlo: MonteCarloSummary | None = None
    notes: list[str] = field(default_factory=list)
    #: the worst-case rate (bit/s/Hz) of each UAV's scheduled link per slot, (N, U), as recomputed here
    #: (None when the schedule names no valid GT); not part of ``to_json``: the schedule table reuses it
    slot_rates: np.ndarray | None = field(default=None, repr=False)
    #: C8 against the plan's margin (:class:`Separation`); None for a single UAV or a malformed solution
    separation: Separation | None = None

    @property
    def feasible(self) -> bool:
        return not self.violations

    def violation_counts(self) -> dict[str, int]:
        counts: dict[str, int] = {}
        for v in self.violations:
            counts[v.constraint] = counts.get(v.constraint, 0) + 1
        return counts

    def to_json(self, max_per_constraint: int = 50) -> dict[str, Any]:
        """The ``check`` block of solution.json; at most ``max_per_constraint`` violations of each id are listed."""
        listed: list[dict] = []
        shown: dict[str, int] = {}
        for v in self.violations:
            shown[v.constraint] = shown.get(v.constraint, 0) + 1
            if shown[v.constraint] <= max_per_constraint:
                listed.append(v.to_json())
        return {
            "feasible": self.feasible,
            "violations": listed,
            "violation_counts": self.violation_counts(),
            "throughput_recomputed": self.throughput_recomputed,
            "throughput_reported": self.throughput_reported,
            "tolerances": self.tolerances.to_json(),
            "margins": [m.to_json() for m in self.margins],
            "monte_carlo": self.monte_carlo.to_json() if self.monte_carlo else None,
            "notes": list(self.notes),
            "separation": self.separation.to_json() if self.separation else None,
        }

    def render(self, max_violations: int = 20):
        """A rich renderable: margins table, then the first violations and the Monte Carlo line."""
        from rich.console import Group
        from rich.markup import escape
        from rich.table import Table
        from rich.text import Text

        tol = self.tolerances
        table = Table(
            title="constraints: tightest value over the solution", title_justify="left",
            caption=f"tolerances: {tol.distance_m:g} m, {tol.angle_rad:g} rad, {tol.relative:g} relative (powers, throughput)",
            caption_justify="left",
        )
        for col in ("id", "quantity", "tightest", "limit", "where", "ok"):
            table.add_column(col, justify="right" if col in ("tightest", "limit") else "left")
        for m in self.margins:
            table.add_row(
                m.constraint,
                escape(m.quantity),
                f"{m.value:.6g} {m.unit}".strip(),
                f"{m.sense} {m.limit:.6g}",
                escape(m.where),
                "[green]ok[/green]" if m.ok else "[red]VIOLATED[/red]",
            )
        parts: list = [table]
        thr = Text()
        rec = "n/a" if self.throughput_recomputed is None else f"{self.throughput_recomputed:.6f}"
        thr.append(f"worst-case throughput: reported {self.throughput_reported:.6f} bit/Hz, recomputed {rec} bit/Hz\n")
        if self.monte_carlo is not None:
            mc = self.monte_carlo
            thr.append(
                f"Monte Carlo ({mc.draws} draws, seed {mc.seed}): realized min/mean/max "
                f"{mc.min:.4f} / {mc.mean:.4f} / {mc.max:.4f} bit/Hz = "
                f"{mc.min_ratio:.4f} / {mc.mean_ratio:.4f} x worst case; below worst case: {mc.below_worst_case}\n"
            )
        if self.separation is not None:
            sep = self.separation
            thr.append(f"closest approach: {sep.closest_approach_m:.2f} m ({sep.pair} slot {sep.slot}), "
                       f"{sep.margin_kept_m:.2f} m above d_min {sep.d_min_m:g} m; separation margin planned "
                       f"{sep.margin_planned_m:g} m (vehicle.separation_margin)\n")
        for note in self.notes:
            thr.append(f"note: {note}\n")
        parts.append(thr)
        if self.violations:
            counts = ", ".join(f"{k} x{v}" for k, v in self.violation_counts().items())
            lines = Text(f"INFEASIBLE: {len(self.violations)} violation(s): {counts}\n", style="bold red")
            for v in self.violations[:max_violations]:
                lines.append(f"  {v}\n", style="red")
            if len(self.violations) > max_violations:
                lines.append(f"  ... and {len(self.violations) - max_violations} more\n", style="red")
            parts.append(lines)
        else:
            parts.append(Text("feasible: every constraint holds within tolerance", style="bold green"))
        return Group(*parts)


# --------------------------------------------------------------------------- sampling


def sample_jammer_positions(scenario: Scenario, draws: int, rng: np.random.Generator) -> np.ndarray:
    """Actual jammer positions ``(draws, J, 3)`` m, uniform in volume of each half-ball above its estimate.

    Direction uniform on the upper unit hemisphere (a normalized Gaussian with
    ``|z|``), radius ``Q_j * U^(1/3)`` so that the density is uniform in volume.
    """
    n_j = scenario.n_jammers
    direction = rng.standard_normal((draws, n_j, 3))
    norm = np.linalg.norm(direction, axis=-1, keepdims=True)
    direction = direction / np.where(norm > 0, norm, 1.0)
    direction[..., 2] = np.abs(direction[..., 2])
    radius = scenario.jammer_radii[None, :, None] * np.cbrt(rng.random((draws, n_j, 1)))
    return scenario.jammer_positions[None] + radius * direction


# --------------------------------------------------------------------------- the checker


class _Findings:
    """Collects violations and margins while the checks run."""

    def __init__(self) -> None:
        self.violations: list[Violation] = []
        self.margins: list[Margin] = []
        self.notes: list[str] = []
        self.separation: Separation | None = None

    def add(self, **kw) -> None:
        self.violations.append(Violation(**kw))


def check_solution(
    solution: Solution,
    scenario: Scenario,
    *,
    monte_carlo: int = 0,
    seed: int = 0,
    tolerances: Tolerances = Tolerances(),
) -> CheckReport:
    """Check ``solution`` exactly against ``scenario`` (C1-C10, schedule, throughput, Monte Carlo).

    ``monte_carlo`` is the number of random jammer-position draws (0: none);
    ``seed`` makes them reproducible.
    """
    f = _Findings()
    tol = tolerances
    if not _check_shape(solution, scenario, f):
        return CheckReport(f.violations, f.margins, None, solution.throughput_bits_per_hz, tol, None, f.notes)

    q = np.asarray(solution.trajectories, dtype=float)
    _check_c1(q, scenario, solution, tol, f)
    _check_kinematics(q, scenario, solution, tol, f)
    _check_c3(q, scenario, solution, tol, f)
    _check_schedule(solution, scenario, f)
    _check_power(solution, scenario, tol, f)
    _check_separation(q, scenario, solution, tol, f)
    _check_keep_out(q, scenario, solution, tol, f)
    recomputed, rates = _check_throughput(q, solution, scenario, tol, f)
    mc = None
    if monte_carlo > 0 and recomputed is not None:  # None: a SCHEDULE violation, no rate to realize
        mc = _monte_carlo(q, solution, scenario, monte_carlo, seed, tol, f)
    return CheckReport(f.violations, sorted(f.margins, key=_constraint_order), recomputed, solution.throughput_bits_per_hz, tol, mc, f.notes,
                       slot_rates=rates, separation=f.separation)


def _constraint_order(m: Margin) -> int:
    return int(m.constraint[1:]) if m.constraint[1:].isdigit() else 99


def _check_shape(sol: Solution, s: Scenario, f: _Findings) -> bool:
    """The solution describes this scenario: names, N, slot, array shapes, finite values."""
    n, u, k = s.n_slots, s.n_uavs, s.n_gts
    checks = [
        ("uav_names", list(sol.uav_names), list(s.uav_names)),
        ("ground_terminals", list(sol.gt_names), list(s.gt_names)),
        ("trajectories shape", tuple(np.shape(sol.trajectories)), (u, n + 1, 3)),
        ("schedule shape", tuple(np.shape(sol.schedule)), (n, u)),
        ("power shape", tuple(np.shape(sol.power_w)), (k, n)),
    ]
    for what, got, expected in checks:
        if got != expected:
            f.add(constraint="SHAPE", message=f"{what} is {got}, the scenario needs {expected}")
    if abs(sol.slot_s - s.slot_s) > 1e-9 * s.slot_s:
        f.add(constraint="SHAPE", message=f"slot_s is {sol.slot_s} s, the scenario's slot is {s.slot_s} s", value=sol.slot_s, limit=s.slot_s)
    if f.violations:
        return False
    for what, arr in (("trajectories", sol.trajectories), ("power_w", sol.power_w)):
        if not np.all(np.isfinite(np.asarray(arr, dtype=float))):
            f.add(constraint="SHAPE", message=f"{what} holds non-finite values")
    if not math.isfinite(sol.throughput_bits_per_hz):
        f.add(constraint="SHAPE", message=f"throughput_bits_per_hz is {sol.throughput_bits_per_hz}")
    return not f.violations


def _argext(values: np.ndarray, largest: bool) -> tuple[int, ...]:
    flat = int(np.argmax(values) if largest else np.argmin(values))
    return tuple(int(i) for i in np.unravel_index(flat, values.shape))


def _check_c1(q: np.ndarray, s: Scenario, sol: Solution, tol: Tolerances, f: _Findings) -> None:
    """C1: the first waypoint is the start, the last the end (within the length tolerance)."""
    offsets = {"start": np.linalg.norm(q[:, 0] - s.starts, axis=-1), "end": np.linalg.norm(q[:, -1] - s.ends, axis=-1)}
    worst, where = 0.0, ""
    for key, off in offsets.items():
        wp = 0 if key == "start" else s.n_slots
        for u in range(s.n_uavs):
            if off[u] > worst:
                worst, where = float(off[u]), f"{sol.uav_names[u]} {key}"
            if off[u] > tol.distance_m:
                f.add(constraint="C1", message=f"{sol.uav_names[u]} waypoint {wp} is {off[u]:.4f} m from its {key} {s.starts[u] if key == 'start' else s.ends[u]}",
                      value=float(off[u]), limit=0.0, tolerance=tol.distance_m, uav=sol.uav_names[u], waypoint=wp)
    f.margins.append(Margin("C1", "start/end offset", worst, 0.0, "<=", tol.distance_m, "m", where))


def _check_kinematics(q: np.ndarray, s: Scenario, sol: Solution, tol: Tolerances, f: _Findings) -> None:
    """C2 max speed, C9 min speed, C6 turning, C7 climbing."""
    lim, dt = s.limits, s.slot_s
    d = model.steps(q)  # (U, N, 3)
    length = np.linalg.norm(d, axis=-1)
    horiz = np.linalg.norm(d[..., :2], axis=-1)
    names = sol.uav_names

    # C2: ||d|| <= v_max dt
    u, n = _argext(length, largest=True)
    f.margins.append(Margin("C2", "max speed", float(length[u, n] / dt), lim.v_max, "<=", tol.distance_m / dt, "m/s",
                            f"{names[u]} slot {n + 1}"))
    for u, n in zip(*np.nonzero(length > lim.v_max * dt + tol.distance_m)):
        f.add(constraint="C2", message=f"{names[u]} slot {n + 1}: step {length[u, n]:.4f} m > v_max dt = {lim.v_max * dt:g} m ({length[u, n] / dt:.4f} m/s)",
              value=float(length[u, n]), limit=lim.v_max * dt, tolerance=tol.distance_m, uav=names[u], slot=int(n + 1))

    # C9: ||d|| >= v_min dt (beyond the paper)
    u, n = _argext(length, largest=False)
    f.margins.append(Margin("C9", "min speed", float(length[u, n] / dt), lim.v_min, ">=", tol.distance_m / dt, "m/s",
                            f"{names[u]} slot {n + 1}", note="" if lim.v_min > 0 else "v_min = 0: no limit"))
    if lim.v_min > 0:
        for u, n in zip(*np.nonzero(length < lim.v_min * dt - tol.distance_m)):
            f.add(constraint="C9", message=f"{names[u]} slot {n + 1}: step {length[u, n]:.4f} m < v_min dt = {lim.v_min * dt:g} m",
                  value=float(length[u, n]), limit=lim.v_min * dt, tolerance=tol.distance_m, uav=names[u], slot=int(n + 1))

    # C6: turn between steps n-1 and n (n = 2..N), skipped where a horizontal step is shorter than the tolerance
    turn = model.turn_angles_deg(q, min_step_m=tol.distance_m)  # (U, N-1); entry i is the turn into step i+2
    hollow = int(np.sum((horiz[:, 1:] < tol.distance_m) | (horiz[:, :-1] < tol.distance_m)))
    alpha = lim.turn_max_deg
    tol_deg = math.degrees(tol.angle_rad)
    if turn.size:
        u, i = _argext(turn, largest=True)
        note = "no limit (180)" if not lim.has_turn_limit else ""
        if hollow:
            note = (note + "; " if note else "") + f"{hollow} turn(s) skipped at steps < {tol.distance_m:g} m"
        f.margins.append(Margin("C6", "max turn", float(turn[u, i]), alpha, "<=", tol_deg, "deg", f"{names[u]} slot {i + 2}", note))
    if hollow and lim.has_turn_limit:
        f.notes.append(f"C6: {hollow} turn(s) not checked because a horizontal step is shorter than {tol.distance_m:g} m "
                       f"(a stop: the turn limit is hollow there{' with v_min = 0' if lim.v_min == 0 else ''})")
    if lim.has_turn_limit:
        for u, i in zip(*np.nonzero(turn > alpha + tol_deg)):
            f.add(constraint="C6", message=f"{names[u]} slot {i + 2}: turn {turn[u, i]:.4f} deg > turn_max {alpha:g} deg",
                  value=float(turn[u, i]), limit=alpha, tolerance=tol_deg, uav=names[u], slot=int(i + 2))

    # C7: |d_z| <= tan(phi) ||h||, skipped for steps shorter than the tolerance
    climb = model.climb_angles_deg(q)
    climb = np.where(length >= tol.distance_m, climb, 0.0)
    phi = lim.climb_max_deg
    u, n = _argext(climb, largest=True)
    f.margins.append(Margin("C7", "max climb", float(climb[u, n]), phi, "<=", tol_deg, "deg", f"{names[u]} slot {n + 1}",
                            "no limit (90)" if not lim.has_climb_limit else ""))
    if lim.has_climb_limit:
        for u, n in zip(*np.nonzero(climb > phi + tol_deg)):
            f.add(constraint="C7", message=f"{names[u]} slot {n + 1}: climb {climb[u, n]:.4f} deg > climb_max {phi:g} deg (dz {d[u, n, 2]:.3f} m over {horiz[u, n]:.3f} m)",
                  value=float(climb[u, n]), limit=phi, tolerance=tol_deg, uav=names[u], slot=int(n + 1))


def _check_c3(q: np.ndarray, s: Scenario, sol: Solution, tol: Tolerances, f: _Findings) -> None:
    """C3: h_min <= z <= h_max at every waypoint."""
    lim, z = s.limits, q[..., 2]
    names = sol.uav_names
    u, n = _argext(z, largest=False)
    f.margins.append(Margin("C3", "min altitude", float(z[u, n]), lim.h_min, ">=", tol.distance_m, "m", f"{names[u]} waypoint {n}"))
    u, n = _argext(z, largest=True)
    f.margins.append(Margin("C3", "max altitude", float(z[u, n]), lim.h_max, "<=", tol.distance_m, "m", f"{names[u]} waypoint {n}"))
    for u, n in zip(*np.nonzero(z < lim.h_min - tol.distance_m)):
        f.add(constraint="C3", message=f"{names[u]} waypoint {n}: altitude {z[u, n]:.4f} m < h_min {lim.h_min:g} m",
              value=float(z[u, n]), limit=lim.h_min, tolerance=tol.distance_m, uav=names[u], waypoint=int(n))
    for u, n in zip(*np.nonzero(z > lim.h_max + tol.distance_m)):
        f.add(constraint="C3", message=f"{names[u]} waypoint {n}: altitude {z[u, n]:.4f} m > h_max {lim.h_max:g} m",
              value=float(z[u, n]), limit=lim.h_max, tolerance=tol.distance_m, uav=names[u], waypoint=int(n))


def _check_schedule(sol: Solution, s: Scenario, f: _Findings) -> None:
    """C4: a GT talks to at most one UAV per slot (each UAV row holds one GT or none by construction)."""
    sched = np.asarray(sol.schedule)
    bad = (sched != model.NO_GT) & ((sched < 0) | (sched >= s.n_gts))
    for n, u in zip(*np.nonzero(bad)):
        f.add(constraint="SCHEDULE", message=f"slot {n + 1}: {sol.uav_names[u]} is scheduled with GT index {sched[n, u]}, not a ground terminal",
              value=float(sched[n, u]), uav=sol.uav_names[u], slot=int(n + 1))
    valid = np.where(bad, model.NO_GT, sched)
    counts = np.zeros((s.n_slots, s.n_gts), dtype=int)  # UAVs per (slot, GT)
    n_idx, u_idx = np.nonzero(valid >= 0)
    np.add.at(counts, (n_idx, valid[n_idx, u_idx]), 1)
    n, k = _argext(counts, largest=True) if counts.size else (0, 0)
    f.margins.append(Margin("C4", "UAVs per GT and slot", float(counts[n, k]) if counts.size else 0.0, 1.0, "<=", 0.0, "",
                            f"{sol.gt_names[k]} slot {n + 1}" if counts.size else ""))
    for n, k in zip(*np.nonzero(counts > 1)):
        uavs = [sol.uav_names[u] for u in np.nonzero(valid[n] == k)[0]]
        f.add(constraint="C4", message=f"slot {n + 1}: {sol.gt_names[k]} is scheduled with {len(uavs)} UAVs ({', '.join(uavs)}), at most 1",
              value=float(counts[n, k]), limit=1.0, tolerance=0.0, gt=sol.gt_names[k], slot=int(n + 1), uav=uavs[0], other=uavs[1])


def _check_power(sol: Solution, s: Scenario, tol: Tolerances, f: _Findings) -> None:
    """C5: 0 <= P <= p_peak and (1/N) sum_n P <= p_mean, within tolerance relative to the limit."""
    p = np.asarray(sol.power_w, dtype=float)
    peak, mean_limit = s.radio.p_peak_w, s.radio.p_mean_w
    tol_peak, tol_mean = tol.relative * peak, tol.relative * mean_limit
    gts = sol.gt_names
    k, n = _argext(p, largest=False)
    f.margins.append(Margin("C5", "min power", float(p[k, n]), 0.0, ">=", tol_peak, "W", f"{gts[k]} slot {n + 1}"))
    k, n = _argext(p, largest=True)
    f.margins.append(Margin("C5", "peak power", float(p[k, n]), peak, "<=", tol_peak, "W", f"{gts[k]} slot {n + 1}"))
    mean = p.mean(axis=1)
    k = int(np.argmax(mean))
    f.margins.append(Margin("C5", "mean power", float(mean[k]), mean_limit, "<=", tol_mean, "W", gts[k]))
    for k, n in zip(*np.nonzero(p < -tol_peak)):
        f.add(constraint="C5", message=f"{gts[k]} slot {n + 1}: power {p[k, n]:.6g} W < 0",
              value=float(p[k, n]), limit=0.0, tolerance=tol_peak, gt=gts[k], slot=int(n + 1))
    for k, n in zip(*np.nonzero(p > peak + tol_peak)):
        f.add(constraint="C5", message=f"{gts[k]} slot {n + 1}: power {p[k, n]:.6g} W > p_peak {peak:g} W",
              value=float(p[k, n]), limit=peak, tolerance=tol_peak, gt=gts[k], slot=int(n + 1))
    for k_over in np.nonzero(mean > mean_limit + tol_mean)[0]:
        f.add(constraint="C5", message=f"{gts[k_over]}: mean power {mean[k_over]:.6g} W > p_mean {mean_limit:g} W (energy budget)",
              value=float(mean[k_over]), limit=mean_limit, tolerance=tol_mean, gt=gts[k_over])


def _check_separation(q: np.ndarray, s: Scenario, sol: Solution, tol: Tolerances, f: _Findings) -> None:
    """C8 at every waypoint and over every slot in continuous time (straight, constant-speed segments)."""
    d_min, names = s.limits.d_min, sol.uav_names
    pairs, at_wp = model.pair_distances(q)
    _, between = model.pair_min_distance_between_waypoints(q)
    if not pairs:
        f.margins.append(Margin("C8", "min U2U", math.inf, d_min, ">=", tol.distance_m, "m", "", "a single UAV"))
        return
    p, n = _argext(at_wp, largest=False)
    a, b = pairs[p]
    f.margins.append(Margin("C8", "min U2U at waypoints", float(at_wp[p, n]), d_min, ">=", tol.distance_m, "m",
                            f"{names[a]}-{names[b]} waypoint {n}"))
    p, n = _argext(between, largest=False)
    a, b = pairs[p]
    margin = s.vehicle.separation_margin
    f.margins.append(Margin("C8", "min U2U between waypoints", float(between[p, n]), d_min, ">=", tol.distance_m, "m",
                            f"{names[a]}-{names[b]} slot {n + 1}",
                            f"planned with vehicle.separation_margin {margin:g} m" if margin > 0 else ""))
    f.separation = Separation(d_min, margin, float(between[p, n]), f"{names[a]}-{names[b]}", int(n + 1))  # = closest_approach
    low_wp = at_wp < d_min - tol.distance_m
    for p, n in zip(*np.nonzero(low_wp)):
        a, b = pairs[p]
        f.add(constraint="C8", message=f"{names[a]} and {names[b]} at waypoint {n}: {at_wp[p, n]:.4f} m apart < d_min {d_min:g} m",
              value=float(at_wp[p, n]), limit=d_min, tolerance=tol.distance_m, uav=names[a], other=names[b], waypoint=int(n))
    # between waypoints: report only slots whose endpoints are both clear (else the waypoint line says it)
    low_between = (between < d_min - tol.distance_m) & ~low_wp[:, :-1] & ~low_wp[:, 1:]
    for p, n in zip(*np.nonzero(low_between)):
        a, b = pairs[p]
        f.add(constraint="C8", message=f"{names[a]} and {names[b]} between waypoints {n} and {n + 1}: closest approach {between[p, n]:.4f} m < d_min {d_min:g} m",
              value=float(between[p, n]), limit=d_min, tolerance=tol.distance_m, uav=names[a], other=names[b], slot=int(n + 1))


def signed_region_distance(q: np.ndarray, s: Scenario) -> np.ndarray:
    """Distance (m) from points (..., 3) to each uncertainty half-ball, negative inside: (..., J).

    Outside it is the exact :func:`mavplan.model.hemisphere_distance`; inside
    (where that is 0) it is ``||q - c_j|| - Q_j``, minus the depth, so that a
    UAV inside a region breaks C10 even with ``jammer_margin = 0``.
    """
    outside = model.hemisphere_distance(q, s.jammer_positions, s.jammer_radii)
    depth = np.linalg.norm(np.asarray(q)[..., None, :] - s.jammer_positions, axis=-1) - s.jammer_radii
    return np.where(outside > 0.0, outside, np.minimum(depth, 0.0))


def _check_keep_out(q: np.ndarray, s: Scenario, sol: Solution, tol: Tolerances, f: _Findings) -> None:
    """C10: every waypoint at least jammer_margin from every jammer's uncertainty half-ball."""
    if s.n_jammers == 0:
        return
    margin, names = s.limits.jammer_margin, sol.uav_names
    dist = signed_region_distance(q, s)  # (U, N+1, J)
    u, n, j = _argext(dist, largest=False)
    f.margins.append(Margin("C10", "min distance to a region", float(dist[u, n, j]), margin, ">=", tol.distance_m, "m",
                            f"{names[u]} waypoint {n}, {s.jammer_names[j]}"))
    for u, n, j in zip(*np.nonzero(dist < margin - tol.distance_m)):
        f.add(constraint="C10", message=f"{names[u]} waypoint {n}: {dist[u, n, j]:.4f} m from {s.jammer_names[j]}'s uncertainty region (negative: inside) "
                                        f"(radius {s.jammer_radii[j]:g} m), needs >= {margin:g} m",
              value=float(dist[u, n, j]), limit=margin, tolerance=tol.distance_m, uav=names[u], waypoint=int(n), other=s.jammer_names[j])


def worst_case_rates(q: np.ndarray, schedule: np.ndarray, power_w: np.ndarray, s: Scenario) -> np.ndarray:
    """Worst-case rate (bit/s/Hz) of each UAV's scheduled link per slot, (N, U), from the true model."""
    served = q[:, 1:, :]
    interference = model.worst_case_interference(served, s.jammer_positions, s.jammer_radii, s.jammer_powers, s.radio.beta0)
    quality = model.link_quality(q, s.gt_positions, interference, s.radio.noise_w, s.radio.beta0)
    return model.slot_rates(quality, schedule, power_w)


def _check_throughput(q: np.ndarray, sol: Solution, s: Scenario, tol: Tolerances,
                      f: _Findings) -> tuple[float | None, np.ndarray | None]:
    """THROUGHPUT: the worst case recomputed from Q, B, P equals the reported one (relative tolerance).

    Returns the recomputed throughput (bit/Hz) and the per-slot worst-case rates (N, U) it sums.
    """
    sched = np.asarray(sol.schedule)
    if np.any((sched != model.NO_GT) & ((sched < 0) | (sched >= s.n_gts))):
        return None, None  # a SCHEDULE violation is already reported; the rate of a non-GT is undefined
    rates = worst_case_rates(q, sched, np.asarray(sol.power_w, dtype=float), s)
    recomputed = model.throughput(rates, s.slot_s)
    reported = sol.throughput_bits_per_hz
    scale = max(abs(recomputed), abs(reported), 1e-12)
    rel = abs(recomputed - reported) / scale
    f.margins.append(Margin("THROUGHPUT", "relative difference", rel, 0.0, "<=", tol.relative, "",
                            note=f"reported vs recomputed {recomputed:.6f} bit/Hz"))
    if rel > tol.relative:
        f.add(constraint="THROUGHPUT", message=f"reported worst-case throughput {reported:.9g} bit/Hz, recomputed {recomputed:.9g} bit/Hz "
                                               f"(relative difference {rel:.3g} > {tol.relative:g})",
              value=reported, limit=recomputed, tolerance=tol.relative)
    return recomputed, rates


_MC_ELEMENTS = 2**22  # numbers per temporary (draws x links x jammers x 3) array of the Monte Carlo: 32 MiB


def _monte_carlo(q: np.ndarray, sol: Solution, s: Scenario, draws: int, seed: int, tol: Tolerances, f: _Findings,
                 chunk: int | None = None) -> MonteCarloSummary:
    """Realized throughput for ``draws`` random actual jammer positions; none may fall below the reported worst case.

    Vectorized over draws, scheduled links and jammers at once, ``chunk`` draws at a
    time (default: as many as keep each temporary array within ``_MC_ELEMENTS``
    numbers); each draw's sum does not depend on the chunking.
    """
    rng = np.random.default_rng(seed)
    positions = sample_jammer_positions(s, draws, rng)  # (M, J, 3)
    sched = np.asarray(sol.schedule)
    served = q[:, 1:, :]  # (U, N, 3)
    n_idx, u_idx = np.nonzero(sched >= 0)
    k_idx = sched[n_idx, u_idx]
    p = np.asarray(sol.power_w, dtype=float)[k_idx, n_idx]
    uav_pos = served[u_idx, n_idx]  # (L, 3) the scheduled links' UAV positions
    signal = p * model.gt_gain(uav_pos, s.gt_positions[k_idx], s.radio.beta0)  # (L,) W
    if chunk is None:
        chunk = max(1, _MC_ELEMENTS // max(1, 3 * len(signal) * s.n_jammers))
    realized = np.empty(draws)
    for start in range(0, draws, chunk):
        pos = positions[start:start + chunk]  # (m, J, 3)
        interference = model.actual_interference(uav_pos[None], pos[:, None], s.jammer_powers, s.radio.beta0)  # (m, L)
        rates = np.log2(1.0 + signal[None] / (s.radio.noise_w + interference))
        realized[start:start + chunk] = s.slot_s * rates.sum(axis=-1)
    worst = sol.throughput_bits_per_hz
    below = int(np.sum(realized < worst - tol.relative * max(abs(worst), 1e-12)))
    summary = MonteCarloSummary(draws, seed, worst, float(realized.min()), float(realized.mean()), float(realized.max()), below)
    if below:
        f.add(constraint="THROUGHPUT", message=f"{below} of {draws} Monte Carlo jammer draws realize less than the reported worst case "
                                               f"{worst:.6g} bit/Hz (min {summary.min:.6g})",
              value=summary.min, limit=worst, tolerance=tol.relative)
    return summary
