"""The advisory for a visibility distance: its fog class and the maximum safe speed (Negru & Nedevschi
2014), with the laws of `fogsight.runtime.physics` (stopping within the visible distance, the fog
classes). The defaults are the paper's: ``R_t = 5 s``, ``g = 9.8 m/s²``, ``f = 0.35`` (wet asphalt;
0.7 for dry).

**What the camera can resolve.** The visibility comes from the image row ``v_i`` of the inflection
point: ``d_vis = 3 lambda / (2 (v_i - v_h))``. In light fog ``v_i`` is only a pixel or two below the
horizon, and an error of ``delta`` pixels in ``v_i - v_h`` (horizon and inflection are each found to
about half a pixel) is a relative error of about ``delta / (v_i - v_h)`` in ``d_vis``. We therefore
only report a visibility while the separation is at least ``MIN_SEPARATION_PX = 4`` pixels, i.e. up to
``3 lambda / (2 * 4)`` (about 386 m for the default camera, where a half-pixel error is already 12 %).
The suite's 300 m bin counts as resolved from 4 px too. A road meeting a clear, hazy sky at the
horizon is a step that the lens blur and the encoding widen into a fit up to about 3.5 px deep.
Beyond that the honest statement is "visibility at least that far": ``advise`` then returns
``visibility_at_least_m`` and no fog speed limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .camera import Camera
from .physics import (
    FRICTION,
    REACTION_S,
    FogCategory,
    G,
    braking_distance_m,
    braking_time_s,
    check_positive,
    fog_category,
    friction_coefficient,
    safe_speed_ms,
    visibility_from_separation,
)

__all__ = ["FRICTION", "REACTION_S", "Advisory", "FogCategory", "G", "advise", "fog_category"]

WET_ASPHALT = FRICTION["wet"]
DRY_ASPHALT = FRICTION["dry"]
MIN_SEPARATION_PX = 4.0  # smallest v_i - v_h that is turned into a visibility distance


def resolvable_visibility_m(
    camera: Camera, v_h: float, min_separation_px: float = MIN_SEPARATION_PX
) -> float:
    """The largest visibility the camera resolves: ``d_vis`` at ``v_i - v_h = min_separation_px``.

    That is ``3 lambda / (2 min_separation_px)`` with ``lambda`` from the pitch that puts the horizon at
    ``v_h``. With the default 3 px a half-pixel error in the separation is a ~17 % error in ``d_vis``.
    """
    if not math.isfinite(v_h):
        raise ValueError(f"horizon row must be finite (got {v_h})")
    min_separation_px = check_positive("minimum pixel separation", min_separation_px)
    return float(visibility_from_separation(min_separation_px, camera.lam(camera.pitch_from_horizon(v_h))))


@dataclass(frozen=True)
class Advisory:
    """The fog class and speed advice for one visibility, in SI units.

    ``speed_ms`` (and the braking figures) are ``None`` when there is no fog speed limit: no fog, or
    a visibility beyond what the camera resolves. In the latter case ``visibility_m`` is ``None``,
    ``visibility_at_least_m`` holds the lower bound and ``category`` is "none".
    """

    category: FogCategory
    visibility_m: float | None
    speed_ms: float | None
    braking_distance_m: float | None
    braking_time_s: float | None
    visibility_at_least_m: float | None = None
    friction: float = WET_ASPHALT
    reaction_s: float = REACTION_S
    # The estimate's range (m) when there is one: the speed and braking figures are the lower end's;
    # ``visibility_high_m`` is inf when the range has no upper end.
    visibility_low_m: float | None = None
    visibility_high_m: float | None = None

    @property
    def speed_kmh(self) -> float | None:
        """The speed in km/h, for display only."""
        return None if self.speed_ms is None else self.speed_ms * 3.6

    @property
    def limited(self) -> bool:
        """Whether there is a fog speed limit."""
        return self.speed_ms is not None


def advise(
    visibility_m: float | None,
    *,
    friction: float | str = "wet",
    reaction_s: float = REACTION_S,
    resolvable_m: float | None = None,
    g: float = G,
    measured: bool = True,
    low_m: float | None = None,
    high_m: float | None = None,
) -> Advisory:
    """The fog class and maximum safe speed for ``visibility_m``.

    ``visibility_m`` of ``None`` or ``inf`` means no fog detected (the paper: fog exactly when
    v_i > v_h): class "none" ("no fog"). With ``resolvable_m`` (see ``resolvable_visibility_m``) the
    record still says how far the camera resolves (``visibility_at_least_m = resolvable_m``); a
    detected fog whose visibility is at or beyond it is "no fog" with that lower bound too: "low fog"
    only when an estimate says so (a clear day whose road meets the sky in a step must not read "low
    fog"). Class "none" has no speed limit.

    ``low_m`` and ``high_m`` are the estimate's range (m, ``low_m ≤ visibility_m ≤ high_m``): the
    class is the estimate's, the speed and braking figures are those of ``low_m`` (the driver stops
    within the nearest visibility the measurement allows).

    ``measured=False`` says that nothing was measured (no road band, no inflection point, no frame
    yet): class "unknown" ("no estimate"), without a bound or a speed — never "no fog", which would
    claim a visibility the camera did not see.
    """
    f = friction_coefficient(friction)
    if not measured:
        return Advisory(FogCategory.UNKNOWN, None, None, None, None, None, f, reaction_s)
    if resolvable_m is not None:
        resolvable_m = check_positive("resolvable visibility", resolvable_m)
    if visibility_m is not None:
        fog_category(visibility_m)  # a ValueError for a negative or non-numeric distance
        visibility_m = float(visibility_m)
    beyond = visibility_m is None or math.isinf(visibility_m)
    # No fog detected, or none the camera resolves (an inflection point under MIN_SEPARATION_PX below
    # the horizon, which a clear sky's step also gives): "no fog", and how far the camera sees.
    if resolvable_m is not None and (beyond or visibility_m >= resolvable_m):
        return Advisory(FogCategory.NONE, None, None, None, None, resolvable_m, f, reaction_s)
    if beyond:
        return Advisory(FogCategory.NONE, visibility_m, None, None, None, None, f, reaction_s)
    category = fog_category(visibility_m)
    if low_m is not None and not 0.0 < low_m <= visibility_m <= (math.inf if high_m is None else high_m):
        raise ValueError(f"the range {low_m}..{high_m} m must hold the visibility {visibility_m} m")
    if category is FogCategory.NONE:
        return Advisory(category, visibility_m, None, None, None, None, f, reaction_s, low_m, high_m)
    v = safe_speed_ms(visibility_m if low_m is None else low_m, f, reaction_s, g)
    return Advisory(
        category,
        visibility_m,
        v,
        braking_distance_m(v, f, g),
        braking_time_s(v, f, g),
        None,
        f,
        reaction_s,
        low_m,
        high_m,
    )
