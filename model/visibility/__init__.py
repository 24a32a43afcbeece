"""Daytime fog detection and meteorological visibility from one frame (Negru & Nedevschi 2014, after
Hautière et al. 2006): the per-frame graph, one module per stage.

Pure tensor functions, export-safe by construction (no unfold, no linalg.solve, no Python branch on a
tensor's value; sizes are Python ints, tunable thresholds are tensors; every log, sqrt and division is
guarded). A frame without lines, without a road band or without an inflection point gives finite
outputs and a cleared flag, never an exception or a NaN.

Conventions are those of `fogsight.runtime.camera`: rows v grow downwards and are indexed at pixel
centres, α is the focal length in pixels, (u0, v0) the principal point, θ the pitch (positive looking
down), H the mount height. On a flat road a row v > v_h images the road at d(v) = λ / (v − v_h),
λ = αH / cos θ, and Koschmieder's law

    I(d) = R·e^(−kd) + A∞·(1 − e^(−kd))                                                   (K)

puts the inflection point of I(v) at v_i = v_h + kλ/2, so k = 2(v_i − v_h)/λ and d_vis = 3/k (the laws
themselves: `fogsight.runtime.physics`).

The steps, by module:
1. `edges.frame_grey`: BT.601 grey levels of the uint8 RGB frame;
2. `edges.canny_deriche`: Deriche's smoothing and derivative filters as truncated FIR kernels
   (depthwise convolutions over row bands), non-maximum suppression, double threshold, hysteresis as a
   bounded number of constrained dilations;
3. `hough.hough_accumulator`, `hough.hough_lines`, `hough.refine_lines`: a (θ, ρ) accumulator over the
   edge pixels of the lower half, its m highest peaks, each refined by a total least squares fit;
4. `vanishing.vanishing_point`: all pairs of the m lines, consensus within r pixels, centroid of the
   best set (its row is the horizon v_h, searched within a few degrees of pitch of the calibrated one);
5. `region.growth_conditions`: where the road region grown upward from a seed at the bottom may go
   (the graph only needs its band, which is the band of the conditions: no growing);
6. `region.widest_band`: the widest vertical band crossing the region from bottom to top; when none
   enters the sky, the band of the region with short vertical gaps bridged (`region.bridge_markings`:
   transverse road markings), whose marking rows stay out of the fits (`koschmieder.marking_rows`);
7. `koschmieder.band_profile`, `koschmieder.monotone_profile`, `koschmieder.inflection`: the band's
   per-row median (the lens's vignetting undone, measured from the sky: `vignetting.sky_vignetting`,
   `vignetting.vignetting_gain`), smoothed monotone (an output, `profile`, for the display), the maxima of its
   derivative, a Koschmieder fit (to the medians) per maximum, the best fit's row v_i; of a wide band
   the columns around the centres of its thirds each (`Hyper.band_windows`), the fit of least
   residual giving v_i (a vehicle over part of the band);
8. `koschmieder.visibility_from_rows`: fog flag, k and d_vis with θ taken from the horizon row.
`graph` assembles them (`estimate_visibility`, `Hyper`, `VisibilityResult`); `guards` holds the
guards every stage shares. The names are re-exported here: `from fogsight.model.visibility import X`.
"""

from __future__ import annotations

from .edges import (
    Edges,
    canny_deriche,
    deriche_gradient,
    deriche_kernels,
    deriche_radius,
    frame_grey,
    hysteresis,
    non_maximum_suppression,
)
from .graph import (
    Hyper,
    VisibilityResult,
    estimate_visibility,
)
from .guards import (
    BIG,
    EPS,
)
from .hough import (
    EdgePixels,
    Lines,
    edge_pixels,
    hough_accumulator,
    hough_lines,
    refine_lines,
    silent_normals,
)
from .koschmieder import (
    FitRows,
    Inflection,
    band_profile,
    fit_rows,
    inflection,
    koschmieder_fit,
    lambda_from_horizon,
    linear_levels,
    marking_rows,
    monotone_profile,
    running_max_down,
    smooth_rows,
    visibility_from_rows,
)
from .region import (
    Band,
    blocking_edges,
    bridge_markings,
    growth_conditions,
    widest_band,
)
from .vanishing import (
    VanishingPoint,
    vanishing_point,
)
from .vignetting import (
    sky_vignetting,
    vignetting_gain,
)

__all__ = [
    "BIG",
    "EPS",
    "Band",
    "EdgePixels",
    "Edges",
    "FitRows",
    "Hyper",
    "Inflection",
    "Lines",
    "VanishingPoint",
    "VisibilityResult",
    "band_profile",
    "blocking_edges",
    "bridge_markings",
    "canny_deriche",
    "deriche_gradient",
    "deriche_kernels",
    "deriche_radius",
    "edge_pixels",
    "estimate_visibility",
    "fit_rows",
    "frame_grey",
    "growth_conditions",
    "hough_accumulator",
    "hough_lines",
    "hysteresis",
    "inflection",
    "koschmieder_fit",
    "lambda_from_horizon",
    "linear_levels",
    "marking_rows",
    "monotone_profile",
    "non_maximum_suppression",
    "refine_lines",
    "running_max_down",
    "silent_normals",
    "sky_vignetting",
    "smooth_rows",
    "vanishing_point",
    "vignetting_gain",
    "visibility_from_rows",
    "widest_band",
]
