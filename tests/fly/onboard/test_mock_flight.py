"""A mock flight with the on-board clock keeper: the applet (under lupa in each mock) releases and keeps the clock.

``mavplan fly --onboard-clock`` gives each applet t0 as a GPS instant and its
release instant, then sends nothing more: no release, no DO_CHANGE_SPEED.
The judged figures are the ground's record (GLOBAL_POSITION_INT), with the
loose bounds of tests/fly/test_fly_mock.py (a kinematic model, a loaded machine).
"""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
import sys
import time

import pytest

from mavplan.fly.onboard import APPLET, TABLE_NAME
from mavplan.fly.onboard.table import write_tables
from mavplan.fly.plan import load_fleet_plan
from mavplan.link.connection import mavlink, mavutil
from mavplan.link.mock_vehicle import MockFleet, MockVehicleConfig

SPEEDUP = 10.0


def _scripts(plane_sitl_dir, tmp_path) -> list:
    """One scripts/ directory per UAV: the applet and that UAV's table under the name the applet reads."""
    fleet = load_fleet_plan(plane_sitl_dir)
    tables = write_tables(fleet, tmp_path / "tables")
    out = []
    for u, table in zip(fleet.uavs, tables):
        d = tmp_path / f"{u.name}_scripts"
        d.mkdir()
        shutil.copy(APPLET, d / APPLET.name)
        shutil.copy(table, d / TABLE_NAME)
        out.append(d / APPLET.name)
    return out


@pytest.mark.timeout(400)
def test_the_applet_releases_and_keeps_the_clock_while_the_ground_only_watches(plane_sitl_dir, tmp_path):
    scripts = _scripts(plane_sitl_dir, tmp_path)
    cfgs = [MockVehicleConfig(sysid=i + 1, fly=True, speedup=SPEEDUP, boot_offset_s=37.0 * i, lua_script=str(s))
            for i, s in enumerate(scripts)]
    out = tmp_path / "flight"
    with MockFleet(cfgs) as fleet:
        args = [sys.executable, "-m", "mavplan", "fly", str(plane_sitl_dir), "--link", f"uav1={fleet.urls[0]}",
                "--link", f"uav2={fleet.urls[1]}", "--no-live", "--no-figures", "--onboard-clock", "--tune-guidance", "off", "-o", str(out)]
        proc = subprocess.run(args, capture_output=True, text=True, timeout=360)
        texts = [v.statustexts() for v in fleet.vehicles]
        params = [(v.autopilot.params["MVP_ENABLE"], v.autopilot.params["MVP_MODE"]) for v in fleet.vehicles]
        errors = [v.autopilot.script.error for v in fleet.vehicles]
    stdout = proc.stdout
    assert proc.returncode == 0, stdout[-3000:]
    assert errors == [None, None]
    assert params == [(0.0, 0.0), (0.0, 0.0)]  # restored after the flight
    report = json.loads((out / "flight.json").read_text())
    assert report["ok"] and {v["state"] for v in report["vehicles"].values()} == {"done"}
    for name, t in zip(("uav1", "uav2"), texts):
        assert any(x.startswith(f"MVP: v1: {name}, 81 rows") for x in t), t
        assert any(x.startswith("MVP: release at t") for x in t), t
        assert f"{name}: on-board clock keeper leads (MVP_MODE 1)" in stdout
        assert report["vehicles"][name]["tuned_for_flight"] == {"MVP_ENABLE": 1.0, "MVP_MODE": 1.0}
    ev = report["evaluation"]
    lines = [f"start spread {ev['start_spread_s']:.2f} s"] + [
        f"{n}: clock error p95 {r['clock_error_m']['p95']:.1f} m, arrival {r['arrival_error_s']:+.1f} s"
        for n, r in ev["uavs"].items()]
    print("\n" + "\n".join(lines))
    print("\n".join(x for t in texts for x in t if x.startswith("MVP")))
    print("\n".join(ln for ln in stdout.splitlines() if "t0" in ln or "start" in ln or "release" in ln))
    assert ev["start_spread_s"] <= 2.0, lines
    assert ev["min_separation_m"] >= ev["d_min_m"]
    for r in ev["uavs"].values():
        assert r["clock_error_m"]["p95"] <= 80.0, lines
        assert r["arrival_error_s"] is not None and abs(r["arrival_error_s"]) <= 5.0, lines
    # the ground never released a hold, and sent no speed command once the UAV left its hold: the applet did
    # both (before the release the ground may still trim the hold airspeed to align the phases, docs/fly.md)
    fleet_plan = load_fleet_plan(plane_sitl_dir)
    for u in fleet_plan.uavs:
        name, hold_seq = u.name, u.mission.release.hold_seq
        conn = mavutil.mavlink_connection(str(out / f"{name}.tlog"))
        sent, named, seq = [], set(), 0
        while (m := conn.recv_match()) is not None:
            if m.get_type() == "MISSION_CURRENT" and m.get_srcSystem() != 255:
                seq = max(seq, m.seq)
            if m.get_type() in ("COMMAND_LONG", "MISSION_SET_CURRENT") and m.get_srcSystem() == 255:
                if m.get_type() == "MISSION_SET_CURRENT" or m.command == mavlink.MAV_CMD_DO_SET_MISSION_CURRENT:
                    sent.append(("release", seq))
                elif m.command == mavlink.MAV_CMD_DO_CHANGE_SPEED and seq > hold_seq:
                    sent.append(("speed", seq))
            if m.get_type() == "NAMED_VALUE_FLOAT" and m.name.startswith("MVP_CMD") and m.value > 0:
                named.add(m.name)
        assert sent == [], sent
        assert named == {"MVP_CMD"}  # the applet commanded airspeeds


def test_mock_config_runs_a_script_only_when_flying(tmp_path):
    s = tmp_path / "x.lua"
    s.write_text("gcs:send_text(6, 'hello') return nil\n")
    cfg = dataclasses.replace(MockVehicleConfig(fly=True, speedup=5.0), lua_script=str(s))
    with MockFleet([cfg]) as fleet:
        deadline = time.monotonic() + 10.0
        while "hello" not in fleet.vehicles[0].statustexts():
            assert time.monotonic() < deadline, "the script's STATUSTEXT never came"
            time.sleep(0.05)
        assert fleet.vehicles[0].autopilot.script.error == "finished"  # it returned no function: run once
