"""How far a vehicle's clock estimate is from its clock *now*, replayed from recorded flights.

``mavplan fly`` puts every vehicle on one timeline through
:class:`mavplan.fly.vehicle.BootClock`, fed with each position report's
``time_boot_ms`` and its arrival time; its ``boot_at(now)`` is what the start's
instant, the releases and the timed holds are read from.  This replays the
GLOBAL_POSITION_INT of ``.tlog`` files (their receive stamps as the wall clock)
through the clock as ``mavplan fly`` feeds it and, every 0.25 wall s, compares
``boot_at(now)`` with the clock as seen in hindsight: a line fitted over the
reports of the 3 wall s around ``now`` (past and future), put through their
fastest.  A simulator that keeps its pace shows the latency of the fastest
report; one whose pace moves with the machine's load shows how far the
estimate lags it.  Instants more than 2 s after the last report (the clock then
coasts, an outage) and the first 30 wall s (the boot) are left out.

    python bench/clock_replay.py RUN_DIR [RUN_DIR ...]           # every uav*.tlog below them
    python bench/clock_replay.py --rate-window 20 --offset-window 20 RUN_DIR   # other windows

With ``--pairs`` it compares instead the UAVs of each flight (the folders holding two or more
``uav*.tlog``), at the same instants: what one UAV's estimate is off less what another's is.  That
difference, over a vehicle's pace, is what a start at one wall instant misses by.

    python bench/clock_replay.py --pairs RUN_DIR [RUN_DIR ...]

Prints, per tlog, the pace range (vehicle s per wall s in 5-s windows) and the
error's percentiles and extremes in vehicle seconds, then all tlogs together.
Run by hand: the figures are the recordings', not this machine's.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mavplan.fly.vehicle import BootClock  # noqa: E402
from mavplan.link.connection import mavutil  # noqa: E402  (MAVLink 2 before pymavlink's default)

SKIP_S = 30.0  # wall s after the first report left out: the boot, and the clock's first fit


def positions(tlog: Path) -> np.ndarray:
    """(wall s, boot s) of every GLOBAL_POSITION_INT the vehicle sent, in the order received."""
    conn = mavutil.mavlink_connection(str(tlog), robust_parsing=True)
    out = []
    while True:
        msg = conn.recv_match(type="GLOBAL_POSITION_INT")
        if msg is None:
            break
        out.append((float(msg._timestamp), msg.time_boot_ms / 1000.0))
    conn.close()
    return np.array(out)


def hindsight(samples: np.ndarray, wall: float, half_s: float = 1.5) -> float | None:
    """The boot time at ``wall`` from the reports of ``wall +- half_s`` (None where they are too few)."""
    near = samples[(samples[:, 0] >= wall - half_s) & (samples[:, 0] <= wall + half_s)]
    if len(near) < 6 or near[-1, 0] - near[0, 0] < 2.0:
        return None
    rate = np.polyfit(near[:, 0], near[:, 1], 1)[0]
    return float(rate * wall + np.max(near[:, 1] - rate * near[:, 0]))


def errors_at(samples: np.ndarray, walls: np.ndarray, make_clock) -> np.ndarray:
    """``boot_at(now) - hindsight(now)`` (vehicle s) at each of ``walls`` (ascending), the clock fed as fly
    feeds it; NaN where it is not known (before the clock is ready, 2 s after a report, no hindsight)."""
    clock, i, errors = make_clock(), 0, np.full(len(walls), np.nan)
    for k, now in enumerate(walls):
        while i < len(samples) and samples[i, 0] <= now:
            clock.add(*samples[i])
            i += 1
        if i == 0 or now - samples[i - 1, 0] > 2.0 or not clock.ready:
            continue
        truth = hindsight(samples, now)
        if truth is not None:
            errors[k] = clock.boot_at(now) - truth
    return errors


def replay(samples: np.ndarray, make_clock, step_s: float = 0.25) -> np.ndarray:
    """The known errors (vehicle s) of one tlog every ``step_s`` wall s after its first SKIP_S."""
    e = errors_at(samples, np.arange(samples[0, 0] + SKIP_S, samples[-1, 0] - 2.0, step_s), make_clock)
    return e[np.isfinite(e)]


def replay_pair(samples: list[np.ndarray], make_clock, step_s: float = 0.25) -> list[np.ndarray]:
    """For each two of one flight's tlogs, ``error_a - error_b`` (vehicle s) at the instants both are known."""
    walls = np.arange(max(s[0, 0] for s in samples) + SKIP_S, min(s[-1, 0] for s in samples) - 2.0, step_s)
    errors = [errors_at(s, walls, make_clock) for s in samples]
    out = []
    for a in range(len(errors)):
        for b in range(a + 1, len(errors)):
            d = errors[a] - errors[b]
            out.append(d[np.isfinite(d)])
    return out


def pace_range(samples: np.ndarray, window_s: float = 5.0) -> tuple[float, float]:
    w, b = samples[:, 0], samples[:, 1]
    rates = []
    for t in np.arange(w[0] + SKIP_S, w[-1] - window_s, window_s):
        sel = (w >= t) & (w < t + window_s)
        if sel.sum() > 5:
            rates.append(np.polyfit(w[sel], b[sel], 1)[0])
    return (float(min(rates)), float(max(rates))) if rates else (float("nan"), float("nan"))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("runs", nargs="+", type=Path, help="tlogs, or folders searched for uav*.tlog")
    ap.add_argument("--rate-window", type=float, default=None, help="BootClock's rate_window_s (default: its own)")
    ap.add_argument("--offset-window", type=float, default=None, help="BootClock's offset_window_s (default: its own)")
    ap.add_argument("--pairs", action="store_true", help="the UAVs of each flight against each other")
    args = ap.parse_args()
    windows = {k: v for k, v in (("rate_window_s", args.rate_window), ("offset_window_s", args.offset_window))
               if v is not None}
    if args.pairs:
        main_pairs(args.runs, windows)
        return
    tlogs = sorted(p for r in args.runs for p in ([r] if r.suffix == ".tlog" else r.rglob("uav*.tlog")))
    print(f"{'tlog':64s} {'pace':>11s} {'n':>5s} {'p1':>6s} {'median':>6s} {'p99':>6s} {'min':>6s} {'max':>6s}")
    every, worst = [], []
    for t in tlogs:
        s = positions(t)
        if len(s) < 50:
            continue
        e = replay(s, lambda: BootClock(**windows))
        if not len(e):
            continue
        lo, hi = pace_range(s)
        q = np.percentile(e, [1, 50, 99])
        every.append(e)
        worst.append(float(np.max(np.abs(e))))
        print(f"{str(t)[-64:]:64s} {lo:5.2f}-{hi:<5.2f} {len(e):5d} {q[0]:6.2f} {q[1]:6.2f} {q[2]:6.2f} "
              f"{e.min():6.2f} {e.max():6.2f}")
    if every:
        e = np.concatenate(every)
        q = np.percentile(e, [1, 50, 99])
        clock = BootClock(**windows)
        print(f"{len(every)} tlogs, {len(e)} instants, windows rate {clock.rate_window_s:g} s, offset "
              f"{clock.offset_window_s:g} s: error p1 {q[0]:.2f}, median {q[1]:.2f}, p99 {q[2]:.2f}, "
              f"mean |error| {np.mean(np.abs(e)):.3f}, largest |error| {max(worst):.2f} vehicle s")


def main_pairs(runs: list[Path], windows: dict[str, float]) -> None:
    flights = sorted({p.parent for r in runs for p in r.rglob("uav*.tlog")})
    every = []
    for f in flights:
        samples = [positions(t) for t in sorted(f.glob("uav*.tlog"))]
        if len(samples) < 2 or min(len(s) for s in samples) < 100:
            continue
        pairs = replay_pair(samples, lambda: BootClock(**windows))
        every += pairs
        d = np.abs(np.concatenate(pairs))
        if len(d):
            print(f"{str(f)[-64:]:64s} {len(samples)} UAVs: |difference| median {np.median(d):.3f}, "
                  f"p99 {np.percentile(d, 99):.3f}, largest {d.max():.2f} vehicle s")
    if every:
        d = np.abs(np.concatenate(every))
        q = np.percentile(d, [50, 95, 99])
        clock = BootClock(**windows)
        print(f"{len(every)} pairs, {len(d)} instants, windows rate {clock.rate_window_s:g} s, offset "
              f"{clock.offset_window_s:g} s: |difference| median {q[0]:.3f}, p95 {q[1]:.3f}, p99 {q[2]:.3f}, "
              f"largest {d.max():.2f} vehicle s")


if __name__ == "__main__":
    main()
