"""The per-frame work of the app: a frame in, one typed record out (and the views for the screen).

`FogPipeline.process` conforms the frame to the camera, runs the visibility graph, integrates it over
time (`VisibilityTracker`), holds the advisory against flicker (`AdvisoryHold`), and with a dehazing
model also restores the frame (and measures the restored view's FADE fog density every few frames).
Every frame gives exactly one `FrameRecord`, whatever happened to it:

* ``ok``: the frame gave its own estimate (a road band and an inflection point, fog or not);
* ``no_estimate``: it did not (``reason`` says which step found nothing); the tracked values hold;
  a frame that is not daylight (too dark, backlit, overexposed) or shows a covered lens is
  ``no_estimate`` with that reason and is not measured at all (`fogsight.runtime.daylight`);
* ``bad_frame``: it could not be used (``reason``); nothing is updated, the held advisory repeats.

Records are in SI units (m, m/s, 1/m, s); ``speed_kmh`` is there for display only. numpy and
onnxruntime only: this runs on the device install.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from .advisory import Advisory, advise
from .camera import Camera
from .clock import MONOTONIC, Clock
from .daylight import daylight_problem
from .dehaze import Dehazer
from .errors import FogsightError
from .fade import FogDensity
from .frames import MAX_PIXELS, BadFrame, conform_frame
from .params import DehazeParams
from .session import first_line
from .temporal import AdvisoryHold
from .view_guard import keep_road_bright, road_region
from .visibility import (
    FrameVisibility,
    TrackedVisibility,
    VisibilityEstimator,
    VisibilityTracker,
    frame_visibility,
)

STATUSES = ("ok", "no_estimate", "bad_frame")


@dataclass
class FrameRecord:
    """One frame's record: a JSON Lines object. ``None`` is JSON null (no value, never NaN)."""

    frame: int  # index in the source
    t: float  # time in the source, s
    status: str  # ok | no_estimate | bad_frame
    reason: str | None  # why, when the status is not ok
    fog: bool  # the tracked estimate sees fog (an inflection point below the horizon)
    category: str  # fog class shown: unknown (nothing measured) | none | low | moderate | dense | very_dense
    visibility_m: float | None  # shown visibility distance; None when not resolvable or clear
    visibility_at_least_m: float | None  # the lower bound when the visibility is beyond what is resolved
    visibility_low_m: float | None  # the shown estimate's range (m): its lower end sets the speed
    visibility_high_m: float | None  # its upper end (None: none, or no upper end)
    speed_ms: float | None  # maximum safe speed shown; None without a fog speed limit
    speed_kmh: float | None  # the same in km/h, for display
    braking_distance_m: float | None
    braking_time_s: float | None  # v / (g f), s
    horizon_row: float | None  # tracked v_h, px
    inflection_row: float | None  # tracked v_i, px
    k: float | None  # extinction coefficient from the tracked rows, 1/m
    consensus: float | None  # consensus score of the vanishing point the horizon comes from
    fade: float | None  # FADE fog density of the dehazed view (with dehazing, on measured frames)
    latency_ms: float  # from the frame's arrival to this record
    dropped: int  # frames the app skipped before this one (real-time mode)
    note: str | None = None  # what was done to the frame (resized, converted) or what it lacked

    def to_dict(self) -> dict:
        return {key: _json_number(value) for key, value in asdict(self).items()}


@dataclass
class FrameResult:
    """A record with what the screen draws: the conformed frame and the estimate behind it."""

    record: FrameRecord
    frame: np.ndarray | None  # (H, W, 3) uint8 RGB in the camera's size; None for a bad frame
    tracked: TrackedVisibility | None
    advisory: Advisory  # the advisory shown
    dehazed: np.ndarray | None = None  # (H, W, 3) uint8 RGB with dehazing


class FogPipeline:
    """The graphs, the temporal filters and the advisory hold of one drive.

    Args:
        camera: the camera of the frames (frames of another size are resized to it).
        visibility_model: the exported visibility graph (or an open `VisibilityEstimator` to share).
        threads: onnxruntime intra-op threads per session (2 by default, a phone's efficiency cores).
        dehaze_model: with it each frame is also restored; fade_model then measures the restored view's
            fog density every ``fade_every`` processed frames (FADE costs several dehazings).
        params: dehazing parameters (W_d, ω, t0) instead of the model's stamped defaults.
        fps: the source's frame rate: the temporal windows are set in seconds through it.
        hold_s: how long a higher speed must hold before it is shown.
        confirm_s: the window over which more than half of the frames must rank lower before a lower one
            (fog onset, a step down) is shown.
        min_valid: frames of the inflection window that must give a value before it counts (default
            3 at 25 fps).
        friction: "wet", "dry" or a coefficient.
        clock: what arrival times and latencies are read from (a fake one in tests).
        view_size: the screen's (width, height): where it is smaller than the camera, the dehazed view
            is the frame scaled to fit it (aspect kept, OpenCV's area averaging) and restored at that
            size, so no pixel is restored that the screen cannot show; its FADE is that view's.
    """

    def __init__(
        self,
        camera: Camera,
        visibility_model: str | Path | VisibilityEstimator,
        *,
        threads: int = 2,
        dehaze_model: str | Path | None = None,
        fade_model: str | Path | None = None,
        params: DehazeParams | None = None,
        fade_every: int = 25,
        fps: float = 25.0,
        hold_s: float = 3.0,
        friction: float | str = "wet",
        clock: Clock = MONOTONIC,
        confirm_s: float = 0.5,
        min_valid: int | None = None,
        view_size: tuple[int, int] | None = None,
    ):
        if fade_every < 1:
            raise FogsightError(f"fade_every must be at least 1 frame (got {fade_every})")
        if camera.width * camera.height > MAX_PIXELS:
            raise FogsightError(
                f"the camera is {camera.width}×{camera.height} px, more than {MAX_PIXELS // 1_000_000} Mpx "
                "(check width and height in camera.toml)"
            )
        self.camera = camera
        self.clock = clock
        self.view_size = _view_size(camera, view_size)
        if isinstance(visibility_model, VisibilityEstimator):  # an open session, fed this camera
            self.estimator = visibility_model.with_camera(camera)
        else:
            self.estimator = VisibilityEstimator(visibility_model, camera, threads)
        self.tracker = VisibilityTracker(
            self.estimator,
            camera,
            horizon_window=max(1, round(3.0 * fps)),
            inflection_window=max(3, round(0.6 * fps)),
            max_hold=max(1, round(5.0 * fps)),
            friction=friction,
            min_valid=max(1, round(0.12 * fps)) if min_valid is None else min_valid,
        )
        # Before the first usable frame nothing is known: class "unknown", no limit (the records say why).
        self._shown: Advisory = advise(None, friction=friction, measured=False)
        self.hold = AdvisoryHold(hold_s, confirm_s=confirm_s, initial=self._shown)
        self.dehazer = Dehazer(dehaze_model, threads, params) if dehaze_model is not None else None
        self.fog_density = FogDensity(fade_model, threads) if fade_model is not None else None
        self.fade_every = int(fade_every)
        camera_size = (camera.width, camera.height, "the camera", "check width and height in camera.toml")
        view = (*self.view_size, "the dehazed view", "a larger view size")
        graphs = [("visibility", self.estimator), ("dehazing", self.dehazer), ("FADE", self.fog_density)]
        sizes = (camera_size, view, view)
        for (width, height, what, hint), (graph, session) in zip(sizes, graphs, strict=True):
            if session is not None and min(width, height) < session.min_side:
                raise FogsightError(
                    f"{what} is {width}×{height} px; the {graph} graph needs at least "
                    f"{session.min_side} px on each side ({hint})"
                )
        self._dehazed_frames = 0
        self._last: TrackedVisibility | None = None

    @property
    def providers(self) -> list[str]:
        """The onnxruntime execution providers in use, per session."""
        sessions = [self.estimator.session]
        sessions += [s.session for s in (self.dehazer, self.fog_density) if s is not None]
        return sorted({p for s in sessions for p in s.get_providers()})

    def warm_up(self, runs: int = 2) -> None:
        """Run each graph on a blank frame (first runs allocate); the filters are not touched."""
        blank = np.full((self.camera.height, self.camera.width, 3), 128, np.uint8)
        for _ in range(runs):
            self.estimator.run(blank)
            if self.dehazer is not None:
                self.dehazer(blank)
        if self.fog_density is not None:
            self.fog_density(blank)

    def process(
        self,
        index: int,
        t_s: float,
        image: np.ndarray | None,
        error: str | None = None,
        dropped: int = 0,
        arrived: float | None = None,
    ) -> FrameResult:
        """One frame → its result. ``error`` is the source's reason when it has no image;
        ``arrived`` when the frame came in, on the pipeline's clock (default: now)."""
        arrived = self.clock.now() if arrived is None else arrived
        try:
            if error is not None:
                raise BadFrame(error)
            frame, note = conform_frame(image, self.camera)
            problem = daylight_problem(frame)
            if problem is not None:  # Koschmieder's law needs daylight: nothing is updated
                return self._bad(index, t_s, problem, dropped, arrived, "no_estimate")
            outputs = self.estimator.run(frame)
        except (BadFrame, FogsightError) as bad:  # an unusable frame, or one the graph refused
            return self._bad(index, t_s, str(bad), dropped, arrived)
        except Exception as failed:  # onnxruntime failing on one frame must not end the drive
            reason = f"the visibility graph failed: {first_line(failed)}"
            return self._bad(index, t_s, reason, dropped, arrived)
        return self.advance(index, t_s, outputs, frame, note, dropped, arrived)

    def advance(
        self,
        index: int,
        t_s: float,
        outputs: dict[str, np.ndarray] | str,
        frame: np.ndarray | None = None,
        note: str | None = None,
        dropped: int = 0,
        arrived: float | None = None,
    ) -> FrameResult:
        """`process` after the graph: the frame's graph ``outputs`` (or the daylight check's reason
        for not measuring it) through the tracker, the hold and the dehazing (of ``frame``). A
        diagnostic replays recorded outputs through it (tests/export/measure_suite_bias.py)."""
        arrived = self.clock.now() if arrived is None else arrived
        if isinstance(outputs, str):
            return self._bad(index, t_s, outputs, dropped, arrived, "no_estimate")
        estimate = frame_visibility(outputs, self.estimator.min_vp_lines)
        tracked = self.tracker.integrate(estimate)
        self._last = tracked
        self._shown = self.hold.update(t_s, tracked.advisory)
        dehazed, fade = self._dehaze(frame, estimate)
        status, reason = _status(estimate, self.camera.height)
        record = self._record(index, t_s, status, reason, tracked, fade, dropped, arrived, note)
        return FrameResult(record, frame, tracked, self._shown, dehazed)

    def _dehaze(self, frame: np.ndarray, estimate: FrameVisibility) -> tuple[np.ndarray | None, float | None]:
        if self.dehazer is None:
            return None, None
        width, height = self.view_size
        scale = width / frame.shape[1]
        if scale < 1.0:
            frame = cv2.resize(frame, (width, height), interpolation=cv2.INTER_AREA)
        # Never a road darker than the scene's (runtime/view_guard.py); the band in the view's pixels.
        band = tuple(round(u * scale) for u in estimate.band)
        region = road_region(height, width, band, round(estimate.band_top * scale))
        restored, _ = keep_road_bright(frame, self.dehazer(frame).restored, region)
        fade = None
        if self.fog_density is not None and self._dehazed_frames % self.fade_every == 0:
            fade = self.fog_density(restored)
        self._dehazed_frames += 1
        return restored, fade

    def _bad(self, index, t_s, reason, dropped, arrived, status="bad_frame") -> FrameResult:
        record = self._record(index, t_s, status, reason, self._last, None, dropped, arrived, None)
        return FrameResult(record, None, self._last, self._shown, None)

    def _record(self, index, t_s, status, reason, tracked, fade, dropped, arrived, note) -> FrameRecord:
        shown = self._shown
        return FrameRecord(
            frame=int(index),
            t=round(float(t_s), 6),
            status=status,
            reason=reason,
            fog=bool(tracked.fog) if tracked is not None else False,
            **advisory_fields(shown),
            horizon_row=tracked.horizon_row if tracked is not None else None,
            inflection_row=tracked.inflection_row if tracked is not None else None,
            k=tracked.k_per_m if tracked is not None else None,
            consensus=tracked.horizon_consensus if tracked is not None else None,
            fade=fade,
            latency_ms=round((self.clock.now() - arrived) * 1e3, 3),
            dropped=int(dropped),
            note=note,
        )


def _view_size(camera: Camera, screen: tuple[int, int] | None) -> tuple[int, int]:
    """The dehazed view's (width, height): the camera's, scaled down to fit ``screen`` (aspect kept)."""
    if screen is None:
        return camera.width, camera.height
    if min(screen) < 1:
        raise FogsightError(f"the view size must be positive, got {screen[0]}×{screen[1]}")
    scale = min(1.0, screen[0] / camera.width, screen[1] / camera.height)
    return max(1, round(camera.width * scale)), max(1, round(camera.height * scale))


def advisory_fields(advisory: Advisory) -> dict:
    """The fields of a record that show an advisory."""
    return {
        "category": advisory.category.value,
        "visibility_m": advisory.visibility_m,
        "visibility_at_least_m": advisory.visibility_at_least_m,
        "visibility_low_m": advisory.visibility_low_m,
        "visibility_high_m": advisory.visibility_high_m,
        "speed_ms": advisory.speed_ms,
        "speed_kmh": advisory.speed_kmh,
        "braking_distance_m": advisory.braking_distance_m,
        "braking_time_s": advisory.braking_time_s,
    }


def _status(estimate: FrameVisibility, height: int) -> tuple[str, str | None]:
    if estimate.valid:
        return "ok", None
    if estimate.band_top >= height - 1:
        return "no_estimate", "no road band crosses the region grown from the road"
    return "no_estimate", "no inflection point in the road band's profile"


def _json_number(value):
    """Floats as JSON allows them: finite, rounded to what the measurement resolves; else null."""
    if isinstance(value, float | np.floating):
        value = float(value)
        return round(value, 4) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    if isinstance(value, np.bool_):
        return bool(value)
    return value
