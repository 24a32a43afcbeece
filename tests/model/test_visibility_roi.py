"""The visibility graph's region of interest: what it crops, and that the crop changes none of the
estimates that only read the lower half or the seed window."""

from __future__ import annotations

import math

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from fogsight.export.bench.kit import bench_camera  # noqa: E402
from fogsight.mobile_stub.synth import SynthDrive  # noqa: E402
from fogsight.model import visibility as V  # noqa: E402
from fogsight.model.visibility.roi import region_of_interest, split_edges  # noqa: E402
from fogsight.runtime.camera import DEFAULT_CAMERA  # noqa: E402


def camera_tensors(camera=DEFAULT_CAMERA) -> list[torch.Tensor]:
    keys = ("focal_px", "cx", "cy", "mount_height_m", "pitch_deg")
    return [torch.tensor(float(getattr(camera, key))) for key in keys]


def test_the_crop_row_is_the_horizon_search_range_less_the_margin_and_never_below_half_the_frame():
    cam = DEFAULT_CAMERA
    calibrated = torch.tensor(cam.horizon_row())
    reach = cam.focal_px * math.tan(math.radians(5.0))
    roi = region_of_interest(480, 640, calibrated, reach, 16, 12, torch.tensor(320.0), torch.tensor(64.0))
    assert roi.first_row == math.floor(cam.horizon_row() - reach - 16)
    assert (roi.first_column, roi.columns) == (256, 129)  # |u − 320| ≤ 64
    # A horizon low in the frame: the lower half stays whole (the Hough vote reads it).
    low = region_of_interest(
        480, 640, torch.tensor(400.0), 10.0, 16, 12, torch.tensor(5.0), torch.tensor(64.0)
    )
    assert low.first_row == 240 - 16
    assert (low.first_column, low.columns) == (0, 70)  # clipped at the frame's left side
    # A tiny frame keeps at least min_rows rows; an empty window keeps one column.
    tiny = region_of_interest(20, 20, torch.tensor(19.0), 0.0, 0, 12, torch.tensor(-50.0), torch.tensor(3.0))
    assert tiny.first_row == 8 and (tiny.first_column, tiny.columns) == (0, 1)


@pytest.mark.parametrize("k", [0.0, 0.03])
def test_the_crop_leaves_the_horizon_and_the_band_columns_of_the_full_frame(k):
    frame = torch.from_numpy(SynthDrive(DEFAULT_CAMERA, k, 1, vehicle_m=40.0).render(0)[0])
    cropped = V.estimate_visibility(frame, *camera_tensors())
    full = V.estimate_visibility(frame, *camera_tensors(), hyper=V.Hyper(crop_margin=10_000))
    for name in ("v_h", "vp_score", "vanishing_point", "band"):
        assert torch.equal(getattr(cropped, name), getattr(full, name)), name
    first_row = math.floor(
        DEFAULT_CAMERA.horizon_row() - DEFAULT_CAMERA.focal_px * math.tan(math.radians(5)) - 16
    )
    profile = cropped.profile.numpy()
    assert profile.shape == (DEFAULT_CAMERA.height,)
    assert np.all(profile[:first_row] == -1.0)
    assert int(cropped.band_top) >= first_row
    if k > 0:
        # In fog the band reaches the crop's top; the fit keeps its rows below: v_i within 0.05 px.
        assert bool(cropped.fog) and bool(full.fog)
        assert int(cropped.band_top) == first_row
        assert abs(float(cropped.v_i) - float(full.v_i)) < 0.05


@pytest.mark.parametrize(("width", "height", "k"), [(640, 480, 0.0), (640, 480, 0.03), (160, 120, 0.09)])
def test_the_split_parts_hold_the_whole_crops_grey_levels_and_edges_where_they_are_read(width, height, k):
    camera = bench_camera(width, height)
    frame = torch.from_numpy(SynthDrive(camera, k, 1, vehicle_m=40.0).render(0)[0])
    h = V.Hyper()
    focal, cx, cy, _, pitch = camera_tensors(camera)
    calibrated = cy - focal * torch.tan(pitch * (math.pi / 180.0))
    reach = float(focal) * math.tan(math.radians(h.vp_pitch_range_deg))
    window = (cx, torch.tensor(0.1 * width))
    roi = region_of_interest(
        height, width, calibrated, reach, h.crop_margin, h.min_side(), *window, h.edge_margin()
    )
    assert roi.strip_columns < width and roi.lower_row == height // 2 - h.edge_margin()

    def edges_of(grey):
        return V.canny_deriche(grey, h.deriche_alpha, torch.tensor(2.0), torch.tensor(5.0), 4)

    def blocking_of(edges):
        return V.blocking_edges(edges, torch.tensor(h.step_tolerance))

    parts = split_edges(frame, roi, height, h.edge_margin(), edges_of, blocking_of)
    grey = V.frame_grey(frame[roi.first_row :])
    whole = edges_of(grey)
    first, last = roi.first_column, roi.first_column + roi.columns
    assert torch.equal(parts.seed_grey, grey[:, first:last])
    assert torch.equal(parts.seed_blocking, blocking_of(whole)[:, first:last])
    assert bool(parts.seed_blocking.any())
    skipped = roi.lower_row - roi.first_row
    # The Hough vote's rows, from H/2 down, on the full width.
    below = height // 2 - roi.lower_row
    for name, lower, full in zip(V.Edges._fields, parts.lower, whole, strict=True):
        assert torch.equal(lower[below:], full[skipped + below :]), name
