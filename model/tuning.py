"""Tuning the dehazing parameters (W_d, ω, t0) on FADE: Padmini & Shankar's PSO, and an optional
gradient refinement of the best particle. Host side; `fogsight tune` is the command."""

from __future__ import annotations

import json
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import torch

from fogsight.runtime.errors import FogsightError
from fogsight.runtime.images import read_image
from fogsight.runtime.params import BOUNDS, DehazeParams
from fogsight.runtime.version import __version__

from . import fitness
from .dehaze import frame_to_image, image_to_frame
from .fade import FadeDensity
from .memory import retain_freed_memory
from .modules import Dehaze
from .objectives import GUARDED_UPPER, OBJECTIVES, guard_penalty
from .objectives import load as guard_load
from .pso import SwarmResult, box_corners, particle_swarm

PARAM_NAMES = tuple(BOUNDS)  # W_d, omega, t0: the columns of a particle
LOWER = torch.tensor([BOUNDS[name][0] for name in PARAM_NAMES], dtype=torch.float64)
UPPER = torch.tensor([BOUNDS[name][1] for name in PARAM_NAMES], dtype=torch.float64)


def search_box(objective: str = "fade") -> tuple[torch.Tensor, torch.Tensor]:
    """The (lower, upper) bounds the swarm searches, (3,) float64 each: the spec's for `fade`, the
    narrower box of `objectives.GUARDED_UPPER` for `guarded`."""
    if objective not in OBJECTIVES:
        raise FogsightError(f"objective must be one of {', '.join(OBJECTIVES)}, got {objective!r}")
    if objective == "fade":
        return LOWER, UPPER
    cap = torch.tensor([GUARDED_UPPER.get(name, float("inf")) for name in PARAM_NAMES], dtype=torch.float64)
    return LOWER, torch.minimum(UPPER, cap)


def swarm_search(
    fitness_of_rows, objective: str, particles: int, iterations: int, seed: int, on_iteration=None
) -> SwarmResult:
    """Padmini & Shankar's PSO (inertia 0.5, c1 = c2 = 2) over the objective's `search_box`. The first
    particles start at the defaults (clipped to the box), then at the box's eight corners, the rest at
    uniform draws: FADE's minima lie on the bounds (ω 0.99, t0 1e-4; on tiananmen1 W_d 0 too), where
    uniform draws almost never land, and the 20×20 swarm missed the W_d = 0 edge there (README,
    "Reproducing Padmini & Shankar")."""
    lower, upper = search_box(objective)
    defaults = torch.tensor([[getattr(DehazeParams(), name) for name in PARAM_NAMES]], dtype=torch.float64)
    seeds = torch.cat([defaults, box_corners(lower, upper)])[:particles]
    return particle_swarm(
        fitness_of_rows,
        lower,
        upper,
        particles=particles,
        iterations=iterations,
        inertia=0.5,
        c1=2.0,
        c2=2.0,
        seed=seed,
        on_iteration=on_iteration,
        seeds=seeds,
    )


@dataclass
class TuneResult:
    params: DehazeParams
    fade: float  # mean FADE of the restored images with `params`
    input_fade: float  # mean FADE of the hazy inputs
    history: list[float]  # best mean FADE after each PSO iteration
    refine: dict | None  # {"steps", "before", "after", "kept"} when a refinement ran
    seconds: float
    objective: str = "fade"  # what the swarm minimised (model/objectives.py)
    objective_value: float = float("nan")  # its value at `params` (= fade for the fade objective)


def mean_fade_of_restored(
    images: list[torch.Tensor],
    rows: torch.Tensor,
    dehaze: Dehaze,
    fade: FadeDensity,
    compiled: bool = False,
    objective: str = "fade",
) -> torch.Tensor:
    """Mean FADE over the images of each parameter row: (N, 3) rows → (N,), one batched pass per image.
    With objective "guarded", FADE plus `objectives.guard_penalty` of each restored frame.

    Args:
        images: each (1, 3, H, W) float in [0, 1], RGB.
        rows: (N, 3) columns W_d, omega, t0.
        compiled: the recovery and FADE by the compiled loops of model/fitness.py (the same numbers,
            no gradient) where numba is installed; else, and by default, by `dehaze` and `fade`.
    """
    if objective not in OBJECTIVES:
        raise FogsightError(f"objective must be one of {', '.join(OBJECTIVES)}, got {objective!r}")
    rows = rows.to(torch.float32)
    total = torch.zeros(rows.shape[0])
    for image in images:
        if compiled and fitness.available:
            with torch.no_grad():
                transmission, light, _ = dehaze.transmission(image, rows[:, 0], rows[:, 1])
            levels = fitness.restored_levels(image, transmission, light, rows[:, 2])
            value = fitness.fog_density_of_levels(levels, fade.fade_parameters()).to(torch.float32)
        else:
            restored = dehaze(image, rows[:, 0], rows[:, 1], rows[:, 2]).restored
            value = fade(restored)
            levels = image_to_frame(restored.detach()).permute(0, 3, 1, 2).numpy()
        if objective == "guarded":
            input_levels = image_to_frame(image[0]).permute(2, 0, 1).numpy()
            value = value + torch.from_numpy(guard_penalty(input_levels, levels)).to(value.dtype)
        total = total + value
    return total / len(images)


def refine_by_gradient(
    images: list[torch.Tensor], start: torch.Tensor, steps: int, dehaze: Dehaze, fade: FadeDensity
) -> tuple[torch.Tensor, float, float]:
    """Projected Adam on mean FADE from `start` (3,), inside the bounds; returns the best point
    seen (start included), the FADE at the start and the best FADE."""
    span = (UPPER - LOWER).to(torch.float32)
    lower = LOWER.to(torch.float32)
    # Optimise in units of the search range so one learning rate suits all three parameters.
    unit = ((start.to(torch.float32) - lower) / span).clone().requires_grad_()
    optimiser = torch.optim.Adam([unit], lr=0.02)
    best, best_value, first = start.clone(), float("inf"), float("nan")
    for step in range(steps + 1):
        optimiser.zero_grad()
        value = mean_fade_of_restored(images, (lower + unit * span).unsqueeze(0), dehaze, fade)[0]
        current = float(value.detach())
        if step == 0:
            first = current
        if current < best_value:
            # Back to float64 inside the bounds: float32 rounding may step just outside them.
            best = torch.minimum(
                torch.maximum((lower + unit.detach() * span).to(torch.float64), LOWER), UPPER
            )
            best_value = current
        if step == steps or not torch.isfinite(value):
            break
        value.backward()
        optimiser.step()
        with torch.no_grad():
            unit.clamp_(0.0, 1.0)
    return best, first, best_value


def tune(
    images: list[torch.Tensor],
    particles: int = 20,
    iterations: int = 20,
    seed: int = 0,
    refine_steps: int = 0,
    on_iteration=None,
    dehaze: Dehaze | None = None,
    fade: FadeDensity | None = None,
    compiled: bool = True,
    objective: str = "fade",
) -> TuneResult:
    """PSO over (W_d, ω, t0) minimising the mean FADE of the restored images (inertia 0.5, c1 = c2 = 2),
    or with objective "guarded" FADE plus model/objectives.py's penalties (`fade` is then still the
    restored images' mean FADE, the guarded fitness is `objective_value`).

    The swarm's fitness runs on the compiled loops of model/fitness.py when numba is installed and
    `compiled` (the same numbers, about 2.5× faster); the input FADE and the refinement on the torch ops.
    """
    if refine_steps > 0 and objective != "fade":
        raise FogsightError("the gradient refinement (--refine) is for the fade objective only")
    dehaze = dehaze or Dehaze()
    fade = fade or FadeDensity()
    start = time.perf_counter()
    with torch.no_grad():
        input_fade = float(torch.stack([fade(image)[0] for image in images]).mean())
    swarm = swarm_search(
        lambda rows: mean_fade_of_restored(images, rows, dehaze, fade, compiled, objective),
        objective,
        particles,
        iterations,
        seed,
        on_iteration,
    )
    best, best_value, refine = swarm.best, swarm.best_value, None
    if refine_steps > 0:
        point, before, after = refine_by_gradient(images, swarm.best, refine_steps, dehaze, fade)
        kept = after < best_value
        refine = {"steps": refine_steps, "before": before, "after": after, "kept": kept}
        if kept:
            best, best_value = point, after
    params = DehazeParams(
        **{name: float(value) for name, value in zip(PARAM_NAMES, best.tolist(), strict=True)}
    )
    objective_value = best_value
    if objective != "fade":
        with torch.no_grad():
            best_value = float(mean_fade_of_restored(images, best.unsqueeze(0), dehaze, fade, compiled)[0])
    return TuneResult(
        params,
        best_value,
        input_fade,
        swarm.history,
        refine,
        time.perf_counter() - start,
        objective,
        objective_value,
    )


def result_document(
    result: TuneResult, images: list[str], particles: int, iterations: int, seed: int
) -> dict:
    """The params.json document: the parameters first, then how they were found."""
    return {
        **result.params.as_dict(),
        "fade": result.fade,
        "input_fade": result.input_fade,
        "objective": result.objective,
        "objective_value": result.objective_value,
        "history": result.history,
        "refine": result.refine,
        "images": images,
        "pso": {
            "particles": particles,
            "iterations": iterations,
            "inertia": 0.5,
            "c1": 2.0,
            "c2": 2.0,
            "seed": seed,
        },
        "seconds": round(result.seconds, 2),
        "fogsight_version": __version__,
    }


def plot_convergence(history: list[float], path: Path, title: str) -> None:
    """Best fog density against iteration (Padmini & Shankar's Fig. 10)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, axes = plt.subplots(figsize=(5, 3.5), dpi=120)
    axes.plot(range(1, len(history) + 1), history, marker="o", markersize=3)
    axes.set_xlabel("iteration")
    axes.set_ylabel("best fog density (FADE)")
    axes.set_title(title, fontsize=9)
    axes.grid(alpha=0.3)
    figure.tight_layout()
    figure.savefig(path)
    plt.close(figure)


class _Progress:
    """One status line on a terminal, one line per iteration otherwise."""

    def __init__(self, label: str, iterations: int):
        self.label, self.iterations = label, iterations
        self.live = sys.stderr.isatty()

    def __call__(self, iteration: int, best: float) -> None:
        bar = "#" * (20 * iteration // self.iterations)
        line = f"{self.label} [{bar:<20}] iteration {iteration}/{self.iterations}  best FADE {best:.4f}"
        print(
            ("\r" + line) if self.live else line, end="" if self.live else "\n", file=sys.stderr, flush=True
        )
        if self.live and iteration == self.iterations:
            print(file=sys.stderr)


@dataclass(frozen=True)
class TuneJob:
    """One tuning of `fogsight tune`: its images (RGB uint8 arrays) and the PSO settings."""

    names: list[str]
    frames: list
    particles: int
    iterations: int
    seed: int
    refine: int
    objective: str = "fade"


def tune_job(job: TuneJob, on_iteration=None) -> TuneResult:
    """`tune` on a job's images. A module function of plain data, so a worker process can run it (the
    same seeded search there as here: the result does not depend on where or in which order)."""
    retain_freed_memory()
    images = [frame_to_image(torch.from_numpy(frame)) for frame in job.frames]
    return tune(
        images, job.particles, job.iterations, job.seed, job.refine, on_iteration, objective=job.objective
    )


def tune_files(
    inputs: list[str],
    out: str | Path,
    *,
    plot: str | None = None,
    iters: int = 20,
    particles: int = 20,
    seed: int = 0,
    refine: int = 0,
    per_image: bool = False,
    objective: str = "fade",
    map_items=None,
) -> int:
    """``fogsight tune``: one params.json for the images (``per_image``: params-<name>.json each);
    ``map_items(fn, jobs)`` → results in order runs the jobs elsewhere (the fleet's Ray workers)
    instead of here, one after the other."""
    if iters < 1 or particles < 1 or refine < 0:
        raise FogsightError("--iters and --particles must be at least 1, --refine at least 0")
    retain_freed_memory()
    if fitness.available and map_items is None:
        seconds = fitness.load() + (guard_load() if objective == "guarded" else 0.0)
        if seconds > 2.0:
            print(
                f"compiled the PSO's fitness loops in {seconds:.0f} s (once: numba caches them)",
                file=sys.stderr,
            )
    frames = {name: read_image(name) for name in inputs}
    for name, frame in frames.items():
        if min(frame.shape[:2]) < 16:
            raise FogsightError(f"{name}: {frame.shape[1]}×{frame.shape[0]} px is too small for FADE (16×16)")
    groups = [[name] for name in frames] if per_image else [list(frames)]
    jobs = [
        TuneJob(group, [frames[n] for n in group], particles, iters, seed, refine, objective)
        for group in groups
    ]
    results = (
        [tune_job(job, _Progress(_label(job.names), iters)) for job in jobs]
        if map_items is None
        else map_items(tune_job, jobs)
    )
    for job, result in zip(jobs, results, strict=True):
        _write_tuning(job, result, Path(out), per_image, Path(plot) if plot else None)
    return 0


def _label(group: list[str]) -> str:
    return Path(group[0]).name if len(group) == 1 else f"{len(group)} images"


def _write_tuning(job: TuneJob, result: TuneResult, out: Path, per_image: bool, plot: Path | None) -> None:
    """params.json (params-<name>.json per image), the line on stdout and the convergence plot."""
    group, label = job.names, _label(job.names)
    target = out if not per_image else out.with_name(f"{out.stem}-{Path(group[0]).stem}{out.suffix}")
    target.parent.mkdir(parents=True, exist_ok=True)
    document = result_document(result, group, job.particles, job.iterations, job.seed)
    target.write_text(json.dumps(document, indent=2) + "\n")
    p = result.params
    print(
        f"{label}: W_d={p.W_d:.4f} omega={p.omega:.4f} t0={p.t0:.4f}  "
        f"FADE {result.input_fade:.4f} -> {result.fade:.4f}  ({result.seconds:.1f} s) -> {target}"
    )
    if result.refine:
        r = result.refine
        verdict = "kept" if r["kept"] else "not kept"
        change = f"FADE {r['before']:.4f} -> {r['after']:.4f}"
        print(f"  gradient refinement, {r['steps']} steps: {change} ({verdict})")
    if plot:
        if per_image:
            plot = plot.with_name(f"{plot.stem}-{Path(group[0]).stem}{plot.suffix}")
        plot.parent.mkdir(parents=True, exist_ok=True)
        plot_convergence(result.history, plot, f"PSO on FADE: {label}")
