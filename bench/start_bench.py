"""Bench: the wall time of the synchronized start's search (mavplan.fly.sync.choose_start), idle and beside busy threads.

``mavplan fly`` makes the start choice in its control loop while telemetry
threads parse MAVLink in the same process (and, in the mock tests and the
mock campaign, while mock vehicles run there too).  Each numpy call that
releases the GIL may then wait a whole switch interval to get it back, so
the search's wall time grows with its number of numpy calls, not with its
arithmetic.  This bench times the search on random holds (2, 4 and 8 UAVs,
circles of 80-150 m at 15-24 m/s) with 0 and ``--busy`` pure-Python threads
spinning beside it.

    python bench/start_bench.py [--busy 4] [--repeat 5] [--seed 1]

Prints one row per fleet size: the median wall seconds per choice, idle and busy.
"""

from __future__ import annotations

import argparse
import math
import statistics
import threading
import time

import numpy as np

from mavplan.fly.sync import HoldState, HoldTracker, choose_start


def _holds(n: int, rng: np.random.Generator) -> list[HoldState]:
    """``n`` clockwise holds with a measured turn each, on clocks booted at random moments."""
    out = []
    for i in range(n):
        radius, speed = rng.uniform(80.0, 150.0), rng.uniform(15.0, 24.0)
        phase, boot = rng.uniform(0.0, 2 * math.pi), rng.uniform(0.0, 5000.0)
        tracker = HoldTracker(np.zeros(3))
        omega = speed / radius
        for k in range(int(1.2 * 2 * math.pi / omega * 5)):  # 1.2 turns at 5 Hz
            t = k * 0.2
            a = phase - omega * t
            tracker.add(boot + t, np.array([radius * math.cos(a), radius * math.sin(a), 100.0]), speed)
        profile = tracker.profile(1.0)
        assert profile is not None
        lead = rng.uniform(300.0, 900.0)
        out.append(HoldState(f"uav{i + 1}", profile, rng.uniform(-math.pi, math.pi), lead, speed, speed - 3.0,
                             speed + 3.0, speed, speed - 6.0, speed + 6.0, lambda w, b=boot: w + b, 1.0))
    return out


def _time_choice(holds: list[HoldState], now: float, repeat: int) -> float:
    walls = []
    for _ in range(repeat):
        t = time.perf_counter()
        choose_start(holds, now)
        walls.append(time.perf_counter() - t)
    return statistics.median(walls)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--busy", type=int, default=4, help="pure-Python threads spinning beside the search")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    fleets = {n: _holds(n, rng) for n in (2, 4, 8)}
    now = 1.2 * 2 * math.pi * 150.0 / 15.0  # after every hold's measured turn (wall = boot - offset)
    idle = {n: _time_choice(h, now, args.repeat) for n, h in fleets.items()}
    stop = threading.Event()

    def spin() -> None:
        x = 0
        while not stop.is_set():
            x += 1

    threads = [threading.Thread(target=spin, daemon=True) for _ in range(args.busy)]
    for th in threads:
        th.start()
    try:
        busy = {n: _time_choice(h, now, args.repeat) for n, h in fleets.items()}
    finally:
        stop.set()
    print(f"choose_start, median of {args.repeat} (wall s per choice); busy = {args.busy} spinning threads beside it")
    print(f"{'UAVs':>4} {'idle s':>8} {'busy s':>8}")
    for n in fleets:
        print(f"{n:>4} {idle[n]:>8.4f} {busy[n]:>8.4f}")


if __name__ == "__main__":
    main()
