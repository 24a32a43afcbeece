"""What every benchmark shares: median timings, the machine and versions it ran on, the test frame,
and the report: a printed table, the verdicts against targets.toml, and machine-readable JSON.

numpy, onnxruntime and OpenCV only, so the device-side benchmarks (the app loop, the soak) run and
measure memory without torch in the process.
"""

from __future__ import annotations

import dataclasses
import importlib.metadata
import importlib.resources
import json
import os
import platform
import statistics
import sys
import time
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import onnxruntime as ort

from fogsight.mobile_stub.app import parse_size as app_parse_size
from fogsight.mobile_stub.synth import SynthDrive
from fogsight.runtime.camera import DEFAULT_CAMERA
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
    # torch's version from its metadata: a device install has none, and importing it costs memory.
    try:
        torch_version = importlib.metadata.version("torch")
    except importlib.metadata.PackageNotFoundError:
        torch_version = "not installed"
    return (
        f"fogsight {__version__}, python {platform.python_version()}, onnxruntime {ort.__version__}, "
        f"torch {torch_version}, opencv {cv2.__version__}, numpy {np.__version__}"
    )


def parse_size(text: str) -> tuple[int, int]:
    """A benchmark's ``--size WxH``: at least 32 pixels a side."""
    return app_parse_size(text, "--size", 32)


def bench_camera(width: int, height: int):
    """The default camera scaled to a frame of width × height."""
    scale = width / DEFAULT_CAMERA.width
    return dataclasses.replace(
        DEFAULT_CAMERA,
        width=width,
        height=height,
        focal_px=DEFAULT_CAMERA.focal_px * scale,
        cx=width / 2,
        cy=height / 2,
    )


def bench_frame(width: int, height: int, k: float = 0.03) -> np.ndarray:
    """A foggy road frame from the synthetic drive generator, (H, W, 3) uint8 RGB."""
    return SynthDrive(bench_camera(width, height), k=float(k), frames=1, vehicle_m=40.0).render(0)[0]


def reference_dehazing():
    """The numpy/OpenCV dehazing of the test oracles (tests/oracles), from a source checkout; None from
    an installed package, which does not ship the tests."""
    root = Path(__file__).resolve().parents[2]
    if not (root / "tests" / "oracles" / "dehaze_reference.py").is_file():
        return None
    if str(root) not in sys.path:
        sys.path.insert(0, str(root))
    from tests.oracles.dehaze_reference import reference_dehaze

    return reference_dehaze


def targets(bench: str) -> dict[str, dict[str, Any]]:
    """The targets of one benchmark, from targets.toml beside this module."""
    text = importlib.resources.files(__package__).joinpath("targets.toml").read_text()
    return tomllib.loads(text).get(bench, {})


class Report:
    """One benchmark's results: rows of a table, the figures its targets name, notes.

    ``finish`` prints the table, a verdict per target whose figure was measured, and writes the JSON
    document (bench, settings, machine, versions, rows, figures, targets) to ``json_path`` if given.
    """

    def __init__(self, bench: str, title: str, settings: dict[str, Any]):
        self.bench, self.title, self.settings = bench, title, settings
        self.rows: list[dict[str, Any]] = []
        self.figures: dict[str, float] = {}
        self.notes: list[str] = []

    def row(self, **values: Any) -> None:
        self.rows.append(values)

    def figure(self, name: str, value: float) -> None:
        self.figures[name] = float(value)

    def note(self, text: str) -> None:
        self.notes.append(text)

    def verdicts(self) -> list[dict[str, Any]]:
        out = []
        for name, target in targets(self.bench).items():
            if name not in self.figures:
                continue
            value = self.figures[name]
            met = value <= target["max"] if "max" in target else value >= target["min"]
            out.append({"figure": name, "value": value, **target, "met": met})
        return out

    def finish(self, json_path: str | Path | None = None, float_format: str = "{:.2f}") -> int:
        print(f"fogsight bench {self.bench}: {self.title}")
        print(f"machine: {machine_line()}")
        print(f"versions: {versions_line()}")
        if self.rows:
            columns = list(dict.fromkeys(key for row in self.rows for key in row))
            print("| " + " | ".join(columns) + " |")
            print("|" + "---|" * len(columns))
            for row in self.rows:
                cells = [row.get(c, "") for c in columns]
                text = [float_format.format(c) if isinstance(c, float) else str(c) for c in cells]
                print("| " + " | ".join(text) + " |")
        for note in self.notes:
            print(note)
        verdicts = self.verdicts()
        for v in verdicts:
            bound = f"<= {v['max']:g}" if "max" in v else f">= {v['min']:g}"
            print(f"target {v['what']}: {bound}: {'met' if v['met'] else 'MISSED'} ({v['value']:.2f})")
        if json_path is not None:
            document = {
                "bench": self.bench,
                "settings": self.settings,
                "machine": machine_line(),
                "versions": versions_line(),
                "rows": self.rows,
                "figures": self.figures,
                "targets": verdicts,
                "notes": self.notes,
                "fogsight_version": __version__,
            }
            Path(json_path).write_text(json.dumps(document, indent=2, default=str) + "\n")
        return 0
