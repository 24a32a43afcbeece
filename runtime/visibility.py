"""Visibility on the device: the per-frame graph in onnxruntime, its temporal integration and the advisory.

`VisibilityEstimator` runs the exported per-frame graph (fog detection, horizon, inflection row) on one
frame with the camera of a ``camera.toml``; `VisibilityTracker` integrates its estimates over a drive
(Negru & Nedevschi 2014):

* the horizon is the vanishing point with the highest consensus score over the last N frames
  (`HorizonFilter`), the calibrated one until a frame gives a vanishing point;
* the inflection row is filtered robustly over the last M valid frames (`InflectionFilter`, a median)
  and holds through frames without an estimate (no band, no inflection point);
* k and d_vis are recomputed from the filtered rows with θ from the filtered horizon
  (``Camera.visibility_from_inflection``), then the fog class and the safe speed (`advise`), with
  ``visibility_at_least_m`` beyond what the camera resolves.

The inflection row is filtered as its separation from the horizon the frame's own fit used
(``v_i − v_h`` of that frame) and placed below the filtered horizon: the car's pitch moves both rows
together by several pixels, and a median of raw rows taken against a horizon from another frame
would carry that motion into d_vis. The distance depends only on that separation (and weakly on θ).

numpy and onnxruntime only: this module runs on the device install.
"""

from __future__ import annotations

import copy
import math
from collections import deque
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .advisory import Advisory, FogCategory, advise, resolvable_visibility_m
from .camera import Camera
from .errors import FogsightError
from .session import open_session
from .spec import VISIBILITY
from .temporal import HorizonFilter, InflectionFilter

# Half a row: v_i and v_h are each found to about that (README "What the camera can resolve").
ROW_QUANTUM_PX = 0.5
# The consensus a vanishing point needs when the estimator states none (a test's stand-in); a model's
# own value is the hyper-parameter in its metadata.
DEFAULT_MIN_VP_LINES = 3.0


@dataclass(frozen=True)
class FrameVisibility:
    """The per-frame graph's estimate, SI units (rows in px, k in 1/m, d_vis in m).

    ``v_h`` is the horizon the frame's fit used: its vanishing point's row when ``vp_found``, else the
    calibrated one. ``v_i``, ``fit_error``, ``road`` and ``airlight`` are ``None`` without a valid
    inflection point; ``k_per_m`` and ``d_vis_m`` are ``None`` without fog.
    """

    v_h: float
    vp_score: float
    vanishing_point: tuple[float, float]
    vp_found: bool
    band: tuple[int, int]
    band_top: int
    valid: bool
    fog: bool
    v_i: float | None
    fit_error: float | None
    road: float | None
    airlight: float | None
    k_per_m: float | None
    d_vis_m: float | None
    # (H,) the band's smoothed per-row median grey level the fit used, NaN above the band; None from
    # a model without that output. For the screen.
    profile: np.ndarray | None = None
    # A band into the sky whose best fit has no error minimum: no inflection point, no evidence of no fog.
    ambiguous: bool = False

    @property
    def separation_px(self) -> float | None:
        """``v_i − v_h`` of this frame (px), ``None`` without an inflection point."""
        return None if self.v_i is None else self.v_i - self.v_h


class VisibilityEstimator:
    """One onnxruntime session of the visibility graph, fed the camera of a ``camera.toml``.

    ``estimator(frame)`` with an (H, W, 3) uint8 RGB frame of the camera's size → `FrameVisibility`.
    """

    def __init__(self, model: str | Path, camera: Camera, threads: int | None = None):
        self.session, self.metadata = open_session(model, VISIBILITY.graph, threads)
        self.camera = camera
        self.min_side = self.metadata.min_side
        self.min_vp_lines = float(self.metadata["hyper"]["min_vp_lines"])
        self._camera_feed = self.metadata.feed("camera", camera)
        self._outputs = list(self.metadata.outputs)

    def with_camera(self, camera: Camera) -> VisibilityEstimator:
        """The same session fed another camera (the camera values are graph inputs): no reload."""
        other = copy.copy(self)
        other.camera = camera
        other._camera_feed = self.metadata.feed("camera", camera)
        return other

    def run(self, frame: np.ndarray) -> dict[str, np.ndarray]:
        """The graph's raw outputs for one frame, by name."""
        if not isinstance(frame, np.ndarray) or frame.dtype != np.uint8 or frame.ndim != 3:
            raise FogsightError("frame must be an (H, W, 3) uint8 RGB array")
        height, width, channels = frame.shape
        if channels != 3:
            raise FogsightError(f"frame must have 3 channels (RGB), got {channels}")
        if (width, height) != (self.camera.width, self.camera.height):
            raise FogsightError(
                f"frame is {width}×{height} px but the camera is {self.camera.width}×{self.camera.height}"
            )
        if min(height, width) < self.min_side:
            raise FogsightError(f"frame is {width}×{height} px; the graph needs {self.min_side} px a side")
        feed = {self.metadata.frame: np.ascontiguousarray(frame), **self._camera_feed}
        values = self.session.run(self._outputs, feed)
        return dict(zip(self._outputs, values, strict=True))

    def __call__(self, frame: np.ndarray) -> FrameVisibility:
        return frame_visibility(self.run(frame), self.min_vp_lines)


def frame_visibility(
    out: dict[str, np.ndarray], min_vp_lines: float = DEFAULT_MIN_VP_LINES
) -> FrameVisibility:
    """The typed per-frame result from the graph's outputs."""
    valid = bool(out["valid"])
    fog = bool(out["fog"])
    d_vis = float(out["d_vis"])
    score = float(out["vp_score"])
    u, v = (float(x) for x in np.asarray(out["vanishing_point"]).reshape(2))
    left, right = (int(x) for x in np.asarray(out["band"]).reshape(2))
    return FrameVisibility(
        v_h=float(out["v_h"]),
        vp_score=score,
        vanishing_point=(u, v),
        vp_found=score >= min_vp_lines,
        band=(left, right),
        band_top=int(out["band_top"]),
        valid=valid,
        fog=fog,
        v_i=float(out["v_i"]) if valid else None,
        fit_error=float(out["fit_error"]) if valid else None,
        road=float(out["road"]) if valid else None,
        airlight=float(out["airlight"]) if valid else None,
        k_per_m=float(out["k"]) if fog else None,
        d_vis_m=d_vis if fog and math.isfinite(d_vis) else None,
        profile=_profile(out.get("profile")),
        ambiguous=bool(out.get("ambiguous", False)),
    )


def says_no_fog(estimate: FrameVisibility, height: int) -> bool:
    """Whether the frame itself is evidence of no fog: its inflection point is not below the horizon,
    or it has a road band without one — one that stops below the horizon (Hautière's criterion: in
    fog the road region merges into the sky) or one whose profile into the sky is no Koschmieder
    curve (a clear sky's step fails the fit's residual test). A frame without a band measured nothing,
    and so did one whose best fit has no error minimum (``ambiguous``): neither fog nor clear air.

    On the randomised suite (README "Visibility on roads it was not tuned on") bands that enter the
    sky without an inflection point are 5 % of the fog drives' settled frames and every frame of 2 of
    10 clear drives: counting them as nothing measured took those clear drives to "unknown" (80 %
    "no fog", below the 99 % target); counting them as "no fog" leaves them unsafe in fog."""
    if estimate.valid:
        return not estimate.fog
    if estimate.ambiguous:  # a fit of the sky's profile that is no inflection point, nor a clear step
        return False
    return estimate.band_top < height - 1  # the graph's band_top without a band is the last row


def _profile(values: np.ndarray | None) -> np.ndarray | None:
    """The graph's profile output (-1 where there is none) with NaN where there is none."""
    if values is None:
        return None
    profile = np.asarray(values, dtype=np.float32).reshape(-1).copy()
    profile[profile < 0] = np.nan
    return profile


@dataclass(frozen=True)
class TrackedVisibility:
    """The integrated estimate after one frame, SI units.

    ``horizon_row`` and ``inflection_row`` are the filtered rows (px); ``k_per_m`` and
    ``visibility_m`` are computed from them (``None`` without fog); ``advisory`` carries the fog class,
    the safe speed and ``visibility_at_least_m`` when the visibility is beyond ``resolvable_m``.
    """

    frame: FrameVisibility
    horizon_row: float
    horizon_from_calibration: bool
    horizon_consensus: float
    horizon_age_frames: int
    inflection_row: float | None
    inflection_valid_in_window: int
    inflection_age_frames: int
    fog: bool
    k_per_m: float | None
    visibility_m: float | None
    resolvable_m: float
    advisory: Advisory

    @property
    def measured(self) -> bool:
        """An estimate, or frames that say "no fog"; False: class "unknown" (nothing measured)."""
        return self.advisory.category is not FogCategory.UNKNOWN

    @property
    def visibility_at_least_m(self) -> float | None:
        return self.advisory.visibility_at_least_m


class VisibilityTracker:
    """Temporal integration of per-frame estimates: filtered horizon and inflection row, then advisory.

    ``estimator`` is a `VisibilityEstimator` (or any callable frame → `FrameVisibility`, for tests);
    ``update(frame)`` runs it, ``integrate(estimate)`` takes a per-frame estimate directly.

    The frames of the inflection window vote: the filtered inflection row is reported only while
    the frames with an inflection point below the horizon are at least as many as those that say
    "no fog" (`says_no_fog`). The median of the valid rows alone would report one frame's fit
    through a window of clear frames (and the hold would then confirm it: every tracked frame says
    fog), so a clear day's occasional fit of its sky's step would set the advisory.

    Args:
        camera: the camera of the frames (λ, the calibrated horizon, the resolvable distance).
        horizon_window: N, frames over which the best vanishing point is kept (default 3 s at 25 fps).
        inflection_window: M, valid frames in the median of the inflection row.
        max_hold: frames an inflection estimate holds without a new valid one.
        min_consensus: least vanishing-point score that sets the horizon.
        friction: "wet", "dry" or a coefficient, for the safe speed.
        min_valid: frames of the inflection window that must give a value before it is reported;
            without a reported inflection row, frames of that window that must say "no fog"
            (`says_no_fog`) before "no fog" is shown, else the class is "unknown" (nothing measured).
    """

    def __init__(
        self,
        estimator,
        camera: Camera,
        *,
        horizon_window: int = 75,
        inflection_window: int = 15,
        max_hold: int = 125,
        min_consensus: float | None = None,
        friction: float | str = "wet",
        min_valid: int = 1,
    ):
        self.estimator = estimator
        self.camera = camera
        self.friction = friction
        if min_consensus is None:
            min_consensus = float(getattr(estimator, "min_vp_lines", DEFAULT_MIN_VP_LINES))
        self.horizon = HorizonFilter(camera.horizon_row(), horizon_window, min_consensus)
        self.separation = InflectionFilter(inflection_window, max_hold, min_valid)
        self.min_valid = min_valid
        # The window's votes: frames that say "no fog", frames with an inflection point below the horizon.
        self._no_fog: deque[bool] = deque(maxlen=inflection_window)
        self._fog: deque[bool] = deque(maxlen=inflection_window)
        self.frames = 0

    def update(self, frame: np.ndarray) -> TrackedVisibility:
        """Run the estimator on one frame and integrate it."""
        return self.integrate(self.estimator(frame))

    def visibility_range(self, separation: float, v_h: float, spread: float | None) -> tuple[float, float]:
        """The visibility for the separation v_i − v_h ± δ (m, m; inf without an upper end), with
        δ = ROW_QUANTUM_PX + the window's spread of separations (its fit noise and the horizon's
        motion): the row quantisation of v_i and v_h, and what the frames disagree by."""
        delta = ROW_QUANTUM_PX + (spread or 0.0)
        low = self.camera.visibility_from_inflection(v_h + separation + delta, v_h).visibility_m
        if separation <= delta:
            return low, math.inf
        return low, self.camera.visibility_from_inflection(v_h + separation - delta, v_h).visibility_m

    def integrate(self, estimate: FrameVisibility) -> TrackedVisibility:
        """Integrate one per-frame estimate."""
        self.frames += 1
        vp_row = estimate.vanishing_point[1] if estimate.vp_found else None
        horizon = self.horizon.update(vp_row, estimate.vp_score if estimate.vp_found else None)
        # The separation is measured against the horizon the frame's own fit used when that was the
        # frame's vanishing point; otherwise the fit used the calibrated horizon, and the filtered one
        # (from other frames' vanishing points) is the better reference.
        separation = None
        if estimate.v_i is not None:
            reference = estimate.v_h if estimate.vp_found else horizon.row
            separation = estimate.v_i - reference
        filtered = self.separation.update(separation)
        self._no_fog.append(says_no_fog(estimate, self.camera.height))
        self._fog.append(estimate.valid and estimate.fog)
        no_fog_votes = sum(self._no_fog)
        outvoted = no_fog_votes > sum(self._fog)  # the window says "no fog" more often
        measured = filtered.row is not None or no_fog_votes >= self.min_valid
        v_h = horizon.row
        v_i = None if filtered.row is None or outvoted else v_h + filtered.row
        k = visibility = low = high = None
        if v_i is not None and v_i > v_h:
            k, visibility = self.camera.visibility_from_inflection(v_i, v_h)
            low, high = self.visibility_range(v_i - v_h, v_h, filtered.spread)
        resolvable = resolvable_visibility_m(self.camera, v_h)
        advisory = advise(
            visibility,
            friction=self.friction,
            resolvable_m=resolvable,
            measured=measured,
            low_m=low,
            high_m=high,
        )
        return TrackedVisibility(
            frame=estimate,
            horizon_row=v_h,
            horizon_from_calibration=horizon.from_calibration,
            horizon_consensus=horizon.consensus,
            horizon_age_frames=horizon.age_frames,
            inflection_row=v_i,
            inflection_valid_in_window=filtered.valid_in_window,
            inflection_age_frames=filtered.age_frames,
            fog=k is not None,
            k_per_m=k,
            visibility_m=visibility,
            resolvable_m=resolvable,
            advisory=advisory,
        )
