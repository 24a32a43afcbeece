"""Fog classes, safe speed (Negru & Nedevschi 2014, Table 2) and the camera's resolvable visibility."""

import math

import pytest

from fogsight.runtime.advisory import (
    DRY_ASPHALT,
    MIN_SEPARATION_PX,
    WET_ASPHALT,
    Advisory,
    FogCategory,
    advise,
    braking_distance_m,
    braking_time_s,
    fog_category,
    resolvable_visibility_m,
    safe_speed_ms,
)
from fogsight.runtime.camera import DEFAULT_CAMERA

# d_vis (m) -> speed (m/s), speed (km/h), braking distance (m), as printed in Table 2 (f = 0.35, R_t = 5 s).
TABLE_2 = [
    (20, 3.61, 13, 1.90),
    (50, 8.09, 29, 9.54),
    (100, 14.15, 51, 29.21),
    (150, 19.22, 69, 53.87),
    (200, 23.66, 85, 81.65),
    (300, 31.34, 113, 143.25),
]


def printed(value):
    """The table prints m/s and m truncated (not rounded) to two decimals, e.g. 3.618 -> 3.61."""
    return math.floor(value * 100 + 1e-9) / 100


@pytest.mark.parametrize(("d_vis", "speed", "kmh", "braking"), TABLE_2)
def test_table_2(d_vis, speed, kmh, braking):
    v = safe_speed_ms(d_vis)
    assert printed(v) == pytest.approx(speed, abs=1e-9)
    assert round(v * 3.6) == kmh
    assert printed(braking_distance_m(v)) == pytest.approx(braking, abs=1e-9)
    # and the speed really stops the car within d_vis: reaction distance + braking distance
    assert v * 5.0 + braking_distance_m(v) == pytest.approx(d_vis)
    a = advise(d_vis)
    assert a.speed_ms == pytest.approx(v) and round(a.speed_kmh) == kmh
    assert a.braking_distance_m == pytest.approx(braking_distance_m(v))
    # Constant deceleration from v to 0 covers v × t / 2.
    assert a.braking_time_s * v / 2 == pytest.approx(a.braking_distance_m)


def test_defaults_and_dry_asphalt():
    assert (WET_ASPHALT, DRY_ASPHALT) == (0.35, 0.7)
    wet, dry = safe_speed_ms(100), safe_speed_ms(100, friction="dry")
    assert dry > wet
    assert dry == pytest.approx(safe_speed_ms(100, friction=0.7))
    assert dry * 5 + braking_distance_m(dry, "dry") == pytest.approx(100)  # it stops within 100 m
    assert braking_distance_m(10.0, "dry") == pytest.approx(braking_distance_m(10.0) / 2)  # twice the grip
    assert braking_time_s(10.0, "dry") * 10.0 / 2 == pytest.approx(braking_distance_m(10.0, "dry"))
    assert advise(100, friction="dry").friction == 0.7
    assert safe_speed_ms(0) == 0.0
    assert braking_distance_m(safe_speed_ms(50, reaction_s=0)) == pytest.approx(50)  # braking only


@pytest.mark.parametrize(
    ("visibility", "category"),
    [
        (math.inf, "none"),
        (1000, "none"),
        (999.9, "low"),
        (300, "low"),
        (299, "moderate"),
        (100, "moderate"),
        (99.9, "dense"),
        (50, "dense"),
        (49.9, "very_dense"),
        (0, "very_dense"),
    ],
)
def test_fog_classes(visibility, category):
    assert fog_category(visibility) == category
    assert fog_category(visibility) is FogCategory(category)


@pytest.mark.parametrize("bad", [-1.0, float("nan"), "far", None])
def test_bad_distances(bad):
    with pytest.raises(ValueError):
        safe_speed_ms(bad)
    with pytest.raises(ValueError):
        fog_category(bad)


@pytest.mark.parametrize("friction", [0, -0.35, float("nan"), "icy"])
def test_bad_friction(friction):
    with pytest.raises(ValueError, match="friction"):
        safe_speed_ms(100, friction=friction)
    with pytest.raises(ValueError, match="friction"):
        advise(100, friction=friction)


def test_bad_reaction_time_and_speed():
    with pytest.raises(ValueError, match="reaction"):
        safe_speed_ms(100, reaction_s=-1)
    with pytest.raises(ValueError, match="speed"):
        braking_distance_m(-3.0)


def test_resolvable_visibility():
    cam = DEFAULT_CAMERA
    v_h = cam.horizon_row()
    limit = resolvable_visibility_m(cam, v_h)
    assert MIN_SEPARATION_PX == 4.0
    assert limit == pytest.approx(3 * cam.lam() / (2 * 4))
    assert 380 < limit < 390  # ~386 m for the default camera
    # it is the visibility the camera reports for an inflection 4 px below the horizon
    assert cam.visibility_from_inflection(v_h + 4, v_h).visibility_m == pytest.approx(limit)
    assert resolvable_visibility_m(cam, v_h, min_separation_px=1) == pytest.approx(4 * limit)
    with pytest.raises(ValueError):
        resolvable_visibility_m(cam, v_h, min_separation_px=0)
    with pytest.raises(ValueError):
        resolvable_visibility_m(cam, float("nan"))


def test_advise_beyond_the_resolvable_distance_gives_a_lower_bound_and_no_limit():
    limit = resolvable_visibility_m(DEFAULT_CAMERA, DEFAULT_CAMERA.horizon_row())
    for visibility in (limit, 800.0, math.inf, None):
        a = advise(visibility, resolvable_m=limit)
        assert a.visibility_m is None and a.visibility_at_least_m == limit
        assert a.speed_ms is None and a.speed_kmh is None and not a.limited
        assert a.braking_distance_m is None and a.braking_time_s is None
        # Detected fog beyond ~386 m, or none detected (None, inf): "no fog" with the bound.
        assert a.category == "none"
    a = advise(120.0, resolvable_m=limit)
    assert a.visibility_m == 120.0 and a.visibility_at_least_m is None and a.limited
    assert a.category == "moderate"


def test_advise_no_fog_has_no_speed_limit():
    for visibility in (1500.0, math.inf, None):
        a = advise(visibility)
        assert a.category == FogCategory.NONE and a.speed_ms is None and not a.limited


def test_advisory_is_typed_si():
    a = advise(50.0)
    assert isinstance(a, Advisory)
    assert a.category == "dense" and a.visibility_m == 50.0
    assert a.speed_kmh == pytest.approx(a.speed_ms * 3.6)
    assert a.reaction_s == 5.0 and a.friction == 0.35


def test_the_speed_is_the_lower_end_of_the_range():
    a = advise(100.0, low_m=80.0, high_m=130.0)
    assert a.category == "moderate" and a.visibility_m == 100.0  # the class is the estimate's
    assert a.visibility_low_m == 80.0 and a.visibility_high_m == 130.0
    assert a.speed_ms == pytest.approx(safe_speed_ms(80.0, "wet")) and a.speed_ms < advise(100.0).speed_ms
    assert advise(100.0, low_m=80.0, high_m=math.inf).visibility_high_m == math.inf
    with pytest.raises(ValueError):
        advise(100.0, low_m=120.0, high_m=130.0)  # a range that does not hold the estimate
