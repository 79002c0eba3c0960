"""The vehicles' own link-loss failsafe, known before take-off (mavplan.fly.link_loss, the preflight, the mock).

Unit: what each ArduPlane / PX4 parameter combination does in AUTO, and the
setting that lets the mission go on.  Mock: a vehicle whose failsafe would RTL
is refused (saying what to do), ``--link-loss-continue`` suspends it for the
flight and restores it after, and the mock's failsafe really RTLs when the
link goes quiet and nothing was suspended (mavplan.link.mock_vehicle.failsafe).
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from mavplan.fly.flight import Flight, FlyOptions
from mavplan.fly.link_loss import ardupilot_link_loss, px4_link_loss
from mavplan.fly.plan import load_fleet_plan
from mavplan.link.mock_vehicle import MockFleet, MockVehicleConfig
from mavplan.link.mock_vehicle.failsafe import link_loss_action
from mavplan.link.mock_vehicle.params import Params
from mavplan.link.relay import FaultRelay, parse_outage
from mavplan.mission.items import Firmware

AP = {"FS_GCS_ENABL": 0.0, "FS_SHORT_ACTN": 0.0, "FS_LONG_ACTN": 0.0, "FS_LONG_TIMEOUT": 5.0}
PX4 = {"NAV_DLL_ACT": 0.0, "COM_DL_LOSS_T": 10.0, "COM_DLL_EXCEPT": 0.0}


@pytest.mark.parametrize("enable", [1, 2, 3])
def test_every_non_zero_fs_gcs_enabl_triggers_in_auto_and_fs_long_actn_decides(enable):
    rtl = ardupilot_link_loss(AP | {"FS_GCS_ENABL": enable, "FS_LONG_ACTN": 1, "FS_LONG_TIMEOUT": 20})
    assert not rtl.continues and rtl.action == "RTL" and rtl.after_s == 20.0
    assert rtl.fix == {"FS_GCS_ENABL": 0.0} and "FS_LONG_TIMEOUT 20 s" in rtl.text
    for action in (0, 4):  # continue, AUTO: the mission goes on
        assert ardupilot_link_loss(AP | {"FS_GCS_ENABL": enable, "FS_LONG_ACTN": action}).continues
    glide = ardupilot_link_loss(AP | {"FS_GCS_ENABL": enable, "FS_LONG_ACTN": 2})
    assert not glide.continues and glide.action == "glide"


def test_ardupilot_without_gcs_failsafe_flies_on_and_unread_parameters_are_not_taken_for_safe():
    off = ardupilot_link_loss(AP)
    assert off.continues and off.fix == {} and "FS_GCS_ENABL 0" in off.text and "RC failsafe" in off.text
    unknown = ardupilot_link_loss({})
    assert not unknown.continues and not unknown.known


def test_px4_dll_failsafe_unless_mission_mode_is_excepted():
    assert px4_link_loss(PX4).continues  # NAV_DLL_ACT 0
    ret = px4_link_loss(PX4 | {"NAV_DLL_ACT": 2, "COM_DLL_EXCEPT": 4})
    assert not ret.continues and ret.action == "Return" and ret.after_s == 10.0
    assert ret.fix == {"COM_DLL_EXCEPT": 5.0}  # bit 0 added, the offboard exception kept
    assert px4_link_loss(PX4 | {"NAV_DLL_ACT": 2, "COM_DLL_EXCEPT": 1}).continues
    assert px4_link_loss({"NAV_DLL_ACT": 1.0}).fix == {"NAV_DLL_ACT": 0.0}  # no COM_DLL_EXCEPT on this build


def test_the_mocks_failsafe_follows_the_same_rules():
    ap = Params(Firmware.ARDUPILOT, {"FS_GCS_ENABL": 1, "FS_LONG_ACTN": 1})
    assert link_loss_action(Firmware.ARDUPILOT, ap, True, 4.0) is None  # not yet: FS_LONG_TIMEOUT 5
    act = link_loss_action(Firmware.ARDUPILOT, ap, True, 6.0)
    assert act is not None and act.behaviour == "RTL"
    assert link_loss_action(Firmware.ARDUPILOT, Params(Firmware.ARDUPILOT, {"FS_GCS_ENABL": 1}), True, 60.0) is None
    px4 = Params(Firmware.PX4, {"NAV_DLL_ACT": 2})
    act = link_loss_action(Firmware.PX4, px4, True, 11.0)
    assert act is not None and act.behaviour == "RTL"
    assert link_loss_action(Firmware.PX4, Params(Firmware.PX4, {"NAV_DLL_ACT": 2, "COM_DLL_EXCEPT": 1}), True, 60.0) is None


def _preflight(plane_sitl_dir, tmp_path, params: dict, **options) -> Flight:
    fleet_plan = load_fleet_plan(plane_sitl_dir)
    cfgs = [MockVehicleConfig(sysid=i, fly=True, speedup=4.0, params=params if i == 1 else {}) for i in (1, 2)]
    with MockFleet(cfgs) as fleet:
        for u, url in zip(fleet_plan.uavs, fleet.urls):
            u.link = type(u.link)(url, u.link.sysid, u.link.compid)  # type: ignore[union-attr, misc]
        flight = Flight(fleet_plan, FlyOptions(out_dir=tmp_path / "f", live=False, figures=False, **options))
        try:
            flight.connect()
            flight.run_preflight()
        finally:
            flight._close()
    return flight


RTL_ON_LOSS = {"FS_GCS_ENABL": 1.0, "FS_LONG_ACTN": 1.0}


def test_preflight_refuses_a_failsafe_that_would_rtl_mid_schedule_and_says_what_to_do(plane_sitl_dir, tmp_path):
    from mavplan.errors import JobError

    with pytest.raises(JobError) as exc:
        _preflight(plane_sitl_dir, tmp_path, RTL_ON_LOSS)
    text = str(exc.value)
    assert "uav1: if the link drops it switches to RTL 5 s later" in text and "uav2" not in text
    assert "--link-loss-continue sets FS_GCS_ENABL 1 -> 0 for this flight only" in text and "--keep-link-failsafe" in text


def test_keep_link_failsafe_flies_with_it_said(plane_sitl_dir, tmp_path):
    flight = _preflight(plane_sitl_dir, tmp_path, RTL_ON_LOSS, link_failsafe="keep")
    assert all(r.ok for r in flight.preflight.values())
    assert any("--keep-link-failsafe: a link loss ends its mission (RTL)" in n for n in flight.preflight["uav1"].notes)
    assert any("link loss in AUTO: if the link drops it flies on" in n for n in flight.preflight["uav2"].notes)
    assert flight.preflight["uav1"].for_flight == {}


@pytest.mark.timeout(360)
def test_link_loss_continue_suspends_the_failsafe_through_an_outage_and_restores_it(plane_sitl_dir, fleet, tmp_path):
    """uav1 would RTL 5 s into a 60 s outage; with --link-loss-continue it flies its schedule and gets FS_GCS_ENABL 1 back."""
    out = tmp_path / "flight"
    release = int(fleet.uavs[0].mission.release.release_seq)
    cfgs = [MockVehicleConfig(sysid=i, fly=True, speedup=10.0, boot_offset_s=37.0 * i,
                              params=RTL_ON_LOSS if i == 1 else {}) for i in (1, 2)]
    with MockFleet(cfgs) as mocks, FaultRelay(mocks.urls[0], outages=[parse_outage(f"seq:{release}+20,+60")]) as relay:
        proc = subprocess.run([sys.executable, "-m", "mavplan", "fly", str(plane_sitl_dir), "--link", f"uav1={relay.url}",
                               "--link", f"uav2={mocks.urls[1]}", "--no-live", "--no-figures", "--tune-guidance", "off", "--link-timeout", "1",
                               "--link-loss-continue", "-o", str(out)], capture_output=True, text=True, timeout=300)
        after = mocks.vehicles[0].autopilot.params["FS_GCS_ENABL"]  # type: ignore[union-attr]
        records = relay.records()
    assert proc.returncode == 0, proc.stdout[-4000:]
    assert records and records[0].end_boot_s is not None
    assert after == 1.0  # the user's value is back (so, once fly has gone, the vehicle's own failsafe acts again)
    assert "uav1: FS_GCS_ENABL 1 -> 0 for this flight" in proc.stdout and "uav1: FS_GCS_ENABL restored to 1" in proc.stdout
    report = json.loads((out / "flight.json").read_text())
    events = report["vehicles"]["uav1"]["events"]
    restored = next(i for i, e in enumerate(events) if e["text"] == "param FS_GCS_ENABL = 1")
    said = [e["text"] for e in events[:restored] if e["kind"] == "statustext"]
    assert said and not any("GCS Failsafe" in t for t in said), said  # no failsafe while fly flew it (after: the user's)
    assert {v["state"] for v in report["vehicles"].values()} == {"done"}
    assert report["vehicles"]["uav1"]["tuned_for_flight"] == {"FS_GCS_ENABL": 0.0}
    assert len(report["vehicles"]["uav1"]["outages"]) == 1


@pytest.mark.timeout(360)
def test_without_the_suspension_the_mocks_failsafe_rtls_in_the_outage(plane_sitl_dir, fleet, tmp_path):
    """The same outage with --keep-link-failsafe: the mock's GCS failsafe switches uav1 to RTL mid-schedule
    (what --link-loss-continue prevents above), and fly says so once the link is back."""
    release = int(fleet.uavs[0].mission.release.release_seq)
    cfgs = [MockVehicleConfig(sysid=i, fly=True, speedup=10.0, boot_offset_s=37.0 * i,
                              params=RTL_ON_LOSS if i == 1 else {}) for i in (1, 2)]
    with MockFleet(cfgs) as mocks, FaultRelay(mocks.urls[0], outages=[parse_outage(f"seq:{release}+20,+60")]) as relay:
        proc = subprocess.run([sys.executable, "-m", "mavplan", "fly", str(plane_sitl_dir), "--link",
                               f"uav1={relay.url}", "--link", f"uav2={mocks.urls[1]}", "--no-live", "--no-figures",
                               "--link-timeout", "1", "--keep-link-failsafe", "-o", str(tmp_path / "flight")],
                              capture_output=True, text=True, timeout=300)
        texts = mocks.vehicles[0].statustexts()
    assert "uav1: note: --keep-link-failsafe: a link loss ends its mission (RTL)" in proc.stdout, proc.stdout[-3000:]
    assert any("GCS Failsafe On: switched to RTL" in t for t in texts), texts
    assert proc.returncode in (0, 1), proc.stdout[-3000:]  # judged or aborted: either way it exited, naming states
    assert "uav1:" in proc.stdout.split("outputs:")[-1]
