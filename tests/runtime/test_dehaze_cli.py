"""`fogsight dehaze` and the model checks, through onnxruntime."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from fogsight.export.cli import main
from fogsight.runtime.dehaze import Dehazer
from fogsight.runtime.errors import FogsightError

from ..conftest import hazy_scene


def _write(path, rgb):
    cv2.imwrite(str(path), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    return path


def test_good_and_bad_inputs_the_good_ones_still_get_done(dehaze_model, tmp_path, capsys):
    good = [_write(tmp_path / f"scene{i}.png", hazy_scene(64, 80 + i, seed=i)) for i in range(2)]
    broken = tmp_path / "broken.jpg"
    broken.write_bytes(b"\xff\xd8 garbage")
    empty = tmp_path / "empty.png"
    empty.write_bytes(b"")
    out = tmp_path / "out"
    argv = [str(good[0]), str(broken), str(tmp_path / "missing.png"), str(empty), str(good[1])]
    code = main(["dehaze", *argv, "--out", str(out), "--model", str(dehaze_model), "--maps"])
    err = capsys.readouterr().err
    assert code == 2
    assert "dehazed 2 of 5 images" in err and "Traceback" not in err
    for name in ("broken.jpg", "missing.png", "empty.png"):
        assert sum(name in line for line in err.splitlines() if line.startswith("fogsight: ")) == 1
    for stem in ("scene0", "scene1"):
        restored = cv2.imread(str(out / f"{stem}.png"))
        assert restored.shape == (64, 80 + int(stem[-1]), 3)
        assert cv2.imread(str(out / f"{stem}_transmission.png"), cv2.IMREAD_UNCHANGED).ndim == 2
        assert (out / f"{stem}_dark.png").is_file()


def test_all_good_exits_zero_and_params_file_is_used(dehaze_model, tmp_path, capsys):
    image = _write(tmp_path / "a.png", hazy_scene(48, 64))
    params = tmp_path / "params.json"
    params.write_text(json.dumps({"W_d": 0.1, "omega": 0.5, "t0": 0.3}))
    code = main(
        [
            "dehaze",
            str(image),
            "--out",
            str(tmp_path / "o"),
            "--model",
            str(dehaze_model),
            "--params",
            str(params),
        ]
    )
    assert code == 0
    assert "W_d=0.1 omega=0.5 t0=0.3" in capsys.readouterr().err


def test_same_stem_from_two_folders_does_not_overwrite(dehaze_model, tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    one = _write(tmp_path / "a" / "x.png", hazy_scene(32, 32, seed=1))
    two = _write(tmp_path / "b" / "x.png", hazy_scene(32, 32, seed=2))
    assert (
        main(["dehaze", str(one), str(two), "--out", str(tmp_path / "o"), "--model", str(dehaze_model)]) == 0
    )
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == ["x-2.png", "x.png"]


def test_frames_too_small_or_of_wrong_type_are_refused(dehaze_model):
    dehazer = Dehazer(dehaze_model, threads=1)
    with pytest.raises(FogsightError, match="at least"):
        dehazer(np.zeros((1, 1, 3), np.uint8))
    with pytest.raises(FogsightError, match="uint8 RGB"):
        dehazer(np.zeros((32, 32), np.uint8))


def test_bad_params_file_is_one_line_exit_2(dehaze_model, tmp_path, capsys):
    params = tmp_path / "p.json"
    params.write_text('{"W_d": 3, "omega": 0.5, "t0": 0.3}')
    code = main(
        ["dehaze", "x.png", "--out", str(tmp_path), "--model", str(dehaze_model), "--params", str(params)]
    )
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "outside its bounds" in err


def test_missing_model_names_the_command_that_makes_it(tmp_path, capsys):
    code = main(["dehaze", "x.png", "--out", str(tmp_path), "--model", str(tmp_path / "none.onnx")])
    assert code == 2 and "fogsight export dehaze --out" in capsys.readouterr().err


def _stamped_copy(source, target, **changes):
    onnx = pytest.importorskip("onnx")
    model = onnx.load(str(source))
    props = {p.key: p.value for p in model.metadata_props}
    meta = json.loads(props["fogsight"])
    meta.update(changes)
    del model.metadata_props[:]
    onnx.helper.set_model_props(model, {"fogsight": json.dumps(meta)})
    onnx.save(model, str(target))
    return target


def test_runtime_refuses_models_it_does_not_understand(dehaze_model, tmp_path):
    onnx = pytest.importorskip("onnx")
    identity = onnx.helper.make_model(
        onnx.helper.make_graph(
            [onnx.helper.make_node("Identity", ["x"], ["y"])],
            "plain",
            [onnx.helper.make_tensor_value_info("x", onnx.TensorProto.FLOAT, [1])],
            [onnx.helper.make_tensor_value_info("y", onnx.TensorProto.FLOAT, [1])],
        ),
        # An opset every onnxruntime the project takes loads (onnx's own default may be newer).
        opset_imports=[onnx.helper.make_opsetid("", 17)],
        ir_version=8,
    )
    onnx.save(identity, str(tmp_path / "plain.onnx"))
    with pytest.raises(FogsightError, match="not a fogsight model"):
        Dehazer(tmp_path / "plain.onnx")
    with pytest.raises(FogsightError, match="model format 99"):
        Dehazer(_stamped_copy(dehaze_model, tmp_path / "future.onnx", format=99))
    with pytest.raises(FogsightError, match="expected 'dehaze'"):
        Dehazer(_stamped_copy(dehaze_model, tmp_path / "other.onnx", graph="visibility"))
    (tmp_path / "junk.onnx").write_bytes(b"\x00\x01junk")
    with pytest.raises(FogsightError, match="not a loadable ONNX model"):
        Dehazer(tmp_path / "junk.onnx")


def test_missing_cached_model_is_exported_first_on_a_host(dehaze_model, tmp_path, monkeypatch, capsys):
    # dehaze_model has exported the graph in this process already, so this export is quick.
    monkeypatch.setenv("FOGSIGHT_CACHE", str(tmp_path / "cache"))
    image = _write(tmp_path / "a.png", hazy_scene(40, 40))
    assert main(["dehaze", str(image), "--out", str(tmp_path / "o")]) == 0
    assert "exporting the dehaze model" in capsys.readouterr().err
    assert list((tmp_path / "cache" / "models").glob("dehaze-*.onnx"))
    assert (tmp_path / "o" / "a.png").is_file()
