"""The grey-guided fast guided filter (He, Sun & Tang 2013; He & Sun 2015) that refines the transmission,
with its box means and its subsampling grid."""

from __future__ import annotations

import torch
import torch.nn.functional as F


def box_mean(x: torch.Tensor, size: int) -> torch.Tensor:
    """Mean over a size×size window, reflect-101 borders, as two 1D average pools (faster than
    depthwise convolutions both in torch and in onnxruntime).

    Args:
        x: (N, C, h, w) with h, w > size // 2.
        size: odd window side.
    Returns:
        (N, C, h, w).
    """
    r = size // 2
    x = F.avg_pool2d(F.pad(x, (r, r, 0, 0), mode="reflect"), kernel_size=(1, size), stride=1)
    return F.avg_pool2d(F.pad(x, (0, 0, r, r), mode="reflect"), kernel_size=(size, 1), stride=1)


def subsample_grid(x: torch.Tensor, subsample: int) -> torch.Tensor:
    """Every subsample-th pixel on both axes, starting at (subsample − 1) // 2 (nearest the block centres).

    Args:
        x: (N, C, H, W).
    Returns:
        (N, C, (H − 1 − o) // s + 1, (W − 1 − o) // s + 1) with o = (s − 1) // 2.
    """
    offset = (subsample - 1) // 2
    return x[:, :, offset::subsample, offset::subsample]


def guided_filter(
    guide: torch.Tensor, src_on_grid: torch.Tensor, radius: int, eps: float, subsample: int
) -> torch.Tensor:
    """Grey-guided fast guided filter (He, Sun & Tang 2013, eqs. 7–8; He & Sun 2015).

    q = ā·I + b̄ with a = cov(I, p) / (var(I) + ε), b = p̄ − a·Ī over windows of radius r. With
    subsample s > 1 the statistics are taken on `subsample_grid` with radius r // s, and ā, b̄ resized
    back bilinearly (half-pixel centres, `grid_to_frame`). The filter reads the input p only on that
    grid, so it takes p there. The guide's statistics are computed once for all P inputs, and the window
    means of stacked planes share one pair of convolutions.

    Args:
        guide: (1, 1, H, W) grey image I.
        src_on_grid: (P, 1, h, w) the images p to filter, sampled on `subsample_grid(·, subsample)`.
        radius: window radius r at full resolution.
        eps: regularisation ε of the guide's local variance.
        subsample: s (1 = the exact guided filter).
    Returns:
        (P, 1, H, W).
    """
    size = 2 * (radius // subsample) + 1
    guide_small, src_small = subsample_grid(guide, subsample), src_on_grid
    guide_stats = box_mean(torch.cat([guide_small, guide_small * guide_small], dim=1), size)
    src_stats = box_mean(torch.cat([src_small, guide_small * src_small], dim=1), size)
    mean_i, mean_ii = guide_stats[:, 0:1], guide_stats[:, 1:2]
    mean_p, mean_ip = src_stats[:, 0:1], src_stats[:, 1:2]
    a = (mean_ip - mean_i * mean_p) / (mean_ii - mean_i * mean_i + eps)
    b = mean_p - a * mean_i
    coefficients = box_mean(torch.cat([a, b], dim=1), size)
    mean_a, mean_b = coefficients[:, 0:1], coefficients[:, 1:2]
    if subsample > 1:
        height, width = guide.shape[-2], guide.shape[-1]
        mean_a, mean_b = (grid_to_frame(m, subsample, height, width) for m in (mean_a, mean_b))
    return mean_a * guide + mean_b


def grid_to_frame(x: torch.Tensor, subsample: int, height: int, width: int) -> torch.Tensor:
    """A map on `subsample_grid` back at the frame's size: bilinear by the grid's factor on both axes
    (`upsample_by`), cut to height × width. The grid's last point is repeated first, which changes
    nothing (the border is replicated) and covers the frames whose size is 1 more than a multiple of
    the factor, where factor × the grid is one short.

    Args:
        x: (N, C, h, w) on the grid of a (height, width) frame.
    Returns:
        (N, C, height, width).
    """
    x = torch.cat([x, x[..., -1:]], dim=-1)
    x = upsample_by(x, subsample, -1)[..., :width]
    x = torch.cat([x, x[..., -1:, :]], dim=-2)
    return upsample_by(x, subsample, -2)[..., :height, :]


def upsample_by(x: torch.Tensor, factor: int, dim: int) -> torch.Tensor:
    """Bilinear upsampling by a whole factor along one axis, half-pixel centres and replicated borders
    (`F.interpolate(..., scale_factor=factor, mode="bilinear", align_corners=False)` on that axis).

    Output i·factor + p lies (p + 0.5)/factor − 0.5 of a step from input i, so each phase p is input i
    blended with one neighbour by a constant weight, and the phases are interleaved by a stack: in
    onnxruntime this is about 0.6 × the time of a Resize to the frame (whose general sampling
    positions it cannot assume), and the stack along the rows is a block copy.

    Args:
        x: any shape; dim: the axis to upsample (negative).
    Returns:
        x's shape with factor × the size along dim.
    """

    def cut(part: slice) -> torch.Tensor:
        return x[(..., part) + (slice(None),) * (-dim - 1)]

    previous = torch.cat([cut(slice(0, 1)), cut(slice(0, -1))], dim=dim) - x
    following = torch.cat([cut(slice(1, None)), cut(slice(-1, None))], dim=dim) - x
    phases = []
    for p in range(factor):
        offset = (p + 0.5) / factor - 0.5
        phases.append(x + offset * following if offset > 0 else x - offset * previous)
    return torch.stack(phases, dim=dim).flatten(dim - 1, dim)  # (..., n, factor, ...) → (..., n·factor, ...)


def guided_filter_min_side(radius: int, subsample: int) -> int:
    """Smallest H and W `guided_filter` takes: the reflect padding needs more grid rows than r // s."""
    return 1 + (subsample - 1) // 2 + subsample * (radius // subsample)
