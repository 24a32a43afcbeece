"""PhoneApp: every frame or the newest one, callbacks, the live status, the summary, Ctrl-C; JsonlSink,
StatusLine and the run's helpers. A fake pipeline works a set time per frame on a fake clock
(tests/fake_clock.py), so times, drops, latencies and rates are exact and nothing sleeps; the real
graphs run in tests/runtime/test_run_cli.py."""

from __future__ import annotations

import io
import itertools
import json

import numpy as np
import pytest

from fogsight.mobile_stub.app import (
    JsonlSink,
    PhoneApp,
    StatusLine,
    Summary,
    camera_for,
    parse_friction,
    parse_size,
    percentile,
)
from fogsight.runtime.advisory import advise
from fogsight.runtime.camera import DEFAULT_CAMERA, save_camera
from fogsight.runtime.errors import FogsightError
from fogsight.runtime.pipeline import FrameRecord, FrameResult, advisory_fields
from fogsight.runtime.sources import FrameSource, SourceFrame

from ..fake_clock import FakeClock
from ..runtime.loop_helpers import RECORD_KEYS, SMALL


class Frames(FrameSource):
    def __init__(self, count: int, fps: float = 25.0, fail_at: int | None = None, errors=()):
        super().__init__()
        self.name, self.fps, self.announced = "frames", fps, count
        self.count, self.fail_at, self.errors = count, fail_at, set(errors)
        self.closed = False

    def __iter__(self):
        for i in range(self.count):
            if i == self.fail_at:
                raise OSError("the decoder died\nwith details")
            error = "empty file" if i in self.errors else None
            image = None if error else np.full((2, 2, 3), 100, np.uint8)
            yield SourceFrame(i, i / self.fps, image, error)

    def close(self):
        self.closed = True


class FakePipeline:
    """FogPipeline's process(): ``work_s`` of work per frame on its fake clock; ``visibilities[i]`` the
    frame's fog."""

    def __init__(self, work_s: float = 0.0, visibilities=None, interrupt_at: int | None = None):
        self.work_s, self.visibilities, self.interrupt_at = work_s, visibilities, interrupt_at
        self.clock = FakeClock()
        self.calls = []

    def process(self, index, t_s, image, error=None, dropped=0, arrived=None):
        if self.interrupt_at is not None and index >= self.interrupt_at:  # (frames may be dropped)
            raise KeyboardInterrupt
        self.calls.append(index)
        self.clock.sleep(self.work_s)
        visibility = self.visibilities[index] if self.visibilities else 60.0
        shown = advise(visibility)
        status = "bad_frame" if error else "ok"
        record = FrameRecord(
            frame=index,
            t=t_s,
            status=status,
            reason=error,
            fog=visibility is not None,
            **advisory_fields(shown),
            horizon_row=200.0,
            inflection_row=None,
            k=None,
            consensus=None,
            fade=None,
            latency_ms=(self.clock.now() - arrived) * 1e3,
            dropped=dropped,
        )
        return FrameResult(record, None, None, shown)


def test_every_frame_mode_processes_every_frame_in_order_with_the_callbacks():
    events = []
    pipeline = FakePipeline(work_s=0.01)
    app = PhoneApp(
        pipeline,
        on_start=lambda a: events.append(("start", a)),
        on_frame=lambda r: events.append(("frame", r.record.frame)),
        on_advisory=lambda r: events.append(("advisory", r.record.frame)),
        on_stop=lambda s: events.append(("stop", s)),
    )
    source = Frames(5, errors={2})
    summary = app.run(source)
    assert events[0] == ("start", app)
    assert [e for e in events if e[0] == "frame"] == [("frame", i) for i in range(5)]
    assert events[-1] == ("stop", summary)
    assert [e for e in events if e[0] == "advisory"] == [("advisory", 0)]  # shown once, unchanged after
    assert pipeline.calls == [0, 1, 2, 3, 4]
    assert summary.frames_in == summary.processed == 5 and summary.dropped == 0
    assert summary.statuses == {"ok": 4, "no_estimate": 0, "bad_frame": 1}
    assert not summary.interrupted and source.closed
    # Each frame arrives when the last one is done: 10 ms of latency each, 5 frames in 50 ms.
    assert summary.p50_latency_ms == pytest.approx(10.0) and summary.p95_latency_ms == pytest.approx(10.0)
    assert summary.wall_s == pytest.approx(0.05) and summary.fps == pytest.approx(100.0)


def test_max_frames_stops_after_that_many_frames_read():
    source = Frames(50)
    summary = PhoneApp(FakePipeline()).run(source, max_frames=3)
    assert summary.frames_in == summary.processed == 3 and source.closed


def test_on_advisory_fires_when_the_class_or_the_displayed_speed_changes():
    # 60 m → the same class and km/h (61 m), a lower km/h in the same class (51 m), the same, clear.
    visibilities = [60.0, 61.0, 51.0, 51.0, None, None]
    kmh = [advise(v).speed_kmh for v in visibilities[:3]]
    assert int(kmh[0] // 5) == int(kmh[1] // 5) != int(kmh[2] // 5)
    assert advise(51.0).category == advise(60.0).category
    changes = []
    app = PhoneApp(
        FakePipeline(visibilities=visibilities), on_advisory=lambda r: changes.append(r.record.frame)
    )
    app.run(Frames(len(visibilities)))
    assert changes == [0, 2, 4]


def test_a_source_failing_mid_stream_keeps_what_was_read_and_says_so():
    source = Frames(10, fail_at=4)
    summary = PhoneApp(FakePipeline()).run(source)
    assert summary.frames_in == summary.processed == 4
    assert source.notes == ["frames: reading stopped: the decoder died"]


@pytest.mark.parametrize("realtime", [False, True])
def test_ctrl_c_ends_cleanly_with_the_summary(realtime):
    stops = []
    pipeline = FakePipeline(interrupt_at=3)
    app = PhoneApp(pipeline, on_stop=stops.append)
    source = Frames(20, fps=50.0)
    summary = app.run(source, realtime=realtime)
    assert summary.interrupted and stops == [summary]
    assert summary.processed == len(pipeline.calls) == sum(summary.statuses.values())
    assert summary.frames_in == summary.processed + summary.dropped
    assert max(pipeline.calls, default=0) < 3 and summary.frames_in <= 20
    assert summary.line().endswith("(stopped by Ctrl-C)")


def test_ctrl_c_in_a_callback_ends_cleanly_too():
    def on_frame(result):
        if result.record.frame == 1:
            raise KeyboardInterrupt

    summary = PhoneApp(FakePipeline(), on_frame=on_frame).run(Frames(10))
    assert summary.interrupted and summary.processed == 2
    assert summary.frames_in == summary.processed + summary.dropped


def test_realtime_drops_what_it_cannot_keep_up_with_and_the_counts_add_up():
    records = []
    pipeline = FakePipeline(work_s=0.037)  # 37 ms of work for frames 10 ms apart
    app = PhoneApp(pipeline, on_frame=lambda r: records.append(r.record))
    summary = app.run(Frames(30, fps=100.0), realtime=True)
    # Taken at 0, 37, 74, ... ms: each time the newest frame, the one due last (frame i at i × 10 ms).
    newest = [0, 3, 7, 11, 14, 18, 22, 25, 29]
    assert [r.frame for r in records] == newest
    assert summary.frames_in == 30 == summary.processed + summary.dropped
    assert summary.processed == len(newest) and summary.dropped == 30 - len(newest)
    assert [r.dropped for r in records] == [0] + [b - a - 1 for a, b in itertools.pairwise(newest)]
    # Latency: from the frame's arrival (its due time) to the end of its work.
    latencies = [(0.037 * (n + 1) - i / 100) * 1e3 for n, i in enumerate(newest)]
    assert [r.latency_ms for r in records] == pytest.approx(latencies)
    assert summary.p50_latency_ms == pytest.approx(percentile(latencies, 50))


def test_realtime_that_keeps_up_drops_nothing():
    pipeline = FakePipeline()
    summary = PhoneApp(pipeline).run(Frames(5, fps=5.0), realtime=True)  # 200 ms between frames
    assert summary.frames_in == summary.processed == 5 and summary.dropped == 0
    assert pipeline.calls == [0, 1, 2, 3, 4]
    assert summary.wall_s == pytest.approx(0.8)  # on the camera's clock: frame 4 is due at 0.8 s
    assert summary.fps == pytest.approx(5 / 0.8) and summary.p95_latency_ms == 0.0


def test_realtime_honours_max_frames_and_a_failing_source():
    summary = PhoneApp(FakePipeline()).run(Frames(100, fps=100.0), realtime=True, max_frames=7)
    assert summary.frames_in == 7 == summary.processed + summary.dropped
    source = Frames(10, fps=100.0, fail_at=3)
    summary = PhoneApp(FakePipeline()).run(source, realtime=True)
    assert summary.frames_in == 3 == summary.processed + summary.dropped
    assert source.notes == ["frames: reading stopped: the decoder died"]


def test_without_realtime_a_slow_pipeline_still_gets_every_frame():
    pipeline = FakePipeline(work_s=0.02)
    summary = PhoneApp(pipeline).run(Frames(8, fps=1000.0))
    assert pipeline.calls == list(range(8)) and summary.dropped == 0
    assert summary.wall_s == pytest.approx(8 * 0.02)  # 20 times the source's frame time


def test_the_live_status_is_one_line():
    app = PhoneApp(FakePipeline(work_s=0.005))
    assert app.live_status() == "waiting for frames"
    app.run(Frames(6))
    status = app.live_status()
    assert "\n" not in status
    assert status.startswith("dense fog | visibility 60 m | max ")
    # Records at 5, 10, ... 30 ms: 5 intervals in 25 ms; each frame 5 ms from arrival to record.
    assert status.endswith(" | 200.0 fps | p95 5 ms | dropped 0")


def test_the_summary_line():
    summary = Summary(10, 7, 3, {"ok": 5, "no_estimate": 1, "bad_frame": 1}, 31.25, 48.0, 12.5, 0.56, False)
    assert summary.line() == (
        "frames in 10, processed 7 (5 ok, 1 no estimate, 1 bad frame), dropped 3; "
        "latency p50 31.2 ms, p95 48.0 ms; 12.5 fps over 0.6 s"
    )
    empty = PhoneApp(FakePipeline()).run(Frames(0))
    assert empty.frames_in == 0 and empty.p50_latency_ms is None and "no latency" in empty.line()


def test_percentile_interpolates():
    assert percentile([], 50) is None
    assert percentile([7.0], 95) == 7.0
    assert percentile([4, 1, 3, 2], 50) == 2.5
    assert percentile(range(101), 95) == 95.0
    assert percentile([0, 10], 95) == pytest.approx(9.5)


class Terminal(io.StringIO):
    def isatty(self):
        return True


def test_the_status_line_rewrites_itself_on_a_terminal_only():
    piped = io.StringIO()
    line = StatusLine(piped)
    line.show("text", force=True)
    line.clear()
    assert piped.getvalue() == ""
    terminal = Terminal()
    clock = FakeClock()
    line = StatusLine(terminal, every_s=0.25, clock=clock)
    line.show("first")
    clock.sleep(0.2)
    line.show("second")  # within every_s of the last one shown: not shown
    clock.sleep(0.1)
    line.show("third")  # more than every_s after it: shown
    line.show("x" * 300, force=True)
    line.clear()
    shown = ["first", "third", "x" * 200]
    assert terminal.getvalue() == "".join("\r\033[K" + text for text in shown) + "\r\033[K"


def test_jsonl_sink_writes_one_object_per_line(tmp_path):
    sink = JsonlSink(tmp_path / "r.jsonl")
    pipeline = FakePipeline()
    results = [pipeline.process(i, i / 25, None, "empty file", 0, pipeline.clock.now()) for i in range(3)]
    results[1].record.k = float("nan")
    for result in results:
        sink.write(result)
    sink.close()
    lines = (tmp_path / "r.jsonl").read_text().splitlines()
    assert sink.records == 3 == len(lines)

    def refuse(name):
        raise AssertionError(name)

    records = [json.loads(line, parse_constant=refuse) for line in lines]
    assert [r["frame"] for r in records] == [0, 1, 2] and records[1]["k"] is None
    assert set(records[0]) == RECORD_KEYS and records[0]["status"] == "bad_frame"


def test_jsonl_sink_in_a_missing_folder(tmp_path):
    with pytest.raises(FogsightError, match="cannot write the records"):
        JsonlSink(tmp_path / "no" / "r.jsonl")


def test_parse_size():
    assert parse_size("320x240") == (320, 240) and parse_size("640X360") == (640, 360)
    for text in ("320", "axb", "0x240", "-3x4"):
        with pytest.raises(FogsightError, match="--view-size"):
            parse_size(text)
    with pytest.raises(FogsightError, match=r"--size 16x16 is too small \(at least 32x32\)"):
        parse_size("16x16", "--size", 32)


def test_parse_friction():
    assert parse_friction("wet") == "wet" and parse_friction("dry") == "dry"
    assert parse_friction("0.5") == 0.5
    for text in ("icy", "0", "-0.3", "2", "nan", "inf"):
        with pytest.raises(FogsightError, match="--friction"):
            parse_friction(text)


def test_camera_for(tmp_path, capsys):
    folder = tmp_path / "drive"
    folder.mkdir()
    with pytest.raises(FogsightError, match=r"--camera camera\.toml"):
        camera_for(str(folder), None)
    save_camera(SMALL, folder / "camera.toml")
    assert camera_for(str(folder), None) == SMALL
    assert "camera: " in capsys.readouterr().err
    assert camera_for("synth:frames=3", None) == DEFAULT_CAMERA
    other = save_camera(DEFAULT_CAMERA, tmp_path / "other.toml")
    assert camera_for(str(folder), str(other)) == DEFAULT_CAMERA  # --camera wins
    with pytest.raises(FogsightError, match="camera file not found"):
        camera_for("synth", str(tmp_path / "nope.toml"))
