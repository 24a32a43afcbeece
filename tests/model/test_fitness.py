"""The PSO's compiled fitness (model/fitness.py) gives the numbers of the torch ops it stands in for."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("pyfade")
pytest.importorskip("numba")

from fogsight.model import fade, fitness  # noqa: E402
from fogsight.model.dehaze import frame_to_image, recover  # noqa: E402
from fogsight.model.modules import Dehaze  # noqa: E402
from fogsight.model.tuning import tune  # noqa: E402

from ..conftest import hazy_scene  # noqa: E402
from .fade_scenes import GENERATED  # noqa: E402

# Parameter rows: the defaults, the lower corner (t0 at its floor), the upper corner, ω = 0 (no haze taken).
ROWS = torch.tensor([[0.3, 0.95, 0.1], [0.0, 0.0, 1e-4], [0.5, 0.99, 1.0], [0.2, 0.6, 1e-4]])


def _trimmed_levels(frame: np.ndarray) -> np.ndarray:
    height, width = (frame.shape[0] // 8) * 8, (frame.shape[1] // 8) * 8
    return np.ascontiguousarray(frame[:height, :width].transpose(2, 0, 1))


@pytest.mark.parametrize("name", sorted(GENERATED))
def test_features_match_the_torch_features(name):
    frame = GENERATED[name]
    params = fade.load_fade_parameters()
    ours = fitness.fade_features_of_levels(_trimmed_levels(frame), params.constant_windows)
    image = torch.from_numpy(frame).permute(2, 0, 1).unsqueeze(0)
    with torch.no_grad():
        theirs = fade.fade_features(image, params.constant_windows)[0].double().numpy()
    # The same patches are dropped (flat, black and grey images among these) ...
    np.testing.assert_array_equal(np.isnan(ours), np.isnan(theirs), err_msg=name)
    # ... and the others agree to float32's summation differences.
    kept = ~np.isnan(theirs)
    np.testing.assert_allclose(ours[kept], theirs[kept], rtol=0, atol=2e-5, err_msg=name)


@pytest.fixture(scope="module")
def frames(request) -> list[np.ndarray]:
    generated = [hazy_scene(120, 160, seed=5), hazy_scene(101, 157, seed=6), GENERATED["flat_regions"]]
    try:
        real = request.getfixturevalue("real_hazy_images")[:2]
    except pytest.skip.Exception:
        real = []
    return generated + [frame for _, frame in real]


def test_restored_levels_and_density_match_recover_and_fade_density(frames):
    dehaze, density = Dehaze(), fade.FadeDensity()
    for frame in frames:
        image = frame_to_image(torch.from_numpy(frame))
        with torch.no_grad():
            transmission, light, _ = dehaze.transmission(image, ROWS[:, 0], ROWS[:, 1])
            restored = recover(image, transmission, light, ROWS[:, 2])
            expected = density(restored).double()
            expected_levels = torch.cat(fade._level_planes(restored, None)[1], dim=1)
        levels = fitness.restored_levels(image, transmission, light, ROWS[:, 2])
        np.testing.assert_array_equal(levels, expected_levels.to(torch.uint8).numpy())
        got = fitness.fog_density_of_restored(
            image, transmission, light, ROWS[:, 2], density.fade_parameters()
        )
        torch.testing.assert_close(got, expected, rtol=1e-5, atol=0)


def test_tuning_on_the_compiled_fitness_follows_the_same_search():
    image = frame_to_image(torch.from_numpy(hazy_scene(64, 80, seed=7)))
    compiled = tune([image], particles=5, iterations=3, seed=1, compiled=True)
    eager = tune([image], particles=5, iterations=3, seed=1, compiled=False)
    assert compiled.history == pytest.approx(eager.history, rel=1e-5)
    assert compiled.params.as_dict() == pytest.approx(eager.params.as_dict(), rel=1e-9)


def test_without_numba_the_tuning_runs_on_the_torch_ops(monkeypatch):
    image = frame_to_image(torch.from_numpy(hazy_scene(48, 64, seed=8)))
    expected = tune([image], particles=3, iterations=2, seed=2, compiled=False)
    monkeypatch.setattr(fitness, "available", False)
    monkeypatch.setattr(fitness, "fog_density_of_restored", None)  # any use of the loops would fail
    result = tune([image], particles=3, iterations=2, seed=2)
    assert result.history == expected.history


def test_real_images_match_pyfade(real_hazy_images):
    import pyfade

    params = fade.load_fade_parameters(torch.float64)
    for name, frame in real_hazy_images:
        ours = float(fitness.fog_density_of_levels(frame.transpose(2, 0, 1)[None], params)[0])
        assert ours == pytest.approx(float(pyfade.fade(frame)), rel=1e-6), name
