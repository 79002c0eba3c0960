"""Parameter sweeps: a grid of scenarios solved in parallel, one CSV, one figure.

A sweep file (``SWEEP.yaml``) names a base scenario and what to change in it::

    version: 1                      # optional
    name: fig9                      # optional; default: the file's stem
    base: paper.yaml                # relative to the sweep file
    overrides:                      # optional: applied to every point first
      no_angle: true
    grid:                           # required: the Cartesian product of these
      time.horizon: [10, 15, 20, 25, 30]
    x: time.horizon                 # optional: the figure's x axis (default: first grid key)
    variants:                       # optional: named curves, crossed with the grid
      "No error exists": {scheme: joint, radius_scale: 0}
      "Joint Q=(30,60)": {scheme: joint}
      "Joint Q=(30,90)": {scheme: joint, "jammers[j2].radius": 90}
      "No opt.": {scheme: no-opt}
      "Only Tra.": {scheme: only-traj}
    schemes: [joint, no-opt]        # optional: instead of variants (one curve per scheme),
                                    # or crossed with them (variants then must not set scheme)
    plot: {title: "...", xlabel: "...", ylabel: "..."}   # optional

**Key paths** reach any key of the scenario document *after its defaults are
filled in* (so ``solver.sca_steps`` works even when the base file leaves it
out): dot-separated mapping keys, and after a list key one selector in
brackets, ``[1]`` (0-based index, as in error messages), ``[*]`` (every
element) or ``[j2]`` (the element whose ``name`` is ``j2``).  Examples:
``time.horizon``, ``jammers[*].power``, ``jammers[1].radius``,
``uavs[uav1].end[2]``, ``limits.turn_max_deg``.  A path that does not exist in
the base scenario is an error of the sweep file (exit 2); a value the scenario
rejects (a negative horizon) makes that one point fail, recorded in the CSV.

**Special keys** (not paths) map to the optimizer's options, as on ``mavplan plan``:
``scheme`` (joint | no-opt | only-traj, default joint), ``radius_scale``
(multiplies every jammer radius; 0 = "No error exists"), ``no_angle`` (true:
``alpha_max = 180``, ``phi_max = 90``), ``uavs_count`` (keep the first n UAVs).

Settings apply in the order overrides, variant, grid; a key may appear in only
one of the three.  Each point is identified by a stable hash of the base
scenario, its variant label and its settings: a restarted sweep skips points
already in its CSV (``retry_failed`` re-runs the failed ones).

Points run in parallel on Dask: a local cluster of worker processes by default,
or an existing cluster through its scheduler address.  Workers need ``mavplan``
importable.
"""

from __future__ import annotations

import copy
import csv
import hashlib
import io
import itertools
import json
import logging
import math
import os
import re
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mavplan.errors import InputError, JobError, Problem
from mavplan.fileio import read_yaml, write_bytes, write_text

SWEEP_VERSION = 1
SCHEMES = ("joint", "no-opt", "only-traj")
SPECIAL_KEYS = ("scheme", "radius_scale", "no_angle", "uavs_count")
TOP_LEVEL_KEYS = ("version", "name", "base", "overrides", "grid", "x", "variants", "schemes", "plot")
PLOT_KEYS = ("title", "xlabel", "ylabel")

#: Columns of the results CSV after the grid columns.
RESULT_COLUMNS = ("throughput_bits_per_hz", "iterations", "seconds", "feasible", "error")

Optimizer = Callable[[Any, str], Any]  # (Scenario, scheme) -> Solution
Checker = Callable[[Any, Any], Any]  # (Solution, Scenario) -> report with .feasible


# --------------------------------------------------------------------------- key paths


_SEGMENT = re.compile(r"([A-Za-z_][A-Za-z0-9_]*)((?:\[[^\[\]]+\])*)")
_SELECTOR = re.compile(r"\[([^\[\]]+)\]")


@dataclass(frozen=True)
class KeyPath:
    """A parsed key path: mapping keys (str) and list selectors (int index, ``"*"``, or ``("name", x)``)."""

    text: str
    steps: tuple

    @classmethod
    def parse(cls, text: str) -> KeyPath:
        """Parse ``jammers[*].power`` etc.; raises ValueError with what is wrong."""
        if not isinstance(text, str) or not text:
            raise ValueError("a key path such as time.horizon or jammers[1].radius")
        steps: list = []
        for part in text.split("."):
            m = _SEGMENT.fullmatch(part)
            if m is None:
                raise ValueError(
                    "a key path of dot-separated keys, each optionally followed by [index], [*] or [name]"
                )
            steps.append(m.group(1))
            for selector in _SELECTOR.findall(m.group(2)):
                selector = selector.strip()
                if selector == "*":
                    steps.append("*")
                elif re.fullmatch(r"-?\d+", selector):
                    index = int(selector)
                    if index < 0:
                        raise ValueError("a 0-based list index >= 0")
                    steps.append(index)
                else:
                    steps.append(("name", selector))
        return cls(text, tuple(steps))

    def assign(self, document: Any, value: Any) -> int:
        """Set every key this path reaches in ``document`` to a copy of ``value``; returns how many.

        Raises LookupError naming the step that does not exist.
        """
        return _assign(document, self.steps, value, where="")


def _describe(step) -> str:
    if isinstance(step, str) and step != "*":
        return f".{step}"
    if step == "*":
        return "[*]"
    if isinstance(step, tuple):
        return f"[{step[1]}]"
    return f"[{step}]"


def _assign(node: Any, steps: tuple, value: Any, where: str) -> int:
    step, rest = steps[0], steps[1:]
    here = (where + _describe(step)).lstrip(".")
    if isinstance(step, str) and step != "*":
        if not isinstance(node, dict):
            raise LookupError(f"{where or '<top>'} is {type(node).__name__}, not a mapping with key {step!r}")
        if step not in node:
            keys = ", ".join(sorted(node)) or "none"
            raise LookupError(f"no key {step!r} at {where or '<top>'} (keys there: {keys})")
        targets: list[tuple[Any, Any]] = [(node, step)]
    else:
        if not isinstance(node, list):
            raise LookupError(f"{where or '<top>'} is {type(node).__name__ if node is not None else 'null'}, not a list")
        if step == "*":
            targets = [(node, i) for i in range(len(node))]
            if not targets:
                raise LookupError(f"{where} is an empty list")
        elif isinstance(step, tuple):
            found = [i for i, item in enumerate(node) if isinstance(item, dict) and item.get("name") == step[1]]
            if not found:
                names = [item.get("name") for item in node if isinstance(item, dict)]
                raise LookupError(f"no element named {step[1]!r} in {where} (names: {names})")
            targets = [(node, found[0])]
        else:
            if step >= len(node):
                raise LookupError(f"index {step} out of range: {where} has {len(node)} elements")
            targets = [(node, step)]
    count = 0
    for container, key in targets:
        if rest:
            count += _assign(container[key], rest, value, here)
        else:
            container[key] = copy.deepcopy(value)
            count += 1
    return count


# --------------------------------------------------------------------------- the sweep file


@dataclass(frozen=True)
class Variant:
    """A named curve: settings shared by every grid point of that curve."""

    label: str
    settings: dict[str, Any]


@dataclass(frozen=True)
class SweepPoint:
    """One scenario to solve: its curve, its grid values, and every setting in application order."""

    point_id: str
    variant: str
    grid_values: dict[str, Any]
    settings: tuple[tuple[str, Any], ...]

    @property
    def scheme(self) -> str:
        return dict(self.settings).get("scheme", "joint")


@dataclass(frozen=True)
class SweepSpec:
    """A validated sweep file."""

    name: str
    source: str
    base_path: Path
    base_document: dict  # the base scenario with its defaults filled in
    overrides: dict[str, Any]
    grid: dict[str, list]
    x: str
    variants: tuple[Variant, ...]
    title: str | None = None
    xlabel: str | None = None
    ylabel: str | None = None

    def points(self) -> list[SweepPoint]:
        """Every (variant, grid combination), variants outermost, grid in file order."""
        keys = list(self.grid)
        base_hash = _canonical(self.base_document)
        out = []
        for variant in self.variants:
            for combo in itertools.product(*(self.grid[k] for k in keys)):
                grid_values = dict(zip(keys, combo))
                settings = tuple(self.overrides.items()) + tuple(variant.settings.items()) + tuple(grid_values.items())
                digest = hashlib.sha256(
                    _canonical({"base": base_hash, "variant": variant.label, "settings": [list(s) for s in settings]}).encode()
                ).hexdigest()[:16]
                out.append(SweepPoint(digest, variant.label, grid_values, settings))
        return out


def _canonical(data: Any) -> str:
    return json.dumps(data, sort_keys=True, separators=(",", ":"), default=str)


def _check_setting(key: Any, value: Any, where: str, base_document: dict, n_uavs: int) -> list[Problem]:
    """Problems with one ``key: value`` setting of the sweep file (special key or key path)."""
    if not isinstance(key, str):
        return [Problem(where, key, "a key path (string) or one of " + ", ".join(SPECIAL_KEYS))]
    path = f"{where}.{key}" if where else key
    if key == "scheme":
        if value not in SCHEMES:
            return [Problem(path, value, "one of " + ", ".join(SCHEMES))]
        return []
    if key == "radius_scale":
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
            return [Problem(path, value, "a finite number >= 0 (multiplies every jammer radius)")]
        return []
    if key == "no_angle":
        if not isinstance(value, bool):
            return [Problem(path, value, "true or false")]
        return []
    if key == "uavs_count":
        if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= n_uavs:
            return [Problem(path, value, f"an integer from 1 to {n_uavs} (the base scenario's UAVs)")]
        return []
    try:
        KeyPath.parse(key).assign(copy.deepcopy(base_document), value)
    except ValueError as exc:
        return [Problem(path, key, str(exc))]
    except LookupError as exc:
        return [Problem(path, key, f"a key path that exists in the base scenario: {exc}")]
    return []


def parse_sweep(document: Any, *, source: str, base_dir: Path) -> SweepSpec:
    """Validate a parsed sweep document (raises InputError listing every problem)."""
    from mavplan.scenario import load_scenario

    if not isinstance(document, dict):
        raise InputError(Problem("", type(document).__name__, "a mapping with base and grid"), source)
    problems: list[Problem] = []
    for key in document:
        if key not in TOP_LEVEL_KEYS:
            problems.append(Problem(str(key), document[key], "no such key; sweep keys are " + ", ".join(TOP_LEVEL_KEYS)))
    if document.get("version", SWEEP_VERSION) != SWEEP_VERSION:
        problems.append(Problem("version", document.get("version"), str(SWEEP_VERSION)))
    name = document.get("name", Path(source).stem)
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9_.-]+", name):
        problems.append(Problem("name", name, "a name of letters, digits, '_', '.', '-' (used for file names)"))

    base = document.get("base")
    base_document: dict | None = None
    base_path = Path()
    if not isinstance(base, str) or not base:
        problems.append(Problem("base", base, "the path of the base scenario YAML, relative to the sweep file"))
    else:
        base_path = (base_dir / base).resolve()
        try:
            base_document = load_scenario(base_path).document
        except InputError as exc:
            problems.extend(Problem(f"base ({base}): {p.path}", p.value, p.expected) for p in exc.problems)
    if base_document is None:  # nothing else can be checked without the base scenario
        raise InputError(problems, source)
    n_uavs = len(base_document["uavs"])

    def settings_of(section: str, value: Any) -> dict[str, Any]:
        if value is None:
            return {}
        if not isinstance(value, dict):
            problems.append(Problem(section, value, "a mapping of key path or special key -> value"))
            return {}
        for key, v in value.items():
            problems.extend(_check_setting(key, v, section, base_document, n_uavs))
        return dict(value)

    overrides = settings_of("overrides", document.get("overrides"))

    grid_doc = document.get("grid")
    grid: dict[str, list] = {}
    if not isinstance(grid_doc, dict) or not grid_doc:
        problems.append(Problem("grid", grid_doc, "a non-empty mapping of key path -> list of values"))
    else:
        for key, values in grid_doc.items():
            if not isinstance(values, list) or not values:
                problems.append(Problem(f"grid.{key}", values, "a non-empty list of values"))
                continue
            if key in SPECIAL_KEYS:  # every value must be a valid option
                for i, v in enumerate(values):
                    for problem in _check_setting(key, v, "grid", base_document, n_uavs):
                        problems.append(Problem(f"{problem.path}[{i}]", problem.value, problem.expected))
            else:  # the path must exist; the values are the scenario's to judge, per point
                problems.extend(_check_setting(key, values[0], "grid", base_document, n_uavs))
            if len({_canonical(v) for v in values}) != len(values):
                problems.append(Problem(f"grid.{key}", values, "distinct values"))
            grid[str(key)] = list(values)

    variants: list[Variant] = []
    variants_doc = document.get("variants")
    if variants_doc is not None:
        if not isinstance(variants_doc, dict) or not variants_doc:
            problems.append(Problem("variants", variants_doc, "a non-empty mapping of curve label -> settings"))
        else:
            for label, settings in variants_doc.items():
                if not isinstance(label, str) or not label.strip():
                    problems.append(Problem("variants", label, "a non-empty curve label"))
                    continue
                variants.append(Variant(label, settings_of(f"variants.{label}", settings if settings is not None else {})))

    schemes = document.get("schemes")
    if schemes is not None:
        if not isinstance(schemes, list) or not schemes or any(s not in SCHEMES for s in schemes):
            problems.append(Problem("schemes", schemes, "a non-empty list of " + ", ".join(SCHEMES)))
            schemes = None
        elif len(set(schemes)) != len(schemes):
            problems.append(Problem("schemes", schemes, "distinct schemes"))
            schemes = None
    if schemes and variants:
        for v in variants:
            if "scheme" in v.settings:
                problems.append(Problem(f"variants.{v.label}.scheme", v.settings["scheme"], "no scheme here when schemes: is given (they are crossed)"))
        variants = [Variant(f"{v.label} ({s})", {**v.settings, "scheme": s}) for v in variants for s in schemes]
    elif schemes:
        variants = [Variant(s, {"scheme": s}) for s in schemes]
    elif not variants:
        variants = [Variant("joint", {"scheme": "joint"})]

    sections = [("overrides", overrides), ("grid", grid)] + [(f"variants.{v.label}", v.settings) for v in variants]
    seen: dict[str, str] = {}
    for section, settings in sections:
        for key in settings:
            if key in seen and seen[key] != section and not (seen[key].startswith("variants.") and section.startswith("variants.")):
                problems.append(Problem(f"{section}.{key}", settings[key], f"a key set in one place only (also in {seen[key]})"))
            seen.setdefault(key, section)

    x = document.get("x", next(iter(grid), None))
    if grid and x not in grid:
        problems.append(Problem("x", x, "one of the grid keys " + ", ".join(grid)))

    plot = document.get("plot") or {}
    if not isinstance(plot, dict):
        problems.append(Problem("plot", plot, "a mapping with title, xlabel, ylabel"))
        plot = {}
    for key, value in plot.items():
        if key not in PLOT_KEYS:
            problems.append(Problem(f"plot.{key}", value, "no such key; plot keys are " + ", ".join(PLOT_KEYS)))
        elif not isinstance(value, str):
            problems.append(Problem(f"plot.{key}", value, "a string"))

    if problems:
        raise InputError(problems, source)
    return SweepSpec(
        name=name,
        source=source,
        base_path=base_path,
        base_document=base_document,
        overrides=overrides,
        grid=grid,
        x=str(x),
        variants=tuple(variants),
        title=plot.get("title"),
        xlabel=plot.get("xlabel"),
        ylabel=plot.get("ylabel"),
    )


def load_sweep(path: str | Path) -> SweepSpec:
    """Read and validate ``SWEEP.yaml`` (raises InputError)."""
    p = Path(path)
    document = read_yaml(p, argument="SWEEP", what="sweep YAML file")
    return parse_sweep(document, source=str(p), base_dir=p.parent)


# --------------------------------------------------------------------------- one point


@dataclass
class PointResult:
    """What one point produced; ``error`` set (and the numbers None) when it failed."""

    point_id: str
    throughput_bits_per_hz: float | None = None
    iterations: int | None = None
    seconds: float | None = None
    feasible: bool | None = None
    error: str | None = None


def point_scenario(base_document: dict, settings: Sequence[tuple[str, Any]]):
    """The scenario of one point: base + key-path settings, parsed, then the special options.

    Raises InputError when the scenario rejects a value.
    """
    from mavplan.scenario import parse_scenario

    doc = copy.deepcopy(base_document)
    special = {k: v for k, v in settings if k in SPECIAL_KEYS}
    for key, value in settings:
        if key not in SPECIAL_KEYS:
            KeyPath.parse(key).assign(doc, value)
    if "uavs_count" in special:
        keep = doc["uavs"][: special["uavs_count"]]
        doc["uavs"] = keep
        names = {u["name"] for u in keep}
        initial = doc.get("initial") or {}
        if initial.get("association"):
            initial["association"] = {u: g for u, g in initial["association"].items() if u in names}
    scenario = parse_scenario(doc, source="sweep point")
    if special.get("radius_scale") is not None:
        scenario = scenario.with_radius_scale(float(special["radius_scale"]))
    if special.get("no_angle"):
        scenario = scenario.without_angle_limits()
    return scenario


def _feasible_of(report: Any) -> bool | None:
    if report is None:
        return None
    if isinstance(report, dict):
        value = report.get("feasible")
    else:
        value = getattr(report, "feasible", None)
    return None if value is None else bool(value)


def _error_text(exc: BaseException) -> str:
    if isinstance(exc, InputError):
        return "; ".join(exc.render().splitlines())
    text = str(exc).strip().replace("\n", " ")
    return f"{type(exc).__name__}: {text}" if text else type(exc).__name__


def run_point(
    point_id: str,
    base_document: dict,
    settings: Sequence[tuple[str, Any]],
    optimizer: Optimizer | None = None,
    checker: Checker | None = None,
) -> PointResult:
    """Solve one point and check it; never raises (a failure is returned as ``error``).

    ``optimizer(scenario, scheme)`` defaults to :func:`mavplan.optimize.optimize`,
    ``checker(solution, scenario)`` to :func:`mavplan.check.check_solution`;
    both are resolved here, in the worker process.
    """
    try:
        scheme = dict(settings).get("scheme", "joint")
        scenario = point_scenario(base_document, settings)
        if optimizer is None:
            from mavplan.optimize import optimize

            optimizer = optimize
        if checker is None:
            from mavplan.check import check_solution

            checker = check_solution
        start = time.perf_counter()
        solution = optimizer(scenario, scheme)
        seconds = time.perf_counter() - start
        feasible = _feasible_of(checker(solution, scenario))
        history = getattr(solution, "history", None) or []
        iterations = max((h.iteration for h in history), default=0)
        return PointResult(point_id, float(solution.throughput_bits_per_hz), int(iterations), seconds, feasible)
    except Exception as exc:  # a failed point is data, not the end of the sweep
        return PointResult(point_id, error=_error_text(exc))


# --------------------------------------------------------------------------- results table


def csv_columns(spec: SweepSpec) -> list[str]:
    return ["point_id", "variant", "scheme", *spec.grid, "settings", *RESULT_COLUMNS]


def result_row(spec: SweepSpec, point: SweepPoint, result: PointResult) -> dict[str, str]:
    """One CSV row: the point's parameters (JSON-encoded values) and its result."""
    row = {
        "point_id": point.point_id,
        "variant": point.variant,
        "scheme": point.scheme,
        "settings": _canonical(dict(point.settings)),
    }
    for key in spec.grid:
        row[key] = json.dumps(point.grid_values[key])
    row["throughput_bits_per_hz"] = "" if result.throughput_bits_per_hz is None else repr(result.throughput_bits_per_hz)
    row["iterations"] = "" if result.iterations is None else str(result.iterations)
    row["seconds"] = "" if result.seconds is None else f"{result.seconds:.3f}"
    row["feasible"] = "" if result.feasible is None else str(result.feasible).lower()
    row["error"] = result.error or ""
    return row


def read_results(path: Path) -> dict[str, dict[str, str]]:
    """Rows of an existing results CSV by point id (empty when there is none)."""
    if not path.is_file():
        return {}
    with path.open(newline="", encoding="utf-8") as handle:
        return {row["point_id"]: row for row in csv.DictReader(handle) if row.get("point_id")}


def write_results(path: Path, spec: SweepSpec, rows: dict[str, dict[str, str]]) -> None:
    """Rewrite the whole CSV atomically: this sweep's points in plan order, then rows of other points."""
    columns = csv_columns(spec)
    order = {p.point_id: i for i, p in enumerate(spec.points())}
    ordered = sorted(rows.values(), key=lambda r: order.get(r["point_id"], len(order)))
    extra = [c for r in ordered for c in r if c not in columns]
    columns += list(dict.fromkeys(extra))
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, restval="", lineterminator="\n")
    writer.writeheader()
    writer.writerows(ordered)
    write_text(path, buffer.getvalue())


# --------------------------------------------------------------------------- running


@dataclass
class SweepOutcome:
    """What a call of :func:`run_sweep` did."""

    csv_path: Path
    figure_path: Path | None
    total: int  # points in the sweep
    already_done: int  # found in the CSV and skipped
    executed: list[str] = field(default_factory=list)  # point ids run by this call
    failed: list[str] = field(default_factory=list)  # point ids of this sweep whose row has an error
    rows: dict[str, dict[str, str]] = field(default_factory=dict)


def check_scheduler_address(address: str) -> None:
    """Raise InputError unless ``address`` is a Dask scheduler address (``tcp://HOST:PORT``, ``HOST:PORT``...).

    Checked before any connection: a malformed address makes dask's Client fail
    half-built (and print a traceback when it is collected).
    """
    from distributed.comm.addressing import parse_address, parse_host_port
    from distributed.comm.registry import get_backend

    expected = "a Dask scheduler address such as tcp://127.0.0.1:8786 (scheme tcp, tls, ws, wss or inproc, and a port)"
    try:
        scheme, location = parse_address(address)
        get_backend(scheme)
        if scheme != "inproc":
            _host, port = parse_host_port(location)
            if not 0 < int(port) < 65536:
                raise ValueError(f"port {port} out of range")
    except (ValueError, TypeError):
        raise InputError(Problem("--scheduler", address, expected)) from None


class _Client:
    """A Dask client: on a new local cluster of processes, or on the cluster at ``address``."""

    def __init__(self, address: str | None, workers: int | None, n_tasks: int):
        from dask.distributed import Client, LocalCluster

        self.cluster = None
        if address:
            try:
                self.client = Client(address, timeout="10s")
            except (OSError, TimeoutError) as exc:
                raise JobError(f"cannot reach the Dask scheduler at {address}: {exc}") from None
        else:
            n = workers or max(1, min(os.cpu_count() or 1, n_tasks))
            self.cluster = LocalCluster(
                n_workers=n, threads_per_worker=1, processes=True, host="127.0.0.1", dashboard_address="127.0.0.1:0",
                silence_logs=logging.ERROR,  # a cancelled point (Ctrl-C) is not worth a worker WARNING on the terminal
            )
            self.client = Client(self.cluster)

    def close(self) -> None:
        self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def scatter_base(client: Any, document: dict) -> Any:
    """Put the base scenario document on every worker as ONE value under a key of this run's own.

    Returns the Dask future the points depend on.  Dask's ``scatter`` takes a
    dict as a mapping *key -> value*: given the document itself it scatters each
    top-level section under its own name (``"uavs"``, ``"time"``...), keys that
    every sweep on the cluster shares whatever its base.  The clean-up of an
    earlier sweep (a Ctrl-C'd one, say) then frees those keys on the workers
    after a restart has scattered them again, and the restart's points are
    cancelled ("lost dependencies"); two sweeps of different bases at once
    would even read each other's sections.  Wrapped in a list with
    ``hash=False`` the document is one value under a fresh ``dict-<uuid>`` key.
    """
    (base,) = client.scatter([document], broadcast=True, hash=False)
    return base


def run_sweep(
    spec: SweepSpec,
    out_dir: str | Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    limit: int | None = None,
    retry_failed: bool = False,
    fresh: bool = False,
    optimizer: Optimizer | None = None,
    checker: Checker | None = None,
    progress: bool = True,
    figure: bool = True,
) -> SweepOutcome:
    """Run the points missing from ``out_dir/<name>.csv`` and redraw ``<name>.png``.

    Every completed point rewrites the CSV atomically, so an interrupted sweep
    keeps what it finished and a restart runs only the rest.  ``limit`` caps how
    many points this call runs; ``fresh`` ignores the existing CSV (after the
    optimizer changed: point ids hash the inputs, not the code).
    """
    if scheduler is not None:
        check_scheduler_address(scheduler)
    out = Path(out_dir)
    csv_path = out / f"{spec.name}.csv"
    rows = {} if fresh else read_results(csv_path)
    points = spec.points()
    by_id = {p.point_id: p for p in points}

    def done(point: SweepPoint) -> bool:
        row = rows.get(point.point_id)
        return row is not None and not (retry_failed and row.get("error"))

    todo = [p for p in points if not done(p)]
    outcome = SweepOutcome(csv_path, None, len(points), len(points) - len(todo))
    if limit is not None:
        todo = todo[: max(0, limit)]
    if todo:
        for result in _execute(spec, todo, scheduler, workers, optimizer, checker, progress):
            rows[result.point_id] = result_row(spec, by_id[result.point_id], result)
            write_results(csv_path, spec, rows)
            outcome.executed.append(result.point_id)
    elif not csv_path.exists():
        write_results(csv_path, spec, rows)
    outcome.rows = rows
    outcome.failed = [p.point_id for p in points if rows.get(p.point_id, {}).get("error")]
    if figure:
        outcome.figure_path = write_bytes(out / f"{spec.name}.png", sweep_figure_png(spec, rows))
    return outcome


def _execute(
    spec: SweepSpec,
    todo: list[SweepPoint],
    scheduler: str | None,
    workers: int | None,
    optimizer: Optimizer | None,
    checker: Checker | None,
    progress: bool,
) -> Iterator[PointResult]:
    """Yield each point's result as it completes on the Dask cluster."""
    from dask.distributed import as_completed
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    client = _Client(scheduler, workers, len(todo))
    try:
        base = scatter_base(client.client, spec.base_document)
        futures = {
            client.client.submit(run_point, p.point_id, base, p.settings, optimizer, checker, pure=False): p
            for p in todo
        }
        bar = Progress(
            TextColumn(f"sweep {spec.name}"), BarColumn(), MofNCompleteColumn(),
            TextColumn("{task.fields[last]}"), TimeElapsedColumn(), TimeRemainingColumn(),
            disable=not progress,
        )
        with bar:
            task = bar.add_task("points", total=len(todo), last="")
            try:
                for future in as_completed(futures):
                    point = futures[future]
                    try:
                        result = future.result()
                    except Exception as exc:  # the worker itself died or the task could not run
                        result = PointResult(point.point_id, error=_error_text(exc))
                    shown = "failed" if result.error else f"{result.throughput_bits_per_hz:.2f} bit/Hz"
                    bar.update(task, advance=1, last=f"{point.variant}, {_grid_label(point)}: {shown}")
                    yield result
            finally:
                for future in futures:
                    future.cancel()
    finally:
        client.close()


def _grid_label(point: SweepPoint) -> str:
    return ", ".join(f"{k}={v}" for k, v in point.grid_values.items())


# --------------------------------------------------------------------------- the figure


def sweep_figure(spec: SweepSpec, rows: dict[str, dict[str, str]]):
    """Throughput against the swept parameter, one curve per variant (and per other grid value).

    Failed points are left out; infeasible ones are drawn hollow.
    """
    from matplotlib.figure import Figure

    fig = Figure(figsize=(8.0, 5.5))
    ax = fig.add_subplot()
    other_keys = [k for k in spec.grid if k != spec.x]
    curves: dict[str, list[tuple[Any, float, bool]]] = {}
    for point in spec.points():
        row = rows.get(point.point_id)
        if row is None or row.get("error") or not row.get("throughput_bits_per_hz"):
            continue
        label = point.variant
        if other_keys:
            label += " (" + ", ".join(f"{k}={point.grid_values[k]}" for k in other_keys) + ")"
        curves.setdefault(label, []).append(
            (point.grid_values[spec.x], float(row["throughput_bits_per_hz"]), row.get("feasible") != "false")
        )
    markers = "osD^v<>ph*"
    numeric = all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in spec.grid[spec.x])
    categories = {_canonical(v): i for i, v in enumerate(spec.grid[spec.x])}
    for i, (label, values) in enumerate(curves.items()):
        values.sort(key=lambda t: t[0] if numeric else categories[_canonical(t[0])])
        xs = [v[0] if numeric else categories[_canonical(v[0])] for v in values]
        ys = [v[1] for v in values]
        line, = ax.plot(xs, ys, "-", marker=markers[i % len(markers)], label=label)
        hollow = [(x, y) for x, y, (_, _, ok) in zip(xs, ys, values) if not ok]
        if hollow:
            hx, hy = zip(*hollow)
            ax.plot(hx, hy, linestyle="", marker=markers[i % len(markers)], markersize=11,
                    markerfacecolor="white", markeredgecolor=line.get_color())
    if not numeric:
        ax.set_xticks(range(len(categories)), [str(v) for v in spec.grid[spec.x]])
    n_failed = sum(1 for p in spec.points() if rows.get(p.point_id, {}).get("error"))
    n_missing = sum(1 for p in spec.points() if p.point_id not in rows)
    notes = []
    if n_failed:
        notes.append(f"{n_failed} failed")
    if n_missing:
        notes.append(f"{n_missing} not run")
    if any(not ok for vals in curves.values() for *_, ok in vals):
        notes.append("hollow: checker found it infeasible")
    ax.set_xlabel(spec.xlabel or spec.x)
    ax.set_ylabel(spec.ylabel or "worst-case throughput (bit/Hz)")
    title = spec.title or f"Throughput against {spec.x}"
    ax.set_title(title + (f"\n({'; '.join(notes)})" if notes else ""))
    ax.grid(True, alpha=0.3)
    if curves:
        ax.legend(fontsize=8, loc="best")
    else:
        ax.text(0.5, 0.5, "no completed points", transform=ax.transAxes, ha="center")
    fig.tight_layout()
    return fig


def sweep_figure_png(spec: SweepSpec, rows: dict[str, dict[str, str]]) -> bytes:
    from mavplan.report import figure_png

    return figure_png(sweep_figure(spec, rows))
