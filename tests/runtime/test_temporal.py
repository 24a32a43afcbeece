"""Temporal filters of the horizon and of the inflection row, and the advisory hold."""

from __future__ import annotations

import dataclasses
import math

import pytest

from fogsight.runtime.advisory import FogCategory, advise
from fogsight.runtime.temporal import AdvisoryHold, HorizonFilter, InflectionFilter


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


# -- the advisory hold ----------------------------------------------------------------------------

DENSE = advise(60.0)  # dense fog, a speed limit
VERY_DENSE = advise(40.0)
MODERATE = advise(200.0)
CLEAR = advise(None)  # no fog, no limit
STEP = 0.25  # s between frames: exact in binary, so the times compare exactly


def shown_speeds(hold: AdvisoryHold, advisories) -> list[float | None]:
    return [hold.update(i * STEP, a).speed_ms for i, a in enumerate(advisories)]


def test_the_fixtures_are_ordered_as_the_fog():
    assert VERY_DENSE.speed_ms < DENSE.speed_ms < MODERATE.speed_ms and CLEAR.speed_ms is None
    assert (VERY_DENSE.category.value, DENSE.category.value, MODERATE.category.value) == (
        "very_dense",
        "dense",
        "moderate",
    )


def test_a_lower_speed_applies_at_once():
    hold = AdvisoryHold(hold_s=3.0, confirm_s=0.0)
    assert hold.update(0.0, CLEAR) is CLEAR
    assert hold.update(0.25, MODERATE) is MODERATE  # a limit ranks below no limit
    assert hold.update(0.5, DENSE) is DENSE
    assert hold.update(0.75, VERY_DENSE) is VERY_DENSE


def test_a_higher_speed_only_after_it_has_held_for_hold_s():
    hold = AdvisoryHold(hold_s=1.0, confirm_s=0.0)
    sequence = [DENSE] * 4 + [MODERATE] * 12  # lighter fog from t = 1.0 s
    shown = shown_speeds(hold, sequence)
    up = 4 * STEP
    for i, speed in enumerate(shown):
        expected = MODERATE.speed_ms if i * STEP >= up + 1.0 else DENSE.speed_ms
        assert speed == expected, (i * STEP, speed)


def test_the_hold_restarts_when_the_fog_thickens_again():
    hold = AdvisoryHold(hold_s=1.0, confirm_s=0.0)
    sequence = [DENSE] * 2 + [MODERATE] * 3 + [DENSE] + [MODERATE] * 8  # a dense frame at t = 1.25 s
    shown = shown_speeds(hold, sequence)
    first_moderate = shown.index(MODERATE.speed_ms)
    assert first_moderate * STEP == 1.25 + STEP + 1.0  # counted from the first moderate frame after it


def test_no_flicker_between_two_classes_alternating_frame_by_frame():
    hold = AdvisoryHold(hold_s=2.0, confirm_s=0.0)
    shown = [hold.update(i * STEP, (DENSE, MODERATE)[i % 2]) for i in range(40)]
    assert {a.category.value for a in shown} == {"dense"}
    assert {a.speed_ms for a in shown} == {DENSE.speed_ms}


def test_within_the_margin_the_frames_figures_are_shown_but_the_reference_does_not_move():
    hold = AdvisoryHold(hold_s=0.5, margin=0.05, confirm_s=0.0)
    base, near, far = advise(80.0), advise(82.0), advise(86.0)  # the same class
    assert base.category == near.category == far.category
    assert base.speed_ms < near.speed_ms < base.speed_ms * 1.05 < far.speed_ms < near.speed_ms * 1.05
    shown = [hold.update(i * STEP, a) for i, a in enumerate([base, near, far, far, far])]
    # near is within the margin of base: its own figures. far is not (of base, the reference, though it
    # is of near): it rises only once the hold has passed and near has left the window.
    assert [a.visibility_m for a in shown] == [80.0, 82.0, 82.0, 82.0, 86.0]
    clearly_more = advise(95.0)  # beyond the margin: rises after the hold
    assert hold.update(30.0, clearly_more) is clearly_more  # the last lower frame left long ago


def test_a_class_change_rises_even_within_the_margin():
    hold = AdvisoryHold(hold_s=0.5, margin=0.5, confirm_s=0.0)
    below, above = advise(99.0), advise(101.0)  # dense and moderate, nearly the same speed
    assert below.category.value == "dense" and above.category.value == "moderate"
    shown = [hold.update(i * STEP, a).category.value for i, a in enumerate([below] + [above] * 6)]
    assert shown == ["dense", "dense", "dense", "moderate", "moderate", "moderate", "moderate"]


def test_the_limit_is_lifted_only_after_the_hold():
    hold = AdvisoryHold(hold_s=1.0, confirm_s=0.0)
    shown = shown_speeds(hold, [DENSE] + [CLEAR] * 8)
    assert shown == [DENSE.speed_ms] * 5 + [None] * 4  # clear from t = 0.25 s, lifted at 1.25 s


def test_with_the_same_speed_the_denser_class_ranks_lower():
    hold = AdvisoryHold(hold_s=1.0, confirm_s=0.0)
    # A fog class without a speed limit (advise gives none today: the ranking holds for any advisory).
    bound_low = dataclasses.replace(advise(None, resolvable_m=500.0), category=FogCategory.LOW)
    assert bound_low.speed_ms is None
    hold.update(0.0, CLEAR)
    assert hold.update(0.25, bound_low) is bound_low  # at once
    assert hold.update(0.5, CLEAR) is bound_low
    assert hold.update(1.5, CLEAR) is CLEAR  # once the "low" frame has left the window


def test_time_not_frames_counts_so_dropped_frames_do_not_stretch_the_hold():
    hold = AdvisoryHold(hold_s=3.0, confirm_s=0.0)
    hold.update(0.0, DENSE)
    assert hold.update(3.5, MODERATE) is MODERATE  # 3.5 s later, after 80 dropped frames


def test_a_zero_hold_follows_every_frame():
    hold = AdvisoryHold(hold_s=0.0, confirm_s=0.0)
    assert shown_speeds(hold, [DENSE, MODERATE, DENSE]) == [DENSE.speed_ms, MODERATE.speed_ms, DENSE.speed_ms]


@pytest.mark.parametrize(
    ("hold_s", "margin", "confirm_s"),
    [(-1.0, 0.05, 0.5), (math.nan, 0.05, 0.5), (math.inf, 0.05, 0.5), (3, -0.1, 0.5), (3, 0.05, -1)],
)
def test_bad_hold_settings_are_refused(hold_s, margin, confirm_s):
    with pytest.raises(ValueError, match="hold_s, margin and confirm_s"):
        AdvisoryHold(hold_s, margin, confirm_s)


# -- confirmation: one frame never sets the advisory ------------------------------------------------

FRAME = 0.03125  # s, 32 fps: exact in binary


def test_one_frame_of_fog_never_sets_the_advisory():
    hold = AdvisoryHold(hold_s=3.0, confirm_s=0.5, initial=CLEAR)
    sequence = [CLEAR] * 10 + [VERY_DENSE] + [CLEAR] * 100  # a single spurious 40 m frame
    shown = [hold.update(i * FRAME, a) for i, a in enumerate(sequence)]
    assert all(a is CLEAR for a in shown)


def test_fog_onset_is_shown_once_most_of_the_last_half_second_agrees():
    hold = AdvisoryHold(hold_s=3.0, confirm_s=0.5, initial=CLEAR)
    shown = [hold.update(i * FRAME, a) for i, a in enumerate([CLEAR] * 20 + [DENSE] * 20)]
    # The last 0.5 s holds 17 frames: dense from the 9th dense frame (t = 0.875 s), the median of them.
    assert shown.index(DENSE) == 20 + 8 and all(a is DENSE for a in shown[28:])
    assert all(a is CLEAR for a in shown[:28])


def test_the_onset_waits_for_half_a_second_of_frames():
    hold = AdvisoryHold(hold_s=3.0, confirm_s=0.5, initial=CLEAR)
    shown = [hold.update(i * FRAME, DENSE) for i in range(20)]
    assert shown.index(DENSE) == 16  # t = 0.5 s


def test_an_outlier_within_the_confirming_frames_is_rejected_not_taken():
    hold = AdvisoryHold(hold_s=3.0, confirm_s=0.5, initial=CLEAR)
    sequence = [DENSE] * 5 + [VERY_DENSE] + [DENSE] * 20
    shown = [hold.update(i * FRAME, a) for i, a in enumerate(sequence)]
    assert {a.category.value for a in shown[: round(0.5 / FRAME)]} == {"none"}
    assert {a.category.value for a in shown[round(0.5 / FRAME) :]} == {"dense"}  # never very dense


def test_a_step_down_needs_more_than_half_of_the_confirmation():
    hold = AdvisoryHold(hold_s=1.0, confirm_s=0.5, initial=MODERATE)
    sequence = ([DENSE] * 8 + [MODERATE] * 9) * 5  # dense on 8 of every 17 frames (0.5 s): never
    shown = [hold.update(i * FRAME, a) for i, a in enumerate(sequence)]
    assert all(a is MODERATE for a in shown)
    start = len(sequence)
    again = [hold.update((start + i) * FRAME, DENSE) for i in range(20)]
    assert again.index(DENSE) == 8  # the 9th dense frame of the last 17


def test_confirmation_counts_time_so_dropped_frames_do_not_stretch_it():
    hold = AdvisoryHold(hold_s=3.0, confirm_s=0.5, initial=CLEAR)
    shown = [hold.update(t, DENSE) for t in (0.0, 0.3, 0.45, 0.55)]  # the frames between were dropped
    assert shown == [CLEAR, CLEAR, CLEAR, DENSE]


def test_one_frame_after_a_gap_does_not_confirm_alone():
    hold = AdvisoryHold(hold_s=3.0, confirm_s=0.5, initial=CLEAR)
    assert hold.update(0.0, CLEAR) is CLEAR
    assert hold.update(2.0, DENSE) is CLEAR  # the only frame of the last 0.5 s
    assert hold.update(2.1, DENSE) is CLEAR  # two: not yet a median across frames
    assert hold.update(2.2, DENSE) is DENSE


def test_without_an_initial_advisory_the_first_frame_is_shown():
    assert AdvisoryHold(confirm_s=0.5).update(0.0, DENSE) is DENSE


def test_no_fog_after_unknown_needs_confirmation_and_unknown_after_no_fog_the_hold():
    unknown = advise(None, measured=False)
    hold = AdvisoryHold(hold_s=1.0, confirm_s=0.5, initial=unknown)
    shown = [hold.update(i * STEP, a).category.value for i, a in enumerate([CLEAR] * 4 + [unknown] * 6)]
    # "no fog" once 0.5 s of frames said so; back to "unknown" once 1 s of frames measured nothing.
    assert shown == ["unknown"] * 2 + ["none"] * 6 + ["unknown"] * 2


def test_the_inflection_window_states_its_spread():
    f = InflectionFilter(window=5)
    for row in (10.0, 11.0, 12.0, 14.0, 30.0):  # median 12, absolute deviations 2 1 0 2 18: MAD 2
        state = f.update(row)
    assert state.row == 12.0 and state.spread == pytest.approx(1.4826 * 2.0)
    assert InflectionFilter().update(None).spread is None
