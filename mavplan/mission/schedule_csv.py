"""The schedule table (``schedule.csv``) and the power table (``power.csv``) of a solution.

API
---
* ``schedule_rows(solution, scenario, slot_seqs=None) -> list[ScheduleRow]`` - one row
  per slot and UAV, no I/O.
* ``schedule_csv_text(rows) -> str`` / ``write_schedule_csv(solution, scenario, path,
  slot_seqs=None) -> Path`` (atomic) / ``read_schedule_csv(path) -> list[ScheduleRow]``.
* ``power_csv_text(solution) -> str`` / ``write_power_csv(solution, path) -> Path``
  (atomic) / ``read_power_csv(path) -> (gt_names, power_w (K, N))``.

``schedule.csv`` columns:

========================  ==================================================
slot                      n = 1..N
t_start_s, t_end_s        the slot's interval, s from the start of the timed part
uav                       the UAV's name
gt                        the ground terminal it hears, empty if none
power_w                   that terminal's transmit power in the slot (W), empty if none
rate_bits_per_s_per_hz    worst-case rate over the jammers' uncertainty regions,
                          recomputed from the trajectory with :mod:`mavplan.model`
throughput_bits_per_hz    rate x slot length
mission_seq               the mission item the UAV flies toward in the slot (the
                          builder's slot -> seq map), empty without missions
x_m, y_m, z_m             the waypoint the slot is served from, ``Q[u, n]``, ENU m
========================  ==================================================

``power.csv``: ``slot, t_start_s, t_end_s`` and one column per ground terminal (W).
Numbers are written in Python's shortest exact form, so reading gives the
same floats back.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from mavplan.errors import InputError, Problem
from mavplan.fileio import write_text
from mavplan.model import NO_GT

SCHEDULE_COLUMNS = (
    "slot", "t_start_s", "t_end_s", "uav", "gt", "power_w", "rate_bits_per_s_per_hz",
    "throughput_bits_per_hz", "mission_seq", "x_m", "y_m", "z_m",
)


@dataclass(frozen=True)
class ScheduleRow:
    """One slot of one UAV: who it hears, at what power and rate, from where, flying which item."""

    slot: int
    t_start_s: float
    t_end_s: float
    uav: str
    gt: str | None
    power_w: float | None
    rate_bits_per_s_per_hz: float
    throughput_bits_per_hz: float
    mission_seq: int | None
    x_m: float
    y_m: float
    z_m: float


def schedule_rows(solution, scenario, slot_seqs: Mapping[str, Sequence[int | None]] | None = None,
                  rates: np.ndarray | None = None) -> list[ScheduleRow]:
    """The table's rows, slot-major; ``slot_seqs[uav][n-1]`` is the mission seq flown in slot n.

    ``rates`` (N, U) bit/s/Hz are the worst-case rates of the scheduled links when the
    checker has already computed them for this solution (``CheckReport.slot_rates``);
    otherwise they are computed here, the same way.
    """
    q = np.asarray(solution.trajectories, dtype=float)
    if rates is None:  # the model's worst case, as the checker computes it
        from mavplan.check import worst_case_rates

        rates = worst_case_rates(q, solution.schedule, solution.power_w, scenario)
    if np.shape(rates) != np.shape(solution.schedule):
        raise ValueError(f"rates of shape {np.shape(rates)} for a schedule of shape {np.shape(solution.schedule)}")
    dt = float(solution.slot_s)
    rows: list[ScheduleRow] = []
    for n in range(1, solution.n_slots + 1):
        for u, uav in enumerate(solution.uav_names):
            k = int(solution.schedule[n - 1, u])
            seqs = (slot_seqs or {}).get(uav)
            seq = seqs[n - 1] if seqs is not None else None
            rate = float(rates[n - 1, u])
            rows.append(ScheduleRow(
                slot=n,
                t_start_s=(n - 1) * dt,
                t_end_s=n * dt,
                uav=uav,
                gt=solution.gt_names[k] if k != NO_GT else None,
                power_w=float(solution.power_w[k, n - 1]) if k != NO_GT else None,
                rate_bits_per_s_per_hz=rate,
                throughput_bits_per_hz=rate * dt,
                mission_seq=int(seq) if seq is not None else None,
                x_m=float(q[u, n, 0]),
                y_m=float(q[u, n, 1]),
                z_m=float(q[u, n, 2]),
            ))
    return rows


def _cell(value) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        if not math.isfinite(value):
            raise ValueError(f"a non-finite value ({value}) in the schedule table")
        return repr(value)
    return str(value)


def _csv(header: Sequence[str], rows: Sequence[Sequence]) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(header)
    writer.writerows([[_cell(v) for v in row] for row in rows])
    return buffer.getvalue()


def schedule_csv_text(rows: Sequence[ScheduleRow]) -> str:
    """``schedule.csv`` as text."""
    return _csv(SCHEDULE_COLUMNS, [[getattr(r, f.name) for f in fields(ScheduleRow)] for r in rows])


def write_schedule_csv(
    solution, scenario, path: str | Path, slot_seqs: Mapping[str, Sequence[int | None]] | None = None,
    rates: np.ndarray | None = None,
) -> Path:
    """Write ``schedule.csv`` atomically (``rates``: as for :func:`schedule_rows`)."""
    return write_text(path, schedule_csv_text(schedule_rows(solution, scenario, slot_seqs, rates=rates)))


def power_csv_text(solution) -> str:
    """``power.csv`` as text: one row per slot, one column per ground terminal (W)."""
    dt = float(solution.slot_s)
    rows = [
        [n, (n - 1) * dt, n * dt] + [float(solution.power_w[k, n - 1]) for k in range(len(solution.gt_names))]
        for n in range(1, solution.n_slots + 1)
    ]
    return _csv(["slot", "t_start_s", "t_end_s", *solution.gt_names], rows)


def write_power_csv(solution, path: str | Path) -> Path:
    """Write ``power.csv`` atomically."""
    return write_text(path, power_csv_text(solution))


# --------------------------------------------------------------------------- reading


def _open_table(path: str | Path, first_columns: Sequence[str]) -> tuple[list[str], list[list[str]], str]:
    p = Path(path)
    if not p.is_file():
        raise InputError(Problem("CSV", str(path), "an existing CSV file"))
    table = list(csv.reader(p.read_text(encoding="utf-8").splitlines()))
    if not table or tuple(table[0][: len(first_columns)]) != tuple(first_columns):
        raise InputError(Problem("line 1", table[0] if table else "", f"the header {', '.join(first_columns)}"), str(p))
    return table[0], table[1:], str(p)


def read_schedule_csv(path: str | Path) -> list[ScheduleRow]:
    """Read ``schedule.csv`` back into rows (raises InputError naming the line and column)."""
    header, body, source = _open_table(path, SCHEDULE_COLUMNS)
    problems: list[Problem] = []
    rows: list[ScheduleRow] = []
    kinds = {f.name: f.type for f in fields(ScheduleRow)}
    for line, cells in enumerate(body, start=2):
        if len(cells) != len(SCHEDULE_COLUMNS):
            problems.append(Problem(f"line {line}", f"{len(cells)} cells", f"{len(SCHEDULE_COLUMNS)} cells"))
            continue
        values: dict[str, Any] = {}
        for name, cell in zip(SCHEDULE_COLUMNS, cells):
            kind = kinds[name]
            try:
                if cell == "" and "None" in kind:
                    values[name] = None
                elif kind.startswith("int"):
                    values[name] = int(cell)
                elif kind.startswith("float"):
                    values[name] = float(cell)
                else:
                    values[name] = cell
            except ValueError:
                problems.append(Problem(f"line {line} {name}", cell, kind.replace(" | None", " or empty")))
        if len(values) == len(SCHEDULE_COLUMNS):
            rows.append(ScheduleRow(**values))
    if problems:
        raise InputError(problems, source)
    return rows


def read_power_csv(path: str | Path) -> tuple[list[str], np.ndarray]:
    """Read ``power.csv``: the ground terminal names and the (K, N) power table in W."""
    header, body, source = _open_table(path, ("slot", "t_start_s", "t_end_s"))
    try:
        table = np.array([[float(c) for c in cells[3:]] for cells in body], dtype=float).reshape(len(body), len(header) - 3)
    except ValueError as exc:
        raise InputError(Problem("power", str(exc), "one number per ground terminal and slot"), source) from None
    return list(header[3:]), table.T
