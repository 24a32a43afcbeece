"""Steps 7–8 of the visibility graph: the band's per-row median, smoothed monotone; the maxima of its
derivative, a Koschmieder fit (K) per maximum, the best fit's inflection row v_i; then the fog flag, k
and d_vis with λ taken from the horizon row (Negru & Nedevschi 2014)."""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
import torch.nn.functional as F

from .guards import BIG, EPS
from .region import Band


class Inflection(NamedTuple):
    row: torch.Tensor  # () v_i, pixels (sub-pixel)
    error: torch.Tensor  # () mean squared residual of the fit, grey levels²
    road: torch.Tensor  # () fitted intrinsic road luminance R, grey levels
    airlight: torch.Tensor  # () fitted A∞, grey levels
    found: torch.Tensor  # () 1.0 when a candidate below the horizon was fitted
    # () 1.0 when the kept candidate's fit error has no minimum near it (see `inflection`): found is 0
    ambiguous: torch.Tensor
    curve: torch.Tensor  # (H,) the smoothed monotone profile the candidates were taken from


def band_profile(grey: torch.Tensor, band: Band, max_width: int) -> torch.Tensor:
    """Median grey level of each row over the band's columns (at most the max_width central ones).

    The columns go into max_width fixed slots; the unused slots are filled with −BIG below and +BIG
    above so that the middle slot is the median of the used columns (the lower median for an even
    count): then one unsorted topk with a fixed k and a min. With (B,) ``band.left`` and
    ``band.right`` (windows of one band), the B profiles at once.

    Args:
        grey: (H, W); band: from `widest_band`, or its windows.
    Returns:
        (H,) per-row median, grey levels; (B, H) for B windows.
    """
    width = grey.shape[1]
    left, right = band.left.reshape(-1, 1), band.right.reshape(-1, 1)  # (B, 1)
    count = (right - left + 1).clamp(1, max_width)
    first = left + torch.div(right - left + 1 - count, 2, rounding_mode="floor")
    lower = (max_width - 1) // 2 - torch.div(count - 1, 2, rounding_mode="floor")  # −BIG slots
    slot = torch.arange(max_width, device=grey.device)
    used = ((slot >= lower) & (slot < lower + count)).to(grey.dtype)  # (B, max_width)
    below = (slot < lower).to(grey.dtype)
    column = (first + slot - lower).clamp(0, width - 1)
    # Whole rows of the transposed window gathered (a Gather of columns, one value at a time, costs
    # about 3× the transpose and the row gather in onnxruntime).
    values = grey.t().index_select(0, column.reshape(-1)).t()  # (H, B·max_width)
    values = values.reshape(grey.shape[0], -1, max_width)  # (H, B, max_width)
    values = values * used + BIG * (1.0 - used - below) - BIG * below
    k = max_width - (max_width - 1) // 2
    # The k-th largest is the least of the k largest: an unsorted top-k (faster in onnxruntime) and a min.
    medians = torch.topk(values, k, dim=-1, sorted=False).values.amin(dim=-1)  # (H, B)
    return medians[:, 0] if band.left.dim() == 0 else medians.t()


def linear_levels(levels: torch.Tensor, tone_gamma: torch.Tensor | None) -> torch.Tensor:
    """Encoded grey levels made linear in luminance, 255·(I/255)^γ (γ: the camera's encoding gamma;
    None: the levels are linear already). Koschmieder's law holds for luminance."""
    if tone_gamma is None:
        return levels
    return 255.0 * (levels.clamp(0.0, 255.0) / 255.0) ** tone_gamma


def marking_rows(
    profile: torch.Tensor, v_h: torch.Tensor, contrast: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """(H,) 0/1 the rows below the horizon whose median is brighter by more than ``contrast`` than
    the darkest row between the horizon and them, and (H,) the profile with those rows set to that
    darkest level (of each row of a (B, H) profile: (B, H) both).

    In fog the road's profile only darkens from the horizon down; a transverse marking the band
    climbed over (`region.bridge_markings`) is paint, far brighter than the asphalt above it, and its
    rows would lift the profile's monotone majorant and be fitted as fog.
    """
    rows = torch.arange(profile.shape[-1], dtype=profile.dtype, device=profile.device)
    below = (rows > v_h).to(profile.dtype)
    darkest = -running_max_down(-(profile * below + BIG * (1.0 - below)))
    marking = below * (profile > darkest + contrast).to(profile.dtype)
    return marking, profile + marking * (darkest - profile)


# Rows per block of the running extrema (`running_max_down`).
_PREFIX_BLOCK = 16


def running_max_down(x: torch.Tensor) -> torch.Tensor:
    """y[..., v] = max over v' ≤ v of x[..., v'], along the last axis of x (..., H) → (..., H).

    Blocked, in a fixed number of graph nodes whatever H: the rows are cut into blocks of
    _PREFIX_BLOCK (the last one padded with −BIG); inside a block the running maximum is one masked
    (…, B, n, n) max, across blocks the maximum of all earlier blocks one masked (…, B, B) max.
    (A doubling scheme needs log₂ H shift-and-max steps: ~3 ONNX nodes each, the node count of
    this tail's per-node overhead.) Masked entries get −BIG added, so the maxima are exact.
    """
    n = _PREFIX_BLOCK
    lead = x.shape[:-1]
    length = x.shape[-1]
    blocks = (length + n - 1) // n
    padded = F.pad(x, (0, blocks * n - length), value=-BIG).reshape(*lead, blocks, n)
    inner = torch.arange(n, device=x.device)
    # later[i, j] = −BIG where j > i: entry j does not precede entry i.
    later = (inner.reshape(1, -1) > inner.reshape(-1, 1)).to(x.dtype) * -BIG  # (n, n)
    within = (padded.unsqueeze(-2) + later).amax(dim=-1)  # (…, B, n)
    block = torch.arange(blocks, device=x.device)
    # not_before[b, c] = −BIG where c ≥ b: block c is not an earlier block of b.
    not_before = (block.reshape(1, -1) >= block.reshape(-1, 1)).to(x.dtype) * -BIG  # (B, B)
    earlier = (padded.amax(dim=-1).unsqueeze(-2) + not_before).amax(dim=-1)  # (…, B), −BIG for b = 0
    out = torch.maximum(within, earlier.unsqueeze(-1)).reshape(*lead, blocks * n)
    return out[..., :length]


def smooth_rows(x: torch.Tensor, sigma: float) -> torch.Tensor:
    """Gaussian smoothing of a (H,) curve or of (B, H) curves, replicate ends (keeps a monotone curve
    monotone)."""
    r = max(1, math.ceil(3.0 * sigma))
    taps = torch.exp(-0.5 * (torch.arange(-r, r + 1, dtype=torch.float32) / sigma) ** 2)
    taps = (taps / taps.sum()).reshape(1, 1, -1).to(x.device)
    lead = x.dim() > 1  # (B, H): one curve a row
    padded = F.pad(x.unsqueeze(-2) if lead else x.reshape(1, 1, -1), (r, r), mode="replicate")
    smoothed = F.conv1d(padded, taps)
    return smoothed.squeeze(-2) if lead else smoothed.reshape(-1)


def monotone_profile(profile: torch.Tensor, top: torch.Tensor, sigma: float) -> torch.Tensor:
    """The profile made non-increasing in v (brighter towards the horizon) and smoothed.

    Rows above `top` take the value of row `top`; the curve is smoothed, replaced by the mean of its
    least non-increasing majorant (max over v' ≥ v) and its greatest non-increasing minorant
    (min over v' ≤ v) — a monotone curve through the data — and smoothed again.

    Args:
        profile: (H,) per-row medians, or (B, H); top: () first valid row, int64.
    Returns:
        (H,) or (B, H), non-increasing in v.
    """
    height = profile.shape[-1]
    rows = torch.arange(height, device=profile.device)
    above = (rows < top).to(profile.dtype)
    at_top = profile.index_select(-1, top.clamp(0, height - 1).reshape(1))
    curve = smooth_rows(profile * (1.0 - above) + at_top * above, sigma)
    # Both running extrema in one pass: the majorant is the running max of the reversed curve, the
    # minorant minus the running max of −curve.
    both = running_max_down(torch.stack([curve.flip(-1), -curve]))  # (2, …, H)
    majorant, minorant = both[0].flip(-1), -both[1]
    return smooth_rows(0.5 * (majorant + minorant), sigma)


class FitRows(NamedTuple):
    """The candidate-independent terms of the Koschmieder fits of one profile (`fit_rows`)."""

    rate: torch.Tensor  # (H,) −2/(v − v_h) below the horizon, 0 above: e = exp(rate·(v_c − v_h))
    below: torch.Tensor  # (H,) 1.0 below the horizon
    weight: torch.Tensor  # (…, H) rows used (0/1)
    mean_weight: torch.Tensor  # (…, H) weight / n: a product with it is a weighted mean
    centred: torch.Tensor  # (…, H) I − Ī (weighted mean Ī)
    mean: torch.Tensor  # (…, 1) Ī
    v_h: torch.Tensor  # () horizon row


def fit_rows(profile: torch.Tensor, weight: torch.Tensor, rows: torch.Tensor, v_h: torch.Tensor) -> FitRows:
    """What every `koschmieder_fit` of this profile shares, computed once (not once per call).

    Args:
        profile: (H,) grey levels, or (B, H) profiles; weight: (H,) or (B, H) rows used (0/1);
        rows: (H,) float row indices; v_h: () horizon row.
    """
    gap = rows - v_h
    below = (gap > 0).to(profile.dtype)
    rate = -2.0 / (gap * below + (1.0 - below)) * below
    mean_weight = weight / weight.sum(dim=-1, keepdim=True).clamp_min(1.0)
    mean = (profile * mean_weight).sum(dim=-1, keepdim=True)
    return FitRows(rate, below, weight, mean_weight, profile - mean, mean, v_h)


def koschmieder_fit(rows: FitRows, v_c: torch.Tensor, with_curve: bool = False):
    """Least-squares fit of (K) along the rows, with the inflection at v_c.

    With d(v) = λ/(v − v_h) and k = 2(v_c − v_h)/λ, e^(−kd) = exp(−2(v_c − v_h)/(v − v_h)) for v > v_h
    and 0 above the horizon (λ cancels). (K) is then I = A∞ + (R − A∞)·e, linear in (A∞, R − A∞):
    the weighted least squares line of I on e, centred (no cancellation of raw moments). Weighted
    sums are products and row sums (onnxruntime's MatMul with a vector is several times slower).

    Args:
        rows: from `fit_rows`; v_c: (C,) candidate inflection rows, or (B, C) for B profiles.
        with_curve: also return each fit's e (…, C, H), its curve being A∞ + (R − A∞)·e.
    Returns:
        error (…, C) mean squared residual, road R (…, C), airlight A∞ (…, C) [, e (…, C, H)].
    """
    span = (v_c - rows.v_h).clamp_min(EPS).unsqueeze(-1)  # (…, C, 1)
    e = torch.exp(span * rows.rate) * rows.below  # (…, C, H)
    mean_weight, weight = rows.mean_weight.unsqueeze(-2), rows.weight.unsqueeze(-2)  # (…, 1, H)
    mean_e = (e * mean_weight).sum(dim=-1, keepdim=True)  # (…, C, 1)
    de = e - mean_e
    slope = (de * (weight * rows.centred.unsqueeze(-2))).sum(dim=-1, keepdim=True) / (
        (de * de * weight).sum(dim=-1, keepdim=True) + EPS
    )  # (…, C, 1)
    airlight = rows.mean.unsqueeze(-1) - slope * mean_e
    residual = rows.centred.unsqueeze(-2) - slope * de
    error = (residual * residual * mean_weight).sum(dim=-1)
    if with_curve:
        return error, (airlight + slope).squeeze(-1), airlight.squeeze(-1), e
    return error, (airlight + slope).squeeze(-1), airlight.squeeze(-1)


def inflection(
    profile: torch.Tensor,
    band: Band,
    v_h: torch.Tensor,
    candidates: int,
    sigma: float,
    min_slope: torch.Tensor,
    min_contrast: torch.Tensor,
    refine_span: float = 2.0,
    refine_steps: int = 21,
    max_residual: torch.Tensor | None = None,
    tone_gamma: torch.Tensor | None = None,
    saturated: float | None = None,
    grid: int = 0,
    used_rows: torch.Tensor | None = None,
    min_road: torch.Tensor | None = None,
    censored_shortfall: float | None = None,
) -> Inflection:
    """Step 7: the inflection row v_i of the band's profile.

    The local maxima of the monotone profile's derivative −dI/dv (central differences) between the
    band's top and bottom are the candidates; the `candidates` steepest are each fitted with (K) over
    the band's rows; of the candidates below the horizon whose fit is physical (fog brighter than the
    road, A∞ − R ≥ min_contrast, and with max_residual an rms residual of at most that share of
    A∞ − R) the one of least squared error is kept, and v_i is the row of least
    fit error within ±refine_span rows of it (a grid of refine_steps rows, then a parabola's vertex).
    When that grid's least error is at one of its ends, the error has no minimum there: the candidate
    was kept because the better fits beyond it fail the tests, not because the profile bends there
    (a clear sky's step, whose error keeps falling towards the horizon, fits a few rows below it).
    No inflection point is then found, and the result says `ambiguous`: no fog measured, and no
    evidence of clear air either.

    Args:
        profile: (H,) per-row medians, or (B, H) for B windows of the band (each field of the
            result then (B,), the curve (B, H)); band: from `widest_band`; v_h: () horizon row.
        candidates: C, maxima fitted.
        sigma: smoothing of the profile, rows.
        min_slope: () least −dI/dv of a candidate, grey levels per row.
        min_contrast: () least A∞ − R of a kept fit, grey levels.
        refine_span, refine_steps: the sub-pixel search, rows and grid points (odd, ≥ 3).
        max_residual: () most rms residual of a kept fit over its A∞ − R (None: no limit). A road
            that meets a clear sky at the horizon is a step, not Koschmieder's curve: on the
            randomised suite's 300 drives the best fits of clear skies leave a median 8–16 % of the
            contrast (the least 4–6 %), those of fog that 4 % rejected mostly 4–6 % (README).
        tone_gamma: () the camera's encoding gamma (None: linear levels): the profile is made linear
            in luminance, 255·(I/255)^γ, before the candidates and the fits — Koschmieder's law holds
            for luminance, not for sRGB-encoded levels.
        saturated: grey level from which a row is left out of the fits (a clipped fog says nothing
            about the curve); None: every row.
        grid: candidates added on a geometric grid of v_c − v_h from 0.5 rows to the frame
            height (the whole profile fitted, not only at its steepest rows); the refinement then
            spans the grid's step at the chosen row.
        used_rows: (H,) or (B, H) 0/1 rows the fits may use (None: every row of the band;
            `marking_rows`).
        min_road: () least fitted road luminance R of a kept fit (None: any).
        censored_shortfall: with `saturated`, the most a kept fit may fall below the saturated level,
            as a share of its A∞ − R, on the band's saturated rows below the horizon (None: no test).
            Those rows are left out of the fits, but they still say the luminance there is at least
            white: a clipped fog's fit reaches that near its lowest clipped row, while a clear sky
            seen below the horizon (over a crest, where the road ends) is a plateau above a step,
            which a fit of the rows below it meets only at the horizon.
    Returns:
        Inflection (its `curve` is the monotone profile the candidates come from).
    """
    single = profile.dim() == 1
    if single:  # one profile: a batch of one
        profile = profile.unsqueeze(0)
        used_rows = None if used_rows is None else used_rows.unsqueeze(0)
    height = profile.shape[-1]
    dtype = profile.dtype
    rows = torch.arange(height, dtype=dtype, device=profile.device)
    weight = (rows >= band.top.to(dtype)).to(dtype) * torch.ones_like(profile)  # (B, H)
    if used_rows is not None:
        weight = weight * used_rows
    censored = None
    if saturated is not None:
        clipped = (profile >= saturated).to(dtype)
        if censored_shortfall is not None:
            censored = weight * clipped * (rows > v_h).to(dtype)  # (B, H) the band's clipped rows below v_h
        weight = weight * (1.0 - clipped)
    profile = linear_levels(profile, tone_gamma)
    white = None if saturated is None else linear_levels(torch.tensor(saturated, dtype=dtype), tone_gamma)
    mono = monotone_profile(profile, band.top, sigma)
    # −dI/dv by central differences (one-sided at the ends) and its two neighbours, from one
    # replicate-padded copy of the curve: pad[v] = I(v − 2).
    pad = F.pad(mono.unsqueeze(-2), (2, 2), mode="replicate").squeeze(-2)  # (B, H + 4)
    slopes = 0.5 * (pad[:, :-2] - pad[:, 2:])  # (B, H + 2): −dI/dv at v − 1 … v = H, replicated ends
    slope, prev_slope, next_slope = slopes[:, 1:-1], slopes[:, :-2], slopes[:, 2:]
    top = band.top.to(dtype)
    # The end rows are never peaks (rows < H − 2), so their neighbours' values do not matter.
    peak = (
        (slope > prev_slope)
        & (slope >= next_slope)
        & (slope >= min_slope)
        & (rows > v_h)
        & (rows > top + 1)
        & (rows < height - 2)
    )
    score = slope * (peak.to(dtype) * band.found) - (1.0 - band.found)
    best_slope, index = torch.topk(score, candidates, dim=-1)  # (B, C)
    fit = fit_rows(profile, weight, rows, v_h)
    rows_c = index.to(dtype)
    found_c = best_slope > 0
    ratio = 1.0
    if grid > 0:
        ratio = (2.0 * height) ** (1.0 / max(grid - 1, 1))  # v_c − v_h from 0.5 to the height
        on_grid = v_h + 0.5 * ratio ** torch.arange(grid, dtype=dtype, device=profile.device)
        on_grid = on_grid * torch.ones_like(rows_c[:, :1])  # (B, grid)
        rows_c = torch.cat([rows_c, on_grid], dim=-1)
        found_c = torch.cat([found_c, (on_grid < height - 2) & (band.found > 0.5)], dim=-1)
    error, road, airlight, *curve = koschmieder_fit(fit, rows_c, with_curve=censored is not None)
    contrast = airlight - road
    usable = found_c & (contrast >= min_contrast)
    if censored is not None:  # the fit's lowest value on the clipped rows: A∞ − (A∞ − R)·max e there
        lowest_fit = airlight - contrast * (curve[0] * censored.unsqueeze(-2)).amax(dim=-1)
        short = (white - lowest_fit) * (censored.sum(dim=-1, keepdim=True) > 0.5).to(dtype)
        usable = usable & (short <= censored_shortfall * contrast)
    if min_road is not None:
        usable = usable & (road >= min_road)
    if max_residual is not None:  # error is a mean square: compare squares (contrast > 0 here)
        usable = usable & (error <= max_residual * max_residual * contrast * contrast)
    usable = usable.to(dtype)
    pick = torch.argmin(error + BIG * (1.0 - usable), dim=-1, keepdim=True)  # (B, 1)
    found = usable.amax(dim=-1)  # (B,)
    row = rows_c.gather(-1, pick)  # (B, 1)
    # Sub-pixel: the fit error on a grid of rows around the chosen candidate (at least ±refine_span,
    # at most the candidate grid's step there), then the vertex of the parabola through the grid's
    # least error and its two neighbours.
    span = ((row - v_h).clamp_min(0.0) * (ratio - 1.0)).clamp_min(refine_span)  # (B, 1) rows
    offsets = torch.linspace(-1.0, 1.0, refine_steps, device=profile.device) * span  # (B, steps)
    spacing = 2.0 * span / (refine_steps - 1)
    grid_error, _, _ = koschmieder_fit(fit, row + offsets)
    lowest = torch.argmin(grid_error, dim=-1, keepdim=True)  # (B, 1)
    # At one of the grid's ends the error has no minimum here: nothing found (the outputs below are
    # then zeroed, so the parabola may take the nearest inner point).
    ambiguous = found * ((lowest == 0) | (lowest == refine_steps - 1)).to(dtype).squeeze(-1)
    found = found - ambiguous
    at = lowest.clamp(1, refine_steps - 2) - 1  # (B, 1) index of the least error, minus one
    e0, e1, e2 = (grid_error.gather(-1, at + i) for i in range(3))
    curvature = e0 - 2.0 * e1 + e2
    positive = (curvature > EPS).to(dtype)
    delta = (0.5 * (e0 - e2) / (curvature * positive + (1.0 - positive)) * positive).clamp(-1.0, 1.0)
    v_best = row + offsets.gather(-1, at + 1) + delta * spacing  # (B, 1)
    error, road, airlight = koschmieder_fit(fit, v_best)
    # One product scales the four outputs: v_i, error, R, A∞ are 0 when nothing was found.
    picked = torch.cat([v_best, error, road, airlight], dim=-1) * found.unsqueeze(-1)  # (B, 4)
    v_i, pick_error, pick_road, pick_air = picked.unbind(-1)
    knee = Inflection(v_i, pick_error, pick_road, pick_air, found, ambiguous, mono)
    return Inflection(*(x.squeeze(0) for x in knee)) if single else knee


def lambda_from_horizon(v_h: torch.Tensor, focal_px: torch.Tensor, cy: torch.Tensor, mount_height_m):
    """λ = αH / cos θ with θ = atan((v0 − v_h)/α): λ = αH·sqrt(1 + ((v0 − v_h)/α)²), pixel·metres."""
    slope = (cy - v_h) / focal_px.clamp_min(EPS)
    return focal_px * mount_height_m * torch.sqrt(1.0 + slope * slope)


def visibility_from_rows(
    v_i: torch.Tensor,
    v_h: torch.Tensor,
    focal_px: torch.Tensor,
    cy: torch.Tensor,
    mount_height_m: torch.Tensor,
    valid: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Step 8: fog = valid ∧ v_i > v_h; k = 2(v_i − v_h)/λ (1/m); d_vis = 3λ / (2(v_i − v_h)) (m).

    Without fog k = 0 and d_vis = +∞ (no limit found), never a NaN.

    Returns:
        fog () bool, k () float32, d_vis () float32.
    """
    gap = v_i - v_h
    fog = (gap > 0) & (valid > 0.5)
    on = fog.to(v_i.dtype)
    lam = lambda_from_horizon(v_h, focal_px, cy, mount_height_m)
    k = 2.0 * gap * on / lam.clamp_min(EPS)
    # The guarded quotient is only kept where there is fog (the where takes +∞ elsewhere).
    d_vis = torch.where(fog, 1.5 * lam / (gap * on + (1.0 - on)), torch.full_like(gap, math.inf))
    return fog, k, d_vis
