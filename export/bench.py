"""`fogsight bench ...`: median timings of the exported graphs against their torch and numpy forms."""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import onnxruntime as ort
import torch

from fogsight.runtime.errors import FogsightError
from fogsight.runtime.params import DehazeParams
from fogsight.runtime.version import __version__


def median_ms(run: Callable[[], object], runs: int, warmup: int = 3) -> float:
    for _ in range(warmup):
        run()
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return 1000.0 * statistics.median(times)


def machine_line() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as info:
            cpu = next(line.split(":", 1)[1].strip() for line in info if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    load = ", ".join(f"{v:.2f}" for v in os.getloadavg())
    return f"{cpu}, {os.cpu_count()} cores, {platform.system()} {platform.machine()}, load average {load}"


def versions_line() -> str:
    return (
        f"fogsight {__version__}, python {platform.python_version()}, onnxruntime {ort.__version__}, "
        f"torch {torch.__version__}, opencv {cv2.__version__}, numpy {np.__version__}"
    )


def parse_size(text: str) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise FogsightError(f"--size must look like 640x480, got {text!r}") from None
    if width < 32 or height < 32:
        raise FogsightError(f"--size {text} is too small for a benchmark (at least 32x32)")
    return width, height


def bench_frame(width: int, height: int) -> np.ndarray:
    """A foggy road frame from the synthetic drive generator, (H, W, 3) uint8 RGB."""
    from fogsight.runtime.camera import DEFAULT_CAMERA
    from fogsight.runtime.synth import SynthDrive

    scale = width / DEFAULT_CAMERA.width
    camera = dataclasses.replace(
        DEFAULT_CAMERA,
        width=width,
        height=height,
        focal_px=DEFAULT_CAMERA.focal_px * scale,
        cx=width / 2,
        cy=height / 2,
    )
    return SynthDrive(camera, k=0.03, frames=1, vehicle_m=40.0).render(0)[0]


def bench_dehaze(args: argparse.Namespace) -> int:
    from fogsight.model.modules import Dehaze, DehazeFrame

    from .exporter import DEHAZE_PARAM_INPUTS, export_dehaze
    from .reference import reference_dehaze

    width, height = parse_size(args.size)
    if args.runs < 1:
        raise FogsightError("--runs must be at least 1")
    frame = bench_frame(width, height)
    params = DehazeParams()
    feed = {
        "frame": frame,
        **{name: np.array(getattr(params, p), np.float32) for name, p in DEHAZE_PARAM_INPUTS},
    }
    cores = os.cpu_count() or 1
    rows: list[tuple[str, float]] = []
    with tempfile.TemporaryDirectory() as folder:
        model = export_dehaze(Path(folder) / "dehaze.onnx")
        for threads in sorted({1, cores}):
            options = ort.SessionOptions()
            options.intra_op_num_threads = threads
            session = ort.InferenceSession(str(model), options, providers=["CPUExecutionProvider"])
            rows.append(
                (
                    f"onnxruntime, {threads} thread{'s' * (threads > 1)}",
                    median_ms(lambda s=session: s.run(None, feed), args.runs),
                )
            )

    module = DehazeFrame(Dehaze()).eval()  # the graph that was exported
    frame_tensor = torch.from_numpy(frame)
    scalars = [torch.tensor(getattr(params, p)) for _, p in DEHAZE_PARAM_INPUTS]
    previous = torch.get_num_threads()
    for threads in sorted({1, cores}):
        torch.set_num_threads(threads)
        with torch.no_grad():
            rows.append(
                (
                    f"torch eager, {threads} thread{'s' * (threads > 1)}",
                    median_ms(lambda: module(frame_tensor, *scalars), args.runs),
                )
            )
    torch.set_num_threads(previous)
    rows.append(
        (
            "numpy/OpenCV reference",
            median_ms(lambda: reference_dehaze(frame, params.W_d, params.omega, params.t0), args.runs),
        )
    )

    base = rows[0][1]
    print(f"fogsight bench dehaze: {width}x{height}, median of {args.runs} runs, ms per frame")
    print(f"machine: {machine_line()}")
    print(f"versions: {versions_line()}")
    for name, ms in rows:
        print(f"  {name:<28} {ms:8.2f} ms   {ms / base:6.2f}x the 1-thread ONNX time")
    if (width, height) == (640, 480):
        verdict = "met" if base <= 8.0 else "missed"
        print(f"target <= 8 ms per 640x480 frame on 1 thread: {verdict} ({base:.2f} ms)")
    else:
        print("the target (<= 8 ms on 1 thread) is stated at 640x480")
    return 0
