"""Steps 1–2 of the visibility graph: BT.601 grey levels and Canny-Deriche edges (Deriche's smoothing and
derivative filters as truncated FIR kernels over row bands, non-maximum suppression, double threshold,
hysteresis as a bounded number of constrained dilations)."""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
import torch.nn.functional as F

from fogsight.runtime.physics import BT601_PERMILLE

_LUMA_PERMILLE = tuple(float(w) for w in BT601_PERMILLE)


class Edges(NamedTuple):
    edges: torch.Tensor  # (H, W) float 1.0 on an edge pixel, 0.0 elsewhere
    gx: torch.Tensor  # (H, W) horizontal derivative, grey levels per pixel
    gy: torch.Tensor  # (H, W) vertical derivative (positive downwards), grey levels per pixel
    squared_magnitude: torch.Tensor  # (H, W) gx² + gy², (grey levels per pixel)²
    # (H, W) bool: the gradient within 22.5° of the vertical (None: `blocking_edges` computes it)
    vertical: torch.Tensor | None = None


def frame_grey(frame: torch.Tensor) -> torch.Tensor:
    """Grey levels Y = 0.299 R + 0.587 G + 0.114 B of the camera frame (not rounded).

    The frame's levels in memory order are R, G, B, R, G, B, …: one convolution with the weights
    (299, 587, 114) and stride 3 gives 1000·Y (faster in onnxruntime than transposing the frame into
    planes or a (H·W, 3) × (3, 1) product).

    Args:
        frame: (H, W, 3) uint8 RGB.
    Returns:
        (H, W) float32 in [0, 255].
    """
    height, width = frame.shape[0], frame.shape[1]
    weights = torch.tensor(_LUMA_PERMILLE, dtype=torch.float32, device=frame.device).reshape(1, 1, 3)
    levels = frame.to(torch.float32).reshape(1, 1, height * width * 3)
    permille = F.conv1d(levels, weights, stride=3).reshape(height, width)  # integers < 2²⁴: exact
    # Scaled after the reshape: onnxruntime would fold a scale right after the convolution into its
    # weights (0.299, …), which rounds differently from luma_permille(…) / 1000.
    return permille * (1.0 / 1000.0)


def deriche_radius(alpha: float, tail: float = 1e-3) -> int:
    """Half-length of the truncated kernels: the smallest r with (1 + αr)·e^(−αr) < tail."""
    r = 1
    while (1.0 + alpha * r) * math.exp(-alpha * r) >= tail:
        r += 1
    return r


def deriche_kernels(alpha: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Deriche's optimal edge filters (Deriche 1987) as closed-form impulse responses, truncated.

    Smoothing f(x) = c₀·(1 + α|x|)·e^(−α|x|), normalised to Σ f = 1; derivative (as a correlation
    weight) g(x) = c₁·x·e^(−α|x|), normalised to Σ x·g(x) = 1 so that a ramp of slope 1 gives 1.

    Args:
        alpha: Deriche's α (larger is sharper); the kernels have 2·deriche_radius(α) + 1 taps.
    Returns:
        smoothing (2r + 1,), derivative (2r + 1,), float32.
    """
    r = deriche_radius(alpha)
    x = torch.arange(-r, r + 1, dtype=torch.float64)
    decay = torch.exp(-alpha * x.abs())
    smooth = (1.0 + alpha * x.abs()) * decay
    deriv = x * decay
    return (smooth / smooth.sum()).float(), (deriv / (x * deriv).sum()).float()


def _depthwise(x: torch.Tensor, taps: torch.Tensor, vertical: bool) -> torch.Tensor:
    """One 1D filter applied to every channel of x (a depthwise convolution, no padding).

    Args:
        x: (1, C, h, w); taps: (2r + 1,); vertical: filter along h, else along w.
    Returns:
        (1, C, h − 2r, w) when vertical, else (1, C, h, w − 2r).
    """
    channels = x.shape[1]
    shape = (channels, 1, -1, 1) if vertical else (channels, 1, 1, -1)
    weight = taps.to(x.device).reshape(1, 1, -1).expand(channels, -1, -1).reshape(shape)
    return F.conv2d(x, weight, groups=channels)


def _row_bands(rows: torch.Tensor, height, count: int, band: int, halo: int) -> torch.Tensor:
    """The rows of an image cut into `count` bands of `band` rows, each with `halo` rows of its
    neighbours on either side (rows outside the image repeat its first or last row).

    Args:
        rows: (R, W), the image in its first `height` rows (H, count·band ≥ H; the others unused).
    Returns:
        (1, count, band + 2·halo, W): band c holds the image rows c·band − halo … c·band + band + halo − 1.
    """
    first = torch.arange(count, device=rows.device).reshape(-1, 1) * band - halo
    index = (first + torch.arange(band + 2 * halo, device=rows.device).reshape(1, -1)).clamp(0, height - 1)
    return rows.index_select(0, index.reshape(-1)).reshape(1, count, band + 2 * halo, rows.shape[1])


# Row bands of the Deriche convolutions: onnxruntime runs a depthwise convolution whose channel count
# is a multiple of its vector block (8 with AVX2, 16 with AVX-512) in its blocked NCHWc layout, about
# three times faster than a single-channel or batched 1D convolution; the frame's rows, cut into this
# many bands, are the channels.
_BANDS = 16


def deriche_gradient(grey: torch.Tensor, alpha: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Separable Deriche gradient: gx = g_u ∗ f_v ∗ I, gy = f_u ∗ g_v ∗ I (replicate borders).

    The frame's columns are replicated r either side, its rows cut into _BANDS bands of
    n = ⌈H/_BANDS⌉ rows with r rows of their neighbours on either side (rows outside the frame
    repeat the first or last row: the replicate border), the channels of depthwise convolutions:
    the vertical pass (f_v∗I and g_v∗I) first, then the horizontal pass on its outputs, which
    needs no rows of the neighbouring bands. The four convolutions run one after the other in
    onnxruntime's blocked layout (one reorder in, two out: the horizontal-first order needs the
    bands regrouped between the passes, two more reorders and a second gather).

    Args:
        grey: (H, W) grey levels.
    Returns:
        gx, gy (H, W), grey levels per pixel (gy positive downwards).
    """
    smooth, deriv = deriche_kernels(alpha)
    r = (smooth.numel() - 1) // 2
    height, width = grey.shape[0], grey.shape[1]
    band = (height + _BANDS - 1) // _BANDS
    x = F.pad(grey.reshape(1, 1, height, width), (r, r, 0, 0), mode="replicate")
    bands = _row_bands(x.reshape(height, width + 2 * r), height, _BANDS, band, r)
    along_v = _depthwise(bands, smooth, vertical=True)  # f_v∗I, (1, _BANDS, n, W + 2r)
    across_v = _depthwise(bands, deriv, vertical=True)  # g_v∗I
    gx = _depthwise(along_v, deriv, vertical=False)
    gy = _depthwise(across_v, smooth, vertical=False)
    return gx.reshape(_BANDS * band, width)[:height], gy.reshape(_BANDS * band, width)[:height]


def _shifted(x: torch.Tensor, dv: int, du: int) -> torch.Tensor:
    """x[v + dv, u + du] for each (v, u), zero outside the frame; x: (H, W), |dv|, |du| ≤ 1.

    One pad that crops one side and pads the other (a single ONNX Pad; two slices of a padded copy
    would be three full-frame copies).
    """
    return F.pad(x, (-du, du, -dv, dv))


def non_maximum_suppression(
    gx: torch.Tensor, gy: torch.Tensor, magnitude: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Canny's thinning: keep a pixel whose magnitude is a maximum along its gradient direction.

    The direction is quantised to 0°, 45°, 90°, 135° by comparing |gy| with tan(22.5°)·|gx| and
    tan(67.5°)·|gx| (no atan); a pixel survives when its magnitude is > the neighbour behind it and
    ≥ the one ahead (one pixel of a plateau survives).

    Per direction d one float comparison does both tests: G[x] = M[x] > M[x − d] is the test behind,
    and the test ahead, M[x] ≥ M[x + d], is ¬G[x + d] (a shift of the boolean G, padded with False:
    outside the frame M ≥ 0 is always ≥ the zero border). One float Pad and comparison per
    direction instead of two of each.

    Args:
        gx, gy: (H, W); magnitude: (H, W) the gradient magnitude or any increasing function of it,
            ≥ 0 (`canny_deriche` passes the squared magnitude: no square root).
    Returns:
        keep (H, W) bool, True where the pixel is a directional maximum; vertical (H, W) bool, the
        pixels whose gradient is within 22.5° of the vertical (|gy| ≥ tan 67.5°·|gx|).
    """
    # |gy| ≤ tan 22.5°·|gx| and |gy| ≥ tan 67.5°·|gx| on the squares (no absolute values).
    gxx, gyy = gx * gx, gy * gy
    horizontal = gyy <= 0.17157288 * gxx  # gradient along u: compare left/right
    vertical = gyy >= 5.82842712 * gxx
    diagonal = ~(horizontal | vertical)
    same_sign = (gx * gy) > 0  # gradient towards (+u, +v): the ↘ diagonal
    pairs = (
        (horizontal, (0, 1)),
        (vertical, (1, 0)),
        (diagonal & same_sign, (1, 1)),
        (diagonal & ~same_sign, (1, -1)),
    )
    keep = None
    for sector, (dv, du) in pairs:
        above_behind = magnitude > _shifted(magnitude, -dv, -du)  # M[x] > M[x − d]
        below_ahead = _shifted(above_behind, dv, du)  # M[x + d] > M[x]
        is_max = sector & above_behind & ~below_ahead
        keep = is_max if keep is None else keep | is_max
    return keep, vertical


def hysteresis(strong: torch.Tensor, weak: torch.Tensor, rounds: int) -> torch.Tensor:
    """Canny's hysteresis as `rounds` constrained dilations: E ← weak · dilate₃ₓ₃(E), from E = strong.

    Exact for weak chains reaching at most `rounds` pixels from a strong pixel.

    Args:
        strong, weak: (H, W) float 0/1, strong ⊆ weak.
    Returns:
        (H, W) float 0/1.
    """
    edges = strong.unsqueeze(0).unsqueeze(0)
    weak = weak.unsqueeze(0).unsqueeze(0)
    for _ in range(rounds):
        edges = F.max_pool2d(edges, kernel_size=3, stride=1, padding=1) * weak
    return edges.squeeze(0).squeeze(0)


def canny_deriche(
    grey: torch.Tensor, alpha: float, low: torch.Tensor, high: torch.Tensor, rounds: int
) -> Edges:
    """Canny-Deriche edges: Deriche gradient, non-maximum suppression, double threshold, hysteresis.

    Args:
        grey: (H, W) grey levels.
        alpha: Deriche's α.
        low, high: () thresholds on the gradient magnitude, grey levels per pixel.
        rounds: hysteresis dilations.
    Returns:
        Edges.
    """
    gx, gy = deriche_gradient(grey, alpha)
    # The squared magnitude throughout: the thinning and the thresholds only compare magnitudes.
    squared = gx * gx + gy * gy
    thin, vertical = non_maximum_suppression(gx, gy, squared)
    strong = (thin & (squared > high * high)).to(grey.dtype)
    weak = (thin & (squared > low * low)).to(grey.dtype)
    return Edges(hysteresis(strong, weak, rounds), gx, gy, squared, vertical)
