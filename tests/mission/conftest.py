"""Shared fixtures for the mission-file tests: hand-made plans and a strategy of random plans.

Plans here follow the conventions the file modules document (mavplan.mission.plan_file)
and mavplan.mission.builder produces: ``_INT`` frames, ArduPilot home at seq 0
in MAVSDK's form, ``current = 1`` on seq 0 only, canonical fence
circles/polygons and rally points.
The random-plan strategy is offered as a session fixture, to be drawn with
``st.data()`` inside a ``@given`` test; ``make_plan`` and ``home`` give the
hand-made plans to tests (no test imports this module).
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import strategies as st
from pymavlink.dialects.v20 import common as mavlink

from mavplan.link import connection  # noqa: F401  (MAVLink 2 before anything imports mavutil)
from mavplan.mission.items import Firmware, MissionItem, VehiclePlan, deg_to_e7
from mavplan.mission.plan_file import (
    fence_circle_item,
    fence_vertex_item,
    first_item_seq,
    home_item,
    rally_item,
)
from mavplan.model import NO_GT
from mavplan.scenario import load_scenario
from mavplan.solution import Solution

HOME = (-35.363261, 149.16523, 584.0)  # ArduPlane SITL's home, AMSL

POSITIONAL_FRAMES = (
    mavlink.MAV_FRAME_GLOBAL_INT,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
)
POSITIONAL_COMMANDS = (
    mavlink.MAV_CMD_NAV_WAYPOINT,
    mavlink.MAV_CMD_NAV_TAKEOFF,
    mavlink.MAV_CMD_NAV_LOITER_UNLIM,
    mavlink.MAV_CMD_NAV_LOITER_TIME,
    mavlink.MAV_CMD_NAV_LOITER_TO_ALT,
    mavlink.MAV_CMD_NAV_LAND,
    mavlink.MAV_CMD_DO_LAND_START,
)
MISSION_COMMANDS = (
    mavlink.MAV_CMD_DO_CHANGE_SPEED,
    mavlink.MAV_CMD_NAV_DELAY,
    mavlink.MAV_CMD_CONDITION_DELAY,
    mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH,
    mavlink.MAV_CMD_DO_JUMP,
)


def _wp(seq: int, lat: float, lon: float, alt: float, **kw) -> MissionItem:
    return MissionItem(
        seq=seq, frame=mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=kw.pop("command", mavlink.MAV_CMD_NAV_WAYPOINT),
        x=deg_to_e7(lat), y=deg_to_e7(lon), z=alt, **kw,
    )


def _speed(seq: int, speed: float) -> MissionItem:
    return MissionItem(
        seq=seq, frame=mavlink.MAV_FRAME_MISSION, command=mavlink.MAV_CMD_DO_CHANGE_SPEED,
        param1=0.0, param2=speed, param3=-1.0,
    )


def hand_made_plan(firmware: Firmware, name: str = "uav1") -> VehiclePlan:
    """Takeoff, a speed change, three waypoints (one with NaN yaw), a DO_JUMP, a loiter; fence and rally."""
    first = first_item_seq(firmware)
    body = [
        _wp(0, -35.3622, 149.1652, 60.0, command=mavlink.MAV_CMD_NAV_TAKEOFF, param1=15.0, param4=math.nan),
        _speed(1, 22.0),
        _wp(2, -35.3601234, 149.1676543, 100.25, param2=20.0),
        _wp(3, -35.3589876, 149.1698765, 120.5, param4=math.nan),
        _wp(4, -35.3570001, 149.1712345, 120.0, autocontinue=0),
        MissionItem(seq=5, frame=mavlink.MAV_FRAME_MISSION, command=mavlink.MAV_CMD_DO_JUMP,
                    param1=float(first + 2), param2=1.0),
        _wp(6, -35.3560001, 149.1702345, 120.0, command=mavlink.MAV_CMD_NAV_LOITER_UNLIM, param3=80.0),
    ]
    mission = [item.with_seq(item.seq + first) for item in body]
    if firmware.home_at_seq0:
        mission = [home_item(*HOME)] + mission
    mission[0] = replace(mission[0], current=1)
    fence = [
        fence_vertex_item(0, -35.37, 149.16, 3, inclusion=True, firmware=firmware),
        fence_vertex_item(1, -35.37, 149.18, 3, inclusion=True, firmware=firmware),
        fence_vertex_item(2, -35.35, 149.18, 3, inclusion=True, firmware=firmware),
        fence_circle_item(3, -35.3627, 149.1663, 30.0, inclusion=False, firmware=firmware),
        fence_circle_item(4, -35.3618, 149.1697, 60.0, inclusion=False, firmware=firmware),
    ]
    rally = [rally_item(0, -35.3610, 149.1640, 100.0)]
    return VehiclePlan(name=name, firmware=firmware, mission=mission, fence=fence, rally=rally, home_lat_lon_alt=HOME)


@pytest.fixture(scope="session")
def make_plan():
    """``make_plan(firmware, name="uav1")``: the hand-made plan for that firmware."""
    return hand_made_plan


@pytest.fixture(scope="session")
def home() -> tuple[float, float, float]:
    """The hand-made plans' home: latitude, longitude (deg), altitude AMSL (m)."""
    return HOME


@pytest.fixture(params=[Firmware.ARDUPILOT, Firmware.PX4], ids=["ardupilot", "px4"])
def firmware(request) -> Firmware:
    return request.param


@pytest.fixture
def plan(firmware) -> VehiclePlan:
    return hand_made_plan(firmware)


# --------------------------------------------------------------------------- random plans

_lat = st.floats(-89.9, 89.9, allow_nan=False)
_lon = st.floats(-179.9, 179.9, allow_nan=False)
_alt = st.floats(-500.0, 10_000.0, allow_nan=False)
_param = st.one_of(st.floats(-1e6, 1e6, allow_nan=False), st.just(math.nan), st.just(0.0))


@st.composite
def _body_item(draw, seq: int) -> MissionItem:
    if draw(st.booleans()):
        return MissionItem(
            seq=seq, frame=draw(st.sampled_from(POSITIONAL_FRAMES)), command=draw(st.sampled_from(POSITIONAL_COMMANDS)),
            autocontinue=draw(st.sampled_from([0, 1])),
            param1=draw(_param), param2=draw(_param), param3=draw(_param), param4=draw(_param),
            x=deg_to_e7(draw(_lat)), y=deg_to_e7(draw(_lon)), z=draw(st.one_of(_alt, st.just(math.nan))),
        )
    return MissionItem(
        seq=seq, frame=mavlink.MAV_FRAME_MISSION, command=draw(st.sampled_from(MISSION_COMMANDS)),
        autocontinue=draw(st.sampled_from([0, 1])),
        param1=draw(_param), param2=draw(_param), param3=draw(_param), param4=draw(_param),
        x=draw(st.integers(-1000, 1000)), y=draw(st.integers(-1000, 1000)), z=draw(_alt),
    )


@st.composite
def vehicle_plans(draw, firmware: Firmware | None = None) -> VehiclePlan:
    """Random plans a ``.plan`` can carry exactly (NaN params included; DO_JUMPs hit real items)."""
    firmware = firmware or draw(st.sampled_from(list(Firmware)))
    first = first_item_seq(firmware)
    n = draw(st.integers(0, 12))
    body = [draw(_body_item(first + i)) for i in range(n)]
    seqs = [item.seq for item in body]
    body = [
        replace(item, param1=float(draw(st.sampled_from(seqs))))
        if item.command == mavlink.MAV_CMD_DO_JUMP else item
        for item in body
    ]
    home = (draw(_lat), draw(_lon), draw(_alt))
    mission = ([home_item(*home)] if firmware.home_at_seq0 else []) + body
    if mission:
        mission[0] = replace(mission[0], current=1)
    fence: list[MissionItem] = []
    for _ in range(draw(st.integers(0, 2))):
        k = draw(st.integers(3, 5))
        inclusion = draw(st.booleans())
        fence += [fence_vertex_item(len(fence) + i, draw(_lat), draw(_lon), k, inclusion=inclusion, firmware=firmware) for i in range(k)]
    for _ in range(draw(st.integers(0, 3))):
        fence.append(fence_circle_item(len(fence), draw(_lat), draw(_lon), draw(st.floats(1.0, 5000.0)),
                                       inclusion=draw(st.booleans()), firmware=firmware))
    rally = [rally_item(i, draw(_lat), draw(_lon), draw(_alt)) for i in range(draw(st.integers(0, 3)))]
    return VehiclePlan(
        name=draw(st.sampled_from(["uav1", "uav-2", "u_3"])), firmware=firmware,
        mission=mission, fence=fence, rally=rally, home_lat_lon_alt=home,
    )


@pytest.fixture(scope="session")
def random_plans():
    """The strategy of random plans (draw it with ``data.draw(random_plans)``)."""
    return vehicle_plans()


# --------------------------------------------------------------------------- a scenario and a simple solution

PAPER = Path(__file__).resolve().parents[2] / "missions" / "paper.yaml"


@pytest.fixture(scope="session")
def paper_scenario():
    """The paper's scenario (2 UAVs, 4 GTs, 2 jammers, N = 40 slots of 0.5 s)."""
    return load_scenario(PAPER)


def straight_solution(scenario) -> Solution:
    """Each UAV flies straight from start to end at constant speed; UAV u hears GT 2u then 2u+1; power p_mean.

    Not optimal, but a valid solution file: what the exporters need to be exercised.
    """
    n = scenario.n_slots
    t = np.linspace(0.0, 1.0, n + 1)[None, :, None]
    trajectories = scenario.starts[:, None, :] * (1 - t) + scenario.ends[:, None, :] * t
    schedule = np.full((n, scenario.n_uavs), NO_GT, dtype=int)
    for u in range(scenario.n_uavs):
        schedule[: n // 2, u] = (2 * u) % scenario.n_gts
        schedule[n // 2 : n - 1, u] = (2 * u + 1) % scenario.n_gts  # the last slot listens to nobody
    power = np.full((scenario.n_gts, n), scenario.radio.p_mean_w)
    from mavplan.check import worst_case_rates

    rates = worst_case_rates(trajectories, schedule, power, scenario)
    return Solution(
        scenario_name=scenario.name, scheme="no-opt", slot_s=scenario.slot_s, uav_names=list(scenario.uav_names),
        trajectories=trajectories, gt_names=list(scenario.gt_names), schedule=schedule, power_w=power,
        throughput_bits_per_hz=float(scenario.slot_s * rates.sum()), scenario_document=scenario.document,
    )


def weaving_solution(scenario, amplitude_m: float = 40.0, waves: float = 1.5) -> Solution:
    """The straight solution with a sideways sine weave and a gentle climb: many waypoints and speed changes."""
    base = straight_solution(scenario)
    n = scenario.n_slots
    t = np.linspace(0.0, 1.0, n + 1)
    q = base.trajectories.copy()
    for u in range(scenario.n_uavs):
        along = scenario.ends[u, :2] - scenario.starts[u, :2]
        side = np.array([-along[1], along[0]]) / np.linalg.norm(along)
        q[u, :, :2] += (amplitude_m * np.sin(2 * np.pi * waves * t))[:, None] * side
        q[u, :, 2] -= 30.0 * np.sin(np.pi * t)
    from mavplan.check import worst_case_rates

    rates = worst_case_rates(q, base.schedule, base.power_w, scenario)
    return replace(base, trajectories=q, throughput_bits_per_hz=float(scenario.slot_s * rates.sum()))


@pytest.fixture(scope="session")
def paper_solution(paper_scenario) -> Solution:
    """Straight flights (few waypoints)."""
    return straight_solution(paper_scenario)


@pytest.fixture(scope="session")
def weaving_paper_solution(paper_scenario) -> Solution:
    """Weaving flights (many waypoints, several speed commands)."""
    return weaving_solution(paper_scenario)


def dense_hausdorff_distance(a: np.ndarray, b: np.ndarray, per_segment: int = 16) -> float:
    """Two-sided distance (m) of two 3-D polylines by dense sampling: a brute-force oracle,
    independent of mavplan.mission.simplify, for the deviation the builder reports."""
    def sample(poly):
        f = np.linspace(0.0, 1.0, per_segment)[:, None]
        return np.vstack([p + f * (q - p) for p, q in zip(poly[:-1], poly[1:])])

    def one_way(points, poly):
        start, ab = poly[:-1], np.diff(poly, axis=0)  # (S, 3)
        rel = points[:, None, :] - start[None]  # (P, S, 3)
        denom = np.maximum(np.sum(ab * ab, axis=1), 1e-300)
        t = np.clip(np.sum(rel * ab[None], axis=2) / denom, 0.0, 1.0)
        return float(np.linalg.norm(rel - t[..., None] * ab[None], axis=2).min(axis=1).max())

    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return max(one_way(sample(a), b), one_way(sample(b), a))


@pytest.fixture(scope="session")
def dense_hausdorff():
    """The polyline-distance oracle above, for tests (session-scoped, so hypothesis tests may use it)."""
    return dense_hausdorff_distance
