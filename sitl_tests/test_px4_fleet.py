"""``mavplan fly`` on missions/px4_sitl.yaml's two UAVs in real PX4 SITL (SIH fixed wing).

Needs ``MAVPLAN_PX4`` (a PX4 SITL folder with ``bin/`` and ``etc/``; skipped with
the reason without it).  The test plans the scenario, starts one PX4 process per
UAV (:mod:`sitl_tests.px4_harness`: free instance numbers, own fresh working
directory, speed factor 4, the plan's homes), runs ``mavplan fly`` as a user
would (a subprocess, on each instance's API link ``udpin:127.0.0.1:14540+N``),
and judges the flight from *its own* recording on each instance's
ground-station link (``udpout:127.0.0.1:18570+N``), not from the controller's
estimates (:func:`sitl_tests.harness.judge`: every instance's boot clock fitted
against the local clock, t = 0 the mean of the start passes).

``test_mixed_fleet_one_px4_one_arduplane_flies_together`` (needs ``MAVPLAN_ARDUPLANE`` too)
flies the same scenario with uav2 on ArduPlane (``uavs[1].firmware: ardupilot``), both
simulators at speed-up 3 (MIXED_SPEEDUP), ArduPlane recorded on its second port (TCP 5762+10N).
A synchronized start is one wall instant, so two simulators must keep their paces: ArduPlane
SITL keeps its speed-up exactly, PX4 SIH does not always on a 2-core machine.  Measured
there (bench/sitl_pace.py: pace in 5-s windows, two idle SIH): factor 4 ran 3.43 +- 0.38
vehicle s per wall s (2.4-3.8) once and 3.84 +- 0.02 an hour later, factor 3 2.84 +- 0.10
and 2.92 +- 0.01; the two instances alike each time.  At factor 4 beside an
ArduPlane at 4 the PX4 ran 2.9 -> 3.8 across the start, and the start missed by 4-20 s
in three runs (the lead-ins cannot absorb that); fly now also waits for steady clocks
before it chooses the start (mavplan.fly.flight.CLOCK_STEADY_TOLERANCE).

PX4's SIH has no wind model, so PX4 flies in still air only (wind cases fly
on ArduPlane).  The bounds are the issue's targets with room for one run under
a loaded CI machine (bench/fly_bench.py reports the figures against the
targets themselves): start spread 3 s, cross-track p95 30 m, clock error p95
90 m, arrival within 5 s, separation never below d_min.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest
import yaml

from mavplan.fly.plan import load_fleet_plan
from mavplan.geodesy import enu_to_geodetic
from sitl_tests.harness import (
    Observer,
    arduplane_paths,
    assert_home_offset_noted,
    judge,
    start_instances,
    stop_instances,
)
from sitl_tests.px4_harness import (
    fly_px4_and_judge,
    px4_root,
    start_px4_instances,
    stop_px4_instances,
)

ROOT = Path(__file__).resolve().parents[1]
#: Start spread: 0.19-0.94 s in most runs here, 2.9 s once (the lead-in trims PX4's slow airspeed response).
BOUNDS = {"start_spread_s": 3.0, "cross_track_p95_m": 30.0, "clock_error_p95_m": 90.0, "arrival_s": 5.0}
#: The mixed fleet's speed-up for both simulators: a pace PX4 SIH keeps on a 2-core machine (module docstring).
MIXED_SPEEDUP = 3


@pytest.fixture(scope="module")
def px4():
    root = px4_root()
    if root is None:
        pytest.skip("MAVPLAN_PX4 is not set (a PX4 SITL folder with bin/px4 and etc/); see sitl_tests/README.md")
    if not (root / "bin" / "px4").is_file() or not (root / "etc").is_dir():
        pytest.fail(f"MAVPLAN_PX4={root}: bin/px4 or etc/ missing")
    return root


@pytest.fixture(scope="module")
def planned(tmp_path_factory):
    """px4_sitl.yaml planned with its home 20 m AMSL, while every SIH home stays at sea level."""
    out = tmp_path_factory.mktemp("px4_sitl_home20")
    doc = yaml.safe_load((ROOT / "missions/px4_sitl.yaml").read_text())
    doc["name"] = "px4_sitl_home20"
    doc["origin"]["alt_amsl"] = 20.0  # the homes' altitudes are relative to it
    scenario_file = out / "px4_sitl_home20.yaml"
    scenario_file.write_text(yaml.safe_dump(doc, sort_keys=False))
    subprocess.run([sys.executable, "-m", "mavplan", "plan", str(scenario_file), "-o", str(out / "plan"),
                    "--monte-carlo", "0", "--no-figures"], check=True, capture_output=True)
    return out / "plan"


def test_px4_fleet_flies_the_plan_on_its_clock_with_homes_20_m_below_the_plans(px4, planned, tmp_path):
    """The relative-altitude missions fly 20 m below the plan's AMSL heights, as they say.

    Before, the hold test compared AMSL heights and never declared a PX4 holding (fly waited in silence).
    One flight checks both: a home offset changes nothing in the missions' frame, so the fleet's figures
    stand for both.
    """
    ev, report, stdout = fly_px4_and_judge(px4, planned, tmp_path, [], home_alt_offset_m=-20.0)
    assert_home_offset_noted(report, -20.0, 20.0)
    fleet = load_fleet_plan(planned)
    lines = [f"start spread {ev['start_spread_s']:.2f} s, min separation {ev['min_separation_m']:.0f} m"]
    for n, r in ev["uavs"].items():
        lines.append(f"{n}: cross-track p95 {r['cross_track_m']['p95']:.1f} m, clock error p95 "
                     f"{r['clock_error_m']['p95']:.1f} m, arrival {r['arrival_error_s']} s")
    text = "\n".join(lines) + "\n" + stdout[-2000:]
    print("\n".join(lines))  # the figures, also when the bounds hold (pytest -s, CI logs)
    assert report["ok"] is True and report["alarm"] is None, report.get("alarm")
    assert ev["start_spread_s"] <= BOUNDS["start_spread_s"], text
    assert ev["min_separation_m"] >= fleet.d_min, text
    for r in ev["uavs"].values():
        assert r["cross_track_m"]["p95"] <= BOUNDS["cross_track_p95_m"], text
        assert r["clock_error_m"]["p95"] <= BOUNDS["clock_error_p95_m"], text
        assert r["arrival_error_s"] is not None and abs(r["arrival_error_s"]) <= BOUNDS["arrival_s"], text


def test_mixed_fleet_one_px4_one_arduplane_flies_together(px4, tmp_path):
    """px4_sitl.yaml with uav2 on ArduPlane (``uavs[1].firmware: ardupilot``), both simulators at MIXED_SPEEDUP."""
    arduplane = arduplane_paths()
    if arduplane is None:
        pytest.skip("MAVPLAN_ARDUPLANE is not set: the mixed fleet needs an ArduPlane SITL beside PX4")
    doc = yaml.safe_load((ROOT / "missions/px4_sitl.yaml").read_text())
    doc["name"] = "mixed_sitl"
    doc["uavs"][1]["firmware"] = "ardupilot"
    # ArduPlane 4.7 refuses to arm with a DO_LAND_START in its mission unless RTL_AUTOLAND is set
    # ("Arm: DO_LAND_START set and RTL_AUTOLAND disabled"): end in a loiter (PX4 still gets its landing after it)
    doc["vehicle"]["end"] = "loiter"
    scenario_file = tmp_path / "mixed_sitl.yaml"
    scenario_file.write_text(yaml.safe_dump(doc, sort_keys=False))
    planned = tmp_path / "plan"
    subprocess.run([sys.executable, "-m", "mavplan", "plan", str(scenario_file), "-o", str(planned), "--monte-carlo", "0",
                    "--no-figures"], check=True, capture_output=True)
    fleet = load_fleet_plan(planned)
    assert [u.mission.firmware.value for u in fleet.uavs] == ["px4", "ardupilot"]
    homes = [tuple(float(x) for x in enu_to_geodetic(*u.home_enu, fleet.origin)) for u in fleet.uavs]
    px4_inst = start_px4_instances(px4, tmp_path / "sitl", [homes[0][:2]], speed_factor=MIXED_SPEEDUP)
    ap_inst: list = []
    observers: dict[str, Observer] = {}
    try:
        ap_inst = start_instances(*arduplane, tmp_path / "sitl_ap", [homes[1]], speedup=MIXED_SPEEDUP, sysids=[2],
                                      first=4)
        links = ["--link", f"uav1={px4_inst[0].url}", "--link", f"uav2={ap_inst[0].url}"]
        out = tmp_path / "flight"
        observers["uav1"] = Observer(px4_inst[0].observer_url, fleet.origin).start()
        proc = subprocess.Popen([sys.executable, "-m", "mavplan", "fly", str(planned), *links, "--no-live", "--no-figures",
                                 "-o", str(out)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        time.sleep(3.0)  # ArduPlane starts simulating once mavplan holds SERIAL0; the observer joins on SERIAL1
        observers["uav2"] = Observer(ap_inst[0].observer_url, fleet.origin).start()
        try:
            stdout, _ = proc.communicate(timeout=1200)
        except subprocess.TimeoutExpired:
            proc.kill()
            stdout, _ = proc.communicate()
            raise AssertionError(f"mavplan fly did not finish in 1200 s:\n{stdout[-3000:]}") from None
        time.sleep(10.0)  # record on past the ends
        for o in observers.values():
            o.stop()
        assert proc.returncode == 0, f"mavplan fly exited {proc.returncode}:\n{stdout[-4000:]}"
        ev = judge(fleet, observers)
    finally:
        for o in observers.values():
            if not o._stop.is_set():
                o.stop()
        stop_px4_instances(px4_inst)
        stop_instances(ap_inst)
    lines = [f"mixed: start spread {ev['start_spread_s']:.2f} s, min separation {ev['min_separation_m']:.0f} m"]
    for n, r in ev["uavs"].items():
        lines.append(f"{n}: cross-track p95 {r['cross_track_m']['p95']:.1f} m, clock error p95 "
                     f"{r['clock_error_m']['p95']:.1f} m, arrival {r['arrival_error_s']} s")
    print("\n".join(lines))
    text = "\n".join(lines) + "\n" + stdout[-2000:]
    assert ev["start_spread_s"] <= BOUNDS["start_spread_s"], text
    assert ev["min_separation_m"] >= fleet.d_min, text
    for r in ev["uavs"].values():
        assert r["cross_track_m"]["p95"] <= BOUNDS["cross_track_p95_m"], text
        assert r["clock_error_m"]["p95"] <= BOUNDS["clock_error_p95_m"], text
