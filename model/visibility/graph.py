"""The per-frame visibility graph assembled from its stages: the hyper-parameters (`Hyper`), the outputs
(`VisibilityResult`) and `estimate_visibility` (steps 1–8)."""

from __future__ import annotations

import math
from typing import NamedTuple

import torch

from .edges import canny_deriche, deriche_radius
from .guards import BIG, EPS
from .hough import edge_pixels, hough_accumulator, hough_lines, refine_lines, silent_normals
from .koschmieder import Inflection, band_profile, inflection, marking_rows, visibility_from_rows
from .region import Band, blocking_edges, bridge_markings, growth_conditions, widest_band
from .roi import region_of_interest, split_edges
from .vanishing import vanishing_point
from .vignetting import sky_vignetting, vignetting_gain


class Hyper(NamedTuple):
    """Hyper-parameters of the per-frame graph: sizes are ints, thresholds floats (tensors in the graph)."""

    deriche_alpha: float = 2.0  # Deriche's α; the kernels have 2·deriche_radius(α) + 1 taps
    canny_low: float = 2.0  # grey levels per pixel
    canny_high: float = 5.0  # grey levels per pixel
    hysteresis_rounds: int = 4  # constrained dilations
    theta_bins: int = 360  # Hough θ bins over [0, π)
    rho_bins: int = 512  # Hough ρ bins over the diagonal
    vote_spread: int = 5  # θ bins voted on either side of a pixel's gradient direction
    peak_window: int = 9  # side of the peak suppression window, bins
    lines: int = 8  # m, peaks kept
    min_votes: float = 30.0  # n, votes of a valid line
    min_line_angle_deg: float = 15.0  # lines closer to the horizontal are left out
    refine_distance: float = 3.0  # pixels from a Hough line that refine it
    vp_radius: float = 4.0  # r, consensus distance, pixels
    vp_pitch_range_deg: float = 5.0  # the vanishing point's row within α·tan(this) of the calibrated horizon
    min_vp_lines: float = 3.0  # lines of a consensus set that sets the horizon
    seed_half_width: float = 0.1  # of the frame width, either side of the principal point
    seed_rows: int = 4  # bottom rows averaged into the seed's grey level
    seed_tolerance: float = 200.0  # grey levels from the seed
    # grey levels per pixel: the most smoothed step to the pixel below (|gy|); also the steepest fog
    # edge let through
    step_tolerance: float = 12.0
    block_slope: float = 10.0  # grey levels per pixel: weaker edges (road texture, noise) do not block
    band_slack: int = 2  # rows a band column may stop short of the region's top
    # rows of blocking pixels a band column may climb over when no band enters the sky without
    # (a transverse marking's edge: `region.bridge_markings`); 0: none
    bridge_gap: int = 6
    # grey levels: a bridged band's row brighter than that above the darkest row between the horizon
    # and it is a marking's, out of the fits (`koschmieder.marking_rows`)
    marking_contrast: float = 10.0
    band_width: int = 32  # most central band columns of the per-row median
    # windows of band_width columns across a wider band whose fits compete for the inflection row
    # (the central one decides whether there is one); 1: the central window alone
    band_windows: int = 3
    above_horizon: float = 5.0  # rows the band must rise above the horizon (the region enters the sky)
    min_contrast: float = 8.0  # least fitted A∞ − R of an inflection point, grey levels
    max_residual: float = 0.06  # most rms residual of a kept fit, as a share of its A∞ − R
    saturated: float = 250.0  # grey level from which a profile row is left out of the fits (clipped)
    # most a kept fit may fall below white on the band's clipped rows below the horizon, as a share
    # of its A∞ − R (`koschmieder.inflection`: a clear sky seen below the horizon is not fog)
    censored_shortfall: float = 0.15
    # most vignetting c (1 − c·ρ², ρ over the half-diagonal) measured from the sky and undone on the
    # band's profile (`vignetting.sky_vignetting`); 0: none
    vignetting_most: float = 0.6
    fit_grid: int = 24  # inflection candidates on a geometric grid of v_c − v_h (the whole profile)
    profile_sigma: float = 1.5  # rows
    candidates: int = 8  # derivative maxima fitted
    min_slope: float = 0.05  # grey levels per row, least slope of a candidate
    # rows kept above the horizon's search range (and above the lower half): the Deriche radius, the
    # thinning's neighbour, the hysteresis rounds and the band's rise above the horizon
    crop_margin: int = 16

    def edge_margin(self) -> int:
        """Pixels an edge depends on around it: the Deriche radius, the thinning's neighbour, the
        hysteresis rounds (the margin of the parts of `roi.split_edges`)."""
        return deriche_radius(self.deriche_alpha) + 1 + self.hysteresis_rounds

    def min_side(self) -> int:
        """Smallest frame side the graph takes (the replicate padding of the Deriche kernels)."""
        return max(2 * deriche_radius(self.deriche_alpha) + 1, self.candidates + 4, self.seed_rows + 1)


class VisibilityResult(NamedTuple):
    """The per-frame estimate; the exported graph's outputs, by these names and in this order.

    All scalars are () float32 unless noted; `profile` is (H,) float32, last: the band's smoothed
    monotone per-row median grey level (the curve searched for the inflection point, for display;
    of the band's window whose fit gave v_i), −1.0 on the rows above the band's top and on every row
    when there is no band.
    """

    v_h: torch.Tensor  # () horizon row used: the vanishing point's, else the calibrated one, px
    vp_score: torch.Tensor  # () lines in the vanishing point's consensus set
    vanishing_point: torch.Tensor  # (2,) u, v of the vanishing point, px (the frame centre if none)
    v_i: torch.Tensor  # () inflection row, px (0 when not found)
    band: torch.Tensor  # (2,) int64 first and last column of the band, px
    band_top: torch.Tensor  # () int64 highest row of the band, px
    fit_error: torch.Tensor  # () mean squared residual of the Koschmieder fit, grey levels²
    road: torch.Tensor  # () fitted intrinsic road luminance R, grey levels
    airlight: torch.Tensor  # () fitted A∞, grey levels
    valid: torch.Tensor  # () bool: a band and an inflection point were found
    fog: torch.Tensor  # () bool
    # () bool: a band into the sky whose best fit has no error minimum (`koschmieder.inflection`):
    # neither an inflection point nor evidence of no fog
    ambiguous: torch.Tensor
    k: torch.Tensor  # () extinction coefficient, 1/m (0 without fog)
    d_vis: torch.Tensor  # () meteorological visibility 3/k, m (+∞ without fog)
    # (H,) the per-row median grey level of the band's window whose fit gave v_i (the central one
    # when none was found), the lens's vignetting undone (`vignetting`), made
    # linear by the camera's γ and smoothed monotone (`monotone_profile`): the curve whose steepest
    # rows are the inflection candidates; −1.0 on the rows above the band's
    # top and on every row when there is no band (always finite, no NaN).
    profile: torch.Tensor


def estimate_visibility(
    frame: torch.Tensor,
    focal_px: torch.Tensor,
    cx: torch.Tensor,
    cy: torch.Tensor,
    mount_height_m: torch.Tensor,
    pitch_deg: torch.Tensor,
    tone_gamma: torch.Tensor | None = None,
    hyper: Hyper | None = None,
) -> VisibilityResult:
    """Steps 1–8 on one frame.

    The horizon is the vanishing point's row when its consensus set has at least min_vp_lines lines,
    else the calibrated v0 − α·tan θ. Fog needs a band that rises above that horizon (the road region
    merges into the sky, Hautière's criterion: here by above_horizon rows) and an inflection row below it.

    Args:
        frame: (H, W, 3) uint8 RGB.
        focal_px, cx, cy, mount_height_m, pitch_deg: () the camera (camera.toml), float32.
        tone_gamma: () the camera's encoding gamma (camera.toml; None: linear levels, γ = 1).
        hyper: Hyper (the defaults when None).
    Returns:
        VisibilityResult.
    """
    h = Hyper() if hyper is None else hyper
    height, width = frame.shape[0], frame.shape[1]

    def t(value: float) -> torch.Tensor:
        return torch.tensor(value, dtype=torch.float32, device=frame.device)

    calibrated = cy - focal_px * torch.tan(pitch_deg * (math.pi / 180.0))
    reach = focal_px * math.tan(math.radians(h.vp_pitch_range_deg))
    seed_half_width = t(h.seed_half_width) * width
    edge_margin = min(h.edge_margin(), h.crop_margin)  # the parts' margin (`roi.split_edges`)
    # Only the rows from roi.first_row down are computed, above H/2 only on the seed window's strip
    # (`roi`); rows are those of the crop below, offset back to the frame's in the outputs.
    roi = region_of_interest(
        height,
        width,
        calibrated,
        reach,
        h.crop_margin,
        h.min_side(),
        cx,
        seed_half_width,
        edge_margin,
    )
    top_row = roi.first_row
    rows = height - top_row
    parts = split_edges(
        frame,
        roi,
        height,
        edge_margin,
        lambda grey: canny_deriche(
            grey, h.deriche_alpha, t(h.canny_low), t(h.canny_high), h.hysteresis_rounds
        ),
        lambda edges: blocking_edges(
            edges, t(h.step_tolerance), t(h.block_slope), step_tolerance=t(h.step_tolerance)
        ),
    )
    diagonal = (torch.zeros((), device=frame.device) + height * height + width * width).sqrt()
    silent = silent_normals(h.min_line_angle_deg, h.vote_spread, h.theta_bins)
    pixels = edge_pixels(parts.lower, height // 2 - roi.lower_row, roi.lower_row, height, silent)
    votes = hough_accumulator(pixels, h.theta_bins, h.rho_bins, h.vote_spread, diagonal)
    lines = hough_lines(votes, height, width, h.lines, h.peak_window, t(h.min_votes), h.min_line_angle_deg)
    bin_width = math.pi / h.theta_bins
    lines = refine_lines(lines, pixels, t(h.refine_distance), (h.vote_spread + 0.5) * bin_width)
    vp = vanishing_point(lines, height, width, t(h.vp_radius), calibrated - reach, calibrated + reach)
    found_vp = (vp.score >= h.min_vp_lines).to(torch.float32)
    v_h = found_vp * vp.v + (1.0 - found_vp) * calibrated
    v_h_crop = v_h - top_row  # the horizon in the crop's rows

    first = roi.first_column
    conditions = growth_conditions(
        parts.seed_grey,
        parts.seed_blocking,
        cx - first,
        seed_half_width,
        h.seed_rows,
        t(h.seed_tolerance),
    )
    # The band of the grown region is the band of its conditions (see `widest_band`): no growing.

    def into_sky(b: Band) -> torch.Tensor:  # () 1.0: the band rises above_horizon rows over the horizon
        return b.found * (b.top.to(torch.float32) < v_h_crop - h.above_horizon).to(torch.float32)

    band = widest_band(conditions, h.band_slack)
    strict = None
    if h.bridge_gap > 0:
        # No band into the sky: the band of the conditions with the markings' edges bridged.
        over = widest_band(bridge_markings(conditions, h.bridge_gap), h.band_slack)
        strict = into_sky(band)
        band = Band(*(torch.where(strict > 0.5, a, b) for a, b in zip(band, over, strict=True)))
    min_road = bridged = None
    if strict is not None:
        bridged = 1.0 - strict
        # A bridged band may have climbed an object's face (a wall, a vehicle) instead of a marking:
        # its fit must be physical, R ≥ 0. A strict band keeps any R, as before: on suite drive 18
        # (63 m) its first frames' fits of R < 0 read 26–31 m, their best fits with R ≥ 0 217 m.
        min_road = -BIG * strict
    shading = None
    if h.vignetting_most > 0:
        shading = sky_vignetting(frame, v_h, cx, cy, tone_gamma, h.vignetting_most, h.saturated)
    has_band = band.found
    found = into_sky(band)

    # The band's central band_width columns decide whether an inflection point is found (fog, or
    # not); with band_windows > 1 the band is cut into that many equal parts, the band_width columns
    # around each part's centre are fitted too (all windows as one batch), and the fit of least
    # residual (its rms over A∞ − R) gives the inflection row: a vehicle or a shadow over part of a
    # wide band bends the profile of the windows it covers, not of the others. Not where the fog
    # clips: those fits are degenerate (the unclipped rows fix (A∞ − R)·(v_i − v_h), little else), so
    # their residuals say nothing. The central window comes first (it wins a tie).
    n = h.band_windows
    order = torch.tensor([n // 2] + [j for j in range(n) if j != n // 2], device=frame.device)
    span = band.right - band.left + 1
    middle = band.left + torch.div((2 * order + 1) * span, 2 * n, rounding_mode="floor")
    last_left = torch.maximum(band.left, band.right - (h.band_width - 1))
    lefts = torch.minimum(torch.maximum(middle - h.band_width // 2, band.left), last_left)  # (n,)
    windows = band._replace(left=lefts, right=torch.minimum(lefts + h.band_width - 1, band.right))
    profile = band_profile(parts.seed_grey, windows, h.band_width)  # (n, rows)
    if shading is not None:
        centre = first + 0.5 * (windows.left + windows.right).to(torch.float32).reshape(-1, 1)
        profile = profile * vignetting_gain(shading, centre, top_row, rows, cx, cy, height, width, tone_gamma)
    crop_rows = torch.arange(rows, device=frame.device)
    on_road = (crop_rows.to(torch.float32) > v_h_crop) & (crop_rows >= band.top)  # (rows,)
    clips = ((profile >= h.saturated) & on_road).any(dim=-1).to(torch.float32)  # (n,)
    used_rows = None
    if bridged is not None:
        # A bridged band's marking rows: out of the fits, and the profile there the darkest row above.
        marking, unmarked = marking_rows(profile, v_h_crop, t(h.marking_contrast))
        used_rows = 1.0 - marking * bridged
        profile = profile + bridged * (unmarked - profile)
    knees = inflection(
        profile,
        band._replace(found=found),
        v_h_crop,
        h.candidates,
        h.profile_sigma,
        t(h.min_slope),
        t(h.min_contrast),
        max_residual=t(h.max_residual),
        tone_gamma=tone_gamma,
        saturated=h.saturated,
        censored_shortfall=h.censored_shortfall,
        grid=h.fit_grid,
        used_rows=used_rows,
        min_road=min_road,
    )
    contrast = (knees.airlight - knees.road).clamp_min(EPS)
    share = knees.error / (contrast * contrast) + BIG * (1.0 - knees.found)  # (n,)
    found_here, ambiguous = knees.found[0], knees.ambiguous[0]  # the central window's
    compete = found_here * (1.0 - clips[0])
    pick = (torch.argmin(share) * (compete > 0.5).to(torch.int64)).reshape(1)
    # The decision stays the central window's: the row, the fit and the curve from the picked one.
    knee = Inflection(*(x.index_select(0, pick)[0] for x in knees))._replace(
        found=found_here, ambiguous=ambiguous
    )
    offset = band.found.to(torch.int64) * first  # the frame's columns (0, 0 without a band)
    band = band._replace(left=band.left + offset, right=band.right + offset)
    # The drawn curve: the band's rows of any band (also one that stays below the horizon), −1 elsewhere
    # (and on the rows above the crop).
    on_band = (crop_rows >= band.top).to(torch.float32) * has_band
    curve = knee.curve * on_band - (1.0 - on_band)
    curve = torch.cat([torch.full((top_row,), -1.0, device=frame.device), curve])
    valid = knee.found * found
    v_i = knee.row + top_row * knee.found
    fog, k, d_vis = visibility_from_rows(v_i, v_h, focal_px, cy, mount_height_m, valid)
    return VisibilityResult(
        v_h=v_h,
        vp_score=vp.score,
        vanishing_point=torch.stack([vp.u, vp.v]),
        v_i=v_i,
        band=torch.stack([band.left, band.right]),
        band_top=band.top + top_row,
        fit_error=knee.error,
        road=knee.road,
        airlight=knee.airlight,
        valid=valid > 0.5,
        fog=fog,
        ambiguous=knee.ambiguous > 0.5,
        k=k,
        d_vis=d_vis,
        profile=curve,
    )
