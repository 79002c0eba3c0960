"""One hold mission flown by real ArduPlane SITL and by the mock vehicle, compared: radius, period, phase drift.

Needs ``MAVPLAN_ARDUPLANE`` (skipped with the reason without it); run it
under the SITL lock (``flock /tmp/mavplan-sitl.lock pytest sitl_tests/test_hold_vs_mock.py``).
Two ArduPlane instances (speed-up 5, SITL's default home) and two mock
vehicles (``mavplan.link.mock_vehicle``, over UDP, speed-up 5) fly
:func:`mavplan.link.mock_vehicle.holds.hold_mission` (an 80 m
NAV_LOITER_UNLIM at 22 m/s, 120 m up) in the same 5 m/s wind from the north
with 1 m/s turbulence, all four at once and with the same driver
(:func:`~mavplan.link.mock_vehicle.holds.fly_hold`); each is recorded for 6
circles after 60 s on the circle.  Tolerances (docs/holds.md): the mock's
radius within 5 m and period within 3 % of the real one's; each pair's
phase drift below 0.25 s per circle.
"""

from __future__ import annotations

import threading

import pytest

from mavplan.link.mock_vehicle import MockFleet, MockVehicleConfig
from mavplan.link.mock_vehicle.holds import HoldRecording, fly_hold, phase_drift_s_per_circle
from sitl_tests.harness import start_instances, stop_instances

HOME = (-35.363261, 149.165230, 584.0)
WIND = (5.0, 0.0, 1.0)
RADIUS_TOL_M, PERIOD_TOL_REL, DRIFT_MAX_S = 5.0, 0.03, 0.25


@pytest.mark.timeout(900)
def test_the_mock_holds_like_arduplane_sitl_in_the_same_wind(arduplane, tmp_path):
    results: dict[str, HoldRecording] = {}
    errors: list[str] = []

    def run(name: str, url: str) -> None:
        try:
            results[name] = fly_hold(url, HOME, wind=WIND, settle_s=60.0, record_s=6 * 26.9, wall_timeout_s=600.0)
        except AssertionError as exc:
            errors.append(f"{name}: {exc}")

    instances = start_instances(*arduplane, tmp_path / "sitl", [HOME, HOME], speedup=5)
    try:
        with MockFleet([MockVehicleConfig(sysid=i, fly=True, speedup=5.0, seed=i) for i in (1, 2)]) as fleet:
            urls = {"sitl1": instances[0].url, "sitl2": instances[1].url, "mock1": fleet.urls[0], "mock2": fleet.urls[1]}
            threads = [threading.Thread(target=run, args=item) for item in urls.items()]
            for th in threads:
                th.start()
            for th in threads:
                th.join()
    finally:
        stop_instances(instances)
    assert not errors, errors
    fig = {name: rec.figures() for name, rec in results.items()}
    lines = [f"{n}: radius {f.radius_m:.1f} m (p5 {f.radius_p5_m:.1f}, p95 {f.radius_p95_m:.1f}), {f.period_s:.2f} s per circle"
             for n, f in sorted(fig.items())]
    real_drift = phase_drift_s_per_circle(fig["sitl1"], fig["sitl2"])
    mock_drift = phase_drift_s_per_circle(fig["mock1"], fig["mock2"])
    lines.append(f"phase drift: SITL {real_drift:.3f} s, mock {mock_drift:.3f} s per circle")
    print("\n" + "\n".join(lines))
    real_radius = (fig["sitl1"].radius_m + fig["sitl2"].radius_m) / 2
    real_period = (fig["sitl1"].period_s + fig["sitl2"].period_s) / 2
    for name in ("mock1", "mock2"):
        assert abs(fig[name].radius_m - real_radius) <= RADIUS_TOL_M, lines
        assert abs(fig[name].period_s / real_period - 1.0) <= PERIOD_TOL_REL, lines
    assert real_drift < DRIFT_MAX_S and mock_drift < DRIFT_MAX_S, lines
