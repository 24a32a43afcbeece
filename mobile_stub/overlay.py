"""The on-screen overlay, as in Negru & Nedevschi's Fig. 6/7, and the annotated video it goes into.

Drawn on the camera frame: the horizon line in blue, the inflection line in pink, the road band's two
vertical lines in blue with the band's smoothed per-row median curve between them (grey level 0 at
the band's left line, 255 at its right), and the visibility and the maximum speed in green (km/h:
this is the display). With dehazing the restored view is shown to its right.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from fogsight.runtime.errors import FogsightError
from fogsight.runtime.pipeline import FrameResult

# OpenCV draws in BGR.
BLUE = (255, 64, 0)
PINK = (180, 105, 255)
GREEN = (0, 210, 0)
YELLOW = (0, 220, 255)
WHITE = (255, 255, 255)
FONT = cv2.FONT_HERSHEY_SIMPLEX


def display_speed_kmh(speed_ms: float) -> int:
    """The speed for the driver: km/h rounded down to a multiple of 5 (a sign's steps, on the safe side)."""
    return int(speed_ms * 3.6 // 5 * 5)


def advisory_text(record) -> str:
    """The advisory line of a record, for the screen and the terminal."""
    if record.category == "unknown":  # nothing measured: neither fog nor "no fog"
        return "no estimate | no speed advice"
    parts = ["no fog" if record.category == "none" else f"{record.category.replace('_', ' ')} fog"]
    if record.visibility_m is not None:
        parts.append(f"visibility {record.visibility_m:.0f} m")
    elif record.visibility_at_least_m is not None:
        parts.append(f"visibility > {record.visibility_at_least_m:.0f} m")  # no fog: how far it sees
    limit = record.speed_ms is not None
    parts.append(f"max {display_speed_kmh(record.speed_ms)} km/h" if limit else "no fog speed limit")
    return " | ".join(parts)  # ASCII: the video font has no other glyphs


def draw_overlay(
    result: FrameResult, size: tuple[int, int], dehazing: bool = False, profile: np.ndarray | None = None
) -> np.ndarray:
    """The annotated view (BGR, for the video) of one frame's result, the dehazed view beside it.

    size: the camera's (width, height). dehazing: leave room for the dehazed view (black on a bad
    frame). profile: (H,) the band's smoothed per-row median grey level (NaN above the band); default
    the one the frame's estimate carries.
    """
    record = result.record
    camera_frame = result.frame
    if camera_frame is None:  # a bad frame: a dark screen that says why
        shape = (size[1], size[0], 3)
        view = np.full(shape, 24, np.uint8)
        _text(view, f"bad frame {record.frame}: {record.reason}", (10, shape[0] // 2), YELLOW, 0.45)
    else:
        view = cv2.cvtColor(camera_frame, cv2.COLOR_RGB2BGR)
        height = view.shape[0]
        tracked = result.tracked
        if tracked is not None:
            _hline(view, tracked.horizon_row, BLUE)
            if tracked.inflection_row is not None:
                _hline(view, tracked.inflection_row, PINK)
            estimate = tracked.frame
            left, right = estimate.band
            if estimate.band_top < height - 1 and right > left:
                for u in (left, right):
                    cv2.line(view, (u, estimate.band_top), (u, height - 1), BLUE, 1, cv2.LINE_AA)
                profile = estimate.profile if profile is None else profile
                if profile is not None:
                    _curve(view, profile, left, right)
        _text(view, advisory_text(record), (10, 24), GREEN, 0.55)
        if record.status == "no_estimate":
            _text(view, f"no estimate: {record.reason}", (10, height - 12), YELLOW, 0.4)
    if dehazing:
        if result.dehazed is not None:
            side = cv2.cvtColor(result.dehazed, cv2.COLOR_RGB2BGR)
            if side.shape != view.shape:  # restored at a smaller screen's size
                side = cv2.resize(side, (view.shape[1], view.shape[0]), interpolation=cv2.INTER_LINEAR)
            _text(side, "dehazed", (10, 24), GREEN, 0.55)
        else:
            side = np.zeros_like(view)
        view = np.hstack([view, side])
    return view


def _hline(view: np.ndarray, row: float, colour) -> None:
    v = round(row)
    if 0 <= v < view.shape[0]:
        cv2.line(view, (0, v), (view.shape[1] - 1, v), colour, 1, cv2.LINE_AA)


def _curve(view: np.ndarray, profile: np.ndarray, left: int, right: int) -> None:
    rows = np.flatnonzero(np.isfinite(profile))
    if rows.size < 2:
        return
    u = left + np.clip(profile[rows], 0, 255) / 255.0 * (right - left)
    points = np.stack([u, rows], axis=1).round().astype(np.int32).reshape(-1, 1, 2)
    cv2.polylines(view, [points], False, WHITE, 1, cv2.LINE_AA)


def _text(view: np.ndarray, text: str, origin: tuple[int, int], colour, scale: float) -> None:
    # A dark outline keeps the text readable on fog and on sky: the text shifted by a pixel around it
    # (a thicker stroke would not do: it also widens the glyphs' advance).
    u, v = origin
    for du, dv in ((-1, -1), (-1, 1), (1, -1), (1, 1), (-1, 0), (1, 0), (0, -1), (0, 1)):
        cv2.putText(view, text, (u + du, v + dv), FONT, scale, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.putText(view, text, origin, FONT, scale, colour, 1, cv2.LINE_AA)


class VideoSink:
    """An MP4 file of annotated views, one per record (a bad frame gets its dark screen)."""

    def __init__(self, path: str | Path, fps: float, size: tuple[int, int]):
        self.path = Path(path)
        if self.path.parent and not self.path.parent.is_dir():
            raise FogsightError(f"{self.path}: the folder {self.path.parent} does not exist")
        self.size = size  # (width, height)
        self._writer = cv2.VideoWriter(str(self.path), cv2.VideoWriter_fourcc(*"mp4v"), fps, size)
        if not self._writer.isOpened():
            raise FogsightError(f"{self.path}: cannot write a video there (mp4v codec)")
        self.frames = 0

    def write(self, view: np.ndarray) -> None:
        if (view.shape[1], view.shape[0]) != self.size:
            view = cv2.resize(view, self.size, interpolation=cv2.INTER_AREA)
        self._writer.write(view)
        self.frames += 1

    def close(self) -> None:
        self._writer.release()
