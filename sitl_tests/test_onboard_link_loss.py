"""The jammer takes an ArduPlane's link once t0 is agreed, in real ArduPlane SITL: its applet flies on.

Two ArduPlane SITL of missions/plane_sitl.yaml with the on-board clock keeper
(``mavplan fly --onboard-clock``, scripting on, ``mavplan_clock.lua`` and its
table in each ``scripts/``).  uav1's link goes through the fault relay
(mavplan.link.relay), silenced from 1 s (of uav1's time) after fly says it gave
uav1 t0 (``uav1: t0 GPS week ...``) until 5 s after its last timed item: the
release and the whole schedule happen without the ground, then the link comes
back and fly restores uav1's parameters.  Judged from the test's own recording
on each simulator's second port, not through the relay
(:func:`sitl_tests.harness.judge`).

Bounds as in test_onboard_clock.py, with room for a loaded CI machine
(bench/fly_jam_bench.py ``--backend arduplane --cases c`` gives the figures:
clock error p95 25.0 m over the whole flight, spread 0.02 s, arrival +0.1 s):
start spread 2 s, clock error p95 45 m, arrival within 5 s.

Needs ``MAVPLAN_ARDUPLANE`` (skipped with the reason without it).
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from mavplan.fly.onboard import APPLET, TABLE_NAME
from mavplan.fly.onboard.table import write_tables
from mavplan.fly.plan import load_fleet_plan
from mavplan.geodesy import enu_to_geodetic
from mavplan.link.relay import FaultRelay
from sitl_tests.harness import (
    Observer,
    figures,
    judge,
    run_fly_with_late_outages,
    schedule_end,
    start_instances,
    stop_instances,
)

ROOT = Path(__file__).resolve().parents[1]
BOUNDS = {"start_spread_s": 2.0, "clock_error_p95_m": 45.0, "arrival_s": 5.0}
SCRIPTING = {"SCR_ENABLE": 1, "SCR_HEAP_SIZE": 200000}


@pytest.mark.timeout(900)
def test_an_arduplane_silent_from_t0_to_the_end_is_released_and_kept_on_time_by_its_applet(arduplane, tmp_path):
    planned = tmp_path / "plan"
    subprocess.run([sys.executable, "-m", "mavplan", "plan", str(ROOT / "missions/plane_sitl.yaml"), "-o", str(planned),
                    "--monte-carlo", "0", "--no-figures"], check=True, capture_output=True)
    fleet = load_fleet_plan(planned)
    scripts = [{APPLET.name: APPLET, TABLE_NAME: t} for t in write_tables(fleet, planned)]
    homes = [tuple(float(x) for x in enu_to_geodetic(*u.home_enu, fleet.origin)) for u in fleet.uavs]
    sysids = [u.link.sysid or i + 1 for i, u in enumerate(fleet.uavs)]  # type: ignore[union-attr]
    binary, defaults = arduplane
    instances = start_instances(binary, defaults, tmp_path / "sitl", homes, speedup=5, sysids=sysids,  # type: ignore[arg-type]
                                params=SCRIPTING, scripts=scripts)
    observers: dict[str, Observer] = {}
    relay: FaultRelay | None = None
    out = tmp_path / "flight"
    try:
        relay = FaultRelay(instances[0].url, outages=[], name="uav1").start()
        cmd = [sys.executable, "-m", "mavplan", "fly", str(planned), "--link", f"uav1={relay.url}",
               "--link", f"uav2={instances[1].url}", "--onboard-clock", "--no-live", "--no-figures", "-o", str(out)]
        def observe() -> None:  # the simulation starts once SERIAL0 is held; the observers join on SERIAL1
            for u, inst in zip(fleet.uavs, instances):
                observers[u.name] = Observer(inst.observer_url, fleet.origin).start()

        starter = threading.Timer(3.0, observe)
        starter.start()
        rc, stdout = run_fly_with_late_outages(cmd, 800.0, {"uav1": relay},
                                               {"uav1": ("uav1: t0 GPS week", schedule_end(fleet, "uav1"))})
        starter.join()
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
        stop_instances(instances)
    report = json.loads((out / "flight.json").read_text())
    summary, text = figures(ev, stdout)
    print(summary)
    assert report["ok"] and {v["state"] for v in report["vehicles"].values()} == {"done"}, text
    (outage,) = records  # the relay silenced uav1 once, from before its release to the end of its schedule
    released = report["start"]["release_target_boot_s"]["uav1"]
    assert outage.start_boot_s < released and outage.end_boot_s is not None, (outage, released)
    assert len(report["vehicles"]["uav1"]["outages"]) == 1, report["vehicles"]["uav1"]["outages"]
    assert "its applet releases on board" in stdout, text
    assert "uav1: MVP_ENABLE restored to" in stdout, text  # with the link back, uav1's parameters restored
    assert ev["start_spread_s"] <= BOUNDS["start_spread_s"], text
    assert ev["min_separation_m"] >= fleet.d_min, text
    for r in ev["uavs"].values():
        assert r["clock_error_m"]["p95"] <= BOUNDS["clock_error_p95_m"], text
        assert r["arrival_error_s"] is not None and abs(r["arrival_error_s"]) <= BOUNDS["arrival_s"], text
