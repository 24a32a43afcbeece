"""The camera model: camera.toml round trip and errors, flat-world geometry, visibility from inflection."""

import dataclasses
import math

import numpy as np
import pytest

from fogsight.runtime.camera import DEFAULT_CAMERA, Camera, load_camera, save_camera
from fogsight.runtime.errors import FogsightError

GOOD = """\
[camera]
width = 640
height = 480
focal_px = 760.0        # alpha = focal length / vertical pixel size, in pixels
cx = 320.0
cy = 240.0              # principal point (u0, v0)
mount_height_m = 1.35   # H
pitch_deg = 4.0         # theta, positive looking down; used until a horizon is found
"""


def write(tmp_path, text):
    path = tmp_path / "camera.toml"
    path.write_text(text)
    return path


def replace_line(key, line):
    return "\n".join(line if row.split("=")[0].strip() == key else row for row in GOOD.splitlines()) + "\n"


def test_the_documented_file_is_the_default_camera(tmp_path):
    assert load_camera(write(tmp_path, GOOD)) == DEFAULT_CAMERA
    assert DEFAULT_CAMERA == Camera(640, 480, 760.0, 320.0, 240.0, 1.35, 4.0)


def test_to_toml_and_save_round_trip(tmp_path):
    cam = Camera(1280, 720, 1000.5, 641.25, 355.0, 1.2, -1.5)
    assert load_camera(save_camera(cam, tmp_path / "c.toml")) == cam
    text = DEFAULT_CAMERA.to_toml()
    assert text.startswith("[camera]\n") and "focal_px = 760.0" in text and "# theta" in text


def test_integers_are_accepted_for_real_keys(tmp_path):
    cam = load_camera(write(tmp_path, replace_line("focal_px", "focal_px = 760")))
    assert cam.focal_px == 760.0 and isinstance(cam.focal_px, float)


def test_camera_is_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        DEFAULT_CAMERA.pitch_deg = 1.0


def one_line_error(path, *needles):
    with pytest.raises(FogsightError) as info:
        load_camera(path)
    message = str(info.value)
    assert "\n" not in message
    for needle in needles:
        assert needle in message, message
    return message


def test_missing_file_and_folder(tmp_path):
    one_line_error(tmp_path / "nope.toml", "not found")
    one_line_error(tmp_path, "folder")


def test_bad_toml(tmp_path):
    one_line_error(write(tmp_path, "[camera\nwidth = 640\n"), "not valid TOML")


def test_no_camera_table(tmp_path):
    one_line_error(write(tmp_path, "[lens]\nwidth = 640\n"), "[camera]")


@pytest.mark.parametrize("key", ["width", "height", "focal_px", "cx", "cy", "mount_height_m", "pitch_deg"])
def test_every_key_is_required(tmp_path, key):
    text = "\n".join(row for row in GOOD.splitlines() if row.split("=")[0].strip() != key) + "\n"
    one_line_error(write(tmp_path, text), "missing", key)


def test_unknown_key(tmp_path):
    one_line_error(write(tmp_path, GOOD + "focal = 700.0\n"), "unknown", "focal")


@pytest.mark.parametrize(
    ("key", "line"),
    [
        ("width", "width = 640.0"),
        ("height", 'height = "480"'),
        ("width", "width = true"),
        ("focal_px", 'focal_px = "760"'),
        ("pitch_deg", "pitch_deg = [4.0]"),
        ("mount_height_m", "mount_height_m = false"),
    ],
)
def test_wrong_types(tmp_path, key, line):
    one_line_error(write(tmp_path, replace_line(key, line)), key)


@pytest.mark.parametrize(
    ("key", "line"),
    [
        ("width", "width = 0"),
        ("height", "height = -480"),
        ("focal_px", "focal_px = 0.0"),
        ("focal_px", "focal_px = -760.0"),
        ("focal_px", "focal_px = nan"),
        ("cx", "cx = 700.0"),
        ("cy", "cy = -1.0"),
        ("mount_height_m", "mount_height_m = 0.0"),
        ("mount_height_m", "mount_height_m = -1.35"),
        ("mount_height_m", "mount_height_m = 50.0"),
        ("pitch_deg", "pitch_deg = 31.0"),
        ("pitch_deg", "pitch_deg = -45"),
        ("pitch_deg", "pitch_deg = inf"),
    ],
)
def test_absurd_values(tmp_path, key, line):
    one_line_error(write(tmp_path, replace_line(key, line)), key)


def test_direct_construction_is_checked_too():
    with pytest.raises(FogsightError, match="focal_px"):
        Camera(640, 480, -1.0, 320.0, 240.0, 1.35, 4.0)


# -- geometry ---------------------------------------------------------------------------------------


def test_horizon_lambda_and_pitch_from_horizon():
    cam = DEFAULT_CAMERA
    theta = math.radians(4.0)
    assert cam.horizon_row() == pytest.approx(240.0 - 760.0 * math.tan(theta))
    assert cam.lam() == pytest.approx(760.0 * 1.35 / math.cos(theta))
    assert cam.pitch_from_horizon(cam.horizon_row()) == pytest.approx(theta)
    other = math.radians(-2.5)
    assert cam.pitch_from_horizon(cam.horizon_row(other)) == pytest.approx(other)
    assert cam.lam(0.0) == pytest.approx(760.0 * 1.35)


def test_distance_is_the_inverse_of_row_of_distance_and_inf_above_the_horizon():
    cam = DEFAULT_CAMERA
    v_h = cam.horizon_row() + 0.7  # a horizon found in the image, not the mounting one
    for d in (3.5, 10.0, 55.0, 400.0):
        assert cam.distance(cam.row_of_distance(d, v_h), v_h) == pytest.approx(d)
    assert cam.distance(v_h - 3, v_h) == math.inf
    assert cam.distance(v_h, v_h) == math.inf
    rows = np.array([v_h - 1, v_h + 10, v_h + 100])
    d = cam.distance(rows, v_h)
    assert d.shape == (3,) and d[0] == np.inf
    lam = cam.lam(cam.pitch_from_horizon(v_h))
    assert d[1:] == pytest.approx([lam / 10, lam / 100])
    assert isinstance(cam.distance(300.0), float)


def test_distance_is_the_depth_of_a_road_point_seen_through_the_pinhole():
    """Project road points with an explicit rotation; the row's model distance is the point's depth."""
    cam = Camera(800, 600, 900.0, 410.0, 290.0, 1.6, 3.0)
    theta = math.radians(cam.pitch_deg)
    for forward in (5.0, 12.0, 60.0, 250.0):
        down = cam.mount_height_m  # the road is H below the camera
        z = forward * math.cos(theta) + down * math.sin(theta)  # depth along the optical axis
        y = down * math.cos(theta) - forward * math.sin(theta)
        v = cam.cy + cam.focal_px * y / z
        assert cam.distance(v) == pytest.approx(z, rel=1e-12)


def test_visibility_from_inflection():
    cam = DEFAULT_CAMERA
    v_h = cam.horizon_row()
    for k in (0.01, 0.03, 0.1):
        v_i = v_h + k * cam.lam() / 2
        vis = cam.visibility_from_inflection(v_i, v_h)
        assert vis.k == pytest.approx(k)
        assert vis.visibility_m == pytest.approx(3 / k)
        _, d_vis = vis
        assert d_vis == pytest.approx(3 * cam.lam() / (2 * (v_i - v_h)))
    with pytest.raises(ValueError, match="below the horizon"):
        cam.visibility_from_inflection(v_h - 1, v_h)
    with pytest.raises(ValueError):
        cam.visibility_from_inflection(float("nan"), v_h)
