"""The mock's ArduPlane holds against real ArduPlane SITL recordings (recordings/arduplane_holds.json).

Every recorded case (still air and wind, NAVL1_PERIOD 15 and 20, 22 and 18
m/s; see the file's ``how`` and ``sitl_tests/record_holds.py``) is flown
again by a mock vehicle with the same mission, parameters and commands
(:func:`mavplan.link.mock_vehicle.holds.fly_hold_offline`, the messages of
``fly_hold`` without the socket), and judged with the same figures
(sitl_tests/test_hold_vs_mock.py flies both over their links).  Tolerances (docs/holds.md): radius within 5 m, period within 3 %,
and two equal airframes in equal wind drift apart by less than 0.25 s per
circle (the real pair: 0.002 s; with 5 s gusts instead of SITL's 0.042 s, two
equal mock vehicles drifted 0.5 s per circle).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from mavplan.link.mock_vehicle import MockVehicleConfig
from mavplan.link.mock_vehicle.flight import Airframe, Demand, FlightState, L1Controller, Wind, step
from mavplan.link.mock_vehicle.holds import (
    HoldRecording,
    fly_hold_offline,
    hold_figures,
    phase_drift_s_per_circle,
)

RECORDINGS = json.loads((Path(__file__).parent / "recordings/arduplane_holds.json").read_text())
CASES = RECORDINGS["cases"]
HOME = (-35.363261, 149.165230, 584.0)
RADIUS_TOL_M, PERIOD_TOL_REL, DRIFT_MAX_S = 5.0, 0.03, 0.25


@pytest.fixture(scope="module")
def mock_holds() -> dict[str, HoldRecording]:
    """Every recorded case flown by its own mock vehicle, 6 circles recorded after 60 s on the circle.

    On a stepped clock in this process (``fly_hold_offline``: the same MAVLink messages as over a
    link, without the link), so that a busy machine cannot slow the physics against the vehicle's clock.
    """
    results: dict[str, HoldRecording] = {}
    for i, (name, case) in enumerate(CASES.items()):
        wind = case["wind"]
        results[name] = fly_hold_offline(
            MockVehicleConfig(sysid=i + 1, fly=True, speedup=10.0, seed=i),
            wind=(wind["speed_m_s"], wind["from_deg"], wind["turbulence_m_s"]), params=case["params"],
            airspeed_m_s=case["airspeed_cmd_m_s"], settle_s=60.0, record_s=6 * case["period_s"])
    return results


@pytest.mark.parametrize("name", list(CASES))
def test_the_mock_flies_the_recorded_hold_radius_and_period(mock_holds, name):
    real = CASES[name]
    fig = mock_holds[name].figures()
    text = (f"{name}: mock {fig.radius_m:.1f} m / {fig.period_s:.2f} s per circle, "
            f"SITL {real['radius_m']:.1f} m / {real['period_s']:.2f} s")
    assert abs(fig.radius_m - real["radius_m"]) <= RADIUS_TOL_M, text
    assert abs(fig.period_s / real["period_s"] - 1.0) <= PERIOD_TOL_REL, text
    assert fig.radius_m > 1.1 * RECORDINGS["mission"]["radius_m"], text  # never the commanded 80 m, as SITL


def test_equal_airframes_in_equal_wind_hold_equal_periods(mock_holds):
    a, b = mock_holds["wind_a"].figures(), mock_holds["wind_b"].figures()
    drift = phase_drift_s_per_circle(a, b)
    assert drift < DRIFT_MAX_S, f"mock {a.period_s:.3f} vs {b.period_s:.3f} s; SITL {RECORDINGS['phase_drift_wind_s_per_circle']} s per circle"
    assert RECORDINGS["phase_drift_wind_s_per_circle"] < DRIFT_MAX_S  # the recording itself


def test_a_longer_l1_period_flies_a_wider_circle_as_in_sitl(mock_holds):
    mock = mock_holds["still_period20"].figures().radius_m - mock_holds["still"].figures().radius_m
    real = CASES["still_period20"]["radius_m"] - CASES["still"]["radius_m"]
    assert real > 4.0 and mock == pytest.approx(real, abs=2.0)


def test_the_bank_follows_the_l1_demand_and_the_turn_is_the_measured_fraction_of_a_coordinated_one(mock_holds):
    figures = mock_holds["still"].turn_figures()
    real = CASES["still"]
    assert figures["roll_deg"] == pytest.approx(real["roll_deg"], abs=1.5)
    assert figures["airspeed_m_s"] == pytest.approx(real["airspeed_m_s"], abs=0.2)  # EAS reported
    assert figures["groundspeed_m_s"] / figures["airspeed_m_s"] == pytest.approx(real["groundspeed_m_s"] / real["airspeed_m_s"], abs=0.01)


# --------------------------------------------------------------------------- the L1 loiter law itself (no sockets)


def _circle_flown(turn_response: float, period_s: float, v: float, radius: float, eas2tas: float = 1.0,
                  wind: Wind | None = None) -> tuple[float, float]:
    """(mean radius m, period s) of a kinematic aircraft under L1Controller.loiter after it settles."""
    airframe = Airframe(bank_max_deg=65.0, turn_response=turn_response)
    wind = wind or Wind()
    s = FlightState(north=-300.0, up=120.0, airspeed=v, heading=0.5, on_ground=False)
    l1 = L1Controller(period_s=period_s)
    t, ts, ns, es = 0.0, [], [], []
    while t < 900.0:
        accel = l1.loiter((s.north, s.east), s.ground_velocity(wind), (0.0, 0.0), radius, True, s.heading, eas2tas)
        step(s, Demand(airspeed=v, lateral_accel=accel, up=120.0), airframe, wind, 0.05)
        t += 0.05
        if t > 300.0:
            ts.append(t)
            ns.append(s.north)
            es.append(s.east)
    fig = hold_figures(ts, ns, es)
    return fig.radius_m, fig.period_s


def test_with_a_coordinated_turn_the_loiter_holds_the_commanded_radius_scaled_by_eas2tas_squared():
    # 1 m: the PD term vanishes on the circle, but the model's 0.05 s Euler steps make the velocity the
    # chord's, half a step ahead, which reads as a little inbound velocity (0.3 m of radius at 22 m/s)
    r, period = _circle_flown(1.0, 15.0, 22.0, 80.0)
    assert r == pytest.approx(80.0, abs=1.0)
    assert period == pytest.approx(2 * math.pi * r / 22.0, rel=0.01)
    r, _ = _circle_flown(1.0, 15.0, 22.0, 80.0, eas2tas=1.05)
    assert r == pytest.approx(80.0 * 1.05**2, abs=1.0)  # NAVL1_LIM_BANK 0: radius x EAS2TAS^2


@pytest.mark.parametrize("period_s", [15.0, 20.0])
def test_a_weaker_turn_settles_where_the_pd_term_makes_up_for_it(period_s):
    # Steady state: k (V^2 / R + Kx (R - R0)) = V^2 / R, Kx = (2 pi / period)^2 (the loiter law's own equation).
    k, v, r0 = 0.75, 22.0, 80.0
    kx = (2 * math.pi / period_s) ** 2
    lo, hi = r0, 3 * r0
    for _ in range(60):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if k * (v * v / mid + kx * (mid - r0)) < v * v / mid else (lo, mid)
    r, _ = _circle_flown(k, period_s, v, r0)
    assert r == pytest.approx(lo, abs=1.0)


def test_two_aircraft_that_join_the_circle_from_opposite_sides_settle_to_the_same_period():
    a = _circle_flown(0.747, 15.0, 23.5, 80.0, wind=Wind(5.0, 0.0))
    s = FlightState(north=300.0, east=200.0, up=120.0, airspeed=23.5, heading=3.0, on_ground=False)
    wind, l1 = Wind(5.0, 0.0), L1Controller()
    airframe = Airframe(turn_response=0.747)
    t, ts, ns, es = 0.0, [], [], []
    while t < 900.0:
        accel = l1.loiter((s.north, s.east), s.ground_velocity(wind), (0.0, 0.0), 80.0, True, s.heading)
        step(s, Demand(airspeed=23.5, lateral_accel=accel, up=120.0), airframe, wind, 0.05)
        t += 0.05
        if t > 300.0:
            ts.append(t)
            ns.append(s.north)
            es.append(s.east)
    b = hold_figures(ts, ns, es)
    assert abs(a[1] - b.period_s) < 0.02  # no phase drift: the period is the airframe's and the wind's
