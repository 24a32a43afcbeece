"""`fogsight eval dehaze`: default against tuned parameters on folders of hazy images (host side).

Per image: FADE of the input and of each restoration, Hautière's e, r̄ and Σ, and PSNR/SSIM against the
clear image when `--clear` is given. Restorations run through the exported graph in onnxruntime (what
the device does); FADE runs in torch.
"""

from __future__ import annotations

import math
import re
import sys
from pathlib import Path

import cv2
import numpy as np
import torch

from fogsight.model.dehaze import frame_to_image
from fogsight.model.fade import FadeDensity
from fogsight.model.memory import retain_freed_memory
from fogsight.model.quality import blind_contrast, psnr, ssim
from fogsight.model.tuning import tune
from fogsight.runtime.dehaze import Dehazer
from fogsight.runtime.errors import FogsightError
from fogsight.runtime.images import read_image, write_image
from fogsight.runtime.models import resolve_model
from fogsight.runtime.params import DehazeParams, load_params

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff"}
METRICS = ("fade", "e", "r", "sigma_percent", "psnr", "ssim")


def list_images(folder: Path) -> list[Path]:
    if not folder.is_dir():
        raise FogsightError(f"{folder}: not a folder")
    images = sorted(p for p in folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not images:
        raise FogsightError(f"{folder}: no images in it")
    return images


def clear_partner(hazy: Path, clear_images: list[Path]) -> Path | None:
    """The clear image of the same name, else the one ending in the same number (FRIDA's U080-000001
    ↔ LIma-000001)."""
    by_name = {p.name: p for p in clear_images}
    if hazy.name in by_name:
        return by_name[hazy.name]
    number = re.search(r"(\d+)$", hazy.stem)
    if number:
        for candidate in clear_images:
            found = re.search(r"(\d+)$", candidate.stem)
            if found and int(found.group(1)) == int(number.group(1)):
                return candidate
    return None


def evaluate_image(frame: np.ndarray, restored: np.ndarray, clear: np.ndarray | None, fade: float) -> dict:
    scores = {"fade": fade, **blind_contrast(frame, restored)}
    if clear is not None:
        if clear.shape != frame.shape:
            clear = cv2.resize(clear, (frame.shape[1], frame.shape[0]), interpolation=cv2.INTER_AREA)
        scores.update(psnr=psnr(clear, restored), ssim=ssim(clear, restored))
    return scores


def _mean(values: list[float]) -> float:
    finite = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.mean(finite)) if finite else math.nan


def _fmt(value: float | None, width: int = 7, digits: int = 3) -> str:
    return f"{'-':>{width}}" if value is None or not math.isfinite(value) else f"{value:>{width}.{digits}f}"


def contact_sheet(rows: list[list[np.ndarray]], path: Path, width: int = 256) -> None:
    """Rows of (input | default | tuned) thumbnails, `width` px each, as one PNG."""
    lines = []
    for images in rows:
        scale = width / images[0].shape[1]
        size = (width, max(1, round(images[0].shape[0] * scale)))
        lines.append(
            np.concatenate([cv2.resize(im, size, interpolation=cv2.INTER_AREA) for im in images], axis=1)
        )
    write_image(path, np.concatenate(lines, axis=0))


def eval_dehaze(
    hazy_dirs: list[str],
    *,
    clear_dir: str | None = None,
    params_path: str | None = None,
    tune_first: bool = False,
    tune_images: int = 2,
    per_image: bool = False,
    objective: str = "fade",
    paper: bool = False,
    classic: str = "../shared/data/hazy",
    frida: str = "../shared/data/frida",
    figures: str | None = None,
    iters: int = 20,
    particles: int = 20,
    sheet: str | None = None,
    sheet_rows: int = 6,
    model: str | None = None,
    threads: int | None = None,
    ray: str | None = None,
    workers: int | None = None,
) -> int:
    """``fogsight eval dehaze``: per image and on average, the input against the default and the tuned
    restorations; with ``paper`` Padmini & Shankar's tables instead."""
    if paper:
        from .paper import paper_tables

        return paper_tables(Path(classic), Path(frida), particles, iters, figures)
    if not hazy_dirs:
        raise FogsightError("give one or more HAZY_DIR folders (or --paper)")
    if per_image and not tune_first:
        raise FogsightError("--per-image tunes each image: it needs --tune")
    retain_freed_memory()
    folders = [Path(f) for f in hazy_dirs]
    hazy = {folder: list_images(folder) for folder in folders}
    clear_images = list_images(Path(clear_dir)) if clear_dir else []
    model = resolve_model("dehaze", model)
    fade = FadeDensity()
    frames = {path: read_image(path) for paths in hazy.values() for path in paths}

    def fog_density(frame: np.ndarray) -> float:
        with torch.no_grad():
            return float(fade(frame_to_image(torch.from_numpy(frame)))[0])

    configs: dict[Path, dict[str, DehazeParams]] = {}
    own_params: dict[Path, DehazeParams] = {}  # --per-image: each image's own tuned parameters
    for folder, paths in hazy.items():
        configs[folder] = {"default": DehazeParams()}
        if params_path:
            configs[folder]["tuned"] = load_params(params_path)
        elif tune_first and per_image:
            configs[folder]["tuned"] = DehazeParams()  # a placeholder: each image is tuned in its turn
        elif tune_first:
            sample = [frame_to_image(torch.from_numpy(frames[p])) for p in paths[:tune_images]]
            print(f"{folder}: tuning on {len(sample)} image(s) ...", file=sys.stderr)
            configs[folder]["tuned"] = tune(
                sample, particles, iters, seed=0, fade=fade, objective=objective
            ).params

    from fogsight.export.fleet import in_processes, map_items, where

    spread = ray is not None or in_processes(ray, workers)
    if per_image and spread:  # every image's swarm on the workers, the same seeded search
        from fogsight.model.tuning import TuneJob, tune_job

        every = [path for paths in hazy.values() for path in paths]
        jobs = [TuneJob([str(p)], [frames[p]], particles, iters, 0, 0, objective) for p in every]
        print(f"tuning {len(jobs)} images on {where(ray, workers)} ...", file=sys.stderr, flush=True)
        results = map_items(tune_job, jobs, ray=ray, workers=workers)
        own_params.update({p: r.params for p, r in zip(every, results, strict=True)})

    totals: dict[str, dict[str, list[float]]] = {}
    sheet_lines = []
    for folder, paths in hazy.items():
        names = list(configs[folder])
        dehazers = {name: Dehazer(model, threads, params) for name, params in configs[folder].items()}
        described = {
            n: "per image" if n == "tuned" and per_image else _describe(p) for n, p in configs[folder].items()
        }
        print(f"\n{folder}  ({', '.join(f'{n}: {d}' for n, d in described.items())})")
        header = f"{'image':<24}{'FADE in':>8}" + "".join(
            f" | {n:<7}{'FADE':>7}{'e':>7}{'r':>7}{'Σ%':>7}{'PSNR':>7}{'SSIM':>7}" for n in names
        )
        print(header)
        folder_scores: dict[str, dict[str, list[float]]] = {n: {m: [] for m in METRICS} for n in names}
        input_fades = []
        for path in paths:
            frame = frames[path]
            partner = clear_partner(path, clear_images) if clear_images else None
            clear = read_image(partner) if partner else None
            input_fade = fog_density(frame)
            input_fades.append(input_fade)
            line = f"{path.name:<24}{input_fade:>8.3f}"
            restored_all = []
            if per_image and not spread:
                print(f"{path}: tuning ...", file=sys.stderr, flush=True)
                image = frame_to_image(torch.from_numpy(frame))
                own_params[path] = tune(
                    [image], particles, iters, seed=0, fade=fade, objective=objective
                ).params
            if per_image:
                print(f"{path.name}: tuned {_describe(own_params[path])}")
            for name in names:
                if name == "tuned" and path in own_params:
                    restored = Dehazer(model, threads, own_params[path])(frame).restored
                else:
                    restored = dehazers[name](frame).restored
                restored_all.append(restored)
                scores = evaluate_image(frame, restored, clear, fog_density(restored))
                for metric in METRICS:
                    folder_scores[name][metric].append(scores.get(metric, math.nan))
                line += f" | {'':<7}" + "".join(
                    _fmt(scores.get(m), 7, 3 if m != "psnr" else 2) for m in METRICS
                )
            print(line, flush=True)
            if len(sheet_lines) < sheet_rows:
                sheet_lines.append([frame, *restored_all])
        line = f"{'mean':<24}{_mean(input_fades):>8.3f}"
        for name in names:
            means = {m: _mean(folder_scores[name][m]) for m in METRICS}
            line += f" | {'':<7}" + "".join(_fmt(means[m], 7, 3 if m != "psnr" else 2) for m in METRICS)
            for metric, values in folder_scores[name].items():
                totals.setdefault(name, {m: [] for m in METRICS})[metric].extend(values)
        print(line)
    if len(folders) > 1:
        print(
            "\nall folders: "
            + "; ".join(
                f"{name}: " + ", ".join(f"{m} {_mean(v):.3f}" for m, v in metrics.items())
                for name, metrics in totals.items()
            )
        )
    if sheet:
        contact_sheet(sheet_lines, Path(sheet))
        print(f"\ncontact sheet (input | {' | '.join(names)}): {sheet}")
    return 0


def _describe(params: DehazeParams) -> str:
    return f"W_d={params.W_d:.3f} ω={params.omega:.3f} t0={params.t0:.3f}"
