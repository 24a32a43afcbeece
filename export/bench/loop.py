"""`fogsight bench loop` and `fogsight bench soak`: the whole app loop's speed and its memory over time.

Both feed the loop pre-rendered synthetic frames (a drive whose fog thickens from none to very dense)
from memory, so what is timed is the app — conforming, the graphs, the filters, the advisory, the
JSON record — and not the renderer, which a real camera does not need.
"""

from __future__ import annotations

import os
import statistics
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from fogsight.export.bench.kit import (
    Report,
    bench_camera,
    bench_frame,
    median_ms,
    parse_size,
    reference_dehazing,
)
from fogsight.mobile_stub.app import JsonlSink, PhoneApp
from fogsight.mobile_stub.synth import SynthDrive, k_ramp
from fogsight.runtime.camera import Camera
from fogsight.runtime.errors import FogsightError
from fogsight.runtime.models import pipeline_models
from fogsight.runtime.pipeline import FogPipeline, FrameResult
from fogsight.runtime.sources import FrameSource, SourceFrame


class FrameCycle(FrameSource):
    """``count`` frames at ``fps`` cycling through pre-rendered ``frames``."""

    def __init__(self, frames: list[np.ndarray], count: int, fps: float = 25.0):
        super().__init__()
        self.frames, self.count, self.fps = frames, count, fps
        self.name = f"{len(frames)} pre-rendered frames × {count / len(frames):g}"
        self.announced = count

    def __iter__(self) -> Iterator[SourceFrame]:
        for i in range(self.count):
            yield SourceFrame(i, i / self.fps, self.frames[i % len(self.frames)])


def drive_frames(camera: Camera, distinct: int) -> list[np.ndarray]:
    """``distinct`` frames of a drive from clear to k = 0.15 (20 m), with a vehicle ahead."""
    drive = SynthDrive(camera, 0.0, distinct, k_schedule=k_ramp(distinct, 0.15), vehicle_m=40.0)
    return [drive.render(i)[0] for i in range(distinct)]


def _pipeline(camera: Camera, threads: int, dehaze: bool, fade_every: int = 25) -> FogPipeline:
    models = {f"{graph}_model": path for graph, path in pipeline_models(dehaze, fade_every).items()}
    pipeline = FogPipeline(camera, threads=threads, fade_every=max(1, fade_every), **models)
    pipeline.warm_up()
    return pipeline


def _parse_threads(text: str) -> list[int]:
    try:
        threads = [int(t) for t in text.split(",")]
    except ValueError:
        threads = []
    if not threads or min(threads) < 1:
        raise FogsightError(f"--threads must list thread counts like 1,2 (got {text!r})")
    return threads


def bench_loop(
    frames: int = 200,
    repeats: int = 3,
    threads: str = "1,2",
    size: str = "640x480",
    distinct: int = 50,
    json_path: str | None = None,
    fade_every: int = 25,
) -> int:
    """The app loop's fps and latency for each thread count, with and without dehazing (and FADE every
    ``fade_every`` frames, 0: none; the targets are judged at the app's default, 25); the median of
    ``repeats`` runs of ``frames`` frames each. With dehazing the whole frame's time is also given as a
    share of the numpy/OpenCV dehazing reference's alone (the last row of `fogsight bench dehaze`, on
    its frame), timed just before and after each run: the median over the runs of each run's share (a
    ratio that survives a change of load between runs)."""
    if fade_every < 0:
        raise FogsightError(f"--fade-every must be >= 0 (got {fade_every})")
    camera = bench_camera(*parse_size(size))
    images = drive_frames(camera, distinct)
    reference = reference_dehazing()
    reference_frame = bench_frame(camera.width, camera.height)
    report = Report(
        "loop",
        f"app loop at {camera.width}×{camera.height}: {frames} frames per run (every frame, no camera "
        f"clock), median of {repeats} runs; with dehazing "
        + (f"also FADE every {fade_every} frames" if fade_every else "and no FADE"),
        {
            "frames": frames,
            "repeats": repeats,
            "threads": threads,
            "size": size,
            "distinct": distinct,
            "fade_every": fade_every,
        },
    )
    for count in _parse_threads(threads):
        for dehaze in (False, True):
            runs, reference_ms, shares_of_runs = [], [], []
            for _ in range(repeats):  # a fresh pipeline each time: the filters start empty
                pipeline = _pipeline(camera, count, dehaze, fade_every)
                timed = dehaze and reference is not None
                if timed:  # the reference just before and just after the run: the same load

                    def dehaze_alone(p=pipeline.dehazer.params):
                        return reference(reference_frame, p.W_d, p.omega, p.t0)

                    before = median_ms(dehaze_alone, 3, 1)
                runs.append(PhoneApp(pipeline).run(FrameCycle(images, frames)))
                if timed:
                    after = median_ms(dehaze_alone, 3, 0)
                    reference_ms.append(0.5 * (before + after))
                    shares_of_runs.append(1e3 / runs[-1].fps / reference_ms[-1])
            middle = sorted(runs, key=lambda s: s.fps)[len(runs) // 2]
            fps = statistics.median(s.fps for s in runs)
            shares = {}
            if reference_ms:
                shares["reference_dehaze_ms"] = statistics.median(reference_ms)
                shares["frame_over_reference"] = statistics.median(shares_of_runs)
            report.row(
                threads=count,
                dehaze="yes" if dehaze else "no",
                fps=fps,
                p50_latency_ms=middle.p50_latency_ms,
                p95_latency_ms=middle.p95_latency_ms,
                **shares,
            )
            if count == 1 and (camera.width, camera.height) == (640, 480) and fade_every == 25:
                report.figure("fps_1_thread_dehaze" if dehaze else "fps_1_thread", fps)
                if shares:
                    report.figure("frame_over_reference_dehaze", shares["frame_over_reference"])
    if reference is None:
        report.note("the numpy/OpenCV reference was not timed (a test oracle, in a source checkout's tests/)")
    report.note(
        "frame_over_reference: 1 / fps (the whole frame, FADE's frames included) over the reference's ms "
        "just before and after the same run; the median over the runs"
    )
    return report.finish(json_path, float_format="{:.2f}")


def rss_mb() -> float:
    """This process's resident set size now, MB (from /proc; 0 where there is none)."""
    try:
        pages = int(Path("/proc/self/statm").read_text().split()[1])
    except (OSError, IndexError, ValueError):
        return 0.0
    return pages * os.sysconf("SC_PAGE_SIZE") / 1e6


def bench_soak(
    frames: int = 10000,
    warmup: int = 500,
    every: int = 1000,
    size: str = "640x480",
    distinct: int = 50,
    dehaze: bool = False,
    threads: int = 1,
    json_path: str | None = None,
) -> int:
    """``frames`` frames through the app loop; resident memory at ``warmup`` and every ``every`` frames."""
    camera = bench_camera(*parse_size(size))
    images = drive_frames(camera, distinct)
    pipeline = _pipeline(camera, threads, dehaze)
    sink = JsonlSink(os.devnull)
    samples: list[tuple[int, float]] = []

    def on_frame(result: FrameResult) -> None:
        sink.write(result)
        n = result.record.frame + 1
        if n == warmup or (n > warmup and n % every == 0):
            samples.append((n, rss_mb()))
            print(f"frame {n:6d}: RSS {samples[-1][1]:.1f} MB", flush=True)

    summary = PhoneApp(pipeline, on_frame=on_frame).run(FrameCycle(images, frames))
    sink.close()
    if len(samples) < 2:
        raise FogsightError("too few frames to measure memory growth (--frames above --warmup)")
    growth = samples[-1][1] - samples[0][1]
    report = Report(
        "soak",
        f"{frames} frames at {camera.width}×{camera.height} through the app loop",
        {"frames": frames, "warmup": warmup, "every": every, "size": size, "dehaze": dehaze},
    )
    for n, mb in samples:
        report.row(frame=n, rss_mb=mb)
    report.note(summary.line())
    report.note(
        f"RSS growth from frame {samples[0][0]} to {samples[-1][0]}: {growth:+.1f} MB; "
        f"peak {max(s[1] for s in samples):.1f} MB"
    )
    report.figure("rss_growth_mb", growth)
    report.figure("fps", summary.fps)
    return report.finish(json_path, float_format="{:.1f}")
