"""``mavplan fly`` on missions/plane_sitl.yaml's two UAVs in real ArduPlane SITL, still air and wind.

The wind case flies missions/plane_sitl_wind.yaml: the same scenario planned
with ``vehicle.wind_max: 6`` (ground speeds 16.66..25.98 m/s, which
AIRSPEED_MIN..MAX fly in any 6 m/s wind), as a user should plan for wind.

Needs ``MAVPLAN_ARDUPLANE`` (the arduplane binary; skipped with the reason
without it).  Each test plans the scenario, starts one simulator per UAV
(:mod:`sitl_tests.harness`: own directory, --wipe, the plan's home, speed-up
5, free instance numbers), runs ``mavplan fly`` as a user would (a
subprocess), and judges the flight from *its own* recording on each
simulator's second port, not from the controller's estimates:

* every instance is put on one timeline by fitting its boot clock against
  the local clock (speed-up and boot offset), the start passes are the
  crossings of each q_u[0], t = 0 their mean;
* the bounds are the issue's targets with room for one run of a simulator
  under a loaded CI machine (the bench, bench/fly_bench.py, reports the
  figures against the targets themselves): start spread 2 s, cross-track p95
  40 m, clock error p95 60 m (measured on a loaded machine: 19 m in the
  wind with the wind-margined plan, where the plan without the margin gave
  58 m; the bench's target is 30 m), arrival within 5 s, separation never
  below d_min, realized worst-case throughput within 15 % of the plan's;
* the flight's wind record (flight.json ``wind``): ArduPlane's WIND message
  heard, about the simulated wind, and within the plan's margin where the
  plan was made for it.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from mavplan.fly.plan import load_fleet_plan
from sitl_tests.harness import assert_home_offset_noted, fly_and_judge

ROOT = Path(__file__).resolve().parents[1]
BOUNDS = {"start_spread_s": 2.0, "cross_track_p95_m": 40.0, "clock_error_p95_m": 60.0, "arrival_s": 5.0,
          "throughput_rel": 0.15}


def _plan(tmp_path_factory, name: str) -> Path:
    out = tmp_path_factory.mktemp(name)
    subprocess.run([sys.executable, "-m", "mavplan", "plan", str(ROOT / f"missions/{name}.yaml"), "-o", str(out),
                    "--monte-carlo", "0", "--no-figures"], check=True, capture_output=True)
    return out


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    return _plan(tmp_path_factory, "plane_sitl")


@pytest.fixture(scope="module")
def planned_for_wind(tmp_path_factory):
    return _plan(tmp_path_factory, "plane_sitl_wind")


def check(ev: dict, fleet, label: str) -> None:
    lines = [f"{label}: start spread {ev['start_spread_s']:.2f} s, min separation {ev['min_separation_m']:.0f} m, "
             f"throughput {ev['throughput_realized_bits_per_hz']:.2f} flown vs {ev['throughput_planned_bits_per_hz']:.2f} planned"]
    for n, r in ev["uavs"].items():
        lines.append(f"  {n}: cross-track p95 {r['cross_track_m']['p95']:.1f} m, clock error p95 {r['clock_error_m']['p95']:.1f} m, "
                     f"arrival {r['arrival_error_s']:+.1f} s")
    print("\n" + "\n".join(lines))
    assert ev["start_spread_s"] <= BOUNDS["start_spread_s"], lines
    assert ev["min_separation_m"] >= fleet.d_min, lines
    for r in ev["uavs"].values():
        assert r["cross_track_m"]["p95"] <= BOUNDS["cross_track_p95_m"], lines
        assert r["clock_error_m"]["p95"] <= BOUNDS["clock_error_p95_m"], lines
        assert r["arrival_error_s"] is not None and abs(r["arrival_error_s"]) <= BOUNDS["arrival_s"], lines
    planned, realized = ev["throughput_planned_bits_per_hz"], ev["throughput_realized_bits_per_hz"]
    assert realized is not None and abs(realized - planned) <= BOUNDS["throughput_rel"] * planned, lines


@pytest.mark.timeout(900)
def test_fleet_flies_the_plan_on_its_clock_in_still_air_with_homes_20_m_above_the_plans(arduplane, planned, tmp_path):
    """Still air, the simulators' home 20 m above the plan's: the relative-altitude missions fly 20 m higher.

    Before, the hold test compared AMSL heights with the plan's: neither UAV was ever declared holding, and
    fly waited without a word.  Now the preflight notes the offset, the holds are recognized and the flight
    meets the bounds, judged in the missions' frame (the observers take the 20 m off).  One flight checks
    both: a home offset changes nothing in the missions' frame, so the still-air figures stand for both.
    """
    ev, report, _ = fly_and_judge(arduplane, planned, tmp_path, [], home_alt_offset_m=20.0)
    # ArduPlane sets its home where it is at arming: 604.1 m AMSL seen for --home ...,604
    assert_home_offset_noted(report, 20.0, 584.0, within_m=1.0)
    assert report["ok"] and all(v["state"] == "done" for v in report["vehicles"].values())
    check(ev, load_fleet_plan(planned), "still air, homes 20 m above the plan's")
    for v in report["vehicles"].values():
        wind = v["wind"]
        assert wind["source"] == "WIND" and wind["strongest_m_s"] < 2.0 and not wind["exceeded"], wind


@pytest.mark.timeout(900)
def test_fleet_flies_the_plan_on_its_clock_in_a_crosswind(arduplane, planned_for_wind, tmp_path):
    # 6 m/s from the north, across the west-east legs, 1 m/s turbulence; the plan leaves room for 6 m/s
    ev, report, _ = fly_and_judge(arduplane, planned_for_wind, tmp_path, ["--sim-wind", "6,0,1"])
    assert report["ok"]
    check(ev, load_fleet_plan(planned_for_wind), "wind 6 m/s from 0 deg, turbulence 1 m/s, plane_sitl_wind.yaml")
    for v in report["vehicles"].values():
        wind = v["wind"]
        assert wind["source"] == "WIND" and wind["margin_m_s"] == pytest.approx(6.0, abs=0.01), wind
        assert 4.5 <= wind["strongest_m_s"] <= 7.5, wind  # ArduPlane's EKF estimate of the simulated 6 m/s
