"""Step 4 of the visibility graph: the vanishing point of the road lines (all pairs of the m lines,
consensus within r pixels, centroid of the best set); its row is the horizon v_h."""

from __future__ import annotations

import math
from typing import NamedTuple

import torch

from .hough import Lines


class VanishingPoint(NamedTuple):
    u: torch.Tensor  # () column, pixels
    v: torch.Tensor  # () row, pixels
    score: torch.Tensor  # () number of lines in the consensus set (0 when no pair intersects)


def vanishing_point(
    lines: Lines,
    height: int,
    width: int,
    radius: torch.Tensor,
    row_min: torch.Tensor,
    row_max: torch.Tensor,
    min_pair_angle_deg: float = 5.0,
    min_lean_deg: float = 10.0,
) -> VanishingPoint:
    """Vanishing point of the road lines, deterministic RANSAC over all pairs of the m lines.

    A pair proposes a vanishing point when its lines are valid, not parallel and lean opposite
    ways, each by at least `min_lean_deg` from the vertical, as the road's two sides do: two lines
    leaning the same way (the two edges of one marking, a marking and the kerb beside it) meet at a
    shallow angle, where a pixel's error in either moves their intersection several rows, and a pole
    or a building's edge leans neither way. Each proposal's consensus set is the valid lines passing
    within `radius` px of it (any line); the pair with the largest set wins (the first on a tie), and
    the vanishing point is the centroid of the pairwise intersections of that set's lines. An
    intersection outside the rows [row_min, row_max] (where the horizon can be) is not a candidate.

    The pairs are the entries i < j of an (m, m) grid, flattened row-major (the order of the pairs
    (0, 1), (0, 2), …, (1, 2), …: the same first on a tie): outer products, no per-pair gathers.

    Args:
        lines: m lines from `hough_lines`.
        radius: () r, pixels.
        row_min, row_max: () rows, pixels.
    Returns:
        VanishingPoint in pixel coordinates (score 0 and the frame centre when no pair qualifies).
    """
    m = lines.theta.shape[0]
    cos, sin, rho, valid = torch.cos(lines.theta), torch.sin(lines.theta), lines.rho, lines.valid
    index = torch.arange(m, device=cos.device)
    upper = (index.reshape(-1, 1) < index.reshape(1, -1)).to(cos.dtype)  # (m, m) pairs i < j

    def outer(a: torch.Tensor, b: torch.Tensor) -> torch.Tensor:  # (m,), (m,) → (m, m) a_i·b_j
        return a.reshape(-1, 1) * b.reshape(1, -1)

    det = outer(cos, sin) - outer(sin, cos)  # sin(θj − θi)
    lean = torch.sin(2.0 * lines.theta)  # > 0: θ in (0, π/2), < 0: θ in (π/2, π), 0: vertical
    least = math.sin(math.radians(2.0 * min_lean_deg))
    side = (lean >= least).to(det.dtype) - (lean <= -least).to(det.dtype)  # +1, −1, 0: neither way
    ok = (det.abs() >= math.sin(math.radians(min_pair_angle_deg))).to(det.dtype) * upper * outer(valid, valid)
    safe = det * ok + (1.0 - ok)  # 1 where the pair is not used (det + 1 is 0 at det = −1)
    x = ((outer(rho, sin) - outer(sin, rho)) / safe * ok).reshape(-1)  # (m·m,)
    y = ((outer(cos, rho) - outer(rho, cos)) / safe * ok).reshape(-1)
    row = y + (height - 1) * 0.5
    ok = ok.reshape(-1) * ((row >= row_min) & (row <= row_max)).to(x.dtype)
    proposes = ok * (outer(side, side) < 0).to(x.dtype).reshape(-1)
    # (m·m, m) distance of every line from every intersection.
    distance = x.reshape(-1, 1) * cos.reshape(1, -1) + y.reshape(-1, 1) * sin.reshape(1, -1) - rho
    members = (distance.abs() <= radius).to(x.dtype) * valid.reshape(1, -1) * proposes.reshape(-1, 1)
    count = members.sum(dim=1)
    best = torch.argmax(count)
    chosen = members.index_select(0, best.reshape(1)).reshape(m)  # (m,) the consensus set
    weight = ok * outer(chosen, chosen).reshape(-1)
    total = weight.sum()
    scale = 1.0 / total.clamp_min(1.0)
    centre = (torch.stack([x, y]) * weight).sum(dim=1) * scale  # (2,) mean intersection
    u = centre[0] + (width - 1) * 0.5
    v = centre[1] + (height - 1) * 0.5
    score = count.max() * (total > 0).to(x.dtype)
    return VanishingPoint(u, v, score)
