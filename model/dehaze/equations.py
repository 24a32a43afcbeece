"""The paper's equations (Padmini & Shankar on He et al. 2011, Shiau's atmospheric light), one pure
function each: BT.601 grey levels, the min/max filters, He's dark channel (eq. 5), Otsu's threshold,
Shiau's weighted atmospheric light, the raw transmission (He eq. 12) and the recovery (He eq. 22).

Images are float, RGB, shaped (B, 3, H, W); the continuous parameters (W_d, ω, t0) are (P,) tensors."""

from __future__ import annotations

import kornia
import torch
import torch.nn.functional as F

from fogsight.runtime.physics import BT601, BT601_PERMILLE

_LUMA_PERMILLE = tuple(float(w) for w in BT601_PERMILLE)


# Smallest transmission the recovery divides by, whatever t0 a caller passes (the lower PSO bound).
T0_FLOOR = 1e-4


# Smallest atmospheric light a channel is divided by (a black frame has A = 0).
A_FLOOR = 1e-3


def channel_min(image: torch.Tensor) -> torch.Tensor:
    """min over c of I_c, as elementwise minima of the three planes (onnxruntime's ReduceMin over the
    channel axis costs about three times as much).

    Args:
        image: (B, 3, H, W).
    Returns:
        (B, 1, H, W).
    """
    return torch.minimum(torch.minimum(image[:, 0:1], image[:, 1:2]), image[:, 2:3])


def grey(image: torch.Tensor) -> torch.Tensor:
    """BT.601 luma Y = 0.299 R + 0.587 G + 0.114 B (the guided filter's guide in the float path):
    kornia's colour conversion with the weights of `fogsight.runtime.physics` (the device graph guides
    by the integer `luma_permille` instead, and the two agree to float rounding).

    Args:
        image: (B, 3, H, W) float in [0, 1].
    Returns:
        (B, 1, H, W), same dtype.
    """
    return kornia.color.rgb_to_grayscale(image, rgb_weights=image.new_tensor(BT601))


def grey_levels(image: torch.Tensor) -> torch.Tensor:
    """Integer grey levels 0..255 of an image whose values are uint8 levels / 255.

    Y = floor((299 R + 587 G + 114 B + 500) / 1000) on the integer channel values: the BT.601 luma
    rounded half up, computed exactly in float32 (the sums stay below 2^24). Not differentiable
    (it only decides the bright/dark split of the atmospheric light).

    Args:
        image: (B, 3, H, W) float in [0, 1].
    Returns:
        (B, 1, H, W) float holding integers 0..255.
    """
    return levels_from_luma(luma_permille((image.detach() * 255.0).round()))


def levels_from_luma(luma: torch.Tensor) -> torch.Tensor:
    """floor((luma + 500) / 1000): grey levels from `luma_permille` of integer levels (exact in float32:
    the float 0.001 lies above 1/1000, and a non-multiple of 1000 is 0.001 away from the next level).

    Args:
        luma: (B, 1, H, W) float holding integers.
    Returns:
        (B, 1, H, W) float holding integers 0..255.
    """
    return torch.floor((luma + 500.0) * (1.0 / 1000.0))


def luma_permille(levels: torch.Tensor) -> torch.Tensor:
    """299 R + 587 G + 114 B: a thousand times the BT.601 luma of channel levels.

    Args:
        levels: (B, 3, H, W).
    Returns:
        (B, 1, H, W).
    """
    r, g, b = levels[:, 0:1], levels[:, 1:2], levels[:, 2:3]
    return _LUMA_PERMILLE[0] * r + _LUMA_PERMILLE[1] * g + _LUMA_PERMILLE[2] * b


def max_filter(x: torch.Tensor, size: int, stride: int = 1) -> torch.Tensor:
    """Grey-scale dilation over a size×size square, optionally only at the pixels of `subsample_grid`.

    A max pool whose own padding stands for the border: the pool ignores the padded cells, which for a
    maximum is the same as cv2's replicated border (a replicated pixel is inside every window that
    reaches it). No Pad node: one full-frame pass fewer than an explicitly padded pool. Small windows
    take one 2D pool (faster in onnxruntime), larger ones two separable 1D passes. With stride s > 1
    the result is `subsample_grid(max_filter(x, size), s)`, computed without the full-resolution pass.

    Args:
        x: (B, C, H, W).
        size: odd window side in pixels.
        stride: 1, or the subsampling factor of the grid to evaluate on.
    Returns:
        (B, C, H, W), or (B, C, h, w) on the grid.
    """
    r = size // 2
    if stride == 1:
        if size <= 5:
            return F.max_pool2d(x, kernel_size=size, stride=1, padding=r)
        x = F.max_pool2d(x, kernel_size=(1, size), stride=1, padding=(0, r))
        return F.max_pool2d(x, kernel_size=(size, 1), stride=1, padding=(r, 0))
    offset = (stride - 1) // 2
    rows, cols = (x.shape[2] - 1 - offset) // stride + 1, (x.shape[3] - 1 - offset) // stride + 1
    # The first window starts r − offset pixels before the frame: pad that much (the pool's padding
    # is symmetric), or cut pixels off when the grid starts further in than r.
    lead = r - offset
    if lead < 0:
        x = x[:, :, -lead:, -lead:]
        lead = 0
    # ceil_mode keeps the last windows that run past the bottom and right edges; it can also add one
    # window too many there, which the final slice drops (on the grid, a few hundred bytes).
    if size <= 5:
        x = F.max_pool2d(x, kernel_size=size, stride=stride, padding=lead, ceil_mode=True)
    else:
        x = F.max_pool2d(x, kernel_size=(1, size), stride=(1, stride), padding=(0, lead), ceil_mode=True)
        x = F.max_pool2d(x, kernel_size=(size, 1), stride=(stride, 1), padding=(lead, 0), ceil_mode=True)
    # narrow, not a slice: the tracer then sizes the grid by `rows` and `cols` at every frame size (a
    # slice takes the pool's size, which it only knows for sizes of the traced frame's residue mod s).
    return x.narrow(2, 0, rows).narrow(3, 0, cols)


def min_filter(x: torch.Tensor, size: int, stride: int = 1) -> torch.Tensor:
    """Grey-scale erosion over a size×size square: −max_filter(−x), bit-exact against cv2.erode with its
    default border. Callers that can produce −x for free (a scale they apply anyway) call `max_filter`.

    Args:
        x: (B, C, H, W).
        size: odd window side in pixels.
        stride: 1, or the subsampling factor of `subsample_grid` to evaluate on.
    Returns:
        (B, C, H, W), or (B, C, h, w) on the grid.
    """
    return -max_filter(-x, size, stride)


def dark_channel(image: torch.Tensor, patch: int) -> torch.Tensor:
    """He's dark channel: D(x) = min over Ω(x) of min over c of I_c (He eq. 5).

    Args:
        image: (B, 3, H, W).
        patch: side p of the square neighbourhood Ω (3 as in Shiau, 15 as in He).
    Returns:
        (B, 1, H, W).
    """
    return min_filter(channel_min(image), patch)


def level_histogram(levels: torch.Tensor) -> torch.Tensor:
    """Counts of the levels 0..255, exact (float32 counts are exact up to 2^24 pixels in one bin).

    onnxruntime's ScatterElements costs about 8 ns per index, so the levels are counted in pairs: the
    first half of the pixels against the second half in a joint 257 × 257 histogram (half as many
    indices), whose row and column sums add up to the histogram. A ghost pixel of level 256 makes the
    count even when it is odd (when it is even, the ghost is the one left over), and its bin is dropped.

    Args:
        levels: (B, 1, H, W) float holding integers 0..255.
    Returns:
        (B, 256) float32 counts.
    """
    batch, bins = levels.shape[0], 257
    ghost = torch.full((batch, 1), bins - 1.0, dtype=levels.dtype, device=levels.device)
    flat = torch.cat([levels.reshape(batch, -1), ghost], dim=1)
    half = flat.shape[1] // 2
    index = (flat[:, :half] * bins + flat[:, half : 2 * half]).to(torch.int64)
    ones = torch.ones_like(index, dtype=torch.float32)
    zeros = torch.zeros(batch, bins * bins, dtype=torch.float32, device=levels.device)
    joint = zeros.scatter_add(1, index, ones).reshape(batch, bins, bins)
    return (joint.sum(dim=2) + joint.sum(dim=1))[:, : bins - 1]


def otsu_threshold(levels: torch.Tensor) -> torch.Tensor:
    """Otsu's threshold T of integer grey levels; "bright" means level > T.

    Follows OpenCV's THRESH_OTSU exactly (first maximum of the between-class variance
    q1·q2·(μ1 − μ2)², classes with weight below FLT_EPSILON skipped, T = 0 when no split exists) and
    is computed in float64 so ties resolve as in OpenCV. The histogram is exact: see `level_histogram`.

    Args:
        levels: (B, 1, H, W) float holding integers 0..255.
    Returns:
        (B,) float32 thresholds.
    """
    hist = level_histogram(levels).to(torch.float64)
    p = hist / hist.sum(dim=1, keepdim=True)
    bins = torch.arange(256, dtype=torch.float64, device=levels.device)
    q1 = p.cumsum(dim=1)
    q2 = 1.0 - q1
    mass1 = (p * bins).cumsum(dim=1)
    mu = mass1[:, -1:]
    eps = 1.1920928955078125e-07  # FLT_EPSILON, OpenCV's guard
    valid = ((torch.minimum(q1, q2) >= eps) & (torch.maximum(q1, q2) <= 1.0 - eps)).to(torch.float64)
    mu1 = mass1 / q1.clamp_min(eps)
    mu2 = (mu - q1 * mu1) / q2.clamp_min(eps)
    sigma = q1 * q2 * (mu1 - mu2).square() * valid
    return sigma.argmax(dim=1).to(torch.float32)


def atmospheric_light(
    pixels: torch.Tensor, dark: torch.Tensor, bright: torch.Tensor, w_d: torch.Tensor
) -> torch.Tensor:
    """Shiau's weighted atmospheric light A = W_b·H(s1, t1) + W_d·H(s2, t2), W_b = 1 − W_d.

    (s1, t1) is the pixel of the largest dark-channel value inside the bright region, (s2, t2) the one
    inside the dark region (first in raster order on ties). A region that is empty borrows the other
    region's pixel, so A stays finite for uniform frames. Gradients flow to W_d and to the two pixels.

    Args:
        pixels: (H·W, 3) the hazy image H's pixels in raster order (a view of the camera's HWC frame,
            so the pixel is read by its flat index: no row/column arithmetic).
        dark: (1, 1, H, W) its dark channel, in [0, 1].
        bright: (1, 1, H, W) 1.0 in the bright region (grey > T), 0.0 in the dark region.
        w_d: (P,) weight of the dark region.
    Returns:
        (P, 3).
    """
    dark = dark.detach()
    # Region membership as an offset above every dark-channel value (all in [0, 1]): bright pixels
    # score at least `offset` in score_bright, dark-region pixels at least 0 in score_dark, the other
    # region below. A constant rather than the maximum + 1: no full-frame reduction.
    offset = torch.full((1,), 2.0, dtype=dark.dtype, device=dark.device)
    marked = bright * 2.0
    # The scores are flattened, not the image or the dark channel: onnxruntime copies a reshaped
    # tensor that has other consumers.
    score_bright, score_dark = (dark + marked).reshape(-1), (dark - marked).reshape(-1)

    def brightest_dark_pixel(score: torch.Tensor, floor: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        index = score.argmax(dim=0, keepdim=True)
        present = (score.index_select(0, index) >= floor).to(w_d.dtype)
        return pixels.index_select(0, index).reshape(3).to(w_d.dtype), present

    pixel_bright, has_bright = brightest_dark_pixel(score_bright, offset)
    pixel_dark, has_dark = brightest_dark_pixel(score_dark, torch.zeros_like(offset))
    h1 = has_bright * pixel_bright + (1.0 - has_bright) * pixel_dark
    h2 = has_dark * pixel_dark + (1.0 - has_dark) * pixel_bright
    w_d = w_d.reshape(-1, 1)
    return (1.0 - w_d) * h1 + w_d * h2


def raw_transmission(
    grid_minimum: torch.Tensor, light: torch.Tensor, omega: torch.Tensor, full_scale: float = 1.0
) -> torch.Tensor:
    """t̃(x) = 1 − ω · min over Ω(x) of min over c of H_c / A_c (He eq. 12).

    Dividing by A_c > 0 commutes with the minimum over Ω (and rounds monotonically in floating point),
    so the min filter is taken once per channel on the image and the division is done on the grid:
    min over Ω of H_c / A_c = (min over Ω of H_c) / A_c, exactly. The P parameter rows then cost
    grid-sized operations only.

    Args:
        grid_minimum: (1, 3, h, w) min over Ω of each channel H_c, on the pixels t̃ is wanted at
            (`min_filter(image, patch, stride)`).
        light: (P, 3) atmospheric light, floored at A_FLOOR·full_scale before dividing.
        omega: (P,) share of haze removed.
        full_scale: the value of white in the image and `light` (1, or 255 for integer levels).
    Returns:
        (P, 1, h, w).
    """
    inverse = 1.0 / light.clamp_min(A_FLOOR * full_scale)
    r, g, b = (grid_minimum[:, c : c + 1] * inverse[:, c].reshape(-1, 1, 1, 1) for c in range(3))
    return 1.0 - omega.reshape(-1, 1, 1, 1) * torch.minimum(torch.minimum(r, g), b)


def recover(
    image: torch.Tensor, transmission: torch.Tensor, light: torch.Tensor, t0: torch.Tensor
) -> torch.Tensor:
    """Scene radiance J = (H − A) / max(t, t0) + A (He eq. 22), clamped to [0, 1].

    Args:
        image: (1, 3, H, W).
        transmission: (P, 1, H, W).
        light: (P, 3).
        t0: (P,) lower bound of the transmission, floored at T0_FLOOR.
    Returns:
        (P, 3, H, W).
    """
    light = light.reshape(-1, 3, 1, 1)
    floor = t0.clamp_min(T0_FLOOR).reshape(-1, 1, 1, 1)
    return ((image - light) * (1.0 / torch.maximum(transmission, floor)) + light).clamp(0.0, 1.0)
