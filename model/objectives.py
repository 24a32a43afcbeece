"""The tuning's objectives: `fade`, Padmini & Shankar's (the restored image's FADE alone), and `guarded`,
FADE plus penalties that keep the restoration faithful to the scene.

FADE rewards contrast, not fidelity: on FRIDA the swarm drives ω to its upper bound and t0 to its lower
one, the road turns near-black and the sky burns out. The guarded objective adds, per restored frame,

    DARK_WEIGHT · max(0, DARK_RATIO − Ȳ_restored / Ȳ_input) + SATURATION_WEIGHT · Σ

with Ȳ the mean BT.601 luma (a restoration much darker than the scene it shows: dehazing removes the
airlight, so some darkening is expected, but not a black road) and Σ the share of pixels black or
white in the restored frame and not in the input (Hautière's Σ, model/quality.py: detail clipped
away). Both terms read the restored frames' 8-bit levels, the ones FADE reads, and cost a few
integer sums per frame: the compiled fitness keeps its speed.

The guarded swarm searches a narrower box than the spec's (`GUARDED_UPPER`; model/tuning.py
`search_box`): W_d ≤ 0.1, so A stays the bright region's (the veil's) — a darker A brightens the
restoration and would buy back the brightness the floor asks for without removing less haze; and
t0 ≤ 0.1, He's value, so t0 stays a floor against noise amplification instead of turning the recovery
into a global stretch about A. In the full box the swarm chose W_d ≈ 0.5, ω 0.99, t0 0.5–0.7 on most
FRIDA images: the floor met, FADE low, PSNR and SSIM below the hazy input's. The constants (the box,
the floor 0.76) were chosen by measurement on FRIDA (README, "Reproducing Padmini & Shankar").
"""

from __future__ import annotations

import time

import numpy as np

from . import fitness

OBJECTIVES = ("fade", "guarded")
DARK_RATIO = 0.76
DARK_WEIGHT = 30.0
SATURATION_WEIGHT = 2.0
# The guarded search's box, narrower than the spec's bounds (model/tuning.py `search_box`).
GUARDED_UPPER = {"W_d": 0.1, "t0": 0.1}
_LUMA = np.array([0.299, 0.587, 0.114])


def _numpy_stats(restored: np.ndarray, saturated_input: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each frame's channel sums (P, 3) int64 and count of pixels black or white in all channels that
    are not in `saturated_input` (H, W) bool (P,) int64, in numpy."""
    frames = restored.shape[0]
    sums = restored.reshape(frames * 3, restored.shape[2], -1).sum(axis=1, dtype=np.uint32)
    channel_sums = sums.sum(axis=1, dtype=np.int64).reshape(frames, 3)
    total = restored.sum(axis=1, dtype=np.uint16)  # 0: all black, 765: all white
    newly = ((total == 0) | (total == 765)) & ~saturated_input
    return channel_sums, newly.reshape(frames, -1).sum(axis=1)


def _compiled_stats():
    """`_numpy_stats` as one compiled pass over the frames (numba; None without it)."""
    if fitness.numba is None:
        return None
    numba = fitness.numba

    @numba.njit(parallel=True, cache=True, nogil=True)
    def stats(restored, saturated_input):
        frames, _, height, width = restored.shape
        sums = np.zeros((height, frames, 3), np.int64)
        counts = np.zeros((height, frames), np.int64)
        for v in numba.prange(height):
            for p in range(frames):
                r = np.int64(0)
                g = np.int64(0)
                b = np.int64(0)
                n = np.int64(0)
                for u in range(width):
                    x, y, z = restored[p, 0, v, u], restored[p, 1, v, u], restored[p, 2, v, u]
                    r += x
                    g += y
                    b += z
                    total = np.int32(x) + np.int32(y) + np.int32(z)
                    if (total == 0 or total == 765) and not saturated_input[v, u]:
                        n += 1
                sums[v, p, 0], sums[v, p, 1], sums[v, p, 2], counts[v, p] = r, g, b, n
        return sums.sum(axis=0), counts.sum(axis=0)

    return stats


_STATS = None


def guard_stats(restored: np.ndarray, saturated_input: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Channel sums (P, 3) and newly saturated pixel counts (P,) of restored frames (P, 3, H, W) uint8:
    compiled where numba is installed (about a tenth of numpy's time), else numpy; the same integers."""
    global _STATS
    if _STATS is None:
        _STATS = _compiled_stats() or _numpy_stats
    return _STATS(np.ascontiguousarray(restored), np.ascontiguousarray(saturated_input))


def guard_penalty(input_levels: np.ndarray, restored: np.ndarray) -> np.ndarray:
    """The guarded objective's penalty of each restored frame (see the module docstring).

    Args:
        input_levels: (3, H, W) uint8, the hazy frame.
        restored: (P, 3, H, W) uint8, its P restorations.
    Returns:
        (P,) float64, 0 for a restoration that is bright enough and clips nothing new.
    """
    pixels = input_levels.shape[1] * input_levels.shape[2]
    total = input_levels.sum(axis=0, dtype=np.uint16)
    saturated_input = (total == 0) | (total == 765)
    input_luma = input_levels.reshape(3, -1).sum(axis=1, dtype=np.int64) @ _LUMA / pixels
    channel_sums, newly = guard_stats(restored, saturated_input)
    ratio = (channel_sums @ _LUMA / pixels) / max(float(input_luma), 1.0)
    darkening = np.maximum(0.0, DARK_RATIO - ratio)
    return DARK_WEIGHT * darkening + SATURATION_WEIGHT * newly / pixels


def load() -> float:
    """Compile `guard_stats`' loop, or load it from numba's cache, before a timed search; returns the
    seconds it took."""
    start = time.perf_counter()
    guard_stats(np.zeros((1, 3, 16, 16), np.uint8), np.zeros((16, 16), bool))
    return time.perf_counter() - start
