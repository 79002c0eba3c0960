"""How far a fixed-wing plan may be from the optimum: a path search at the plan's own energy prices
(run by hand; prints figures, asserts nothing).

    python bench/optimality_bench.py                       # missions/plane_sitl.yaml
    python bench/optimality_bench.py missions/px4_sitl.yaml --cell 20 --heading 10

Weak duality.  Give each ground terminal k a price ``lam_k`` per joule of its energy budget
``E_k = N p_mean dt`` (here in bit/Hz per W-slot) and relax the budgets, the one-UAV-per-GT rule
and the separation.  Then for every ``lam >= 0``

    OPT <= sum_k lam_k E_k + sum_u max over u's feasible paths of sum_n r(q_u[n]),
    r(q) = max_k max_{0 <= P <= p_peak} [dt log2(1 + P a_k(q)) - lam_k P],

``a_k(q)`` the worst-case SINR per watt.  The prices used are the plan's own (its water levels,
``lam_k = dt / (mu_k ln 2)``; 0 for a GT whose budget does not bind).  The inner maximum is
estimated, from below, by a dynamic programme over the fixed wing's motions (hybrid-A* style):
each slot every kept state (position, heading) takes every turn in ``--turns`` (times
``turn_max``) and every speed of ``--speeds`` in [v_min, v_max]; of the states that land in one
cell of ``--cell`` m and heading bin of ``--heading`` deg only the best is kept, at most
``--beam`` in all; altitude follows a fixed profile (down to ``h_min`` at the climb limit and up
again at the end); the last step must reach the end point within the speed and turn limits.

The search gives a path, not a bound: the figure "estimate" uses, per UAV, the better of the
plan's path and the search's.  If the search never beats the plan's paths, the plan's paths are
the best this search can find for those prices, and the estimate says how much higher any plan
could go if they were optimal: OPT is at most the estimate plus what the search misses.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from mavplan import model  # noqa: E402
from mavplan.optimize.bcd import run_scheme  # noqa: E402
from mavplan.optimize.feasibility import link_quality  # noqa: E402
from mavplan.optimize.power import capped_water_filling  # noqa: E402
from mavplan.optimize.schedule import scheduled_gains  # noqa: E402
from mavplan.scenario import Scenario, load_scenario  # noqa: E402


def slot_reward(s: Scenario, points: np.ndarray, prices: np.ndarray, own: np.ndarray) -> np.ndarray:
    """``r(q)`` of the module docstring at ``points`` (..., 3) m, over the GTs ``own`` (K,) bool (bit/Hz per slot)."""
    interference = model.worst_case_interference(points, s.jammer_positions, s.jammer_radii, s.jammer_powers, s.radio.beta0)
    a = model.gt_gain(points[..., None, :], s.gt_positions, s.radio.beta0) / (s.radio.noise_w + interference)[..., None]
    dt, p_peak = s.slot_s, s.radio.p_peak_w
    level = np.where(prices > 0, dt / (np.maximum(prices, 1e-300) * math.log(2)), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):  # a = 0 far away; inf - inf where no price
        power = np.clip(level - 1.0 / a, 0.0, p_peak)
    reward = dt * np.log2(1.0 + power * a) - prices * power
    return np.where(own, reward, -np.inf).max(axis=-1)


def plan_prices(s: Scenario, q: np.ndarray, schedule: np.ndarray) -> np.ndarray:
    """The energy prices of a plan's capped water-filling (bit/Hz per W-slot; 0 where the budget does not bind)."""
    _, levels = capped_water_filling(scheduled_gains(link_quality(s, q), schedule), s.radio.p_peak_w, s.radio.p_mean_w)
    return np.array([s.slot_s / (mu * math.log(2)) if np.isfinite(mu) else 0.0 for mu in levels])


def altitude_profile(s: Scenario, u: int, step_min: float) -> np.ndarray:
    """Waypoint altitudes (N+1,) m: down to h_min at 90 % of the climb limit on the shortest step, and up again."""
    lim, n = s.limits, s.n_slots
    climb = 0.9 * step_min * (math.tan(math.radians(lim.climb_max_deg)) if lim.has_climb_limit else 10.0)
    z0, z1 = s.starts[u][2], s.ends[u][2]
    z = np.array([max(lim.h_min, z0 - climb * i, z1 - climb * (n - i)) for i in range(n + 1)])
    z[0], z[-1] = z0, z1
    return z


def search(s: Scenario, u: int, prices: np.ndarray, own: np.ndarray, args: argparse.Namespace) -> tuple[float, np.ndarray]:
    """The best path the dynamic programme finds for UAV ``u``: (sum of slot rewards, waypoints (N+1, 2) m)."""
    lim, n, dt = s.limits, s.n_slots, s.slot_s
    start, end = s.starts[u], s.ends[u]
    step_min = lim.v_min * dt * 1.001
    z = altitude_profile(s, u, step_min)
    climb = float(np.max(np.abs(np.diff(z))))
    step_max = math.sqrt((lim.v_max * dt * 0.999) ** 2 - climb**2)
    lengths = np.linspace(step_min, step_max, args.speeds)
    turn_max = (lim.turn_max_deg if lim.has_turn_limit else 180.0) * 0.999
    turns = np.radians(np.linspace(-turn_max, turn_max, args.turns))
    # the reward on a 5 m grid per altitude, jammer keep-out regions excluded
    res = 5.0
    xs = np.arange(min(start[0], end[0]) - 700, max(start[0], end[0]) + 700, res)
    ys = np.arange(min(start[1], end[1]) - 700, max(start[1], end[1]) + 700, res)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    fields: dict[float, np.ndarray] = {}

    def reward(px: np.ndarray, py: np.ndarray, height: float) -> np.ndarray:
        if height not in fields:
            pts = np.stack([gx, gy, np.full_like(gx, height)], axis=-1)
            f = slot_reward(s, pts, prices, own)
            for j in range(s.n_jammers):
                inside = np.linalg.norm(pts - s.jammer_positions[j], axis=-1) < s.jammer_radii[j] + lim.jammer_margin + 1.0
                f = np.where(inside, -np.inf, f)
            fields[height] = f
        i = np.clip(np.round((px - xs[0]) / res).astype(int), 0, len(xs) - 1)
        j = np.clip(np.round((py - ys[0]) / res).astype(int), 0, len(ys) - 1)
        return fields[height][i, j]

    heading = np.repeat(np.radians(np.arange(0.0, 360.0, args.heading)), len(lengths))  # the first step: any heading
    length = np.tile(lengths, len(heading) // len(lengths))
    x, y = start[0] + length * np.cos(heading), start[1] + length * np.sin(heading)
    value = reward(x, y, float(z[1]))
    history = [(x, y, np.full(len(x), -1))]
    for i in range(2, n):
        parent = np.repeat(np.arange(len(x)), len(turns) * len(lengths))
        h = (heading[:, None] + turns[None, :]).repeat(len(lengths), axis=1).ravel()
        step = np.tile(lengths, len(x) * len(turns))
        nx, ny = x[parent] + step * np.cos(h), y[parent] + step * np.sin(h)
        ok = np.hypot(end[0] - nx, end[1] - ny) <= 0.98 * step_max * (n - i)
        nx, ny, h, parent = nx[ok], ny[ok], h[ok], parent[ok]
        nv = value[parent] + reward(nx, ny, float(z[i]))
        alive = np.isfinite(nv)
        nx, ny, h, parent, nv = nx[alive], ny[alive], h[alive], parent[alive], nv[alive]
        bins = int(round(360.0 / args.heading))
        key = (np.floor(nx / args.cell).astype(np.int64) * 1_000_003 + np.floor(ny / args.cell).astype(np.int64)) * bins
        key += np.round(np.degrees(h) / args.heading).astype(np.int64) % bins
        order = np.lexsort((-nv, key))
        first = np.ones(len(order), dtype=bool)
        first[1:] = key[order][1:] != key[order][:-1]
        keep = order[first]
        if len(keep) > args.beam:
            keep = keep[np.argpartition(-nv[keep], args.beam)[: args.beam]]
        x, y, heading, value = nx[keep], ny[keep], h[keep], nv[keep]
        history.append((x, y, parent[keep]))
    last = np.hypot(end[0] - x, end[1] - y)
    turn = np.abs((np.arctan2(end[1] - y, end[0] - x) - heading + math.pi) % (2 * math.pi) - math.pi)
    ok = (last >= step_min) & (last <= step_max) & (turn <= math.radians(turn_max))
    if not ok.any():
        return -math.inf, np.zeros((0, 2))
    best = int(np.argmax(np.where(ok, value, -np.inf)))
    total = float(value[best] + slot_reward(s, np.asarray(end, float)[None], prices, own)[0])
    path = [end[:2]]
    for hx, hy, hp in reversed(history):
        path.append(np.array([hx[best], hy[best]]))
        best = int(hp[best])
    path.append(start[:2])
    return total, np.array(path[::-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("scenario", nargs="?", default=str(ROOT / "missions" / "plane_sitl.yaml"))
    parser.add_argument("--cell", type=float, default=10.0, help="cell size of the state buckets (m)")
    parser.add_argument("--heading", type=float, default=5.0, help="heading bin (deg)")
    parser.add_argument("--turns", type=int, default=5, help="turn choices per slot, evenly in [-turn_max, turn_max]")
    parser.add_argument("--speeds", type=int, default=5, help="speed choices per slot, evenly in [v_min, v_max]")
    parser.add_argument("--beam", type=int, default=150_000, help="states kept per slot (the best)")
    args = parser.parse_args()
    s = load_scenario(args.scenario)
    if s.limits.v_min <= 0:
        sys.exit("optimality_bench: a fixed-wing scenario (v_min > 0) is expected")
    print(f"{s.name}: U={s.n_uavs} N={s.n_slots}; load average {os.getloadavg()[0]:.2f}; "
          f"cells {args.cell:g} m, headings {args.heading:g} deg, {args.turns} turns x {args.speeds} speeds, beam {args.beam}")
    t0 = time.perf_counter()
    plan = run_scheme(s, "joint")
    print(f"plan: {plan.throughput_bits_per_hz:.2f} bit/Hz ({time.perf_counter() - t0:.1f} s)")
    prices = plan_prices(s, plan.trajectories, plan.schedule)
    budget = s.n_slots * s.radio.p_mean_w
    print("prices (bit/Hz per W-slot): " + ", ".join(f"{g} {p:.3f}" for g, p in zip(s.gt_names, prices)))
    estimate = float(prices.sum() * budget)
    print(f"sum_k lam_k E_k = {estimate:.2f}")
    print("| UAV | plan's path | search's path | search s |")
    print("| --- | --- | --- | --- |")
    own = np.ones(s.n_gts, dtype=bool)  # every GT: the relaxation lets any UAV hear any GT
    for u in range(s.n_uavs):
        mine = float(slot_reward(s, plan.trajectories[u][1:], prices, own).sum())
        t0 = time.perf_counter()
        found, _ = search(s, u, prices, own, args)
        print(f"| {s.uav_names[u]} | {mine:.2f} | {found:.2f} | {time.perf_counter() - t0:.1f} |")
        estimate += max(mine, found)
    print(f"estimate (prices' budget + the better path per UAV): {estimate:.2f} bit/Hz against the plan's "
          f"{plan.throughput_bits_per_hz:.2f} (+{100 * (estimate / plan.throughput_bits_per_hz - 1):.2f} %)")


if __name__ == "__main__":
    main()
