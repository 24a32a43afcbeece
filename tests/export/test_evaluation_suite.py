"""The randomised suite: seeded drawing and rendering, the scores, and a fixed-seed slice of the suite
as a regression test of the estimator's errors (the full suite is `fogsight eval visibility --suite`)."""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest

from fogsight.export.evaluation.suite import (
    cityscapes_scene,
    distance_bin,
    plot_errors,
    run_drive,
    suite_targets,
    summarise,
)
from fogsight.mobile_stub.scenes import SIZES, SceneDrive, draw_drive

from ..conftest import SHARED


def test_a_drive_depends_only_on_its_seed_and_index():
    first = draw_drive(0, 7)
    for other in range(3):  # drawing other drives in between changes nothing
        draw_drive(0, other)
    assert draw_drive(0, 7) == first
    assert draw_drive(1, 7) != first and draw_drive(0, 8) != first
    a, b = SceneDrive(first, 4), SceneDrive(draw_drive(0, 7), 4)
    frame = a.render(2)[0]
    assert frame.shape == (first.height, first.width, 3) and frame.dtype == np.uint8
    assert np.array_equal(frame, b.render(2)[0])


def test_the_draws_span_the_cameras_roads_and_fogs_of_the_issue():
    drives = [draw_drive(3, i) for i in range(150)]
    assert {(d.width, d.height) for d in drives} == set(SIZES)
    for d in drives:
        assert 0.6 <= d.focal_px / d.width <= 1.6
        assert (
            abs(d.cx - (d.width - 1) / 2) <= 0.03 * d.width
            and abs(d.cy - (d.height - 1) / 2) <= 0.03 * d.height
        )
        assert 1.1 <= d.mount_height_m <= 2.6 and -2 <= d.pitch_deg <= 6 and abs(d.roll_deg) <= 1.5
        assert 60 <= d.jpeg <= 95
        assert (d.k < 0.0015) if d.clear else (0.01 - 1e-12 <= d.k <= 0.15 + 1e-12)
    clear = sum(d.clear for d in drives)
    assert 5 <= clear <= 40  # about 15 %
    assert any(d.vehicle_m is not None for d in drives) and any(d.oncoming for d in drives)
    assert {d.centre_line for d in drives} >= {"solid", "dashed", "double", "none"}
    assert any(d.wet for d in drives) and any(math.isfinite(d.crack_every_m) for d in drives)
    assert len({d.camera_class for d in drives}) >= 9


def test_bins_are_nearest_in_log_distance():
    assert distance_bin(20.0) == 30.0 and distance_bin(38.0) == 30.0 and distance_bin(40.0) == 50.0
    assert distance_bin(130.0) == 150.0 and distance_bin(260.0) == 300.0 and distance_bin(math.inf) is None


def _drive(
    true_m, error, frames=10, estimate=10, bound_honest=0, unsafe=0, clear=False, fog_class=0, range_holds=0
):
    return {
        "clear": clear,
        "true_m": None if clear else true_m,
        "bin_m": None if clear else distance_bin(true_m),
        "camera_class": "640px-normal",
        "separation_px": 10.0,
        "relative_error": error,
        "frames": frames,
        "estimate": estimate,
        "range_holds": range_holds,
        "bound_honest": bound_honest,
        "unsafe": unsafe,
        "no_fog": frames - fog_class if clear else 0,
        "fog_class": fog_class,
    }


def test_the_scores_of_hand_made_drives():
    drives = [
        _drive(50.0, -0.02, range_holds=10),
        _drive(52.0, 0.10, unsafe=2, range_holds=5),
        _drive(48.0, None, estimate=0, bound_honest=4),
        _drive(math.inf, None, clear=True, fog_class=1, estimate=0),
    ]
    s = summarise(drives)
    b = s["bins"]["50"]
    assert b["drives"] == 3 and b["with_estimate"] == 2
    assert b["median_abs_error"] == pytest.approx(0.06) and b["p90_abs_error"] == pytest.approx(0.092)
    assert b["unsafe"] == pytest.approx(2 / 30) and b["coverage"] == pytest.approx(24 / 30)
    assert b["range_holds"] == pytest.approx(15 / 20)  # of the frames with an estimate
    assert s["clear"] == {"drives": 1, "no_fog": 0.9, "false_alarm": 0.1}
    verdicts = {target: met for target, met, _ in suite_targets(s)}
    assert verdicts["50 m: median |e| <= 5 %, p90 <= 15 %"] is False
    assert verdicts["30 m: median |e| <= 5 %, p90 <= 15 %"] is None  # no drive there


def test_the_error_plot_is_written(tmp_path):
    pytest.importorskip("matplotlib")
    drives = [_drive(50.0, -0.02), _drive(120.0, None, estimate=0), _drive(math.inf, None, clear=True)]
    path = tmp_path / "errors.png"
    plot_errors(drives, path)
    image = cv2.imread(str(path))
    assert image is not None and image.shape[0] > 300 and image.shape[1] > 600


# A fixed slice of suite 0 (512×383 drives, 24 frames, scored after 16): the errors the estimator
# makes today. Deterministic; a change to the estimator moves them, and this test says by how much.
SLICE = [  # (index, true visibility m, relative error of the settled estimate)
    (16, 32.727, 0.0309),  # a vehicle ahead at 70 m (−16.7 % before the fit on luminance, −2.8 % before
    # the vignetting measured from the sky was undone)
    (93, 23.392, -0.0476),  # (−14.1 % before the fit on luminance, −7.0 % before the hold's median step,
    # −9.1 % before the vignetting was undone)
]
# Two 640×480 drives of 30 frames, scored after 16, whose advisory the onset's confirmation used to
# hold from the drive's first frames: drive 4 at a 46 m estimate (+27 %) on 13 of its 14 settled frames
# while the tracker read 24–31 m, drive 39 at "no fog" (a bound of 477 m) on all 14 while it read
# 121–140 m. The hold now steps down to the median of the last 0.5 s once more than half of it ranks
# below (README "Visibility on roads it was not tuned on").
HELD = [  # (index, true visibility m, relative error, unsafe settled frames)
    (4, 36.248, -0.296, 0),
    (39, 164.649, -0.254, 0),  # −24.2 % before the vignetting was undone, −21.6 % before the band's windows
]
# Two drives of the 300-drive suite that the fit's residual limit and the tracker's window decided
# wrongly before the window's vote and the fits without an error minimum (README "Visibility on roads
# it was not tuned on"): clear drive 272 (1280×720, a clipped sky, a strong S-curve) read "low fog,
# 520 m" on 11 of its 14 settled frames from sky-step fits 3.3 px below the horizon; fog drive 69
# (250 m) read "no fog, at least 590 m" on all 14, its fits of 6–7 % residual rejected.
CLEAR_SKY_FIT, MISSED_FOG = 272, (69, 249.504, -0.004)
# A clear drive (960×540, a haze of 3.3 km) whose road crests 383 m ahead: the sky shows down to 11 px
# below the horizon, and the far ground under it fitted Koschmieder's curve 5.5–7.7 px below the
# horizon ("low fog", 430–590 m) on most frames. Until the vanishing point came from pairs of lines
# leaning opposite ways, a wrong vanishing point 92 px low (frame 1) set the tracked horizon and hid
# that. The censored test (the fit must reach white on the clipped rows below the horizon) rejects
# the settled frames' fits; 7 of frames 2–15 keep theirs, whose rows lie above the tracked horizon
# that frame 7's vanishing point (15 px low) sets until frame 25 (README).
CREST = 5
# A clear drive on which the estimator used to find a consistent ~205 m "fog" (a road meeting the sky
# in a step): its fits on luminance put the inflection point ~2.3 px below the horizon, under what the
# camera resolves, which is "no fog" with the bound on every settled frame.
CLEAR_DRIVE = 42


def test_a_fixed_slice_of_the_suite(visibility_model):
    for index, true_m, error in SLICE:
        d = run_drive(0, index, visibility_model, frames=24, settle=16)
        assert d["width"] == 512 and d["true_m"] == pytest.approx(true_m, abs=1e-3)
        assert d["relative_error"] == pytest.approx(error, abs=0.01), index
        assert d["unsafe"] == 0 and d["estimate"] == d["frames"] == 8  # every settled frame estimated
        if index == SLICE[0][0]:  # a drive given as its spec is scored as that drive
            assert run_drive(0, index, visibility_model, 24, 16, spec=draw_drive(0, index, 24)) == d
            brighter = dataclasses.replace(draw_drive(0, index, 24), exposure=0.8)
            assert run_drive(0, index, visibility_model, 24, 16, spec=brighter) != d
    clear = run_drive(0, CLEAR_DRIVE, visibility_model, frames=24, settle=16)
    assert clear["clear"] and clear["unsafe"] == 0
    assert clear["fog_class"] == 0 and clear["no_fog"] == 8 and clear["estimate_m"] is None


def test_the_onset_no_longer_holds_the_first_frames_figure(visibility_model):
    for index, true_m, error, unsafe in HELD:
        d = run_drive(0, index, visibility_model)
        assert d["width"] == 640 and d["true_m"] == pytest.approx(true_m, abs=1e-3)
        assert d["estimate"] == d["frames"] == 14, index  # an estimate on every settled frame
        assert d["unsafe"] == unsafe and d["relative_error"] == pytest.approx(error, abs=0.01), index


def test_a_clear_sky_over_a_crest_is_no_fog(visibility_model):
    clear = run_drive(0, CREST, visibility_model)
    assert clear["clear"] and clear["width"] == 960
    assert clear["fog_class"] == 0 and clear["no_fog"] == clear["frames"] == 14


def test_a_sky_step_is_no_fog_and_a_fog_of_weaker_fits_is_measured(visibility_model):
    clear = run_drive(0, CLEAR_SKY_FIT, visibility_model)
    assert clear["clear"] and clear["width"] == 1280
    assert clear["fog_class"] == 0 and clear["no_fog"] == clear["frames"] == 14
    index, true_m, error = MISSED_FOG
    fog = run_drive(0, index, visibility_model)
    assert fog["true_m"] == pytest.approx(true_m, abs=1e-3) and fog["no_fog"] == 0 and fog["unsafe"] == 0
    assert fog["estimate"] == fog["frames"] == 14 and fog["relative_error"] == pytest.approx(error, abs=0.01)


def test_the_cityscapes_street_is_cut_to_its_measured_depth():
    folder = SHARED / "data" / "cityscapes"
    if not folder.is_dir():
        pytest.skip(f"the Cityscapes street needs {folder} (the development data), absent here")
    rgb, depth, camera = cityscapes_scene(folder)
    raw = cv2.imread(str(next(folder.glob("*_disparity.png"))), cv2.IMREAD_UNCHANGED)
    assert rgb.shape == (*depth.shape, 3) == (camera.height, camera.width, 3)
    assert camera.height == round(raw.shape[0] * 0.78)  # the hood's rows cut off
    # The stereo's margins (no disparity on any row) are cut; the principal point moves with them.
    first = int(np.flatnonzero((raw[: camera.height] > 1).any(axis=0))[0])
    assert first > 0 and camera.width < raw.shape[1] and camera.cx == pytest.approx(1096.98 - first)
    assert ((raw[: camera.height, first : first + camera.width] > 1).any(axis=0)).all()
    # No pixel below the horizon without a disparity lies beyond the road plane (a disparity of 0
    # is no match, not an infinite depth); above it such a pixel is the sky.
    rows = np.arange(camera.height)[:, None]
    below = np.broadcast_to(rows > camera.horizon_row() + 0.5, depth.shape)
    unmeasured = raw[: camera.height, first : first + camera.width] <= 1
    plane = camera.lam() / np.maximum(rows - camera.horizon_row(), 1e-3)
    np.testing.assert_allclose(
        depth[unmeasured & below], np.broadcast_to(plane, depth.shape)[unmeasured & below], rtol=1e-4
    )
    assert np.isinf(depth[unmeasured & ~below]).all() and np.isfinite(depth[below]).all()
