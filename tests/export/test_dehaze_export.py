"""The exported dehazing graph: checker, dynamic sizes, metadata, and torch / reference / ORT parity."""

from __future__ import annotations

import json

import numpy as np
import pytest

torch = pytest.importorskip("torch")
onnx = pytest.importorskip("onnx")

from fogsight.model.modules import Dehaze, DehazeFrame  # noqa: E402
from fogsight.runtime.dehaze import Dehazer  # noqa: E402
from fogsight.runtime.params import BOUNDS, DehazeParams  # noqa: E402
from tests.oracles.dehaze_reference import reference_dehaze  # noqa: E402

from ..conftest import hazy_scene  # noqa: E402

PARAMS = [
    DehazeParams(),
    DehazeParams(W_d=0.05, omega=0.7, t0=0.3),
    DehazeParams(W_d=0.5, omega=0.99, t0=0.0001),
]
SIZES = [(480, 640), (383, 512), (101, 157), (24, 24), (600, 37)]


@pytest.fixture(scope="module")
def torch_graph():
    return DehazeFrame(Dehaze()).eval()


def _torch_outputs(graph, frame: np.ndarray, params: DehazeParams) -> list[np.ndarray]:
    scalars = [torch.tensor(v, dtype=torch.float32) for v in (params.W_d, params.omega, params.t0)]
    with torch.no_grad():
        planes, *rest = (o.numpy() for o in graph(torch.from_numpy(frame), *scalars))
    return [np.moveaxis(planes, 0, -1), *rest]  # the runtime interleaves the planes


def _assert_close(ours, theirs, where: str) -> None:
    restored = np.abs(ours[0].astype(np.int16) - theirs[0].astype(np.int16)).max()
    assert restored <= 1, f"{where}: restored frames differ by {restored} grey levels"
    assert np.abs(ours[1] - theirs[1]).max() <= 1e-4, f"{where}: transmission"
    assert np.abs(ours[2] - theirs[2]).max() <= 1e-5, f"{where}: atmospheric light"
    assert np.abs(ours[3] - theirs[3]).max() <= 1e-6, f"{where}: dark channel"


def test_model_passes_the_checker_and_keeps_dynamic_sizes(dehaze_model):
    model = onnx.load(str(dehaze_model))
    onnx.checker.check_model(model, full_check=True)
    frame = next(i for i in model.graph.input if i.name == "frame")
    dims = frame.type.tensor_type.shape.dim
    assert [d.dim_param for d in dims[:2]] == ["height", "width"] and dims[2].dim_value == 3
    assert frame.type.tensor_type.elem_type == onnx.TensorProto.UINT8


def test_metadata_states_version_opset_params_and_layout(dehaze_model):
    props = {p.key: p.value for p in onnx.load(str(dehaze_model)).metadata_props}
    meta = json.loads(props["fogsight"])
    from fogsight.runtime.version import __version__

    assert meta["producer"] == "fogsight" and meta["graph"] == "dehaze"
    assert meta["fogsight_version"] == __version__
    assert meta["opset"] == 18
    frame, *params = meta["inputs"]
    assert frame["name"] == "frame" and frame["channels"] == "RGB" and frame["layout"] == "HWC"
    stamped = {entry["key"]: entry for entry in params if entry["source"] == "param"}
    assert sorted(stamped) == sorted(BOUNDS)
    for name, (low, high) in BOUNDS.items():
        assert stamped[name]["bounds"] == [low, high]
        assert stamped[name]["default"] == getattr(DehazeParams(), name)
    assert meta["min_side"] == Dehaze().min_side()


def _assert_all_agree(dehazer: Dehazer, torch_graph, frame: np.ndarray, where: str) -> None:
    """onnxruntime against torch and against the numpy/OpenCV reference, every output."""
    params = dehazer.params
    ort_out = list(dehazer(frame))
    _assert_close(ort_out, _torch_outputs(torch_graph, frame, params), f"torch {where} {params}")
    ref = reference_dehaze(frame, params.W_d, params.omega, params.t0)
    ref_out = [ref[k] for k in ("restored", "transmission", "atmospheric_light", "dark_channel")]
    _assert_close(ort_out, ref_out, f"reference {where} {params}")


@pytest.mark.parametrize("size", SIZES, ids=lambda s: f"{s[0]}x{s[1]}")
def test_generated_scenes_torch_reference_and_ort_agree(dehaze_model, torch_graph, size):
    frame = hazy_scene(*size, seed=size[0])
    for params in PARAMS:
        _assert_all_agree(Dehazer(dehaze_model, threads=1, params=params), torch_graph, frame, str(size))


def test_real_images_torch_reference_and_ort_agree(dehaze_model, torch_graph, real_hazy_images):
    dehazer = Dehazer(dehaze_model, threads=1)
    for name, frame in real_hazy_images:
        _assert_all_agree(dehazer, torch_graph, frame, name)


def test_export_bakes_params_as_defaults(tmp_path):
    from fogsight.export.exporter import export_dehaze

    tuned = DehazeParams(W_d=0.12, omega=0.9, t0=0.2)
    path = export_dehaze(tmp_path / "tuned.onnx", tuned, params_source="params.json")
    dehazer = Dehazer(path, threads=1)
    assert dehazer.params == tuned
    assert dehazer.metadata["params_source"] == "params.json"


def test_export_command_takes_he_patch_and_exact_guided_filter(tmp_path):
    from fogsight.export.cli import main

    out = tmp_path / "he.onnx"
    argv = ["export", "dehaze", "--out", str(out), "--patch", "15", "--radius", "12", "--subsample", "1"]
    assert main(argv) == 0
    dehazer = Dehazer(out, threads=1)
    assert dehazer.metadata["hyper"] == {"patch": 15, "radius": 12, "eps": 1e-3, "subsample": 1}
    frame = hazy_scene(77, 103, seed=9)
    ref = reference_dehaze(frame, *dehazer.params.as_dict().values(), patch=15, radius=12, subsample=1)
    _assert_close(
        list(dehazer(frame)),
        [ref[k] for k in ("restored", "transmission", "atmospheric_light", "dark_channel")],
        "patch 15, exact guided filter",
    )


def test_export_command_rejects_an_even_patch(tmp_path, capsys):
    from fogsight.export.cli import main

    assert main(["export", "dehaze", "--out", str(tmp_path / "x.onnx"), "--patch", "4"]) == 2
    assert "odd" in capsys.readouterr().err
