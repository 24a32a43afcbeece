"""runtime/daylight.py's histogram statistics against numpy's on the same grey levels."""

import cv2
import numpy as np
import pytest

from fogsight.runtime import daylight
from fogsight.runtime.daylight import daylight_problem


def numpy_verdict(rgb: np.ndarray) -> str | None:
    """The same checks with np.median, np.mean and np.std on the grey levels of every 4th pixel."""
    grey = cv2.cvtColor(np.ascontiguousarray(rgb[::4, ::4]), cv2.COLOR_RGB2GRAY)
    upper, lower = grey[: grey.shape[0] // 2], grey[grey.shape[0] // 2 :]
    median = float(np.median(grey))
    if median < daylight.TOO_DARK_LEVEL:
        return f"not daylight: too dark (median grey {median:.0f} < {daylight.TOO_DARK_LEVEL})"
    lower_median = float(np.median(lower))
    if float(np.median(upper)) >= daylight.SATURATED_LEVEL and lower_median < daylight.BACKLIT_DARK_LEVEL:
        return f"not daylight: backlit (saturated sky over a road of median grey {lower_median:.0f})"
    saturated = float(np.mean(lower >= daylight.SATURATED_LEVEL))
    if saturated > daylight.OVEREXPOSED_SHARE:
        return f"not daylight: overexposed ({100 * saturated:.0f} % of the road half saturated)"
    if float(grey.std()) < daylight.COVERED_STD:
        return f"covered lens? the frame is almost uniform (grey {median:.0f} ± {grey.std():.1f})"
    return None


def frames(count: int = 120):
    rng = np.random.default_rng(3)
    for i in range(count):
        height, width = int(rng.integers(16, 300)), int(rng.integers(16, 400))
        frame = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
        kind = i % 5
        if kind == 1:  # dark
            frame //= 8
        elif kind == 2:  # almost uniform
            level = int(rng.integers(0, 250))
            frame = (level + rng.integers(0, 4, (height, width, 3))).astype(np.uint8)
        elif kind == 3:  # saturated sky over a dark road
            frame[: height // 2] = 255
            frame[height // 2 :] //= 5
        elif kind == 4:  # part of the road saturated
            bright = rng.random((height - height // 2, width, 1)) < rng.uniform(0.2, 0.6)
            frame[height // 2 :] = np.where(bright, 255, frame[height // 2 :])
        yield frame


def test_histogram_statistics_give_numpys_verdicts():
    verdicts = [(daylight_problem(f), numpy_verdict(f)) for f in frames()]
    assert all(ours == theirs for ours, theirs in verdicts)
    # Every verdict occurs, so each statistic was compared where it decides.
    kinds = {v.split(" (")[0].split("?")[0] if v else None for v, _ in verdicts}
    assert kinds == {
        None,
        "not daylight: too dark",
        "covered lens",
        "not daylight: backlit",
        "not daylight: overexposed",
    }


@pytest.mark.parametrize("n", [1, 2, 7, 64, 255])
def test_median_of_a_histogram_is_numpys(n):
    values = np.random.default_rng(n).integers(0, 256, n)
    assert daylight._median(np.bincount(values, minlength=256)) == float(np.median(values))
