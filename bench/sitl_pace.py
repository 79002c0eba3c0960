"""How well PX4 SIH keeps its speed-up on this machine: vehicle seconds per wall second, in 5-s windows.

A synchronized start is one wall instant, expressed on every vehicle's clock through a fit of its
``time_boot_ms`` against the local clock (mavplan.fly.vehicle.BootClock).  A simulator that does not keep
its speed-up moves that instant on its clock; two that slow down together move it alike.  This starts
``--instances`` PX4 SIH at ``--factor`` (sitl_tests/px4_harness.py: own working directories, stopped by
PID), reads ATTITUDE.time_boot_ms from each for ``--seconds`` wall seconds, and prints, after the first
20 s (the boot), each instance's pace in 5-s windows (mean, sd, min, max) and the largest difference
between two instances' paces in one window (what moves a start between them).

    MAVPLAN_PX4=/path/to/px4 flock /tmp/mavplan-sitl.lock python bench/sitl_pace.py --factor 4 --instances 2

Run by hand; the figures depend on the machine and what else runs on it.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mavplan.link.connection import mavlink, mavutil  # noqa: E402  (MAVLink 2 before pymavlink's default)
from sitl_tests.px4_harness import start_px4_instances, stop_px4_instances  # noqa: E402

WINDOW_S = 5.0
BOOT_S = 20.0


def read_clock(url: str, seconds: float, out: list[tuple[float, float]]) -> None:
    """(local monotonic s, vehicle boot s) of every ATTITUDE heard on ``url`` for ``seconds`` wall seconds."""
    conn = mavutil.mavlink_connection(url)
    end, beat = time.monotonic() + seconds, 0.0
    try:
        while time.monotonic() < end:
            if time.monotonic() - beat > 1.0:
                conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                beat = time.monotonic()
            msg = conn.recv_match(type="ATTITUDE", blocking=True, timeout=0.5)
            if msg is not None:
                out.append((time.monotonic(), msg.time_boot_ms / 1000.0))
    finally:
        conn.close()


def paces(samples: list[tuple[float, float]], t_from: float, t_to: float) -> dict[float, float]:
    """Window start (wall s) -> vehicle s per wall s over [start, start + WINDOW_S)."""
    a = np.array(samples)
    out = {}
    for t in np.arange(t_from, t_to - WINDOW_S, WINDOW_S):
        sel = (a[:, 0] >= t) & (a[:, 0] < t + WINDOW_S)
        if sel.sum() > 5:
            out[float(t)] = float(np.polyfit(a[sel, 0] - t, a[sel, 1], 1)[0])
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--factor", type=int, default=4, help="PX4_SIM_SPEED_FACTOR")
    ap.add_argument("--instances", type=int, default=2)
    ap.add_argument("--seconds", type=float, default=90.0, help="wall seconds recorded (the first 20 are left out)")
    args = ap.parse_args()
    root = os.environ.get("MAVPLAN_PX4", "").strip()
    if not root:
        print("MAVPLAN_PX4 is not set: name a PX4 SITL folder (bin/px4, etc/)", file=sys.stderr)
        return 2
    scratch = Path(tempfile.mkdtemp(prefix="sitl_pace_"))
    homes = [(-35.36, 149.16 + 0.01 * i) for i in range(args.instances)]
    instances = start_px4_instances(Path(root), scratch, homes, speed_factor=args.factor)
    data: list[list[tuple[float, float]]] = [[] for _ in instances]
    try:
        started = time.monotonic()
        with ThreadPoolExecutor(len(instances)) as pool:  # every instance read over the same wall seconds
            list(pool.map(lambda pair: read_clock(pair[0].url, args.seconds, pair[1]), zip(instances, data)))
    finally:
        stop_px4_instances(instances)
    windows = [paces(d, started + BOOT_S, started + args.seconds) for d in data]
    for i, w in enumerate(windows):
        r = np.array(list(w.values()))
        print(f"factor {args.factor}, {args.instances} instances: instance {i}: pace {r.mean():.2f} +- {r.std():.2f} "
              f"vehicle s per wall s (min {r.min():.2f}, max {r.max():.2f}, {len(r)} windows of {WINDOW_S:g} s)")
    common = sorted(set.intersection(*(set(w) for w in windows)))
    if len(windows) > 1 and common:
        apart = [max(w[t] for w in windows) - min(w[t] for w in windows) for t in common]
        print(f"largest pace difference between instances in one window: {max(apart):.2f} "
              f"(mean {np.mean(apart):.2f}) vehicle s per wall s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
