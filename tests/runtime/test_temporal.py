"""Temporal filters of the horizon and of the inflection row."""

from __future__ import annotations

import math

import pytest

from fogsight.runtime.temporal import HorizonFilter, InflectionFilter


def test_horizon_is_the_calibration_until_a_vanishing_point_is_seen():
    horizon = HorizonFilter(calibrated_row=187.0, window=5, min_consensus=3)
    first = horizon.update(None, None)
    assert first.row == 187.0 and first.from_calibration
    weak = horizon.update(200.0, 2)  # below the minimum consensus
    assert weak.from_calibration
    seen = horizon.update(190.0, 4)
    assert seen.row == 190.0 and not seen.from_calibration and seen.consensus == 4


def test_horizon_takes_the_best_score_in_the_window_and_forgets_old_ones():
    horizon = HorizonFilter(calibrated_row=187.0, window=3, min_consensus=1)
    horizon.update(190.0, 6)
    assert horizon.update(195.0, 3).row == 190.0  # lower score loses
    assert horizon.update(None, None).row == 190.0  # a frame without VP holds the estimate
    after = horizon.update(None, None)  # the score-6 frame is now 3 frames old: out of the window
    assert after.row == 195.0 and after.age_frames == 2
    horizon.update(None, None)
    assert horizon.update(None, None).from_calibration


def test_equal_scores_prefer_the_newer_vanishing_point():
    horizon = HorizonFilter(calibrated_row=100.0, window=10, min_consensus=1)
    horizon.update(110.0, 5)
    assert horizon.update(112.0, 5).row == 112.0


def test_inflection_median_is_robust_to_an_outlier_and_holds_through_gaps():
    inflection = InflectionFilter(window=5, max_hold=3)
    for row in (220.0, 221.0, 400.0, 219.0, 220.5):
        state = inflection.update(row)
    assert state.row == 220.5 and state.valid_in_window == 5
    held = inflection.update(None)
    assert held.row == 220.5 and held.age_frames == 1
    inflection.update(math.nan)
    inflection.update(None)
    dropped = inflection.update(None)  # 4 frames without a value > max_hold
    assert dropped.row is None and dropped.valid_in_window == 0


def test_inflection_starts_empty_and_takes_the_median_of_an_even_count():
    inflection = InflectionFilter(window=4)
    assert inflection.update(None).row is None
    inflection.update(10.0)
    assert inflection.update(20.0).row == 15.0


def test_bad_windows_are_refused():
    with pytest.raises(ValueError):
        HorizonFilter(100.0, window=0)
    with pytest.raises(ValueError):
        InflectionFilter(window=0)
