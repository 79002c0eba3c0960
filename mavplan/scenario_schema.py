"""The scenario schema (version 1, DESIGN.md) as pydantic models, and its error messages.

This is the authority on what a scenario file may hold: keys, types, ranges,
defaults, and the wording of every problem reported for a bad file (key path,
value, expectation).  :func:`mavplan.scenario.parse_scenario` first tries a
plain-Python fast path (:mod:`mavplan.scenario`'s ``_FAST`` table) that accepts
only documents this schema accepts, producing the same normalized document,
and comes here (importing pydantic, ~0.1 s) only for a document it is not
sure of, so a valid scenario loads without pydantic and a bad one gets these
exact messages.  ``tests/test_scenario_fast.py`` holds the two to each other.
"""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from mavplan.errors import Problem


class _Strict(BaseModel):
    # strict: a string "60" or a boolean is a wrong type, not a number (ints still pass as floats)
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True, strict=True)


class GeoPosition(_Strict):
    """A geodetic position; ``alt`` is height above the origin's ellipsoidal height (m)."""

    lat: Annotated[float, Field(ge=-90, le=90)]
    lon: Annotated[float, Field(ge=-180, le=180)]
    alt: float = 0.0


Position = Annotated[list[float], Field(min_length=3, max_length=3)] | GeoPosition


class OriginModel(_Strict):
    lat: Annotated[float, Field(ge=-90, le=90)]
    lon: Annotated[float, Field(ge=-180, le=180)]
    alt_amsl: float = 0.0


class TimeModel(_Strict):
    horizon: Annotated[float, Field(gt=0)]
    slot: Annotated[float, Field(gt=0)]


class LimitsModel(_Strict):
    v_max: Annotated[float, Field(gt=0)]
    v_min: Annotated[float, Field(ge=0)] = 0.0
    h_min: float
    h_max: float
    d_min: Annotated[float, Field(ge=0)] = 0.0
    jammer_margin: Annotated[float, Field(ge=0)] = 0.0
    turn_max_deg: Annotated[float, Field(gt=0, le=180)] = 180.0
    climb_max_deg: Annotated[float, Field(gt=0, le=90)] = 90.0


class RadioModel(_Strict):
    p_mean: Annotated[float, Field(gt=0)]
    p_peak: Annotated[float, Field(gt=0)]
    noise_dbm_per_hz: float
    bandwidth_hz: Annotated[float, Field(gt=0)] = 1.0
    beta0_db: float


class LinkModel(_Strict):
    url: str
    sysid: Annotated[int, Field(ge=1, le=255)] = 1
    compid: Annotated[int, Field(ge=0, le=255)] = 1


class UavModel(_Strict):
    name: Annotated[str, Field(min_length=1, pattern=r"^[A-Za-z0-9_.-]+$")]
    start: Position
    end: Position
    link: LinkModel | None = None
    home: Position | None = None
    firmware: Literal["ardupilot", "px4"] | None = None  # this UAV's, when it differs from vehicle.firmware


class GroundTerminalModel(_Strict):
    name: Annotated[str, Field(min_length=1)]
    position: Position


class JammerModel(_Strict):
    name: Annotated[str, Field(min_length=1)]
    position: Position
    radius: Annotated[float, Field(ge=0)]
    power: Annotated[float, Field(ge=0)]


class InitialModel(_Strict):
    association: dict[str, list[str]] | None = None


class SolverModel(_Strict):
    tolerance: Annotated[float, Field(gt=0, lt=1)] = 1e-3
    max_iterations: Annotated[int, Field(ge=1, le=1000)] = 30
    sca_steps: Annotated[int, Field(ge=1, le=100)] = 10


class VehicleModel(_Strict):
    firmware: Literal["ardupilot", "px4"] = "ardupilot"
    type: Literal["plane"] = "plane"
    cruise_speed: Annotated[float, Field(gt=0)] = 22.0
    airspeed_min: Annotated[float, Field(gt=0)] = 10.0
    airspeed_max: Annotated[float, Field(gt=0)] = 30.0
    max_bank_deg: Annotated[float, Field(gt=0, lt=90)] = 45.0
    max_climb_rate: Annotated[float, Field(gt=0)] = 5.0
    groundspeed_ratio: Annotated[float, Field(ge=0.5, le=2.0)] = 1.0
    wind_max: Annotated[float, Field(ge=0)] = 0.0
    separation_margin: Annotated[float, Field(ge=0)] = 0.0
    takeoff_alt: Annotated[float, Field(gt=0)] = 60.0
    end: Literal["loiter", "rtl", "land"] = "loiter"
    home: Position = [0.0, 0.0, 0.0]


class ScenarioModel(_Strict):
    version: Literal[1]
    name: Annotated[str, Field(min_length=1, pattern=r"^[A-Za-z0-9_.-]+$")]
    origin: OriginModel = OriginModel(lat=-35.363261, lon=149.165230, alt_amsl=584.0)
    time: TimeModel
    limits: LimitsModel
    radio: RadioModel
    uavs: Annotated[list[UavModel], Field(min_length=1)]
    ground_terminals: Annotated[list[GroundTerminalModel], Field(min_length=1)]
    jammers: list[JammerModel] = []
    initial: InitialModel | None = None
    solver: SolverModel = SolverModel()
    vehicle: VehicleModel = VehicleModel()

    @field_validator("uavs", "ground_terminals", "jammers")
    @classmethod
    def _unique_names(cls, items):
        names = [item.name for item in items]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ValueError(f"names must be unique; repeated: {', '.join(duplicates)}")
        return items




_BRANCH_TAGS = ("list[float]", "GeoPosition")


def _path_of(loc: tuple) -> str:
    """pydantic's error location -> ``uavs[1].start``; union-branch tags are dropped."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        elif part in _BRANCH_TAGS:
            continue
        else:
            out += ("." if out else "") + str(part)
    return out


def _schema_problems(error: ValidationError) -> list[Problem]:
    """One Problem per schema error, with the two branches of a position merged sensibly."""
    problems: list[Problem] = []
    wrong_shape: dict[str, Any] = {}
    for err in error.errors(include_url=False):
        path = _path_of(err["loc"])
        branch = next((t for t in err["loc"] if t in _BRANCH_TAGS), None)
        if branch is not None and err["type"] in ("list_type", "model_type", "dict_type", "model_attributes_type"):
            wrong_shape[path] = err.get("input")  # this branch does not apply to the value's shape
            continue
        msg = err["msg"]
        value = err.get("input")
        if err["type"] == "extra_forbidden":
            msg = "no such key (unknown keys are not allowed)"
        elif err["type"] == "missing":
            msg, value = "this required key to be present", None
        elif err["type"] == "finite_number":
            msg = "a finite number (NaN and infinity are not allowed)"
        elif err["type"] in ("too_short", "too_long") and branch == "list[float]":
            msg = "a position [x, y, z] of three numbers (m) or {lat, lon, alt}"
        elif err["type"] == "too_short" and isinstance(value, list):
            msg = f"a list of at least {err.get('ctx', {}).get('min_length', 1)} item(s)"
        else:
            msg = _plain(msg)
        problems.append(Problem(path, value, msg))
    reported = {p.path for p in problems}
    for path, value in wrong_shape.items():
        if not any(r == path or r.startswith(path + "[") or r.startswith(path + ".") for r in reported):
            problems.append(Problem(path, value, "a position [x, y, z] in metres or {lat, lon, alt}"))
    return problems


def _plain(msg: str) -> str:
    """pydantic's 'Input should be a valid number' -> 'a valid number' (the line already says 'expected')."""
    for prefix in ("Value error, ", "Input should be "):
        if msg.startswith(prefix):
            msg = msg[len(prefix):]
    return msg


def validate_document(document: dict) -> dict:
    """The normalized document (defaults filled, numbers as floats, keys in schema order); raises ValidationError."""
    return ScenarioModel.model_validate(document).model_dump(mode="json")


def schema_problems(error: ValidationError) -> list[Problem]:
    """One Problem per schema error of ``error`` (key path, value, expectation)."""
    return _schema_problems(error)
