"""The kinematic flight model (no sockets): limits, lags, wind, guidance, the sim clock.

Tolerances come from the model's own definitions (first-order lag, g tan(bank) / V,
climb limits), not from a run of it.
"""

from __future__ import annotations

import math
import random

import pytest

from mavplan.link.mock_vehicle.autopilot import SimClock
from mavplan.link.mock_vehicle.flight import (
    Airframe,
    Demand,
    FlightState,
    G,
    LocalFrame,
    Wind,
    leg_accel,
    leg_track,
    loiter_accel,
    step,
)

AIRFRAME = Airframe(airspeed_min=10, airspeed_max=30, bank_max_deg=45, climb_max=5, sink_max=4)


def airborne(**kw) -> FlightState:
    base = dict(up=100.0, airspeed=20.0, heading=0.0, on_ground=False)
    return FlightState(**{**base, **kw})


def test_airspeed_follows_the_demand_with_a_first_order_lag_inside_the_limits():
    s = airborne()
    tau = AIRFRAME.airspeed_tau_s
    t, dt = 0.0, 0.01
    while t < tau - 1e-9:
        step(s, Demand(airspeed=25.0, up=100.0), AIRFRAME, Wind(), dt)
        t += dt
    assert s.airspeed == pytest.approx(25.0 - 5.0 * math.exp(-1.0), abs=0.05)  # 63 % of the step after tau
    for _ in range(10_000):
        step(s, Demand(airspeed=99.0, up=100.0), AIRFRAME, Wind(), 0.05)
    assert s.airspeed == pytest.approx(AIRFRAME.airspeed_max, abs=1e-6)


def test_turn_rate_never_exceeds_the_bank_limit():
    s = airborne()
    worst = 0.0
    for _ in range(400):
        step(s, Demand(airspeed=20.0, lateral_accel=1e3, up=100.0), AIRFRAME, Wind(), 0.05)
        worst = max(worst, abs(s.turn_rate))
    limit = G * math.tan(math.radians(45)) / 20.0
    assert worst <= limit * (1 + 1e-9)
    assert worst == pytest.approx(limit, rel=1e-3)  # a hard-over demand reaches it


def test_climb_and_sink_rates_stay_within_the_limits():
    s = airborne()
    rates = []
    for target in (500.0, 0.5):
        for _ in range(600):
            step(s, Demand(airspeed=20.0, up=target), AIRFRAME, Wind(), 0.05)
            rates.append(s.climb)
    assert max(rates) <= AIRFRAME.climb_max + 1e-9
    assert min(rates) >= -AIRFRAME.sink_max - 1e-9
    assert max(rates) == pytest.approx(AIRFRAME.climb_max, rel=1e-3)


def test_ground_velocity_is_air_velocity_plus_the_wind():
    wind = Wind(speed=6.0, direction_deg=270.0)  # from the west: blows toward the east
    s = airborne(heading=math.pi / 2)  # flying east
    vn, ve = s.ground_velocity(wind)
    assert (vn, ve) == (pytest.approx(0.0, abs=1e-9), pytest.approx(26.0))
    s.heading = 3 * math.pi / 2  # west, into the wind
    assert s.groundspeed(wind) == pytest.approx(14.0)
    assert Wind(6.0, 270.0).velocity_ne(30.0)[1] == pytest.approx(3.0)  # half strength at half of 60 m


def test_turbulence_has_the_stated_rms_and_sitls_short_correlation():
    wind = Wind(speed=0.0, turbulence=1.5)  # SITL: SIM_WIND_TURB is the rms of the horizontal gust speed
    s, rng = airborne(), random.Random(3)
    samples, pairs = [], []
    for i in range(20_000):
        step(s, Demand(airspeed=20.0, up=100.0), AIRFRAME, wind, 0.05, rng)
        if i % 5 == 0:
            samples.append((s.gust_n, s.gust_e))
    rms = math.sqrt(sum(n * n + e * e for n, e in samples) / len(samples))
    assert rms == pytest.approx(1.5, rel=0.1)  # 4000 independent samples: ~2 % sampling error
    pairs = list(zip(samples, samples[1:]))  # 0.25 s apart: six correlation times (0.042 s)
    corr = sum(a[0] * b[0] for a, b in pairs) / sum(a[0] * a[0] for a, _ in pairs)
    assert abs(corr) < 0.1


def test_take_off_rolls_on_the_ground_until_minimum_airspeed_then_climbs():
    s = FlightState(heading=0.0)
    lifted_at = None
    for _ in range(2000):
        step(s, Demand(airspeed=20.0, up=50.0), AIRFRAME, Wind(speed=5.0), 0.05)
        if lifted_at is None and not s.on_ground:
            lifted_at = s.airspeed
    assert lifted_at is not None and lifted_at >= AIRFRAME.airspeed_min
    assert s.up == pytest.approx(50.0, abs=0.5)


def test_leg_guidance_converges_onto_the_line_and_loiter_onto_the_circle():
    s = airborne(east=150.0, heading=0.0)
    a, b = (0.0, 0.0), (3000.0, 0.0)
    for _ in range(1200):
        accel = leg_accel(s.north, s.east, a, b, s.airspeed, s.heading, 70.0)
        step(s, Demand(airspeed=20.0, lateral_accel=accel, up=100.0), AIRFRAME, Wind(), 0.05)
    assert abs(leg_track(s.north, s.east, a, b).cross) < 1.0

    s = airborne(north=-600.0, heading=1.0)
    dists = []
    for i in range(3000):
        accel = loiter_accel(s.north, s.east, (0.0, 0.0), 100.0, True, s.airspeed, s.heading, 70.0)
        step(s, Demand(airspeed=20.0, lateral_accel=accel, up=100.0), AIRFRAME, Wind(), 0.05)
        if i > 2000:
            dists.append(math.hypot(s.north, s.east))
    assert min(dists) > 90.0 and max(dists) < 110.0


def test_local_frame_round_trip_is_exact_to_a_millimetre():
    f = LocalFrame(-35.363261, 149.165230, 584.0)
    lat, lon = f.to_lat_lon(1234.5, -678.9)
    n, e = f.to_ne(lat, lon)
    assert (n, e) == (pytest.approx(1234.5, abs=1e-3), pytest.approx(-678.9, abs=1e-3))


def test_sim_clock_runs_speedup_times_the_wall_clock_from_its_own_boot():
    wall = [100.0]
    clock = SimClock(8.0, wall=lambda: wall[0])
    late = SimClock(8.0, offset_s=30.0, wall=lambda: wall[0])
    wall[0] += 2.5
    assert clock.now() == pytest.approx(20.0)
    assert clock.boot_ms(wall[0]) == 20_000
    assert late.now() == pytest.approx(50.0)  # another vehicle's boot clock
    clock.reboot()
    assert clock.now() == 0.0
    with pytest.raises(ValueError):
        SimClock(0.0)


def test_a_sim_clock_slowed_mid_flight_stays_continuous_and_reads_its_past():
    """A loaded machine slows the simulator: the boot clock changes pace, never jumps."""
    wall = [100.0]
    clock = SimClock(10.0, wall=lambda: wall[0])
    wall[0] = 104.0
    clock.set_speedup(4.0)
    assert clock.now() == pytest.approx(40.0)
    wall[0] = 106.5
    assert clock.now() == pytest.approx(50.0)
    assert clock.at(102.0) == pytest.approx(20.0)  # a past instant on the pace it ran then
    with pytest.raises(ValueError):
        clock.set_speedup(-1.0)


def test_a_demand_bounds_the_sink_rate_tighter_than_the_airframe():
    """PX4's TECS descends at FW_T_SINK_R_SP in AUTO, below FW_T_SINK_MAX."""
    s = airborne()
    for _ in range(2000):
        step(s, Demand(airspeed=20.0, up=0.0, sink_limit=2.0), AIRFRAME, Wind(), 0.01)
        assert s.climb >= -2.0 - 1e-9
    assert s.climb == pytest.approx(-2.0, abs=0.01)


def _px4_descent_flight(params: dict[str, float]) -> tuple[float, float]:
    """A PX4 mock flies level north at 120 m, then to a waypoint 100 m on 40 m lower, then north at 80 m.

    Returns (largest distance east of the line m, height m) once the last waypoint is current; stepped offline.
    """
    from mavplan.link.connection import mavlink as C
    from mavplan.link.mock_vehicle import MockVehicleConfig
    from mavplan.link.mock_vehicle.autopilot import PX4_AUTO, PX4_MISSION, Autopilot
    from mavplan.mission.items import Firmware, MissionItem, deg_to_e7

    home = (47.397742, 8.545594, 0.0)
    frame = LocalFrame(*home)
    rel = C.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT

    def wp(seq: int, north: float, up: float) -> MissionItem:
        lat, lon = frame.to_lat_lon(north, 0.0)
        return MissionItem(seq=seq, frame=rel, command=C.MAV_CMD_NAV_WAYPOINT, param2=40.0,
                           x=deg_to_e7(lat), y=deg_to_e7(lon), z=up)

    lat, lon = frame.to_lat_lon(300.0, 0.0)
    items = [MissionItem(seq=0, frame=rel, command=C.MAV_CMD_NAV_TAKEOFF, current=1, x=deg_to_e7(lat), y=deg_to_e7(lon), z=120.0),
             wp(1, 900.0, 120.0), wp(2, 1000.0, 80.0), wp(3, 2000.0, 80.0)]
    clock, current, sent = [0.0], [0], []
    pilot = Autopilot(MockVehicleConfig(sysid=1, firmware=Firmware.PX4, fly=True, home=home, arm_delay_s=1.0),
                      send=sent.append, items=lambda: items, get_current=lambda: current[0],
                      set_current=lambda seq: current.__setitem__(0, seq), statustext_log=[], wall=lambda: clock[0])
    for name, value in params.items():
        pilot.handle(C.MAVLink_param_set_message(1, 1, name.encode(), float(value), C.MAV_PARAM_TYPE_REAL32), (255, 190), 0.0)

    def command(cmd: int, *p: float) -> None:
        pilot.command(C.MAVLink_command_long_message(1, 1, cmd, 0, *(list(p) + [0.0] * (7 - len(p)))), (255, 190), clock[0])

    east_max, armed = 0.0, False
    while clock[0] < 400.0:
        clock[0] += 0.1
        pilot.tick(clock[0], lambda: None)
        sent.clear()
        if not armed:
            command(C.MAV_CMD_DO_SET_MODE, C.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, PX4_AUTO, PX4_MISSION)
            command(C.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            armed = pilot.armed
        if current[0] >= 2:
            east_max = max(east_max, abs(pilot.state.east))
        if current[0] >= 3 and pilot.state.north > 1150.0:
            return east_max, pilot.state.up
    raise AssertionError(f"the mock did not reach the last leg in 400 s (item {current[0]}, north {pilot.state.north:.0f} m)")


def test_px4_circles_a_waypoint_it_reaches_too_high_and_flies_on_with_a_wide_altitude_acceptance():
    """PX4 (NAV_FW_ALT_RAD 10 m, FW_T_SINK_R_SP 2 m/s) loiters about a waypoint it comes to more than 10 m high;
    with the values ``mavplan fly`` sets for the flight (mavplan.fly.px4) it stays on its line."""
    stock_east, _ = _px4_descent_flight({})
    assert stock_east > 50.0  # a loiter of NAV_LOITER_RAD 80 m about the waypoint (on the line)
    east, up = _px4_descent_flight({"NAV_FW_ALT_RAD": 50.0, "FW_T_SINK_R_SP": 5.0})
    assert east < 5.0 and up == pytest.approx(80.0, abs=10.0)
