"""The on-board clock keeper in real ArduPlane SITL: two UAVs of missions/plane_sitl.yaml, the ground silent after t0.

Each simulator starts with scripting on (SCR_ENABLE 1, SCR_HEAP_SIZE 200000 in
its defaults: ``--wipe`` applies them at boot) and ``mavplan_clock.lua`` with
its UAV's table (``mavplan.fly.onboard.table``) in ``scripts/`` of its working
directory.  ``mavplan fly --onboard-clock`` sets MVP_ENABLE / MVP_MODE 1, gives
each applet t0 as a GPS instant and its release instant, and then sends
nothing to steer: the applets release their holds and trim their airspeeds.
The flight is judged from the test's own recording on each simulator's second
port (sitl_tests.harness.judge): start spread and clock error p95 against the
issue's targets with room for a loaded machine (start spread 2 s, clock error
p95 45 m; the target, 30 m, is the bench's).

Needs ``MAVPLAN_ARDUPLANE`` (skipped with the reason without it).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from mavplan.fly.onboard import APPLET, TABLE_NAME
from mavplan.fly.onboard.table import write_tables
from mavplan.fly.plan import load_fleet_plan
from sitl_tests.harness import fly_and_judge

ROOT = Path(__file__).resolve().parents[1]
BOUNDS = {"start_spread_s": 2.0, "clock_error_p95_m": 45.0, "arrival_s": 5.0}
SCRIPTING = {"SCR_ENABLE": 1, "SCR_HEAP_SIZE": 200000}


@pytest.mark.timeout(900)
def test_onboard_keepers_start_together_and_keep_the_plans_clock_in_wind(arduplane, tmp_path):
    """5 m/s from the north with 1 m/s turbulence, on the plan made for 6 m/s of wind.

    One flight, in wind: the still-air case asks less of the applet (bench/fly_jam_bench.py flies both).
    """
    scenario, wind = "plane_sitl_wind", "5,0,1"
    planned = tmp_path / "plan"
    subprocess.run([sys.executable, "-m", "mavplan", "plan", str(ROOT / f"missions/{scenario}.yaml"), "-o", str(planned),
                    "--monte-carlo", "0", "--no-figures"], check=True, capture_output=True)
    fleet = load_fleet_plan(planned)
    tables = write_tables(fleet, planned)
    scripts = [{APPLET.name: APPLET, TABLE_NAME: t} for t in tables]
    extra = ["--onboard-clock", "--no-figures"] + (["--sim-wind", wind] if wind else [])
    ev, report, result = fly_and_judge(arduplane, planned, tmp_path, extra, params=SCRIPTING, scripts=scripts,
                                       allow_failure=True)
    texts = {n: [e["text"] for e in v["events"] if e["kind"] == "statustext" and e["text"].startswith("MVP")]
             for n, v in report["vehicles"].items()}
    lines = [f"start spread {ev['start_spread_s']:.2f} s, min separation {ev['min_separation_m']:.0f} m"]
    for n, r in ev["uavs"].items():
        lines.append(f"  {n}: clock error p95 {r['clock_error_m']['p95']:.1f} m, cross-track p95 "
                     f"{r['cross_track_m']['p95']:.1f} m, arrival {r['arrival_error_s']:+.1f} s")
    lines += [f"  {n}: {t}" for n, ts in texts.items() for t in ts]
    print("\n" + "\n".join(lines))
    assert result.returncode == 0, result.stdout[-3000:]
    assert report["ok"] and all(v["state"] == "done" for v in report["vehicles"].values()), lines
    for n, ts in texts.items():
        assert any(t.startswith(f"MVP: v1: {n}, ") for t in ts), ts  # the applet read its table
        assert any(t.startswith("MVP: release at t") for t in ts), ts  # and released its hold itself
        assert not any("error" in t for t in ts), ts
    for n, v in report["vehicles"].items():  # after its release the applet steered, the ground did not
        after = False
        said, sent = 0, []
        for e in v["events"]:
            after = after or e["text"].startswith("MVP: release at t")
            said += after and e["kind"] == "statustext" and e["text"].startswith("Set airspeed")
            if after and e["kind"] == "command" and e["text"].startswith(("airspeed", "release:")):
                sent.append(e["text"])
        assert said >= 5 and not sent, (n, said, sent)
    assert ev["start_spread_s"] <= BOUNDS["start_spread_s"], lines
    assert ev["min_separation_m"] >= fleet.d_min, lines
    for r in ev["uavs"].values():
        assert r["clock_error_m"]["p95"] <= BOUNDS["clock_error_p95_m"], lines
        assert r["arrival_error_s"] is not None and abs(r["arrival_error_s"]) <= BOUNDS["arrival_s"], lines
