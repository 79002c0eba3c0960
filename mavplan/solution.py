"""The solution file (``solution.json``, version 1, DESIGN.md) and its typed form.

Written by ``mavplan plan``; read by ``check``, ``export``, ``report`` and
``upload``.  Beyond DESIGN.md's keys (which keep their meaning) the file
carries the *effective* scenario it was solved for (``scenario_document``:
after ``--radius-scale`` or ``--no-angle``), so every later stage can run on
the solution alone.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from mavplan.errors import InputError, Problem
from mavplan.fileio import write_json
from mavplan.model import NO_GT

SOLUTION_VERSION = 1


@dataclass
class IterationRecord:
    """One line of the optimizer's history: the true objective after an iteration."""

    iteration: int
    throughput_bits_per_hz: float
    seconds: float  # wall time since the start of the solve
    relative_change: float | None = None
    sca_steps: int = 0
    start: str = ""  # which start of the optimizer's race the record belongs to (shown, not written)

    def to_json(self) -> dict:
        d = {"iteration": self.iteration, "throughput_bits_per_hz": self.throughput_bits_per_hz, "seconds": self.seconds}
        if self.relative_change is not None:
            d["relative_change"] = self.relative_change
        d["sca_steps"] = self.sca_steps
        return d


@dataclass
class Solution:
    """Trajectories, schedule and power of one plan, with how it was obtained."""

    scenario_name: str
    scheme: str
    slot_s: float
    uav_names: list[str]
    trajectories: np.ndarray  # (U, N+1, 3) ENU m
    gt_names: list[str]
    schedule: np.ndarray  # (N, U) GT index or NO_GT
    power_w: np.ndarray  # (K, N) W
    throughput_bits_per_hz: float
    history: list[IterationRecord] = field(default_factory=list)
    check: dict = field(default_factory=lambda: {"feasible": None, "violations": []})
    solver: dict = field(default_factory=dict)
    scenario_document: dict = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)
    converged: bool | None = None
    bound: dict | None = None  # mavplan.bound.ThroughputBound.to_json(plan): the upper bound and the gap (extension)
    effort: str | None = None  # "quick" (the default optimizer) or "thorough" (mavplan.optimize.search) (extension)

    @property
    def n_slots(self) -> int:
        return int(self.schedule.shape[0])

    def to_json(self) -> dict[str, Any]:
        schedule = [
            {u: (self.gt_names[k] if k != NO_GT else None) for u, k in zip(self.uav_names, row.tolist())}
            for row in self.schedule
        ]
        return {
            "version": SOLUTION_VERSION,
            "scenario": self.scenario_name,
            "scheme": self.scheme,
            "slot_s": self.slot_s,
            "uavs": [
                {"name": name, "trajectory_enu_m": np.round(self.trajectories[u], 6).tolist()}
                for u, name in enumerate(self.uav_names)
            ],
            "ground_terminals": list(self.gt_names),
            "schedule": schedule,
            "power_w": {g: self.power_w[k].tolist() for k, g in enumerate(self.gt_names)},
            "throughput_bits_per_hz": self.throughput_bits_per_hz,
            "history": [h.to_json() for h in self.history],
            "check": self.check,
            "solver": self.solver,
            "converged": self.converged,
            "notes": list(self.notes),
            **({"bound": self.bound} if self.bound is not None else {}),
            **({"effort": self.effort} if self.effort is not None else {}),
            "scenario_document": self.scenario_document,
        }


def write_solution(solution: Solution, path: str | Path) -> Path:
    """Write ``solution.json`` atomically."""
    return write_json(path, solution.to_json())


def read_solution(path: str | Path) -> Solution:
    """Read and check a ``solution.json`` (raises InputError naming the bad key)."""
    p = Path(path)
    if p.is_dir():
        p = p / "solution.json"
    if not p.is_file():
        raise InputError(Problem("SOLUTION", str(path), "a solution.json file or a directory holding one"))
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise InputError(Problem(f"line {exc.lineno}", exc.msg, "valid JSON"), str(p)) from None
    return solution_from_json(data, source=str(p))


def solution_from_json(data: Any, source: str | None = None) -> Solution:
    """Build a :class:`Solution` from the parsed JSON document, checking shapes and names."""
    problems: list[Problem] = []

    def need(key: str, kind, expected: str):
        if not isinstance(data, dict) or key not in data:
            problems.append(Problem(key, None, f"this required key ({expected})"))
            return None
        if not isinstance(data[key], kind):
            problems.append(Problem(key, data[key], expected))
            return None
        return data[key]

    if not isinstance(data, dict):
        raise InputError(Problem("", type(data).__name__, "a JSON object"), source)
    version = data.get("version")
    if version != SOLUTION_VERSION:
        raise InputError(Problem("version", version, f"{SOLUTION_VERSION}"), source)
    name = need("scenario", str, "the scenario name")
    scheme = need("scheme", str, "joint, no-opt or only-traj")
    slot = need("slot_s", (int, float), "the slot length in s")
    uavs = need("uavs", list, "a list of {name, trajectory_enu_m}")
    gts = need("ground_terminals", list, "a list of ground terminal names")
    sched = need("schedule", list, "a list of N {uav: gt|null} maps")
    power = need("power_w", dict, "a map gt -> N powers in W")
    thr = need("throughput_bits_per_hz", (int, float), "a number")
    if problems:
        raise InputError(problems, source)

    uav_names: list[str] = []
    for i, u in enumerate(uavs):
        name = u.get("name") if isinstance(u, dict) else None
        if not isinstance(name, str):
            problems.append(Problem(f"uavs[{i}].name", name, "the UAV's name (a string)"))
        uav_names.append(str(name))
    trajectories = []
    for i, u in enumerate(uavs):
        try:
            t = np.asarray(u["trajectory_enu_m"], dtype=float)
        except (KeyError, TypeError, ValueError):
            problems.append(Problem(f"uavs[{i}].trajectory_enu_m", None, "an (N+1) x 3 array of metres"))
            continue
        if t.ndim != 2 or t.shape[1] != 3 or t.shape[0] != len(sched) + 1 or not np.all(np.isfinite(t)):
            problems.append(Problem(f"uavs[{i}].trajectory_enu_m", f"shape {t.shape}", f"({len(sched) + 1}, 3) finite metres"))
        trajectories.append(t)
    gt_index = {g: k for k, g in enumerate(gts)}
    schedule = np.full((len(sched), len(uavs)), NO_GT, dtype=int)
    for n, row in enumerate(sched):
        if not isinstance(row, dict):
            problems.append(Problem(f"schedule[{n}]", row, "a map uav -> gt name or null"))
            continue
        for u, uname in enumerate(uav_names):
            g = row.get(uname)
            if g is None:
                continue
            if g not in gt_index:
                problems.append(Problem(f"schedule[{n}].{uname}", g, f"one of {list(gts)} or null"))
            else:
                schedule[n, u] = gt_index[g]
    power_w = np.zeros((len(gts), len(sched)))
    for k, g in enumerate(gts):
        values = power.get(g)
        arr = np.asarray(values if values is not None else [], dtype=float)
        if arr.shape != (len(sched),) or not np.all(np.isfinite(arr)):
            problems.append(Problem(f"power_w.{g}", f"{len(arr)} values", f"{len(sched)} finite powers in W"))
        else:
            power_w[k] = arr
    if problems:
        raise InputError(problems, source)
    history = [
        IterationRecord(
            iteration=int(h.get("iteration", i)),
            throughput_bits_per_hz=float(h.get("throughput_bits_per_hz", float("nan"))),
            seconds=float(h.get("seconds", 0.0)),
            relative_change=h.get("relative_change"),
            sca_steps=int(h.get("sca_steps", 0)),
        )
        for i, h in enumerate(data.get("history", []))
    ]
    return Solution(
        scenario_name=name,
        scheme=scheme,
        slot_s=float(slot),
        uav_names=uav_names,
        trajectories=np.array(trajectories),
        gt_names=list(gts),
        schedule=schedule,
        power_w=power_w,
        throughput_bits_per_hz=float(thr),
        history=history,
        check=data.get("check", {}),
        solver=data.get("solver", {}),
        scenario_document=data.get("scenario_document", {}),
        notes=list(data.get("notes", [])),
        converged=data.get("converged"),
        bound=data.get("bound") if isinstance(data.get("bound"), dict) else None,
        effort=data.get("effort") if isinstance(data.get("effort"), str) else None,
    )


def scenario_of(solution: Solution, source: str | None = None):
    """The effective :class:`~mavplan.scenario.Scenario` a solution was planned for."""
    from mavplan.scenario import parse_scenario

    if not solution.scenario_document:
        raise InputError(Problem("scenario_document", None, "the embedded scenario (re-run mavplan plan)"), source)
    return parse_scenario(solution.scenario_document, source=source or "solution.json:scenario_document")
