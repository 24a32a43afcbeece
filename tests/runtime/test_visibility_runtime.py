"""The device-side visibility estimator and tracker: typed per-frame results, the temporal filters,
d_vis from the filtered rows and the advisory."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from fogsight.mobile_stub.synth import SynthDrive
from fogsight.runtime.advisory import FogCategory, resolvable_visibility_m
from fogsight.runtime.camera import DEFAULT_CAMERA
from fogsight.runtime.errors import FogsightError
from fogsight.runtime.physics import safe_speed_ms
from fogsight.runtime.visibility import FrameVisibility, VisibilityEstimator, VisibilityTracker

CAMERA = DEFAULT_CAMERA
V_H = CAMERA.horizon_row()
LAM = CAMERA.lam()


def estimate(
    v_i: float | None, v_h: float = V_H, vp_found: bool = True, score: float = 5.0
) -> FrameVisibility:
    """A per-frame result as the graph gives it (a fake estimator's output)."""
    valid = v_i is not None
    fog = valid and v_i > v_h
    k = 2 * (v_i - v_h) / LAM if fog else None
    return FrameVisibility(
        v_h=v_h,
        vp_score=score if vp_found else 0.0,
        vanishing_point=(CAMERA.cx, v_h if vp_found else CAMERA.cy),
        vp_found=vp_found,
        band=(300, 330),
        band_top=0 if valid else 400,
        valid=valid,
        fog=fog,
        v_i=v_i,
        fit_error=1.0 if valid else None,
        road=70.0 if valid else None,
        airlight=230.0 if valid else None,
        k_per_m=k,
        d_vis_m=3 / k if fog else None,
    )


def tracker(**options) -> VisibilityTracker:
    return VisibilityTracker(lambda e: e, CAMERA, **options)


def rows_of(d_vis_m: float, v_h: float = V_H) -> float:
    """The inflection row of a visibility: v_i = v_h + 3λ / (2 d_vis), λ from the horizon's pitch."""
    return v_h + 1.5 * CAMERA.lam(CAMERA.pitch_from_horizon(v_h)) / d_vis_m


def test_filtered_rows_give_the_visibility_and_the_advisory():
    t = tracker()
    for _ in range(5):
        state = t.update(estimate(rows_of(100.0)))
    assert state.fog and not state.horizon_from_calibration
    assert state.visibility_m == pytest.approx(100.0, rel=1e-9)
    assert state.k_per_m == pytest.approx(0.03, rel=1e-9)
    assert state.advisory.category is FogCategory.MODERATE
    # The speed is that of the lower end of the range (the paper's Table 2 gives 14.15 m/s at 100 m itself).
    assert state.advisory.speed_ms == pytest.approx(safe_speed_ms(state.advisory.visibility_low_m, "wet"))
    assert state.advisory.speed_ms < 14.15
    assert state.visibility_at_least_m is None
    assert state.resolvable_m == pytest.approx(resolvable_visibility_m(CAMERA, V_H))


def test_median_rejects_outliers_and_the_estimate_holds_through_frames_without_one():
    t = tracker(inflection_window=5)
    for v in (rows_of(50.0), rows_of(50.0), rows_of(500.0), rows_of(50.0), rows_of(20.0)):
        state = t.update(estimate(v))
    assert state.visibility_m == pytest.approx(50.0, rel=1e-9)
    nothing = dataclasses.replace(estimate(None), band_top=CAMERA.height - 1)  # no band: nothing measured
    for age in range(1, 11):
        state = t.update(nothing)
        assert state.fog and state.visibility_m == pytest.approx(50.0, rel=1e-9)
        assert state.inflection_age_frames == age
    short = tracker(max_hold=3)
    short.update(estimate(rows_of(50.0)))
    for _ in range(4):
        state = short.update(nothing)
    assert not state.fog and state.visibility_m is None  # dropped after max_hold frames


def test_the_window_votes_a_fit_outvoted_by_clear_frames_is_not_reported():
    """One frame's inflection point among frames that say "no fog" (bands into the sky without one,
    as a clear day's sky step gives) is not reported, and not held; fog is reported again once the
    frames with an inflection point are at least as many as the clear ones in the window."""
    into_sky = dataclasses.replace(estimate(None), band_top=int(V_H) - 20)
    t = tracker(inflection_window=5)
    for _ in range(4):
        t.update(into_sky)
    state = t.update(estimate(rows_of(80.0)))  # 1 fog vote against 4
    assert not state.fog and state.visibility_m is None and state.measured
    assert state.advisory.category is FogCategory.NONE
    state = t.update(into_sky)
    assert not state.fog  # not held through the clear frames either
    for expected in (False, True):  # 2 against 3, then 3 against 2
        state = t.update(estimate(rows_of(80.0)))
        assert state.fog is expected
    assert state.visibility_m == pytest.approx(80.0, rel=1e-9)


def test_separation_follows_the_pitch_of_each_frame():
    """The car's pitch moves horizon and inflection row together: the separation, not the raw row,
    is filtered, so a horizon from another frame does not bias d_vis."""
    t = tracker()
    for i in range(30):
        v_h = V_H + 4.0 * math.sin(i / 3.0)
        state = t.update(estimate(rows_of(80.0, v_h), v_h, score=3.0 + (i == 7)))
    assert state.horizon_row == pytest.approx(V_H + 4.0 * math.sin(7 / 3.0))  # the best consensus
    assert state.visibility_m == pytest.approx(80.0, rel=0.01)


def test_calibrated_horizon_until_a_vanishing_point():
    t = tracker()
    state = t.update(estimate(V_H + 10.0, vp_found=False))
    assert state.horizon_from_calibration and state.horizon_row == pytest.approx(V_H)
    assert state.visibility_m == pytest.approx(CAMERA.visibility_from_inflection(V_H + 10, V_H).visibility_m)
    state = t.update(estimate(V_H + 12.0, V_H + 2.0))
    assert not state.horizon_from_calibration and state.horizon_row == pytest.approx(V_H + 2.0)


def test_no_fog_and_unresolvable_visibility():
    clear = tracker()
    for _ in range(3):
        state = clear.update(estimate(None))
    assert not state.fog and state.visibility_m is None and not state.advisory.limited
    assert state.visibility_at_least_m == pytest.approx(state.resolvable_m)
    light = tracker()
    state = light.update(estimate(V_H + 1.0))  # 1 px below the horizon: over 1000 m, not resolved
    assert state.fog and state.visibility_m > state.resolvable_m
    assert state.advisory.visibility_at_least_m == pytest.approx(state.resolvable_m)
    assert state.advisory.speed_ms is None


@pytest.fixture(scope="module")
def estimator(visibility_model):
    return VisibilityEstimator(visibility_model, CAMERA, threads=1)


def test_estimator_gives_typed_si_results(estimator):
    frame, truth = SynthDrive(CAMERA, 0.03, 10, seed=3).render(2)
    result = estimator(frame)
    assert result.valid and result.fog and result.vp_found
    assert isinstance(result.v_h, float) and isinstance(result.band_top, int)
    assert abs(result.v_h - truth["v_h"]) < 3.0
    assert result.k_per_m == pytest.approx(3 / result.d_vis_m, rel=1e-4)
    assert result.d_vis_m == pytest.approx(100.0, rel=0.15)
    grey = estimator(np.full((CAMERA.height, CAMERA.width, 3), 128, np.uint8))
    assert not grey.valid and grey.v_i is None and grey.d_vis_m is None
    with pytest.raises(FogsightError, match="camera is 640×480"):
        estimator(np.zeros((100, 120, 3), np.uint8))


def test_tracker_on_a_generated_drive(estimator):
    """k = 0.03 (100 m): the settled estimate within 10 %; a clear drive says no fog."""
    drive = SynthDrive(CAMERA, 0.03, 14, seed=5)
    t = VisibilityTracker(estimator, CAMERA)
    states = [t.update(drive.render(i)[0]) for i in range(14)]
    assert states[-1].visibility_m == pytest.approx(100.0, rel=0.10)
    assert states[-1].advisory.category in (FogCategory.MODERATE, FogCategory.DENSE)
    clear = SynthDrive(CAMERA, 0.0, 4, seed=6)
    t = VisibilityTracker(estimator, CAMERA)
    for i in range(4):
        state = t.update(clear.render(i)[0])
        assert not state.fog and not state.advisory.limited


def test_tracker_rejects_empty_windows():
    with pytest.raises(ValueError):
        tracker(horizon_window=0)
    with pytest.raises(ValueError):
        tracker(inflection_window=0)


def test_nothing_measured_is_unknown_not_no_fog():
    """Frames without a road band measured nothing: class "unknown" with no bound; "no fog" needs
    min_valid frames of the window that say so (an inflection point above the horizon, or a band
    without an inflection point: one that stops below the horizon or enters the sky)."""
    t = tracker(inflection_window=5, min_valid=2)
    nothing = dataclasses.replace(estimate(None), band_top=CAMERA.height - 1)  # no band
    into_sky = dataclasses.replace(estimate(None), band_top=int(V_H) - 20)  # a band, no inflection point
    stops_below = estimate(None)  # a band that stops below the horizon (row 400)
    for e in (nothing, nothing, nothing, nothing, stops_below):
        state = t.integrate(e)
        assert state.advisory.category is FogCategory.UNKNOWN and not state.measured
        assert state.advisory.visibility_at_least_m is None and state.advisory.speed_ms is None
    state = t.integrate(into_sky)  # the second in the window
    assert state.measured and state.advisory.category is FogCategory.NONE
    assert state.visibility_at_least_m == pytest.approx(state.resolvable_m)
    above = t.integrate(estimate(V_H - 2.0))  # an inflection point above the horizon: no fog, measured
    assert above.measured and above.advisory.category is FogCategory.NONE
    for _ in range(5):  # the window forgets the evidence
        state = t.integrate(nothing)
    assert state.advisory.category is FogCategory.UNKNOWN  # nothing in the window says "no fog" now


def test_the_estimate_has_a_range_from_half_a_row_and_the_frames_spread():
    t = tracker(inflection_window=5)
    v_i = rows_of(100.0)
    for _ in range(5):  # the same row every frame: no spread, half a row either way
        state = t.update(estimate(v_i))
    a = state.advisory
    assert a.visibility_low_m == pytest.approx(CAMERA.visibility_from_inflection(v_i + 0.5, V_H).visibility_m)
    assert a.visibility_high_m == pytest.approx(
        CAMERA.visibility_from_inflection(v_i - 0.5, V_H).visibility_m
    )
    assert a.visibility_low_m < 100.0 < a.visibility_high_m
    assert a.speed_ms == pytest.approx(safe_speed_ms(a.visibility_low_m, "wet"))
    for offset in (-2.0, 2.0, -2.0, 2.0):  # frames that disagree by ±2 rows widen it
        wide = t.update(estimate(v_i + offset)).advisory
    assert wide.visibility_low_m < a.visibility_low_m and wide.visibility_high_m > a.visibility_high_m
    low, high = t.visibility_range(0.4, V_H, 0.0)  # within half a row of the horizon: no upper end
    assert high == math.inf and low == pytest.approx(
        CAMERA.visibility_from_inflection(V_H + 0.9, V_H).visibility_m
    )
