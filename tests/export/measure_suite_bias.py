"""Where the suite's low visibility comes from: the horizon's error against the inflection row's.

Not a test; run it to reproduce the decomposition in the README ("Visibility on roads it was not tuned
on"): `.venv/bin/python -m tests.export.measure_suite_bias [--count 48] [--seed 0] [--workers 2]
[--jsonl F] [--model M] [--indices I,J,...]` (about 6 s a drive on one core); with `--ablation [--only
NAME,NAME]` it renders 4 frames of each fog drive with one departure of the image from the
estimator's model undone at a time (`ABLATIONS`) and reports the inflection row's error for each;
`--with NAME` applies one of them to the drives of the decomposition, and with `--suite` the suite's
whole table (`fogsight eval visibility --suite`) is printed instead. `--record FILE [--with NAME]`
stores every drive's per-frame graph outputs (the rendering and the graph, the slow part); `--replay
FILE` runs them through today's tracker and advisory hold (`FogPipeline.advance`, about 2 s for 48
drives), prints the suite's table (the same as `--suite` on the same graph) and classifies every
unsafe settled frame by its cause (`CAUSES`): the shown estimate is the hold's stale figure (the
tracker no longer says so), the tracker's (its window's median, the frame's own fit safe) or the
frame's own fit too; the shown "no fog" is the hold's (the tracker sees fog, or nothing), the
tracker's unresolvable inflection point, or its window's "no fog" evidence (bands into the sky
without an inflection point, bands stopping below the horizon, inflection points at or above it).

d = 3/k with k = 2(v_i − v_h)/λ: an estimate too low is a separation v_i − v_h too large. The
renderer knows the truth per frame (`SceneDrive.horizon_at`: the pitch with its oscillation, the roll,
the principal point; the true k), hence the flat-world inflection row v_h + kλ/2 (λ = αH/cos θ with
the frame's true pitch). Each fog drive runs through the app's per-frame work (`FogPipeline`, as the
suite does); on its settled frames the separation's error splits into

* the horizon's error e_h = v_h(estimated) − v_h(true), of the horizon the frame's own fit used and of
  the tracker's filtered horizon;
* the inflection row's error e_i = v_i(estimated) − (v_h + kλ/2)(true), itself split into
  the geometry (the row where the rendered road under the band's centre column has the steepest
  ideal Koschmieder profile 1 − e^(−k t(v)), t the Euclidean ray length on the bent road, against
  the flat world's row) and the rest (the image: tone curve, clipped fog, A∞, texture, noise, the fit).

The separation's error is e_i − e_h (positive: too large, the estimate too low). Per drive the median
over its settled frames with an inflection point; per distance bin and camera class the median over
the drives, and the visibility error each part alone would cause: sep/(sep + part) − 1.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import pickle
import statistics
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from fogsight.export.cli import export_on_demand
from fogsight.export.evaluation.suite import (
    SUITE_FRAMES,
    SUITE_SETTLE,
    UNSAFE_RATIO,
    distance_bin,
    print_summary,
    run_drive,
    score_drive,
    summarise,
)
from fogsight.export.evaluation.suite import _estimator as suite_estimator
from fogsight.mobile_stub.scenes import DISTANCE_BINS_M, SceneDrive, draw_drive
from fogsight.runtime import physics
from fogsight.runtime.camera import Camera
from fogsight.runtime.daylight import daylight_problem
from fogsight.runtime.frames import conform_frame
from fogsight.runtime.models import resolve_model, set_exporter
from fogsight.runtime.pipeline import FogPipeline
from fogsight.runtime.visibility import VisibilityEstimator


def geometric_inflection(drive: SceneDrive, i: int, column: int) -> float | None:
    """The row of the steepest ideal profile 1 − e^(−k t(v)) in ``column`` of frame ``i`` (t: the
    Euclidean ray length to the bent road), sub-pixel; None when the road does not reach it."""
    dx, dy, dz = (c[:, column] for c in drive._rays(i))
    t = drive._road_hits(dx[:, None], dy[:, None], dz[:, None])[:, 0].astype(np.float64)
    road = t < 1e8
    if road.sum() < 5:
        return None
    ideal = np.where(road, 1.0 - np.exp(-drive.spec.k * t), 1.0)
    slope = -np.gradient(ideal)  # brighter towards the horizon: −dI/dv > 0 on the road
    slope[~road] = -np.inf
    slope[: np.argmax(road) + 2] = -np.inf  # not the rows at the road's far end
    v = int(np.argmax(slope))
    if not 0 < v < len(slope) - 1 or not np.isfinite(slope[v - 1]):
        return None
    s0, s1, s2 = slope[v - 1], slope[v], slope[v + 1]
    curvature = s0 - 2 * s1 + s2
    return float(v + (0.5 * (s0 - s2) / curvature if curvature < 0 else 0.0))


def _lam(spec, pitch_deg: float) -> float:
    return float(physics.lam(spec.focal_px, spec.mount_height_m, math.radians(pitch_deg)))


def measure_drive(job: tuple) -> dict | None:
    """One fog drive → its per-frame rows and the medians of its settled frames (None if clear)."""
    seed, index, model, frames, settle, name = job
    spec = _ablated(draw_drive(seed, index, frames), name)
    if spec.clear:
        return None
    drive = SceneDrive(spec, frames)
    width, height = spec.width, spec.height
    estimator = VisibilityEstimator(model, Camera(width, height, float(width), 0, 0, 1.5, 0.0), threads=1)
    pipeline = FogPipeline(spec.camera, estimator, threads=1)
    rows = []
    for i in range(frames):
        rgb, truth = drive.render(i)
        result = pipeline.process(i, i / 25.0, rgb)
        tracked, est = result.tracked, result.tracked.frame if result.tracked else None
        if i < settle or est is None:
            continue
        true_vh = truth["horizon_row"]
        true_sep = spec.k * _lam(spec, truth["pitch_deg"]) / 2.0
        row = {"frame": i, "true_vh": true_vh, "true_sep": true_sep, "vp_found": est.vp_found}
        row["e_h"] = est.v_h - true_vh
        row["e_h_tracked"] = tracked.horizon_row - true_vh
        if est.v_i is not None:
            column = round(0.5 * (est.band[0] + est.band[1]))
            geo = geometric_inflection(drive, i, column)
            row["e_i"] = est.v_i - (true_vh + true_sep)
            row["e_geometry"] = None if geo is None else geo - (true_vh + true_sep)
        if tracked.inflection_row is not None:
            row["e_sep_tracked"] = (tracked.inflection_row - tracked.horizon_row) - true_sep
        # The visibility's relative error at each stage: the frame's own, the tracker's, the shown one.
        for key, value in (
            ("d_frame", est.d_vis_m),
            ("d_tracked", tracked.visibility_m),
            ("d_shown", result.record.visibility_m),
        ):
            row[key] = None if value is None else value / spec.visibility_m - 1.0
        rows.append(row)

    def med(key):
        values = [r[key] for r in rows if r.get(key) is not None]
        return statistics.median(values) if values else None

    sep = spec.separation_px()
    out = {
        "index": index,
        "camera_class": spec.camera_class,
        "true_m": spec.visibility_m,
        "bin_m": distance_bin(spec.visibility_m),
        "separation_px": sep,
        "tone_contrast": spec.contrast,  # the strength of the drive's S-curve (0–0.5)
        "vp_share": sum(r["vp_found"] for r in rows) / max(len(rows), 1),
        "frames_with_vi": sum("e_i" in r for r in rows),
        **{key: med(key) for key in ("e_h", "e_h_tracked", "e_i", "e_geometry", "e_sep_tracked")},
        **{key: med(key) for key in ("d_frame", "d_tracked", "d_shown")},
    }
    with_vi = [r for r in rows if "e_i" in r]
    out["e_sep"] = statistics.median(r["e_i"] - r["e_h"] for r in with_vi) if with_vi else None
    out["e_image"] = (
        statistics.median(r["e_i"] - r["e_geometry"] for r in with_vi if r["e_geometry"] is not None)
        if any(r["e_geometry"] is not None for r in with_vi)
        else None
    )
    return out


def visibility_error(sep: float, part: float | None) -> float | None:
    """The relative visibility error a separation error ``part`` (px) alone causes."""
    if part is None or sep + part <= 0:
        return None
    return sep / (sep + part) - 1.0


def _median(values):
    values = [v for v in values if v is not None]
    return statistics.median(values) if values else None


def summary_rows(drives: list[dict]):
    """(name, drives, median of each part in px and as a visibility error) per bin and class."""
    groups = [(f"{b:g} m", [d for d in drives if d["bin_m"] == b]) for b in DISTANCE_BINS_M]
    groups.append(("all fog", drives))
    groups += [
        (c, [d for d in drives if d["camera_class"] == c])
        for c in sorted({d["camera_class"] for d in drives})
    ]
    for name, group in groups:
        group = [d for d in group if d["e_sep"] is not None]
        if not group:
            continue
        parts = {}
        for key, sign in (("e_h", -1.0), ("e_i", 1.0), ("e_geometry", 1.0), ("e_image", 1.0), ("e_sep", 1.0)):
            px = _median(d[key] for d in group)
            err = _median(
                visibility_error(d["separation_px"], None if d[key] is None else sign * d[key]) for d in group
            )
            parts[key] = (px, err)
        yield name, len(group), _median(d["separation_px"] for d in group), parts


def _fmt(value, scale=1.0, unit=""):
    return "-" if value is None else f"{scale * value:+.2f}{unit}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--count", type=int, default=48)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--model", default=None)
    parser.add_argument("--jsonl", default=None)
    parser.add_argument("--indices", default=None, help="comma-separated drive indices instead of --count")
    parser.add_argument(
        "--ablation", action="store_true", help="undo one departure of the image at a time (4 frames a drive)"
    )
    parser.add_argument("--only", default=None, help="with --ablation: comma-separated names of ABLATIONS")
    parser.add_argument("--with", dest="variant", default="as drawn", help="one of ABLATIONS, applied")
    parser.add_argument("--suite", action="store_true", help="the suite's table instead (every drive)")
    parser.add_argument(
        "--replay",
        default=None,
        help="a --record file through today's tracker and hold: the table and the unsafe frames' causes",
    )
    parser.add_argument(
        "--record", default=None, help="pickle every drive's per-frame graph outputs to this file"
    )
    args = parser.parse_args()
    set_exporter(export_on_demand)  # a missing cached model is exported first, as `fogsight` does
    model = str(resolve_model("visibility", args.model))
    indices = [int(i) for i in args.indices.split(",")] if args.indices else range(args.count)
    if args.replay:
        with open(args.replay, "rb") as f:
            recorded = pickle.load(f)
        drives = recorded["drives"]
        if args.indices:
            drives = [d for d in drives if d["spec"].index in set(indices)]
        with ProcessPoolExecutor(args.workers) as pool:
            replayed = list(pool.map(replay_job, [(d, model) for d in drives]))
        scores = [s for s, _ in replayed]
        print(f"the suite's table replayed from {args.replay} (the drives {recorded['variant']!r}):")
        print_summary(summarise(scores))
        fog_frames = sum(s["frames"] for s in scores if not s["clear"])
        print_causes([u for _, found in replayed for u in found], fog_frames)
        return
    if args.record:
        with ProcessPoolExecutor(args.workers) as pool:
            jobs = [(args.seed, i, model, args.variant) for i in indices]
            recorded = list(pool.map(record_drive, jobs))
        with open(args.record, "wb") as out:
            pickle.dump({"seed": args.seed, "variant": args.variant, "drives": recorded}, out)
        return
    if args.suite:
        with ProcessPoolExecutor(args.workers) as pool:
            jobs = [(args.seed, i, model, args.variant) for i in indices]
            drives = list(pool.map(suite_drive, jobs))
        print(f"the suite's table, the drives {args.variant!r}:")
        print_summary(summarise(drives))
        if args.jsonl:
            with open(args.jsonl, "w", encoding="utf-8") as out:
                out.writelines(json.dumps(d) + "\n" for d in drives)
        return
    if args.ablation:
        names = tuple(args.only.split(",")) if args.only else (*ABLATIONS, "all")
        with ProcessPoolExecutor(args.workers) as pool:
            jobs = [(args.seed, i, model, names) for i in indices]
            print_ablation([d for d in pool.map(ablate_drive, jobs) if d is not None], names)
        return
    jobs = [(args.seed, i, model, SUITE_FRAMES, SUITE_SETTLE, args.variant) for i in indices]
    with ProcessPoolExecutor(args.workers) as pool:
        drives = [d for d in pool.map(measure_drive, jobs) if d is not None]
    if args.jsonl:
        with open(args.jsonl, "w", encoding="utf-8") as out:
            for d in drives:
                out.write(json.dumps(d) + "\n")
    print(
        "per drive: median over the settled frames with an inflection point; then the median over drives\n"
        "px: + is a larger row (lower in the image); visibility: the error that part alone causes"
    )
    head = f"  {'group':<16} {'drives':>6} {'sep px':>7}"
    for label in ("horizon e_h", "inflection e_i", "  geometry", "  image", "separation"):
        head += f" {label:>17}"
    print(head)
    for name, count, sep, parts in summary_rows(drives):
        line = f"  {name:<16} {count:>6} {sep:7.1f}"
        for key in ("e_h", "e_i", "e_geometry", "e_image", "e_sep"):
            px, err = parts[key]
            line += f" {_fmt(px):>7} {_fmt(err, 100, '%'):>9}"
        print(line)
    print("median relative visibility error per bin (drive medians): the frame's own, tracked, shown")
    for b in DISTANCE_BINS_M:
        group = [d for d in drives if d["bin_m"] == b]
        stages = [_median(d[key] for d in group) for key in ("d_frame", "d_tracked", "d_shown")]
        print(f"  {b:5g} m  " + "  ".join(f"{_fmt(v, 100, '%'):>8}" for v in stages))
    print("median relative visibility error (the frame's own) by the strength of the drive's S-curve")
    for lo, hi in ((0.0, 1 / 6), (1 / 6, 1 / 3), (1 / 3, 0.5)):
        group = [d for d in drives if lo <= d["tone_contrast"] < hi]
        error = _median(d["d_frame"] for d in group)
        print(f"  {lo:.2f}–{hi:.2f}: {len(group)} drives, {_fmt(error, 100, '%')}")
    tracked = [d for d in drives if d["e_sep_tracked"] is not None]
    print(
        f"tracked separation error (median over {len(tracked)} drives): "
        f"{_fmt(_median(d['e_sep_tracked'] for d in tracked))} px; tracked horizon error "
        f"{_fmt(_median(d['e_h_tracked'] for d in drives))} px; frames whose fit used a vanishing point "
        f"{100 * _median(d['vp_share'] for d in drives):.0f} % (median over drives)"
    )


# -- which departure of the image moves the inflection row (--ablation) ------------------------------

# One departure from the estimator's model undone at a time (and all of them): the drive's spec fields.
ABLATIONS = {
    "as drawn": {},
    "tone = stated γ 2.2": {"tone_gamma": 2.2, "contrast": 0.0},
    "γ 2.2 with the S-curve": {"tone_gamma": 2.2},
    "the drawn γ without S-curve": {"contrast": 0.0},
    "fog not clipped": {"exposure": 0.8},
    "no blur/noise/JPEG": {
        "blur_px": 0.3,
        "shot_noise": 0.0,
        "read_noise": 0.0,
        "jpeg": 100,
        "vignette": 0.0,
    },
    "JPEG 100 only": {"jpeg": 100},
    "no sensor noise only": {"shot_noise": 0.0, "read_noise": 0.0},
    "blur 0.3 px only": {"blur_px": 0.3},
    "no vignetting only": {"vignette": 0.0},
    "uniform road": {
        "patch_amp": 0.0,
        "grain_amp": 0.0,
        "crack_every_m": math.inf,
        "shadow_share": 0.0,
        "wet": False,
    },
    "tone stated and no vignetting": {"tone_gamma": 2.2, "contrast": 0.0, "vignette": 0.0},
    "A∞ = sky": {},  # set per drive
    # The tone as stated, no vignetting, and the fog (or clear sky) exposed to at most
    # CONFIGURED_EXPOSURE of white, as an app can set a camera (set per drive).
    "configured camera": {},
    "no vehicles": {"vehicle_m": None, "oncoming": False},
}
ABLATION_FRAMES = (16, 20, 24, 28)
CONFIGURED_EXPOSURE = 0.9


def _ablated(spec, name: str):
    if name == "all":
        changes = {k: v for fields in ABLATIONS.values() for k, v in fields.items()}
        changes.update(ABLATIONS["tone = stated γ 2.2"])
        changes["airlight"] = spec.sky
        return dataclasses.replace(spec, **changes)
    if name == "A∞ = sky":
        return dataclasses.replace(spec, airlight=spec.sky)
    if name == "configured camera":
        exposure = min(spec.exposure, CONFIGURED_EXPOSURE)
        return dataclasses.replace(spec, **ABLATIONS["tone stated and no vignetting"], exposure=exposure)
    return dataclasses.replace(spec, **ABLATIONS[name])


def ablate_drive(job: tuple, names: tuple[str, ...] = (*ABLATIONS, "all")) -> dict | None:
    """One fog drive → per ablation the median over ABLATION_FRAMES of e_i (px) and of the frame's
    visibility error (None without an estimate)."""
    seed, index, model, *rest = job
    names = tuple(rest[0]) if rest else names
    drawn = draw_drive(seed, index, SUITE_FRAMES)
    if drawn.clear:
        return None
    estimator = VisibilityEstimator(model, drawn.camera, threads=1)
    out = {"index": index, "bin_m": distance_bin(drawn.visibility_m), "separation_px": drawn.separation_px()}
    for name in names:
        spec = _ablated(drawn, name)
        drive = SceneDrive(spec, SUITE_FRAMES)
        e_i, d = [], []
        for i in ABLATION_FRAMES:
            rgb, truth = drive.render(i)
            est = estimator(rgb)
            if est.v_i is None:
                continue
            true_sep = spec.k * _lam(spec, truth["pitch_deg"]) / 2.0
            e_i.append(est.v_i - (truth["horizon_row"] + true_sep))
            if est.d_vis_m is not None:
                d.append(est.d_vis_m / spec.visibility_m - 1.0)
        out[name] = (_median(e_i), _median(d))
    return out


def suite_drive(job: tuple) -> dict:
    """The suite's scores of one drive (clear ones too) with the ablation ``name`` applied."""
    seed, index, model, name = job
    spec = _ablated(draw_drive(seed, index, SUITE_FRAMES), name)
    return run_drive(seed, index, model, spec=spec)


def print_ablation(drives: list[dict], names: tuple[str, ...]) -> None:
    print(
        "inflection error e_i (px) / the frame's visibility error, median over drives, one departure undone"
    )
    print(f"  {'bin':<8}" + "".join(f" {n:>22}" for n in names))
    groups = [(f"{b:g} m", [d for d in drives if d["bin_m"] == b]) for b in DISTANCE_BINS_M]
    for label, group in [*groups, ("all fog", drives)]:
        if not group:
            continue
        cells = []
        for n in names:
            px, err = _median(d[n][0] for d in group), _median(d[n][1] for d in group)
            cells.append(f"{_fmt(px)} {_fmt(err, 100, '%')}")
        print(f"  {label:<8}" + "".join(f" {c:>22}" for c in cells))


# -- recorded graph outputs (--record FILE), replayed through the temporal logic -----------------------


def record_drive(job: tuple) -> dict:
    """One drive (clear ones too) with the variant ``name`` → its spec and, per frame, the graph's raw
    outputs or the daylight check's reason (the frame is then not measured): what `FogPipeline.process`
    computes before the temporal filters, so the tracker and the hold can be replayed without rendering."""
    seed, index, model, name = job
    spec = _ablated(draw_drive(seed, index, SUITE_FRAMES), name)
    drive = SceneDrive(spec, SUITE_FRAMES)
    estimator = suite_estimator(model).with_camera(spec.camera)
    frames = []
    for i in range(SUITE_FRAMES):
        rgb, _ = drive.render(i)
        frame, _ = conform_frame(rgb, spec.camera)
        problem = daylight_problem(frame)
        frames.append(problem if problem is not None else estimator.run(frame))
    return {"spec": spec, "frames": frames}


def frame_verdict(estimate, height: int) -> str:
    """What one integrated frame says: "fog" (an inflection point below the horizon), "above" (one at
    or above it), "sky" (a band into the sky without one), "below" (a band stopping below the
    horizon), "ambiguous" (a band into the sky whose best fit has no error minimum) or "none" (no
    band)."""
    if estimate.valid:
        return "fog" if estimate.fog else "above"
    if estimate.ambiguous:
        return "ambiguous"
    if estimate.band_top >= height - 1:
        return "none"
    return "sky" if estimate.band_top <= estimate.v_h else "below"


# Causes of an unsafe settled frame (`unsafe_causes`), in the order they are tested.
CAUSES = (
    "estimate: the hold's stale figure",
    "estimate: the tracker's window",
    "estimate: the frame's fit",
    "no fog: the hold's stale 'no fog' (the tracker sees fog)",
    "no fog: the hold's 'no fog' (the tracker measures nothing)",
    "no fog: unresolvable (v_i − v_h < 3 px)",
    "no fog: tracked inflection at or above the horizon",
    "no fog: bands into the sky without an inflection point",
    "no fog: bands stopping below the horizon",
    "no fog: inflection points at or above the horizon",
)


def replay_drive(recorded: dict, model: str, settle: int = SUITE_SETTLE) -> tuple[dict, list[tuple]]:
    """A recorded drive through `FogPipeline.advance` (today's tracker and hold) → its suite scores
    (`score_drive`, as `run_drive` gives them) and per unsafe settled frame (frame, cause, drive)."""
    spec = recorded["spec"]
    pipeline = FogPipeline(spec.camera, suite_estimator(model), threads=1)
    window = pipeline.tracker.separation._values.maxlen
    verdicts, records, unsafe = [], [], []
    for i, outputs in enumerate(recorded["frames"]):
        result = pipeline.advance(i, i / 25.0, outputs)
        records.append(result.record)
        if not isinstance(outputs, str):
            verdicts.append(frame_verdict(result.tracked.frame, spec.height))
        r, truth = result.record, spec.visibility_m
        shown = r.visibility_m if r.visibility_m is not None else r.visibility_at_least_m
        if i < settle or shown is None or shown <= UNSAFE_RATIO * truth:
            continue
        unsafe.append((i, unsafe_cause(result, verdicts[-window:], truth), spec.index))
    return score_drive(spec, records, settle), unsafe


def unsafe_cause(result, verdicts: list[str], truth: float) -> str:
    """Why the frame's shown advisory (an estimate or a bound above 1.2 × ``truth``) is unsafe: see
    CAUSES. ``verdicts``: `frame_verdict` of the frames in the tracker's window."""
    tracked, over = result.tracked, UNSAFE_RATIO * truth
    if result.record.visibility_m is not None:
        if tracked.visibility_m is None or tracked.visibility_m <= over:
            return CAUSES[0]
        own = tracked.frame.d_vis_m
        return CAUSES[2] if own is not None and own > over else CAUSES[1]
    if tracked.visibility_m is not None and tracked.advisory.visibility_m is not None:
        return CAUSES[3]
    if tracked.inflection_row is not None:
        return CAUSES[5] if tracked.inflection_row > tracked.horizon_row else CAUSES[6]
    if not tracked.measured:
        return CAUSES[4]
    evidence = {v: verdicts.count(v) for v in ("sky", "below", "above")}
    kind = max(evidence, key=evidence.get)  # the tracker's "no fog" evidence: its window's verdicts
    return {"sky": CAUSES[7], "below": CAUSES[8], "above": CAUSES[9]}[kind]


def replay_job(job: tuple) -> tuple[dict, list[tuple]]:
    recorded, model = job
    return replay_drive(recorded, model)


def print_causes(unsafe: list[tuple], settled_fog_frames: int) -> None:
    total = len(unsafe)
    print(f"unsafe settled frames: {total} of {settled_fog_frames} fog frames, by cause:")
    for cause in CAUSES:
        hits = [u for u in unsafe if u[1] == cause]
        if hits:
            drives = sorted({u[2] for u in hits})
            print(
                f"  {cause:<58} {len(hits):4d} ({100 * len(hits) / settled_fog_frames:4.1f} % of fog frames)"
                f"  drives {','.join(map(str, drives))}"
            )


if __name__ == "__main__":
    main()
