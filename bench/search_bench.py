"""Where the thorough search's time goes (``mavplan plan --effort thorough``), per scenario of missions/.

Run by hand; prints figures and asserts nothing (issue 18's target: at most 60 s of wall per
fixed-wing scenario of missions/ on the project's 2-core machine)::

    python bench/search_bench.py                       # every fixed-wing scenario (v_min > 0)
    python bench/search_bench.py --only plane_sitl paper_noangle
    python bench/search_bench.py --only plane_sitl --every   # refine every candidate, not the best few

``--every`` (the basin evidence, not a timing): every candidate start the search scores is refined
with BCD/SCA to convergence (local processes) and the results are printed best first, with how many
end above the quick plan.

Each scenario runs in a fresh spawned process (imports included in its CPU, not in its wall):
:func:`mavplan.optimize.search.search` with its ``stages`` record.  Columns: the quick plan and the
thorough plan (bit/Hz), the ratio to the paper's method where a figure for it exists
(plan_bench.PAPER_METHOD), the reachable upper bound and the thorough plan's gap ``1 - plan / bound``
(the bound computed after the search, outside its time), the candidate starts scored, pruned by the association-restricted
bound and refined, each refinement's BCD iterations; the hops made, those that could not be made
feasible and those that raised the best plan; then the wall seconds of each stage (quick
optimizer, scoring, pruning, refinements, hops) and in all, and the CPU seconds of the process with its
refinement workers.  "pool" is the refinement stage's wall minus the longest refinement's own
seconds when each worker has at most one: what starting the worker processes costs (spawn,
imports); with more refinements than workers it is not separable and shows "-".

The machine may be shared: the load average is printed before and after each row.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import resource
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "bench"))


def _run(queue, path: str) -> None:
    from mavplan.bound import throughput_bound
    from mavplan.optimize.search import search
    from mavplan.scenario import load_scenario

    s = load_scenario(path)
    stages: dict = {}
    t0 = time.perf_counter()
    plan = search(s, stages=stages)
    wall = time.perf_counter() - t0
    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    bound = throughput_bound(s, "reachable")  # after the clocks: not part of the search's time
    stages.update(wall=wall, cpu=me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime,
                  value=plan.throughput_bits_per_hz, links=s.n_uavs * s.n_slots, bound=bound.bits_per_hz)
    queue.put(stages)


def _every(queue, path: str) -> None:
    from mavplan.optimize import search as S
    from mavplan.optimize.bcd import run_scheme
    from mavplan.scenario import load_scenario

    s = load_scenario(path)
    quick = run_scheme(s, "joint").throughput_bits_per_hz
    found = S.candidates(s)
    results = S._run_refinements(s, found, None)
    queue.put({"quick": quick, "results": [(r["value"], c.score, r["label"]) for r, c in zip(results, found, strict=True)]})


def run(path: Path, target=_run) -> dict:
    ctx = mp.get_context("spawn")
    queue = ctx.Queue()
    proc = ctx.Process(target=target, args=(queue, str(path)))
    proc.start()
    out = queue.get()
    proc.join()
    return out


def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def main() -> None:
    import yaml
    from plan_bench import PAPER_METHOD

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", nargs="*", help="scenario names of missions/ (default: every fixed-wing one)")
    parser.add_argument("--every", action="store_true", help="refine every candidate start, print the values")
    args = parser.parse_args()
    paths = []
    for path in sorted((ROOT / "missions").glob("*.yaml")):
        doc = yaml.safe_load(path.read_text())
        if not isinstance(doc, dict) or "sweep" in doc or "uavs" not in doc:
            continue
        if args.only is not None and path.stem not in args.only:
            continue
        if args.only is None and float(doc.get("limits", {}).get("v_min", 0.0)) <= 0:
            continue
        paths.append(path)
    if args.every:
        for path in paths:
            t0, before = time.perf_counter(), _load()
            r = run(path, _every)
            values = sorted(r["results"], reverse=True)
            above = sum(v > r["quick"] for v, _, _ in values)
            print(f"{path.stem}: quick plan {r['quick']:.2f} bit/Hz; {len(values)} candidate starts refined in "
                  f"{time.perf_counter() - t0:.1f} s (load {before} / {_load()}): {above} end above it")
            for value, score, label in values:
                print(f"  {value:9.2f} (start {score:8.2f})  {label}")
        return
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    print(f"mavplan plan --effort thorough, stage by stage; {cores} cores; wall s from the search's start")
    print(f"{'scenario':15s} {'U*N':>5s} {'quick':>9s} {'thorough':>9s} {'ratio':>5s} {'bound':>9s} {'gap':>5s} {'cand':>4s} {'prun':>4s} {'ref':>3s} "
          f"{'iters':>9s} {'quick s':>7s} {'score s':>7s} {'prune s':>7s} {'refine s':>8s} {'pool s':>6s} "
          f"{'hops':>4s} {'failed':>6s} {'better':>6s} {'hop s':>6s} {'wall s':>6s} {'CPU s':>6s}  load before / after")
    for path in paths:
        before = _load()
        r = run(path)
        ref = PAPER_METHOD.get(path.stem)
        ratio = f"{r['value'] / ref:5.3f}" if ref else f"{'-':>5s}"
        refs = r["refinements"]
        iters = ",".join(str(x["iterations"]) for x in refs) or "-"
        refine_wall = r["refined_s"] - r["pruned_s"]
        one_each = 1 < len(refs) <= (cores or 1)
        pool = f"{refine_wall - max(x['seconds'] for x in refs):6.2f}" if one_each else f"{'-':>6s}"
        hops = r["hops"]
        failed = sum(h["value"] is None for h in hops)
        best_before = max([x["value"] for x in refs] + [r["quick"]])
        better, level = 0, best_before  # hops that raised the best plan when they ended
        for h in hops:
            if h["value"] is not None and h["value"] > level:
                better, level = better + 1, h["value"]
        print(f"{path.stem:15s} {r['links']:5d} {r['quick']:9.2f} {r['value']:9.2f} {ratio} {r['bound']:9.2f} "
              f"{100 * (1 - r['value'] / r['bound']):4.1f}% {r['candidates']:4d} "
              f"{r['pruned']:4d} {r['refined']:3d} {iters:>9s} {r['quick_s']:7.2f} {r['scored_s'] - r['quick_s']:7.2f} "
              f"{r['pruned_s'] - r['scored_s']:7.2f} {refine_wall:8.2f} {pool} {len(hops):4d} {failed:6d} {better:6d} "
              f"{r['hopped_s'] - r['refined_s']:6.2f} {r['wall']:6.2f} {r['cpu']:6.2f}  {before} / {_load()}", flush=True)
        for x in refs:
            print(f"{'':17s}refined {x['value']:9.2f} ({x['iterations']} iterations, {x['solves']} solves, "
                  f"{x['seconds']:.2f} s): {x['label']}")


if __name__ == "__main__":
    main()
