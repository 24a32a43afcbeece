"""`fogsight eval visibility` and `fogsight bench visibility`: the visibility estimator's numbers.

The estimation itself runs as on the device: the exported graph in onnxruntime through
`fogsight.runtime.visibility` (the tracker over a drive; per-frame estimates on independent images).
This module only generates the drives, reads the data and prints the tables.
"""

from __future__ import annotations

import dataclasses
import math
import re
import statistics
from pathlib import Path

import cv2
import numpy as np

from fogsight.mobile_stub.synth import K_MAX, SynthDrive
from fogsight.runtime.camera import DEFAULT_CAMERA, Camera, load_camera
from fogsight.runtime.errors import FogsightError
from fogsight.runtime.images import read_image
from fogsight.runtime.models import resolve_model
from fogsight.runtime.physics import FOG_CLASS_BOUNDS, fog_category, koschmieder, visibility_from_extinction
from fogsight.runtime.visibility import VisibilityEstimator, VisibilityTracker

EVAL_KS = (0.01, 0.015, 0.02, 0.03, 0.045, 0.06, 0.09, 0.12, 0.15, 0.0)
CLASS_BOUNDS_M = tuple(bound for bound, _ in FOG_CLASS_BOUNDS if bound > 0)
TARGET_RANGE_M = (30.0, 300.0)
TARGET_RELATIVE_ERROR = 0.05
BOUNDARY_MARGIN = 0.10
UNSAFE_OVERESTIMATE = 0.20

FRIDA_FOLDERS = ("hazy_U080", "hazy_K080", "hazy_L080", "hazy_M080")
FRIDA_VISIBILITY_M = 80.0
FRIDA_TARGET = 0.10  # homogeneous fog: median within 10 % of 80 m


# -- generated drives -----------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class DriveResult:
    k: float
    true_m: float  # inf for the clear drive
    estimate_m: float  # median over the settled frames (inf: no fog / beyond the resolvable distance)
    relative_error: float | None
    class_accuracy: float  # settled frames in the true class ("at least B m": right when the truth is)
    unsafe_share: float  # settled frames overestimating the visibility by more than 20 %
    no_fog_share: float  # settled frames without fog and without a speed limit
    frames: int


def _near_boundary(visibility_m: float) -> bool:
    return any(abs(visibility_m / bound - 1.0) <= BOUNDARY_MARGIN for bound in CLASS_BOUNDS_M)


def evaluate_drive(
    estimator: VisibilityEstimator, camera: Camera, k: float, frames: int, settle: int, seed: int
) -> DriveResult:
    """Run a tracker over one generated drive; statistics over the frames after the first `settle`."""
    drive = SynthDrive(camera, k, frames, seed=seed)
    tracker = VisibilityTracker(estimator, camera)
    true_m = visibility_from_extinction(k)
    true_class = fog_category(true_m)
    estimates, right_class, unsafe, no_fog = [], 0, 0, 0
    for i in range(frames):
        rgb, _ = drive.render(i)
        state = tracker.update(rgb)
        if i < settle:
            continue
        estimate = state.visibility_m if state.visibility_m is not None else math.inf
        estimates.append(estimate)
        bound = state.advisory.visibility_at_least_m
        # "At least B m" is right when the truth is at least B (its class is the densest one possible).
        right_class += true_m >= bound if bound is not None else state.advisory.category == true_class
        unsafe += estimate > (1.0 + UNSAFE_OVERESTIMATE) * true_m
        no_fog += (not state.fog) and not state.advisory.limited
    n = len(estimates)
    median = statistics.median(estimates) if n else math.nan
    relative = median / true_m - 1.0 if math.isfinite(true_m) and n else None
    share = (lambda count: count / n) if n else (lambda count: math.nan)
    return DriveResult(k, true_m, median, relative, share(right_class), share(unsafe), share(no_fog), n)


def _metres(value: float) -> str:
    return "none" if math.isinf(value) else ("-" if math.isnan(value) else f"{value:.1f}")


def print_drive_table(results: list[DriveResult], frames: int, settle: int) -> None:
    print(f"generated drives: {frames} frames each, statistics over frames {settle}..{frames - 1}")
    heads = ("true m", 7), ("est. m", 7), ("rel.err", 8), ("class ok", 8), ("unsafe", 7), ("no fog", 7)
    print(f"  {'k 1/m':>6} " + " ".join(f"{name:>{width}}" for name, width in heads))
    for r in results:
        error = "-" if r.relative_error is None else f"{100 * r.relative_error:+.1f}%"
        no_fog = f"{100 * r.no_fog_share:.0f}%" if math.isinf(r.true_m) else "-"
        print(
            f"  {r.k:6.3f} {_metres(r.true_m):>7} {_metres(r.estimate_m):>7} {error:>8} "
            f"{100 * r.class_accuracy:7.0f}% {100 * r.unsafe_share:6.0f}% {no_fog:>7}"
        )


def drive_targets(results: list[DriveResult]) -> list[tuple[str, bool | None, str]]:
    """(target, met (None: nothing to judge), detail) for the issue's three targets."""
    lo, hi = TARGET_RANGE_M
    in_range = [r for r in results if lo <= r.true_m <= hi]
    worst = max((abs(r.relative_error) for r in in_range if r.relative_error is not None), default=None)
    ok = bool(in_range) and all(
        r.relative_error is not None and abs(r.relative_error) <= TARGET_RELATIVE_ERROR for r in in_range
    )
    judged = [r for r in results if math.isfinite(r.true_m) and not _near_boundary(r.true_m)]
    wrong = [r for r in judged if r.class_accuracy < 1.0]
    clear = [r for r in results if math.isinf(r.true_m)]
    return [
        (
            f"median relative error <= {100 * TARGET_RELATIVE_ERROR:.0f} % from {lo:g} to {hi:g} m",
            ok if in_range else None,
            f"worst {100 * worst:.1f} % over {len(in_range)} drives" if worst is not None else "no drive",
        ),
        (
            f"no class error away from class boundaries (±{100 * BOUNDARY_MARGIN:.0f} %)",
            not wrong if judged else None,
            f"{len(judged) - len(wrong)} of {len(judged)} drives always right"
            + (f"; wrong: {', '.join(f'k={r.k:g}' for r in wrong)}" if wrong else ""),
        ),
        (
            "the clear drive says no fog",
            all(r.no_fog_share == 1.0 for r in clear) if clear else None,
            f"{100 * clear[0].no_fog_share:.0f} % of its settled frames" if clear else "no clear drive",
        ),
    ]


def _verdict(met: bool | None) -> str:
    return "not judged" if met is None else ("met" if met else "missed")


def parse_ks(text: str) -> tuple[float, ...]:
    try:
        ks = tuple(float(v) for v in text.split(",") if v.strip())
    except ValueError:
        raise FogsightError(f"--ks must be comma-separated numbers, got {text!r}") from None
    if not ks or any(not 0.0 <= k <= K_MAX for k in ks):
        raise FogsightError(f"--ks must list extinction coefficients in [0, {K_MAX}] 1/m, got {text!r}")
    return ks


# -- FRIDA ----------------------------------------------------------------------------------------


def frida_camera(folder: str | Path) -> Camera:
    """The camera of FRIDA from its Calibration.txt (pixel size, focal length, height, axis angle).

    Calibration.txt's angle of −2 degrees points the camera axis above the road plane: in the
    project's convention (positive looking down) that is pitch_deg = −2, a horizon below the centre.
    The principal point is the image centre (pixel-centre convention: (W − 1)/2, (H − 1)/2).
    """
    path = Path(folder) / "Calibration.txt"
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError as error:
        raise FogsightError(
            f"{path}: cannot read the FRIDA calibration ({error.strerror or error})"
        ) from None

    def number(pattern: str, what: str) -> list[float]:
        found = re.search(pattern, text, re.IGNORECASE)
        if not found:
            raise FogsightError(f"{path}: no {what} in the calibration")
        return [float(v) for v in found.groups()]

    height, width = number(r"Image size:\s*(\d+)\s*x\s*(\d+)", "image size")
    mount = number(r"height with respect to road:\s*([\d.]+)", "camera height")[0]
    pixel_um = number(r"size of the pixel:\s*([\d.]+)", "pixel size")[0]
    focal_mm = number(r"Focal len\w*:\s*([\d.]+)", "focal length")[0]
    angle = number(r"camera axis and the road plan\w* is\s*([-−+]?[\d.]+)", "axis angle")
    width, height = int(width), int(height)
    return Camera(
        width=width,
        height=height,
        focal_px=focal_mm * 1000.0 / pixel_um,
        cx=(width - 1) / 2,
        cy=(height - 1) / 2,
        mount_height_m=mount,
        pitch_deg=angle[0],
    )


def road_plane(depth_m: np.ndarray, camera: Camera) -> tuple[float, float, float] | None:
    """λ, v_h and the largest relative residual of the road plane 1/d = (v − v_h)/λ fitted to one
    depth map (m, inf: sky) at the principal point's column (±5 columns, their median), from 20 rows
    below the camera's horizon down; None where 1/d does not grow down the rows."""
    v = np.arange(math.ceil(camera.horizon_row()) + 20, camera.height, dtype=np.float64)
    u = round(camera.cx)
    inverse = 1.0 / np.median(depth_m[v.astype(int), u - 5 : u + 5].astype(np.float64), axis=1)
    slope, offset = np.polyfit(v, inverse, 1)
    if slope <= 0:
        return None
    residual = float(np.abs(inverse - (slope * v + offset)).max() / inverse.mean())
    return 1.0 / slope, -offset / slope, residual


def frida_depth_check(folder: str | Path, camera: Camera) -> tuple[float, float] | None:
    """λ and v_h of the road fitted to FRIDA's depth maps (`road_plane`), as medians over the scenes;
    None without depth maps."""
    lams, rows = [], []
    for path in sorted((Path(folder) / "depth_cm").glob("*.png")):
        depth = frida_depth_m(path)
        if depth.shape[:2] != (camera.height, camera.width):
            continue
        plane = road_plane(depth, camera)
        if plane is not None:
            lams.append(plane[0])
            rows.append(plane[1])
    if not lams:
        return None
    return float(np.median(lams)), float(np.median(rows))


@dataclasses.dataclass(frozen=True)
class FridaResult:
    folder: str
    images: int
    estimates: list[float]  # the images' d_vis, m (those with an estimate)
    road_fog_m: list[float | None] = dataclasses.field(default_factory=list)  # per estimate: `road_fog`'s

    @property
    def median_m(self) -> float | None:
        return statistics.median(self.estimates) if self.estimates else None

    @property
    def relative_error(self) -> float | None:
        median = self.median_m
        return None if median is None else median / FRIDA_VISIBILITY_M - 1.0

    @property
    def road_fog_error(self) -> float | None:
        """Median of each estimate against the visibility of its own image's `road_fog`."""
        errors = [e / r - 1.0 for e, r in zip(self.estimates, self.road_fog_m, strict=True) if r is not None]
        return statistics.median(errors) if errors else None


def road_fog(hazy: np.ndarray, clear: np.ndarray, depth_m: np.ndarray) -> tuple[float, float]:
    """The homogeneous fog that best explains a hazy image from its clear one and its depth on the
    lower half (the road and what stands on it, within 300 m): k (1/m) and A∞ (grey levels) of
    I = C e^(−k d) + A∞ (1 − e^(−k d)) fitted on BT.601 grey levels with a soft-L1 loss (5 levels).

    FRIDA's heterogeneous fogs (K080, M080) are labelled with the visibility of their mean fog,
    80 m; the road half of their images sees a thinner one, so this is the reference an estimate
    made on the road can be held to. (H, W, 3) uint8 RGB twice, (H, W) depth in m (inf: sky)."""
    from scipy.optimize import least_squares

    grey_hazy, grey_clear = (cv2.cvtColor(x, cv2.COLOR_RGB2GRAY).astype(np.float64) for x in (hazy, clear))
    use = np.isfinite(depth_m) & (depth_m > 0) & (depth_m < 300.0)
    use[: depth_m.shape[0] // 2] = False
    i, c, d = grey_hazy[use], grey_clear[use], depth_m[use].astype(np.float64)

    def residual(p: np.ndarray) -> np.ndarray:
        return i - koschmieder(c, p[1], p[0], d)

    fit = least_squares(residual, [0.03, 230.0], loss="soft_l1", f_scale=5.0, bounds=([1e-4, 0], [1.0, 512]))
    return float(fit.x[0]), float(fit.x[1])


def frida_depth_m(path: Path) -> np.ndarray:
    """A FRIDA depth map (16-bit PNG in cm, the sky clipped at 65535) in m, the sky at inf."""
    depth = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if depth is None:
        raise FogsightError(f"{path}: not a readable depth map")
    return np.where(depth >= 65535, np.inf, depth.astype(np.float32) / 100.0)


def evaluate_frida(estimator: VisibilityEstimator, folder: str | Path) -> list[FridaResult]:
    """Per-frame estimates, image by image (different scenes: no temporal filter), per fog folder;
    with each estimate the visibility of its image's `road_fog` where the clear image and the depth
    map are there."""
    folder = Path(folder)
    results = []
    for name in FRIDA_FOLDERS:
        paths = sorted((folder / name).glob("*.png"))
        estimates, references = [], []
        for path in paths:
            hazy = read_image(path)
            estimate = estimator(hazy)
            if estimate.d_vis_m is None:
                continue
            estimates.append(estimate.d_vis_m)
            number = path.stem.split("-")[-1]
            clear, depth = folder / "clear" / f"LIma-{number}.png", folder / "depth_cm" / f"Dmap-{number}.png"
            if clear.is_file() and depth.is_file():
                k, _ = road_fog(hazy, read_image(clear), frida_depth_m(depth))
                references.append(visibility_from_extinction(k))
            else:
                references.append(None)
        results.append(FridaResult(name, len(paths), estimates, references))
    return results


def print_frida(results: list[FridaResult], camera: Camera, check: tuple[float, float] | None) -> None:
    print(
        f"FRIDA: camera from Calibration.txt: focal_px {camera.focal_px:.1f}, H {camera.mount_height_m:g} m, "
        f"pitch {camera.pitch_deg:+g} deg: horizon row {camera.horizon_row():.1f}, lambda {camera.lam():.1f}"
    )
    if check is not None:
        print(f"  depth maps (road at the centre column): horizon row {check[1]:.1f}, lambda {check[0]:.1f}")
    print(
        f"  per-frame estimates against the labelled {FRIDA_VISIBILITY_M:g} m, and against the fog on each "
        "image's road half (road_fog: fitted from its clear image and depth map)"
    )
    print(
        f"  {'folder':<10} {'estimates':>9} {'median m':>9} {'error':>7} {'road fog':>9}   all estimates, m"
    )
    for r in results:
        median = "-" if r.median_m is None else f"{r.median_m:.1f}"
        error = "-" if r.relative_error is None else f"{100 * r.relative_error:+.1f}%"
        road = "-" if r.road_fog_error is None else f"{100 * r.road_fog_error:+.1f}%"
        values = " ".join(f"{v:.0f}" for v in sorted(r.estimates))
        print(
            f"  {r.folder:<10} {len(r.estimates):>4} / {r.images:<2} {median:>9} {error:>7} {road:>9}"
            f"   {values}"
        )
    homogeneous = next((r for r in results if r.folder == "hazy_U080"), None)
    if homogeneous is not None:
        met = homogeneous.relative_error is not None and abs(homogeneous.relative_error) <= FRIDA_TARGET
        print(f"target: hazy_U080 median within {100 * FRIDA_TARGET:.0f} % of 80 m: {_verdict(met)}")


# -- the commands ---------------------------------------------------------------------------------


def eval_visibility(
    *,
    frames: int = 60,
    settle: int = 15,
    camera: str | None = None,
    model: str | None = None,
    frida: str | None = None,
    threads: int | None = None,
    seed: int = 0,
    ks: str | None = None,
    suite: int | None = None,
    **suite_options,
) -> int:
    """``fogsight eval visibility``: the generated flat-world drives (and FRIDA's fogs); with ``suite``
    the randomised suite instead (`fogsight.export.evaluation.suite.eval_suite`, given ``model``,
    ``frida``, ``threads``, ``seed`` and ``suite_options``)."""
    if suite is not None:
        from .suite import eval_suite

        return eval_suite(suite, seed=seed, model=model, frida=frida, threads=threads, **suite_options)
    given = [f"--{name}" for name, value in suite_options.items() if value is not None]
    if given:  # never silently ignored
        raise FogsightError(f"{', '.join(given)}: only with --suite")
    if frames < 1 or not 0 <= settle < frames:
        raise FogsightError("--frames must be >= 1 and --settle in 0..frames-1")
    cam = load_camera(camera) if camera else DEFAULT_CAMERA
    model = resolve_model("visibility", model)
    chosen_ks = parse_ks(ks) if ks else EVAL_KS
    estimator = VisibilityEstimator(model, cam, threads)
    results = [evaluate_drive(estimator, cam, k, frames, settle, seed + i) for i, k in enumerate(chosen_ks)]
    print_drive_table(results, frames, settle)
    print("targets:")
    for target, met, detail in drive_targets(results):
        print(f"  {target}: {_verdict(met)} ({detail})")
    if frida:
        folder = Path(frida)
        if not folder.is_dir():
            raise FogsightError(f"{folder}: no FRIDA folder there")
        frida = frida_camera(folder)
        results = evaluate_frida(VisibilityEstimator(model, frida, threads), folder)
        print_frida(results, frida, frida_depth_check(folder, frida))
    return 0
