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
