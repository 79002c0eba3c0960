"""Bench: a randomized flight campaign of ``mavplan fly`` on drawn scenarios and conditions (issue 16).

Each draw (sitl_tests/campaign/draws.py: two to four fixed wings, shared or
apart homes, GT and jammer layouts, paths passing within 100-300 m, wind,
turbulence, home altitude off the plan's, launch delays, link latency) is
planned with ``mavplan plan`` and flown with ``mavplan fly`` on

* ``mock``: one ``mavplan mock-vehicle --fly`` per UAV (``--speedup``, default 10);
* ``arduplane``: ArduPlane SITL, one instance per UAV (MAVPLAN_ARDUPLANE; speed-up 5);
* ``px4``: PX4 SIH, one instance per UAV (MAVPLAN_PX4; PX4_SIM_SPEED_FACTOR 4; no wind model).

Every flight has a wall time-out (``--timeout``, default from the draw:
sitl_tests/campaign/run.py ``flight_bound_s``); at it ``mavplan fly`` gets
SIGTERM (it makes the vehicles safe) and the simulators are stopped by PID.
Hold /tmp/mavplan-sitl.lock around real-SITL runs (``flock``).

    python bench/fly_campaign.py --backend mock --seed 1 --count 20 --csv out/campaign_mock.csv
    MAVPLAN_ARDUPLANE=/path/arduplane flock /tmp/mavplan-sitl.lock python bench/fly_campaign.py --backend arduplane --seed 1 --count 3 --max-uavs 2
    MAVPLAN_PX4=/path/px4 flock /tmp/mavplan-sitl.lock python bench/fly_campaign.py --backend px4 --seed 1 --count 3 --max-uavs 2
    python bench/fly_campaign.py --backend mock --seed 1 --count 3 --plan-arg=--effort --plan-arg=thorough   # thorough plans

One row per flight (conditions, time from the last UAV holding to the last
release in hold circles, cross-track p95, clock error p95, arrival error,
start spread, minimum separation in the timed part and over the whole
airborne flight, flown / planned throughput, outcome and reason), then a
summary: the share of flights meeting each target (cross-track p95 <= 15 m,
clock error p95 <= 30 m, arrival within 2 s, start spread <= 1 s,
separation >= d_min, start within 3 of the fleet's longest hold circles after the last UAV holds), the outcomes
(aborts named true or false against the hard minimum, ``--hard-min``,
default d_min / 2) and the worst cases.  ``--csv`` writes every row.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from sitl_tests.campaign.draws import draw  # noqa: E402
from sitl_tests.campaign.run import (  # noqa: E402
    COLUMNS,
    TARGETS,
    environment_paths,
    fly_draw,
    rejudge,
    sitl_available,
)

SPEEDUPS = {"mock": 10.0, "arduplane": 5.0, "px4": 4.0}
FIRMWARE = {"mock": "ardupilot", "arduplane": "ardupilot", "px4": "px4"}


def _f(x, fmt: str = ".1f") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return format(x, fmt)


def row_line(r: dict) -> str:
    """One flight in two short lines: the draw and its conditions, then the figures and the outcome."""
    start = _f(r["start_circles"], ".1f") + ("+" if not r["started"] and r["start_circles"] is not None else "")
    tp = "-" if r["throughput_ratio"] is None else f"{100 * (r['throughput_ratio'] - 1):+.1f}%"
    head = (f"{r['label']:<12} {r['uavs']}u {r['pattern']:<8} {r['homes']:<6} T{r['horizon_s']:.0f} "
            f"dmin{r['d_min_m']:.0f} pass{r['closest_m']:.0f} lead {r['lead_in_m'] or '-'} | wind {r['wind_m_s']:.1f}"
            f"@{r['wind_from_deg']:.0f} t{r['turbulence_m_s']:.1f} home {r['home_offset_m']} delay {r['launch_delay_s']} "
            f"lat {r['latency_ms']}")
    figures = (f"    start {start} circ ({_f(r['start_wait_s'], '.0f')} s, hold r{_f(r['hold_radius_m'], '.0f')} "
               f"{_f(r['hold_period_s'], '.1f')} s) xt95 {_f(r['cross_track_p95_m'])} clk95 {_f(r['clock_error_p95_m'])} "
               f"arr {_f(r['arrival_error_s'], '+.1f')} spread {_f(r['start_spread_s'], '.2f')} "
               f"sep {_f(r['min_separation_m'], '.0f')}/{_f(r['min_separation_flight_m'], '.0f')} tp {tp} "
               f"wall {_f(r['fly_wall_s'], '.0f')}/{r['bound_s'] or '-'} s -> {r['outcome']}"
               + (f" ({'all targets' if r['ok_all'] else 'targets missed'})" if r["outcome"] == "flown" else ""))
    reason = f"\n    why: {r['reason']}" if r["reason"] else ""
    return head + "\n" + figures + reason


def summary(rows: list[dict]) -> str:
    """Success rate per target, outcomes, worst cases."""
    n = len(rows)
    if not n:
        return "no flights"
    lines = [f"{n} flights ({', '.join(f'{k} {v}' for k, v in Counter(r['outcome'] for r in rows).most_common())})"]
    flown = [r for r in rows if r["started"]]
    for key, what in (("ok_start", f"start within {TARGETS['start_circles']:g} circles of the last hold"),
                      ("ok_cross_track", f"cross-track p95 <= {TARGETS['cross_track_p95_m']:g} m"),
                      ("ok_clock", f"clock error p95 <= {TARGETS['clock_error_p95_m']:g} m"),
                      ("ok_arrival", f"arrival within {TARGETS['arrival_s']:g} s"),
                      ("ok_spread", f"start spread <= {TARGETS['start_spread_s']:g} s"),
                      ("ok_separation", "separation >= d_min (timed part)"),
                      ("ok_all", "every target, flown to the end")):
        met = sum(1 for r in rows if r[key])
        lines.append(f"  {what:<48} {met:>3}/{n} = {100 * met / n:5.1f} %"
                     + (f"  (of {len(flown)} started: {sum(1 for r in flown if r[key])})" if key != "ok_start" else ""))
    aborts = [r for r in rows if r["outcome"].startswith("abort")]
    false_aborts = [r for r in aborts if "(false)" in r["outcome"]]
    lines.append(f"  aborts {len(aborts)}, of them false (no approach below the hard minimum) {len(false_aborts)}")

    def worst(key: str, label: str, fmt: str, *, low: bool = False, absolute: bool = False) -> None:
        cands = [r for r in rows if r[key] is not None and (not isinstance(r[key], float) or math.isfinite(r[key]))]
        if not cands:
            return
        r = (min if low else max)(cands, key=lambda r: abs(r[key]) if absolute else r[key])
        lines.append(f"  worst {label:<26} {format(r[key], fmt):>8}  {r['label']} ({r['outcome']})")

    worst("start_circles", "start, circles", ".1f")
    worst("cross_track_p95_m", "cross-track p95, m", ".1f")
    worst("clock_error_p95_m", "clock error p95, m", ".1f")
    worst("arrival_error_s", "arrival error, s", "+.1f", absolute=True)
    worst("start_spread_s", "start spread, s", ".2f")
    worst("min_separation_m", "separation (timed), m", ".0f", low=True)
    worst("min_separation_flight_m", "separation (flight), m", ".0f", low=True)
    worst("throughput_ratio", "throughput flown/planned", ".3f", low=True)
    return "\n".join(lines)


def markdown(rows: list[dict]) -> str:
    """The rows as a Markdown table (for bench/CAMPAIGN.md and the README)."""
    head = ("| flight | UAVs | layout | wind m/s @ deg, turb | home offsets m | outcome | start circles | "
            "x-track p95 m | clock p95 m | arrival s | spread s | sep m timed / flight (d_min) | throughput |")
    lines = [head, "|" + " --- |" * (head.count("|") - 1)]
    for r in rows:
        start = _f(r["start_circles"], ".1f") + ("+" if not r["started"] and r["start_circles"] is not None else "")
        tp = "-" if r["throughput_ratio"] is None else f"{100 * (r['throughput_ratio'] - 1):+.1f} %"
        lines.append(
            f"| {r['label']} | {r['uavs']} | {r['pattern']}, {r['homes']}, pass {r['closest_m']:.0f} | "
            f"{r['wind_m_s']:.1f} @ {r['wind_from_deg']:.0f}, {r['turbulence_m_s']:.1f} | {r['home_offset_m']} | "
            f"{r['outcome']} | {start} | {_f(r['cross_track_p95_m'])} | {_f(r['clock_error_p95_m'])} | "
            f"{_f(r['arrival_error_s'], '+.1f')} | {_f(r['start_spread_s'], '.2f')} | "
            f"{_f(r['min_separation_m'], '.0f')} / {_f(r['min_separation_flight_m'], '.0f')} ({r['d_min_m']:.0f}) | {tp} |")
    return "\n".join(lines)


def write_csv(path: Path, rows: list[dict]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.4g}" if isinstance(v, float) else v) for k, v in r.items() if k in COLUMNS})
    tmp.replace(path)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--backend", choices=sorted(SPEEDUPS), default="mock")
    ap.add_argument("--seed", type=int, default=1, help="the campaign's seed (draw i of seed s is always the same)")
    ap.add_argument("--count", type=int, default=5, help="flights (draws --first .. --first + count - 1)")
    ap.add_argument("--first", type=int, default=0, help="index of the first draw")
    ap.add_argument("--max-uavs", type=int, default=None, help="most UAVs per draw, 2..4 (default 4 mock, 3 SITL)")
    ap.add_argument("--speedup", type=float, default=None, help="mock / ArduPlane speed-up, PX4 speed factor (10 / 5 / 4)")
    ap.add_argument("--timeout", type=float, default=None, help="wall seconds per flight (default from the draw)")
    ap.add_argument("--hard-min", type=float, default=None, help="an abort is true only below this distance, m (d_min / 2)")
    ap.add_argument("--fly-arg", action="append", default=[], help="an extra argument of mavplan fly (repeat)")
    ap.add_argument("--plan-arg", action="append", default=[], help="an extra argument of mavplan plan (repeat; --plan-arg=--effort --plan-arg=thorough)")
    ap.add_argument("--csv", type=Path, default=None, help="write the rows here (rewritten after every flight)")
    ap.add_argument("--work", type=Path, default=None, help="keep each flight's plan, logs and tlogs here")
    ap.add_argument("--markdown", action="store_true", help="print the rows as a Markdown table at the end")
    ap.add_argument("--rejudge", action="store_true", help="fly nothing: judge again the flights kept in --work")
    args = ap.parse_args()
    if args.rejudge and args.work is None:
        print("--rejudge needs --work (where the flights were kept)", file=sys.stderr)
        return 2
    why = None if args.rejudge else sitl_available(args.backend)
    if why is not None:
        print(f"{args.backend}: {why}", file=sys.stderr)
        return 2
    max_uavs = args.max_uavs or (4 if args.backend == "mock" else 3)
    if not 2 <= max_uavs <= 4 or args.count < 1:
        print("--max-uavs must be 2..4 and --count >= 1", file=sys.stderr)
        return 2
    speedup = args.speedup or SPEEDUPS[args.backend]
    arduplane, px4 = environment_paths()
    rows: list[dict] = []
    started = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="fly_campaign_") as scratch:
        root = args.work.resolve() if args.work else Path(scratch)
        print(f"campaign: backend {args.backend}, seed {args.seed}, draws {args.first}..{args.first + args.count - 1}, "
              f"at most {max_uavs} UAVs, speed-up {speedup:g}, work {root}", flush=True)
        for i in range(args.first, args.first + args.count):
            d = draw(args.seed, i, FIRMWARE[args.backend], max_uavs=max_uavs)
            work = root / f"{args.backend}_{args.seed}_{i}"
            if args.rejudge:
                again = rejudge(d, args.backend, work, hard_min_m=args.hard_min)
                if again is not None:
                    rows.append(again)
                    print(row_line(again), flush=True)
                    if args.csv:
                        write_csv(args.csv, rows)
                continue
            try:
                r = fly_draw(d, args.backend, work, speedup=speedup, extra=args.fly_arg, bound_s=args.timeout,
                             hard_min_m=args.hard_min, arduplane=arduplane, px4=px4, plan_extra=args.plan_arg)
            except KeyboardInterrupt:
                print("interrupted: the simulators of the current flight are stopped", file=sys.stderr)
                break
            rows.append(r)
            print(row_line(r), flush=True)
            if args.csv:
                write_csv(args.csv, rows)
    print(f"\nsummary ({args.backend}, seed {args.seed}, {time.monotonic() - started:.0f} s wall):")
    print(summary(rows))
    if args.markdown:
        print("\n" + markdown(rows))
    if args.csv:
        print(f"rows: {args.csv}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
