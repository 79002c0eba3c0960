"""The synchronized start of two identical ArduPlane SITL airframes holding in the same wind (issue 16).

Two instances of one airframe, one plan (missions/plane_sitl_wind.yaml: the
holds have one radius), one wind (SIM_WIND_SPD 5, SIM_WIND_TURB 1): the holds
are flown with equal periods, so their release passes keep whatever phase
the staggered launch gave them, and a start that waits for them to drift
never comes.  ``mavplan fly`` must move the phases with the hold airspeed and
release both within ``--start-circles`` (3) of the longest hold circle after
the last UAV holds.

Judged from the test's own recording on each simulator's second port
(:class:`sitl_tests.harness.Observer`), on one timeline fitted from each
instance's boot clock: both UAVs pass their start points q0 within 1 s of
each other.  The flight is stopped (Ctrl-C: LOITER) once both have passed
q0; the timed part is what test_fly_fleet.py judges.

Needs ``MAVPLAN_ARDUPLANE`` (skipped with the reason without it).  Hold the
SITL lock: ``flock /tmp/mavplan-sitl.lock pytest sitl_tests/test_plane_hold_start.py``.
"""

from __future__ import annotations

import json
import queue
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from mavplan.fly.analysis import crossing_time
from mavplan.fly.plan import load_fleet_plan
from mavplan.geodesy import enu_to_geodetic
from sitl_tests.harness import (
    Observer,
    local_wall_at,
    start_instances,
    stop_instances,
)

ROOT = Path(__file__).resolve().parents[1]
START_CIRCLES = 3.0
SPREAD_S = 1.0
#: uav1's simulator home is put this far (m) beyond the plan's, away from its hold: on plane_sitl_wind.yaml both
#: UAVs otherwise reach holds of equal period nearly in phase (a run of 2026-12-24: passes moved by 0.1 s), and
#: the longer transit puts their passes out of phase (runs of 2026-12-24: passes to move -0.6 and +2.6..2.8 s, the
#: holds moving 2.1-2.3 s of it; released 1.39-1.40 circles after the last hold, spread 0.06-0.27 s)
HOME_SHIFT_M = 200.0
#: Wall seconds the whole test may take: boot, take-off, holds, the start and the lead-in at speed-up 5.
WALL_LIMIT_S = 600.0


@pytest.fixture(scope="module")
def planned(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("plane_sitl_wind")
    subprocess.run([sys.executable, "-m", "mavplan", "plan", str(ROOT / "missions/plane_sitl_wind.yaml"), "-o", str(out),
                    "--monte-carlo", "0", "--no-figures"], check=True, capture_output=True)
    return out


def _start_passes(fleet, observers: dict[str, Observer], since_wall: float) -> dict[str, tuple[float, float]] | None:
    """Each UAV's (wall, speed-up) at its pass of q0 after ``since_wall`` (the start's choice: the climb-out may
    cross q0's line before), None until all have passed."""
    out = {}
    for u in fleet.uavs:
        o = observers[u.name]
        n = min(len(o.boot_s), len(o.wall), len(o.enu))  # the observer keeps appending
        boot, wall, pos = np.array(o.boot_s[:n]), np.array(o.wall[:n]), np.array(o.enu[:n])
        after = wall >= since_wall
        if after.sum() < 20:
            return None
        q = u.trajectory
        b = crossing_time(boot[after], pos[after], q[0], q[1] - q[0])
        if b is None or boot[-1] < b + 5.0:
            return None
        out[u.name] = local_wall_at(b, boot, wall)
    return out


@pytest.mark.timeout(int(WALL_LIMIT_S) + 120)
def test_two_identical_planes_holding_in_one_wind_start_within_three_circles(arduplane, planned, tmp_path):
    fleet = load_fleet_plan(planned)
    homes = []
    for i, u in enumerate(fleet.uavs):
        home = np.asarray(u.home_enu, dtype=float).copy()
        if i == 0:  # HOME_SHIFT_M further from its hold: it reaches the hold later, out of the phase it had
            away = home[:2] - np.asarray(u.mission.release.hold_centre_enu, dtype=float)[:2]
            home[:2] += HOME_SHIFT_M * away / max(float(np.linalg.norm(away)), 1e-6)
        lat, lon, h = enu_to_geodetic(*home, fleet.origin)
        homes.append((float(lat), float(lon), float(h)))
    sysids = [u.link.sysid or i + 1 for i, u in enumerate(fleet.uavs)]  # type: ignore[union-attr]
    instances = start_instances(*arduplane, tmp_path / "sitl", homes, speedup=5, sysids=sysids)
    observers: dict[str, Observer] = {}
    out = tmp_path / "flight"
    lines: list[str] = []
    proc = None
    try:
        links = []
        for u, inst in zip(fleet.uavs, instances):
            links += ["--link", f"{u.name}={inst.url}"]
        proc = subprocess.Popen([sys.executable, "-m", "mavplan", "fly", str(planned), *links, "--no-live", "--no-figures",
                                 "-o", str(out), "--sim-wind", "5,0,1", "--home-tolerance", str(HOME_SHIFT_M + 50.0), "--start-circles", str(START_CIRCLES)],
                                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        read: queue.Queue[str | None] = queue.Queue()

        def reader() -> None:
            assert proc is not None and proc.stdout is not None
            for line in proc.stdout:
                read.put(line)
            read.put(None)

        threading.Thread(target=reader, daemon=True).start()
        time.sleep(3.0)  # the simulation starts once mavplan holds SERIAL0; the observer joins on SERIAL1
        for u, inst in zip(fleet.uavs, instances):
            observers[u.name] = Observer(inst.observer_url, fleet.origin).start()
        deadline = time.monotonic() + WALL_LIMIT_S
        passes = None
        ended = False
        chosen_wall: float | None = None
        while time.monotonic() < deadline and not ended:
            try:
                while True:
                    line = read.get(timeout=0.5)
                    if line is None:
                        ended = True
                        break
                    lines.append(line.rstrip())
                    if chosen_wall is None and line.startswith("start chosen"):
                        chosen_wall = time.monotonic()
            except queue.Empty:
                pass
            if chosen_wall is not None:
                passes = _start_passes(fleet, observers, chosen_wall)
            if passes is not None:
                break
        text = "\n".join(lines)
        assert passes is not None, f"no start within {WALL_LIMIT_S:g} s wall (fly {'ended' if ended else 'still running'}):\n{text[-4000:]}"
        proc.send_signal(signal.SIGINT)  # the start is what this test judges: stop (every vehicle LOITER)
        proc.wait(timeout=60)
        while (line := read.get(timeout=5)) is not None:
            lines.append(line.rstrip())
        text = "\n".join(lines)
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
        for o in observers.values():
            o.stop()
        stop_instances(instances)
    report = json.loads((out / "flight.json").read_text())
    start = report["start"]
    rate = float(np.mean([r for _, r in passes.values()]))
    walls = [w for w, _ in passes.values()]
    spread = (max(walls) - min(walls)) * rate
    circles = start["release_after_last_hold_circles"]
    print(f"\nstart: chosen {start['chosen_after_last_hold_s']:.1f} s after the last hold, longest circle "
          f"{start['longest_circle_s']:.1f} s, passes to move {start['needed_shift_s']} s, of which the holds "
          f"{start['hold_shift_s']} s, usage {start['usage']}; "
          f"released after {circles} circles; start spread {spread:.2f} s (observers)")
    assert set(circles) == {u.name for u in fleet.uavs}, text[-3000:]
    assert max(circles.values()) <= START_CIRCLES, (circles, text[-3000:])
    assert spread <= SPREAD_S, (spread, text[-3000:])
    progress = [ln for ln in lines if "aligning:" in ln]
    assert progress, "no progress line while aligning"
