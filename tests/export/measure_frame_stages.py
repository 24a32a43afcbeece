"""Where the app loop's frame goes, stage by stage (not a test).

`.venv/bin/python -m tests.export.measure_frame_stages [--frames 600] [--size 640x480]`: the drive of
`fogsight bench loop` through `FogPipeline.process` with dehazing (and FADE every 25 frames) on 1
thread, each stage wrapped in a timer: per stage the median of its calls and its mean per frame (FADE's
counts its 1-in-25 frames), and the whole frame's median and mean. The README's frame budget.
"""

from __future__ import annotations

import argparse
import collections
import statistics
import time

import fogsight.runtime.pipeline as pipeline_module
from fogsight.export.bench.kit import bench_camera, parse_size
from fogsight.export.bench.loop import _pipeline, drive_frames
from fogsight.export.cli import export_on_demand
from fogsight.runtime.models import set_exporter

TIMES: dict[str, list[float]] = collections.defaultdict(list)


def timed(name: str, function):
    def call(*args, **kwargs):
        start = time.perf_counter()
        result = function(*args, **kwargs)
        TIMES[name].append(time.perf_counter() - start)
        return result

    return call


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--frames", type=int, default=600)
    parser.add_argument("--size", default="640x480")
    args = parser.parse_args()
    set_exporter(export_on_demand)
    for name in ("conform_frame", "daylight_problem", "frame_visibility", "keep_road_bright"):
        setattr(pipeline_module, name, timed(name, getattr(pipeline_module, name)))
    camera = bench_camera(*parse_size(args.size))
    frames = drive_frames(camera, 50)
    pipe = _pipeline(camera, 1, True)
    pipe.estimator.run = timed("visibility graph", pipe.estimator.run)
    pipe.tracker.integrate = timed("tracker", pipe.tracker.integrate)
    pipe.hold.update = timed("hold", pipe.hold.update)
    dehazer = pipe.dehazer
    pipe.dehazer = timed("dehazing graph and interleave", dehazer)
    pipe.dehazer.min_side = dehazer.min_side
    pipe.fog_density = timed("FADE", pipe.fog_density)
    whole = []
    for i in range(args.frames):
        start = time.perf_counter()
        pipe.process(i, i / 25.0, frames[i % len(frames)])
        whole.append(time.perf_counter() - start)
    for name, values in TIMES.items():
        print(
            f"{name:30s} median {1e3 * statistics.median(values):7.3f} ms   "
            f"per frame {1e3 * sum(values) / len(whole):7.3f} ms"
        )
    median, mean = 1e3 * statistics.median(whole), 1e3 * statistics.mean(whole)
    print(f"{'the frame':30s} median {median:7.3f} ms   mean {mean:7.3f} ms")


if __name__ == "__main__":
    main()
