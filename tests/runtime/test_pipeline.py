"""FogPipeline: one typed record per frame, whatever the frame; the advisory hold; dehazing and FADE."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

from fogsight.mobile_stub.synth import SynthDrive
from fogsight.runtime.advisory import FogCategory, advise, resolvable_visibility_m
from fogsight.runtime.camera import Camera
from fogsight.runtime.dehaze import Dehazer
from fogsight.runtime.errors import FogsightError
from fogsight.runtime.fade import FogDensity
from fogsight.runtime.pipeline import FogPipeline, FrameRecord
from fogsight.runtime.view_guard import keep_road_bright, road_region

from ..fake_clock import FakeClock
from .loop_helpers import RECORD_KEYS, SMALL, synth_frames


def pipeline(model, **options) -> FogPipeline:
    """The pipeline that shows each frame's estimate at once (no confirmation), unless told otherwise."""
    return FogPipeline(SMALL, model, threads=1, **{"confirm_s": 0.0, "min_valid": 1, **options})


@pytest.fixture(scope="module")
def dense() -> list[np.ndarray]:
    return synth_frames(4, k=0.06)  # visibility 50 m: dense fog, well within what 160×120 resolves


def as_json(record: FrameRecord) -> dict:
    def refuse(name):
        raise AssertionError(f"{name} in a record")

    return json.loads(json.dumps(record.to_dict()), parse_constant=refuse)


def test_foggy_frames_give_ok_records_with_every_field(visibility_model, dense):
    app = pipeline(visibility_model)
    results = [app.process(i, i / 25, frame) for i, frame in enumerate(dense)]
    for i, result in enumerate(results):
        record = as_json(result.record)
        assert set(record) == RECORD_KEYS
        assert record["frame"] == i and record["t"] == pytest.approx(i / 25)
        assert record["status"] == "ok" and record["reason"] is None and record["note"] is None
        assert record["fog"] is True
        assert record["category"] in ("dense", "very_dense")
        assert 35 < record["visibility_m"] < 70  # the truth is 50 m
        assert record["visibility_at_least_m"] is None
        assert record["speed_kmh"] == pytest.approx(record["speed_ms"] * 3.6, abs=1e-3)
        assert record["braking_distance_m"] < record["visibility_m"]
        # v / (g f): twice the braking distance over the speed (Table 3's column is half of this)
        # (the records round to 4 decimals)
        assert record["braking_time_s"] == pytest.approx(record["speed_ms"] / (9.8 * 0.35), abs=1e-4)
        assert record["braking_time_s"] == pytest.approx(
            2 * record["braking_distance_m"] / record["speed_ms"], rel=1e-4
        )
        # k is the tracked one; the visibility shown is held while it moves by less than 5 %.
        assert record["k"] == pytest.approx(3 / record["visibility_m"], rel=0.05)
        assert 0 < record["horizon_row"] < record["inflection_row"] < SMALL.height
        assert record["fade"] is None  # no dehazing
        assert record["latency_ms"] >= 0 and record["dropped"] == 0
        assert result.frame.shape == (SMALL.height, SMALL.width, 3) and result.dehazed is None
        assert result.advisory.speed_ms == pytest.approx(record["speed_ms"], abs=1e-4)


def test_clear_weather_has_no_fog_and_no_speed_limit(visibility_model):
    app = pipeline(visibility_model)
    for i, frame in enumerate(synth_frames(3, k=0.0)):
        record = app.process(i, i / 25, frame).record
    assert record.status in ("ok", "no_estimate")
    assert record.speed_ms is None and record.speed_kmh is None and record.braking_distance_m is None
    assert record.visibility_m is None
    assert record.visibility_at_least_m == pytest.approx(resolvable_visibility_m(SMALL, record.horizon_row))


def test_bad_frames_get_a_record_with_the_reason_and_the_held_advisory(visibility_model, dense):
    app = pipeline(visibility_model)
    good = app.process(0, 0.0, dense[0])
    frames = [
        (None, "empty file"),  # the source could not decode it
        (np.zeros((0, 0, 3), np.uint8), None),
        (np.full((1, 1, 3), 90, np.uint8), None),
        (np.zeros((SMALL.height, SMALL.width, 3), np.uint8), None),
        (np.full((SMALL.height, SMALL.width, 3), 255, np.uint8), None),
        (np.ones((SMALL.height, SMALL.width, 3), np.int64), None),
    ]
    expected = ["empty file", "empty frame", "1×1 px", "blank frame: all black", "all white", "int64"]
    for i, ((image, error), needle) in enumerate(zip(frames, expected, strict=True), start=1):
        result = app.process(i, i / 25, image, error)
        record = result.record
        assert record.status == "bad_frame" and needle in record.reason and "\n" not in record.reason
        assert record.frame == i and record.t == pytest.approx(i / 25)
        assert result.frame is None and result.dehazed is None
        # Nothing is updated: the advisory and the tracked rows of the last good frame repeat.
        for key in ("category", "visibility_m", "speed_ms", "horizon_row", "inflection_row", "k", "fog"):
            assert getattr(record, key) == getattr(good.record, key), key
        assert set(as_json(record)) == RECORD_KEYS
    assert app.tracker.frames == 1
    after = app.process(9, 9 / 25, dense[1])
    assert after.record.status == "ok"  # the loop goes on


def test_a_bad_first_frame_has_no_estimate_yet(visibility_model):
    record = pipeline(visibility_model).process(0, 0.0, None, "not a readable image").record
    assert record.status == "bad_frame" and record.reason == "not a readable image"
    assert record.fog is False
    assert record.category == advise(None, measured=False).category.value == "unknown"
    for key in ("visibility_m", "speed_ms", "speed_kmh", "horizon_row", "inflection_row", "k", "consensus"):
        assert getattr(record, key) is None, key


def test_frames_of_other_kinds_and_sizes_are_converted_and_noted(visibility_model, dense):
    app = pipeline(visibility_model)
    frame = dense[0]
    big = np.repeat(np.repeat(frame, 2, axis=0), 2, axis=1)
    eight_k = np.zeros((4320, 7680, 3), np.uint8)
    eight_k[:, 960:6720] = np.repeat(np.repeat(frame, 36, axis=0), 36, axis=1)  # 16:9 around 4:3
    cases = [
        (frame[:, :, 1], "grey frame used as RGB"),
        (np.dstack([frame, np.full(frame.shape[:2], 255, np.uint8)]), "alpha channel dropped"),
        (frame.astype(np.uint16) * 257, "16-bit levels scaled to 8 bit"),
        (big, "resized from 320×240 to the camera's 160×120"),
        (eight_k, "resized from 7680×4320 to the camera's 160×120 (another aspect ratio"),
    ]
    for i, (image, note) in enumerate(cases):
        result = app.process(i, i / 25, image)
        assert result.record.status != "bad_frame", result.record.reason
        assert result.record.note.startswith(note)
        assert result.frame.shape == (SMALL.height, SMALL.width, 3)
    resized = app.process(9, 9 / 25, big).record
    assert resized.status == "ok" and resized.fog  # the resized frame is still measured


def test_a_failing_graph_is_a_bad_frame_not_the_end(visibility_model, dense, monkeypatch):
    app = pipeline(visibility_model)
    run = app.estimator.run

    def flaky(frame):
        if flaky.calls == 0:
            flaky.calls += 1
            raise RuntimeError("onnxruntime exploded\nsecond line")
        return run(frame)

    flaky.calls = 0
    monkeypatch.setattr(app.estimator, "run", flaky)
    failed = app.process(0, 0.0, dense[0]).record
    assert failed.status == "bad_frame"
    assert failed.reason == "the visibility graph failed: onnxruntime exploded"
    assert app.process(1, 0.04, dense[1]).record.status == "ok"


def test_a_frame_without_a_road_is_no_estimate_with_the_step(visibility_model, dense):
    app = pipeline(visibility_model)
    app.process(0, 0.0, dense[0])
    rng = np.random.default_rng(1)
    noise = rng.integers(0, 256, (SMALL.height, SMALL.width, 3), dtype=np.uint8)
    record = app.process(1, 0.04, noise).record
    assert record.status == "no_estimate"
    assert record.reason in (
        "no road band crosses the region grown from the road",
        "no inflection point in the road band's profile",
    )
    assert record.category in ("dense", "very_dense")  # the tracked values hold


def test_latency_counts_from_the_arrival_on_the_clock_and_dropped_is_passed_on(
    visibility_model, dense, monkeypatch
):
    clock = FakeClock(start=10.0)
    app = pipeline(visibility_model, clock=clock)
    record = app.process(3, 0.12, dense[0], dropped=2, arrived=clock.now() - 0.2).record
    assert record.latency_ms == pytest.approx(200.0) and record.dropped == 2  # the clock stood still
    run = app.estimator.run

    def slow(frame):  # the graph takes 15 ms of the clock
        clock.sleep(0.015)
        return run(frame)

    monkeypatch.setattr(app.estimator, "run", slow)
    assert app.process(4, 0.16, dense[1]).record.latency_ms == pytest.approx(15.0)  # arrived: now
    assert app.process(5, 0.2, None, "x", dropped=5).record.dropped == 5


def test_a_lower_speed_applies_at_once_a_higher_one_after_the_hold(visibility_model):
    # Dense fog (k = 0.08, 37.5 m) for 1 s, then lighter (k = 0.04, 75 m), frames every 0.2 s.
    ks = [0.08] * 5 + [0.04] * 15
    drive = SynthDrive(SMALL, 0.0, len(ks), fps=5.0, k_schedule=ks, seed=2)
    app = pipeline(visibility_model, fps=5.0, hold_s=1.0)
    shown, measured, times, classes, measured_classes = [], [], [], [], []
    for i, rgb, truth in drive:
        result = app.process(i, truth["time_s"], rgb)
        assert result.record.status == "ok"
        times.append(truth["time_s"])
        shown.append(result.record.speed_ms)
        classes.append(result.record.category)
        measured.append(result.tracked.advisory.speed_ms)
        measured_classes.append(result.tracked.advisory.category.value)
    assert shown[0] == measured[0]
    for i in range(len(ks)):
        # Never above what the last hold_s of frames measured but by the hold's margin (a frame within
        # it of the shown reference speed is shown with its own figures; that reference is within it of
        # the lowest frame): a higher speed only once it has held.
        window = [m for m, t in zip(measured, times, strict=True) if times[i] - 1.0 <= t <= times[i]]
        assert shown[i] <= min(window) * (1 + app.hold.margin) ** 2 + 1e-9
        if i and measured[i] < shown[i - 1]:
            assert shown[i] == measured[i]  # lower: at once
    assert classes[:5] == ["very_dense"] * 5 and classes[-1] == "dense"
    measured_dense = times[measured_classes.index("dense")]
    shown_dense = times[classes.index("dense")]
    assert shown_dense >= measured_dense + 1.0 - 1e-9  # the lighter class waited for hold_s
    assert shown_dense <= measured_dense + 1.0 + 0.2 + 1e-9  # and no longer than a frame more
    assert all(c == "dense" for c in classes[classes.index("dense") :])  # no flicker back
    assert max(shown) > 1.5 * min(shown)


def test_with_dehazing_each_frame_is_restored_and_fade_measured_every_n(
    visibility_model, dehaze_model, fade_model, dense
):
    app = pipeline(visibility_model, dehaze_model=dehaze_model, fade_model=fade_model, fade_every=2)
    app.warm_up(runs=1)
    assert app.providers == ["CPUExecutionProvider"]
    fades = []
    for i, frame in enumerate(dense[:3]):
        result = app.process(i, i / 25, frame)
        assert result.dehazed.shape == frame.shape and result.dehazed.dtype == np.uint8
        assert not np.array_equal(result.dehazed, frame)
        fades.append(result.record.fade)
    assert fades[1] is None
    assert fades[0] > 0 and fades[2] > 0 and math.isfinite(fades[0])
    bad = app.process(3, 0.12, None, "empty file")
    assert bad.dehazed is None and bad.record.fade is None


def test_a_smaller_screen_gets_the_view_restored_at_its_size(
    visibility_model, dehaze_model, fade_model, dense
):
    # 160×120 camera, a 100×100 screen: the view is the frame scaled by 0.625 (aspect kept) and restored
    # at 100×75, the road guard on the band in the view's pixels, FADE of that view.
    app = pipeline(visibility_model, dehaze_model=dehaze_model, fade_model=fade_model, view_size=(100, 100))
    result = app.process(0, 0.0, dense[0])
    small = cv2.resize(dense[0], (100, 75), interpolation=cv2.INTER_AREA)
    band = tuple(round(u * 0.625) for u in result.tracked.frame.band)
    region = road_region(75, 100, band, round(result.tracked.frame.band_top * 0.625))
    expected, _ = keep_road_bright(small, Dehazer(dehaze_model, 1)(small).restored, region)
    assert result.dehazed.shape == (75, 100, 3)
    np.testing.assert_array_equal(result.dehazed, expected)
    assert result.record.fade == FogDensity(fade_model, 1)(expected)
    # A screen larger than the camera: the camera's size, nothing enlarged.
    larger = pipeline(visibility_model, dehaze_model=dehaze_model, view_size=(640, 480))
    assert larger.process(0, 0.0, dense[0]).dehazed.shape == dense[0].shape


def test_a_view_too_small_for_the_dehazing_graph_is_refused(visibility_model, dehaze_model):
    with pytest.raises(FogsightError, match=r"the dehazed view is 20×15 px.*a larger view size"):
        pipeline(visibility_model, dehaze_model=dehaze_model, view_size=(20, 20))
    with pytest.raises(FogsightError, match="view size must be positive"):
        pipeline(visibility_model, dehaze_model=dehaze_model, view_size=(0, 20))


def test_bad_settings_are_refused(visibility_model):
    with pytest.raises(FogsightError, match="fade_every"):
        pipeline(visibility_model, fade_every=0)


@pytest.mark.parametrize(
    ("camera", "needle"),
    [
        (Camera(8, 6, 10.0, 4.0, 3.0, 1.35, 4.0), "8×6 px"),
        (Camera(100_000, 100_000, 1e5, 5e4, 5e4, 1.35, 4.0), "100000×100000 px"),
    ],
)
def test_a_camera_the_graph_cannot_take_is_refused_at_once(visibility_model, camera, needle):
    with pytest.raises(FogsightError, match=needle):
        FogPipeline(camera, visibility_model, threads=1)


def test_records_hold_no_nan(visibility_model, dense):
    record = pipeline(visibility_model).process(0, 0.0, dense[0]).record
    record.k, record.horizon_row, record.fade = math.nan, math.inf, np.float32("nan")
    data = as_json(record)
    assert data["k"] is None and data["horizon_row"] is None and data["fade"] is None
    assert FogCategory(data["category"])


# -- what the driver is told: confirmation, "no fog", not daylight ----------------------------------


def test_fog_onset_is_shown_only_after_half_a_second_of_consistent_frames(visibility_model):
    frames = synth_frames(20, k=0.06)
    app = FogPipeline(SMALL, visibility_model, threads=1)  # the defaults: 0.5 s, 3 valid frames
    records = [app.process(i, i / 25, frame).record for i, frame in enumerate(frames)]
    assert all(r.status == "ok" for r in records)
    shown = [r.category for r in records]
    # The tracked estimate exists from the 3rd frame (t = 0.08 s); the hold confirms it once it has
    # seen 0.5 s of frames and more than half of the last 0.5 s (11 of its 13 frames) measured fog.
    first = next(i for i, r in enumerate(records) if r.fog)
    assert first == 2
    assert shown[:13] == ["unknown"] * 13  # t = 0.52 s: the first frame after 0.5 s
    assert set(shown[13:]) <= {"dense", "very_dense"} and shown[-1] in ("dense", "very_dense")


def test_one_foggy_frame_in_a_clear_drive_never_sets_the_advisory(visibility_model):
    clear = synth_frames(40, k=0.0)
    frames = clear[:10] + synth_frames(1, k=0.06) + clear[10:]
    app = FogPipeline(SMALL, visibility_model, threads=1)
    records = [app.process(i, i / 25, frame).record for i, frame in enumerate(frames)]
    # "unknown" until 3 frames said "no fog" and 0.5 s confirmed it; never a fog class.
    assert [r.category for r in records] == ["unknown"] * 13 + ["none"] * (len(records) - 13)
    assert all(r.speed_ms is None for r in records)
    assert all(r.visibility_at_least_m is not None for r in records[13:])  # how far the camera sees


def test_a_clear_drive_says_no_fog_with_how_far_the_camera_resolves(visibility_model):
    app = pipeline(visibility_model)
    records = [app.process(i, i / 25, frame).record for i, frame in enumerate(synth_frames(20, k=0.0))]
    for record in records[15:]:  # after 3 frames' evidence and 0.5 s of confirmation
        assert record.category == "none" and record.speed_ms is None
        resolvable = resolvable_visibility_m(SMALL, record.horizon_row)
        assert record.visibility_m is None and record.visibility_at_least_m == pytest.approx(resolvable)


@pytest.mark.parametrize(
    ("make", "needle"),
    [
        (lambda f: (f // 8).astype(np.uint8), "too dark"),
        (lambda f: np.clip(f.astype(np.int32) + 140, 0, 255).astype(np.uint8), "overexposed"),
        (lambda f: np.vstack([np.full_like(f[:60], 255), (f[60:] // 4).astype(np.uint8)]), "backlit"),
        (lambda f: (110 + (f[..., :1] % 2)).astype(np.uint8).repeat(3, axis=2), "covered lens"),
    ],
)
def test_a_frame_that_is_not_daylight_is_no_estimate_with_the_reason(visibility_model, dense, make, needle):
    app = pipeline(visibility_model)
    good = app.process(0, 0.0, dense[0]).record
    result = app.process(1, 0.04, make(dense[1]))
    record = result.record
    assert record.status == "no_estimate" and needle in record.reason, record.reason
    assert app.tracker.frames == 1  # not measured at all
    for key in ("category", "visibility_m", "speed_ms", "horizon_row", "inflection_row", "k"):
        assert getattr(record, key) == getattr(good, key), key  # the held advisory repeats
