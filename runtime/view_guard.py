"""The dehazed view is never darker than the scene it shows: the road's mean luminance in the restored
frame stays at least MIN_ROAD_LUMA_RATIO × the camera frame's (numpy only, device side).

Dehazing removes the airlight, so a restored road is darker than the foggy one; with strong parameters
(ω near 1, a small t0) it turns near-black, and a driver must not be shown a black road. No bound on
the parameters guarantees the ratio, as the darkening depends on the scene's atmospheric light and
transmission, so the guard acts on the view: where the restored road is too dark, the view is the
blend α·restored + (1 − α)·frame with the largest α that keeps the ratio (the luma is linear in the
channels, so α is solved exactly; half a level of margin covers the rounding to uint8). The means
and the blend are OpenCV's (`cv2.mean` on the region's view, `cv2.addWeighted`: one pass each, where
numpy's float copies of the frame cost the loop about ten times as much).
"""

from __future__ import annotations

import cv2
import numpy as np

MIN_ROAD_LUMA_RATIO = 0.8
_LUMA = np.array([0.299, 0.587, 0.114])


def road_region(height: int, width: int, band: tuple[int, int], band_top: int) -> tuple[slice, slice]:
    """Rows and columns of the road: the visibility graph's band (columns `band`, rows from `band_top`
    down) when it has one, else the bottom third of the frame, the road ahead of a forward camera."""
    left, right = band
    if 0 <= band_top < height - 1 and 0 <= left < right <= width:
        return slice(band_top, height), slice(left, right)
    return slice(2 * height // 3, height), slice(0, width)


def _mean_luma(pixels: np.ndarray) -> float:
    return float(np.dot(cv2.mean(pixels)[:3], _LUMA))


def keep_road_bright(
    frame: np.ndarray, restored: np.ndarray, region: tuple[slice, slice], ratio: float = MIN_ROAD_LUMA_RATIO
) -> tuple[np.ndarray, float]:
    """The view to show and the share α of the restoration in it (1: the restoration as it is).

    Args:
        frame, restored: (H, W, 3) uint8 RGB, the camera frame and its restoration.
        region: `road_region`'s rows and columns.
    Returns:
        (H, W, 3) uint8 whose road mean luma is at least `ratio` × the frame's, and α in [0, 1].
    """
    rows, cols = region
    before, after = _mean_luma(frame[rows, cols]), _mean_luma(restored[rows, cols])
    floor = min(ratio * before + 0.5, before)
    if after >= floor:
        return restored, 1.0
    alpha = (before - floor) / (before - after)
    return cv2.addWeighted(restored, alpha, frame, 1.0 - alpha, 0.0), alpha
