"""`fogsight export visibility`, `fogsight eval visibility` (generated drives, FRIDA) and
`fogsight bench visibility` on small configurations."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("torch")

from fogsight.export.cli import main
from fogsight.export.evaluation.visibility import (
    FRIDA_FOLDERS,
    evaluate_frida,
    frida_camera,
    frida_depth_check,
    frida_depth_m,
    parse_ks,
    road_fog,
)
from fogsight.runtime.errors import FogsightError
from fogsight.runtime.images import read_image
from fogsight.runtime.physics import koschmieder
from fogsight.runtime.visibility import VisibilityEstimator

from ..conftest import SHARED

FRIDA_DIR = SHARED / "data" / "frida"


def test_eval_visibility_prints_the_table_and_the_targets(visibility_model, capsys):
    code = main(
        [
            "eval",
            "visibility",
            "--frames",
            "6",
            "--settle",
            "2",
            "--ks",
            "0.03,0",
            "--model",
            str(visibility_model),
        ]
    )
    out = capsys.readouterr().out
    assert code == 0
    lines = out.splitlines()
    fog = next(line for line in lines if line.strip().startswith("0.030"))
    clear = next(line for line in lines if line.strip().startswith("0.000"))
    true_m, estimate_m = (float(v) for v in fog.split()[1:3])
    assert true_m == 100.0 and abs(estimate_m / true_m - 1) < 0.10
    assert clear.split()[1:3] == ["none", "none"] and clear.split()[-1] == "100%"
    assert "median relative error <= 5 % from 30 to 300 m: met" in out
    assert "the clear drive says no fog: met" in out


def test_eval_visibility_rejects_bad_options(visibility_model, capsys):
    assert (
        main(["eval", "visibility", "--frames", "4", "--settle", "4", "--model", str(visibility_model)]) == 2
    )
    assert "--settle" in capsys.readouterr().err
    with pytest.raises(FogsightError):
        parse_ks("0.03,0.5")
    # the suite's options without --suite: an error, never ignored
    assert main(["eval", "visibility", "--workers", "2", "--jsonl", "x.jsonl"]) == 2
    assert "--jsonl, --workers: only with --suite" in capsys.readouterr().err


def test_export_visibility_writes_the_model_with_the_camera(tmp_path, capsys):
    import json

    import onnx

    camera = tmp_path / "camera.toml"
    camera.write_text(
        "[camera]\nwidth = 320\nheight = 240\nfocal_px = 380.0\ncx = 160.0\ncy = 120.0\n"
        "mount_height_m = 1.2\npitch_deg = 3.0\n",
        encoding="utf-8",
    )
    out = tmp_path / "vis.onnx"
    assert main(["export", "visibility", "--camera", str(camera), "--out", str(out)]) == 0
    meta = json.loads({p.key: p.value for p in onnx.load(str(out)).metadata_props}["fogsight"])
    assert meta["graph"] == "visibility" and meta["camera"]["focal_px"] == 380.0
    assert main(["export", "visibility", "--camera", str(tmp_path / "missing.toml")]) == 2


@pytest.fixture(scope="module")
def frida():
    if not FRIDA_DIR.is_dir():
        pytest.skip(f"FRIDA needs {FRIDA_DIR} (the development data), absent here")
    return FRIDA_DIR


def test_frida_camera_matches_the_calibration_and_the_depth_maps(frida):
    camera = frida_camera(frida)
    assert (camera.width, camera.height) == (640, 480)
    assert camera.focal_px == pytest.approx(6e-3 / 10.4e-6)
    assert camera.mount_height_m == 1.38 and camera.pitch_deg == -2.0
    assert camera.horizon_row() > camera.cy  # looking above the road: the horizon below the centre
    lam, v_h = frida_depth_check(frida, camera)
    assert lam == pytest.approx(camera.lam(), rel=0.02)
    assert abs(v_h - camera.horizon_row()) < 4.0


def test_frida_homogeneous_fog_within_10_percent_of_80_m(frida, visibility_model):
    camera = frida_camera(frida)
    results = {r.folder: r for r in evaluate_frida(VisibilityEstimator(visibility_model, camera, 1), frida)}
    assert set(results) == set(FRIDA_FOLDERS)
    homogeneous = results["hazy_U080"]
    assert homogeneous.images == 18 and len(homogeneous.estimates) >= 5
    assert abs(homogeneous.relative_error) <= 0.10


@pytest.mark.parametrize(("k", "airlight"), [(0.0375, 255.0), (0.01, 220.0), (0.1, 240.0)])
def test_road_fog_recovers_a_homogeneous_fog(k, airlight):
    rng = np.random.default_rng(int(k * 1000))
    clear = rng.integers(0, 200, (96, 128, 3)).astype(np.uint8)
    depth = np.broadcast_to(np.linspace(200.0, 3.0, 96)[:, None], (96, 128)).copy()
    depth[:10] = np.inf
    hazy = koschmieder(clear.astype(np.float64), airlight, k, depth[..., None])
    hazy = np.clip(hazy + rng.normal(0, 1.0, hazy.shape) + 0.5, 0, 255).astype(np.uint8)
    fitted_k, fitted_airlight = road_fog(hazy, clear, depth)
    assert fitted_k == pytest.approx(k, rel=0.02)
    assert fitted_airlight == pytest.approx(airlight, abs=2.0)


def test_road_fog_of_fridas_fogs(frida):
    # The homogeneous fog is the labelled 80 m on every scene; the heterogeneous one is thinner on
    # the road half than its label (the README's FRIDA paragraph).
    def visibility(folder: str, number: str) -> float:
        hazy = read_image(frida / folder / f"{folder[-4:]}-{number}.png")
        clear = read_image(frida / "clear" / f"LIma-{number}.png")
        k, _ = road_fog(hazy, clear, frida_depth_m(frida / "depth_cm" / f"Dmap-{number}.png"))
        return 3.0 / k

    numbers = ["000001", "000004", "000009", "000015"]
    assert [visibility("hazy_U080", n) for n in numbers] == pytest.approx([80.0] * 4, rel=0.01)
    assert min(visibility("hazy_K080", n) for n in numbers) > 110.0
