"""Steps 5–6 of the visibility graph: where the road region grown upward from a seed at the bottom may go
(`growth_conditions`, with the edges that block it), and the widest vertical band crossing it from
bottom to top (`widest_band`: the band of the conditions is the band of the grown region, so the graph
grows nothing; the region growing itself, one `scan` over the rows, is the tests' oracle for that:
tests/oracles/region_growing.py)."""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F

from .edges import Edges, _shifted
from .guards import BIG


class Band(NamedTuple):
    left: torch.Tensor  # () first column, int64
    right: torch.Tensor  # () last column, int64
    top: torch.Tensor  # () highest row every band column reaches from the bottom, int64
    found: torch.Tensor  # () 1.0 when a band exists


def blocking_edges(
    edges: Edges,
    fog_slope: torch.Tensor,
    block_slope: torch.Tensor | None = None,
    step_tolerance: torch.Tensor | None = None,
) -> torch.Tensor:
    """The edge pixels that stop the region growing: all but the gentle brightening of the fog itself
    and, with ``block_slope``, the weak edges of the road's own texture; with ``step_tolerance``, also
    every pixel whose smoothed vertical derivative |gy| reaches it (the step to the pixel below).

    In light fog the road's luminance rises towards the horizon by up to about 0.54·(A∞ − R)/(v_i − v_h)
    grey levels per row (the slope at the inflection point), more than Canny's high threshold once
    v_i − v_h is under about ten rows: Canny marks the fog's own transition, a horizontal edge across the
    whole road just below the horizon, and no column would cross it. An edge pixel whose gradient points
    straight down the image (the vertical sector of `non_maximum_suppression`: |gy| ≥ tan 67.5°·|gx|),
    brighter above (gy < 0) and less steep than `fog_slope` is therefore let through; lane markings,
    object outlines, the vehicle's shadow (darker above) and any steeper step still block.

    An edge less steep than ``block_slope`` does not block either: asphalt grain, sensor noise and
    JPEG blocks on a textured road give Canny edges of a few grey levels per pixel everywhere, and a
    band column must climb hundreds of rows without meeting one (measured on the randomised suite,
    README "Visibility on roads it was not tuned on": the band stopped 4–9 m ahead of the camera on a
    third of the fog frames). Markings, vehicles and the clear horizon are far steeper.

    ``step_tolerance`` is the growth's "similar to the pixel below" measured on Deriche's smoothed
    derivative instead of on the raw levels (`growth_conditions` without its own step test): a raw
    row-to-row difference of sensor noise, JPEG and grain exceeds 12 grey levels on a share p of the
    road's pixels, and a column survives its n rows with probability (1 − p)^n. On the 960/1280-px
    drives of the suite (n 330–530 rows, p 1.6–9 %) no column reached the horizon in fog (README
    "Visibility on roads it was not tuned on").

    Args:
        edges: Edges of the frame (its `vertical` sector is reused when present);
        fog_slope: () grey levels per pixel; block_slope: () grey levels per pixel, or None (every
            edge blocks); step_tolerance: () grey levels per pixel, or None (no step test here).
    Returns:
        (H, W) bool, True where an edge pixel blocks.
    """
    vertical = edges.vertical
    if vertical is None:  # Edges built without the thinning (tests): the same sector test
        vertical = edges.gy * edges.gy >= 5.82842712 * (edges.gx * edges.gx)
    fog_like = vertical & (edges.gy < 0) & (edges.squared_magnitude < fog_slope * fog_slope)
    blocking = (edges.edges > 0.5) & ~fog_like
    if block_slope is not None:
        blocking = blocking & (edges.squared_magnitude >= block_slope * block_slope)
    if step_tolerance is not None:
        blocking = blocking | (edges.gy.abs() >= step_tolerance)
    return blocking


def growth_conditions(
    grey: torch.Tensor,
    blocking: torch.Tensor,
    seed_u: torch.Tensor,
    seed_half_width: torch.Tensor,
    seed_rows: int,
    seed_tolerance: torch.Tensor,
    step_tolerance: torch.Tensor | None = None,
) -> torch.Tensor:
    """Where a pixel may join the region (when one of the 3 pixels below it is in the region).

    C[v, u] = 1 when (v, u) is not a blocking edge, |I(v, u) − I_seed| < seed_tolerance and
    |I(v, u) − I(v + 1, u)| < step_tolerance (similar to the pixel below). The seed is the bottom of
    the road: the columns |u − seed_u| ≤ seed_half_width of the last row, whose conditions are kept
    only there (the row below the frame counts as inside the region); I_seed is the mean grey level
    of the seed columns over the last seed_rows rows. Without ``step_tolerance`` the step test is left
    out (the graph measures it on the smoothed derivative: `blocking_edges`).

    Args:
        grey: (H, W) grey levels; blocking: (H, W) bool, the edge pixels that block (`blocking_edges`).
        seed_u, seed_half_width: () columns, pixels.
    Returns:
        (H, W) float 0/1.
    """
    height, width = grey.shape[0], grey.shape[1]
    columns = torch.arange(width, dtype=grey.dtype, device=grey.device)
    window = ((columns - seed_u).abs() <= seed_half_width.clamp_min(0.0)).to(grey.dtype)  # (W,)
    bottom = grey[height - seed_rows :]
    seed = (bottom * window).sum() / (window.sum() * seed_rows).clamp_min(1.0)
    rows = torch.arange(height, device=grey.device).reshape(-1, 1)
    last = rows == height - 1  # (H, 1)
    # I(v + 1) − I(v) from one Pad (the row below the frame reads 0): the last row's step test is
    # replaced by True (it compares with itself), the same as a replicated last row.
    similar = (grey - seed).abs() < seed_tolerance
    if step_tolerance is not None:
        step = _shifted(grey, 1, 0) - grey
        similar = similar & ((step.abs() < step_tolerance) | last)
    start = ~last | (window > 0.5).reshape(1, -1)  # the seed columns on the last row
    # Boolean masks (cheaper than float products over the frame), one cast at the end.
    return (similar & start & ~blocking).to(grey.dtype)


def bridge_markings(region: torch.Tensor, gap: int) -> torch.Tensor:
    """The region with every vertical gap of at most ``gap`` rows between two of its pixels filled.

    A transverse road marking (a zebra crossing's stripes, a stop line, text painted across the lane)
    stops every column that crosses it at its edges, a few rows of blocking pixels each, and the road
    goes on above it: with the gaps bridged a column climbs over the marking's edges (a closing along
    the columns: a running max over gap + 1 rows, then a running min). Edges that run up the image
    (lane markings, the sides of a vehicle) block a column over many rows and stay.

    Args:
        region: (H, W) float 0/1 growth conditions; gap: rows, even.
    Returns:
        (H, W) float 0/1, ≥ region.
    """
    radius = gap // 2
    x = region.reshape(1, 1, region.shape[0], region.shape[1])
    grown = F.max_pool2d(x, (2 * radius + 1, 1), stride=1, padding=(radius, 0))
    closed = -F.max_pool2d(-grown, (2 * radius + 1, 1), stride=1, padding=(radius, 0))
    return torch.maximum(closed.reshape(region.shape), region)


def widest_band(region: torch.Tensor, slack: int) -> Band:
    """The widest run of adjacent columns that each cross the region from the bottom to its top.

    A column's bottom run is the rows [top(u), H − 1] it holds without a gap from the last row; the
    region's top is the least top(u); a column crosses when top(u) ≤ that + slack. Runs of crossing
    columns are numbered by the count of non-crossing columns before them and measured with one
    scatter_add; the widest wins (the leftmost on a tie).

    Inside a column's bottom run the pixel below is in the region, so the run is that column's
    bottom run of the growth conditions: the band is the same whether it is taken from the grown
    region or from the conditions (the lateral growth shapes the region, not the band).

    Args:
        region: (H, W) float 0/1.
        slack: rows a crossing column may stop short of the region's top.
    Returns:
        Band (left, right, top int64; found 0/1).
    """
    height, width = region.shape[0], region.shape[1]
    rows = torch.arange(1, height + 1, dtype=region.dtype, device=region.device).reshape(-1, 1)
    top = ((1.0 - region) * rows).amax(dim=0)  # (W,) first row of the bottom run; H: not even row H-1
    region_top = top.min()
    crossing = ((top <= region_top + slack) & (top < height)).to(region.dtype)
    run = torch.cumsum(1.0 - crossing, dim=0).to(torch.int64)  # run number of each crossing column
    sizes = torch.zeros(width + 1, dtype=region.dtype, device=region.device).scatter_add(0, run, crossing)
    widest = torch.argmax(sizes)
    inside = crossing * (run == widest).to(region.dtype)
    columns = torch.arange(width, dtype=region.dtype, device=region.device)
    found = (sizes.max() > 0).to(region.dtype)
    left = (columns + BIG * (1.0 - inside)).min() * found
    right = (columns * inside).max()
    band_top = (top * inside).max() * found + (height - 1) * (1.0 - found)
    return Band(left.to(torch.int64), right.to(torch.int64), band_top.to(torch.int64), found)
