"""The upper bound (mavplan.bound) lies above every plan any method finds, and above exhaustive optima of tiny instances."""

from __future__ import annotations

import copy
import itertools
from pathlib import Path

import numpy as np
import pytest

from mavplan import bound as B
from mavplan.model import NO_GT, link_quality, worst_case_interference
from mavplan.optimize.schedule import schedule_and_power
from mavplan.scenario import load_scenario, parse_scenario

MISSIONS = Path(__file__).resolve().parents[1] / "missions"


def _quality(s, q: np.ndarray) -> np.ndarray:
    interference = worst_case_interference(q[:, 1:], s.jammer_positions, s.jammer_radii, s.jammer_powers, s.radio.beta0)
    return link_quality(q, s.gt_positions, interference, s.radio.noise_w, s.radio.beta0)


def _random_trajectories(s, rng: np.random.Generator) -> np.ndarray:
    """Trajectories meeting C1, C2, C3: the straight line plus a random walk pinned at both ends."""
    n = s.n_slots
    frac = np.linspace(0.0, 1.0, n + 1)[None, :, None]
    straight = s.starts[:, None, :] + frac * (s.ends - s.starts)[:, None, :]
    spare = s.limits.v_max * s.slot_s - np.linalg.norm(s.ends - s.starts, axis=-1) / n  # (U,) m per slot
    steps = rng.normal(size=(s.n_uavs, n, 3))
    steps -= steps.mean(axis=1, keepdims=True)  # the walk returns to 0 at slot N
    norms = np.linalg.norm(steps, axis=-1, keepdims=True)
    steps *= (0.98 * spare[:, None, None] / 2) / np.maximum(norms.max(axis=1, keepdims=True), 1e-9)
    walk = np.concatenate((np.zeros((s.n_uavs, 1, 3)), np.cumsum(steps, axis=1)), axis=1)
    walk[:, -1] = 0.0
    q = straight + walk
    q[..., 2] = np.clip(q[..., 2], s.limits.h_min, s.limits.h_max)
    q[:, 0], q[:, -1] = s.starts, s.ends
    assert np.all(np.linalg.norm(np.diff(q, axis=1), axis=-1) <= s.limits.v_max * s.slot_s + 1e-6)
    return q


@pytest.fixture(scope="module")
def paper():
    s = load_scenario(MISSIONS / "paper.yaml")
    return s, B.throughput_bound(s, "reachable")


def test_quality_bound_above_sampled_points(paper):
    """A[n, u, k] is above the true link quality at random points of each reachable set."""
    s, _ = paper
    sets = B.reachable_sets(s)
    quality, gap = B.best_quality(s, sets)
    assert 0 <= gap <= 0.05
    rng = np.random.default_rng(1)
    lo, hi = sets.boxes()
    for _ in range(20):
        pts = lo + rng.random(lo.shape) * (hi - lo)  # (U, N, 3)
        inside = (np.linalg.norm(pts - sets.start, axis=-1) <= sets.start_radius) & (
            np.linalg.norm(pts - sets.end, axis=-1) <= sets.end_radius)
        q = np.concatenate((s.starts[:, None], pts), axis=1)
        true = _quality(s, q)  # (N, U, K)
        mask = np.transpose(inside)[..., None] & np.ones_like(true, dtype=bool)
        assert np.all(quality[mask] >= true[mask] * (1 - 1e-12))


def test_bound_above_random_feasible_plans(paper):
    s, found = paper
    rng = np.random.default_rng(0)
    for _ in range(30):
        q = _random_trajectories(s, rng)
        quality = _quality(s, q)
        schedule = np.where(rng.random((s.n_slots, s.n_uavs)) < 0.9,
                            rng.integers(0, s.n_gts, size=(s.n_slots, s.n_uavs)), NO_GT)
        schedule[schedule[:, 1] == schedule[:, 0], 1] = NO_GT  # C4
        power = np.full((s.n_gts, s.n_slots), s.radio.p_mean_w)
        best = schedule_and_power(quality, schedule, power, s.radio.p_peak_w, s.radio.p_mean_w, s.slot_s)
        assert best.throughput < found.bits_per_hz


@pytest.mark.parametrize("scheme", ["no-opt", "only-traj", "joint"])
def test_bound_above_the_optimizer_and_baselines(paper, scheme):
    from mavplan.optimize import optimize

    s, found = paper
    plan = optimize(s, scheme)
    assert plan.throughput_bits_per_hz < found.bits_per_hz
    assert 0 < found.gap(plan.throughput_bits_per_hz) < 1


def test_bound_above_fixed_wing_baseline_and_random_plans():
    s = load_scenario(MISSIONS / "plane_sitl.yaml")
    found = B.throughput_bound(s, "reachable")
    from mavplan.optimize import optimize

    assert optimize(s, "no-opt").throughput_bits_per_hz < found.bits_per_hz
    rng = np.random.default_rng(2)
    for _ in range(5):
        q = _random_trajectories(s, rng)
        quality = _quality(s, q)
        power = np.full((s.n_gts, s.n_slots), s.radio.p_mean_w)
        schedule = np.full((s.n_slots, s.n_uavs), NO_GT)
        assert schedule_and_power(quality, schedule, power, s.radio.p_peak_w, s.radio.p_mean_w, s.slot_s).throughput < found.bits_per_hz


def test_any_price_is_a_bound(paper):
    """g(lambda) is above the plans for any prices >= 0 (weak duality), and at the chosen prices it is the bound."""
    from mavplan.optimize import optimize

    s, found = paper
    quality, _ = B.best_quality(s)
    plan = optimize(s, "only-traj").throughput_bits_per_hz
    assert B.dual_value(quality, np.array(found.prices), s)[0] == pytest.approx(found.bits_per_hz, rel=1e-9)
    for prices in (np.zeros(s.n_gts), np.full(s.n_gts, 0.3), np.array(found.prices) * 2, np.full(s.n_gts, 50.0)):
        assert B.dual_value(quality, prices, s)[0] > plan


def test_path_bound_above_the_plans(paper):
    """The speed-coupled bound is above the joint plan whatever the prices; "path" reports the smaller bound."""
    from mavplan.optimize import optimize

    s, found = paper
    plan = optimize(s, "only-traj").throughput_bits_per_hz
    for f in (0.0, 1.0, 3.0):
        assert B.path_bound(s, np.array(found.prices) * f, max_cells=40_000) > plan


def test_auto_skips_large_problems_and_none():
    s = load_scenario(MISSIONS / "swarm.yaml")
    assert s.n_uavs * s.n_slots * s.n_gts > B.AUTO_MAX_LINKS
    assert B.throughput_bound(s, "auto") is None
    assert "skipped" in (B.skipped_note(s, "auto") or "")
    assert B.throughput_bound(s, "none") is None
    with pytest.raises(ValueError, match="bound method"):
        B.throughput_bound(s, "tight")


# --------------------------------------------------------------------------- tiny instances, exhaustive search


def _tiny(n_uavs: int, gts: list[list[float]], n_slots: int, p_mean: float) -> object:
    doc = {
        "version": 1, "name": f"tiny{n_uavs}x{len(gts)}",
        "time": {"horizon": float(n_slots), "slot": 1.0},
        "limits": {"v_max": 50.0, "v_min": 0.0, "h_min": 100.0, "h_max": 140.0, "d_min": 0.0},
        "radio": {"p_mean": p_mean, "p_peak": 0.5, "noise_dbm_per_hz": -169.0, "beta0_db": -30.0},
        "uavs": [{"name": "uav1", "start": [0.0, 40.0, 100.0], "end": [120.0, 40.0, 100.0]},
                 {"name": "uav2", "start": [0.0, -40.0, 100.0], "end": [120.0, -40.0, 100.0]}][:n_uavs],
        "ground_terminals": [{"name": f"gt{i + 1}", "position": g} for i, g in enumerate(gts)],
        "jammers": [{"name": "j1", "position": [60.0, 0.0, 0.0], "radius": 20.0, "power": 0.4}],
        "solver": {"tolerance": 1e-4, "max_iterations": 50, "sca_steps": 10},
    }
    return parse_scenario(copy.deepcopy(doc))


def _grid_paths(s, u: int, spacing: float = 20.0) -> np.ndarray:
    """Every path over a position grid (x, y every ``spacing`` m; z at h_min and h_max) meeting C1, C2, C3: (M, N+1, 3)."""
    xs = np.arange(-60.0, 181.0, spacing)  # through 0 and 120 (start, end) for spacings dividing 60
    ys = 40.0 + spacing * np.arange(-np.floor(140 / spacing), np.floor(60 / spacing) + 1)  # through y = 40
    zs = [s.limits.h_min, s.limits.h_max]
    grid = np.array(list(itertools.product(xs, ys, zs)))
    reach = s.limits.v_max * s.slot_s + 1e-9
    n = s.n_slots
    ok = [grid[(np.linalg.norm(grid - s.starts[u], axis=1) <= reach * t) & (np.linalg.norm(grid - s.ends[u], axis=1) <= reach * (n - t))]
          for t in range(1, n)]
    paths = [np.array([s.starts[u]])]
    for t in range(1, n):
        grown = []
        for p in paths:
            nxt = ok[t - 1][np.linalg.norm(ok[t - 1] - p[-1], axis=1) <= reach]
            grown.extend(np.vstack((p, x[None])) for x in nxt)
        paths = grown
    return np.array([np.vstack((p, s.ends[u][None])) for p in paths if np.linalg.norm(p[-1] - s.ends[u]) <= reach])


def _water_filled(gains: np.ndarray, p_peak: float, budget: float) -> np.ndarray:
    """Optimal capped water-filling of every row of ``gains`` (..., N) at once (bisection on the level): the rates' sum."""
    inv = np.where(gains > 0, 1.0 / np.where(gains > 0, gains, 1.0), np.inf)
    lo = np.zeros(gains.shape[:-1])
    hi = np.full(gains.shape[:-1], p_peak + np.min(np.where(np.isinf(inv), 0, inv), axis=-1) + 1e3)
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        spent = np.clip(mid[..., None] - inv, 0.0, p_peak).sum(axis=-1)
        over = spent > budget
        hi, lo = np.where(over, mid, hi), np.where(over, lo, mid)
    power = np.clip(lo[..., None] - inv, 0.0, p_peak)  # the lower level: within the budget
    return np.sum(np.log2(1.0 + power * gains), axis=-1)


def _single_uav_optimum(s, paths: np.ndarray) -> float:
    """Exact best schedule and power for one UAV over every path ``(M, N+1, 3)``: every schedule K^N, each water-filled."""
    quality = _quality(s, paths)  # (N, M, K)
    n_slots, n_gts = s.n_slots, s.n_gts
    best = 0.0
    for choice in itertools.product(range(n_gts), repeat=n_slots):
        gains = np.zeros((paths.shape[0], n_gts, n_slots))
        for n, k in enumerate(choice):
            gains[:, k, n] = quality[n, :, k]
        value = _water_filled(gains, s.radio.p_peak_w, n_slots * s.radio.p_mean_w).sum(axis=1)
        best = max(best, float(s.slot_s * value.max()))
    return best


TINY_SINGLE = {
    "1uav-2gt": ([[30.0, 60.0, 0.0], [100.0, 20.0, 0.0]], 4),
    "1uav-3gt": ([[20.0, 80.0, 0.0], [70.0, 40.0, 0.0], [120.0, 90.0, 0.0]], 4),
}


@pytest.mark.parametrize("name", sorted(TINY_SINGLE))
def test_tiny_single_uav_exhaustive(name):
    """One UAV, energy budget binding: the grid optimum (exact schedule and power per path) is below the bound,
    and the optimizer's plan within 2 % of it."""
    from mavplan.optimize import optimize

    gts, n_slots = TINY_SINGLE[name]
    s = _tiny(1, gts, n_slots, p_mean=0.2)
    paths = _grid_paths(s, 0, 15.0)
    assert len(paths) > 100
    optimum = _single_uav_optimum(s, paths)
    found = B.throughput_bound(s, "reachable", tolerance=0.005)
    assert optimum <= found.bits_per_hz
    assert optimum <= B.path_bound(s, np.array(found.prices))  # the speed-coupled bound is valid too
    assert optimum <= B.heading_path_bound(s, np.array(found.prices))  # and the heading bound (one bin: v_min = 0)
    plan = optimize(s, "joint").throughput_bits_per_hz
    assert plan <= found.bits_per_hz
    assert plan >= 0.98 * optimum, f"{name}: plan {plan:.4f} vs grid optimum {optimum:.4f}"


def test_tiny_two_uavs_exhaustive():
    """Two UAVs, budget at peak (P = p_peak wherever scheduled is optimal): the exhaustive grid optimum is exact
    per slot (best assignment) and lies below the bound; the optimizer is within 2 % of it."""
    from mavplan.optimize import optimize

    s = _tiny(2, [[30.0, 70.0, 0.0], [90.0, -70.0, 0.0], [60.0, 10.0, 0.0]], 4, p_mean=0.5)
    p1, p2 = _grid_paths(s, 0, 20.0), _grid_paths(s, 1, 20.0)
    r1 = np.log2(1 + 0.5 * _quality(s, p1))  # (N, M1, K): each path as its own "UAV"
    r2 = np.log2(1 + 0.5 * _quality(s, p2))
    combos = [(a, b) for a in range(-1, s.n_gts) for b in range(-1, s.n_gts) if a < 0 or a != b]
    # value(pair) = sum_n max_combo (r1[n, i, a] + r2[n, j, b])
    pad1 = np.concatenate((r1, np.zeros(r1.shape[:2] + (1,))), axis=2)
    pad2 = np.concatenate((r2, np.zeros(r2.shape[:2] + (1,))), axis=2)
    total = np.zeros((p1.shape[0], p2.shape[0]))
    for n in range(s.n_slots):
        per = np.max(np.stack([pad1[n, :, a][:, None] + pad2[n, :, b][None, :] for a, b in combos]), axis=0)
        total += per
    best = float(s.slot_s * total.max())
    found = B.throughput_bound(s, "reachable", tolerance=0.005)
    assert best <= found.bits_per_hz
    plan = optimize(s, "joint").throughput_bits_per_hz
    assert plan <= found.bits_per_hz
    assert plan >= 0.98 * best, f"plan {plan:.4f} vs grid optimum {best:.4f}"


def test_check_prints_the_bound_and_json_carries_it(tmp_path):
    import json

    from click.testing import CliRunner

    from mavplan.cli import cli
    from mavplan.optimize import optimize
    from mavplan.solution import write_solution

    s = load_scenario(MISSIONS / "paper.yaml")
    plan = optimize(s, "no-opt")
    write_solution(plan, tmp_path / "solution.json")
    runner = CliRunner()
    shown = runner.invoke(cli, ["check", str(tmp_path), "--monte-carlo", "0", "--bound", "reachable"])
    assert shown.exit_code == 0, shown.output
    assert "upper bound (reachable)" in shown.output and "% " in shown.output.replace("\n", " ")
    as_json = runner.invoke(cli, ["check", str(tmp_path), "--monte-carlo", "0", "--json"])
    block = json.loads(as_json.output)["bound"]
    assert block["bits_per_hz"] > plan.throughput_bits_per_hz
    assert block["gap"] == pytest.approx(1 - plan.throughput_bits_per_hz / block["bits_per_hz"])
    none = runner.invoke(cli, ["check", str(tmp_path), "--monte-carlo", "0", "--json", "--bound", "none"])
    assert json.loads(none.output)["bound"] is None


# --------------------------------------------------------------------------- the heading bound (fixed wings)


def _plane(n_slots: int = 12, dist: float = 220.0, v_min: float = 18.0, v_max: float = 25.0, turn: float = 20.0,
           gts: tuple = ((100.0, 60.0, 0.0), (180.0, -40.0, 0.0))) -> object:
    """A tiny one-UAV fixed wing: 1-s slots, altitude 100-120 m, climb <= 10 deg, a terminal off the straight line."""
    doc = {
        "version": 1, "name": "tinyplane",
        "time": {"horizon": float(n_slots), "slot": 1.0},
        "limits": {"v_max": v_max, "v_min": v_min, "h_min": 100.0, "h_max": 120.0, "d_min": 0.0,
                   "turn_max_deg": turn, "climb_max_deg": 10.0},
        "radio": {"p_mean": 0.2, "p_peak": 0.5, "noise_dbm_per_hz": -169.0, "beta0_db": -30.0},
        "uavs": [{"name": "uav1", "start": [0.0, 0.0, 100.0], "end": [dist, 0.0, 100.0]}],
        "ground_terminals": [{"name": f"gt{i + 1}", "position": list(g)} for i, g in enumerate(gts)],
        "jammers": [{"name": "j1", "position": [80.0, -200.0, 0.0], "radius": 20.0, "power": 0.4}],
        "solver": {"tolerance": 1e-4, "max_iterations": 50, "sca_steps": 10},
    }
    return parse_scenario(doc)


PLANES = {  # (slots, distance m, v_min, v_max, turn deg): 12 slots too short for a loop; 24 slots hold a 12-slot one
    "straightish": (12, 220.0, 18.0, 25.0, 20.0),
    "room-to-loop": (24, 250.0, 15.0, 25.0, 30.0),
}


def _turning_paths(s, rng: np.random.Generator, count: int) -> list[np.ndarray]:
    """Random one-UAV paths (N+1, 3) at h_min meeting C1-C3, C6, C7, C9: random heading sequences whose turns stay
    within 0.98 alpha_max (steady turns up to a loop, wiggles, straights), step lengths from a linear programme that closes
    the path at the end point within [1.001 v_min dt, 0.999 v_max dt]; sequences it cannot close are dropped."""
    from scipy.optimize import linprog

    lim, n, dt = s.limits, s.n_slots, s.slot_s
    start, end = s.starts[0], s.ends[0]
    alpha = np.radians(lim.turn_max_deg) * 0.98
    bounds = [(lim.v_min * dt * 1.001, lim.v_max * dt * 0.999)] * n
    out: list[np.ndarray] = []
    for _ in range(200 * count):
        if len(out) == count:
            break
        rate = rng.uniform(-1.0, 1.0) * alpha
        turns = rate * (rng.random(n - 1) < rng.random()) + rng.normal(0.0, 0.4 * alpha, n - 1)
        if rng.random() < 0.5:  # a steady turn, up to a full loop
            first = int(rng.integers(0, n - 1))
            turns[first:first + int(rng.integers(1, int(2 * np.pi / alpha) + 2))] = np.sign(rate) * alpha
        turns = np.clip(turns, -alpha, alpha)
        theta = rng.uniform(-1.2, 1.2) + np.concatenate(([0.0], np.cumsum(turns)))
        a_eq = np.vstack((np.cos(theta), np.sin(theta)))
        res = linprog(rng.normal(size=n), A_eq=a_eq, b_eq=(end - start)[:2], bounds=bounds)
        if not res.success:
            continue
        q = np.empty((n + 1, 3))
        q[0] = start
        q[1:, :2] = start[:2] + np.cumsum(res.x[:, None] * a_eq.T, axis=0)
        q[1:, 2] = start[2]
        q[-1] = end
        out.append(q)
    return out


def _lagrangian(s, path: np.ndarray, prices: np.ndarray) -> float:
    """The relaxed objective the heading bound maximizes, at one UAV's true path: the prices' budget plus, per slot,
    the best price-adjusted rate at the true waypoint (above the plan's throughput: weak duality)."""
    pts = path[1:]
    quality = np.stack([B._quality_at(pts, np.broadcast_to(g, pts.shape), s) for g in s.gt_positions])  # (K, N)
    return float(np.sum(prices) * s.n_slots * s.radio.p_mean_w + B._slot_value(quality, prices, s).sum())


def _checked(s, q: np.ndarray):
    """The best schedule and power for path ``q`` (one UAV), as a Solution the checker passes (asserted)."""
    from mavplan.check import check_solution
    from mavplan.solution import Solution

    traj = q[None]
    power = np.full((s.n_gts, s.n_slots), s.radio.p_mean_w)
    best = schedule_and_power(_quality(s, traj), np.full((s.n_slots, 1), NO_GT), power,
                              s.radio.p_peak_w, s.radio.p_mean_w, s.slot_s)
    sol = Solution(scenario_name=s.name, scheme="no-opt", slot_s=s.slot_s, uav_names=list(s.uav_names),
                   trajectories=traj, gt_names=list(s.gt_names), schedule=best.schedule, power_w=best.power_w,
                   throughput_bits_per_hz=best.throughput, scenario_document=s.document)
    report = check_solution(sol, s)
    assert report.feasible, [str(v) for v in report.violations]
    return sol


def test_step_offsets_hold_every_feasible_step():
    """Dilation steps 1-2: two points in cells (di, dj) apart, a step of length in [l_min, v_max dt] between them
    whose direction is in bin b, always have (di, dj) among bin b's offsets; far and short offsets are not."""
    cell, bins, l_min, l_max = 7.0, 36, 27.7, 52.0
    offsets = B._step_offsets(cell, bins, l_min, l_max)
    kept = [set(map(tuple, o.tolist())) for o in offsets]
    rng = np.random.default_rng(5)
    p = rng.uniform(-100.0, 100.0, (20_000, 2))
    length, theta = rng.uniform(l_min, l_max, 20_000), rng.uniform(0.0, 2 * np.pi, 20_000)
    length[:500], length[500:1000] = l_min, l_max  # the band's edges
    theta[1000:1500] = np.round(theta[1000:1500] / (2 * np.pi / bins)) * (2 * np.pi / bins)  # on bin edges
    q = p + length[:, None] * np.column_stack((np.cos(theta), np.sin(theta)))
    cp, cq = np.floor(p / cell).astype(int), np.floor(q / cell).astype(int)
    d = q - p
    b = (np.floor((np.arctan2(d[:, 1], d[:, 0]) % (2 * np.pi)) / (2 * np.pi / bins)).astype(int)) % bins
    missing = [i for i in range(len(p)) if tuple((cq[i] - cp[i]).tolist()) not in kept[b[i]]]
    assert not missing, f"{len(missing)} feasible steps outside the offsets, e.g. {missing[:3]}"
    assert all((0, 0) not in k for k in kept)  # a 27.7 m step never stays in its 7 m cell's neighbourhood
    assert all(max(abs(i) for i in off) <= 1 + l_max / cell for k in kept for off in k)
    east = kept[0]  # directions 0..10 deg: nothing goes west
    assert east and all(di >= 0 for di, _ in east)


def test_runs_dilate_like_the_offsets():
    """The fast dilation (runs of offsets, running maxima) gives exactly the offset-by-offset maximum."""
    rng = np.random.default_rng(11)
    for cell, bins in ((7.0, 36), (3.0, 16), (20.0, 8)):
        offsets = B._step_offsets(cell, bins, 27.7, 52.0)
        reach = max(int(np.abs(o).max()) for o in offsets if o.size)
        values = rng.random((bins, 40, 47))
        values[values < 0.4] = -np.inf
        assert np.array_equal(B._shift_max_runs(values, B._offset_runs(offsets), reach), B._shift_max(values, offsets))


def test_heading_relaxation_holds_the_turns_of_feasible_paths():
    """Dilation step 3 and the step model: along every random turn-limited path, consecutive steps' heading bins
    are at most reach_bins apart and each step's length is in [step_min, step_max]; a turn twice the limit is not."""
    s = _plane(*PLANES["room-to-loop"])
    n_bins, reach, step_min, step_max = B.heading_relaxation(s, 72)
    assert n_bins == 72 and reach == 1 + 6  # 30 deg over 5-deg bins
    rng = np.random.default_rng(3)
    paths = _turning_paths(s, rng, 30)
    assert len(paths) == 30
    for q in paths:
        h = np.diff(q, axis=0)[:, :2]
        assert np.all((np.linalg.norm(h, axis=1) >= step_min) & (np.linalg.norm(h, axis=1) <= step_max))
        b = (np.floor((np.arctan2(h[:, 1], h[:, 0]) % (2 * np.pi)) / (2 * np.pi / n_bins)).astype(int)) % n_bins
        apart = np.abs(np.diff(b))
        assert np.all(np.minimum(apart, n_bins - apart) <= reach)
    too_sharp = np.floor(np.radians(60.0) / (2 * np.pi / n_bins)) - 1
    assert too_sharp > reach
    assert B.heading_relaxation(_plane(turn=180.0), 72)[:2] == (1, 0)  # no turn limit: one bin, any direction
    assert B.heading_relaxation(_plane(v_min=0.0), 72)[:2] == (1, 0)  # v_min = 0: no positive step, C6 hollow


@pytest.mark.parametrize("name", sorted(PLANES))
def test_heading_bound_above_feasible_fixed_wing_paths(name):
    """Random checker-feasible turn-limited paths and the optimizer's plan: their throughput and their relaxed
    objective at several prices (what the dynamic programme maximizes) stay below the heading bound."""
    from mavplan.check import check_solution
    from mavplan.optimize import optimize

    s = _plane(*PLANES[name])
    found = B.throughput_bound(s, "reachable")
    prices = np.array(found.prices)
    plan = optimize(s, "joint")
    assert check_solution(plan, s).feasible
    paths = _turning_paths(s, np.random.default_rng(7), 25)
    assert len(paths) == 25
    plans = [_checked(s, q) for q in paths]  # each passes mavplan.check (asserted inside)
    for f in (0.0, 1.0, 2.5):
        bound = B.heading_path_bound(s, prices * f)
        assert _lagrangian(s, plan.trajectories[0], prices * f) <= bound
        assert plan.throughput_bits_per_hz < bound
        for q, checked in zip(paths, plans, strict=True):
            assert _lagrangian(s, q, prices * f) <= bound
            assert checked.throughput_bits_per_hz < bound


def test_heading_bound_below_the_path_bound():
    """Same grid: never above the plain path bound (its offsets are inside the octagon) by more than rounding, on
    rotary (one bin) and fixed-wing instances; strictly below where the path bound hovers over a terminal."""
    tiny = _tiny(1, [[30.0, 60.0, 0.0], [100.0, 20.0, 0.0]], 4, p_mean=0.2)
    for s in (tiny, _plane(*PLANES["straightish"]), _plane(*PLANES["room-to-loop"])):
        prices = np.array(B.throughput_bound(s, "reachable").prices)
        for f in (0.0, 1.0, 3.0):
            assert B.heading_path_bound(s, prices * f) <= B.path_bound(s, prices * f) * (1 + 1e-12) + 1e-9
    s = _plane(*PLANES["straightish"])
    prices = np.array(B.throughput_bound(s, "reachable").prices)
    plain = B.path_bound(s, prices)
    assert B.heading_path_bound(s, prices) < 0.995 * plain
    assert B.heading_path_bound(s, prices, cell=4.0) < 0.98 * plain  # finer cells: tighter


def test_heading_bound_without_turn_limit_is_looser_and_valid():
    """alpha_max = 180 deg: one heading bin (minimum speed only), at least as loose as with the limit, still above
    the plan and at most the path bound; the method "heading" reports the smallest of the reachable bound and
    the heading bound at three price scalings, between the plan and "path"."""
    from mavplan.optimize import optimize

    s = _plane(*PLANES["straightish"])
    free = _plane(*PLANES["straightish"][:4], turn=180.0)
    prices = np.array(B.throughput_bound(s, "reachable").prices)
    plan = optimize(s, "joint")
    limited, loose = B.heading_path_bound(s, prices), B.heading_path_bound(free, prices)
    assert _lagrangian(s, plan.trajectories[0], prices) <= limited <= loose * (1 + 1e-12)
    assert loose <= B.path_bound(free, prices) * (1 + 1e-12) + 1e-9
    heading, path = B.throughput_bound(s, "heading"), B.throughput_bound(s, "path")
    reach = B.throughput_bound(s, "reachable")
    tried = [B.heading_path_bound(s, np.array(reach.prices) * f) for f in (1.0, 0.7, 1.4)]
    assert "heading" in B.BOUND_METHODS
    assert heading.bits_per_hz == pytest.approx(min(reach.bits_per_hz, *tried), rel=1e-12)  # the smallest valid one
    assert heading.method == ("heading" if min(tried) < reach.bits_per_hz else "reachable")
    assert plan.throughput_bits_per_hz < heading.bits_per_hz <= path.bits_per_hz
