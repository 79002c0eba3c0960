"""``mavplan fly --timed-hold``: a PX4 whose link is gone at its release still leaves its hold on time.

Two mock PX4 (their in-flight mission upload held to PX4 SITL's recording:
tests/link/mock_vehicle/test_px4_timed_hold.py) fly missions/px4_sitl.yaml.
uav1's link goes through the fault relay, silenced from 1 s after ``fly``
says uav1's timed hold is set until 5 s after its last timed item: the
release, and everything after it, happen without the ground.  The mocks'
own state says when each UAV really left its hold.
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time

import pytest

from mavplan.fly.flight import TIMED_HOLD_TOLERANCE_S
from mavplan.fly.plan import load_fleet_plan
from mavplan.link.mock_vehicle import MockFleet, MockVehicleConfig
from mavplan.link.relay import FaultRelay, parse_outage

SPEEDUP = 10.0
#: Wall seconds from the mock's ack to fly's reading of it on a busy machine (what dates the timer's start).
RECKONING_WALL_S = 0.1
#: The speed-up both mocks fall to when uav1 goes silent (the "slowed" case).
SLOWED_TO = 4.0


class _Releases:
    """Each mock's true boot second of leaving its hold (first current item past it), sampled every 20 ms wall."""

    def __init__(self, vehicles, holds: list[int]):
        self.vehicles, self.holds = vehicles, holds
        self.left: list[float | None] = [None] * len(vehicles)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            for i, v in enumerate(self.vehicles):
                if self.left[i] is None and v.autopilot.get_current() > self.holds[i] and not v.flight().on_ground:
                    self.left[i] = v.flight().sim_s
            time.sleep(0.02)

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)


@pytest.mark.timeout(300)
@pytest.mark.parametrize("slowed_to", [None, SLOWED_TO], ids=["steady", "slowed"])
def test_a_px4_silent_from_before_its_release_to_the_end_is_released_by_its_timed_hold(px4_sitl_dir, tmp_path, slowed_to):
    """``slowed``: from the silence on, both simulators run at SLOWED_TO, as a loaded machine slows PX4 SIH
    (factor 3 ran 1.0-1.9 with its link silenced).  The silent UAV's clock fit still says 10x; fly waits for
    it at the heard UAV's pace and does not give up before it has flown to its end."""
    fleet_plan = load_fleet_plan(px4_sitl_dir)
    holds = [u.mission.release.hold_seq for u in fleet_plan.uavs]
    last_timed = fleet_plan.uavs[0].mission.timed_seqs[-1]
    cfgs = [MockVehicleConfig(sysid=u.link.sysid, firmware="px4", fly=True, speedup=SPEEDUP, boot_offset_s=37.0 * i,
                              home=u.mission.plan.home_lat_lon_alt) for i, u in enumerate(fleet_plan.uavs)]
    out = tmp_path / "flight"
    lines: list[str] = []
    with MockFleet(cfgs) as mocks, FaultRelay(mocks.urls[0], outages=[], name="uav1") as relay:
        releases = _Releases(mocks.vehicles, holds)
        args = [sys.executable, "-m", "mavplan", "fly", str(px4_sitl_dir), "--link", f"uav1={relay.url}",
                "--link", f"uav2={mocks.urls[1]}", "--timed-hold", "--no-live", "--no-figures",
                "--link-timeout", "1.0", "--reacquire-timeout", "30", "-o", str(out)]
        proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        assert proc.stdout is not None
        for ln in proc.stdout:
            lines.append(ln)
            if "uav1: timed hold set" in ln and not relay.outages:
                relay.outages.append(parse_outage(f"boot:{relay.clock.boot_s + 1.0:.1f},seq:{last_timed}+5"))
                for mock in mocks.vehicles if slowed_to else []:
                    mock.set_speedup(slowed_to)
        proc.wait(timeout=240)
        releases.stop()
        records = relay.records()
    stdout = "".join(lines)
    (tmp_path / "fly.log").write_text(stdout)
    assert proc.returncode == 0, stdout[-4000:]
    report = json.loads((out / "flight.json").read_text())
    assert report["ok"] and {v["state"] for v in report["vehicles"].values()} == {"done"}, stdout[-3000:]
    held = report["vehicles"]["uav1"]["timed_hold"]
    assert held is not None and held["released_by"].startswith("timer"), held
    assert report["vehicles"]["uav2"]["timed_hold"]["released_by"] == "ground"
    (outage,) = records
    left1, left2 = releases.left
    assert left1 is not None and left2 is not None
    assert outage.start_boot_s < left1 < outage.end_boot_s  # the release came inside the silence
    assert "its timed hold releases it on board" in stdout
    # the timer ends where fly reckoned (the mock takes the mission PX4's 2.2 s after the ack), and that is within
    # TIMED_HOLD_TOLERANCE_S of where the start put uav1's release.  fly dates the ack by its arrival, so the
    # ack's trip to fly's reader and this test's 20-ms sampling count times the speed-up (CI: 0.603 s off at 10x)
    assert abs(left1 - held["expected_release_boot_s"]) <= (RECKONING_WALL_S + 0.02) * SPEEDUP, (left1, held)
    assert abs(held["expected_release_boot_s"] - held["planned_release_boot_s"]) <= TIMED_HOLD_TOLERANCE_S, held
    uav2_planned = report["start"]["release_target_boot_s"]["uav2"]
    # the ground's release is sent early by the command's trip and the firmware's reaction (1 + 0.15 x speed-up s)
    assert -(1.0 + 0.15 * SPEEDUP) - 1.0 <= left2 - uav2_planned <= 1.0, (left2, uav2_planned)
