"""`fogsight bench ...`: median timings of the exported graphs against their torch and numpy forms."""

from __future__ import annotations

import os
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from fogsight.export.bench.kit import Report, bench_frame, median_ms, parse_size, reference_dehazing
from fogsight.runtime.dehaze import Dehazer
from fogsight.runtime.errors import FogsightError
from fogsight.runtime.params import DehazeParams
from fogsight.runtime.spec import DEHAZE


def bench_dehaze(runs: int = 30, size: str = "640x480", json_path: str | None = None) -> int:
    """The dehazing graph in onnxruntime (1 thread and all cores), in torch eager, and the numpy/OpenCV
    reference, on one synthetic foggy frame."""
    from fogsight.export.exporter import export_dehaze
    from fogsight.model.modules import Dehaze, DehazeFrame

    width, height = parse_size(size)
    if runs < 1:
        raise FogsightError("--runs must be at least 1")
    frame = bench_frame(width, height)
    params = DehazeParams()
    cores = os.cpu_count() or 1
    rows: list[tuple[str, float]] = []
    with tempfile.TemporaryDirectory() as folder:
        model = export_dehaze(Path(folder) / "dehaze.onnx")
        for threads in sorted({1, cores}):
            # The device's call: the session and the interleaving of its planar output.
            dehazer = Dehazer(model, threads, params)
            rows.append(
                (
                    f"onnxruntime, {threads} thread{'s' * (threads > 1)}",
                    median_ms(lambda d=dehazer: d(frame), runs),
                )
            )

    module = DehazeFrame(Dehaze()).eval()  # the graph that was exported
    frame_tensor = torch.from_numpy(frame)
    scalars = [torch.tensor(getattr(params, s.key)) for s in DEHAZE.scalars]
    previous = torch.get_num_threads()
    for threads in sorted({1, cores}):
        torch.set_num_threads(threads)
        with torch.no_grad():
            rows.append(
                (
                    f"torch eager, {threads} thread{'s' * (threads > 1)}",
                    median_ms(lambda: module(frame_tensor, *scalars), runs),
                )
            )
    torch.set_num_threads(previous)
    reference_dehaze = reference_dehazing()
    if reference_dehaze is not None:
        rows.append(
            (
                "numpy/OpenCV reference",
                median_ms(lambda: reference_dehaze(frame, params.W_d, params.omega, params.t0), runs),
            )
        )
    else:
        print("numpy/OpenCV reference: not timed (a test oracle, in a source checkout's tests/oracles)")

    base = rows[0][1]
    report = Report(
        "dehaze", f"{width}x{height}, median of {runs} runs, ms per frame", {"runs": runs, "size": size}
    )
    for name, ms in rows:
        report.row(contender=name, ms=ms, ratio_to_onnx_1_thread=ms / base)
    if (width, height) == (640, 480):
        report.figure("onnx_1_thread_ms", base)
    return report.finish(json_path)


def bench_fade(runs: int = 3, batch: int = 20, size: str = "640x480", json_path: str | None = None) -> int:
    """Batched torch FADE against pyfade one image at a time, on the same frames."""
    import pyfade

    from fogsight.model import fitness
    from fogsight.model.dehaze import frame_to_image
    from fogsight.model.fade import FadeDensity
    from fogsight.model.memory import retain_freed_memory

    retain_freed_memory()  # for both contenders: numpy allocates through the same malloc
    width, height = parse_size(size)
    frames = [bench_frame(width, height, k) for k in np.linspace(0.0, 0.1, batch)]
    images = torch.cat([frame_to_image(torch.from_numpy(f)) for f in frames])
    fade = FadeDensity()
    with torch.no_grad():
        ours = fade(images).tolist()
        torch_ms = median_ms(lambda: fade(images), runs, warmup=1) / len(frames)
    theirs = [float(pyfade.fade(f)) for f in frames]
    pyfade_ms = median_ms(lambda: [pyfade.fade(f) for f in frames], runs, warmup=1) / len(frames)
    worst = max(abs(a - b) / abs(b) for a, b in zip(ours, theirs, strict=True))
    compiled = None
    if fitness.available:  # the tuning's fitness: the same densities from the compiled loops
        levels = np.stack([f.transpose(2, 0, 1) for f in frames])
        params = fade.fade_parameters()

        def compiled_densities() -> list[float]:
            return fitness.fog_density_of_levels(levels, params).tolist()

        values = compiled_densities()
        compiled_ms = median_ms(compiled_densities, runs, warmup=1) / len(frames)
        compiled_worst = max(abs(a - b) / abs(b) for a, b in zip(values, theirs, strict=True))
        compiled = (compiled_ms, compiled_worst)
    report = Report(
        "fade",
        f"{batch} frames of {width}x{height}, median of {runs} runs, ms per image; torch threads "
        f"{torch.get_num_threads()}, pyfade {pyfade.__version__}",
        {"runs": runs, "batch": batch, "size": size},
    )
    report.row(
        contender=f"torch, batched ({batch})", ms=torch_ms, speedup=pyfade_ms / torch_ms, worst_rel=worst
    )
    report.row(contender="pyfade, one by one", ms=pyfade_ms, speedup=1.0, worst_rel=0.0)
    if compiled:
        report.row(
            contender="compiled loops (the tuning's fitness)",
            ms=compiled[0],
            speedup=pyfade_ms / compiled[0],
            worst_rel=compiled[1],
        )
    report.figure("speedup", pyfade_ms / torch_ms)
    return report.finish(json_path, float_format="{:.3g}")


def bench_tune(
    particles: int = 20,
    iters: int = 20,
    baseline_iters: int = 2,
    size: str = "640x480",
    objective: str = "fade",
    json_path: str | None = None,
) -> int:
    """A particles x iterations PSO on one frame, as `fogsight tune` runs it (batched dehazing, the
    fitness on the compiled loops of model/fitness.py), with the fitness on the batched torch ops, and
    the same search particle by particle with pyfade as the fitness (timed over --baseline-iters
    iterations and scaled to the full search: it takes minutes)."""
    import pyfade

    from fogsight.model import fitness
    from fogsight.model.dehaze import frame_to_image, image_to_frame
    from fogsight.model.fade import FadeDensity
    from fogsight.model.memory import retain_freed_memory
    from fogsight.model.modules import Dehaze
    from fogsight.model.tuning import mean_fade_of_restored, swarm_search

    retain_freed_memory()  # as `fogsight tune` does; the baseline runs under it too
    width, height = parse_size(size)
    image = frame_to_image(torch.from_numpy(bench_frame(width, height)))
    dehaze, fade = Dehaze(), FadeDensity()

    def one_by_one(rows: torch.Tensor) -> torch.Tensor:
        values = []
        for row in rows.to(torch.float32):
            restored = dehaze(image, row[0:1], row[1:2], row[2:3]).restored[0]
            frame = image_to_frame(restored).numpy()
            values.append(float(pyfade.fade(frame)))
        return torch.tensor(values)

    def search(fitness_of_rows, iterations: int, searched: str = "fade"):
        start = time.perf_counter()
        swarm = swarm_search(fitness_of_rows, searched, particles, iterations, seed=0)
        return swarm, time.perf_counter() - start

    rows: list[tuple[str, float, str]] = []
    if fitness.available:
        load = fitness.load()  # loading, or the first time on a machine compiling, timed apart
        if objective == "guarded":
            from fogsight.model import objectives

            load += objectives.load()
        swarm, seconds = search(
            lambda r: mean_fade_of_restored([image], r, dehaze, fade, True, objective), iters, objective
        )
        label = "compiled fitness (fogsight tune)" if objective == "fade" else "compiled, guarded objective"
        rows.append((label, seconds, f"best {objective} {swarm.best_value:.4f}"))
    swarm, seconds = search(lambda r: mean_fade_of_restored([image], r, dehaze, fade), iters)
    rows.append(("batched torch dehazing + FADE", seconds, f"best FADE {swarm.best_value:.4f}"))
    _, seconds = search(one_by_one, baseline_iters)
    baseline = seconds * iters / baseline_iters
    ours = rows[0][1]
    numba_version = f", numba {fitness.numba.__version__}" if fitness.available else ", no numba"
    report = Report(
        "tune",
        f"{particles}x{iters} PSO on a {width}x{height} frame; torch threads {torch.get_num_threads()}, "
        f"pyfade {pyfade.__version__}{numba_version}",
        {"particles": particles, "iters": iters, "baseline_iters": baseline_iters, "size": size},
    )
    for name, seconds, note in rows:
        report.row(contender=name, seconds=seconds, note=note)
    report.row(
        contender="particle by particle, pyfade fitness",
        seconds=baseline,
        note=f"timed over {baseline_iters} of {iters} iterations, scaled",
    )
    if fitness.available:
        report.note(
            f"loading the compiled loops took {load:.1f} s before the search (compiling, once: ~20 s)"
        )
    report.note(f"speed-up {baseline / ours:.1f}x")
    if (particles, iters, size) == (20, 20, "640x480"):
        report.figure("seconds", ours)
        report.figure("speedup", baseline / ours)
    return report.finish(json_path, float_format="{:.1f}")
