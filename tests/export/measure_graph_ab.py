"""Two exports of one graph timed taking turns in one process (not a test).

`.venv/bin/python -m tests.export.measure_graph_ab A.onnx B.onnx [--runs 600] [--size 640x480]`: each
model opened as the runtime opens it (1 thread, no spinning), run in turn on the frames of `fogsight
bench loop`'s drive (and the scalar inputs' defaults from the model's metadata), so both see the same
load; per model the median and the lower quartile of its runs. The README's before/after figures of a
graph change.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from fogsight.export.bench.kit import bench_camera, parse_size
from fogsight.export.bench.loop import drive_frames
from fogsight.runtime.session import open_session


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("models", nargs="+")
    parser.add_argument("--runs", type=int, default=600)
    parser.add_argument("--size", default="640x480")
    parser.add_argument(
        "--graph", default="dehaze", help="the graph the models are (dehaze, fade, visibility)"
    )
    args = parser.parse_args()
    frames = drive_frames(bench_camera(*parse_size(args.size)), 10)
    sessions, feeds = [], []
    for path in args.models:
        session, metadata = open_session(path, args.graph, 1)
        scalars = {s["name"]: np.asarray(s["default"], dtype=np.float32) for s in metadata.scalars}
        sessions.append(session)
        feeds.append([{metadata.frame: frame, **scalars} for frame in frames])
    times: list[list[float]] = [[] for _ in sessions]
    for i in range(args.runs):
        for k, session in enumerate(sessions):
            feed = feeds[k][i % len(frames)]
            start = time.perf_counter()
            session.run(None, feed)
            times[k].append(time.perf_counter() - start)
    for path, values in zip(args.models, times, strict=True):
        median, quartile = 1e3 * np.median(values), 1e3 * np.percentile(values, 25)
        print(f"{path}: median {median:.3f} ms, lower quartile {quartile:.3f} ms")


if __name__ == "__main__":
    main()
