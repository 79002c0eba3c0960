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
