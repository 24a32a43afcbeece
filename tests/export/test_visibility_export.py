"""The exported visibility graph: checker, dynamic sizes, metadata, torch / ORT parity on every output."""

from __future__ import annotations

import json
import math

import cv2
import numpy as np
import pytest

torch = pytest.importorskip("torch")
onnx = pytest.importorskip("onnx")

from fogsight.export.exporter import export_visibility  # noqa: E402
from fogsight.mobile_stub.synth import SynthDrive  # noqa: E402
from fogsight.model.visibility_module import Visibility, VisibilityFrame  # noqa: E402
from fogsight.runtime.camera import DEFAULT_CAMERA, Camera  # noqa: E402
from fogsight.runtime.session import open_session  # noqa: E402
from fogsight.runtime.spec import VISIBILITY  # noqa: E402

from ..model.markings import painted_across  # noqa: E402

VISIBILITY_OUTPUTS = VISIBILITY.output_names
CAMERA_INPUTS = VISIBILITY.scalar_keys("camera")

SIZES = [(383, 512), (480, 640)]


@pytest.fixture(scope="module")
def visibility_model(tmp_path_factory):
    """The visibility graph, exported once for this module."""
    return export_visibility(tmp_path_factory.mktemp("models") / "visibility.onnx", DEFAULT_CAMERA)


@pytest.fixture(scope="module")
def session(visibility_model):
    return open_session(visibility_model, "visibility", threads=1)[0]


def camera_inputs(camera: Camera) -> dict[str, np.ndarray]:
    """The graph's camera inputs for `camera`, by the spec's input names."""
    return {s.name: np.asarray(getattr(camera, s.key), dtype=np.float32) for s in VISIBILITY.scalars}


@pytest.fixture(scope="module")
def torch_graph():
    return VisibilityFrame(Visibility()).eval()


def scaled_camera(height: int, width: int) -> Camera:
    scale = width / DEFAULT_CAMERA.width
    return Camera(
        width=width,
        height=height,
        focal_px=DEFAULT_CAMERA.focal_px * scale,
        cx=width / 2,
        cy=height / 2,
        mount_height_m=DEFAULT_CAMERA.mount_height_m,
        pitch_deg=DEFAULT_CAMERA.pitch_deg,
    )


def test_model_passes_the_checker_and_keeps_dynamic_sizes(visibility_model):
    model = onnx.load(str(visibility_model))
    onnx.checker.check_model(model, full_check=True)
    inputs = {i.name: i for i in model.graph.input}
    assert list(inputs) == ["frame", *CAMERA_INPUTS]
    dims = inputs["frame"].type.tensor_type.shape.dim
    assert [d.dim_param for d in dims[:2]] == ["height", "width"] and dims[2].dim_value == 3
    assert inputs["frame"].type.tensor_type.elem_type == onnx.TensorProto.UINT8
    assert [o.name for o in model.graph.output] == list(VISIBILITY_OUTPUTS)
    # The band is taken from the growth conditions: no region-growing Scan, no loop at all.
    assert not any(n.op_type in ("Scan", "Loop") for n in model.graph.node)


def test_metadata_states_graph_units_camera_and_hyper_parameters(visibility_model):
    props = {p.key: p.value for p in onnx.load(str(visibility_model)).metadata_props}
    meta = json.loads(props["fogsight"])
    assert meta["producer"] == "fogsight" and meta["graph"] == "visibility" and meta["opset"] == 18
    inputs = {entry["name"]: entry for entry in meta["inputs"]}
    outputs = {entry["name"]: entry for entry in meta["outputs"]}
    assert inputs["frame"]["channels"] == "RGB" and inputs["frame"]["layout"] == "HWC"
    for name in CAMERA_INPUTS:
        assert inputs[name]["default"] == getattr(DEFAULT_CAMERA, name)
        assert inputs[name]["source"] == "camera" and inputs[name]["key"] == name
    assert outputs["k"]["units"].startswith("1/m")
    assert outputs["d_vis"]["units"].startswith("m,")
    assert outputs["v_h"]["units"].startswith("px")
    assert meta["hyper"] == Visibility().hyper_parameters()
    assert meta["camera"] == DEFAULT_CAMERA.to_dict()
    assert meta["min_side"] == Visibility().min_side()


def _frames(height, width):
    camera = scaled_camera(height, width)
    yield "fog", camera, SynthDrive(camera, 0.03, 30, seed=7).render(5)[0]
    yield "dense", camera, SynthDrive(camera, 0.09, 30, seed=8, vehicle_m=40.0).render(12)[0]
    yield "clear", camera, SynthDrive(camera, 0.0, 30, seed=9).render(20)[0]
    yield "marked", camera, painted_across(SynthDrive(camera, 0.03, 30, seed=7).render(5)[0])
    yield "grey", camera, np.full((height, width, 3), 128, np.uint8)


@pytest.mark.parametrize("size", SIZES, ids=lambda s: f"{s[0]}x{s[1]}")
def test_generated_frames_torch_and_ort_agree_on_every_output(session, torch_graph, size):
    for name, camera, frame in _frames(*size):
        feeds = {"frame": frame, **camera_inputs(camera)}
        ort_out = session.run(list(VISIBILITY_OUTPUTS), feeds)
        with torch.no_grad():
            ours = torch_graph(
                torch.from_numpy(frame), *(torch.from_numpy(v) for v in feeds.values() if v.ndim == 0)
            )
        for output, a, b in zip(VISIBILITY_OUTPUTS, ort_out, ours, strict=True):
            b = b.numpy()
            where = f"{name} {size} {output}"
            assert a.shape == b.shape and a.dtype == b.dtype, where
            if a.dtype.kind in "biu":
                np.testing.assert_array_equal(a, b, err_msg=where)
            else:
                np.testing.assert_allclose(a, b, rtol=1e-4, atol=2e-3, err_msg=where)
                assert not np.isnan(a).any(), where
        _check_profile(dict(zip(VISIBILITY_OUTPUTS, ort_out, strict=True)), frame, f"{name} {size}")


def _check_profile(out, frame, where):
    """The profile output: one finite value a row, −1 exactly above the band's top (every row without
    a band), on the band's rows a non-increasing curve within the grey levels of the band."""
    profile = out["profile"]
    height = frame.shape[0]
    assert profile.shape == (height,) and profile.dtype == np.float32, where
    assert np.isfinite(profile).all(), where
    top = int(out["band_top"])
    on_band = np.arange(height) >= top
    left, right = (int(x) for x in out["band"])
    if right < left or not (profile[on_band] >= 0).all():  # no band: nothing to draw
        assert (profile == -1.0).all(), where
        return
    assert (profile[~on_band] == -1.0).all(), where
    curve = profile[on_band]
    assert (np.diff(curve) <= 1e-3).all(), where  # non-increasing downwards (brighter at the horizon)
    grey = cv2.cvtColor(frame[top:, left : right + 1].astype(np.float32), cv2.COLOR_RGB2GRAY)  # BT.601
    assert grey.min() - 1e-3 <= curve.min() and curve.max() <= grey.max() + 1e-3, where


def test_camera_inputs_reach_the_graph(session):
    """Without a vanishing point the horizon is the calibrated one: it follows the pitch input."""
    height, width = 120, 160
    frame = np.full((height, width, 3), 90, np.uint8)
    rows = []
    for pitch in (2.0, 6.0):
        camera = Camera(
            width=width, height=height, focal_px=150.0, cx=80.0, cy=60.0, mount_height_m=1.2, pitch_deg=pitch
        )
        v_h = session.run(["v_h"], {"frame": frame, **camera_inputs(camera)})[0]
        rows.append(float(v_h))
        assert abs(float(v_h) - camera.horizon_row()) < 1e-3
    assert rows[0] > rows[1]


def test_foggy_frame_through_ort_gives_the_visibility(session):
    camera = scaled_camera(383, 512)
    frame, truth = SynthDrive(camera, 0.03, 30, seed=11).render(3)
    out = dict(
        zip(VISIBILITY_OUTPUTS, session.run(None, {"frame": frame, **camera_inputs(camera)}), strict=True)
    )
    assert bool(out["fog"]) and bool(out["valid"])
    assert abs(float(out["v_h"]) - truth["v_h"]) < 3.0
    assert abs(float(out["d_vis"]) / truth["visibility_m"] - 1) < 0.15
    assert math.isfinite(float(out["fit_error"]))
