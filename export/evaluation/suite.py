"""`fogsight eval visibility --suite N`: the visibility estimator on drives it was not tuned on.

Each drive is drawn by `fogsight.mobile_stub.scenes` (another renderer than the one the estimator was
developed on: bent roads, other cameras, a tone curve, noise, JPEG, a fog luminance that is not the
sky's, attenuation over the Euclidean path) and run frame by frame through the app's per-frame work
(`FogPipeline`: the exported graph in onnxruntime, the tracker, the advisory hold). The statistics are
over the frames after the first ``settle``; what the driver is shown is what is scored.

`run_drive(seed, index, model)` is a plain function of (seed, index) → a JSON-able dict, seeded and
independent of the order the drives run in, so the drives can be spread over processes or machines.

Checks beside the suite: FRIDA's 18 clear scenes with fog of known extinction added by their depth
maps (a 30–300 m sweep), one real Cityscapes street with fog added by its stereo depth, and FRIDA's
own four 80 m fogs.
"""

from __future__ import annotations

import json
import math
import os
import statistics
import sys
import time
from pathlib import Path

import cv2
import numpy as np

from fogsight.mobile_stub.scenes import DISTANCE_BINS_M, DriveSpec, SceneDrive, draw_drive
from fogsight.runtime.camera import Camera
from fogsight.runtime.errors import FogsightError
from fogsight.runtime.images import read_image
from fogsight.runtime.models import resolve_model
from fogsight.runtime.physics import koschmieder
from fogsight.runtime.pipeline import FogPipeline
from fogsight.runtime.visibility import VisibilityEstimator

from .visibility import evaluate_frida, frida_camera, frida_depth_m

SUITE_FRAMES = 30
# Frames left out of the scores: the tracker's first valid frames (3 at 25 fps) and the advisory's
# 0.5 s confirmation of the fog's onset (13 frames), so the scores are of the settled advisory.
SUITE_SETTLE = 16
UNSAFE_RATIO = 1.2  # an estimate (or a lower bound) above 1.2 × the truth is unsafe
RESOLVED_PX = 4.0  # at 300 m the target holds where v_i − v_h ≥ 4 px
FOG_CLASSES = ("low", "moderate", "dense", "very_dense")
FRIDA_SWEEP_M = DISTANCE_BINS_M
FRIDA_AIRLIGHT = 255.0  # FRIDA's own fog is white
CITYSCAPES_SWEEP_M = (30.0, 50.0, 100.0, 150.0, 200.0)
HOOD_SHARE = 0.22  # the bottom rows of the Cityscapes frame show the ego vehicle's hood


def distance_bin(visibility_m: float) -> float | None:
    """The nearest of DISTANCE_BINS_M in log distance (None for a clear drive)."""
    if not math.isfinite(visibility_m):
        return None
    return min(DISTANCE_BINS_M, key=lambda b: abs(math.log(visibility_m / b)))


# -- one drive ------------------------------------------------------------------------------------

_ESTIMATORS: dict[str, VisibilityEstimator] = {}  # one session per process and model


def _estimator(model: str) -> VisibilityEstimator:
    if model not in _ESTIMATORS:
        from fogsight.mobile_stub.scenes import SIZES

        width, height = SIZES[0]
        camera = Camera(width, height, float(width), (width - 1) / 2, (height - 1) / 2, 1.5, 0.0)
        _ESTIMATORS[model] = VisibilityEstimator(model, camera, threads=1)
    return _ESTIMATORS[model]


def run_drive(
    seed: int,
    index: int,
    model: str | Path,
    frames: int = SUITE_FRAMES,
    settle: int = SUITE_SETTLE,
    spec: DriveSpec | None = None,
) -> dict:
    """Drive ``index`` of the suite ``seed`` through the app's per-frame work → its scores (a dict).
    ``spec`` replaces the drawn drive (a diagnostic's variant of it: tests/export/measure_suite_bias.py).

    Per settled frame the shown advisory is scored against the true visibility 3/k: an estimate
    (``visibility_m``), a lower bound (``visibility_at_least_m``: honest when it does not exceed the
    truth), "no fog" (category none without a bound) or nothing (no estimate yet). ``range_holds``
    counts the frames with an estimate whose range (``visibility_low_m``..``visibility_high_m``)
    holds the truth.
    """
    spec = draw_drive(seed, index, frames) if spec is None else spec
    drive = SceneDrive(spec, frames)
    pipeline = FogPipeline(spec.camera, _estimator(str(model)), threads=1)
    records = [pipeline.process(i, i / 25.0, drive.render(i)[0]).record for i in range(frames)]
    return score_drive(spec, records, settle)


def score_drive(spec: DriveSpec, records: list, settle: int = SUITE_SETTLE) -> dict:
    """A drive's records (`FrameRecord`, one per frame) → its scores, as `run_drive` documents."""
    frames = len(records)
    truth = spec.visibility_m
    shown_m = []
    estimates, counts = (
        [],
        dict.fromkeys(
            (
                "estimate",
                "range_holds",
                "bound_honest",
                "bound_over",
                "no_fog",
                "fog_class",
                "nothing",
                "unsafe",
            ),
            0,
        ),
    )
    for i, record in enumerate(records):
        if i < settle:
            continue
        shown = None
        if record.visibility_m is not None:
            counts["estimate"] += 1
            estimates.append(record.visibility_m)
            shown = record.visibility_m
            high = math.inf if record.visibility_high_m is None else record.visibility_high_m
            low = record.visibility_low_m
            counts["range_holds"] += low is not None and low <= truth <= high
        elif record.visibility_at_least_m is not None:
            shown = record.visibility_at_least_m
            counts["bound_honest" if shown <= truth else "bound_over"] += 1
        elif record.category == "none":
            shown = math.inf
        else:
            counts["nothing"] += 1
        counts["no_fog"] += record.category == "none"
        counts["fog_class"] += record.category in FOG_CLASSES
        counts["unsafe"] += shown is not None and shown > UNSAFE_RATIO * truth
        shown_m.append(None if shown is None or math.isinf(shown) else round(shown, 2))
    estimate = statistics.median(estimates) if estimates else None
    return {
        "seed": spec.seed,
        "index": spec.index,
        "camera_class": spec.camera_class,
        "width": spec.width,
        "height": spec.height,
        "focal_px": round(spec.focal_px, 2),
        "mount_height_m": round(spec.mount_height_m, 3),
        "pitch_deg": round(spec.pitch_deg, 3),
        "clear": spec.clear,
        "k": spec.k,
        "true_m": None if spec.clear else truth,
        "bin_m": distance_bin(truth),
        "separation_px": spec.separation_px(),
        "vehicle_m": spec.vehicle_m,
        "wet": spec.wet,
        "frames": frames - settle,
        "estimate_m": estimate,
        "relative_error": None if estimate is None or spec.clear else estimate / truth - 1.0,
        **counts,
        "shown_m": shown_m,  # per settled frame: the estimate or bound shown (None: none or no fog)
    }


def _work(job: tuple) -> dict:
    return run_drive(*job)


def run_suite(
    count: int,
    seed: int,
    model: str | Path,
    progress=None,
    frames: int = SUITE_FRAMES,
    settle: int = SUITE_SETTLE,
    ray: str | None = None,
    workers: int | None = None,
) -> list[dict]:
    """Drives 0..count−1 of suite ``seed``, here, over ``workers`` local processes or spread over Ray
    (`fogsight.export.fleet.map_items`: ``ray`` "local" or a cluster's address); each drive is a
    function of its seed and index alone, so the results, in index order, do not depend on where they
    ran."""
    from fogsight.export.fleet import map_items

    jobs = [(seed, i, str(model), frames, settle) for i in range(count)]
    done = 0

    def on_result(_index: int, _result: dict) -> None:
        nonlocal done
        done += 1
        if progress:
            progress(done, count)

    return map_items(_work, jobs, ray=ray, workers=workers, on_result=on_result)


# -- the tables -----------------------------------------------------------------------------------


def _quantile(values: list[float], q: float) -> float | None:
    return float(np.quantile(values, q)) if values else None


def summarise(drives: list[dict]) -> dict:
    """Per bin, per camera class and for the clear drives: the issue's scores."""

    def scores(group: list[dict]) -> dict:
        errors = [abs(d["relative_error"]) for d in group if d["relative_error"] is not None]
        signed = [d["relative_error"] for d in group if d["relative_error"] is not None]
        frames = sum(d["frames"] for d in group)
        covered = sum(d["estimate"] + d["bound_honest"] for d in group)
        return {
            "drives": len(group),
            "with_estimate": len(errors),
            "median_abs_error": _quantile(errors, 0.5),
            "p90_abs_error": _quantile(errors, 0.9),
            "median_error": _quantile(signed, 0.5),
            "unsafe": sum(d["unsafe"] for d in group) / frames if frames else None,
            "coverage": covered / frames if frames else None,
            "range_holds": (
                sum(d["range_holds"] for d in group) / estimated
                if (estimated := sum(d["estimate"] for d in group))
                else None
            ),
        }

    fog = [d for d in drives if not d["clear"]]
    bins = {}
    for b in DISTANCE_BINS_M:
        group = [d for d in fog if d["bin_m"] == b]
        if b == DISTANCE_BINS_M[-1]:
            bins[f"{b:g} resolved"] = scores([d for d in group if d["separation_px"] >= RESOLVED_PX])
            bins[f"{b:g} unresolved"] = scores([d for d in group if d["separation_px"] < RESOLVED_PX])
        bins[f"{b:g}"] = scores(group)
    classes = {
        c: scores([d for d in fog if d["camera_class"] == c])
        for c in sorted({d["camera_class"] for d in fog})
    }
    clear = [d for d in drives if d["clear"]]
    clear_frames = sum(d["frames"] for d in clear)
    return {
        "bins": bins,
        "classes": classes,
        "all_fog": scores(fog),
        "clear": {
            "drives": len(clear),
            "no_fog": sum(d["no_fog"] for d in clear) / clear_frames if clear_frames else None,
            "false_alarm": sum(d["fog_class"] for d in clear) / clear_frames if clear_frames else None,
        },
    }


def _pct(value: float | None, signed: bool = False) -> str:
    if value is None:
        return "-"
    return f"{100 * value:+.1f}%" if signed else f"{100 * value:.1f}%"


def print_summary(summary: dict) -> None:
    heads = ("drives", "est.", "med|e|", "p90|e|", "med e", "unsafe", "cover", "range")
    line = "  {:<16}" + " {:>7}" * len(heads)
    print(line.format("bin (m)", *heads))

    def row(name, s):
        print(
            line.format(
                name,
                s["drives"],
                s["with_estimate"],
                _pct(s["median_abs_error"]),
                _pct(s["p90_abs_error"]),
                _pct(s["median_error"], True),
                _pct(s["unsafe"]),
                _pct(s["coverage"]),
                _pct(s["range_holds"]),
            )
        )

    for name, s in summary["bins"].items():
        row(name, s)
    row("all fog", summary["all_fog"])
    print(line.format("camera class", *heads))
    for name, s in summary["classes"].items():
        row(name, s)
    c = summary["clear"]
    print(
        f"  clear drives: {c['drives']}, 'no fog' on {_pct(c['no_fog'])} of frames, "
        f"a fog class on {_pct(c['false_alarm'])}"
    )


def suite_targets(summary: dict) -> list[tuple[str, bool | None, str]]:
    """(target, met, detail) for the issue's suite targets."""
    out = []
    for b in DISTANCE_BINS_M[:-1]:
        s = summary["bins"][f"{b:g}"]
        met = (
            None
            if s["median_abs_error"] is None
            else (s["median_abs_error"] <= 0.05 and s["p90_abs_error"] <= 0.15)
        )
        out.append(
            (
                f"{b:g} m: median |e| <= 5 %, p90 <= 15 %",
                met,
                f"{_pct(s['median_abs_error'])}, {_pct(s['p90_abs_error'])}",
            )
        )
    s = summary["bins"][f"{DISTANCE_BINS_M[-1]:g} resolved"]
    met = None if s["median_abs_error"] is None else s["median_abs_error"] <= 0.10
    out.append(("300 m resolved (>= 4 px): median |e| <= 10 %", met, _pct(s["median_abs_error"])))
    a = summary["all_fog"]
    out.append(
        (
            "unsafe < 1 % of settled frames",
            None if a["unsafe"] is None else a["unsafe"] < 0.01,
            _pct(a["unsafe"]),
        )
    )
    out.append(
        ("coverage >= 90 %", None if a["coverage"] is None else a["coverage"] >= 0.9, _pct(a["coverage"]))
    )
    c = summary["clear"]
    out.append(
        (
            "clear: 'no fog' >= 99 % of frames",
            None if c["no_fog"] is None else c["no_fog"] >= 0.99,
            _pct(c["no_fog"]),
        )
    )
    out.append(
        (
            "clear: a fog class <= 0.1 %",
            None if c["false_alarm"] is None else c["false_alarm"] <= 0.001,
            _pct(c["false_alarm"]),
        )
    )
    return out


# -- fog added by measured depth ------------------------------------------------------------------


def add_fog(rgb: np.ndarray, depth_m: np.ndarray, k: float, airlight: float) -> np.ndarray:
    """Koschmieder on the pixel values, I = J e^(−k d) + A∞ (1 − e^(−k d)); inf depth shows A∞."""
    fogged = koschmieder(rgb.astype(np.float32), np.float32(airlight), np.float32(k), depth_m[..., None])
    return np.clip(fogged + 0.5, 0, 255).astype(np.uint8)


def frida_sweep(estimator: VisibilityEstimator, folder: Path) -> dict[float, list[float | None]]:
    """Each clear FRIDA scene with fog of visibility d added by its depth map, for d in the sweep:
    the per-frame estimates (None: no estimate), per visibility."""
    clear = sorted((folder / "clear").glob("*.png"))
    out = {d: [] for d in FRIDA_SWEEP_M}
    for path in clear:
        rgb = read_image(path)
        depth_m = frida_depth_m(folder / "depth_cm" / path.name.replace("LIma", "Dmap"))
        for d in FRIDA_SWEEP_M:
            out[d].append(estimator(add_fog(rgb, depth_m, 3.0 / d, FRIDA_AIRLIGHT)).d_vis_m)
    return out


def cityscapes_scene(folder: Path) -> tuple[np.ndarray, np.ndarray, Camera] | None:
    """The Cityscapes street, its depth in m and its camera; None when the files are absent.

    The frame is cut to what the stereo measured: the hood's rows, and the border columns without a
    disparity on any row (the stereo's margins; filled, they would draw the fog's edge as a vertical
    line). A disparity of 0 (no match) or none is a pixel without depth: the road plane below the
    horizon (nothing on a ray below it lies beyond the road), the sky above."""
    stem = "aachen_000001_000019"
    paths = [folder / f"{stem}_{name}" for name in ("leftImg8bit.png", "disparity.png", "camera.json")]
    if not all(p.is_file() for p in paths):
        return None
    bgr = cv2.imread(str(paths[0]), cv2.IMREAD_COLOR)
    raw = cv2.imread(str(paths[1]), cv2.IMREAD_UNCHANGED)
    calib = json.loads(paths[2].read_text())
    fx, u0, v0 = calib["intrinsic"]["fx"], calib["intrinsic"]["u0"], calib["intrinsic"]["v0"]
    pitch, height_m = calib["extrinsic"]["pitch"], calib["extrinsic"]["z"]
    keep = round(bgr.shape[0] * (1.0 - HOOD_SHARE))
    measured = raw[:keep] > 1  # (value − 1) / 256 px: 0 is invalid, 1 a disparity of 0
    columns = np.flatnonzero(measured.any(axis=0))
    first, last = int(columns[0]), int(columns[-1]) + 1
    disparity = (raw[:keep, first:last].astype(np.float32) - 1.0) / 256.0
    with np.errstate(divide="ignore"):
        depth = calib["extrinsic"]["baseline"] * fx / np.maximum(disparity, 1e-3)
    camera = Camera(last - first, keep, fx, u0 - first, v0, height_m, math.degrees(pitch))
    rows = np.arange(keep, dtype=np.float32)[:, None]
    v_h = camera.horizon_row()
    plane = np.where(rows > v_h + 0.5, camera.lam() / np.maximum(rows - v_h, 1e-3), np.inf)
    depth = np.where(measured[:, first:last], depth, np.broadcast_to(plane, depth.shape))
    rgb = cv2.cvtColor(bgr[:keep, first:last], cv2.COLOR_BGR2RGB)
    return np.ascontiguousarray(rgb), depth.astype(np.float32), camera


# -- the command ----------------------------------------------------------------------------------


def _progress(done: int, total: int, started: float = time.perf_counter()) -> None:
    elapsed = time.perf_counter() - started
    eta = elapsed / done * (total - done)
    bar = "#" * (30 * done // total)
    print(
        f"\r  [{bar:<30}] {done}/{total} drives, {elapsed:.0f} s, {eta:.0f} s left", end="", file=sys.stderr
    )
    if done == total:
        print(file=sys.stderr)


def plot_errors(drives: list[dict], path: Path) -> None:
    """Relative error of each fog drive's settled estimate against its true visibility."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 5))
    for i, name in enumerate(sorted({d["camera_class"] for d in drives})):
        group = [d for d in drives if d["camera_class"] == name and d["relative_error"] is not None]
        x, y = [d["true_m"] for d in group], [100 * d["relative_error"] for d in group]
        ax.scatter(x, y, s=12, label=name, color=plt.cm.tab20(i % 20))
    missing = [d for d in drives if not d["clear"] and d["relative_error"] is None]
    ax.scatter(
        [d["true_m"] for d in missing], [-100] * len(missing), marker="x", c="k", s=14, label="no estimate"
    )
    ax.axhspan(-5, 5, color="green", alpha=0.1)
    ax.axhline(20, color="red", lw=0.8)
    ax.set_xscale("log")
    ax.set_ylim(-105, 105)
    ax.set_xlabel("true visibility (m)")
    ax.set_ylabel("relative error of the settled estimate (%)")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def eval_suite(
    count: int,
    *,
    seed: int = 0,
    model: str | None = None,
    jsonl: str | None = None,
    plot: str | None = None,
    frida: str | None = None,
    cityscapes: str | None = None,
    threads: int | None = None,
    ray: str | None = None,
    workers: int | None = None,
) -> int:
    """``fogsight eval visibility --suite N``: the table per bin and camera class, the targets. Without
    ``ray`` or ``workers`` the drives run in one local process per core (at most one per drive)."""
    if count < 1:
        raise FogsightError("--suite must be at least 1 drive")
    from fogsight.export.fleet import where

    if ray is None and workers is None:
        workers = min(count, os.cpu_count() or 1)
    model_arg = model
    model = resolve_model("visibility", model_arg)
    started = time.perf_counter()
    drives = run_suite(count, seed, model, _progress, ray=ray, workers=workers)
    seconds = time.perf_counter() - started
    print(
        f"suite {seed}: {count} drives of {SUITE_FRAMES} frames, "
        f"scored over frames {SUITE_SETTLE}..{SUITE_FRAMES - 1} ({seconds:.0f} s on {where(ray, workers)})"
    )
    summary = summarise(drives)
    print_summary(summary)
    print("targets:")
    for target, met, detail in suite_targets(summary):
        verdict = "not judged" if met is None else ("met" if met else "missed")
        print(f"  {target}: {verdict} ({detail})")
    if jsonl:
        with open(jsonl, "w", encoding="utf-8") as out:
            for d in drives:
                out.write(json.dumps(d) + "\n")
    if plot:
        plot_errors(drives, Path(plot))
    if frida:
        folder = Path(frida)
        if not folder.is_dir():
            raise FogsightError(f"{folder}: no FRIDA folder there")
        estimator = VisibilityEstimator(model, frida_camera(folder), threads)
        print("FRIDA depth-fog sweep (fog added by the depth maps, A∞ = 255): estimates / 18, median error")
        for d, values in frida_sweep(estimator, folder).items():
            got = [v for v in values if v is not None]
            errors = [v / d - 1.0 for v in got]
            med = statistics.median(errors) if errors else None
            med_abs = statistics.median(abs(e) for e in errors) if errors else None
            print(
                f"  {d:5.0f} m: {len(got):2d} / {len(values)}  "
                f"median {_pct(med, True)}  median |e| {_pct(med_abs)}"
            )
        for r in evaluate_frida(estimator, folder):
            print(
                f"  {r.folder}: {len(r.estimates)} / {r.images} estimates, median "
                f"{'-' if r.median_m is None else f'{r.median_m:.1f} m'} ({_pct(r.relative_error, True)}; "
                f"against each image's road fog {_pct(r.road_fog_error, True)})"
            )
    if cityscapes:
        scene = cityscapes_scene(Path(cityscapes))
        if scene is None:
            raise FogsightError(f"{cityscapes}: no Cityscapes scene there")
        rgb, depth, camera = scene
        estimator = VisibilityEstimator(model, camera, threads)
        print(f"Cityscapes street ({camera.width}x{camera.height}, fog by stereo depth, A∞ = 255):")
        for d in CITYSCAPES_SWEEP_M:
            got = estimator(add_fog(rgb, depth, 3.0 / d, FRIDA_AIRLIGHT)).d_vis_m
            text = "no estimate" if got is None else f"{got:.1f} m ({_pct(got / d - 1.0, True)})"
            print(f"  {d:5.0f} m: {text}")
    return 0
