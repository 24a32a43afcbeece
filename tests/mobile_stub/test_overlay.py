"""The overlay: the advisory text and the display speed, the drawn view, the annotated video."""

from __future__ import annotations

from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from fogsight.mobile_stub.overlay import (
    BLUE,
    GREEN,
    PINK,
    YELLOW,
    VideoSink,
    advisory_text,
    display_speed_kmh,
    draw_overlay,
)
from fogsight.runtime.advisory import advise
from fogsight.runtime.errors import FogsightError
from fogsight.runtime.pipeline import FrameRecord, FrameResult, advisory_fields
from fogsight.runtime.visibility import FrameVisibility, VisibilityTracker

from ..runtime.loop_helpers import SMALL

W, H = SMALL.width, SMALL.height


def record_of(advisory, status="ok", reason=None, frame=0) -> FrameRecord:
    return FrameRecord(
        frame=frame,
        t=0.0,
        status=status,
        reason=reason,
        fog=advisory.speed_ms is not None,
        **advisory_fields(advisory),
        horizon_row=None,
        inflection_row=None,
        k=None,
        consensus=None,
        fade=None,
        latency_ms=1.0,
        dropped=0,
    )


def tracked_state(v_h=40.0, v_i=70.0, band=(70, 90), band_top=60):
    estimate = FrameVisibility(
        v_h=v_h,
        vp_score=6.0,
        vanishing_point=(80.0, v_h),
        vp_found=True,
        band=band,
        band_top=band_top,
        valid=True,
        fog=True,
        v_i=v_i,
        fit_error=1.0,
        road=70.0,
        airlight=230.0,
        k_per_m=None,
        d_vis_m=None,
    )
    return VisibilityTracker(lambda e: e, SMALL).integrate(estimate)


@pytest.mark.parametrize(
    ("speed_ms", "kmh"),
    [(0.0, 0), (1.0, 0), (13.9, 50), (13.88, 45), (8.3333, 25), (27.78, 100), (100 / 3.6, 100)],
)
def test_the_display_speed_is_rounded_down_to_a_sign_step(speed_ms, kmh):
    assert display_speed_kmh(speed_ms) == kmh


def test_advisory_texts():
    dense = advise(60.0)
    assert advisory_text(record_of(dense)) == (
        f"dense fog | visibility 60 m | max {display_speed_kmh(dense.speed_ms)} km/h"
    )
    assert advisory_text(record_of(advise(40.0))).startswith("very dense fog | visibility 40 m | max ")
    assert advisory_text(record_of(advise(None))) == "no fog | no fog speed limit"
    assert advisory_text(record_of(advise(2000.0))) == "no fog | visibility 2000 m | no fog speed limit"
    bound = advise(600.0, resolvable_m=510.0)  # fog beyond what the camera resolves
    assert advisory_text(record_of(bound)) == "no fog | visibility > 510 m | no fog speed limit"
    clear = advise(None, resolvable_m=510.0)  # no fog detected
    assert advisory_text(record_of(clear)) == "no fog | visibility > 510 m | no fog speed limit"
    unknown = advise(None, resolvable_m=510.0, measured=False)  # nothing measured
    assert advisory_text(record_of(unknown)) == "no estimate | no speed advice"
    for advisory in (dense, advise(None), bound, unknown):
        assert advisory_text(record_of(advisory)).isascii()  # the video font has no other glyphs


def count(view: np.ndarray, colour, tolerance: int = 60) -> int:
    """Pixels of about that colour (the lines and the text are anti-aliased)."""
    return int((np.abs(view.astype(int) - np.asarray(colour)).max(axis=2) <= tolerance).sum())


def test_a_good_frame_gets_the_lines_and_the_advisory():
    frame = np.full((H, W, 3), 90, np.uint8)
    tracked = tracked_state()
    result = FrameResult(record_of(advise(60.0)), frame, tracked, advise(60.0))
    view = draw_overlay(result, (W, H))
    assert view.shape == (H, W, 3) and view.dtype == np.uint8
    horizon, inflection = round(tracked.horizon_row), round(tracked.inflection_row)
    assert count(view[horizon - 1 : horizon + 2], BLUE) > W // 2  # the horizon, across the frame
    assert count(view[inflection - 1 : inflection + 2], PINK) > W // 2
    assert count(view[horizon + 3 : inflection - 3, :60], BLUE) == 0  # nothing between them, left of the band
    assert count(view[tracked.frame.band_top :, 70:71], BLUE) > (H - tracked.frame.band_top) // 2
    assert count(view[:35, :], GREEN) > 20  # the advisory text at the top
    profile = np.full(H, np.nan)
    profile[60:] = np.linspace(0, 255, H - 60)
    curved = draw_overlay(result, (W, H), profile=profile)
    assert count(curved, (255, 255, 255)) > 20  # the band's profile curve in white


def test_no_estimate_says_why_at_the_bottom():
    frame = np.full((H, W, 3), 90, np.uint8)
    record = record_of(advise(None), status="no_estimate", reason="no inflection point")
    view = draw_overlay(FrameResult(record, frame, None, advise(None)), (W, H))
    assert count(view[H - 25 :], YELLOW) > 10 and count(view[: H - 25], YELLOW) == 0


def test_a_bad_frame_is_a_dark_screen_with_the_reason():
    record = record_of(advise(None), status="bad_frame", reason="empty file", frame=7)
    view = draw_overlay(FrameResult(record, None, None, advise(None)), (W, H))
    assert view.shape == (H, W, 3)
    assert count(view, YELLOW) > 20  # "bad frame 7: empty file"
    assert np.median(view) == 24
    doubled = draw_overlay(FrameResult(record, None, None, advise(None)), (W, H), dehazing=True)
    assert doubled.shape == (H, 2 * W, 3) and not doubled[:, W:].any()


def test_with_dehazing_the_restored_view_is_to_the_right():
    frame = np.full((H, W, 3), 90, np.uint8)
    restored = np.zeros((H, W, 3), np.uint8)
    restored[..., 0] = 200  # red (RGB)
    result = FrameResult(record_of(advise(60.0)), frame, None, advise(60.0), restored)
    view = draw_overlay(result, (W, H), dehazing=True)
    assert view.shape == (H, 2 * W, 3)
    assert tuple(view[H - 1, W + W // 2]) == (0, 0, 200)  # BGR in the video
    assert count(view[:35, W:], GREEN) > 10  # "dehazed"


def test_a_view_restored_at_a_smaller_screen_size_fills_its_half():
    frame = np.full((H, W, 3), 90, np.uint8)
    restored = np.zeros((H // 2, W // 2, 3), np.uint8)
    restored[..., 2] = 200  # blue (RGB)
    result = FrameResult(record_of(advise(60.0)), frame, None, advise(60.0), restored)
    view = draw_overlay(result, (W, H), dehazing=True)
    assert view.shape == (H, 2 * W, 3)
    assert tuple(view[H - 1, 2 * W - 1]) == (200, 0, 0)


def test_the_lines_outside_the_frame_are_left_out():
    frame = np.full((H, W, 3), 90, np.uint8)
    tracked = SimpleNamespace(
        horizon_row=-5.0, inflection_row=500.0, frame=SimpleNamespace(band=(10, 10), band_top=H - 1)
    )
    view = draw_overlay(FrameResult(record_of(advise(None)), frame, tracked, advise(None)), (W, H))
    assert count(view, BLUE) == 0 and count(view, PINK) == 0


def test_the_video_sink_writes_every_view_at_its_size(tmp_path):
    path = tmp_path / "v.mp4"
    sink = VideoSink(path, 10.0, (W, H))
    for i in range(3):
        sink.write(np.full((H, W, 3), 60 * i, np.uint8))
    sink.write(np.zeros((2 * H, 2 * W, 3), np.uint8))  # another size: resized
    sink.close()
    assert sink.frames == 4
    capture = cv2.VideoCapture(str(path))
    assert int(capture.get(cv2.CAP_PROP_FRAME_COUNT)) == 4
    assert (int(capture.get(cv2.CAP_PROP_FRAME_WIDTH)), int(capture.get(cv2.CAP_PROP_FRAME_HEIGHT))) == (W, H)
    assert capture.get(cv2.CAP_PROP_FPS) == pytest.approx(10.0)


def test_the_video_sink_in_a_missing_folder(tmp_path):
    with pytest.raises(FogsightError, match="does not exist"):
        VideoSink(tmp_path / "no" / "v.mp4", 25.0, (W, H))
