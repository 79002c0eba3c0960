"""The flight campaign's draws (sitl_tests/campaign/draws.py): reproducible, in their stated ranges, valid scenarios."""

from __future__ import annotations

import json
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import yaml

from mavplan.scenario import parse_scenario
from sitl_tests.campaign import draws as dr
from sitl_tests.campaign.run import (
    NO_START_CIRCLES,
    _hold_stalled,
    _no_start_for,
    classify,
    flight_bound_s,
    start_pass_boot,
    with_links,
)

MANY = 120


@pytest.fixture(scope="module")
def sample():
    return {fw: [dr.draw(11, i, fw) for i in range(MANY)] for fw in ("ardupilot", "px4")}


def test_a_draw_is_reproduced_from_its_numbers_and_a_new_seed_gives_new_flights():
    a, b = dr.draw(5, 3), dr.draw(5, 3)
    assert a == b
    assert json.dumps(a.scenario, sort_keys=True) == json.dumps(b.scenario, sort_keys=True)
    others = [dr.draw(6, 3), dr.draw(5, 4), dr.draw(5, 3, "px4")]
    assert all(o.scenario["uavs"] != a.scenario["uavs"] for o in others)
    assert dr.draws(5, 3, first=2)[1] == dr.draw(5, 3)


def test_every_draw_is_a_scenario_mavplan_accepts(sample):
    for fw, ds in sample.items():
        for d in ds:
            s = parse_scenario(with_links(d), source=d.label)  # schema and physics checks; raises on a problem
            assert s.vehicle.firmware == fw and len(s.uav_names) == d.uav_count
            # planned for flight: every pair d_min + the margin apart, judged against d_min as drawn
            assert s.vehicle.separation_margin == dr.SEPARATION_MARGIN_M == 20.0
            assert s.for_planning().limits.d_min == d.d_min_m + 20.0 and s.limits.d_min == d.d_min_m


def test_the_draws_cover_the_layouts_the_issue_names(sample):
    for ds in sample.values():
        assert Counter(d.uav_count for d in ds).keys() == {2, 3, 4}
        assert Counter(d.homes for d in ds).keys() == {"shared", "apart"}
        assert Counter(d.pattern for d in ds).keys() == {"crossing", "parallel", "head-on"}
        assert len({d.horizon_s for d in ds}) == len(dr.HORIZONS_S) and len({d.d_min_m for d in ds}) == len(dr.D_MIN_M)
        assert len({len(d.scenario["jammers"]) for d in ds}) == 3
    assert max(d.uav_count for d in dr.draws(3, 30, max_uavs=2)) == 2


def _straight(d):
    u = d.scenario["uavs"]
    starts = np.array([x["start"] for x in u], dtype=float)
    ends = np.array([x["end"] for x in u], dtype=float)
    return starts, (ends - starts) / d.horizon_s


def test_uav1_and_uav2_pass_within_100_to_300_m_and_no_pair_comes_closer_than_1_5_d_min(sample):
    for ds in sample.values():
        for d in ds:
            p, v = _straight(d)
            close = dr.closest_approach(p[0], v[0], p[1], v[1], d.horizon_s)
            assert dr.CLOSE_PAIR_M[0] - 1.0 <= close <= dr.CLOSE_PAIR_M[1] + 1.0, (d.label, close)
            assert close == pytest.approx(d.closest_m, abs=1.0)
            for i in range(d.uav_count):
                for j in range(i + 1, d.uav_count):
                    assert dr.closest_approach(p[i], v[i], p[j], v[j], d.horizon_s) >= 1.5 * d.d_min_m - 1.0, d.label


def test_paths_are_flown_inside_the_airframes_band_and_height_limits(sample):
    for fw, ds in sample.items():
        af = dr.AIRFRAMES[fw]
        for d in ds:
            p, v = _straight(d)
            speed = np.linalg.norm(v, axis=1)
            assert np.all(speed >= af.path_speed[0] - 0.1) and np.all(speed <= af.path_speed[1] + 0.1)
            z = np.array([[u["start"][2], u["end"][2]] for u in d.scenario["uavs"]])
            assert np.all(z >= af.h_min) and np.all(z <= af.h_max)


def test_homes_shared_are_one_point_and_homes_apart_are_100_m_apart(sample):
    for d in sample["ardupilot"]:
        homes = [u.get("home") for u in d.scenario["uavs"]]
        if d.homes == "shared":
            assert homes == [None] * d.uav_count  # all take vehicle.home
        else:
            h = np.array(homes, dtype=float)
            gaps = [np.linalg.norm(h[i] - h[j]) for i in range(len(h)) for j in range(i + 1, len(h))]
            assert min(gaps) >= 100.0 - 0.2, d.label


def test_conditions_stay_in_their_ranges(sample):
    for fw, ds in sample.items():
        for d in ds:
            c = d.conditions
            n = d.uav_count
            assert len(c.home_alt_offset_m) == len(c.launch_delay_s) == len(c.latency_ms) == n
            assert all(abs(h) <= dr.HOME_OFFSET_MAX_M for h in c.home_alt_offset_m)
            assert min(c.launch_delay_s) == 0.0 and max(c.launch_delay_s) <= dr.LAUNCH_DELAY_MAX_S
            assert all(0.0 <= ms <= dr.LATENCY_MAX_MS for ms in c.latency_ms)
            assert 0.0 <= c.wind_from_deg <= 360.0
            if fw == "ardupilot":
                assert 0.0 <= c.wind_m_s <= dr.WIND_MAX_M_S and 0.0 <= c.turbulence_m_s <= dr.TURBULENCE_MAX_M_S
            else:  # SIH has no wind; every PX4 home sits at the airframe's altitude, the plan's origin moves
                assert (c.wind_m_s, c.turbulence_m_s) == (0.0, 0.0)
                assert len(set(c.home_alt_offset_m)) == 1
                assert d.scenario["origin"]["alt_amsl"] == pytest.approx(-c.home_alt_offset_m[0])
    winds = [d.conditions.wind_m_s for d in sample["ardupilot"]]
    assert max(winds) > 4.0 and min(winds) < 2.0  # the range is used, not one value
    offsets = [h for d in sample["ardupilot"] for h in d.conditions.home_alt_offset_m]
    assert min(offsets) < -15.0 and max(offsets) > 15.0


def test_bad_arguments_are_named():
    with pytest.raises(ValueError, match="firmware"):
        dr.draw(1, 0, "copter")
    with pytest.raises(ValueError, match="max_uavs"):
        dr.draw(1, 0, max_uavs=5)
    with pytest.raises(ValueError, match="commit"):
        dr.seed_from_commit("xyz")


def test_the_commit_seed_is_the_hash_prefix():
    assert dr.seed_from_commit("bd8aa60f00d") == 0xBD8AA60F
    assert dr.seed_from_commit("bd8aa60f00d") != dr.seed_from_commit("8fd2439a")


def test_the_flight_bound_grows_with_the_fleet_and_the_schedule():
    small, big = dr.draw(1, 0, max_uavs=2), max(dr.draws(1, 20), key=lambda d: d.uav_count * 1000 + d.horizon_s)
    assert flight_bound_s(small, 10.0) < flight_bound_s(big, 10.0)
    assert flight_bound_s(small, 5.0) > flight_bound_s(small, 10.0)


def test_a_fleet_holding_past_the_bound_is_a_no_start():
    text = "uav1: holding (radius 98 m, 25.0 s per circle, ground/air speed ratio 1.0)\n"
    since: dict[str, float] = {}
    assert _no_start_for(text, 2, since, 5.0) is None  # uav2 not holding yet
    text += "uav2: holding (radius 97 m, 25.0 s per circle, ground/air speed ratio 1.0)\n"
    assert _no_start_for(text, 2, since, 5.0) is None  # just now
    # fly's own wait for clocks that keep pace comes first: NO_START_CIRCLES (8 + that wait's 6) circles
    just_under = (NO_START_CIRCLES - 0.2) * 25.0 / 5.0  # wall s: circles of 25 s at speed-up 5
    assert _no_start_for(text, 2, {k: v - just_under for k, v in since.items()}, 5.0) is None
    since = {k: v - just_under - 2.0 for k, v in since.items()}  # 0.2 circles past the bound
    assert _no_start_for(text, 2, since, 5.0) is not None
    assert _no_start_for(text + "start chosen: t0 in 30 s\n", 2, since, 5.0) is None


def test_a_uav_airborne_long_without_holding_stops_the_flight_once_the_others_hold():
    text = "uav1: AUTO, taking off\nuav2: AUTO, taking off\n"
    since: dict[str, float] = {}
    assert _hold_stalled(text, 2, since, 5.0) is None  # just taken off
    since = {k: v - 135.0 for k, v in since.items()}  # 135 wall s = 405 s at 60 % of speed-up 5
    assert _hold_stalled(text, 2, since, 5.0) == "uav1, uav2"
    text += "uav2: holding (radius 97 m, 24.7 s per circle, ground/air speed ratio 1.0)\n"
    assert _hold_stalled(text, 2, since, 5.0) == "uav1"
    assert _hold_stalled(text + "uav3: AUTO, taking off\n", 3, dict(since), 5.0) is None  # uav3 just took off
    assert _hold_stalled(text, 3, dict(since), 5.0) is None  # uav3 not launched yet


def test_outcomes_are_named():
    holding = {"vehicles": {"uav1": {"state": "holding"}, "uav2": {"state": "holding"}}, "ok": False}
    assert classify(1, "timeout after 400 wall s", holding, "", {}, 25.0)[0] == "no start"
    made_safe = {"state": "aborted: LOITER", "events": [{"kind": "state", "text": "takeoff -> to hold", "boot_s": 1.0},
                                                         {"kind": "state", "text": "to hold -> aborted: LOITER"}]}
    climbing = {"vehicles": {"uav1": {"state": "holding"}, "uav2": made_safe}, "ok": False}
    assert classify(1, "timeout after 330 wall s", climbing, "", {}, 25.0)[0] == "hold not recognized"
    log = "launch order: uav2, uav1\nuav2: AUTO, taking off\nuav2: holding (radius 97 m, 24.7 s per circle\nuav1: AUTO, taking off\n"
    assert classify(1, "timeout after 266 wall s", None, log, {}, 25.0)[0] == "hold not recognized"
    sep = {"vehicles": {}, "ok": False, "alarm": "uav1 and uav2 would be 38 m apart in 5.0 s, below d_min 40 m"}
    assert classify(1, "", sep, "", {"min_separation_flight_m": 63.0}, 20.0)[0] == "abort: separation (false)"
    assert classify(1, "", sep, "", {"min_separation_flight_m": 12.0}, 20.0)[0] == "abort: separation (true)"
    assert classify(0, "", {"ok": True, "vehicles": {}}, "", {}, 20.0) == ("flown", "")
    out, why = classify(1, "", None, "error: uav1: home 80 m from the plan's\n", {}, 20.0)
    assert out == "preflight failed" and "home 80 m" in why


@pytest.mark.timeout(300)
@pytest.mark.parametrize("firmware", ["ardupilot", "px4"])
def test_a_small_draw_plans_feasibly(tmp_path: Path, firmware: str):
    d = dr.draw(dr.seed_from_commit("0123abcd"), 0, firmware, max_uavs=2)
    path = tmp_path / "scenario.yaml"
    path.write_text(yaml.safe_dump(with_links(d), sort_keys=False))
    proc = subprocess.run([sys.executable, "-m", "mavplan", "plan", str(path), "-o", str(tmp_path / "plan"),
                           "--monte-carlo", "0", "--no-figures"], capture_output=True, text=True, timeout=280)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert (tmp_path / "plan" / "uav1.plan").is_file() and (tmp_path / "plan" / "uav2.plan").is_file()
    sep = json.loads((tmp_path / "plan" / "solution.json").read_text())["check"]["separation"]
    assert sep["margin_planned_m"] == dr.SEPARATION_MARGIN_M and sep["d_min_m"] == d.d_min_m
    assert sep["closest_approach_m"] >= d.d_min_m + dr.SEPARATION_MARGIN_M - 0.05


@pytest.mark.timeout(300)
def test_a_draw_planned_thorough_keeps_the_separation_margin(tmp_path: Path):
    from sitl_tests.campaign.run import plan_draw

    d = dr.draw(dr.seed_from_commit("0123abcd"), 0, "ardupilot", max_uavs=2)
    plan_dir, seconds, err = plan_draw(d, tmp_path, ["--effort", "thorough"])  # what --plan-arg passes
    assert plan_dir is not None, err
    data = json.loads((plan_dir / "solution.json").read_text())
    assert data["effort"] == "thorough" and any("hops (seed" in n for n in data["notes"])
    sep = data["check"]["separation"]
    assert sep["closest_approach_m"] >= d.d_min_m + dr.SEPARATION_MARGIN_M - 0.05  # every hop planned with the margin


def test_the_start_pass_is_the_first_crossing_of_q0_after_the_release():
    """A climb-out from a shared home crosses q0's plane near q0 before the hold: that is not the start pass."""
    trajectory = np.array([[0.0, 0.0, 120.0], [20.0, 0.0, 120.0]])  # the plan starts at the origin, flying east
    boot = np.arange(0.0, 100.0, 1.0)
    east = np.where(boot < 10, -50.0 + 10.0 * boot,  # climb-out: crosses x = 0 at boot 5, 0 m north of q0
                    np.where(boot < 60, -300.0, -300.0 + 20.0 * (boot - 60)))  # on the hold, then the lead-in
    enu = np.column_stack([east, np.zeros_like(boot), np.full_like(boot, 120.0)])
    assert start_pass_boot(boot, enu, trajectory, None) == pytest.approx(5.0)
    assert start_pass_boot(boot, enu, trajectory, 60.0) == pytest.approx(75.0)  # released at 60, 300 m to go at 20 m/s
    assert start_pass_boot(boot, enu, trajectory, 90.0) is None  # no crossing after a release at 90


def test_the_straight_paths_fly_inside_the_band_the_planned_wind_leaves():
    """A path slower than the band's floor cannot be planned (ap-2500-10 at 18.03 m/s under 18.16 failed to plan)."""
    from mavplan.scenario import speed_band

    for af in dr.AIRFRAMES.values():
        v = af.vehicle
        lo, hi = speed_band(af.v_min, af.v_max, v["airspeed_min"], v["airspeed_max"], v["groundspeed_ratio"],
                            v.get("wind_max", 0.0))
        assert lo <= af.path_speed[0] < af.path_speed[1] <= hi, (af.firmware, lo, hi, af.path_speed)
