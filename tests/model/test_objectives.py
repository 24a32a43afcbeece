"""The guarded objective: penalties on a darkened or newly clipped restoration, and its fitness."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
pytest.importorskip("pyfade")

from fogsight.model.dehaze import frame_to_image, image_to_frame  # noqa: E402
from fogsight.model.fade import FadeDensity  # noqa: E402
from fogsight.model.modules import Dehaze  # noqa: E402
from fogsight.model.objectives import DARK_RATIO, DARK_WEIGHT, SATURATION_WEIGHT, guard_penalty  # noqa: E402
from fogsight.model.tuning import mean_fade_of_restored, tune  # noqa: E402

from ..conftest import hazy_scene  # noqa: E402


def _planes(frame: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(frame.transpose(2, 0, 1))


def test_a_faithful_restoration_costs_nothing_a_dark_or_clipped_one_does():
    hazy = _planes(hazy_scene(32, 40, seed=1))
    darker = (hazy * 0.5).astype(np.uint8)  # mean luma halved: below the floor
    clipped = hazy.copy()
    clipped[:, :8] = 255  # a fifth of the rows burnt out
    penalty = guard_penalty(hazy, np.stack([hazy, darker, clipped]))
    assert penalty[0] == 0.0
    ratio = (darker.reshape(3, -1).mean(axis=1) @ [0.299, 0.587, 0.114]) / (
        hazy.reshape(3, -1).mean(axis=1) @ [0.299, 0.587, 0.114]
    )
    assert penalty[1] == pytest.approx(DARK_WEIGHT * (DARK_RATIO - ratio), rel=1e-9)
    newly = 8 / 32 - ((hazy[:, :8] == 255).all(axis=0)).mean() * 8 / 32
    assert penalty[2] == pytest.approx(SATURATION_WEIGHT * newly, rel=1e-9)


def test_guarded_fitness_is_fade_plus_the_penalty_on_both_fitness_paths():
    frame = hazy_scene(48, 64, seed=2)
    image = frame_to_image(torch.from_numpy(frame))
    rows = torch.tensor([[0.3, 0.95, 0.1], [0.0, 0.99, 0.0001]])  # the defaults; the harshest removal
    dehaze, fade = Dehaze(), FadeDensity()
    plain = mean_fade_of_restored([image], rows, dehaze, fade, compiled=False)
    guarded = mean_fade_of_restored([image], rows, dehaze, fade, compiled=False, objective="guarded")
    restored = image_to_frame(dehaze(image, rows[:, 0], rows[:, 1], rows[:, 2]).restored)
    penalty = guard_penalty(_planes(frame), restored.permute(0, 3, 1, 2).numpy())
    assert penalty[1] > 0  # ω = 0.99, t0 = 1e-4 darkens this scene below the floor
    assert guarded.tolist() == pytest.approx((plain + torch.from_numpy(penalty).float()).tolist(), abs=1e-6)
    compiled = mean_fade_of_restored([image], rows, dehaze, fade, compiled=True, objective="guarded")
    assert compiled.tolist() == pytest.approx(guarded.tolist(), abs=1e-5)


def test_guarded_tuning_reports_the_fade_of_its_choice():
    image = frame_to_image(torch.from_numpy(hazy_scene(48, 64, seed=2)))
    result = tune([image], particles=6, iterations=3, seed=0, objective="guarded")
    row = torch.tensor([[result.params.W_d, result.params.omega, result.params.t0]])
    fade_at_choice = float(mean_fade_of_restored([image], row, Dehaze(), FadeDensity(), compiled=True)[0])
    assert result.objective == "guarded" and result.fade == pytest.approx(fade_at_choice, abs=1e-6)
    assert result.fade < result.input_fade and result.objective_value >= result.fade
    assert result.objective_value == pytest.approx(result.history[-1])


def test_refinement_is_refused_with_the_guarded_objective():
    from fogsight.runtime.errors import FogsightError

    image = frame_to_image(torch.from_numpy(hazy_scene(32, 32)))
    with pytest.raises(FogsightError, match="fade objective only"):
        tune([image], particles=2, iterations=1, refine_steps=1, objective="guarded")


def test_compiled_and_numpy_guard_statistics_are_the_same_integers():
    from fogsight.model import objectives

    rng = np.random.default_rng(4)
    restored = rng.integers(0, 256, (3, 3, 24, 40), dtype=np.uint8)
    restored[0, :, :4] = 0
    restored[2, :, 10:12] = 255
    saturated_input = np.zeros((24, 40), bool)
    saturated_input[:2] = True
    sums, newly = objectives._numpy_stats(restored, saturated_input)
    assert newly.tolist() == [2 * 40, 0, 2 * 40]
    assert sums.tolist() == restored.reshape(3, 3, -1).sum(axis=2).tolist()
    compiled_sums, compiled_newly = objectives.guard_stats(restored, saturated_input)
    assert np.array_equal(compiled_sums, sums) and np.array_equal(compiled_newly, newly)


def test_guarded_search_stays_in_its_narrower_box_and_starts_at_the_seeds():
    from fogsight.model.objectives import GUARDED_UPPER
    from fogsight.model.tuning import LOWER, UPPER, search_box, swarm_search

    lower, upper = search_box("guarded")
    assert torch.equal(lower, LOWER) and torch.equal(search_box("fade")[1], UPPER)
    assert upper.tolist() == pytest.approx([GUARDED_UPPER["W_d"], UPPER[1].item(), GUARDED_UPPER["t0"]])
    seen = []

    def record(rows):
        seen.append(rows.clone())
        return rows.sum(dim=1)

    swarm_search(record, "guarded", particles=12, iterations=4, seed=0)
    first, every = seen[0], torch.cat(seen)
    assert first[0].tolist() == pytest.approx([0.1, 0.95, 0.1])  # the defaults, clipped to the box
    corners = {(a, b, c) for a in (0.0, 0.1) for b in (0.0, 0.99) for c in (0.0001, 0.1)}
    assert {tuple(round(v, 6) for v in row) for row in first[1:9].tolist()} == corners
    assert (every >= lower).all() and (every <= upper).all()
    with pytest.raises(Exception, match="objective must be one of"):
        search_box("contrast")
