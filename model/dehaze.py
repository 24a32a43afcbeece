"""Dark-channel dehazing (He et al. 2011) with Shiau's weighted atmospheric light, after Padmini & Shankar.

Pure tensor functions, export-safe by construction (no unfold, no linalg.solve, no Python branch on a
tensor's value). Images are float in [0, 1], RGB, shaped (B, 3, H, W). The continuous parameters
(W_d, ω, t0) are (P,) tensors: one image and P parameter rows give P restored images in one pass.

The haze model (He eq. 1): H(x) = J(x)·t(x) + A·(1 − t(x)), with H the hazy image, J the scene
radiance, t the transmission and A the atmospheric light.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F
from kornia.filters import guided_blur

# BT.601 luma weights, in thousandths so the grey level of a uint8 pixel is computed exactly.
_LUMA_PERMILLE = (299.0, 587.0, 114.0)
# Smallest transmission the recovery divides by, whatever t0 a caller passes (the lower PSO bound).
T0_FLOOR = 1e-4
# Smallest atmospheric light a channel is divided by (a black frame has A = 0).
A_FLOOR = 1e-3


class DehazeResult(NamedTuple):
    restored: torch.Tensor  # (P, 3, H, W) float in [0, 1]
    transmission: torch.Tensor  # (P, 1, H, W) refined t in [0, 1]
    atmospheric_light: torch.Tensor  # (P, 3) A per channel
    dark_channel: torch.Tensor  # (B, 1, H, W) dark channel of the hazy image


def frame_to_image(frame: torch.Tensor) -> torch.Tensor:
    """Camera frame to model image.

    Args:
        frame: (H, W, 3) uint8, RGB.
    Returns:
        (1, 3, H, W) float32 in [0, 1].
    """
    return frame.permute(2, 0, 1).unsqueeze(0).to(torch.float32) / 255.0


def image_to_frame(image: torch.Tensor) -> torch.Tensor:
    """(..., 3, H, W) float in [0, 1] → (..., H, W, 3) uint8, rounded half up: floor(255·x + 0.5)
    (the cast truncates, and every value is non-negative)."""
    return (image.clamp(0.0, 1.0) * 255.0 + 0.5).to(torch.uint8).movedim(-3, -1)


def grey(image: torch.Tensor) -> torch.Tensor:
    """BT.601 luma Y = 0.299 R + 0.587 G + 0.114 B (the guided filter's guide).

    Args:
        image: (B, 3, H, W) float in [0, 1].
    Returns:
        (B, 1, H, W), same dtype.
    """
    r, g, b = image.unbind(1)
    return ((_LUMA_PERMILLE[0] * r + _LUMA_PERMILLE[1] * g + _LUMA_PERMILLE[2] * b) / 1000.0).unsqueeze(1)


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
    levels = (image.detach() * 255.0).round()
    r, g, b = levels.unbind(1)
    weighted = _LUMA_PERMILLE[0] * r + _LUMA_PERMILLE[1] * g + _LUMA_PERMILLE[2] * b
    return torch.floor((weighted + 500.0) / 1000.0).unsqueeze(1)


def min_filter(x: torch.Tensor, size: int) -> torch.Tensor:
    """Grey-scale erosion over a size×size square, as two separable 1D passes.

    Written as −max_pool2d(−x) with replicate padding: bit-exact against cv2.erode with its default
    border (replicated border pixels are inside every window that reaches them).

    Args:
        x: (B, C, H, W).
        size: odd window side in pixels.
    Returns:
        (B, C, H, W).
    """
    r = size // 2
    if r == 0:
        return x
    neg = F.pad(-x, (r, r, r, r), mode="replicate")
    neg = F.max_pool2d(neg, kernel_size=(1, size), stride=1)
    return -F.max_pool2d(neg, kernel_size=(size, 1), stride=1)


def dark_channel(image: torch.Tensor, patch: int) -> torch.Tensor:
    """He's dark channel: D(x) = min over Ω(x) of min over c of I_c (He eq. 5).

    Args:
        image: (B, 3, H, W).
        patch: side p of the square neighbourhood Ω (3 as in Shiau, 15 as in He).
    Returns:
        (B, 1, H, W).
    """
    return min_filter(image.amin(dim=1, keepdim=True), patch)


def otsu_threshold(levels: torch.Tensor) -> torch.Tensor:
    """Otsu's threshold T of integer grey levels; "bright" means level > T.

    Follows OpenCV's THRESH_OTSU exactly (first maximum of the between-class variance
    q1·q2·(μ1 − μ2)², classes with weight below FLT_EPSILON skipped, T = 0 when no split exists) and
    is computed in float64 so ties resolve as in OpenCV. The histogram is a scatter_add into 256 bins.

    Args:
        levels: (B, 1, H, W) float holding integers 0..255.
    Returns:
        (B,) float32 thresholds.
    """
    batch = levels.shape[0]
    index = levels.reshape(batch, -1).to(torch.int64)
    ones = torch.ones_like(index, dtype=torch.float64)
    hist = torch.zeros(batch, 256, dtype=torch.float64, device=levels.device).scatter_add(1, index, ones)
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
    image: torch.Tensor, dark: torch.Tensor, bright: torch.Tensor, w_d: torch.Tensor
) -> torch.Tensor:
    """Shiau's weighted atmospheric light A = W_b·H(s1, t1) + W_d·H(s2, t2), W_b = 1 − W_d.

    (s1, t1) is the pixel of the largest dark-channel value inside the bright region, (s2, t2) the one
    inside the dark region (first in raster order on ties). A region that is empty borrows the other
    region's pixel, so A stays finite for uniform frames. Gradients flow to W_d and to the two pixels.

    Args:
        image: (1, 3, H, W) hazy image H.
        dark: (1, 1, H, W) its dark channel.
        bright: (1, 1, H, W) 1.0 in the bright region (grey > T), 0.0 in the dark region.
        w_d: (P,) weight of the dark region.
    Returns:
        (P, 3).
    """
    dark_flat = dark.detach().reshape(-1)
    bright_flat = bright.reshape(-1)
    pixels = image.reshape(3, -1)

    def brightest_dark_pixel(region: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        # Outside the region the score is −1, below every dark-channel value in [0, 1].
        score = dark_flat * region + (region - 1.0)
        index = score.argmax(dim=0, keepdim=True)
        present = (score.index_select(0, index) >= 0.0).to(image.dtype)
        return pixels.index_select(1, index).reshape(3), present

    pixel_bright, has_bright = brightest_dark_pixel(bright_flat)
    pixel_dark, has_dark = brightest_dark_pixel(1.0 - bright_flat)
    h1 = has_bright * pixel_bright + (1.0 - has_bright) * pixel_dark
    h2 = has_dark * pixel_dark + (1.0 - has_dark) * pixel_bright
    w_d = w_d.reshape(-1, 1)
    return (1.0 - w_d) * h1 + w_d * h2


def raw_transmission(
    image: torch.Tensor, light: torch.Tensor, omega: torch.Tensor, patch: int
) -> torch.Tensor:
    """t̃(x) = 1 − ω · min over Ω(x) of min over c of H_c / A_c (He eq. 12).

    Args:
        image: (1, 3, H, W).
        light: (P, 3) atmospheric light, floored at A_FLOOR before dividing.
        omega: (P,) share of haze removed.
        patch: side of Ω.
    Returns:
        (P, 1, H, W).
    """
    normalised = image / light.clamp_min(A_FLOOR).reshape(-1, 3, 1, 1)
    return 1.0 - omega.reshape(-1, 1, 1, 1) * dark_channel(normalised, patch)


def refine_transmission(
    guide: torch.Tensor, transmission: torch.Tensor, radius: int, eps: float, subsample: int
) -> torch.Tensor:
    """Guided-filter refinement of t with the grey image as guide (He et al. 2013), clamped to [0, 1].

    kornia's grey-guided `guided_blur`, separable box means, reflect borders; `subsample` > 1 is the
    fast guided filter (He & Sun 2015): statistics on a nearest-subsampled grid, coefficients
    resized back bilinearly.

    Args:
        guide: (1, 1, H, W) grey image.
        transmission: (P, 1, H, W).
        radius: window radius r (window 2r + 1 at full resolution).
        eps: regularisation of the guide's local variance.
        subsample: fast guided filter factor (1 = exact guided filter).
    Returns:
        (P, 1, H, W).
    """
    guide = guide.expand_as(transmission)
    refined = guided_blur(guide, transmission, 2 * radius + 1, eps, "reflect", subsample, separable=True)
    return refined.clamp(0.0, 1.0)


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
    return ((image - light) / torch.maximum(transmission, floor) + light).clamp(0.0, 1.0)


def dehaze(
    image: torch.Tensor,
    w_d: torch.Tensor,
    omega: torch.Tensor,
    t0: torch.Tensor,
    patch: int = 3,
    radius: int = 20,
    eps: float = 1e-3,
    subsample: int = 4,
) -> DehazeResult:
    """The whole dehazing chain for one image and P parameter rows.

    Args:
        image: (1, 3, H, W) float in [0, 1], RGB.
        w_d, omega, t0: (P,) parameter rows.
        patch: dark-channel patch side; radius, eps, subsample: guided filter.
    Returns:
        DehazeResult with P restored images, transmissions and atmospheric lights.
    """
    dark = dark_channel(image, patch)
    levels = grey_levels(image)
    bright = (levels > otsu_threshold(levels).reshape(-1, 1, 1, 1)).to(image.dtype)
    light = atmospheric_light(image, dark, bright, w_d)
    transmission = refine_transmission(
        grey(image), raw_transmission(image, light, omega, patch), radius, eps, subsample
    )
    return DehazeResult(recover(image, transmission, light, t0), transmission, light, dark)
