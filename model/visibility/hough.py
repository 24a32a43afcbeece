"""Step 3 of the visibility graph: the edge pixels of the lower half, their (θ, ρ) Hough accumulator, its
m highest peaks, each refined by a total least squares fit to its pixels."""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
import torch.nn.functional as F

from .edges import Edges


class Lines(NamedTuple):
    theta: torch.Tensor  # (m,) normal angle in [0, π), radians
    rho: torch.Tensor  # (m,) signed distance from the frame centre, pixels
    votes: torch.Tensor  # (m,) accumulator count
    valid: torch.Tensor  # (m,) 1.0 for a line with at least n votes


class EdgePixels(NamedTuple):
    x: torch.Tensor  # (E,) column − (W − 1)/2, pixels
    y: torch.Tensor  # (E,) row − (H − 1)/2, pixels
    normal: torch.Tensor  # (E,) gradient direction folded into [0, π), radians


def silent_normals(min_line_angle_deg: float, spread: int, theta_bins: int) -> float:
    """How near the vertical (rad) a pixel's normal can be and still cast no vote that counts.

    `hough_lines` leaves out the bins within min_line_angle_deg of π/2 (the horizontal lines). A pixel
    whose normal lies within min_line_angle − (spread + 1.5) bins of π/2 votes only into those bins
    (its central bin is the nearest, and it votes spread bins either side), and it supports no line
    of the other bins in `refine_lines` (which reads pixels within spread + 0.5 bins of a line's
    normal); the extra bin absorbs the rounding. Such pixels can be left out of both: in road
    scenes about a third of the edge pixels of the lower half (lane-dash ends, shadows, the vehicle's
    horizontal outlines)."""
    return math.radians(min_line_angle_deg) - (spread + 1.5) * math.pi / theta_bins


def edge_pixels(
    edges: Edges, from_row: int, row_offset: int = 0, frame_height=None, silent: float | None = None
) -> EdgePixels:
    """The edge pixels in rows ≥ from_row (nonzero() of those rows only), in frame-centre
    coordinates, with the normal of the line through each (its gradient direction).

    Args:
        edges: Edges of the frame, or of its rows from row_offset on (`roi.region_of_interest`);
        from_row: first row of `edges` (a Python or symbolic int);
        row_offset, frame_height: the frame's row of the first row of `edges`, and the frame's height
            (None: the height of `edges`), for the frame-centre coordinates;
        silent: pixels whose normal is within this of π/2 (rad, `silent_normals`) are left out (None:
            none): they would vote only into bins the Hough lines leave out.
    Returns:
        EdgePixels of E pixels (E data-dependent).
    """
    width = edges.edges.shape[1]
    height = edges.edges.shape[0] if frame_height is None else frame_height
    # The edges are exactly 0.0 or 1.0: nonzero() of the float rows themselves, flattened (in
    # onnxruntime a NonZero of floats is faster than a comparison and a NonZero of booleans, and one
    # index per pixel is cheaper to write than two).
    flat = torch.nonzero(edges.edges[from_row:].reshape(-1)).reshape(-1) + from_row * width
    gx = edges.gx.reshape(-1).index_select(0, flat)
    gy = edges.gy.reshape(-1).index_select(0, flat)
    normal = torch.atan2(gy, gx)
    normal = normal + math.pi * (normal < 0).to(normal.dtype)
    if silent is not None:  # a selection on the E pixels (before their coordinates), not on the frame
        kept = torch.nonzero((normal - math.pi / 2).abs() > silent).reshape(-1)
        flat, normal = flat.index_select(0, kept), normal.index_select(0, kept)
    v = torch.div(flat, width, rounding_mode="floor")
    u = flat - v * width
    x = u.to(torch.float32) - (width - 1) * 0.5
    y = (v + row_offset).to(torch.float32) - (height - 1) * 0.5
    return EdgePixels(x, y, normal)


def hough_accumulator(
    pixels: EdgePixels, theta_bins: int, rho_bins: int, spread: int, diagonal
) -> torch.Tensor:
    """Hough votes of edge pixels into a fixed (θ, ρ) grid.

    A line is x·cos θ + y·sin θ = ρ in the frame-centre coordinates of `edge_pixels`, θ ∈ [0, π);
    ρ is normalised by the diagonal D: bin ⌊(ρ/D + 1/2)·rho_bins⌋. Each edge pixel votes only for the
    2·spread + 1 θ bins around its gradient direction (the normal of the line through it), which
    removes the votes that can never form a peak. The ρ of a pixel's 2·spread + 1 bins come from its
    ρ at the central bin by the angle-addition formulas (one small matrix product, no cos or sin per
    vote); the votes are a scatter_add into the flattened grid.

    Args:
        pixels: from `edge_pixels`.
        theta_bins, rho_bins: grid size (θ bin width π/theta_bins).
        spread: θ bins voted on either side of the gradient's.
        diagonal: () D, pixels.
    Returns:
        (theta_bins, rho_bins) float32 votes.
    """
    device = pixels.x.device
    # Bin numbers as float32 throughout (whole numbers below 2²⁴: exact), one cast of the final index:
    # cheaper in onnxruntime than int64 arithmetic on the (E, 2s + 1) votes.
    centre_bin = torch.floor(pixels.normal * (theta_bins / math.pi) + 0.5)
    offsets = torch.arange(-spread, spread + 1, dtype=torch.float32, device=device)
    raw = centre_bin.reshape(-1, 1) + offsets.reshape(1, -1)  # (E, 2s + 1), may leave [0, T)
    # −1, 0 or 1; raw is whole, so the half bin keeps the product half a bin from every integer
    turns = torch.floor((raw + 0.5) * (1.0 / theta_bins))
    bins = raw - turns * theta_bins
    # ρ(θc + δ) = (x cos θc + y sin θc)·cos δ + (y cos θc − x sin θc)·sin δ: one (E, 2) × (2, 2s + 1)
    # product, in bins (×rho_bins/D); a bin that wrapped round is θ ∓ π, the same line with −ρ.
    centre = centre_bin * (math.pi / theta_bins)
    cos, sin = torch.cos(centre), torch.sin(centre)
    scale = rho_bins / diagonal
    along = (pixels.x * cos + pixels.y * sin) * scale
    across = (pixels.y * cos - pixels.x * sin) * scale
    delta = offsets * (math.pi / theta_bins)
    rho = torch.stack([along, across], dim=1) @ torch.stack([torch.cos(delta), torch.sin(delta)])
    flip = 1.0 - 2.0 * turns.abs()
    rho_bin = torch.floor(rho * flip + rho_bins * 0.5).clamp(0, rho_bins - 1)
    index = (bins * rho_bins + rho_bin).to(torch.int64).reshape(-1)
    votes = torch.zeros(theta_bins * rho_bins, dtype=torch.float32, device=device)
    votes = votes.scatter_add(0, index, torch.ones_like(index, dtype=torch.float32))
    return votes.reshape(theta_bins, rho_bins)


def refine_lines(lines: Lines, pixels: EdgePixels, distance: torch.Tensor, angle: float) -> Lines:
    """Total least squares fit of each line to its edge pixels (the accumulator's bins are coarse).

    A pixel supports a line when it lies within `distance` px of it and its normal is within `angle`
    rad of the line's (modulo π). The refined line passes through the supporters' centroid along the
    principal axis of their scatter: direction φ = ½·atan2(2·s_xy, s_xx − s_yy), normal θ = φ + π/2.
    A line with fewer than 2 supporters keeps its accumulator values.

    The distances are one (E, 3) × (3, m) product and the supporters' sums of 1, x, y, x², y², xy one
    (m, E) × (E, 6) product (the scatter from the raw moments: s_xx = Σx² − n·x̄², …; the coordinates
    are centred on the frame, so the cancellation is small).

    Args:
        lines: (m,) from `hough_lines`; pixels: from `edge_pixels`.
        distance: () pixels; angle: radians.
    Returns:
        Lines with refined θ, ρ (same votes and validity).
    """
    x, y = pixels.x.reshape(-1, 1), pixels.y.reshape(-1, 1)
    ones = torch.ones_like(x)
    line_rows = torch.stack([torch.cos(lines.theta), torch.sin(lines.theta), -lines.rho])  # (3, m)
    off = (torch.cat([x, y, ones], dim=1) @ line_rows).abs()  # (E, m)
    turn = (pixels.normal.reshape(-1, 1) - lines.theta.reshape(1, -1)).abs()
    turn = torch.minimum(turn, math.pi - turn)
    w = ((off <= distance) & (turn <= angle)).to(x.dtype)
    moments = w.t() @ torch.cat([ones, x, y, x * x, y * y, x * y], dim=1)  # (m, 6)
    n = moments[:, 0]
    scale = 1.0 / n.clamp_min(1.0)
    mx, my = moments[:, 1] * scale, moments[:, 2] * scale
    sxx = moments[:, 3] - n * mx * mx
    syy = moments[:, 4] - n * my * my
    sxy = moments[:, 5] - n * mx * my
    theta = 0.5 * torch.atan2(2.0 * sxy, sxx - syy) + math.pi / 2  # in (0, π]
    theta = theta - math.pi * (theta >= math.pi).to(theta.dtype)
    rho = mx * torch.cos(theta) + my * torch.sin(theta)
    ok = (n >= 2).to(x.dtype)
    return Lines(
        ok * theta + (1.0 - ok) * lines.theta, ok * rho + (1.0 - ok) * lines.rho, lines.votes, lines.valid
    )


def hough_lines(
    votes: torch.Tensor,
    height: int,
    width: int,
    lines: int,
    nms: int,
    min_votes: torch.Tensor,
    min_angle_deg: float,
    pool: int = 256,
) -> Lines:
    """The `lines` highest peaks of the accumulator: non-maximum suppression in a nms × nms window,
    top-k, ≥ n votes.

    A bin is a peak when no bin of its window (clipped at the grid's borders) has more votes. Every
    bin with more votes than a bin of the `pool` highest is itself among them, so the peak test of
    those candidates needs only the candidates: one top-k over the grid, then a pool × pool
    comparison instead of two max-pools over the whole grid. The lines are the first `lines`
    candidates that are peaks, in the top-k's order (votes, then bin index); when fewer than `lines`
    candidates are peaks the rest are invalid.

    Lines within min_angle_deg of the horizontal (normal near π/2: the horizon, the ends of dashes,
    the roofs) carry no vanishing-point information and are left out.

    Args:
        votes: (theta_bins, rho_bins) accumulator.
        height, width: frame size (symbolic ints allowed).
        lines: m, peaks returned.
        nms: odd side of the suppression window in bins.
        min_votes: () n, the least votes of a valid line.
        pool: candidates of the peak test (at least `lines`).
    Returns:
        Lines with (m,) tensors in the frame-centre coordinates of `hough_accumulator`.
    """
    theta_bins, rho_bins = votes.shape[0], votes.shape[1]
    pool = min(max(pool, lines), theta_bins * rho_bins)
    theta = torch.arange(theta_bins, dtype=torch.float32, device=votes.device) * (math.pi / theta_bins)
    steep = ((theta - math.pi / 2).abs() >= math.radians(min_angle_deg)).to(votes.dtype)
    votes = votes * steep.reshape(-1, 1)
    # The pool highest bins in two steps (one top-k over 184k bins is slow): the pool highest
    # maxima of blocks of _BLOCK ρ bins, then the pool highest bins of those blocks. A bin among the
    # pool highest lies in a block whose maximum is among the pool highest: the result is the same.
    blocks = (rho_bins + _BLOCK - 1) // _BLOCK
    # (T, blocks·_BLOCK); no Pad when the ρ bins fill the blocks (an empty Pad still copies the grid)
    padded = (
        votes if blocks * _BLOCK == rho_bins else F.pad(votes, (0, blocks * _BLOCK - rho_bins), value=-1.0)
    )
    block_max = F.max_pool2d(padded.reshape(1, 1, theta_bins, -1), (1, _BLOCK), (1, _BLOCK))
    _, block = torch.topk(block_max.reshape(-1), min(pool, theta_bins * blocks))
    inner = torch.arange(_BLOCK, device=votes.device).reshape(1, -1)
    members = (block.reshape(-1, 1) * _BLOCK + inner).reshape(-1)  # flat index into padded
    value, at = torch.topk(padded.reshape(-1).index_select(0, members), pool)  # (pool,) highest first
    member = members.index_select(0, at)
    theta_index = torch.div(member, blocks * _BLOCK, rounding_mode="floor")
    rho_index = member - theta_index * (blocks * _BLOCK)
    # Candidate j beats i when it is in i's window and has more votes. The votes are whole numbers,
    # so v_j > v_i is (v_i + 1) − v_j ≤ 0 and the three tests are one: the largest of |Δθ|, |Δρ| and
    # (v_i + 1 + nms//2) − v_j is at most nms//2. One (pool, pool) float maximum and a row minimum
    # (float bins, exact below 2²⁴: cheaper than int64 differences and boolean ands).
    half = nms // 2
    t, r = theta_index.to(votes.dtype), rho_index.to(votes.dtype)
    d_theta = (t.reshape(-1, 1) - t.reshape(1, -1)).abs()
    d_rho = (r.reshape(-1, 1) - r.reshape(1, -1)).abs()
    d_votes = (value.reshape(-1, 1) + (1.0 + half)) - value.reshape(1, -1)
    nearest = torch.maximum(torch.maximum(d_theta, d_rho), d_votes).amin(dim=1)
    peak = (nearest > half).to(votes.dtype)
    # The first `lines` peaks in candidate order: rank scores are distinct, so the order is fixed.
    rank = torch.arange(pool, 0, -1, dtype=torch.float32, device=votes.device)
    _, pick = torch.topk(rank * peak, lines)
    best = (value * peak).index_select(0, pick)
    theta_index = theta_index.index_select(0, pick)
    rho_index = rho_index.index_select(0, pick)
    diagonal = (votes.new_tensor(0.0) + height * height + width * width).sqrt()
    rho = ((rho_index.to(torch.float32) + 0.5) / rho_bins - 0.5) * diagonal
    valid = (best >= min_votes.clamp_min(1.0)).to(votes.dtype)
    return Lines(theta_index.to(torch.float32) * (math.pi / theta_bins), rho, best, valid)


# Hough bins per block of the first top-k step of `hough_lines`.
_BLOCK = 8
