"""Lead-ins deconflicted by construction (mavplan.mission.leadins): a bound on how close they come, and the turn at q0."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from mavplan.fly.sync import lead_in_window
from mavplan.mission import leadins
from mavplan.mission.leadins import LeadIn


def _lead_in(name, q0, course_deg, lead_in_m=400.0, release_leg_m=255.0, lo=17.0, hi=23.0):
    """A lead-in ending at ``q0`` (ENU m) on ``course_deg`` (deg counter-clockwise from east)."""
    c = math.radians(course_deg)
    return LeadIn(name, np.asarray(q0, dtype=float), np.array([math.cos(c), math.sin(c), 0.0]), lead_in_m,
                  release_leg_m, lo, hi)


def _sampled_min_m(a: LeadIn, ta: float, b: LeadIn, tb: float) -> float:
    """The least distance over a fine grid of window speeds and times (an estimate from above)."""
    t = np.arange(-max(a.duration_s(), b.duration_s()), 1e-9, 0.1)

    def grid(x: LeadIn, turn: float) -> np.ndarray:  # (speeds, times, 3), NaN on the hold
        speeds = np.linspace(x.speed_lo_m_s, x.speed_hi_m_s, 13)
        out = np.array([[x.position(turn, v, ti) if x.position(turn, v, ti) is not None else [np.nan] * 3
                         for ti in t] for v in speeds])
        return out

    d = np.linalg.norm(grid(a, ta)[:, None] - grid(b, tb)[None, :], axis=-1)
    return float(np.nanmin(d)) if np.isfinite(d).any() else math.inf


def test_two_lead_ins_that_fan_out_from_one_point_cross_before_the_start():
    """Paths that diverge 60 deg from q0s 80 m apart were on each other's line 4-7 s before t = 0."""
    a = _lead_in("uav1", [0, 0, 120], 120.0)
    b = _lead_in("uav2", [80, 0, 120], 60.0)
    assert leadins.clearance_m(a, 0.0, b, 0.0) < 5.0
    assert leadins.clearance_m(a, 0.0, b, 0.0) <= _sampled_min_m(a, 0.0, b, 0.0) + 1e-6


def test_a_height_difference_counts():
    a = _lead_in("uav1", [0, 0, 120], 120.0)
    b = _lead_in("uav2", [80, 0, 170], 60.0)
    assert 45.0 < leadins.clearance_m(a, 0.0, b, 0.0) <= 50.0 + 1e-6


def test_parallel_lead_ins_far_apart_are_left_alone():
    a = _lead_in("uav1", [0, 0, 120], 90.0)
    b = _lead_in("uav2", [500, 0, 120], 90.0)
    choice = leadins.choose_turns([a, b], clear_m=70.0)
    assert choice.turns_deg == (0.0, 0.0)
    assert choice.before_m == choice.after_m and choice.short_pairs() == []


def test_crossing_lead_ins_are_turned_apart_with_the_least_turn():
    """The worst case a fly stage meets: clearance under d_min at any speed; a turn at q0 clears it."""
    a = _lead_in("uav1", [0, 0, 120], 120.0)
    b = _lead_in("uav2", [80, 0, 120], 60.0)
    choice = leadins.choose_turns([a, b], clear_m=70.0)
    assert choice.before_m[(0, 1)] < 5.0
    assert choice.after_m[(0, 1)] >= 70.0 and choice.short_pairs() == []
    assert all(abs(t) <= leadins.MAX_TURN_DEG for t in choice.turns_deg)
    assert any(t != 0.0 for t in choice.turns_deg)
    # the least: no allowed set of smaller total turning clears the pair
    cands = leadins.turn_candidates()
    total = sum(abs(t) for t in choice.turns_deg)
    for ta in cands:
        for tb in cands:
            if abs(ta) + abs(tb) < total:
                assert leadins.clearance_m(a, ta, b, tb) < 70.0


def test_a_lead_in_that_may_not_turn_is_not_turned():
    a = _lead_in("uav1", [0, 0, 120], 120.0)
    b = _lead_in("uav2", [80, 0, 120], 60.0)
    choice = leadins.choose_turns([a, b], clear_m=70.0, allowed=[[0.0], leadins.turn_candidates()])
    assert choice.turns_deg[0] == 0.0


def test_a_pair_that_no_allowed_turn_clears_is_reported_short():
    a = _lead_in("uav1", [0, 0, 120], 90.0)
    b = _lead_in("uav2", [30, 0, 120], 90.0)  # side by side, 30 m apart all the way
    choice = leadins.choose_turns([a, b], clear_m=70.0, allowed=[[0.0], [0.0]])
    assert choice.short_pairs() == [(0, 1)]
    assert choice.after_m[(0, 1)] == pytest.approx(30.0, abs=1e-6)


def test_the_speed_window_is_the_fly_stages_lead_in_window_in_still_air():
    """mavplan.fly.sync.lead_in_window without wind: the builder plans for the speeds the start may choose."""
    for v_min, v_max, a_min, a_max, ratio in [(14.0, 26.0, 10.0, 30.0, 1.066), (16.66, 25.98, 10.0, 30.0, 1.0),
                                               (15.0, 16.0, 14.0, 18.0, 1.0)]:
        assert leadins.speed_window(v_min, v_max, a_min, a_max, ratio, 0.0) == pytest.approx(
            lead_in_window(v_min, v_max, a_min, a_max, ratio))


def test_wind_only_widens_the_window():
    lo0, hi0 = leadins.speed_window(8.0, 40.0, 10.0, 30.0, 1.0, 0.0)
    lo6, hi6 = leadins.speed_window(8.0, 40.0, 10.0, 30.0, 1.0, 6.0)
    assert lo6 < lo0 and hi6 > hi0


_coord = st.floats(-200.0, 200.0)


@settings(max_examples=25, deadline=None)
@given(st.tuples(_coord, _coord, st.floats(100.0, 140.0)), st.tuples(_coord, _coord, st.floats(100.0, 140.0)),
       st.floats(0.0, 360.0), st.floats(0.0, 360.0), st.sampled_from([0.0, 10.0, -20.0, 30.0]),
       st.floats(14.0, 20.0), st.floats(0.5, 7.0))
def test_the_clearance_is_a_lower_bound_of_every_flown_distance(qa, qb, ca, cb, turn, lo, width):
    """Below the least distance over a fine grid of speeds and times, and by at most the bound's step of slack."""
    a = _lead_in("a", qa, ca, lo=lo, hi=lo + width)
    b = _lead_in("b", qb, cb, lo=lo + 1.0, hi=lo + 1.0 + width)
    bound = leadins.clearance_m(a, turn, b, 0.0)
    sampled = _sampled_min_m(a, turn, b, 0.0)
    assert bound <= sampled + 1e-6
    slack = (a.speed_hi_m_s + b.speed_hi_m_s) * leadins.TIME_STEP_S  # the bound's time step, both moving
    longest = max(a.duration_s(), b.duration_s())
    grid = (a.speed_hi_m_s + b.speed_hi_m_s) * 0.05 + 2 * longest * width / 24  # half the sampled grid's spacing, each
    assert sampled - bound <= slack + grid
