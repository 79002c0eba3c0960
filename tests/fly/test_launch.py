"""The launch plan (mavplan.fly.launch): order, gate, the printed plan, and a shared-home mock flight."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys

import numpy as np
import pytest

from mavplan.fly.launch import Airborne, heading_takeoff, plan_launch
from mavplan.link.mock_vehicle import MockFleet, MockVehicleConfig
from mavplan.mission.builder import Release

D_MIN = 40.0


def _release(centre, radius=85.0, takeoff=None) -> Release:
    c = np.asarray(centre, dtype=float)
    z = np.zeros(3)
    return Release(hold_seq=3, release_seq=4, hold_centre_enu=c, hold_radius_m=radius, release_point_enu=z,
                   course_deg=90.0, lead_in_start_enu=z, start_enu=z, lead_in_m=300.0, ground_speed_m_s=20.0,
                   release_to_start_s=30.0, takeoff_enu=None if takeoff is None else np.asarray(takeoff, dtype=float))


def _shared_home_pair():
    """Flight 3 of issue 16: one home; uav2's hold (700, 60) lies on uav1's way to (1500, 0)."""
    home = np.zeros(3)
    return [("uav2", home, _release([700, 60, 120], takeoff=[200, 17, 30])),
            ("uav1", home, _release([1500, 0, 120], takeoff=[200, 0, 30]))]


def test_the_uav_whose_climb_out_crosses_the_others_hold_launches_first():
    plan = plan_launch(_shared_home_pair(), D_MIN)
    assert plan.order == ["uav1", "uav2"]
    assert plan.problems == []
    text = "\n".join(plan.lines())
    assert text.startswith("launch plan (uav1 -> uav2;")
    assert "1. uav1: first; climb-out (0, 0) -> take-off (200, 0) -> hold at (1415, 0)" in text
    assert "2. uav2: after uav1 is past its take-off and clear of this route" in text
    assert "holds uav2/uav1:" in text and ": apart" in text


def test_the_gate_waits_for_the_turn_and_a_clear_route():
    plan = plan_launch(_shared_home_pair(), D_MIN)
    route_far = np.array([700.0, -300.0, 100.0])
    states = {"uav1": "takeoff", "uav2": "preflight ok"}
    ok, why = plan.gate("uav2", states, [])
    assert not ok and why == "uav1 to be past its take-off (it is takeoff)"
    states["uav1"] = "to hold"
    near_home = [Airborne("uav1", "to hold", np.array([150.0, 0.0, 40.0]))]
    ok, why = plan.gate("uav2", states, near_home)
    assert not ok and "its climb-out to be clear: uav1 " in why and "(needs 80 m)" in why
    ok, _ = plan.gate("uav2", states, [Airborne("uav1", "to hold", route_far)])
    assert ok
    above = [Airborne("uav1", "to hold", np.array([400.0, 30.0, 120.0 + D_MIN + 1.0]))]
    assert plan.gate("uav2", states, above)[0]  # d_min above the route's top clears it


def test_a_holding_uav_is_judged_by_its_circle_as_flown():
    home = np.zeros(3)
    uavs = [("uav1", home, _release([0, 600, 120], takeoff=[0, 200, 30])),
            ("uav2", home, _release([600, 0, 120], takeoff=[200, 0, 30]))]
    plan = plan_launch(uavs, D_MIN)
    states = {plan.order[0]: "holding", plan.order[1]: "preflight ok"}
    first, second = plan.order
    centre = {n: r.hold_centre_enu for n, _, r in uavs}[first]
    on_circle = centre + np.array([85.0, 0.0, 0.0])
    # the planned 85 m circle is far from the other route; flown 700 m wide it would cross it
    assert plan.gate(second, states, [Airborne(first, "holding", on_circle, centre, 100.0)])[0]
    ok, why = plan.gate(second, states, [Airborne(first, "holding", on_circle, centre, 700.0)])
    assert not ok and f"{first}'s hold (r 700 m as flown)" in why


def test_an_arduplane_route_follows_its_heading():
    home = np.zeros(3)
    to = heading_takeoff(home, [200, 0, 30], 0.0)
    assert to == pytest.approx([0.0, 200.0, 30.0])
    plan = plan_launch(_shared_home_pair(), D_MIN, headings={"uav1": 0.0, "uav2": None})
    assert any("uav1 climbs out on its heading 0 deg" in n for n in plan.notes)
    assert plan.specs["uav1"].route()[1] == pytest.approx([0.0, 200.0, 30.0])


def _stacked_shared_home_plan(plane_sitl_dir, tmp_path):
    """plane_sitl (one home) with uav2 flying uav1's line 100 m to the south: the two holds within 2 d_min, stacked."""
    out = tmp_path / "plan"
    shutil.copytree(plane_sitl_dir, out)
    doc = json.loads((out / "solution.json").read_text())
    t1 = np.array(doc["uavs"][0]["trajectory_enu_m"])
    doc["uavs"][1]["trajectory_enu_m"] = (t1 + [0.0, -100.0, 0.0]).tolist()
    doc["scenario_document"]["uavs"][1].update(start=(t1[0] + [0, -100, 0]).tolist(), end=(t1[-1] + [0, -100, 0]).tolist())
    (out / "solution.json").write_text(json.dumps(doc))
    return out


@pytest.mark.timeout(360)
def test_two_mock_planes_from_one_home_with_stacked_holds_launch_hold_and_fly_without_a_false_abort(plane_sitl_dir, tmp_path):
    plan_dir = _stacked_shared_home_plan(plane_sitl_dir, tmp_path)
    out = tmp_path / "flight"
    configs = [MockVehicleConfig(sysid=i, fly=True, speedup=10.0, boot_offset_s=37.0 * i) for i in (1, 2)]
    with MockFleet(configs) as fleet:
        proc = subprocess.run([sys.executable, "-m", "mavplan", "fly", str(plan_dir), "--link", f"uav1={fleet.urls[0]}",
                               "--link", f"uav2={fleet.urls[1]}", "--no-live", "--no-figures", "-o", str(out)],
                              capture_output=True, text=True, timeout=320, env={**_env(), "COLUMNS": "200"})
    stdout = proc.stdout
    assert proc.returncode == 0, stdout[-3000:] + proc.stderr[-2000:]
    assert "launch plan (uav1 -> uav2;" in stdout
    # the holds within 2 d_min of each other (72 m overlapping before stop 25's lead-in turn, 15 m apart since)
    gap = re.search(r"holds uav1/uav2: (-?\d+) m apart horizontally, 70 m in altitude: stacked", stdout)
    assert gap and int(gap.group(1)) < 2 * 60, stdout[-3000:]
    assert "uav2: launch gate open" in stdout
    assert "ABORT" not in stdout
    report = json.loads((out / "flight.json").read_text())
    assert report["ok"] and {v["state"] for v in report["vehicles"].values()} == {"done"}
    ev = report["evaluation"]
    assert ev["min_separation_m"] >= ev["d_min_m"]
    # uav1 held 70 m above uav2 (the stacked hold), uav2 at the plan's 120 m
    for name, want in (("uav1", 190.0), ("uav2", 120.0)):
        track = report["vehicles"][name]["track"]
        z = np.array(track["enu_m"])[:, 2]
        boot = np.array(track["boot_s"])
        release = report["vehicles"][name]["release_boot_s"]
        held = z[(boot > release - 20.0) & (boot < release - 1.0)]
        assert held.size and np.all(np.abs(held - want) < 12.0), (name, held.min(), held.max())


def _env():
    import os

    return dict(os.environ)
