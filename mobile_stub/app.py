"""The simulated phone app: frames in, one record per frame out, advisories as they change.

`PhoneApp.run` takes frames from a source — every frame in order, or with ``realtime`` from a
`SimulatedCamera` that runs on its own clock, the app always taking the newest frame and counting the
ones it could not keep up with — runs `FogPipeline` on each, and calls back:

* ``on_start(app)`` once, before the first frame;
* ``on_frame(result)`` for every processed frame (a `FrameResult`, whatever its status);
* ``on_advisory(result)`` when what the driver sees changes: the fog class or the displayed speed;
* ``on_stop(summary)`` once at the end, also after Ctrl-C (the loop then ends at once, cleanly).

`run_app` is ``fogsight run``: JSON Lines records, the annotated video, the terminal's live status line
and the summary.
"""

from __future__ import annotations

import json
import math
import sys
from array import array
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TextIO

from fogsight.runtime.advisory import FRICTION
from fogsight.runtime.camera import DEFAULT_CAMERA, Camera, load_camera
from fogsight.runtime.clock import MONOTONIC, Clock
from fogsight.runtime.errors import FogsightError
from fogsight.runtime.models import pipeline_models
from fogsight.runtime.params import load_params
from fogsight.runtime.pipeline import FogPipeline, FrameResult
from fogsight.runtime.session import first_line
from fogsight.runtime.sources import FrameSource, SourceFrame

from .camera import SimulatedCamera
from .overlay import VideoSink, advisory_text, display_speed_kmh, draw_overlay
from .sources import open_source


@dataclass(frozen=True)
class Summary:
    """What a run did. ``frames_in`` frames were read; each was processed or dropped."""

    frames_in: int
    processed: int
    dropped: int
    statuses: dict[str, int]
    p50_latency_ms: float | None
    p95_latency_ms: float | None
    fps: float  # processed frames per second of wall time
    wall_s: float
    interrupted: bool

    def line(self) -> str:
        counts = ", ".join(f"{n} {status.replace('_', ' ')}" for status, n in self.statuses.items())
        latency = (
            f"latency p50 {self.p50_latency_ms:.1f} ms, p95 {self.p95_latency_ms:.1f} ms"
            if self.p50_latency_ms is not None
            else "no latency"
        )
        stopped = " (stopped by Ctrl-C)" if self.interrupted else ""
        return (
            f"frames in {self.frames_in}, processed {self.processed} ({counts}), dropped {self.dropped}; "
            f"{latency}; {self.fps:.1f} fps over {self.wall_s:.1f} s{stopped}"
        )


def percentile(values, q: float) -> float | None:
    """The q-th percentile (0..100) by linear interpolation; None for no values."""
    ordered = sorted(values)
    if not ordered:
        return None
    position = (len(ordered) - 1) * q / 100.0
    low = int(position)
    high = min(low + 1, len(ordered) - 1)
    return ordered[low] + (ordered[high] - ordered[low]) * (position - low)


class PhoneApp:
    """The app loop around one `FogPipeline` (see the module docstring for the callbacks). It runs on
    the pipeline's clock, so that arrival times, latencies and rates are read from one clock."""

    def __init__(
        self,
        pipeline: FogPipeline,
        *,
        on_start: Callable[[PhoneApp], None] | None = None,
        on_frame: Callable[[FrameResult], None] | None = None,
        on_advisory: Callable[[FrameResult], None] | None = None,
        on_stop: Callable[[Summary], None] | None = None,
    ):
        self.pipeline = pipeline
        self.clock: Clock = pipeline.clock
        self.on_start, self.on_frame = on_start, on_frame
        self.on_advisory, self.on_stop = on_advisory, on_stop
        self.latencies = array("d")  # every processed frame's latency, ms
        self.recent = deque(maxlen=100)  # (clock time, latency) of the last frames, for the live status
        self.statuses = {"ok": 0, "no_estimate": 0, "bad_frame": 0}
        self.frames_in = self.processed = self.dropped = 0
        self.last_record = None
        self._shown = None

    def run(self, source: FrameSource, realtime: bool = False, max_frames: int | None = None) -> Summary:
        """Process ``source`` to its end (or ``max_frames`` frames read, or Ctrl-C); the summary."""
        if self.on_start:
            self.on_start(self)
        started = self.clock.now()
        interrupted = False
        camera = SimulatedCamera(source, limit=max_frames, clock=self.clock) if realtime else None
        try:
            if camera is None:
                self._every_frame(source, max_frames)
            else:
                self._newest_frame(camera.start())
        except KeyboardInterrupt:
            interrupted = True
        finally:
            if camera is not None:
                camera.stop()
                self.frames_in = camera.delivered
                self.dropped = camera.delivered - self.processed
                if camera.error is not None:
                    source.notes.append(f"{source.name}: reading stopped: {first_line(camera.error)}")
            else:
                source.close()
                # A frame read but not processed (Ctrl-C during it) counts as dropped.
                self.dropped = self.frames_in - self.processed
        wall = self.clock.now() - started
        summary = Summary(
            self.frames_in,
            self.processed,
            self.dropped,
            dict(self.statuses),
            percentile(self.latencies, 50),
            percentile(self.latencies, 95),
            self.processed / wall if wall > 0 else 0.0,
            wall,
            interrupted,
        )
        if self.on_stop:
            self.on_stop(summary)
        return summary

    def _every_frame(self, source: FrameSource, max_frames: int | None) -> None:
        frames = iter(source)
        while max_frames is None or self.frames_in < max_frames:
            try:
                frame = next(frames)
            except StopIteration:
                return
            except Exception as error:  # a decoder failing mid-stream: what was read is kept
                source.notes.append(f"{source.name}: reading stopped: {first_line(error)}")
                return
            self.frames_in += 1
            self._process(frame, self.clock.now(), 0)

    def _newest_frame(self, camera: SimulatedCamera) -> None:
        while True:
            delivery = camera.take(timeout=0.25)  # a timeout keeps Ctrl-C responsive
            if delivery is None:
                if camera.ended:
                    return
                continue
            self._process(delivery.frame, delivery.arrived, delivery.dropped)

    def _process(self, frame: SourceFrame, arrived: float, dropped: int) -> None:
        result = self.pipeline.process(frame.index, frame.t_s, frame.image, frame.error, dropped, arrived)
        self.processed += 1
        self.dropped += dropped
        self.statuses[result.record.status] += 1
        self.last_record = result.record
        self.latencies.append(result.record.latency_ms)
        self.recent.append((self.clock.now(), result.record.latency_ms))
        if self.on_frame:
            self.on_frame(result)
        record = result.record
        shown = (record.category, None if record.speed_ms is None else display_speed_kmh(record.speed_ms))
        if shown != self._shown:
            self._shown = shown
            if self.on_advisory:
                self.on_advisory(result)

    def live_status(self) -> str:
        """Class, visibility, speed, fps and p95 latency over the last frames, one line."""
        if not self.recent:
            return "waiting for frames"
        times = [t for t, _ in self.recent]
        fps = (len(times) - 1) / (times[-1] - times[0]) if len(times) > 1 and times[-1] > times[0] else 0.0
        p95 = percentile([latency for _, latency in self.recent], 95)
        advisory = advisory_text(self.last_record)
        return f"{advisory} | {fps:.1f} fps | p95 {p95:.0f} ms | dropped {self.dropped}"


class StatusLine:
    """A one-line live status rewritten in place on a terminal (nothing when not a terminal)."""

    def __init__(self, stream: TextIO, every_s: float = 0.25, clock: Clock = MONOTONIC):
        self.stream = stream
        self.clock = clock
        self.live = stream.isatty()
        self.every_s = every_s
        self._last = -math.inf
        self._shown = False

    def show(self, text: str, force: bool = False) -> None:
        now = self.clock.now()
        if self.live and (force or now - self._last >= self.every_s):
            self.stream.write("\r\033[K" + text[:200])
            self.stream.flush()
            self._last, self._shown = now, True

    def clear(self) -> None:
        if self._shown:
            self.stream.write("\r\033[K")
            self.stream.flush()
            self._shown = False


class JsonlSink:
    """One JSON object per line per record."""

    def __init__(self, path: str | Path):
        path = Path(path)
        try:
            self._file = path.open("w", encoding="utf-8")
        except OSError as error:
            raise FogsightError(f"{path}: cannot write the records ({error.strerror or error})") from None
        self.records = 0

    def write(self, result: FrameResult) -> None:
        self._file.write(json.dumps(result.record.to_dict(), ensure_ascii=False) + "\n")
        self.records += 1

    def close(self) -> None:
        self._file.close()


def camera_for(source_spec: str, camera_path: str | None) -> Camera:
    """The camera of a run: --camera, else the camera.toml in an image folder, else (for a synthetic
    drive) the built-in camera."""
    if camera_path:
        return load_camera(camera_path)
    folder_camera = Path(source_spec) / "camera.toml"
    if Path(source_spec).is_dir() and folder_camera.is_file():
        print(f"camera: {folder_camera}", file=sys.stderr)
        return load_camera(folder_camera)
    if source_spec == "synth" or source_spec.startswith("synth:"):
        return DEFAULT_CAMERA
    raise FogsightError(f"{source_spec}: say which camera took it with --camera camera.toml")


def parse_friction(text: str) -> float | str:
    """--friction: "wet", "dry" or a coefficient in (0, 1.5]."""
    if text in FRICTION:
        return text
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not 0 < value <= 1.5:
        raise FogsightError(f"--friction must be wet, dry or a coefficient in (0, 1.5] (got {text!r})")
    return value


def parse_size(text: str, option: str = "--view-size", minimum: int = 1) -> tuple[int, int]:
    """A ``WxH`` option's (width, height), each at least ``minimum`` pixels."""
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise FogsightError(f"{option} must look like 640x480, got {text!r}") from None
    if min(width, height) < minimum:
        raise FogsightError(f"{option} {text} is too small (at least {minimum}x{minimum})")
    return width, height


def run_app(
    source_spec: str,
    *,
    camera_path: str | None = None,
    jsonl_path: str | None = None,
    video_path: str | None = None,
    dehaze: bool = False,
    params: str | None = None,
    threads: int = 2,
    realtime: bool = False,
    fps: float | None = None,
    max_frames: int | None = None,
    fade_every: int = 25,
    friction: str = "wet",
    model: str | None = None,
    dehaze_model: str | None = None,
    fade_model: str | None = None,
    view_size: str | None = None,
) -> int:
    """``fogsight run SOURCE ...``: the app loop on a source; 130 after Ctrl-C, 0 otherwise."""
    if threads < 1:
        raise FogsightError(f"--threads must be at least 1 (got {threads})")
    if fade_every < 0:
        raise FogsightError(f"--fade-every must be >= 0 (got {fade_every})")
    if max_frames is not None and max_frames < 1:
        raise FogsightError(f"--max-frames must be at least 1 (got {max_frames})")
    chosen = load_params(params) if params else None
    screen = parse_size(view_size) if view_size is not None else None
    # The source first: a missing or broken one is the error to report, whatever the camera.
    camera = load_camera(camera_path) if camera_path else None
    source = open_source(source_spec, camera, fps)
    try:
        camera = camera or camera_for(source_spec, None)
    except FogsightError:
        source.close()
        raise
    models = {
        f"{graph}_model": path
        for graph, path in pipeline_models(dehaze, fade_every, model, dehaze_model, fade_model).items()
    }
    pipeline = FogPipeline(
        camera,
        threads=threads,
        params=chosen,
        fade_every=max(1, fade_every),
        fps=source.fps,
        friction=parse_friction(friction),
        view_size=screen,
        **models,
    )
    pipeline.warm_up()
    print(
        f"{source.name}: {source.fps:g} fps, camera {camera.width}×{camera.height}; onnxruntime "
        f"{', '.join(pipeline.providers)}, {threads} thread(s) per session; "
        f"{'real-time camera clock' if realtime else 'every frame'}",
        file=sys.stderr,
    )
    jsonl = JsonlSink(jsonl_path) if jsonl_path else None
    size = (camera.width, camera.height)
    video = None
    try:
        if video_path:
            video = VideoSink(video_path, source.fps, (size[0] * (2 if dehaze else 1), size[1]))
        status = StatusLine(sys.stderr, clock=pipeline.clock)
        app: PhoneApp

        def on_frame(result: FrameResult) -> None:
            if jsonl:
                jsonl.write(result)
            if video:
                video.write(draw_overlay(result, size, dehaze))
            status.show(app.live_status())

        def on_advisory(result: FrameResult) -> None:
            status.clear()
            record = result.record
            print(f"{record.t:8.2f} s  frame {record.frame:6d}  {advisory_text(record)}", flush=True)

        app = PhoneApp(pipeline, on_frame=on_frame, on_advisory=on_advisory)
        summary = app.run(source, realtime=realtime, max_frames=max_frames)
        status.clear()
    finally:
        if jsonl:
            jsonl.close()
        if video:
            video.close()
    for note in source.notes:
        print(f"note: {note}", file=sys.stderr)
    print(summary.line())
    outputs = [f"{jsonl.records} records in {jsonl_path}" if jsonl else None]
    outputs.append(f"{video.frames} frames in {video_path}" if video else None)
    if any(outputs):
        print("wrote " + " and ".join(o for o in outputs if o))
    return 130 if summary.interrupted else 0
