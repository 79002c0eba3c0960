"""Scenario files (version 1, DESIGN.md): schema, loading, validation, units.

A scenario is read in two passes:

1. the *schema* (pydantic models in :mod:`mavplan.scenario_schema`) checks
   keys, types, ranges and NaN, and reports every problem at once with its key
   path (``uavs[1].start``).  A plain-Python fast path (``_FAST`` below)
   accepts the documents it is sure the schema accepts, with the schema's
   normalized result, so a valid file loads without importing pydantic; any
   other document goes to the schema, which accepts it or names its problems;
2. the *physics* check rejects fixed data that already break a constraint of
   MODEL.md (an end point out of reach in ``v_max T``, starts closer than
   ``d_min``, a start inside a jammer's uncertainty region...), before any solve.

The result is a frozen :class:`Scenario` whose positions are numpy arrays in
local ENU metres around ``origin`` (geodetic positions are converted with
:mod:`mavplan.geodesy`), powers in W, angles in degrees, times in seconds.
"""

from __future__ import annotations

import copy
import math
import re
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from mavplan.errors import InputError, Problem
from mavplan.fileio import read_yaml
from mavplan.geodesy import GeodeticOrigin, geodetic_to_enu

# --------------------------------------------------------------------------- the schema's fast path

_SCHEMA_MODELS = (
    "GeoPosition", "OriginModel", "TimeModel", "LimitsModel", "RadioModel", "LinkModel", "UavModel",
    "GroundTerminalModel", "JammerModel", "InitialModel", "SolverModel", "VehicleModel", "ScenarioModel",
)


def __getattr__(name: str):
    """The pydantic models (``mavplan.scenario.ScenarioModel``...) live in :mod:`mavplan.scenario_schema`, imported on use."""
    if name in _SCHEMA_MODELS:
        from mavplan import scenario_schema

        return getattr(scenario_schema, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


class _NotSure(Exception):
    """The fast path cannot vouch for this value: the pydantic schema decides (and words any problem)."""


_Check = Callable[[Any], Any]
_REQUIRED = object()
_MAX_EXACT_INT = 2**53  # larger ints are left to the schema (float conversion may round)


def _number(value: Any) -> float:
    """A strict finite number, as the schema's ``float`` stores it (ints become floats; bools are not numbers)."""
    if type(value) is float:
        if math.isfinite(value):
            return value
    elif type(value) is int and abs(value) <= _MAX_EXACT_INT:
        return float(value)
    raise _NotSure


def _float(*, ge: float | None = None, gt: float | None = None, le: float | None = None, lt: float | None = None) -> _Check:
    def check(value: Any) -> float:
        x = _number(value)
        if (ge is not None and not x >= ge) or (gt is not None and not x > gt) or (
                le is not None and not x <= le) or (lt is not None and not x < lt):
            raise _NotSure
        return x
    return check


def _int(*, ge: int, le: int) -> _Check:
    def check(value: Any) -> int:
        if type(value) is not int or not ge <= value <= le:
            raise _NotSure
        return value
    return check


def _str(*, min_length: int = 0, pattern: str | None = None) -> _Check:
    compiled = re.compile(pattern) if pattern is not None else None

    def check(value: Any) -> str:
        if type(value) is not str or len(value) < min_length or (compiled is not None and not compiled.fullmatch(value)):
            raise _NotSure
        return value
    return check


def _literal(*allowed: str | int) -> _Check:
    def check(value: Any) -> str | int:
        if type(value) not in (str, int) or value not in allowed:
            raise _NotSure
        return value
    return check


def _optional(inner: _Check) -> _Check:
    return lambda value: None if value is None else inner(value)


def _list(inner: _Check, *, min_length: int = 0, unique_names: bool = False) -> _Check:
    def check(value: Any) -> list:
        if type(value) is not list or len(value) < min_length:
            raise _NotSure
        items = [inner(v) for v in value]
        if unique_names and len({item["name"] for item in items}) != len(items):
            raise _NotSure
        return items
    return check


def _str_lists(value: Any) -> dict[str, list[str]]:
    if type(value) is not dict:
        raise _NotSure
    out = {}
    for key, names in value.items():
        if type(key) is not str or type(names) is not list or any(type(n) is not str for n in names):
            raise _NotSure
        out[key] = list(names)
    return out


def _model(**fields: tuple[_Check, Any]) -> _Check:
    """A mapping with exactly these keys (extra ones refused), in this order, defaults filled (deep copies)."""
    def check(value: Any) -> dict:
        if type(value) is not dict or not set(value) <= set(fields):
            raise _NotSure
        out = {}
        for name, (inner, default) in fields.items():
            if name in value:
                out[name] = inner(value[name])
            elif default is _REQUIRED:
                raise _NotSure
            else:
                out[name] = copy.deepcopy(default)
        return out
    return check


_GEO = _model(lat=(_float(ge=-90, le=90), _REQUIRED), lon=(_float(ge=-180, le=180), _REQUIRED), alt=(_float(), 0.0))


def _position(value: Any) -> list[float] | dict:
    """``[x, y, z]`` metres or ``{lat, lon, alt}``, as the schema's union stores either."""
    if type(value) is list:
        if len(value) != 3:
            raise _NotSure
        return [_number(v) for v in value]
    return _GEO(value)


_FIRMWARE = _literal("ardupilot", "px4")
_NAME = _str(min_length=1, pattern=r"[A-Za-z0-9_.-]+")
_VEHICLE = _model(
    firmware=(_FIRMWARE, "ardupilot"),
    type=(_literal("plane"), "plane"),
    cruise_speed=(_float(gt=0), 22.0),
    airspeed_min=(_float(gt=0), 10.0),
    airspeed_max=(_float(gt=0), 30.0),
    max_bank_deg=(_float(gt=0, lt=90), 45.0),
    max_climb_rate=(_float(gt=0), 5.0),
    groundspeed_ratio=(_float(ge=0.5, le=2.0), 1.0),
    wind_max=(_float(ge=0), 0.0),
    separation_margin=(_float(ge=0), 0.0),
    takeoff_alt=(_float(gt=0), 60.0),
    end=(_literal("loiter", "rtl", "land"), "loiter"),
    home=(_position, [0.0, 0.0, 0.0]),
)
_SOLVER = _model(
    tolerance=(_float(gt=0, lt=1), 1e-3),
    max_iterations=(_int(ge=1, le=1000), 30),
    sca_steps=(_int(ge=1, le=100), 10),
)
#: mavplan.scenario_schema.ScenarioModel as plain checks: same keys, order, constraints and defaults
#: (tests/test_scenario_fast.py compares the two field by field and on mutated documents).
_FAST = _model(
    version=(_literal(1), _REQUIRED),
    name=(_NAME, _REQUIRED),
    origin=(_model(lat=(_float(ge=-90, le=90), _REQUIRED), lon=(_float(ge=-180, le=180), _REQUIRED),
                   alt_amsl=(_float(), 0.0)),
            {"lat": -35.363261, "lon": 149.165230, "alt_amsl": 584.0}),
    time=(_model(horizon=(_float(gt=0), _REQUIRED), slot=(_float(gt=0), _REQUIRED)), _REQUIRED),
    limits=(_model(
        v_max=(_float(gt=0), _REQUIRED),
        v_min=(_float(ge=0), 0.0),
        h_min=(_float(), _REQUIRED),
        h_max=(_float(), _REQUIRED),
        d_min=(_float(ge=0), 0.0),
        jammer_margin=(_float(ge=0), 0.0),
        turn_max_deg=(_float(gt=0, le=180), 180.0),
        climb_max_deg=(_float(gt=0, le=90), 90.0),
    ), _REQUIRED),
    radio=(_model(
        p_mean=(_float(gt=0), _REQUIRED),
        p_peak=(_float(gt=0), _REQUIRED),
        noise_dbm_per_hz=(_float(), _REQUIRED),
        bandwidth_hz=(_float(gt=0), 1.0),
        beta0_db=(_float(), _REQUIRED),
    ), _REQUIRED),
    uavs=(_list(_model(
        name=(_NAME, _REQUIRED),
        start=(_position, _REQUIRED),
        end=(_position, _REQUIRED),
        link=(_optional(_model(url=(_str(), _REQUIRED), sysid=(_int(ge=1, le=255), 1), compid=(_int(ge=0, le=255), 1))), None),
        home=(_optional(_position), None),
        firmware=(_optional(_FIRMWARE), None),
    ), min_length=1, unique_names=True), _REQUIRED),
    ground_terminals=(_list(_model(name=(_str(min_length=1), _REQUIRED), position=(_position, _REQUIRED)),
                            min_length=1, unique_names=True), _REQUIRED),
    jammers=(_list(_model(
        name=(_str(min_length=1), _REQUIRED),
        position=(_position, _REQUIRED),
        radius=(_float(ge=0), _REQUIRED),
        power=(_float(ge=0), _REQUIRED),
    ), unique_names=True), []),
    initial=(_optional(_model(association=(_optional(_str_lists), None))), None),
    solver=(_SOLVER, _SOLVER({})),
    vehicle=(_VEHICLE, _VEHICLE({})),
)


def normalized_document(document: dict) -> dict:
    """The schema's normalized form of ``document`` (defaults filled, numbers as floats); raises InputError.

    The fast path answers when it can vouch for the document; otherwise the
    pydantic schema validates it (same result for a valid document, its
    problems for a bad one).
    """
    try:
        return _FAST(document)
    except _NotSure:
        pass
    from pydantic import ValidationError

    from mavplan.scenario_schema import schema_problems, validate_document

    try:
        return validate_document(document)
    except ValidationError as exc:
        raise InputError(schema_problems(exc)) from None


# --------------------------------------------------------------------------- the loaded scenario


@dataclass(frozen=True)
class Limits:
    """Kinematic and safety limits (m, m/s, degrees).

    ``v_min`` / ``v_max`` are the ground-speed band every stage plans and checks
    with (C9 / C2): the scenario's ``limits.v_min`` / ``limits.v_max``, narrowed
    by :func:`speed_band` when ``vehicle.wind_max`` > 0.  ``v_min_set`` /
    ``v_max_set`` keep the values as written (NaN: the same as the band).
    """

    v_max: float
    v_min: float
    h_min: float
    h_max: float
    d_min: float
    jammer_margin: float
    turn_max_deg: float
    climb_max_deg: float
    v_min_set: float = math.nan
    v_max_set: float = math.nan
    wind_max: float = 0.0  # m/s, the wind the band leaves room for

    def __post_init__(self) -> None:
        if math.isnan(self.v_min_set):
            object.__setattr__(self, "v_min_set", self.v_min)
        if math.isnan(self.v_max_set):
            object.__setattr__(self, "v_max_set", self.v_max)

    @property
    def narrowed_by_wind(self) -> bool:
        """True when ``vehicle.wind_max`` narrowed the band the scenario wrote."""
        return self.wind_max > 0 and (self.v_min != self.v_min_set or self.v_max != self.v_max_set)

    @property
    def has_turn_limit(self) -> bool:
        return self.turn_max_deg < 180.0

    @property
    def has_climb_limit(self) -> bool:
        return self.climb_max_deg < 90.0


@dataclass(frozen=True)
class Radio:
    """Radio parameters in linear units: W, linear gain at 1 m, Hz."""

    p_mean_w: float
    p_peak_w: float
    noise_w: float  # sigma^2 = N0 * B
    beta0: float
    bandwidth_hz: float


@dataclass(frozen=True)
class Link:
    """Where a UAV's autopilot is reached for upload (pymavlink URL, MAVLink ids)."""

    url: str
    sysid: int = 1
    compid: int = 1


@dataclass(frozen=True)
class Vehicle:
    """Airframe and mission-building settings (DESIGN.md ``vehicle:``)."""

    firmware: str
    type: str
    cruise_speed: float
    airspeed_min: float
    airspeed_max: float
    max_bank_deg: float
    max_climb_rate: float
    groundspeed_ratio: float  # ground speed / commanded airspeed, no wind (ArduPlane SITL 1.066)
    takeoff_alt: float
    end: str
    home_enu: np.ndarray  # (3,) m
    wind_max: float = 0.0  # m/s: the strongest wind the plan must stay flyable in (vehicle.wind_max)
    separation_margin: float = 0.0  # m: planned on top of limits.d_min for flight tracking error (vehicle.separation_margin)


@dataclass(frozen=True)
class SolverSettings:
    tolerance: float
    max_iterations: int
    sca_steps: int


@dataclass(frozen=True, eq=False)
class Scenario:
    """A validated scenario in local ENU metres (arrays are read-only)."""

    name: str
    origin: GeodeticOrigin
    horizon_s: float
    slot_s: float
    limits: Limits
    radio: Radio
    uav_names: tuple[str, ...]
    starts: np.ndarray  # (U, 3) m
    ends: np.ndarray  # (U, 3) m
    uav_links: tuple[Link | None, ...]
    uav_homes: np.ndarray  # (U, 3) m, each UAV's home (vehicle.home unless overridden)
    gt_names: tuple[str, ...]
    gt_positions: np.ndarray  # (K, 3) m
    jammer_names: tuple[str, ...]
    jammer_positions: np.ndarray  # (J, 3) m, the estimates c_j
    jammer_radii: np.ndarray  # (J,) m, Q_j
    jammer_powers: np.ndarray  # (J,) W, PJ_j
    initial_association: dict[str, tuple[str, ...]] | None
    solver: SolverSettings
    vehicle: Vehicle
    document: dict = field(repr=False, default_factory=dict)  # the validated YAML, for embedding
    uav_firmwares: tuple[str, ...] = ()  # per UAV: uavs[i].firmware, else vehicle.firmware (mixed fleets)

    @property
    def notes(self) -> list[str]:
        """Derived settings worth telling the user (the wind-narrowed speed band, the separation margin), one sentence each."""
        lim = self.limits
        out = []
        margin = self.vehicle.separation_margin
        if margin > 0 and self.n_uavs > 1:
            out.append(f"vehicle.separation_margin {margin:g} m: every pair planned at least {lim.d_min + margin:g} m apart "
                       f"(limits.d_min {lim.d_min:g} m + the margin), room for both aircraft's tracking error in flight; "
                       f"the check holds the plan to limits.d_min")
        if not lim.narrowed_by_wind:
            return out
        return out + [f"vehicle.wind_max {lim.wind_max:g} m/s: planned ground speeds {lim.v_min:.2f}..{lim.v_max:.2f} m/s "
                f"(limits.v_min..v_max {lim.v_min_set:g}..{lim.v_max_set:g} m/s), so that airspeeds "
                f"{self.vehicle.airspeed_min:g}..{self.vehicle.airspeed_max:g} m/s fly them in any wind up to "
                f"{lim.wind_max:g} m/s"]

    def firmware_of(self, u: int) -> str:
        """The firmware of UAV ``u`` ("ardupilot" or "px4")."""
        return self.uav_firmwares[u] if self.uav_firmwares else self.vehicle.firmware

    @property
    def n_slots(self) -> int:
        """N = T / dt."""
        return int(round(self.horizon_s / self.slot_s))

    @property
    def n_uavs(self) -> int:
        return len(self.uav_names)

    @property
    def n_gts(self) -> int:
        return len(self.gt_names)

    @property
    def n_jammers(self) -> int:
        return len(self.jammer_names)

    def with_radius_scale(self, scale: float) -> Scenario:
        """The same scenario with every jammer radius Q_j multiplied by ``scale`` (0 = no error).

        Larger regions can swallow a start or end point, so the physics checks
        run again: such a scale is bad input (InputError), rejected before any solve.
        """
        if not (scale >= 0 and math.isfinite(scale)):
            raise InputError(Problem("--radius-scale", scale, "a finite number >= 0"))
        doc = copy.deepcopy(self.document)
        for j in doc.get("jammers", []):
            j["radius"] = j["radius"] * scale
        scaled = replace(self, jammer_radii=_ro(self.jammer_radii * scale), document=doc)
        problems = physics_problems(scaled)
        if problems:
            raise InputError(problems, f"with --radius-scale {scale:g}")
        return scaled

    def for_planning(self) -> Scenario:
        """The scenario the optimizer plans with: every pair ``limits.d_min + vehicle.separation_margin`` apart.

        The margin is folded into ``limits.d_min`` (and set to 0, so a second call changes
        nothing); the document stays the user's, so a solution's embedded scenario, and the
        checker reading it, still judge C8 against ``limits.d_min``.  Without a margin (or with
        a single UAV) this is the scenario itself.
        """
        margin = self.vehicle.separation_margin
        if margin <= 0 or self.n_uavs < 2:
            return self
        return replace(self, limits=replace(self.limits, d_min=self.limits.d_min + margin),
                       vehicle=replace(self.vehicle, separation_margin=0.0))

    def without_angle_limits(self) -> Scenario:
        """The same scenario with no turning (180 deg) or climbing (90 deg) limit."""
        doc = copy.deepcopy(self.document)
        doc["limits"]["turn_max_deg"] = 180.0
        doc["limits"]["climb_max_deg"] = 90.0
        return replace(
            self,
            limits=replace(self.limits, turn_max_deg=180.0, climb_max_deg=90.0),
            document=doc,
        )


def _ro(a) -> np.ndarray:
    arr = np.array(a, dtype=float)
    arr.setflags(write=False)
    return arr


# --------------------------------------------------------------------------- loading


def _to_enu(pos: list[float] | dict, origin: GeodeticOrigin) -> np.ndarray:
    """A normalized position (``[x, y, z]`` m, or ``{lat, lon, alt}``) -> ENU metres."""
    if isinstance(pos, dict):
        e, n, u = geodetic_to_enu(pos["lat"], pos["lon"], origin.height_m + pos["alt"], origin)
        return np.array([float(e), float(n), float(u)])
    return np.array(pos, dtype=float)


def parse_scenario(document: Any, source: str | None = None) -> Scenario:
    """Validate a parsed YAML document and build the :class:`Scenario` (raises InputError)."""
    if not isinstance(document, dict):
        raise InputError(Problem("", type(document).__name__, "a mapping with version, name, time, ..."), source)
    try:
        doc = normalized_document(document)
    except InputError as exc:
        raise InputError(exc.problems, source) from None

    o = doc["origin"]
    origin = GeodeticOrigin(o["lat"], o["lon"], o["alt_amsl"])
    v = doc["vehicle"]
    vehicle_home = _to_enu(v["home"], origin)
    r = doc["radio"]
    radio = Radio(
        p_mean_w=r["p_mean"],
        p_peak_w=r["p_peak"],
        noise_w=10 ** ((r["noise_dbm_per_hz"] - 30.0) / 10.0) * r["bandwidth_hz"],
        beta0=10 ** (r["beta0_db"] / 10.0),
        bandwidth_hz=r["bandwidth_hz"],
    )
    assoc = None
    if doc["initial"] is not None and doc["initial"]["association"] is not None:
        assoc = {k: tuple(names) for k, names in doc["initial"]["association"].items()}
    uavs, gts, jammers = doc["uavs"], doc["ground_terminals"], doc["jammers"]
    lim = doc["limits"]
    band = speed_band(lim["v_min"], lim["v_max"], v["airspeed_min"], v["airspeed_max"], v["groundspeed_ratio"],
                      v["wind_max"])
    limits = Limits(**lim, v_min_set=lim["v_min"], v_max_set=lim["v_max"], wind_max=v["wind_max"])
    if v["wind_max"] > 0 and band[0] <= band[1]:
        limits = replace(limits, v_min=band[0], v_max=band[1])
    scenario = Scenario(
        name=doc["name"],
        origin=origin,
        horizon_s=doc["time"]["horizon"],
        slot_s=doc["time"]["slot"],
        limits=limits,
        radio=radio,
        uav_names=tuple(u["name"] for u in uavs),
        starts=_ro([_to_enu(u["start"], origin) for u in uavs]),
        ends=_ro([_to_enu(u["end"], origin) for u in uavs]),
        uav_links=tuple(Link(u["link"]["url"], u["link"]["sysid"], u["link"]["compid"]) if u["link"] else None for u in uavs),
        uav_homes=_ro([_to_enu(u["home"], origin) if u["home"] is not None else vehicle_home for u in uavs]),
        gt_names=tuple(g["name"] for g in gts),
        gt_positions=_ro([_to_enu(g["position"], origin) for g in gts]),
        jammer_names=tuple(j["name"] for j in jammers),
        jammer_positions=_ro(np.array([_to_enu(j["position"], origin) for j in jammers]).reshape(-1, 3)),
        jammer_radii=_ro([j["radius"] for j in jammers]),
        jammer_powers=_ro([j["power"] for j in jammers]),
        initial_association=assoc,
        solver=SolverSettings(**doc["solver"]),
        vehicle=Vehicle(
            firmware=v["firmware"],
            type=v["type"],
            cruise_speed=v["cruise_speed"],
            airspeed_min=v["airspeed_min"],
            airspeed_max=v["airspeed_max"],
            max_bank_deg=v["max_bank_deg"],
            max_climb_rate=v["max_climb_rate"],
            groundspeed_ratio=v["groundspeed_ratio"],
            takeoff_alt=v["takeoff_alt"],
            end=v["end"],
            home_enu=_ro(vehicle_home),
            wind_max=v["wind_max"],
            separation_margin=v["separation_margin"],
        ),
        document=doc,
        uav_firmwares=tuple(u["firmware"] or v["firmware"] for u in uavs),
    )
    problems = physics_problems(scenario)
    if problems:
        raise InputError(problems, source)
    return scenario


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario YAML file (raises InputError for every problem found)."""
    p = Path(path)
    document = read_yaml(p, argument="SCENARIO", what="scenario YAML file")
    return parse_scenario(document, source=str(p))


# --------------------------------------------------------------------------- the ground-speed band


def speed_band(v_min: float, v_max: float, airspeed_min: float, airspeed_max: float, ratio: float,
               wind_max: float) -> tuple[float, float]:
    """The ground speeds (m/s) a plane flies whatever the direction of a wind of up to ``wind_max`` m/s.

    In still air the plane makes ``ratio * a`` over the ground at commanded
    airspeed ``a`` (``vehicle.groundspeed_ratio``: the airspeed calibration).
    A wind ``w`` adds to that vector: to make ground speed ``g`` along a
    course, the air-relative speed (in the same ground units) must be
    ``|g d - w|``, which lies between ``g - |w|`` (tailwind) and ``g + |w|``
    (headwind).  So ``g`` is flyable in every direction iff
    ``ratio * airspeed_min <= g - wind_max`` and ``g + wind_max <= ratio * airspeed_max``:

        [max(v_min, ratio airspeed_min + wind_max), min(v_max, ratio airspeed_max - wind_max)]

    With ``wind_max = 0`` the scenario's ``[v_min, v_max]`` is returned as written
    (today's meaning: the airspeed limits do not narrow it).  The band may be
    empty (low > high): :func:`physics_problems` reports that.
    """
    if wind_max <= 0:
        return v_min, v_max
    return max(v_min, ratio * airspeed_min + wind_max), min(v_max, ratio * airspeed_max - wind_max)


def wind_max_allowed(v_min: float, v_max: float, airspeed_min: float, airspeed_max: float, ratio: float) -> float:
    """The largest ``wind_max`` (m/s) for which :func:`speed_band` is not empty (may be negative: never)."""
    return min(v_max - ratio * airspeed_min, ratio * airspeed_max - v_min, ratio * (airspeed_max - airspeed_min) / 2)


# --------------------------------------------------------------------------- physics checks


def physics_problems(s: Scenario) -> list[Problem]:
    """Fixed data that already break a constraint of MODEL.md (C1-C10), one Problem each."""
    out: list[Problem] = []
    lim = s.limits
    n_exact = s.horizon_s / s.slot_s
    if abs(n_exact - round(n_exact)) > 1e-9 * max(1.0, n_exact) or round(n_exact) < 2:
        out.append(Problem("time.slot", s.slot_s, f"a slot that divides time.horizon={s.horizon_s} into N >= 2 equal slots"))
    if lim.h_min > lim.h_max:
        out.append(Problem("limits.h_min", lim.h_min, f"<= limits.h_max={lim.h_max} (C3)"))
    if lim.v_min > lim.v_max:
        out.append(Problem("limits.v_min", lim.v_min, f"<= limits.v_max={lim.v_max} (C9 vs C2)"))
    if s.radio.p_mean_w > s.radio.p_peak_w:
        out.append(Problem("radio.p_mean", s.radio.p_mean_w, f"<= radio.p_peak={s.radio.p_peak_w} (C5)"))
    v = s.vehicle
    if v.airspeed_min > v.airspeed_max:
        out.append(Problem("vehicle.airspeed_min", v.airspeed_min, f"<= vehicle.airspeed_max={v.airspeed_max}"))
    elif v.wind_max > 0 and lim.v_min_set <= lim.v_max_set:
        lo, hi = speed_band(lim.v_min_set, lim.v_max_set, v.airspeed_min, v.airspeed_max, v.groundspeed_ratio, v.wind_max)
        if lo > hi + 1e-9:
            allowed = wind_max_allowed(lim.v_min_set, lim.v_max_set, v.airspeed_min, v.airspeed_max, v.groundspeed_ratio)
            most = f"at most {allowed:.2f} m/s" if allowed > 0 else "0 (no wind margin fits these limits)"
            out.append(Problem(
                "vehicle.wind_max", v.wind_max,
                f"{most}: the ground-speed band max(limits.v_min={lim.v_min_set:g}, "
                f"airspeed_min*groundspeed_ratio+wind_max={v.airspeed_min * v.groundspeed_ratio + v.wind_max:.2f}) .. "
                f"min(limits.v_max={lim.v_max_set:g}, airspeed_max*groundspeed_ratio-wind_max="
                f"{v.airspeed_max * v.groundspeed_ratio - v.wind_max:.2f}) = {lo:.2f}..{hi:.2f} m/s is empty"))

    reach = lim.v_max * s.horizon_s
    for u in range(s.n_uavs):
        for key, point in (("start", s.starts[u]), ("end", s.ends[u])):
            if not (lim.h_min - 1e-9 <= point[2] <= lim.h_max + 1e-9):
                out.append(Problem(f"uavs[{u}].{key}", point.round(3).tolist(), f"altitude within [h_min, h_max] = [{lim.h_min}, {lim.h_max}] m (C3)"))
            for j, jn in enumerate(s.jammer_names):
                keep = s.jammer_radii[j] + lim.jammer_margin
                d = float(np.linalg.norm(point - s.jammer_positions[j]))
                if d < keep - 1e-9:
                    out.append(Problem(f"uavs[{u}].{key}", point.round(3).tolist(), f"at least {keep:g} m from jammer {jn}'s estimate (C10), is {d:.2f} m"))
        span = float(np.linalg.norm(s.ends[u] - s.starts[u]))
        if span > reach + 1e-9:
            out.append(Problem(f"uavs[{u}].end", s.ends[u].round(3).tolist(), f"reachable from the start within v_max*T = {reach:g} m (C2), is {span:.2f} m away"))
    margin = s.vehicle.separation_margin
    for key, pts in (("start", s.starts), ("end", s.ends)):
        for a in range(s.n_uavs):
            for b in range(a + 1, s.n_uavs):
                d = float(np.linalg.norm(pts[a] - pts[b]))
                if d < lim.d_min - 1e-9:
                    out.append(Problem(f"uavs[{b}].{key}", pts[b].round(3).tolist(), f"at least d_min={lim.d_min:g} m from uavs[{a}].{key} (C8), is {d:.2f} m"))
                elif d < lim.d_min + margin - 1e-9:
                    out.append(Problem("vehicle.separation_margin", margin,
                                       f"at most {d - lim.d_min:.2f} m: uavs[{a}].{key} and uavs[{b}].{key} are {d:.2f} m apart, "
                                       f"and the plan keeps every pair d_min + separation_margin = {lim.d_min + margin:g} m apart"))
    for j in range(s.n_jammers):
        if s.jammer_positions[j][2] > lim.h_min + 1e-9:
            out.append(Problem(f"jammers[{j}].position", s.jammer_positions[j].round(3).tolist(), f"height <= h_min={lim.h_min:g} m (the worst-case distance assumes UAVs above the estimate)"))
    for g in range(s.n_gts):
        if s.gt_positions[g][2] >= lim.h_min:
            out.append(Problem(f"ground_terminals[{g}].position", s.gt_positions[g].round(3).tolist(), f"height below h_min={lim.h_min:g} m"))
    if s.initial_association is not None:
        for uav, gts in s.initial_association.items():
            if uav not in s.uav_names:
                out.append(Problem(f"initial.association.{uav}", uav, f"one of the UAV names {list(s.uav_names)}"))
            for i, gt in enumerate(gts):
                if gt not in s.gt_names:
                    out.append(Problem(f"initial.association.{uav}[{i}]", gt, f"one of the ground terminal names {list(s.gt_names)}"))
    return out
