"""An independent numpy/OpenCV implementation of the dehazing equations: the parity tests and
`fogsight bench dehaze` hold the torch graph and the ONNX model to it.

Written from the equations, not from the torch code: OpenCV's erode, Otsu, boxFilter and resize.
"""

from __future__ import annotations

import cv2
import numpy as np


def fast_guided_filter(
    guide: np.ndarray, src: np.ndarray, radius: int, eps: float, subsample: int
) -> np.ndarray:
    """He & Sun's fast guided filter: statistics on every s-th pixel from (s − 1) // 2, box means of
    radius r // s with reflect-101 borders, the coefficients upsampled bilinearly by s (half-pixel
    centres) and cut to the frame, q = ā·I + b̄."""
    height, width = guide.shape
    offset = (subsample - 1) // 2
    g, p = guide[offset::subsample, offset::subsample], src[offset::subsample, offset::subsample]
    k = 2 * (radius // subsample) + 1

    def box(x: np.ndarray) -> np.ndarray:
        return cv2.boxFilter(x, cv2.CV_64F, (k, k), normalize=True, borderType=cv2.BORDER_REFLECT_101)

    g, p = g.astype(np.float64), p.astype(np.float64)
    mean_g, mean_p = box(g), box(p)
    a = (box(g * p) - mean_g * mean_p) / (box(g * g) - mean_g * mean_g + eps)
    b = mean_p - a * mean_g
    mean_a, mean_b = box(a), box(b)
    if subsample > 1:
        # ×s, cut to the frame; where s × the grid is one short, its last point repeated first.
        short = (int(subsample * mean_a.shape[0] < height), int(subsample * mean_a.shape[1] < width))
        mean_a, mean_b = (
            cv2.resize(
                np.pad(m, ((0, short[0]), (0, short[1])), mode="edge"),
                None,
                fx=subsample,
                fy=subsample,
                interpolation=cv2.INTER_LINEAR,
            )[:height, :width]
            for m in (mean_a, mean_b)
        )
    return mean_a * guide + mean_b


def reference_dehaze(
    frame: np.ndarray, w_d: float, omega: float, t0: float, patch=3, radius=20, eps=1e-3, subsample=4
) -> dict[str, np.ndarray]:
    """frame: (H, W, 3) uint8 RGB. Returns restored (uint8), transmission, atmospheric_light, dark_channel."""
    image = frame.astype(np.float32) / np.float32(255.0)
    kernel = np.ones((patch, patch), np.uint8)
    dark = cv2.erode(image.min(axis=2), kernel)
    r, g, b = (frame[:, :, c].astype(np.int64) for c in range(3))
    levels = ((299 * r + 587 * g + 114 * b + 500) // 1000).astype(np.uint8)
    # Otsu's histogram over every second pixel in both directions; the split on every pixel.
    threshold, _ = cv2.threshold(
        np.ascontiguousarray(levels[::2, ::2]), 0, 255, cv2.THRESH_BINARY + cv2.THRESH_OTSU
    )
    bright = levels > threshold
    pixels = image.reshape(-1, 3)

    def brightest(region: np.ndarray) -> np.ndarray | None:
        if not region.any():
            return None
        return pixels[int(np.argmax(np.where(region, dark, -1.0)))]

    h1, h2 = brightest(bright), brightest(~bright)
    h1 = h2 if h1 is None else h1
    h2 = h1 if h2 is None else h2
    light = ((1 - w_d) * h1 + w_d * h2).astype(np.float32)
    raw = 1 - np.float32(omega) * cv2.erode((image / np.maximum(light, 1e-3)).min(axis=2), kernel)
    grey = (299 * image[..., 0] + 587 * image[..., 1] + 114 * image[..., 2]) / 1000
    t = np.clip(fast_guided_filter(grey, raw, radius, eps, subsample), 0, 1)
    restored = np.clip((image - light) / np.maximum(t, max(t0, 1e-4))[..., None] + light, 0, 1)
    return {
        "restored": np.floor(restored * 255 + 0.5).astype(np.uint8),
        "transmission": t.astype(np.float32),
        "atmospheric_light": light,
        "dark_channel": dark,
    }
