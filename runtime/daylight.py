"""Whether a frame is one Koschmieder's law can be measured on (numpy + OpenCV only).

The visibility model is a daylight model: the fog's luminance comes from the sky's light scattered
into the line of sight. At night, against a low sun, in a saturated exposure or through a covered
lens the road's luminance profile says nothing about the extinction, and an estimate would be a
guess. `daylight_problem` names what is wrong, or returns None for a usable frame. It looks at grey
levels (OpenCV's BT.601 conversion) on every 4th pixel, which is enough for these statistics, from
their histograms (as the web page's fogsight-core.js does).
"""

from __future__ import annotations

import cv2
import numpy as np

TOO_DARK_LEVEL = 35  # median grey level below this: night, a tunnel, a hand over the lens
SATURATED_LEVEL = 250
OVEREXPOSED_SHARE = 0.35  # share of the lower half (the road) saturated
BACKLIT_DARK_LEVEL = 60  # the sky half saturated while the road half's median is below this
COVERED_STD = 3.0  # grey levels: hardly anything but sensor noise in the whole frame


def daylight_problem(rgb: np.ndarray) -> str | None:
    """Why the (H, W, 3) uint8 RGB frame is not a daylight view of the road, or None."""
    # Every 4th row converted (a view: no copy of the frame), then every 4th pixel of those rows.
    grey = np.ascontiguousarray(cv2.cvtColor(rgb[::4], cv2.COLOR_RGB2GRAY)[:, ::4])
    half = grey.shape[0] // 2
    upper, lower = (np.bincount(part.ravel(), minlength=256) for part in (grey[:half], grey[half:]))
    counts = upper + lower
    median = _median(counts)
    if median < TOO_DARK_LEVEL:
        return f"not daylight: too dark (median grey {median:.0f} < {TOO_DARK_LEVEL})"
    lower_median = _median(lower)
    if _median(upper) >= SATURATED_LEVEL and lower_median < BACKLIT_DARK_LEVEL:
        return f"not daylight: backlit (saturated sky over a road of median grey {lower_median:.0f})"
    saturated = float(lower[SATURATED_LEVEL:].sum() / lower.sum())
    if saturated > OVEREXPOSED_SHARE:
        return f"not daylight: overexposed ({100 * saturated:.0f} % of the road half saturated)"
    mean = float(counts @ _LEVELS / counts.sum())
    std = float(np.sqrt(counts @ (_LEVELS - mean) ** 2 / counts.sum()))
    if std < COVERED_STD:
        return f"covered lens? the frame is almost uniform (grey {median:.0f} ± {std:.1f})"
    return None


_LEVELS = np.arange(256, dtype=np.float64)


def _median(counts: np.ndarray) -> float:
    """np.median of the uint8 values whose histogram is `counts` (the mean of the two middle values
    when their number is even)."""
    n = int(counts.sum())
    cumulative = np.cumsum(counts)
    low, high = np.searchsorted(cumulative, [(n - 1) // 2, n // 2], side="right")
    return 0.5 * float(low + high)
