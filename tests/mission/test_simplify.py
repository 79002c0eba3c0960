"""Trajectory simplification (mavplan.mission.simplify): fewest waypoints within the tolerance, deviation measured honestly."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from mavplan.mission.simplify import (
    clock_errors,
    douglas_peucker,
    max_deviation,
    merge_short_legs,
    simplify_trajectory,
    span_deviations,
)


def test_a_straight_line_reduces_to_its_two_ends():
    line = np.linspace([0, 0, 100], [800, 0, 120], 41)
    assert douglas_peucker(line, 1.0) == [0, 40]
    assert max_deviation(line, [0, 40]) < 1e-9


def test_a_corner_is_kept_and_points_near_the_legs_are_dropped():
    corner = np.array([[0, 0, 100], [50, 1, 100], [100, 0, 100], [100, 50, 100], [101, 100, 100.0]])
    assert douglas_peucker(corner, 5.0) == [0, 2, 4]
    assert douglas_peucker(corner, 0.3) == [0, 1, 2, 3, 4]  # row 3 is 0.5 m off the leg 2 -> 4


def test_a_speed_change_on_a_straight_line_is_kept_when_times_are_given():
    x = np.concatenate([[0.0], np.cumsum([32.0] * 10 + [48.0] * 10)])
    line = np.column_stack([x, np.zeros_like(x), np.full_like(x, 100.0)])
    times = np.arange(21) * 2.0
    assert douglas_peucker(line, 5.0) == [0, 20]
    assert douglas_peucker(line, 5.0, times, 0.5) == [0, 10, 20]
    assert abs(clock_errors(line, times, 0, 20)[9]) == 4.0  # flying 800 m in 40 s passes row 10 at 16 s, not 20


def test_span_deviation_is_zero_at_kept_points_and_distance_to_the_leg_elsewhere():
    pts = np.array([[0, 0, 0], [10, 3, 0], [20, 0, 0.0]])
    dev = span_deviations(pts, [0, 2])
    assert dev.tolist() == [0.0, 3.0, 0.0]


def test_short_legs_are_merged_and_the_extra_deviation_reported():
    zigzag = np.array([[0, 0, 100], [30, 10, 100], [60, 0, 100], [90, 10, 100], [300, 0, 100.0]])
    result = simplify_trajectory(zigzag, 1.0, min_spacing_m=70.0)
    legs = np.linalg.norm(np.diff(zigzag[list(result.indices)], axis=0), axis=1)
    assert legs.min() >= 70.0
    assert result.tolerance_deviation_m <= 1.0
    assert result.extra_deviation_m > 0 and result.merged_indices
    assert result.max_deviation_m == max_deviation(zigzag, list(result.indices))


def test_merging_never_drops_the_first_or_last_point():
    tiny = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0.0]])
    assert merge_short_legs(tiny, [0, 1, 2], 50.0) == [0, 2]


@st.composite
def polylines(draw):
    n = draw(st.integers(3, 50))
    steps = draw(st.lists(st.tuples(st.floats(-60, 60), st.floats(-60, 60), st.floats(-10, 10)), min_size=n, max_size=n))
    return np.vstack([[0.0, 0.0, 100.0], 100.0 + np.cumsum(np.array(steps), axis=0) - [100.0, 100.0, 0.0]])


@settings(max_examples=60, deadline=None, derandomize=True)
@given(path=polylines(), tolerance=st.sampled_from([0.5, 2.0, 5.0, 20.0]))
def test_douglas_peucker_keeps_the_flown_polyline_within_tolerance_of_every_point_and_segment(path, tolerance, dense_hausdorff):
    kept = douglas_peucker(path, tolerance)
    assert kept[0] == 0 and kept[-1] == len(path) - 1
    reported = max_deviation(path, kept)
    assert reported <= tolerance + 1e-9
    # the reported span deviation bounds the true two-sided distance, segments included
    assert dense_hausdorff(path, path[kept]) <= reported + 1e-6


@settings(max_examples=30, deadline=None, derandomize=True)
@given(path=polylines(), spacing=st.sampled_from([20.0, 70.0]))
def test_after_merging_the_reported_deviation_still_bounds_the_true_one(path, spacing, dense_hausdorff):
    result = simplify_trajectory(path, 5.0, spacing)
    assert dense_hausdorff(path, path[list(result.indices)]) <= result.max_deviation_m + 1e-6
