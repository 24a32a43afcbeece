"""The physical laws fogsight rests on, each stated once: the runtime, the renderer, the evaluation and
the advisory import them, and the graphs' torch forms are tested against them.

Plain functions of floats or numpy arrays (every one broadcasts), SI units: metres, seconds, 1/m,
pixels for image rows. Conventions as in `fogsight.runtime.camera`: rows grow downwards, ``alpha`` is
the focal length in pixels, ``theta`` the pitch (positive looking down), ``H`` the mount height.

* Koschmieder's law (Hautière et al. 2006; Negru & Nedevschi 2014): an object of intrinsic luminance
  ``R`` seen through a fog of extinction ``k`` at distance ``d`` has the apparent luminance
  ``I = R·e^(−kd) + A∞·(1 − e^(−kd))``.
* Meteorological visibility (CIE, 5 % contrast threshold): ``d_vis = −ln(0.05)/k ≈ 3/k``; the papers
  and fogsight use ``3/k``.
* The flat world: the horizon row ``v_h = v0 − alpha·tan(theta)``; a road point imaged in row ``v > v_h``
  lies at ``d(v) = lambda/(v − v_h)`` with ``lambda = alpha·H/cos(theta)``.
* The inflection point of ``I(v)`` on that road lies at ``v_i = v_h + k·lambda/2``, so
  ``k = 2(v_i − v_h)/lambda`` and ``d_vis = 3·lambda/(2(v_i − v_h))``.
* Stopping within the visible distance (Negru & Nedevschi 2014): reaction time ``R_t`` at speed ``v``,
  then braking at ``g·f``: ``d_vis = v·R_t + v²/(2gf)``, so
  ``v = −g·f·R_t + sqrt(g²f²R_t² + 2·g·f·d_vis)``; braking distance ``v²/(2gf)``, braking time ``v/(gf)``.
* Fog classes by visibility: none ≥ 1000 m, low 300–1000 m, moderate 100–300 m, dense 50–100 m,
  very dense < 50 m (each class includes its lower bound).
* BT.601 luma ``Y = 0.299 R + 0.587 G + 0.114 B``.
"""

from __future__ import annotations

import math
from enum import StrEnum

import numpy as np

# BT.601 luma weights, in thousandths (exact integers: the graphs compute 1000·Y on integer levels).
BT601_PERMILLE = (299, 587, 114)
BT601 = tuple(w / 1000.0 for w in BT601_PERMILLE)

# The visibility is the distance at which the contrast of a black object falls to 5 %: e^(−k d) = 0.05,
# d = −ln 0.05 / k = 2.996 / k; the papers round −ln 0.05 to 3.
VISIBILITY_FACTOR = 3.0

G = 9.8  # m/s²
REACTION_S = 5.0  # R_t, s
FRICTION = {"wet": 0.35, "dry": 0.7}  # tyre-road friction coefficient f on asphalt


class FogCategory(StrEnum):
    # Nothing measured (no road band, no inflection point, not daylight, not yet): not "no fog".
    # `fog_category` never returns it; the advisory does when it has no evidence either way.
    UNKNOWN = "unknown"
    NONE = "none"
    LOW = "low"
    MODERATE = "moderate"
    DENSE = "dense"
    VERY_DENSE = "very_dense"


# (lower bound of the visibility in m, class), densest last
FOG_CLASS_BOUNDS = (
    (1000.0, FogCategory.NONE),
    (300.0, FogCategory.LOW),
    (100.0, FogCategory.MODERATE),
    (50.0, FogCategory.DENSE),
    (0.0, FogCategory.VERY_DENSE),
)


def luma(rgb):
    """BT.601 luma of (..., 3) RGB values, in their units."""
    rgb = np.asarray(rgb, dtype=np.float64)
    return rgb @ np.asarray(BT601)


def transmittance(k, d):
    """``e^(−k·d)``: the share of an object's luminance that reaches the camera through the fog (in the
    precision of ``d``: a float32 depth map gives float32)."""
    return np.exp(-k * np.asarray(d))


def koschmieder(radiance, airlight, k, d):
    """Koschmieder's law ``I = R·e^(−kd) + A∞·(1 − e^(−kd))``; ``radiance`` and ``airlight`` broadcast
    against ``k·d`` (give them a trailing colour axis and ``d[..., None]`` for colour images)."""
    t = transmittance(k, d)
    return airlight + t * (np.asarray(radiance) - airlight)


def visibility_from_extinction(k):
    """``d_vis = 3/k`` in metres (``inf`` for ``k = 0``)."""
    k = np.asarray(k, dtype=np.float64)
    with np.errstate(divide="ignore"):
        d = np.where(k > 0, VISIBILITY_FACTOR / np.where(k > 0, k, 1.0), np.inf)
    return float(d) if d.ndim == 0 else d


def extinction_from_visibility(d_vis):
    """``k = 3/d_vis`` in 1/m (0 for an infinite visibility)."""
    return VISIBILITY_FACTOR / np.asarray(d_vis, dtype=np.float64)


def lam(focal_px, mount_height_m, pitch_rad):
    """``lambda = alpha·H/cos(theta)`` in pixel·metres."""
    return focal_px * mount_height_m / np.cos(pitch_rad)


def horizon_row(cy, focal_px, pitch_rad):
    """``v_h = v0 − alpha·tan(theta)``, the image row of the horizon."""
    return cy - focal_px * np.tan(pitch_rad)


def pitch_from_horizon(cy, focal_px, v_h):
    """``theta = atan((v0 − v_h)/alpha)`` in radians, the pitch that puts the horizon at row ``v_h``."""
    return np.arctan((cy - v_h) / focal_px)


def road_distance(v, v_h, lam_px_m):
    """Flat-world distance ``d(v) = lambda/(v − v_h)`` in metres of the road imaged in row(s) ``v``;
    rows at or above the horizon see no road: ``inf``."""
    gap = np.asarray(v, dtype=np.float64) - v_h
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.where(gap > 0, lam_px_m / np.where(gap > 0, gap, 1.0), np.inf)
    return float(d) if d.ndim == 0 else d


def road_row(d_m, v_h, lam_px_m):
    """The image row ``v = v_h + lambda/d`` of the road at ``d_m`` metres (inverse of `road_distance`)."""
    return v_h + lam_px_m / np.asarray(d_m, dtype=np.float64)


def extinction_from_inflection(v_i, v_h, lam_px_m):
    """``k = 2(v_i − v_h)/lambda`` in 1/m from the inflection row of the road's luminance curve."""
    return 2.0 * (np.asarray(v_i, dtype=np.float64) - v_h) / lam_px_m


def inflection_row(k, v_h, lam_px_m):
    """``v_i = v_h + k·lambda/2``: where the road's luminance curve inflects in a fog of extinction k."""
    return v_h + np.asarray(k, dtype=np.float64) * lam_px_m / 2.0


def visibility_from_separation(separation_px, lam_px_m):
    """``d_vis = 3·lambda/(2(v_i − v_h))`` in metres from the inflection's separation below the horizon."""
    return VISIBILITY_FACTOR * lam_px_m / (2.0 * np.asarray(separation_px, dtype=np.float64))


def _check_distance(name: str, value: float) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"{name} must be a number of metres (got {value!r})") from None
    value = float(value)
    if math.isnan(value) or value < 0:
        raise ValueError(f"{name} must be a distance >= 0 m (got {value})")
    return value


def check_positive(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be > 0 (got {value})")
    return value


def friction_coefficient(friction: float | str) -> float:
    """``f`` for "wet", "dry" or a coefficient > 0."""
    if isinstance(friction, str):
        try:
            return FRICTION[friction]
        except KeyError:
            raise ValueError(
                f"friction must be a number or one of {sorted(FRICTION)} (got {friction!r})"
            ) from None
    return check_positive("friction coefficient f", friction)


def fog_category(visibility_m: float) -> FogCategory:
    """The fog class of a visibility distance (``inf`` is no fog)."""
    visibility_m = _check_distance("visibility", visibility_m)
    for lower, category in FOG_CLASS_BOUNDS:
        if visibility_m >= lower:
            return category
    raise AssertionError("unreachable")  # pragma: no cover


def safe_speed_ms(
    visibility_m: float, friction: float | str = "wet", reaction_s: float = REACTION_S, g: float = G
) -> float:
    """``v = −g·f·R_t + sqrt(g²f²R_t² + 2·g·f·d_vis)`` in m/s: stop within ``visibility_m``."""
    d = _check_distance("visibility", visibility_m)
    gf = check_positive("g", g) * friction_coefficient(friction)
    reaction_s = float(reaction_s)
    if not (math.isfinite(reaction_s) and reaction_s >= 0):
        raise ValueError(f"reaction time must be >= 0 s (got {reaction_s})")
    if math.isinf(d):
        return math.inf
    a = gf * reaction_s
    # Written as 2 gf d / (a + sqrt(a² + 2 gf d)) to avoid cancellation; algebraically the same.
    return 2.0 * gf * d / (a + math.sqrt(a * a + 2.0 * gf * d)) if d > 0 else 0.0


def braking_distance_m(speed_ms: float, friction: float | str = "wet", g: float = G) -> float:
    """``v²/(2gf)`` in metres."""
    v = _check_distance("speed", speed_ms)
    return v * v / (2.0 * check_positive("g", g) * friction_coefficient(friction))


def braking_time_s(speed_ms: float, friction: float | str = "wet", g: float = G) -> float:
    """``v/(gf)`` in seconds."""
    v = _check_distance("speed", speed_ms)
    return v / (check_positive("g", g) * friction_coefficient(friction))
