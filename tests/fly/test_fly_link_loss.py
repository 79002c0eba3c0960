"""A silent link is not an abort: ``mavplan fly`` through the fault relay (mavplan.link.relay) to two mock planes.

uav1's link is silenced for 60 s of its own time starting 20 s after its
release (``seq:RELEASE+20,+60``, on the vehicle's clock as the relay reads
it); uav2's link is untouched.  With ``--on-link-loss continue`` (the default)
the flight completes and the outage is reported in flight.json, the output
and the summary; with ``abort`` the old behaviour stays; an operator's Ctrl-C
during an outage makes ``fly`` wait for the silent UAV and make it safe too.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import threading
import time

import pytest

from mavplan.link.mock_vehicle import MockFleet, MockVehicleConfig
from mavplan.link.relay import FaultRelay, parse_outage

SPEEDUP = 10.0
#: wall s: 20 s of vehicle time at the speed-up, inside the 60 s outage.  At 1 s a loaded CI machine held
#: the reading back long enough for a false outage (uav1 "OUT OF CONTACT" while holding, before the relay
#: had silenced anything).
LINK_TIMEOUT = "2.0"


def _configs():
    return [MockVehicleConfig(sysid=i, fly=True, speedup=SPEEDUP, boot_offset_s=37.0 * i) for i in (1, 2)]


def _fly(plane_sitl_dir, out, url1, url2, *extra):
    args = [sys.executable, "-m", "mavplan", "fly", str(plane_sitl_dir), "--link", f"uav1={url1}", "--link",
            f"uav2={url2}", "--no-live", "--no-figures", "--link-timeout", LINK_TIMEOUT, "-o", str(out), *extra]
    return subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def _out_of_contact_now(lines: list[str], name: str) -> bool:
    """Whether fly's last word on ``name``'s link is that it is out of contact."""
    said = [ln for ln in list(lines) if f"{name}: OUT OF CONTACT" in ln or f"{name}: link back after" in ln]
    return bool(said) and "OUT OF CONTACT" in said[-1]


def _release_seq(fleet_plan) -> int:
    return int(fleet_plan.uavs[0].mission.release.release_seq)


@pytest.mark.timeout(360)
def test_a_60_s_outage_on_one_uav_is_flown_through_and_reported(plane_sitl_dir, fleet, tmp_path):
    out = tmp_path / "flight"
    outage = parse_outage(f"seq:{_release_seq(fleet)}+20,+60")
    with MockFleet(_configs()) as mocks, FaultRelay(mocks.urls[0], outages=[outage], name="uav1") as relay:
        proc = _fly(plane_sitl_dir, out, relay.url, mocks.urls[1])
        stdout, _ = proc.communicate(timeout=300)
        records = relay.records()
    assert proc.returncode == 0, stdout[-4000:]
    assert len(records) == 1 and records[0].end_boot_s is not None, records  # the relay did silence it, once
    silenced = records[0].end_boot_s - records[0].start_boot_s
    assert 59.0 <= silenced <= 62.0
    report = json.loads((out / "flight.json").read_text())
    assert report["ok"] and {v["state"] for v in report["vehicles"].values()} == {"done"}
    assert report["on_link_loss"] == "continue"
    assert report["vehicles"]["uav2"]["outages"] == []
    (o,) = report["vehicles"]["uav1"]["outages"]
    # fly's outage runs from the last position heard before the silence to the first after it (5 Hz reports)
    assert records[0].start_boot_s - 1.0 <= o["start_boot_s"] <= records[0].start_boot_s + 0.5
    assert records[0].end_boot_s - 0.5 <= o["end_boot_s"] <= records[0].end_boot_s + 1.5
    assert 59.0 <= o["duration_s"] <= 63.0 and o["state"] in ("lead-in", "timed")
    assert o["start_plan_s"] is not None and o["end_plan_s"] > o["start_plan_s"]
    assert report["outages"] == [{"uav": "uav1", **o}]
    assert "uav1: OUT OF CONTACT" in stdout and "uav1: link back after" in stdout
    assert "uav1: out of contact from vehicle time" in stdout.split("outputs:")[0]  # the summary


@pytest.mark.timeout(360)
def test_on_link_loss_abort_keeps_the_old_behaviour(plane_sitl_dir, fleet, tmp_path):
    outage = parse_outage(f"seq:{_release_seq(fleet)}+20,+60")
    with MockFleet(_configs()) as mocks, FaultRelay(mocks.urls[0], outages=[outage], name="uav1") as relay:
        proc = _fly(plane_sitl_dir, tmp_path / "flight", relay.url, mocks.urls[1], "--on-link-loss", "abort")
        stdout, _ = proc.communicate(timeout=300)
        modes = [v.flight().mode for v in mocks.vehicles]
    assert proc.returncode == 1, stdout[-4000:]
    assert "flight aborted: link to uav1 silent for" in stdout
    # the abort reaches uav1 once its link is back: fly waited for it instead of leaving it in AUTO
    assert modes == ["LOITER", "LOITER"], stdout[-4000:]
    assert "uav1: aborted: LOITER" in stdout and "uav2: aborted: LOITER" in stdout


@pytest.mark.timeout(360)
def test_fly_does_not_exit_while_a_uav_out_of_contact_is_not_safe(plane_sitl_dir, fleet, tmp_path):
    """Ctrl-C during uav1's 300 s outage: uav2 loiters at once, uav1 once the relay lets it be heard again."""
    outage = parse_outage(f"seq:{_release_seq(fleet)}+10,+300")
    with MockFleet(_configs()) as mocks, FaultRelay(mocks.urls[0], outages=[outage], name="uav1") as relay:
        proc = _fly(plane_sitl_dir, tmp_path / "flight", relay.url, mocks.urls[1])
        lines: list[str] = []

        def read() -> None:
            assert proc.stdout is not None
            lines.extend(proc.stdout)

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        deadline = time.monotonic() + 250
        while not relay.silenced:  # the relay's outage, not a loaded machine's pause in fly's reading
            assert proc.poll() is None and time.monotonic() < deadline, "".join(lines)
            time.sleep(0.1)
        while not _out_of_contact_now(lines, "uav1"):
            assert proc.poll() is None and time.monotonic() < deadline, "".join(lines)
            time.sleep(0.1)
        proc.send_signal(signal.SIGINT)
        while not any("uav1: out of contact for" in ln and "waiting to reach it" in ln for ln in lines):
            assert proc.poll() is None, "fly exited with uav1 out of contact and in AUTO:\n" + "".join(lines)
            assert time.monotonic() < deadline, "".join(lines)
            time.sleep(0.1)
        assert mocks.vehicles[0].flight().mode == "AUTO"
        assert proc.poll() is None  # still waiting while the relay keeps uav1 silent
        proc.wait(timeout=120)
        reader.join(timeout=5)
        modes = [v.flight().mode for v in mocks.vehicles]
        records = relay.records()
    text = "".join(lines)
    assert proc.returncode == 1, text
    assert records and records[0].end_boot_s is not None  # fly outlasted the outage
    assert modes == ["LOITER", "LOITER"], text
    assert "uav1: heard again after" in text and "uav1: aborted: LOITER" in text and "uav2: aborted: LOITER" in text
