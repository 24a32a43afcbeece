"""The regions of interest of the visibility graph: the frame's rows the estimate can depend on, and the
columns of the seed window where the road band can be (`RegionOfInterest`).

Rows above the calibrated horizon's search range (α·tan of `vp_pitch_range_deg` above v0 − α·tan θ)
less a margin change nothing the graph uses: the Hough vote reads the lower half, the vanishing point
is searched within that range, and fog needs the band to rise only `above_horizon` rows above it. A
band column starts on the seed window's columns of the last row (`region.growth_conditions`) and rises
without lateral moves, so the band lies inside the seed window. The graph crops to both and computes
nothing else; the crop row and first column are data-dependent (they come from the camera inputs): a
Slice with a computed start in ONNX, the frame's sizes stay dynamic. (The sky's vignetting,
`vignetting.sky_vignetting`, samples a few rows above the crop from the frame itself.)
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import torch

from .edges import Edges, frame_grey


class RegionOfInterest(NamedTuple):
    first_row: int  # the first row kept (a Python int in eager torch, a symbolic one in the export)
    first_column: int  # the seed window's first column
    columns: int  # the seed window's columns
    # The rows above the Hough vote's (H/2) matter only on the seed window's columns: they are computed
    # on the strip of those columns widened by the edge margin, rows first_row … H/2 + edge margin; the
    # rest on the full width from lower_row = max(H/2 − edge margin, first_row) down (`split_edges`).
    lower_row: int
    strip_column: int  # the strip's first column
    strip_columns: int


def _index(value: torch.Tensor, low, high) -> int:
    """A () float tensor as an int clamped to [low, high], usable as a slice bound under export."""
    low_t = torch.zeros((), dtype=torch.int64, device=value.device) + low
    high_t = torch.zeros((), dtype=torch.int64, device=value.device) + high
    index = int(torch.minimum(torch.maximum(value.to(torch.int64), low_t), high_t).item())
    torch._check(index >= low)
    torch._check(index <= high)
    return index


def region_of_interest(
    height,
    width,
    calibrated: torch.Tensor,
    reach: float | torch.Tensor,
    margin: int,
    min_rows: int,
    seed_u: torch.Tensor,
    seed_half_width: torch.Tensor,
    edge_margin: int | None = None,
) -> RegionOfInterest:
    """The first row, the seed window's columns and the split of the rows (`RegionOfInterest`).

    first_row = ⌊min(calibrated − reach, H/2) − margin⌋, clamped to [0, H − min_rows]: `margin` rows
    must cover the edge chain's reach (below) and the band's rise above the horizon. The parts of
    `split_edges` need only the edge chain's reach, `edge_margin` (the Deriche kernels' radius, the
    thinning's neighbour, the hysteresis rounds: an edge depends on the grey levels at most that many
    pixels away): that many columns either side of the seed window, and rows across H/2, keep the
    edges of the upper strip and of the lower part those of the whole crop.

    Args:
        height, width: the frame's sizes (symbolic ints under export).
        calibrated: () the calibrated horizon row, px; reach: its search range, px.
        margin: rows; min_rows: the fewest rows kept (the graph's smallest side).
        seed_u, seed_half_width: () the seed window, px.
        edge_margin: pixels, at most `margin` (None: `margin`).
    Returns:
        RegionOfInterest.
    """
    half = torch.zeros((), dtype=calibrated.dtype, device=calibrated.device) + height * 0.5
    row = torch.floor(torch.minimum(calibrated - reach, half) - margin)
    # at most H/2 (the Hough vote's first row stays in the crop) and H − min_rows
    first_row = _index(row, 0, torch.sym_min(height // 2, height - min_rows))
    half_width = seed_half_width.clamp_min(0.0)
    first_column = _index(torch.ceil(seed_u - half_width), 0, width - 1)
    last_column = _index(torch.floor(seed_u + half_width), first_column, width - 1)
    reach_px = margin if edge_margin is None else edge_margin
    zero = torch.zeros((), dtype=torch.int64, device=calibrated.device)
    lower_row = _index(zero + (height // 2 - reach_px), first_row, height // 2)
    strip_column = _index(zero + (first_column - reach_px), 0, first_column)
    strip_last = _index(zero + (last_column + reach_px), last_column, width - 1)
    return RegionOfInterest(
        first_row,
        first_column,
        last_column - first_column + 1,
        lower_row,
        strip_column,
        strip_last - strip_column + 1,
    )


class SplitEdges(NamedTuple):
    lower_grey: torch.Tensor  # (H − lower_row, W) grey levels of the full-width part
    lower: Edges  # its edges (the Hough vote reads its rows from H/2 down)
    seed_grey: torch.Tensor  # (H − first_row, columns) the seed window's grey levels, the crop's rows
    seed_blocking: torch.Tensor  # (H − first_row, columns) bool, the seed window's blocking edges


def split_edges(
    frame: torch.Tensor,
    roi: RegionOfInterest,
    height,
    margin: int,
    edges_of: Callable[[torch.Tensor], Edges],
    blocking_of: Callable[[Edges], torch.Tensor],
) -> SplitEdges:
    """Grey levels and edges where the graph reads them: the full width from roi.lower_row down (the
    Hough vote's rows and their margin) and the seed window's columns of the crop's rows, the part
    above H/2 from the strip of `RegionOfInterest`. Each part has `margin` (the edge chain's reach,
    `region_of_interest`'s edge_margin) rows or columns beyond
    what is read from it (or the frame's border), so the values read are those of the whole crop.
    The seed window's blocking edges are made on each part and joined (one boolean plane joined, not
    each plane of the edges).

    Args:
        frame: (H, W, 3) uint8 RGB; roi: from `region_of_interest`; height: H;
        margin: its margin; edges_of: grey levels → Edges (`edges.canny_deriche` with the thresholds);
        blocking_of: Edges → the pixels that block the region (`region.blocking_edges`, pixelwise).
    Returns:
        SplitEdges.
    """
    half = height // 2
    lower_grey = frame_grey(frame[roi.lower_row :])
    lower = edges_of(lower_grey)
    strip_first = roi.strip_column
    strip_grey = frame_grey(
        frame[roi.first_row : half + margin, strip_first : strip_first + roi.strip_columns]
    )
    strip = edges_of(strip_grey)
    upper_rows, skipped = half - roi.first_row, half - roi.lower_row
    inner = roi.first_column - strip_first
    first, last = roi.first_column, roi.first_column + roi.columns

    def upper(x: torch.Tensor) -> torch.Tensor:
        return x[:upper_rows, inner : inner + roi.columns]

    def below(x: torch.Tensor) -> torch.Tensor:
        # The columns first: each slice is a copy in onnxruntime, and the window's columns are few.
        return x[:, first:last][skipped:]

    lower_seed = Edges(*(None if x is None else below(x) for x in lower))
    blocking = torch.cat([upper(blocking_of(strip)), blocking_of(lower_seed)])
    return SplitEdges(lower_grey, lower, torch.cat([upper(strip_grey), below(lower_grey)]), blocking)
