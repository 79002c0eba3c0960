"""The jammer takes a PX4's link before its release, in real PX4 SITL (SIH): its timed hold releases it.

Two PX4 SIH fly missions/px4_sitl.yaml with ``mavplan fly --timed-hold``.
uav1's link goes through the fault relay (mavplan.link.relay), silenced from
1 s (of uav1's time) after fly says ``uav1: timed hold set`` until 5 s after
its last timed item: the release and the whole schedule happen without the
ground.  PX4 has no scripting, so what releases uav1 is its mission's hold,
uploaded again once the start is chosen as a NAV_LOITER_TIME that ends at its
release instant.  The flight is judged from the test's own recording on each
simulator's ground-station link, not through the relay
(:func:`sitl_tests.harness.judge`).

Bounds, with room for a loaded CI machine. The silent UAV's start has a
cause of error of its own: from the silence on it flies at the last hold
airspeed the ground sent, so its timer ends with it ahead of or behind its
release point, and it flies the lead-in at that airspeed rather than the one
the start chose (300 m at 19 instead of 17.5 m/s is 1.4 s).  Four runs
(bench/fly_jam_bench.py ``--backend px4 --cases c --timed-hold`` twice, this
test three times) gave start spreads of 0.49, 0.74, 2.18, 4.62 and 2.53 s, and
a CI rehearsal 7.66 s, with uav1 arriving 1.1-5.2 s early.  So: start spread
10 s (a release a circle late would be 27 s), uav1 arrival within 10 s
and clock error p95 200 m (it flies its mission alone after the release:
missions alone is 69-82 m p95, arriving 3.6-4.3 s early); uav2, kept by the
ground, arrival within 8 s and clock error p95 150 m: the judge puts t = 0 at
the mean of both start passes, so half of uav1's start error shows in uav2's
figures too (the CI rehearsal with 7.66 s: uav2 arriving +3.6 s, 78.6 m).
Without the timed hold uav1 never leaves its hold and the fleet is aborted at
the start's bound.

Speed factor 3, not 4: a silent UAV cannot follow its simulator's pace against
the other's, and the judge's start is one wall instant.  PX4 SIH at factor 4
on a 2-core machine ran 3.43 +- 0.38 vehicle s per wall s in 5-s windows once
and 3.84 +- 0.02 an hour later (bench/sitl_pace.py, two idle instances), and
1.6-3.7 inside this test when it failed with a 14.2 s spread here (11.8 s in
CI); at factor 3 2.84 +- 0.10 and 2.92 +- 0.01.

Needs ``MAVPLAN_PX4`` (skipped with the reason without it).
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mavplan.fly.plan import load_fleet_plan
from mavplan.geodesy import enu_to_geodetic
from mavplan.link.relay import FaultRelay
from sitl_tests.harness import Observer, figures, judge, run_fly_with_late_outages, schedule_end
from sitl_tests.px4_harness import px4_root, start_px4_instances, stop_px4_instances

ROOT = Path(__file__).resolve().parents[1]
SPEED_FACTOR = 3
BOUNDS = {"start_spread_s": 10.0, "keeper_arrival_s": 8.0, "alone_arrival_s": 10.0, "keeper_clock_p95_m": 150.0,
          "alone_clock_p95_m": 200.0}


@pytest.fixture(scope="module")
def px4():
    root = px4_root()
    if root is None:
        pytest.skip("MAVPLAN_PX4 is not set (a PX4 SITL folder with bin/px4 and etc/); see sitl_tests/README.md")
    return root


@pytest.mark.timeout(1500)
def test_a_px4_silent_from_before_its_release_to_the_end_leaves_on_time_by_its_timed_hold(px4, tmp_path):
    planned = tmp_path / "plan"
    subprocess.run([sys.executable, "-m", "mavplan", "plan", str(ROOT / "missions/px4_sitl.yaml"), "-o", str(planned),
                    "--monte-carlo", "0", "--no-figures"], check=True, capture_output=True)
    fleet = load_fleet_plan(planned)
    homes = [tuple(float(x) for x in enu_to_geodetic(*u.home_enu, fleet.origin)[:2]) for u in fleet.uavs]
    instances = start_px4_instances(px4, tmp_path / "sitl", homes, speed_factor=SPEED_FACTOR)
    observers: dict[str, Observer] = {}
    relay: FaultRelay | None = None
    out = tmp_path / "flight"
    try:
        for u, inst in zip(fleet.uavs, instances):  # first partner of each ground-station link
            observers[u.name] = Observer(inst.observer_url, fleet.origin).start()
        relay = FaultRelay(instances[0].url, outages=[], name="uav1").start()
        cmd = [sys.executable, "-m", "mavplan", "fly", str(planned), "--link", f"uav1={relay.url}",
               "--link", f"uav2={instances[1].url}", "--timed-hold", "--no-live", "--no-figures", "-o", str(out)]
        rc, stdout = run_fly_with_late_outages(cmd, 1200.0, {"uav1": relay},
                                               {"uav1": ("uav1: timed hold set", schedule_end(fleet, "uav1"))})
        time.sleep(40.0 / SPEED_FACTOR)  # PX4 completes the last waypoint NAV_ACC_RAD early: record to the end
        for o in observers.values():
            o.stop()
        records = relay.records()
        (tmp_path / "fly.log").write_text(stdout)
        assert rc == 0, stdout[-4000:]
        ev = judge(fleet, observers)
    finally:
        if relay is not None:
            relay.stop()
        for o in observers.values():
            if not o._stop.is_set():
                o.stop()
        stop_px4_instances(instances)
    report = json.loads((out / "flight.json").read_text())
    summary, text = figures(ev, stdout)
    print(summary)
    assert report["ok"] and {v["state"] for v in report["vehicles"].values()} == {"done"}, text
    held = report["vehicles"]["uav1"]["timed_hold"]
    assert held is not None and held["released_by"].startswith("timer"), (held, text)
    (outage,) = records  # the relay silenced uav1 once, from before its release to the end of its schedule
    assert outage.start_boot_s < held["expected_release_boot_s"] and outage.end_boot_s is not None, (outage, held)
    assert len(report["vehicles"]["uav1"]["outages"]) == 1, report["vehicles"]["uav1"]["outages"]
    assert "its timed hold releases it on board" in stdout
    assert stdout.count("NAV_FW_ALT_RAD restored to") == 2, text  # with the link back, both restored
    assert ev["start_spread_s"] <= BOUNDS["start_spread_s"], text
    assert ev["min_separation_m"] >= fleet.d_min, text
    for name, r in ev["uavs"].items():
        kept = "alone" if name == "uav1" else "keeper"
        assert r["arrival_error_s"] is not None and abs(r["arrival_error_s"]) <= BOUNDS[f"{kept}_arrival_s"], text
        assert r["clock_error_m"]["p95"] <= BOUNDS[f"{kept}_clock_p95_m"], text
