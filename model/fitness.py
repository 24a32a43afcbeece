"""The PSO's fitness as compiled loops (numba): the restored frames' 8-bit levels and their FADE.

`fade_features` in model/fade.py is the definition of the features (differentiable, exportable, tested
against pyfade) and `recover` in model/dehaze.py that of the restored frame; this module computes the
same numbers for the P restored frames of one image in a few fused passes over the frame instead of
some three hundred tensor operations each. The recovery is the same float32 arithmetic. The MSCN local
moments are the same float64 arithmetic in the same order (their rounding residues decide which flat
patches are dropped); patch statistics are accumulated in float64 (torch sums in float32), so the
features agree with torch's to about 1e-6 and the density to about 1e-7. Forward only: the gradient
refinement uses the torch ops.

Host only, and optional: without numba `available` is False and the callers use the torch ops. The
first call compiles the loops (about 20 s; numba caches them on disk, later processes load them in
under a second).
"""

from __future__ import annotations

import math
import time

import numpy as np
import torch

from .dehaze import T0_FLOOR
from .fade import (
    _CE_BORDER,
    _CE_CHANNEL_WEIGHTS,
    _CE_MIN_RESPONSE,
    _CE_SEMISATURATION,
    _CE_TAPS,
    _CE_THRESHOLDS,
    _CONSTANT_WINDOW_VARIANCE,
    _MSCN_COLUMN_TAPS,
    _MSCN_RADIUS,
    _MSCN_ROW_TAPS,
    _RGB2GRAY_HIGH,
    _RGB2GRAY_LOW,
    PATCH,
    ConstantWindowTable,
    FadeParameters,
    fog_density_from_features,
    load_fade_parameters,
)

try:
    import numba
except ImportError:  # the host extra without numba: callers use the torch ops
    numba = None

available = numba is not None


def _kernels():
    njit = numba.njit(parallel=True, cache=True, fastmath=False, nogil=True)
    # The contrast filters may fuse multiply-adds (torch's convolution sums in its own order too); the
    # MSCN moments may not (see `local_moments`).
    njit_fused = numba.njit(parallel=True, cache=True, fastmath={"contract"}, nogil=True)
    prange = numba.prange

    @njit
    def restored_levels(image, transmission, light, floor):
        """8-bit levels of the restored frames: `recover`'s float32 arithmetic, J = clamp((H − A)·(1 /
        max(t, t0)) + A, 0, 1), then `_level_planes`' floor(255·J + 0.5).

        image (3, H, W) float32; transmission (P, H, W) float32; light (P, 3) float32; floor (P,) float32
        t0 already floored. Returns (P, 3, H, W) uint8."""
        channels, height, width = image.shape
        rows = transmission.shape[0]
        levels = np.empty((rows, channels, height, width), np.uint8)
        zero, one, full, half = np.float32(0.0), np.float32(1.0), np.float32(255.0), np.float32(0.5)
        for v in prange(height):
            for p in range(rows):
                for u in range(width):
                    inverse = one / max(transmission[p, v, u], floor[p])
                    for c in range(channels):
                        a = light[p, c]
                        restored = min(max((image[c, v, u] - a) * inverse + a, zero), one)
                        levels[p, c, v, u] = np.uint8(np.floor(min(max(restored * full, zero), full) + half))
        return levels

    @njit
    def colour_planes(planes, high, low, weights):
        """(3, H, W) uint8 → the MATLAB grey levels (H, W) float32 (as `_matlab_grey`, in float32 steps)
        and the contrast energy's grey, yellow-blue and red-green channels (3, H, W) float32 (as
        `_opponent_channels`)."""
        _, height, width = planes.shape
        grey = np.empty((height, width), np.float32)
        channels = np.empty((3, height, width), np.float32)
        h0, h1, h2 = np.float32(high[0]), np.float32(high[1]), np.float32(high[2])
        l0, l1, l2 = np.float32(low[0]), np.float32(low[1]), np.float32(low[2])
        wr, wg, wb = np.float32(weights[0]), np.float32(weights[1]), np.float32(weights[2])
        half = np.float32(0.5)
        for v in prange(height):
            for u in range(width):
                r = np.float32(planes[0, v, u])
                g = np.float32(planes[1, v, u])
                b = np.float32(planes[2, v, u])
                shifted = r * h0 + g * h1 + b * h2 + half
                whole = np.floor(shifted)
                remainder = r * l0 + g * l1 + b * l2
                level = whole + np.floor((shifted - whole) + remainder)
                grey[v, u] = min(max(level, np.float32(0.0)), np.float32(255.0))
                channels[0, v, u] = r * wr + g * wg + b * wb
                channels[1, v, u] = (r + g) * half - b
                channels[2, v, u] = r - g
        return grey, channels

    @njit
    def local_moments(grey, column, row, radius):
        """7×7 Gaussian mean and second moment, replicate border, float64, in `_symmetric_filter`'s order
        (centre tap, then the pairs from the outermost in; columns first, then rows)."""
        height, width = grey.shape
        padded_width = width + 2 * radius
        mu = np.empty((height, width), np.float64)
        moment = np.empty((height, width), np.float64)
        blocks = min(height, 64)
        for block in prange(blocks):
            # The column pass of a row, on the replicate-padded columns; scratch rows once per block.
            first = np.empty(padded_width, np.float64)
            second = np.empty(padded_width, np.float64)
            for v in range(block * height // blocks, (block + 1) * height // blocks):
                centre = grey[v]
                for u in range(width):
                    x = np.float64(centre[u])
                    first[u + radius] = x * column[radius]
                    second[u + radius] = (x * x) * column[radius]
                for j in range(radius, 0, -1):
                    above, below = grey[max(v - j, 0)], grey[min(v + j, height - 1)]
                    weight = column[radius - j]
                    for u in range(width):
                        a, b = np.float64(above[u]), np.float64(below[u])
                        first[u + radius] += (a + b) * weight
                        second[u + radius] += (a * a + b * b) * weight
                # The replicated columns: the column pass of the first and last column, repeated.
                for p in range(radius):
                    first[p], second[p] = first[radius], second[radius]
                    first[radius + width + p] = first[radius + width - 1]
                    second[radius + width + p] = second[radius + width - 1]
                out1 = mu[v]
                out2 = moment[v]
                for u in range(width):
                    out1[u] = first[u + radius] * row[radius]
                    out2[u] = second[u + radius] * row[radius]
                for j in range(radius, 0, -1):
                    weight = row[radius - j]
                    for u in range(width):
                        out1[u] += (first[u + radius - j] + first[u + radius + j]) * weight
                        out2[u] += (second[u + radius - j] + second[u + radius + j]) * weight
        return mu, moment

    @njit
    def pixel_maps(grey, mu, moment, table_sigma, table_mscn, table_cv, constant_variance):
        """MSCN coefficient, local σ and σ/μ per pixel (float32, as torch), with pyfade's values on
        constant windows."""
        height, width = grey.shape
        mscn = np.empty((height, width), np.float32)
        sigma = np.empty((height, width), np.float32)
        cv = np.empty((height, width), np.float32)
        one = np.float32(1.0)
        for v in prange(height):
            for u in range(width):
                g = grey[v, u]
                offset = np.float32(np.float64(g) - mu[v, u])
                variance = np.float32(abs(moment[v, u] - mu[v, u] * mu[v, u]))
                if variance < constant_variance:
                    level = int(g)
                    sigma[v, u] = table_sigma[level]
                    mscn[v, u] = table_mscn[level]
                    cv[v, u] = table_cv[level]
                else:
                    s = np.sqrt(variance)
                    sigma[v, u] = s
                    mscn[v, u] = offset / (s + one)
                    cv[v, u] = s / (g - offset)
        return mscn, sigma, cv

    @njit_fused
    def opponent_contrast(channels, kernel, border):
        """Contrast magnitude √(cx² + cy²) of the three `colour_planes` channels (3, H, W) float32, and
        each channel's peak (1 where it is 0). Along each axis the frame is extended by pyfade's
        border_in (frame columns 1 … border−1 before, the last `border` after) and correlated with the
        reversed 20-tap kernel: output u reads frame columns u + k − (border − 1), k = 0 … 19, an index
        before the frame shifted `border` on, one after it `border` back."""
        _, height, width = channels.shape
        taps = kernel.shape[0]
        lead = border - 1
        contrast = np.empty((3, height, width), np.float32)
        row_peaks = np.empty((3, height), np.float32)
        tiny = np.float32(1e-18)
        # Row blocks, so that each worker allocates its scratch rows once.
        blocks = min(height, 64)
        for task in prange(3 * blocks):
            c, block = task // blocks, task % blocks
            plane = channels[c]
            line = np.empty(width + taps - 1, np.float32)
            cx = np.empty(width, np.float32)
            cy = np.empty(width, np.float32)
            for v in range(block * height // blocks, (block + 1) * height // blocks):
                # Horizontal: the bordered row, then one multiply-add per tap over the whole row.
                line[:lead] = plane[v, 1:border]
                line[lead : lead + width] = plane[v]
                line[lead + width :] = plane[v, width - border :]
                cx[:] = tiny
                cy[:] = 0.0
                for k in range(taps):
                    weight = kernel[k]
                    j = v + k - lead
                    if j < 0:
                        j += border
                    elif j >= height:
                        j -= border
                    source = plane[j]
                    for u in range(width):
                        cx[u] += weight * line[u + k]
                        cy[u] += weight * source[u]
                out = contrast[c, v]
                peak = np.float32(0.0)
                for u in range(width):
                    out[u] = np.sqrt(cx[u] * cx[u] + cy[u] * cy[u])
                    peak = max(peak, out[u])
                row_peaks[c, v] = peak
        peaks = np.empty(3, np.float32)
        for c in range(3):
            peak = row_peaks[c].max()
            peaks[c] = peak if peak > 0 else np.float32(1.0)  # a constant channel: all below threshold
        return contrast, peaks

    @njit
    def contrast_response(contrast, peaks, thresholds, semisaturation, min_response):
        """In place: c·peak/(c + semisaturation·peak) − threshold where above min_response, else 0."""
        _, height, width = contrast.shape
        for c in range(3):
            peak, threshold = peaks[c], thresholds[c]
            damping = peak * semisaturation
            for v in prange(height):
                line = contrast[c, v]
                for u in range(width):
                    x = line[u] / (line[u] + damping) * peak - threshold
                    line[u] = x if x > min_response else np.float32(0.0)
        return contrast

    @njit
    def patch_features(grey, mscn, sigma, cv, response, channels, planes):
        """The 12 log(1 + x) features of each 8×8 patch (float64), NaN where `fade_features` has NaN.
        Branch-free accumulation (the signs of the MSCN products are as good as random)."""
        height, width = grey.shape
        rows, cols = height // 8, width // 8
        features = np.empty((12, rows, cols), np.float64)
        # log₂ c for the 1 … 64 pixels of a patch one level can have: entropy = 6 − Σₓ log₂ c(x) / 64.
        log2_count = np.zeros(65, np.float64)
        for c in range(1, 65):
            log2_count[c] = math.log2(c)
        for pv in prange(rows):
            counts = np.zeros(256, np.int64)  # per worker: one patch row each
            product = np.empty(64, np.float64)
            raw = np.empty(12, np.float64)
            for pu in range(cols):
                s_m = s_sigma = s_cv = s_low = s_sat = s_yb = s_rg = 0.0
                s_ce0 = s_ce1 = s_ce2 = n_pos = n_neg = s_pos = s_neg = 0.0
                for dv in range(8):
                    v = pv * 8 + dv
                    above = v - 1 if v > 0 else height - 1  # row 0 pairs with the last row
                    for du in range(8):
                        u = pu * 8 + du
                        m = mscn[v, u]
                        s_m += m
                        x = np.float64(m * mscn[above, u])
                        product[dv * 8 + du] = x
                        positive = 1.0 if x >= 0 else 0.0
                        negative = 1.0 if x <= 0 else 0.0
                        n_pos += positive
                        s_pos += x * positive
                        n_neg += negative
                        s_neg += x * negative
                        s_sigma += sigma[v, u]
                        s_cv += cv[v, u]
                        r = np.float32(planes[0, v, u])
                        g = np.float32(planes[1, v, u])
                        b = np.float32(planes[2, v, u])
                        high = max(max(r, g), b)
                        low = min(min(r, g), b)
                        s_low += low
                        s_sat += (high - low) / max(high, np.float32(1.0))  # 0 where high is 0
                        s_yb += channels[1, v, u]
                        s_rg += channels[2, v, u]
                        s_ce0 += response[0, v, u]
                        s_ce1 += response[1, v, u]
                        s_ce2 += response[2, v, u]
                        counts[int(grey[v, u])] += 1
                mean_m = s_m / 64.0
                mean_pos = s_pos / max(n_pos, 1.0)
                mean_neg = s_neg / max(n_neg, 1.0)
                mean_yb = s_yb / 64.0
                mean_rg = s_rg / 64.0
                q_m = q_pos = q_neg = q_yb = q_rg = log_counts = 0.0
                for dv in range(8):
                    v = pv * 8 + dv
                    for du in range(8):
                        u = pu * 8 + du
                        x = product[dv * 8 + du]
                        m = np.float64(mscn[v, u]) - mean_m
                        q_m += m * m
                        d_pos = (x - mean_pos) * (1.0 if x >= 0 else 0.0)
                        d_neg = (x - mean_neg) * (1.0 if x <= 0 else 0.0)
                        q_pos += d_pos * d_pos
                        q_neg += d_neg * d_neg
                        q_yb += (channels[1, v, u] - mean_yb) ** 2
                        q_rg += (channels[2, v, u] - mean_rg) ** 2
                        log_counts += log2_count[counts[int(grey[v, u])]]
                for dv in range(8):
                    for du in range(8):
                        counts[int(grey[pv * 8 + dv, pu * 8 + du])] = 0
                raw[0] = q_m / 63.0
                raw[1] = np.nan if n_pos == 0 else q_pos / max(n_pos - 1.0, 1.0)  # 0 for one product
                raw[2] = np.nan if n_neg == 0 else q_neg / max(n_neg - 1.0, 1.0)
                raw[3] = s_sigma / 64.0
                raw[4] = s_cv / 64.0
                raw[5] = s_ce0 / 64.0
                raw[6] = s_ce1 / 64.0
                raw[7] = s_ce2 / 64.0
                raw[8] = 6.0 - log_counts / 64.0
                raw[9] = s_low / 64.0 / 255.0
                raw[10] = s_sat / 64.0
                raw[11] = math.sqrt(q_yb / 63.0 + q_rg / 63.0) + 0.3 * math.sqrt(
                    mean_yb * mean_yb + mean_rg * mean_rg
                )
                for f in range(12):  # log(1 + x), NaN where not finite, as in `fade_features`
                    x = raw[f]
                    features[f, pv, pu] = math.log1p(x) if math.isfinite(x) else np.nan
        return features

    return (
        restored_levels,
        colour_planes,
        local_moments,
        pixel_maps,
        opponent_contrast,
        contrast_response,
        patch_features,
    )


_COMPILED = None


def _compiled():
    global _COMPILED
    if _COMPILED is None:
        _COMPILED = _kernels()
    return _COMPILED


def fade_features_of_levels(planes: np.ndarray, constant_windows: ConstantWindowTable) -> np.ndarray:
    """FADE's log(1 + x) features of one frame's 8-bit levels. (3, H, W) uint8, H and W multiples of 8
    → (12, H/8, W/8) float64, NaN where `fade_features` has NaN."""
    _, colour_planes, local_moments, pixel_maps, opponent_contrast, contrast_response, patch_features = (
        _compiled()
    )
    grey, channels = colour_planes(
        planes, np.array(_RGB2GRAY_HIGH), np.array(_RGB2GRAY_LOW), np.array(_CE_CHANNEL_WEIGHTS[0])
    )
    mu, moment = local_moments(grey, np.array(_MSCN_COLUMN_TAPS), np.array(_MSCN_ROW_TAPS), _MSCN_RADIUS)
    # The tables in float32, as torch uses them.
    table = constant_windows
    tables = (t.detach().cpu().numpy().astype(np.float32) for t in (table.sigma, table.mscn, table.cv))
    mscn, sigma, cv = pixel_maps(grey, mu, moment, *tables, np.float32(_CONSTANT_WINDOW_VARIANCE))
    contrast, peaks = opponent_contrast(channels, np.array(_CE_TAPS[::-1], np.float32), _CE_BORDER)
    response = contrast_response(
        contrast,
        peaks,
        np.array(_CE_THRESHOLDS, np.float32),
        np.float32(_CE_SEMISATURATION),
        np.float32(_CE_MIN_RESPONSE),
    )
    return patch_features(grey, mscn, sigma, cv, response, channels, planes)


def load() -> float:
    """Compile the loops, or load them from numba's cache, now rather than at the first fitness call;
    returns the seconds it took (a minute fraction once cached)."""
    start = time.perf_counter()
    image = torch.full((1, 3, 16, 16), 0.5)
    image[..., ::2, :] = 0.25  # some texture, so that no branch of the loops is left uncompiled
    transmission = torch.full((1, 1, 16, 16), 0.5)
    light, t0 = torch.full((1, 3), 0.9), torch.full((1,), 0.1)
    fog_density_of_restored(image, transmission, light, t0, load_fade_parameters())
    return time.perf_counter() - start


def restored_levels(
    image: torch.Tensor, transmission: torch.Tensor, light: torch.Tensor, t0: torch.Tensor
) -> np.ndarray:
    """The 8-bit levels FADE reads of each restored frame `recover(image, transmission, light, t0)`.

    Args:
        image: (1, 3, H, W) float32 in [0, 1] RGB; transmission: (P, 1, H, W) refined t;
        light: (P, 3); t0: (P,).
    Returns:
        (P, 3, H, W) uint8.
    """
    with torch.no_grad():
        floor = t0.to(torch.float32).clamp_min(T0_FLOOR)
        arrays = (image[0], transmission[:, 0], light, floor)
        return _compiled()[0](*(np.ascontiguousarray(a.to(torch.float32).numpy()) for a in arrays))


def fog_density_of_levels(levels: np.ndarray, params: FadeParameters) -> torch.Tensor:
    """FADE density of each frame of 8-bit levels, as `FadeDensity` with `params` gives it (needs numba:
    see `available`). (N, 3, H, W) uint8, H and W ≥ 16 (trimmed to whole patches) → (N,) float64."""
    height, width = (levels.shape[-2] // PATCH) * PATCH, (levels.shape[-1] // PATCH) * PATCH
    features = np.stack(
        [
            fade_features_of_levels(np.ascontiguousarray(frame[:, :height, :width]), params.constant_windows)
            for frame in levels
        ]
    )
    return fog_density_from_features(torch.from_numpy(features), params.fogfree, params.foggy)


def fog_density_of_restored(
    image: torch.Tensor,
    transmission: torch.Tensor,
    light: torch.Tensor,
    t0: torch.Tensor,
    params: FadeParameters,
) -> torch.Tensor:
    """FADE density of each restored frame `recover(image, transmission, light, t0)`: `restored_levels`'
    arguments, H and W ≥ 16, and FADE's `params`. Returns (P,) float64."""
    return fog_density_of_levels(restored_levels(image, transmission, light, t0), params)
