"""The mock's PX4 takes a mission uploaded in flight as PX4 SITL did (recordings/px4_timed_hold.json).

``mavplan fly --timed-hold`` uploads a PX4's mission again while it holds, with the hold as a
NAV_LOITER_TIME marked current (:meth:`mavplan.fly.px4.Px4.timed_hold_mission`).  Real PX4 kept the
current item and left its hold the timer's length plus 2.2 s after the upload's ack.  The mock must
do the same, or the flight tests of the timed hold would prove nothing about the firmware.
"""

from __future__ import annotations

import json
import queue
import time
from pathlib import Path

import numpy as np

from mavplan.check import worst_case_rates
from mavplan.fly.px4 import Px4
from mavplan.link.client import Link, MissionClient
from mavplan.link.connection import mavlink
from mavplan.link.mock_vehicle import MockFleet, MockVehicleConfig
from mavplan.link.mock_vehicle.autopilot import PX4_AUTO, PX4_MISSION, PX4_MISSION_TAKE_S
from mavplan.mission.builder import build_vehicle_plans
from mavplan.mission.items import Firmware
from mavplan.scenario import load_scenario
from mavplan.solution import Solution

C = mavlink
ROOT = Path(__file__).resolve().parents[3]
RECORDING = json.loads((Path(__file__).parent / "recordings/px4_timed_hold.json").read_text())
SPEEDUP = 40.0
SYSID = 4
TIMER_S = 30.0


def _straight_plan():
    """uav1's PX4 mission of missions/plane_sitl.yaml flying straight from its start to its end."""
    scenario = load_scenario(ROOT / "missions/plane_sitl.yaml")
    n = scenario.n_slots
    t = np.linspace(0.0, 1.0, n + 1)[None, :, None]
    traj = scenario.starts[:, None, :] * (1 - t) + scenario.ends[:, None, :] * t
    schedule = np.zeros((n, scenario.n_uavs), dtype=int)
    power = np.full((scenario.n_gts, n), scenario.radio.p_mean_w)
    rates = worst_case_rates(traj, schedule, power, scenario)
    solution = Solution(scenario_name=scenario.name, scheme="no-opt", slot_s=scenario.slot_s,
                        uav_names=list(scenario.uav_names), trajectories=traj, gt_names=list(scenario.gt_names),
                        schedule=schedule, power_w=power, throughput_bits_per_hz=float(scenario.slot_s * rates.sum()),
                        scenario_document=scenario.document)
    return build_vehicle_plans(solution, scenario, Firmware.PX4)[0]


class _Ground:
    """The ground station's view: every message with the vehicle's clock as last read from GLOBAL_POSITION_INT."""

    def __init__(self, url: str):
        self.link = Link(url)
        self.q = self.link.subscribe(SYSID)
        self.client = MissionClient(self.link, target_system=SYSID)
        self.boot_s = 0.0
        self.currents: list[tuple[float, int]] = []

    def pump(self, until, timeout_s: float):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                m = self.q.get(timeout=0.05)
            except queue.Empty:
                continue
            if m.get_type() == "GLOBAL_POSITION_INT":
                self.boot_s = m.time_boot_ms / 1000.0
            elif m.get_type() == "MISSION_CURRENT":
                self.currents.append((self.boot_s, int(m.seq)))
            if until(m):
                return m
        return None

    def command(self, cmd: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        self.link.send("command_long", SYSID, 1, cmd, 0, *p)
        self.pump(lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd, timeout_s=3.0)


def test_a_timed_hold_uploaded_in_flight_keeps_the_hold_and_ends_as_px4_sitl_did():
    recorded = next(c for c in RECORDING["cases"] if c["current_flag"])
    recorded_lag = recorded["left_boot_s"] - recorded["ack_boot_s"] - recorded["duration_s"]
    assert abs(PX4_MISSION_TAKE_S - recorded_lag) < 0.3  # the mock's constant is the recording's

    built = _straight_plan()
    hold = built.release.hold_seq
    cfg = MockVehicleConfig(sysid=SYSID, firmware=Firmware.PX4, fly=True, speedup=SPEEDUP,
                            home=built.plan.home_lat_lon_alt, max_stream_hz_wall=250.0)
    with MockFleet([cfg]) as fleet:
        g = _Ground(fleet.urls[0])
        try:
            g.client.wait_heartbeat(5)
            assert g.client.upload_plan(built.plan).verified
            g.command(C.MAV_CMD_SET_MESSAGE_INTERVAL, C.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 100_000)
            g.command(C.MAV_CMD_DO_SET_MODE, C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_AUTO, PX4_MISSION)
            for _ in range(200):
                g.command(C.MAV_CMD_COMPONENT_ARM_DISARM, 1)
                if g.pump(lambda m: m.get_type() == "HEARTBEAT" and m.base_mode & C.MAV_MODE_FLAG_SAFETY_ARMED, 0.5):
                    break
            assert g.pump(lambda m: m.get_type() == "MISSION_CURRENT" and m.seq == hold, 30.0), "never reached the hold"
            on_hold = g.boot_s
            g.pump(lambda m: g.boot_s > on_hold + 120.0, 30.0)  # well on the circle
            timed = Px4().timed_hold_mission(list(built.plan.mission), hold, TIMER_S)
            g.client.upload(timed)
            g.pump(lambda m: g.q.empty(), 2.0)  # what came during the upload: the clock as of the ack
            ack = g.boot_s
            left = g.pump(lambda m: m.get_type() == "MISSION_CURRENT" and m.seq > hold, 30.0)
            assert left is not None, "the timed hold never ended"
            left_boot = g.boot_s
        finally:
            g.link.close()
    during = {seq for b, seq in g.currents if ack <= b < left_boot}
    assert during == {hold}, during  # the current flag kept PX4 on its hold: no restart at item 0
    # left the timer after the firmware took the mission, as recorded (0.1 s telemetry, one pass of the loop)
    assert abs((left_boot - ack - TIMER_S) - recorded_lag) <= 0.5, (left_boot - ack, recorded_lag)
