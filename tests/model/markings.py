"""Transverse road markings painted onto generated frames (the band's bridging: tests of the graph and
of its export)."""

from __future__ import annotations

import numpy as np


def painted_across(frame: np.ndarray) -> np.ndarray:
    """The frame with two transverse markings (a stop line and a far one) brightened across the road."""
    frame = frame.copy()
    height = frame.shape[0]
    for first, last in ((0.80, 0.84), (0.66, 0.68)):
        rows = slice(int(first * height), int(last * height))
        frame[rows] = (frame[rows].astype(np.int16) + 90).clip(0, 255).astype(np.uint8)
    return frame
