"""The lens's vignetting from the sky: I = L(v)·(1 − c·ρ²) along the sky's rows, and the band's profile
corrected by it.

Koschmieder's law holds for the luminance of the scene; a lens that darkens the frame towards its
corners darkens the near road at the bottom of the band more than its far rows next to the horizon,
which bends the profile and moves the fitted inflection row (the randomised suite's drawn vignetting,
README "Visibility on roads it was not tuned on"). In fog the sky above the horizon is one luminance
along each row, so its fall-off towards the row's ends measures c where the sky is not clipped.
"""

from __future__ import annotations

import torch

from .edges import frame_grey
from .guards import EPS
from .koschmieder import linear_levels


def radius2(u: torch.Tensor, v: torch.Tensor, cx, cy, height: int, width: int) -> torch.Tensor:
    """ρ² of pixels (u, v): the squared distance from the principal point over the half-diagonal's."""
    half_diagonal2 = 0.25 * (float(height) * float(height) + float(width) * float(width))
    return ((u - cx) ** 2 + (v - cy) ** 2) / half_diagonal2


def sky_vignetting(
    frame: torch.Tensor,
    v_h: torch.Tensor,
    cx: torch.Tensor,
    cy: torch.Tensor,
    tone_gamma: torch.Tensor | None,
    most: float,
    saturated: float,
    rows: int = 12,
    bins: int = 16,
    per_bin: int = 8,
    grid: int = 61,
    margin: float = 10.0,
    tolerance: float = 0.02,
) -> torch.Tensor:
    """() c of the radial vignetting 1 − c·ρ² (`radius2`), from the sky's rows; 0 where they cannot tell.

    ``rows`` rows evenly spaced from the top of the frame to ``margin`` rows above the horizon, each
    sampled at ``bins`` × ``per_bin`` evenly spaced columns; a bin's level is the third brightest of
    its samples (a tree or a pole in a bin is darker than the sky). Rows with a bin at or above
    ``saturated`` (a clipped sky says nothing of the fall-off) are left out. Of ``grid`` values of c
    from 0 to ``most``, the one whose corrected luminances lie closest to each row's median
    (deviations capped at 5 %: a bin that is no sky counts the same for every c) is kept, if its mean
    deviation is at most ``tolerance``; fewer than 3 usable rows, or a sky that no fall-off makes one
    level (buildings and trees along the rows, a cloudy or patchy fog: FRIDA's L080 and M080 leave
    3–5 % at their best c, the randomised suite's fog skies a median 0.9 %), give 0.

    Args:
        frame: (H, W, 3) uint8 RGB; v_h: () horizon row; cx, cy: () principal point, px.
        tone_gamma: () the camera's encoding gamma (None: linear levels).
    """
    height, width = frame.shape[0], frame.shape[1]
    device = frame.device
    span = (v_h - margin).clamp(0.0, float(height - 1))
    fraction = torch.linspace(0.0, 1.0, rows, device=device)
    row = (fraction * span).floor()  # (rows,)
    samples = bins * per_bin
    column = ((torch.arange(samples, device=device, dtype=torch.float32) + 0.5) * (width / samples)).floor()
    picked = frame.index_select(0, row.to(torch.int64)).index_select(1, column.to(torch.int64))
    grey = frame_grey(picked).reshape(rows, bins, per_bin)
    level = torch.topk(grey, 3, dim=-1).values.amin(dim=-1)  # (rows, bins)
    usable = (level < saturated).to(torch.float32).amin(dim=1) * (span >= float(rows)).to(torch.float32)
    linear = linear_levels(level, tone_gamma)
    centre = column.reshape(bins, per_bin).mean(dim=1)  # (bins,)
    rho2 = radius2(centre.reshape(1, -1), row.reshape(-1, 1), cx, cy, height, width).clamp(0.0, 1.5)
    c = torch.linspace(0.0, most, grid, device=device).reshape(-1, 1, 1)  # (G, 1, 1)
    corrected = linear / (1.0 - c * rho2)  # (G, rows, bins)
    middle = bins - (bins - 1) // 2  # the lower median: the least of the middle+ largest
    median = torch.topk(corrected, middle, dim=-1, sorted=False).values.amin(dim=-1, keepdim=True)
    deviation = (corrected / median.clamp_min(EPS) - 1.0).abs().clamp_max(0.05)
    count = usable.sum()
    score = (deviation.mean(dim=-1) * usable).sum(dim=-1) / count.clamp_min(1.0)  # (G,) mean deviation
    pick = torch.argmin(score).reshape(1)
    best = c.reshape(-1).index_select(0, pick).reshape(())
    agrees = (score.index_select(0, pick).reshape(()) <= tolerance) & (count >= 3.0)
    return best * agrees.to(torch.float32)


def vignetting_gain(
    c: torch.Tensor, u: torch.Tensor, first_row: int, rows: int, cx, cy, height: int, width: int, tone_gamma
) -> torch.Tensor:
    """(rows,) the factor that undoes the vignetting 1 − c·ρ² on the encoded levels of column u, rows
    first_row … first_row + rows − 1: (1 − c·ρ²)^(−1/γ) (γ: the camera's encoding gamma, None: 1)."""
    v = torch.arange(rows, dtype=torch.float32, device=c.device) + first_row
    shade = 1.0 - c * radius2(u, v, cx, cy, height, width).clamp(0.0, 1.5)
    exponent = -1.0 if tone_gamma is None else -1.0 / tone_gamma
    return shade.clamp_min(0.1) ** exponent
