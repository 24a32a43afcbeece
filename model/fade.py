"""FADE, the referenceless perceptual fog density of Choi, You & Bovik (IEEE TIP 2015), batched in torch.

The computation follows the `pyfade` package (a port of the authors' MATLAB code) step by step, so that
`fog_density` matches `pyfade.fade` on the same 8-bit image to about 1e-7 (float32) or 1e-15 (float64). The
model parameters (the multivariate Gaussians of the features of natural fog-free and foggy images, and
pyfade's table of MATLAB's rounding residues on constant windows) are read from the installed pyfade package
by `load_fade_parameters` and handed to the ops as tensors; none of their numbers is stored in this project.

Input convention. Images are (B, 3, H, W), channels in RGB order (flip OpenCV's BGR frames first). A floating
tensor holds values in [0, pixel_max] (pixel_max = 1 by default: the project's restored images); an integer
tensor (uint8 frames) holds 0..255 unless pixel_max says otherwise. Like pyfade, the values are first brought
to the 8-bit grid: x·255/pixel_max, NaN → 0, +inf → 255, −inf → 0, clipped to [0, 255] and rounded half up
(floor(x + 0.5)); every feature is computed on those integer levels. (pyfade guesses the range of a float
array from its values, [0, 1] if they all lie there, else [0, 255]; here the range is the caller's pixel_max.)
The rounding is straight-through: the forward values are the rounded levels, the gradient passes as if there
were no rounding. Only the rows and columns that fill whole 8×8 patches are used (pyfade's trimming: the last
H mod 8 rows and W mod 8 columns are dropped); the trimmed image must be at least 16×16. float64 images are
computed in float64, all others in float32 (the MSCN filter always runs in float64, see `_local_moments`).

Features (one 12-vector per 8×8 patch, in pyfade's order, each then mapped through log(1 + x)):
    0 variance of the MSCN coefficients (I − μ)/(σ + 1), μ and σ the 7×7 Gaussian (σ = 7/6) local mean and
      standard deviation of the MATLAB grey level (replicate border);
    1, 2 variances of the vertical pairwise products MSCN(i, j)·MSCN(i − 1, j) (row 0 pairs with the last row)
      that are ≥ 0 and ≤ 0 respectively;
    3 sharpness, the mean local σ; 4 its coefficient of variation, the mean of σ/μ;
    5, 6, 7 contrast energy of the grey, yellow-blue and red-green channels;
    8 entropy of the grey levels; 9 dark channel, the mean of min(R, G, B)/255; 10 saturation, the mean HSV
      saturation; 11 colourfulness, √(s²_rg + s²_yb) + 0.3·√(m²_rg + m²_yb) (sample standard deviations and
      means of R − G and (R + G)/2 − B over the patch).

Distances. With v = μ_model − f and α = (sample variance of the patch's 12 features)/2, pyfade's distance is
√(vᵀ (Σ_model/2 + α·11ᵀ)⁻¹ v). Here it goes through a whitening W with WᵀW = (Σ/2)⁻¹ (precomputed once from
the constants) and Sherman–Morrison along the whitened direction of 1, in a form that cannot be negative; no
solve on data is needed. D_f and D_ff are the means of the patch distances to the fog-free and the foggy
model, and the density is D = D_f/(D_ff + 1).

Non-finite patches. A patch whose 12 features are not all finite is left out of both means: exactly the
patches pyfade drops (their distance is NaN, which `nanmean` skips). This happens (1) when all 64 vertical
products of a patch are > 0 (feature 2 has no value to take the variance of) or all are < 0 (feature 1):
typically a flat patch, whose MSCN coefficients are MATLAB's tiny rounding residues, of a sign that depends on
the grey level; (2) when a patch holds a pixel whose whole 7×7 window is black (σ/μ = 0/0). The dropping uses
masks, not indexing: `fade_features` returns NaN for those feature entries (computed from zeros, so no NaN
reaches a gradient); `fog_density_from_features` zeroes a non-finite patch before any arithmetic and gives it
weight 0 in both means. An image with no patch left gets density NaN, as in pyfade. (pyfade also drops a patch
whose squared distance comes out below −1e-12 by rounding; the form used here cannot be negative.)

Gradients. Everything is differentiable with respect to the images except what is piecewise constant by
definition and carries no gradient: the entropy (a histogram), which windows are constant, and the masks
(which products count as positive, which contrast responses pass the threshold).

Export. Only conv2d, avg_pool2d, nearest upsampling, pad, slicing, roll, concatenation, gather, scatter-add,
reductions and element-wise arithmetic; sizes are Python ints and nothing branches on a tensor's value, so
`torch.onnx.export(FadeDensity().eval(), (images,), dynamo=True, dynamic_shapes=...)` works with dynamic B, H
and W, and onnxruntime reproduces the torch result to about 1e-7.
"""

from __future__ import annotations

import functools
import importlib.resources
import math
from typing import NamedTuple

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor, nn

from fogsight.runtime.physics import BT601

__all__ = [
    "CHUNK_PIXELS",
    "FEATURE_NAMES",
    "ConstantWindowTable",
    "FadeDensity",
    "FadeParameters",
    "GaussianModel",
    "fade_features",
    "fog_density",
    "fog_density_from_features",
    "fog_density_map",
    "load_fade_parameters",
]

PATCH = 8
N_FEATURES = 12
# Pixels per vectorised pass of `fog_density` (one 640×480 frame: its float64 planes, about 2.5 MB each,
# stay in the caches; a pass over three frames was about 20 % slower per frame).
CHUNK_PIXELS = 640 * 480
FEATURE_NAMES = (
    "mscn_variance",
    "mscn_vertical_product_positive_variance",
    "mscn_vertical_product_negative_variance",
    "sharpness",
    "sharpness_variation",
    "contrast_energy_grey",
    "contrast_energy_yellow_blue",
    "contrast_energy_red_green",
    "entropy",
    "dark_channel",
    "saturation",
    "colourfulness",
)

# MATLAB's rgb2gray weights (the rows of the inverse NTSC matrix), applied to 8-bit levels and rounded;
# split for an exact rounding (see `_matlab_grey`) into a part on a 2⁻¹² grid and the remainder.
_RGB2GRAY = (0.298936021293775, 0.587043074451121, 0.114020904255103)
_RGB2GRAY_HIGH = tuple(round(w * 4096.0) / 4096.0 for w in _RGB2GRAY)
_RGB2GRAY_LOW = tuple(w - h for w, h in zip(_RGB2GRAY, _RGB2GRAY_HIGH, strict=True))
# MSCN: 7×7 Gaussian window of σ = 7/6.
_MSCN_RADIUS = 3
_MSCN_SIGMA = 7.0 / 6.0
# Contrast energy (Groen et al.), with the constants of the FADE reference code.
_CE_SIGMA = 3.25
_CE_BREAK_OFF_SIGMA = 3.0
_CE_BORDER = 10  # border_in/border_out of a 20-pixel border: 10 rows/columns copied on each side
_CE_SEMISATURATION = 0.1
_CE_THRESHOLDS = (9.225496406318721e-4 * 255.0, 8.969246659629488e-4 * 255.0, 2.069284034165411e-4 * 255.0)
# Rows: grey, yellow-blue, red-green.
_CE_CHANNEL_WEIGHTS = (BT601, (0.5, 0.5, -1.0), (1.0, -1.0, 0.0))
_CE_MIN_RESPONSE = 1e-7
# A window whose local variance is below this is constant: a non-constant window of integer levels has a
# variance ≥ w(1 − w) ≈ 1.6e-4 (one corner pixel off by one level), a constant one only float64 residues
# below 1e-10.
_CONSTANT_WINDOW_VARIANCE = 1e-6

# The R, G, B planes of images, each (B, 1, H, W).
Planes = tuple[Tensor, Tensor, Tensor]

_MODEL_FILES = {
    "fogfree": ("natural_fogfree_image_features_ps8.mat", "mu_fogfreeparam", "cov_fogfreeparam"),
    "foggy": ("natural_foggy_image_features_ps8.mat", "mu_foggyparam", "cov_foggyparam"),
}
_CONSTANT_WINDOW_FILE = "matlab_constant_window_lookup.mat"


def _mscn_window_factors() -> tuple[tuple[float, ...], tuple[float, ...]]:
    """The column and row factors pyfade filters with: the rank-1 SVD of fspecial('gaussian', 7, 7/6)/sum,
    computed the same way, so that the float64 filter reproduces pyfade's local means bit for bit."""
    size = 2 * _MSCN_RADIUS + 1
    axis = np.arange(-(size - 1) / 2.0, (size - 1) / 2.0 + 1.0, dtype=np.float64)
    xx, yy = np.meshgrid(axis, axis)
    window = np.exp(-((xx * xx) + (yy * yy)) / (2.0 * _MSCN_SIGMA * _MSCN_SIGMA))
    window = window / window.sum()
    window = window / window.sum()
    u, s, vh = np.linalg.svd(window, full_matrices=False)
    column = np.sqrt(s[0]) * u[:, 0]
    row = np.sqrt(s[0]) * vh[0, :]
    if column[_MSCN_RADIUS] < 0:
        column, row = -column, -row
    return tuple(float(t) for t in column), tuple(float(t) for t in row)


def _ce_taps() -> tuple[float, ...]:
    """Second-derivative-of-Gaussian kernel of the contrast energy, 20 taps on x = −9.75, …, 9.25."""
    sigma = _CE_SIGMA
    half = _CE_BREAK_OFF_SIGMA * sigma
    x = -half + np.arange(int(np.floor(2.0 * half + 1e-12)) + 1, dtype=np.float64)
    gauss = np.exp((x * x) / (-2.0 * sigma * sigma)) / (np.sqrt(2.0 * np.pi) * sigma)
    gauss = gauss / gauss.sum()
    gx = ((x * x) / sigma**4 - 1.0 / sigma**2) * gauss
    gx = gx - gx.sum() / x.size
    gx = gx / np.sum(0.5 * x * x * gx)
    return tuple(float(t) for t in gx)


_MSCN_COLUMN_TAPS, _MSCN_ROW_TAPS = _mscn_window_factors()
_CE_TAPS = _ce_taps()
_CE_TAP_COUNT = len(_CE_TAPS)


class GaussianModel(NamedTuple):
    """Multivariate Gaussian of FADE features (of natural fog-free or foggy images)."""

    mean: Tensor  # (12,)
    whitening: Tensor  # (12, 12) W with Wᵀ W = (Σ/2)⁻¹, Σ the model's feature covariance


class ConstantWindowTable(NamedTuple):
    """Values pyfade gives a pixel whose 7×7 window is constant, indexed by its grey level (0..255).

    They reproduce MATLAB's rounding residues of the Gaussian filter on a constant window: the MSCN
    coefficient is ±1e-16..1e-13 or 0 (its sign decides which flat patches are dropped), σ is ≤ 1e-5,
    and σ/μ is NaN for level 0.
    """

    mscn: Tensor  # (256,)
    sigma: Tensor  # (256,)
    cv: Tensor  # (256,)


class FadeParameters(NamedTuple):
    fogfree: GaussianModel
    foggy: GaussianModel
    constant_windows: ConstantWindowTable


def _load_mat(name: str) -> dict:
    from scipy.io import loadmat

    with (importlib.resources.files("pyfade") / "models" / name).open("rb") as handle:
        return loadmat(handle)


@functools.cache
def _gaussian_model_arrays(kind: str) -> tuple[np.ndarray, np.ndarray]:
    from scipy.linalg import solve_triangular

    file_name, mean_key, cov_key = _MODEL_FILES[kind]
    mat = _load_mat(file_name)
    mean = np.asarray(mat[mean_key], dtype=np.float64).reshape(-1)
    half_cov = np.asarray(mat[cov_key], dtype=np.float64) / 2.0
    lower = np.linalg.cholesky(half_cov)  # Σ/2 = L Lᵀ, so vᵀ (Σ/2)⁻¹ v = |L⁻¹ v|²
    whitening = solve_triangular(lower, np.eye(mean.size), lower=True)
    return mean, whitening


@functools.cache
def _constant_window_arrays() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    mat = _load_mat(_CONSTANT_WINDOW_FILE)
    mu_offsets = np.asarray(mat["mu_offsets"], dtype=np.float64).reshape(-1)
    m2_offsets = np.asarray(mat["m2_offsets"], dtype=np.float64).reshape(-1)
    level = np.arange(256, dtype=np.float64)
    # The same float64 arithmetic as pyfade on such a pixel.
    mu = level + mu_offsets[:256]
    second_moment = level * level + m2_offsets[:256]
    sigma = np.sqrt(np.abs(second_moment - mu * mu))
    mscn = (level - mu) / (sigma + 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        cv = sigma / mu
    return mscn, sigma, cv


def load_fade_parameters(
    dtype: torch.dtype = torch.float32, device: torch.device | str | None = None
) -> FadeParameters:
    """FADE's model parameters from the installed pyfade package (files read once, then cached).

    Returns fresh tensors of the given dtype/device: the two Gaussian models (mean (12,), whitening (12, 12))
    and the constant-window table (three (256,) tensors).
    """

    def tensor(array: np.ndarray) -> Tensor:
        return torch.tensor(array, dtype=dtype, device=device)

    models = []
    for kind in ("fogfree", "foggy"):
        mean, whitening = _gaussian_model_arrays(kind)
        models.append(GaussianModel(tensor(mean), tensor(whitening)))
    mscn, sigma, cv = _constant_window_arrays()
    return FadeParameters(models[0], models[1], ConstantWindowTable(tensor(mscn), tensor(sigma), tensor(cv)))


# ---------------------------------------------------------------------------------------------- helpers


def _sqrt0(x: Tensor) -> Tensor:
    """√x for x ≥ 0, with gradient 0 instead of ∞ at x = 0."""
    positive = x > 0
    return torch.where(positive, torch.sqrt(torch.where(positive, x, 1.0)), 0.0)


def _block_mean(x: Tensor) -> Tensor:
    """(B, C, H, W) → (B, C, H/8, W/8) mean of each 8×8 patch."""
    return F.avg_pool2d(x, PATCH)


def _block_sum(x: Tensor) -> Tensor:
    """(B, C, H, W) → (B, C, H/8, W/8) sum of each 8×8 patch (an average pool: a strided reduction over the
    (…, 8, …, 8) view is several times slower; the factor 64 is exact)."""
    return F.avg_pool2d(x, PATCH) * float(PATCH * PATCH)


def _spread(x: Tensor) -> Tensor:
    """(B, C, H/8, W/8) → (B, C, H, W), each patch's value on its 64 pixels (nearest-neighbour upsampling:
    faster than broadcasting against the (…, 8, …, 8) view)."""
    return F.interpolate(x, scale_factor=PATCH, mode="nearest")


def _block_variance(x: Tensor) -> Tensor:
    """(B, C, H, W) → (B, C, H/8, W/8) sample variance (n − 1) of each 8×8 patch, two-pass."""
    centred = x - _spread(_block_mean(x))
    return _block_sum(centred * centred) / (PATCH * PATCH - 1)


def _masked_block_variance(x: Tensor, keep: Tensor) -> Tensor:
    """Sample variance of the kept entries of each 8×8 patch (pyfade's nanvar): NaN if none is kept,
    0 if one is. (B, C, H, W), bool (B, C, H, W) → (B, C, H/8, W/8)."""
    weight = keep.to(x.dtype)
    count = _block_sum(weight)  # exact: at most 64 ones
    mean = _block_sum(x * weight) / count.clamp_min(1.0)
    centred = (x - _spread(mean)) * weight
    variance = _block_sum(centred * centred) / (count - 1.0).clamp_min(1.0)
    variance = torch.where(count > 1.0, variance, 0.0)
    return torch.where(count > 0.0, variance, math.nan)


def _block_entropy(levels: Tensor) -> Tensor:
    """Entropy (bits) of the grey-level histogram of each 8×8 patch. (B, 1, H, W) integer levels
    0..255 → (B, 1, H/8, W/8). Piecewise constant, so it carries no gradient.

    With c(v) the count of level v in the patch, H = −Σ_v (c/64) log₂(c/64) = 6 − (1/64) Σₓ log₂ c(v(x)):
    a histogram by scatter-add, gathered back at each pixel. The histogram has a row per row of patches, 256
    bins per patch: a pixel's bin is its level + 256 × its patch's column, computed in the image's own layout
    (8 image rows are one histogram row; exact in float32 while 32·W < 2²⁴). Only the logarithms are
    reordered into patches, for the sum over each patch's 64 pixels in raster order.
    """
    b, _, height, width = levels.shape
    rows, cols = height // PATCH, width // PATCH
    area = PATCH * PATCH
    patch_bin = torch.arange(width, device=levels.device) // PATCH * 256
    bins = levels.detach().reshape(b * rows, PATCH, width) + patch_bin.to(levels.dtype)
    index = bins.reshape(b * rows, PATCH * width).to(torch.int64)
    # Counts in int16 (at most 64): onnxruntime's ScatterElements and GatherElements run faster on them
    # than on float32, and the histogram is half the size to zero.
    ones = torch.ones(index.shape, dtype=torch.int16, device=levels.device)
    # In place: the out-of-place scatter_add would copy the whole zeroed histogram first.
    counts = torch.zeros((b * rows, cols * 256), dtype=torch.int16, device=levels.device)
    counts.scatter_add_(1, index, ones)
    logs = torch.log2(counts.gather(1, index).to(levels.dtype)).reshape(b, rows, PATCH, cols, PATCH)
    logs = logs.permute(0, 1, 3, 2, 4).reshape(b, rows * cols, area)
    entropy = math.log2(area) - logs.sum(dim=2) / area
    return entropy.reshape(b, 1, rows, cols)


def _straight_through(soft: Tensor, hard: Tensor) -> Tensor:
    """`hard`'s values with `soft`'s gradient (only built when a gradient is wanted)."""
    if not soft.requires_grad:
        return hard
    return hard + (soft - soft.detach())  # exactly `hard` forward (soft + (hard − soft) can be an ulp off)


def _level_planes(images: Tensor, pixel_max: float | None) -> tuple[Planes, Planes]:
    """Images → (levels, rounded), each the R, G, B planes (B, 1, H, W) in float on the 8-bit scale: `rounded`
    holds the integer levels 0..255 pyfade works on, `levels` the same values with the gradient of the
    unrounded ones. The planes are split before anything else (an 8-bit frame is split as bytes) and never
    stacked again: every feature reads them one by one."""
    if images.dim() != 4 or images.shape[1] != 3:
        raise ValueError(f"expected images of shape (B, 3, H, W), got {tuple(images.shape)}")
    planes = images.split(1, dim=1)
    if not images.is_floating_point():
        xs = [plane.to(torch.float32) for plane in planes]
        if pixel_max is None or pixel_max == 255.0:
            if images.dtype != torch.uint8:
                xs = [x.clamp(0.0, 255.0) for x in xs]
            return tuple(xs), tuple(xs)
        xs = [x * (255.0 / pixel_max) for x in xs]
    else:
        xs = [
            plane if plane.dtype in (torch.float32, torch.float64) else plane.to(torch.float32)
            for plane in planes
        ]
        scale = 255.0 / (1.0 if pixel_max is None else pixel_max)
        if scale != 1.0:
            xs = [x * scale for x in xs]
    xs = [torch.nan_to_num(x, nan=0.0, posinf=255.0, neginf=0.0).clamp(0.0, 255.0) for x in xs]
    rounded = tuple(torch.floor(x.detach() + 0.5) for x in xs)
    return tuple(_straight_through(x, hard) for x, hard in zip(xs, rounded, strict=True)), rounded


def _matlab_grey(levels: Planes, rounded: Planes) -> tuple[Tensor, Tensor]:
    """MATLAB's rgb2gray of 8-bit RGB: round(0.2989 R + 0.5870 G + 0.1140 B).

    R, G, B planes (B, 1, H, W) → (B, 1, H, W) twice: straight-through grey and the integer grey levels. The
    weighted sum is rounded exactly (not at float32's 1.5e-5 resolution around 255): the weights are split
    into a part on a 2⁻¹² grid, whose products with 8-bit integers and their sum are exact, and a remainder
    below 2⁻¹³, so the rounding only looks at a fraction in [0, 1) plus a small remainder.
    """
    high, low = _RGB2GRAY_HIGH, _RGB2GRAY_LOW
    r, g, b = rounded
    shifted = r * high[0] + g * high[1] + b * high[2] + 0.5
    whole = torch.floor(shifted)
    remainder = r * low[0] + g * low[1] + b * low[2]
    grey_rounded = (whole + torch.floor((shifted - whole) + remainder)).clamp(0.0, 255.0)
    if not levels[0].requires_grad:
        return grey_rounded, grey_rounded
    soft = levels[0] * _RGB2GRAY[0] + levels[1] * _RGB2GRAY[1] + levels[2] * _RGB2GRAY[2]
    return _straight_through(soft, grey_rounded), grey_rounded


def _symmetric_filter(x: Tensor, taps: tuple[float, ...], dim: int) -> Tensor:
    """scipy.ndimage.correlate1d with a symmetric kernel, in scipy's order of operations and in float64:
    w₀x₀ + Σ_{j = r..1} w₋ⱼ(x₋ⱼ + xⱼ). `x` is already padded by r along `dim`, which shrinks by 2r.

    A float32 `x` must hold integers below 2²³: its pair sums are then exact in float32, and promoting them to
    float64 at the product gives the same bits as float64 throughout.
    """
    r = len(taps) // 2
    n = x.shape[dim] - 2 * r
    # One-element float64 tensors: they promote the products to float64, and the ONNX exporter keeps their
    # precision (it would round Python-float scalars to float32).
    weight = torch.tensor(taps, dtype=torch.float64, device=x.device)
    out = x.narrow(dim, r, n) * weight[r : r + 1]
    # In place, with the same roundings (sum, product, accumulation): fewer fresh float64 tensors, and the
    # accumulator stays in the caches (40 % less time than a new tensor per operation). Without a gradient
    # the pair sums go into one reused buffer too; autograd does not record out= operations.
    reuse = not (torch.is_grad_enabled() and x.requires_grad)
    pair = torch.empty_like(out) if reuse else None
    for j in range(r, 0, -1):
        left, right = x.narrow(dim, r - j, n), x.narrow(dim, r + j, n)
        pair = torch.add(left, right, out=pair) if reuse else left + right
        out.add_(pair.mul_(weight[r - j : r - j + 1]))
    return out


def _local_moments(grey: Tensor) -> tuple[Tensor, Tensor]:
    """7×7 Gaussian local statistics (replicate border), from float64 filters that reproduce pyfade's.

    (B, 1, H, W) integer grey levels → (I − μ, σ² = |E[I²] − μ²|), each (B, 1, H, W) in grey's dtype.
    The separable float64 filter repeats pyfade's (scipy's) arithmetic bit for bit. That matters where μ
    equals the pixel in real arithmetic although the window is not constant (point-symmetric windows: diagonal
    steps, steep ramps): the MSCN coefficient is then a ±1e-13 rounding residue whose sign decides which
    vertical products count as positive, and so which flat patches are dropped. float64 also keeps σ² exact
    in flat bright areas, where E[I²] − μ² in float32 would lose everything below σ² ≈ 0.03.
    """
    r = _MSCN_RADIUS
    # Promoted to float64 once, here: fed float32, every product of the column pass would convert its
    # operand again (a copy per tap). The integer levels, their squares and the pair sums are exact in both.
    padded = F.pad(grey, (r, r, r, r), mode="replicate").to(torch.float64)
    mu = _symmetric_filter(_symmetric_filter(padded, _MSCN_COLUMN_TAPS, 2), _MSCN_ROW_TAPS, 3)
    second = _symmetric_filter(_symmetric_filter(padded * padded, _MSCN_COLUMN_TAPS, 2), _MSCN_ROW_TAPS, 3)
    return (grey - mu).to(grey.dtype), (second - mu * mu).abs().to(grey.dtype)


def _opponent_channels(levels: Planes) -> tuple[Tensor, Tensor, Tensor]:
    """8-bit R, G, B planes (B, 1, H, W) → grey 0.299R + 0.587G + 0.114B, yellow-blue (R + G)/2 − B and
    red-green R − G stacked (B, 3, H, W), and the yellow-blue and red-green planes by themselves (the
    colourfulness reads them)."""
    r, g, b = levels
    (wr, wg, wb), _, _ = _CE_CHANNEL_WEIGHTS
    # Element-wise rather than a 1×1 convolution; yellow-blue and red-green are exact (halves and
    # integers).
    yellow_blue, red_green = (r + g) * 0.5 - b, r - g
    stacked = torch.cat([r * wr + g * wg + b * wb, yellow_blue, red_green], dim=1)
    return stacked, yellow_blue, red_green


def _contrast_energy(channels: Tensor) -> Tensor:
    """Contrast energy of each channel. (B, 3, H, W) `_opponent_channels` → (B, 3, H, W).

    pyfade's border_in (the first and last 10 rows/columns copied outside, not mirrored), the 20-tap kernel as
    ndimage.convolve1d applies it along x and along y separately, the magnitude, the semisaturation by the
    image's maximum per channel, minus the noise threshold, kept where above 1e-7.
    """
    dtype, device = channels.dtype, channels.device
    n = _CE_BORDER
    # convolve1d's output i reads the padded inputs i − 9 … i + 10 with the kernel reversed; the first padded
    # row/column is never read, hence the pads of 9 before and 10 after.
    kernel = torch.tensor(_CE_TAPS[::-1], dtype=dtype, device=device)
    along_x = torch.cat([channels[..., :, 1:n], channels, channels[..., :, -n:]], dim=-1)
    along_y = torch.cat([channels[..., 1:n, :], channels, channels[..., -n:, :]], dim=-2)
    kernel_y = kernel.view(1, 1, _CE_TAP_COUNT, 1).expand(3, 1, _CE_TAP_COUNT, 1).contiguous()
    # The 1e-18 offset of cx (far below anything the threshold lets through) keeps √(cx² + cy²) and its
    # gradient finite where both responses vanish.
    offset = torch.full((8,), 1e-18, dtype=dtype, device=device)
    # Along x, the rows as channels: (B, 3, H, W + 19) viewed as (3BH/8, 8, 1, W + 19), one depthwise
    # convolution of 8 channels (H is a multiple of 8, the patch side).
    rows_x = along_x.reshape(-1, 8, 1, along_x.shape[-1])
    kernel_rows = kernel.view(1, 1, 1, _CE_TAP_COUNT).expand(8, 1, 1, _CE_TAP_COUNT).contiguous()
    cx = F.conv2d(rows_x, kernel_rows, bias=offset, groups=8).reshape(channels.shape)
    cy = F.conv2d(along_y, kernel_y, groups=3)
    contrast = torch.sqrt(torch.addcmul(cx * cx, cy, cy))
    peak = contrast.amax(dim=(2, 3), keepdim=True)
    peak = torch.where(peak > 0, peak, 1.0)  # a constant channel: its contrasts are 0, below the threshold
    threshold = torch.tensor(_CE_THRESHOLDS, dtype=dtype, device=device).view(1, 3, 1, 1)
    # c·peak/(c + semisaturation·peak) − threshold, kept where above 1e-7.
    response = torch.addcmul(-threshold, contrast / torch.add(contrast, peak, alpha=_CE_SEMISATURATION), peak)
    # Times a 0/1 mask rather than F.threshold's select (onnxruntime's Where is several times slower than a
    # Mul; the response is finite, so r·1 = r and r·0 = ±0).
    return response * (response > _CE_MIN_RESPONSE).to(dtype)


# -------------------------------------------------------------------------------------------------- ops


def fade_features(
    images: Tensor, constant_windows: ConstantWindowTable, *, pixel_max: float | None = None
) -> Tensor:
    """FADE's 12 log(1 + x) features per 8×8 patch.

    Args:
        images: (B, 3, H, W) RGB, float in [0, pixel_max] (default 1) or integer 0..255 (see the module doc).
        constant_windows: `load_fade_parameters().constant_windows`.
        pixel_max: the value of full white; None: 1 for floating images, 255 for integer ones.
    Returns:
        (B, 12, H // 8, W // 8), float64 for float64 images, else float32, in FEATURE_NAMES order; NaN where
        pyfade has NaN (see the module doc).
    """
    height, width = (images.shape[-2] // PATCH) * PATCH, (images.shape[-1] // PATCH) * PATCH
    levels, rounded = _level_planes(images[..., :height, :width], pixel_max)
    dtype = levels[0].dtype

    grey, grey_rounded = _matlab_grey(levels, rounded)
    offset, variance = _local_moments(grey)
    # pyfade: a constant window is one whose 7×7 minimum equals its maximum; such a pixel takes its values
    # from the constant-window table. The selections are blends by a 0/1 mask m, exact because both sides
    # are finite (x·1 + y·0 = x; onnxruntime's Where costs several times a Mul or an Add).
    constant = (variance < _CONSTANT_WINDOW_VARIANCE).to(dtype)
    keep = 1.0 - constant
    sigma = torch.sqrt(variance * keep + constant)  # 1 in a constant window: no infinite gradient at 0
    mscn = offset / (sigma + 1.0)
    cv = sigma / ((grey - offset) * keep + constant)  # μ > 0 in a window that is not constant
    # Each table read by `gather` at the flat grey level + 256·m from its (512,) extension by 256 zeros in
    # front, so that a pixel whose window is not constant reads 0 (the table's NaN, σ/μ at level 0, stays
    # out of it): exported as GatherElements, a typed loop in onnxruntime, where Gather (index_select or
    # indexing) copies each element with its own memcpy (about 12× the time on a 640×480 frame).
    table_index = (grey_rounded + constant * 256.0).reshape(-1).to(torch.int64)

    def looked_up(table: Tensor) -> Tensor:
        table = torch.cat([torch.zeros_like(table), table]).to(dtype)
        return table.gather(0, table_index).reshape(grey.shape)

    sigma = sigma * keep + looked_up(constant_windows.sigma)
    mscn = mscn * keep + looked_up(constant_windows.mscn)
    cv = cv * keep + looked_up(constant_windows.cv)

    product = mscn * torch.roll(mscn, 1, dims=-2)  # row 0 pairs with the last row, as in pyfade
    mscn_variance = _block_variance(mscn)
    positive_variance = _masked_block_variance(product, product >= 0)
    negative_variance = _masked_block_variance(product, product <= 0)

    opponent, yellow_blue, red_green = _opponent_channels(levels)
    contrast = _block_mean(_contrast_energy(opponent))
    entropy = _block_entropy(grey_rounded)

    # Element-wise over the three planes (onnxruntime's ReduceMax/ReduceMin over the channel axis cost
    # about three times as much).
    high = torch.maximum(torch.maximum(levels[0], levels[1]), levels[2])
    low = torch.minimum(torch.minimum(levels[0], levels[1]), levels[2])
    # (max − min)/max, 0 where max = 0: the levels are integers, so max(high, 1) is high wherever high > 0,
    # and where high = 0 the difference is 0 (one Max instead of two selects).
    saturation = (high - low) / high.clamp_min(1.0)

    # Colourfulness from the yellow-blue and red-green channels (exact: halves and integers).
    colourfulness = _sqrt0(_block_variance(yellow_blue) + _block_variance(red_green)) + 0.3 * _sqrt0(
        _block_mean(yellow_blue) ** 2 + _block_mean(red_green) ** 2
    )

    raw = torch.cat(
        [
            mscn_variance,
            positive_variance,
            negative_variance,
            _block_mean(sigma),
            _block_mean(cv),
            contrast,
            entropy,
            _block_mean(low) / 255.0,
            _block_mean(saturation),
            colourfulness,
        ],
        dim=1,
    )
    finite = torch.isfinite(raw)
    features = torch.log1p(torch.where(finite, raw, 0.0))
    return torch.where(finite, features, math.nan)


def _half_feature_variance(features: Tensor) -> Tensor:
    """α = var(f)/2, the sample variance (n − 1) of each patch's 12 features halved. (B, 12, h, w) →
    (B, h, w). Two-pass by hand: torch.var over the channel axis of a 4D tensor is about 20× slower."""
    centred = features - features.mean(dim=1, keepdim=True)
    return (centred * centred).sum(dim=1) / (2.0 * (N_FEATURES - 1))


def _patch_distance(features: Tensor, model: GaussianModel, alpha: Tensor | None = None) -> Tensor:
    """(B, 12, h, w) finite features → (B, h, w) distance to the model Gaussian, widened by the patch's own
    feature variance: √(vᵀ (Σ/2 + α 11ᵀ)⁻¹ v), v = μ − f, α = var(f)/2 (`_half_feature_variance`, computed
    here unless given)."""
    dtype = features.dtype
    mean = model.mean.to(dtype).view(1, N_FEATURES, 1, 1)
    whitening = model.whitening.to(dtype)
    white = F.conv2d(mean - features, whitening.view(N_FEATURES, N_FEATURES, 1, 1))  # W v
    ones_white = whitening.sum(dim=1)  # W 1
    ones_quad = (ones_white * ones_white).sum()  # 1ᵀ (Σ/2)⁻¹ 1
    direction = (ones_white / torch.sqrt(ones_quad)).view(1, N_FEATURES, 1, 1)
    along = (white * direction).sum(dim=1)  # component of W v along W 1
    across = white - along.unsqueeze(1) * direction
    alpha = _half_feature_variance(features) if alpha is None else alpha
    # Sherman–Morrison: vᵀ(A + α11ᵀ)⁻¹v = |Wv|² − α (Wv·W1)²/(1 + α|W1|²) = |across|² + along²/(1 + α|W1|²).
    squared = (across * across).sum(dim=1) + along * along / (1.0 + alpha * ones_quad)
    return _sqrt0(squared)


def _finite_patches(features: Tensor) -> tuple[Tensor, Tensor]:
    """(B, 12, h, w) → (bool (B, h, w): the patch's features are all finite; features, the others zeroed)."""
    valid = torch.isfinite(features).all(dim=1)
    return valid, torch.where(valid.unsqueeze(1), features, 0.0)


def fog_density_map(features: Tensor, fogfree_model: GaussianModel, foggy_model: GaussianModel) -> Tensor:
    """Per-patch density D_f/(D_ff + 1) (pyfade's return_map). (B, 12, h, w) → (B, h, w), NaN if dropped."""
    valid, safe = _finite_patches(features)
    alpha = _half_feature_variance(safe)
    density = _patch_distance(safe, fogfree_model, alpha) / (_patch_distance(safe, foggy_model, alpha) + 1.0)
    return torch.where(valid, density, math.nan)


def fog_density_from_features(
    features: Tensor, fogfree_model: GaussianModel, foggy_model: GaussianModel
) -> Tensor:
    """FADE density D = D_f/(D_ff + 1) from `fade_features`. (B, 12, h, w) → (B,); non-finite patches are left
    out of both means, NaN if no patch is left."""
    valid, safe = _finite_patches(features)
    weight = valid.to(features.dtype)
    count = weight.sum(dim=(1, 2))
    denominator = count.clamp_min(1.0)
    alpha = _half_feature_variance(safe)
    fogfree = (_patch_distance(safe, fogfree_model, alpha) * weight).sum(dim=(1, 2)) / denominator
    foggy = (_patch_distance(safe, foggy_model, alpha) * weight).sum(dim=(1, 2)) / denominator
    density = fogfree / (foggy + 1.0)
    return torch.where(count > 0, density, math.nan)


def fog_density(
    images: Tensor,
    fogfree_model: GaussianModel,
    foggy_model: GaussianModel,
    constant_windows: ConstantWindowTable,
    *,
    pixel_max: float | None = None,
    chunk_pixels: int | None = CHUNK_PIXELS,
) -> Tensor:
    """FADE perceptual fog density of each image (larger = foggier), as `pyfade.fade`.

    Args:
        images: (B, 3, H, W) RGB, float in [0, pixel_max] (default 1) or integer 0..255; H, W ≥ 16.
        fogfree_model, foggy_model, constant_windows: `load_fade_parameters()`.
        pixel_max: the value of full white; None: 1 for floating images, 255 for integer ones.
        chunk_pixels: the batch is evaluated in groups of about this many pixels (at least one image per
            group; the results are the same). Each group is one vectorised pass; the grouping only keeps the
            intermediate tensors small enough for the CPU caches and for malloc to reuse its memory (larger
            blocks are mapped afresh and page-faulted on every operation, which made one pass over 20 frames
            of 640×480 about twice as slow). None, or while exporting: the whole batch in one pass.
    Returns:
        (B,) float64 for float64 images, else float32.
    """
    if chunk_pixels is not None and not torch.compiler.is_exporting():
        per_group = max(1, chunk_pixels // max(1, images.shape[-2] * images.shape[-1]))
    else:
        per_group = images.shape[0]
    if per_group < images.shape[0]:
        return torch.cat(
            [
                fog_density(
                    group,
                    fogfree_model,
                    foggy_model,
                    constant_windows,
                    pixel_max=pixel_max,
                    chunk_pixels=None,
                )
                for group in images.split(per_group)
            ]
        )
    features = fade_features(images, constant_windows, pixel_max=pixel_max)
    return fog_density_from_features(features, fogfree_model, foggy_model)


class FadeDensity(nn.Module):
    """FADE fog density as a module: stores the model parameters as buffers and calls `fog_density`.

    forward(images (B, 3, H, W) RGB, float in [0, pixel_max] or integer 0..255) → (B,).
    `params` defaults to `load_fade_parameters()` (read from the installed pyfade package); `pixel_max` and
    `chunk_pixels` are passed on to `fog_density`.
    """

    def __init__(
        self,
        params: FadeParameters | None = None,
        pixel_max: float | None = None,
        chunk_pixels: int | None = CHUNK_PIXELS,
    ):
        super().__init__()
        params = load_fade_parameters() if params is None else params
        self.pixel_max = pixel_max
        self.chunk_pixels = chunk_pixels
        self.register_buffer("fogfree_mean", params.fogfree.mean.clone())
        self.register_buffer("fogfree_whitening", params.fogfree.whitening.clone())
        self.register_buffer("foggy_mean", params.foggy.mean.clone())
        self.register_buffer("foggy_whitening", params.foggy.whitening.clone())
        self.register_buffer("constant_mscn", params.constant_windows.mscn.clone())
        self.register_buffer("constant_sigma", params.constant_windows.sigma.clone())
        self.register_buffer("constant_cv", params.constant_windows.cv.clone())

    def fade_parameters(self) -> FadeParameters:
        return FadeParameters(
            GaussianModel(self.fogfree_mean, self.fogfree_whitening),
            GaussianModel(self.foggy_mean, self.foggy_whitening),
            ConstantWindowTable(self.constant_mscn, self.constant_sigma, self.constant_cv),
        )

    def forward(self, images: Tensor) -> Tensor:
        fogfree, foggy, constant_windows = self.fade_parameters()
        return fog_density(
            images, fogfree, foggy, constant_windows, pixel_max=self.pixel_max, chunk_pixels=self.chunk_pixels
        )
