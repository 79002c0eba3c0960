"""The during-outage selection of the jam bench (mavplan.fly.analysis.window_mask / clock_error_during)."""

from __future__ import annotations

import math

import numpy as np

from mavplan.fly.analysis import clock_error_during, window_mask


def test_window_mask_is_closed_and_open_ended():
    t = np.arange(0.0, 10.0, 1.0)
    assert window_mask(t, [(2.0, 4.0)]).tolist() == [False, False, True, True, True] + [False] * 5
    assert window_mask(t, [(7.5, None)]).tolist() == [False] * 8 + [True, True]
    assert window_mask(t, [(0.0, 0.5), (8.0, 8.0)]).nonzero()[0].tolist() == [0, 8]
    assert not window_mask(t, []).any()


def test_clock_error_during_uses_only_the_window_and_skips_missing_points():
    t = np.arange(0.0, 6.0, 1.0)
    series = [100.0, 1.0, None, 3.0, 100.0, 100.0]
    r = clock_error_during(t, series, [(1.0, 3.0)])
    assert r["points"] == 2 and r["max"] == 3.0 and r["median"] == 2.0
    empty = clock_error_during(t, series, [(2.0, 2.0)])
    assert empty["points"] == 0 and empty["p95"] is None
    assert math.isclose(clock_error_during(t, series, [(4.0, None)])["p95"], 100.0)
