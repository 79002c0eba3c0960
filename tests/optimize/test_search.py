"""The thorough search (mavplan.optimize.search): candidates feasible and scored, never worse than the quick plan."""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from mavplan.errors import InputError
from mavplan.optimize import search as S
from mavplan.optimize.feasibility import constraint_violations, true_throughput
from mavplan.scenario import parse_scenario

FIXED_WING = {
    "version": 1, "name": "search_fw",
    "time": {"horizon": 60.0, "slot": 2.0},
    "limits": {"v_max": 26.0, "v_min": 14.0, "h_min": 80.0, "h_max": 150.0, "d_min": 60.0,
               "turn_max_deg": 45.0, "climb_max_deg": 8.0},
    "radio": {"p_mean": 0.2, "p_peak": 0.5, "noise_dbm_per_hz": -169.0, "beta0_db": -30.0},
    "uavs": [{"name": "uav1", "start": [-500.0, 200.0, 120.0], "end": [500.0, 200.0, 120.0]},
             {"name": "uav2", "start": [-500.0, -200.0, 120.0], "end": [500.0, -200.0, 120.0]}],
    "ground_terminals": [{"name": "gt1", "position": [-200.0, 400.0, 0.0]},
                         {"name": "gt2", "position": [300.0, -50.0, 0.0]},
                         {"name": "gt3", "position": [100.0, -400.0, 0.0]}],
    "jammers": [{"name": "j1", "position": [0.0, 0.0, 0.0], "radius": 50.0, "power": 0.4}],
    "solver": {"tolerance": 1e-3, "max_iterations": 8, "sca_steps": 3},
}


@pytest.fixture(scope="module")
def fixed_wing():
    return parse_scenario(copy.deepcopy(FIXED_WING))


def test_fixed_wing_candidates_are_feasible_and_scored(fixed_wing):
    s = fixed_wing
    found = S.candidates(s)
    assert len(found) >= 4
    scores = [c.score for c in found]
    assert scores == sorted(scores, reverse=True)
    for c in found:
        assert not constraint_violations(s, c.start.trajectories), c.label
        assert c.score == pytest.approx(true_throughput(s, c.start.trajectories, c.start.schedule, c.start.power_w))
    labels = " ".join(c.label for c in found)
    assert "loiter by" in labels and "over gt" in labels  # both kinds of choice are searched
    # each UAV's options cover terminals beyond its straight line's association
    options = S.fixed_wing_options(s, 0)
    assert {lab for lab, _ in options} >= {"loiter by gt3 (line at 0.90 v_max)", "over gt1>gt2", "straight"}


def test_interleaved_alternates_kinds():
    start = None
    a = S.Candidate("uav1 loiter by gt1, uav2 loiter by gt2", start, 3.0)  # type: ignore[arg-type]
    b = S.Candidate("uav1 over gt1, uav2 loiter by gt2", start, 5.0)  # type: ignore[arg-type]
    c = S.Candidate("uav1 over gt2, uav2 over gt1", start, 4.0)  # type: ignore[arg-type]
    assert [x.score for x in S._interleaved([b, c, a])] == [3.0, 5.0, 4.0]


def test_search_is_never_worse_than_the_quick_plan(fixed_wing):
    from mavplan.optimize.bcd import run_scheme

    s = fixed_wing
    quick = run_scheme(s, "joint")
    stages: dict = {}
    plan = S.search(s, refine=2, hops=0, stages=stages)
    assert plan.throughput_bits_per_hz >= quick.throughput_bits_per_hz * (1 - 1e-12)
    # where the time went: stages in order, counts that add up, each refinement's own record
    assert 0 < stages["quick_s"] <= stages["scored_s"] <= stages["pruned_s"] <= stages["refined_s"] <= stages["hopped_s"]
    assert stages["refined"] == len(stages["refinements"]) <= 2 and stages["hops"] == []
    assert stages["refined"] + stages["pruned"] <= stages["candidates"]
    assert max([r["value"] for r in stages["refinements"]] + [stages["quick"]]) == pytest.approx(plan.throughput_bits_per_hz)
    assert plan.throughput_bits_per_hz == pytest.approx(true_throughput(s, plan.trajectories, plan.schedule, plan.power_w))
    assert not constraint_violations(s, plan.trajectories)
    assert any("thorough search" in n for n in plan.notes)


def test_plan_effort_thorough_is_recorded(tmp_path, monkeypatch):
    import yaml

    from mavplan.pipeline import run_plan

    monkeypatch.setattr(S, "HOPS", 2)  # the search itself is specified above; here what the pipeline records
    doc = copy.deepcopy(FIXED_WING)
    doc["solver"]["max_iterations"] = 3
    path = tmp_path / "fw.yaml"
    path.write_text(yaml.safe_dump(doc))
    result = run_plan(path, out_dir=tmp_path / "out", effort="thorough", figures=False, missions=False, monte_carlo=0)
    data = json.loads((tmp_path / "out" / "solution.json").read_text())
    assert data["effort"] == "thorough"
    assert data["bound"]["bits_per_hz"] >= data["throughput_bits_per_hz"]
    assert data["bound"]["gap"] == pytest.approx(1 - data["throughput_bits_per_hz"] / data["bound"]["bits_per_hz"])
    assert result.check.feasible


def test_bad_scheduler_address_is_input_error(fixed_wing):
    cand = S.candidates(fixed_wing)[:1]
    with pytest.raises(InputError, match="--scheduler"):
        S._run_refinements(fixed_wing, cand, "not an address")


def test_refine_runs_bcd_from_a_start(fixed_wing):
    s = fixed_wing
    c = S.candidates(s)[0]
    out = S._refine(s.document, c.start.trajectories, c.start.schedule, c.start.power_w, c.label)
    assert out["value"] >= c.score * (1 - 1e-12)
    assert np.asarray(out["q"]).shape == c.start.trajectories.shape


def test_refinements_run_on_a_dask_scheduler(fixed_wing):
    from dask.distributed import LocalCluster

    s = fixed_wing
    cands = S.candidates(s)[:1]
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cluster:
        out = S._run_refinements(s, cands, cluster.scheduler_address)
    local = S._refine(s.document, cands[0].start.trajectories, cands[0].start.schedule, cands[0].start.power_w, cands[0].label)
    assert len(out) == 1 and out[0]["label"] == cands[0].label
    assert out[0]["value"] == pytest.approx(local["value"], rel=1e-9)  # the same descent wherever it runs


def test_near_gts_are_the_nearest_to_the_straight_line():
    doc = copy.deepcopy(FIXED_WING)
    doc["ground_terminals"] += [{"name": "gt4", "position": [0.0, 900.0, 0.0]}, {"name": "gt5", "position": [2000.0, 200.0, 0.0]}]
    s = parse_scenario(doc)
    # uav1 flies y = 200 from x = -500 to 500: gt4 lies 700 m off its line, gt5 1500 m beyond its end
    assert S.near_gts(s, 0, 3) == [0, 1, 2]
    assert S.near_gts(s, 0, 4) == [0, 1, 2, 3]
    options = " ".join(label for label, _ in S.fixed_wing_options(s, 0))
    assert "gt5" not in options  # beyond the NEAR_GTS nearest


def test_search_budgets_shrink_with_the_problem(fixed_wing):
    import dataclasses

    small = fixed_wing
    assert S.refine_limit(small) == S.REFINE and S.combination_limit(small) == S.MAX_COMBINATIONS
    assert S.pursuit_speeds(small) == S._PURSUIT_SPEEDS
    big = dataclasses.replace(small, horizon_s=1200.0)
    assert big.n_slots == 600
    assert S.refine_limit(big) == max(1, S.REFINE_UAV_SLOTS // 1200) and S.refine_limit(big, 1) == 1
    assert S.combination_limit(big) == S.SCORING_UAV_SLOTS // 1200
    assert S.pursuit_speeds(big) == S.PURSUIT_SLOTS // 600


def test_refinements_in_processes_give_the_threads_result(fixed_wing, monkeypatch):
    s = fixed_wing
    cands = S.candidates(s)[:2]
    threads = S._run_refinements(s, cands, None)  # 60 UAV-slots: threads
    monkeypatch.setattr(S, "THREAD_UAV_SLOTS", 0)  # as a large problem: spawned processes
    processes = S._run_refinements(s, cands, None)
    assert [r["label"] for r in processes] == [c.label for c in cands]
    for a, b in zip(threads, processes, strict=True):
        assert b["value"] == pytest.approx(a["value"], rel=1e-9)
        assert np.allclose(a["q"], b["q"])


def test_perturbed_paths_keep_the_ends_and_the_band_and_follow_the_seed(fixed_wing):
    from mavplan.optimize.bcd import run_scheme

    s = fixed_wing
    q = run_scheme(s, "joint").trajectories
    a = S.perturbed_paths(s, q, np.random.default_rng(5))
    b = S.perturbed_paths(s, q, np.random.default_rng(5))
    c = S.perturbed_paths(s, q, np.random.default_rng(6))
    assert np.array_equal(a, b) and not np.array_equal(a, c)  # seeded
    assert np.array_equal(a[:, 0], q[:, 0]) and np.array_equal(a[:, -1], q[:, -1])  # C1 kept
    assert s.limits.h_min <= a[:, :, 2].min() and a[:, :, 2].max() <= s.limits.h_max
    moved = np.linalg.norm(a - q, axis=2)[:, 1:-1]
    assert (moved.max(axis=1) > 1.0).all()  # every UAV's interior is displaced
    assert moved.max() < 3 * 3 * S.HOP_REACH[1] * s.limits.v_max * s.slot_s * 1.5  # bumps of bounded size (3 bumps, 3 sigma)


def test_a_hop_ends_feasible_or_says_it_could_not(fixed_wing, monkeypatch):
    from mavplan.errors import JobError
    from mavplan.optimize import init
    from mavplan.optimize.bcd import run_scheme

    s = fixed_wing
    quick = run_scheme(s, "joint")
    q = S.perturbed_paths(s, quick.trajectories, np.random.default_rng(1))
    assert constraint_violations(s, q)  # a hop's raw paths break the limits ...
    out = S._hop(s.document, q, quick.schedule, quick.power_w, "hop 1")
    assert out["value"] is not None and not constraint_violations(s, out["q"])  # ... and are made feasible
    assert out["value"] == pytest.approx(true_throughput(s, out["q"], out["schedule"], out["power"]))

    def fails(*_args, **_kwargs):
        raise JobError("no feasible point")

    monkeypatch.setattr(init, "feasible_paths", fails)
    lost = S._hop(s.document, q, quick.schedule, quick.power_w, "hop 2")
    assert lost["value"] is None and "q" not in lost


def test_hops_do_not_depend_on_the_number_of_cores(fixed_wing, monkeypatch):
    from mavplan.optimize.bcd import run_scheme

    s = fixed_wing
    quick = run_scheme(s, "joint")
    start = {"label": "quick plan", "value": quick.throughput_bits_per_hz, "q": quick.trajectories,
             "schedule": quick.schedule, "power": quick.power_w}
    best2, hops2 = S._hops(s, start, 4, None)
    monkeypatch.setattr(S, "_cores", lambda: 1)
    best1, hops1 = S._hops(s, start, 4, None)
    assert [h["value"] for h in hops1] == pytest.approx([h["value"] for h in hops2], rel=1e-9)
    assert best1["value"] == pytest.approx(best2["value"], rel=1e-9) and best1["value"] >= start["value"]
    assert [h["label"] for h in hops1] == [f"hop {i}" for i in range(1, 5)]


def test_hops_run_on_a_dask_scheduler_with_the_local_result(fixed_wing):
    from dask.distributed import LocalCluster

    from mavplan.optimize.bcd import run_scheme

    s = fixed_wing
    quick = run_scheme(s, "joint")
    start = {"label": "quick plan", "value": quick.throughput_bits_per_hz, "q": quick.trajectories,
             "schedule": quick.schedule, "power": quick.power_w}
    with LocalCluster(n_workers=1, threads_per_worker=2, processes=False, dashboard_address=None) as cluster:
        remote, hops = S._hops(s, start, 2, cluster.scheduler_address)
    local, local_hops = S._hops(s, start, 2, None)
    assert [h["value"] for h in hops] == pytest.approx([h["value"] for h in local_hops], rel=1e-9)
    assert remote["value"] == pytest.approx(local["value"], rel=1e-9)


def test_search_hops_and_keeps_the_best_of_everything(fixed_wing):
    s = fixed_wing
    stages: dict = {}
    plan = S.search(s, refine=1, hops=4, stages=stages)
    assert stages["refined_s"] <= stages["hopped_s"] and len(stages["hops"]) == 4
    ended = [h["value"] for h in stages["hops"] if h["value"] is not None]
    best = max(ended + [r["value"] for r in stages["refinements"]] + [stages["quick"]])
    assert plan.throughput_bits_per_hz == pytest.approx(best)
    assert not constraint_violations(s, plan.trajectories)
    assert any("4 hops (seed" in n for n in plan.notes)


def test_hop_budget_shrinks_with_the_problem(fixed_wing):
    import dataclasses

    assert S.hop_limit(fixed_wing) == min(S.HOPS, S.ANGLE_HOP_UAV_SLOTS // 60)  # 2 UAVs x 30 slots
    assert S.hop_limit(fixed_wing, 3) == 3
    free = {**FIXED_WING["limits"], "v_min": 0.0, "turn_max_deg": 180.0, "climb_max_deg": 90.0}
    rotary = parse_scenario({**copy.deepcopy(FIXED_WING), "limits": free})  # no limit a hop can break but speed
    assert S.hop_limit(rotary) == min(S.HOPS, S.HOP_UAV_SLOTS // 60) > S.hop_limit(fixed_wing)
    turning = parse_scenario({**copy.deepcopy(FIXED_WING), "limits": {**free, "turn_max_deg": 45.0}})
    assert S.hop_limit(turning) == S.hop_limit(fixed_wing)
    big = dataclasses.replace(fixed_wing, horizon_s=1200.0)
    assert S.hop_limit(big) == 0  # 1200 UAV-slots: no hops


def test_thorough_search_keeps_the_separation_margin():
    from mavplan.check import closest_approach

    doc = copy.deepcopy(FIXED_WING)  # the two lines cross: separation is active
    doc["uavs"][0]["end"], doc["uavs"][1]["end"] = [500.0, -200.0, 120.0], [500.0, 200.0, 120.0]
    doc["vehicle"] = {"separation_margin": 25.0}
    s = parse_scenario(doc)
    plan = S.search(s, refine=2, hops=2)  # a hop beats the quick plan here (with d_min alone it ended 60 m apart)
    sep = closest_approach(plan.trajectories, s.uav_names, s.limits.d_min)
    assert sep.closest_approach_m >= s.limits.d_min + 25.0 - 1e-3  # every refinement and hop planned at d_min + margin
