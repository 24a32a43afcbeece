"""`fogsight web check`: the page in headless Chromium, and with --bench its speed: fps with 1 and 2
onnxruntime-web threads, with and without dehazing, native onnxruntime on the same frames in the same
run, and the time from opening the page to its first advisory (Chromium's fake camera as the source).
"""

from __future__ import annotations

import itertools
import statistics
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

from fogsight.mobile_stub import web
from fogsight.runtime.camera import load_camera, save_camera
from fogsight.runtime.errors import FogsightError
from fogsight.runtime.images import read_image
from fogsight.runtime.models import resolve_model
from fogsight.runtime.pipeline import FogPipeline
from fogsight.runtime.sources import IMAGE_SUFFIXES

from .kit import Report

SETTINGS = ((1, False), (2, False), (1, True), (2, True))  # (threads, dehazing)
SKIP = 3  # first records left out of the fps (the sessions' first runs allocate)
# The fake camera's rate: a phone camera's 60 fps, so that the page's rate on the live camera is its
# own and not the camera's (at the source's 25 fps the page could never show more than 25).
CAMERA_FPS = 60.0


def web_check(
    source, camera, jsonl, screenshot, dehaze, threads, bench, model, dehaze_model, json_path
) -> int:
    """``fogsight web check SOURCE``: the page's records (and with ``bench`` its speed)."""
    if threads < 1:
        raise FogsightError(f"--threads must be at least 1 (got {threads})")
    models = {"visibility": model, "dehaze": dehaze_model}
    run = web.check(
        source, camera, jsonl=jsonl, screenshot=screenshot, dehaze=dehaze, threads=threads, models=models
    )
    statuses = ", ".join(f"{n} {status}" for status, n in Counter(r["status"] for r in run.records).items())
    print(
        f"the page gave {len(run.records)} records ({statuses or 'none'}) on {run.threads} thread(s), "
        f"cross-origin isolated: {run.isolated}" + (f"; records in {jsonl}" if jsonl else ""),
        file=sys.stderr,
    )
    if run.messages:
        raise FogsightError(f"the page says: {run.messages[0]}")
    return bench_web(source, camera, models, json_path) if bench else 0


def page_fps(run: web.PageRun) -> float:
    """Records per second in the page: 1 / the median time between records, the first SKIP left out."""
    times = run.record_times_ms[SKIP:]
    if len(times) < 2:
        raise FogsightError("the bench needs more frames than the first ones (at least 5)")
    return 1e3 / statistics.median(b - a for a, b in itertools.pairwise(times))


def _median(run: web.PageRun, key: str) -> float | None:
    values = [t[key] for t in run.timings[SKIP:] if key in t]
    return statistics.median(values) if values else None


def native(camera, frames, models: dict, threads: int, dehaze: bool) -> dict[str, float]:
    """FogPipeline (onnxruntime, this process) on the same frames: its fps (1 / the median time of
    `process`) and the median ms of its graphs alone."""
    paths = {"visibility_model": resolve_model("visibility", models.get("visibility"))}
    if dehaze:
        paths["dehaze_model"] = resolve_model("dehaze", models.get("dehaze"))
    pipeline = FogPipeline(camera, threads=threads, **paths)
    pipeline.warm_up()
    times, graph, restore = [], [], []
    for index, frame in enumerate(frames):
        start = time.perf_counter()
        pipeline.process(index, index / 25.0, frame)
        times.append(time.perf_counter() - start)
        start = time.perf_counter()
        pipeline.estimator.run(frame)
        graph.append(time.perf_counter() - start)
        if dehaze:
            start = time.perf_counter()
            pipeline.dehazer(frame)
            restore.append(time.perf_counter() - start)
    figures = {"fps": 1.0 / statistics.median(times), "visibility_ms": 1e3 * statistics.median(graph)}
    if dehaze:
        figures["dehaze_ms"] = 1e3 * statistics.median(restore)
    return figures


def bench_web(source: str, camera: str | None, models: dict, json_path: str | None) -> int:
    report = Report("web", "the page in headless Chromium (onnxruntime-web, WASM) against native", {})
    with tempfile.TemporaryDirectory(prefix="fogsight-web-bench-") as tmp:
        tmp = Path(tmp)
        files, cam, fps = web.source_frames(source, load_camera(camera) if camera else None, tmp)
        if len(files) < SKIP + 2 or files[0].suffix.lower() not in IMAGE_SUFFIXES:
            raise FogsightError("--bench needs an image folder or synth: source of at least 5 frames")
        camera_file = Path(camera) if camera else save_camera(cam, tmp / "camera.toml")
        frames = [read_image(f) for f in files]
        report.settings.update(frames=len(files), size=f"{cam.width}x{cam.height}", source=source)
        site = web.build(tmp / "site", cam, models)
        y4m = web.write_y4m(tmp / "camera.y4m", frames[:25], CAMERA_FPS)
        with web.Server(site) as server:
            with web.chromium() as browser:
                for threads, dehaze in SETTINGS:
                    query = {"threads": threads, "fps": f"{fps:g}", "dehaze": int(dehaze)}
                    run = web.drive(browser, server.url, camera_file=camera_file, files=files, query=query)
                    if run.messages:
                        raise FogsightError(f"the page says: {run.messages[0]}")
                    page = page_fps(run)
                    there = native(cam, frames, models, threads, dehaze)
                    report.row(
                        threads=threads,
                        dehazing="yes" if dehaze else "no",
                        page_threads=run.threads,
                        page_fps=page,
                        decode_ms=_median(run, "decode_ms"),
                        capture_ms=_median(run, "capture_ms"),
                        visibility_graph_ms=_median(run, "visibility_ms"),
                        dehaze_graph_ms=_median(run, "dehaze_ms") or "",
                        worker_ms=_median(run, "worker_ms"),
                        roundtrip_ms=_median(run, "worker_roundtrip_ms"),
                        native_fps=there["fps"],
                        native_visibility_ms=there["visibility_ms"],
                        native_dehaze_ms=there.get("dehaze_ms", ""),
                        native_over_page=there["fps"] / page,
                    )
                    report.figure(
                        f"fps_{threads}_thread{'s' if threads > 1 else ''}{'_dehaze' if dehaze else ''}", page
                    )
            first = first_advisory_s(server.url, y4m)
    for label, (seconds, fps_live, load_ms, loading) in zip(("first open", "cached"), first, strict=True):
        report.row(
            first_advisory=label,
            seconds=seconds,
            camera_fps=fps_live,
            worker_model_load_ms=load_ms,
            **loading,
        )
    report.figure("first_advisory_s", first[1][0])
    report.figure("fps_2_threads_camera", first[1][1])
    report.note("page fps: 1 / median time between the page's records (decode, capture, worker, overlay);")
    report.note("decode: createImageBitmap of the PNG; capture: draw + getImageData; worker: its time per")
    report.note("frame (RGBA->RGB, graphs, temporal logic); roundtrip: postMessage there and back.")
    report.note("native fps: 1 / median FogPipeline.process time in this process on the same frames.")
    return report.finish(json_path)


def first_advisory_s(url: str, y4m: Path, frames: int = 25) -> list[tuple[float, float, float, dict]]:
    """Seconds from opening the page (rear camera: Chromium's fake one playing `y4m` at its fps,
    `CAMERA_FPS`) to
    its first record, the page's fps on that live camera (2 threads, no PNG decoding; the frames it
    cannot keep up with are dropped), and the worker's model loading (ms, and its steps): on the
    first open, then on a reload (the page and its models in the browser's cache)."""
    times = []
    with web.chromium(web.fake_camera_args(y4m)) as browser:
        page = browser.new_page()
        for _ in range(2):
            query = {"source": "camera", "frames": frames, "threads": 2}
            run = web.drive(browser, url, query=query, page=page)
            if run.messages or run.first_record_ms is None:
                raise FogsightError(f"the page gave no advisory from the camera: {run.messages[:1]}")
            times.append((run.first_record_ms / 1e3, page_fps(run), run.load_ms, run.loading))
    return times
