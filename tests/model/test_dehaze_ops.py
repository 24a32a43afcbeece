"""The dehazing ops, one equation at a time, against OpenCV and against each other."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

torch = pytest.importorskip("torch")
F = torch.nn.functional

from fogsight.model import dehaze as ops  # noqa: E402
from fogsight.model.dehaze.guided import grid_to_frame  # noqa: E402
from fogsight.model.modules import Dehaze  # noqa: E402
from fogsight.runtime import physics  # noqa: E402

from ..conftest import hazy_scene  # noqa: E402


def _image(frame: np.ndarray) -> torch.Tensor:
    return ops.frame_to_image(torch.from_numpy(frame))


def _pixels(image: torch.Tensor) -> torch.Tensor:
    """(1, 3, H, W) → (H·W, 3), the pixels in raster order as `atmospheric_light` reads them."""
    return image.reshape(3, -1).t()


@pytest.mark.parametrize("patch", [3, 15])
def test_min_filter_is_bit_exact_against_cv2_erode(patch):
    plane = np.random.default_rng(patch).random((37, 53), dtype=np.float32)
    ours = ops.min_filter(torch.from_numpy(plane)[None, None], patch)[0, 0].numpy()
    np.testing.assert_array_equal(ours, cv2.erode(plane, np.ones((patch, patch), np.uint8)))


@pytest.mark.parametrize("scale", [-299.0, -1.0 / 255.0, 0.587])
def test_scaled_levels_are_the_bits_of_cast_and_multiply(scale):
    levels = torch.arange(256, dtype=torch.uint8).reshape(1, 1, 16, 16)
    expected = levels.to(torch.float32) * scale
    assert torch.equal(ops.scaled_levels(levels, scale), expected)


def test_grey_levels_are_exact_bt601_integers():
    frame = np.random.default_rng(1).integers(0, 256, (31, 45, 3), dtype=np.uint8)
    permille = sum(w * frame[..., c].astype(np.int64) for c, w in enumerate(physics.BT601_PERMILLE))
    expected = (permille + 500) // 1000  # the luma rounded half up, in integers
    np.testing.assert_array_equal(ops.grey_levels(_image(frame))[0, 0].numpy(), expected)


@pytest.mark.parametrize("seed", range(6))
def test_otsu_threshold_matches_opencv(seed):
    rng = np.random.default_rng(seed)
    frame = hazy_scene(60 + seed * 7, 80 + seed * 5, seed=seed)
    if seed == 5:  # two clusters with a gap: a clear bimodal split
        frame = np.where(rng.random(frame.shape[:2])[..., None] > 0.5, 40, 200).astype(np.uint8)
        frame = np.repeat(frame[..., :1], 3, axis=2)
    levels = ops.grey_levels(_image(frame))
    threshold, _ = cv2.threshold(levels[0, 0].numpy().astype(np.uint8), 0, 255, cv2.THRESH_OTSU)
    assert ops.otsu_threshold(levels).item() == threshold


@pytest.mark.parametrize("shape", [(1, 1, 7, 9), (1, 1, 8, 8), (2, 1, 5, 5), (1, 1, 1, 1)])
def test_level_histogram_counts_every_pixel_once(shape):
    # Pairs of pixels in a joint histogram, with a ghost pixel for odd counts: still the plain histogram.
    levels = torch.randint(0, 256, shape, generator=torch.Generator().manual_seed(shape[2])).float()
    levels[0, 0, 0, 0] = 255.0  # the top level, next to the ghost's
    expected = torch.stack([torch.bincount(row.reshape(-1).long(), minlength=256) for row in levels])
    torch.testing.assert_close(ops.level_histogram(levels), expected.float(), atol=0, rtol=0)


@pytest.mark.parametrize("value", [0, 128, 255])
def test_uniform_frame_has_finite_light_and_output(value):
    # Otsu finds no split (T = 0): one region is empty and borrows the other's pixel.
    frame = np.full((40, 48, 3), value, np.uint8)
    result = Dehaze()(_image(frame), torch.tensor([0.3]), torch.tensor([0.95]), torch.tensor([0.1]))
    for tensor in result:
        assert torch.isfinite(tensor).all()
    np.testing.assert_allclose(result.atmospheric_light[0].numpy(), value / 255, atol=1e-6)


def test_empty_bright_region_borrows_the_dark_pixel():
    image = torch.rand(1, 3, 20, 30)
    dark = ops.dark_channel(image, 3)
    nothing_bright = torch.zeros(1, 1, 20, 30)
    light = ops.atmospheric_light(_pixels(image), dark, nothing_bright, torch.tensor([0.0, 0.5]))
    index = int(dark.reshape(-1).argmax())
    expected = image.reshape(3, -1)[:, index]
    torch.testing.assert_close(light, expected.expand(2, 3))


def test_atmospheric_light_weights_the_two_region_pixels():
    image = torch.rand(1, 3, 20, 30)
    dark = ops.dark_channel(image, 3)
    bright = (torch.arange(600).reshape(1, 1, 20, 30) < 300).float()  # top half "bright"
    w_d = torch.tensor([0.0, 0.25, 1.0])
    light = ops.atmospheric_light(_pixels(image), dark, bright, w_d)
    flat = dark.reshape(-1)
    top = image.reshape(3, -1)[:, int(flat[:300].argmax())]
    bottom = image.reshape(3, -1)[:, 300 + int(flat[300:].argmax())]
    torch.testing.assert_close(light, (1 - w_d)[:, None] * top + w_d[:, None] * bottom)


def test_parameter_rows_batch_equals_one_by_one():
    image = _image(hazy_scene(48, 64, seed=3))
    w_d, omega, t0 = (
        torch.tensor([0.0, 0.2, 0.5]),
        torch.tensor([0.5, 0.8, 0.99]),
        torch.tensor([0.05, 0.1, 0.6]),
    )
    batched = ops.dehaze(image, w_d, omega, t0)
    assert batched.restored.shape == (3, 3, 48, 64)
    for row in range(3):
        single = ops.dehaze(image, w_d[row : row + 1], omega[row : row + 1], t0[row : row + 1])
        torch.testing.assert_close(batched.restored[row], single.restored[0])
        torch.testing.assert_close(batched.transmission[row], single.transmission[0])


def test_dehazing_restores_contrast_of_a_hazy_scene():
    frame = hazy_scene(96, 128, seed=4)
    restored = ops.dehaze(
        _image(frame), torch.tensor([0.3]), torch.tensor([0.95]), torch.tensor([0.1])
    ).restored
    assert restored[0].std() > 1.5 * _image(frame).std()


def test_transmission_is_omega_monotone():
    image = _image(hazy_scene(48, 64, seed=5))
    omega = torch.tensor([0.2, 0.6, 0.95])
    t = ops.dehaze(image, torch.full((3,), 0.3), omega, torch.full((3,), 0.1)).transmission
    means = t.mean(dim=(1, 2, 3))
    assert (means[:-1] > means[1:]).all()


def test_gradcheck_float64_wrt_parameters_and_image():
    # Small, away from ties: random float64 values make the argmax pixels and min-filter winners unique.
    torch.manual_seed(0)
    image = (0.2 + 0.6 * torch.rand(1, 3, 12, 14, dtype=torch.float64)).requires_grad_()
    w_d = torch.tensor([0.3], dtype=torch.float64, requires_grad=True)
    omega = torch.tensor([0.8], dtype=torch.float64, requires_grad=True)
    t0 = torch.tensor([0.7], dtype=torch.float64, requires_grad=True)  # inside t's range: max(t, t0) binds

    def restored(image, w_d, omega, t0):
        return ops.dehaze(image, w_d, omega, t0, patch=3, radius=3, eps=1e-2, subsample=1).restored

    assert torch.autograd.gradcheck(restored, (image, w_d, omega, t0), eps=1e-6, atol=1e-5)
    out = restored(image, w_d, omega, t0).sum()
    grads = torch.autograd.grad(out, (image, w_d, omega, t0))
    assert all(torch.isfinite(g).all() and g.abs().sum() > 0 for g in grads)


def test_module_rejects_bad_hyper_parameters():
    with pytest.raises(ValueError, match="odd"):
        Dehaze(patch=4)
    with pytest.raises(ValueError, match="guided filter"):
        Dehaze(radius=0)


@pytest.mark.parametrize("size", [(61, 83), (24, 30), (120, 97)])
def test_frame_path_equals_float_path(size):
    # The device graph works on integer levels; the tuning path on floats in [0, 1].
    frame = torch.from_numpy(hazy_scene(*size, seed=size[0]))
    rows = [torch.tensor([v]) for v in (0.2, 0.9, 0.15)]
    restored, transmission, light, dark = ops.dehaze_frame(frame, *rows)
    reference = ops.dehaze(ops.frame_to_image(frame), *rows)
    interleaved = restored.permute(1, 2, 0).int()
    difference = (interleaved - ops.image_to_frame(reference.restored[0]).int()).abs().max()
    assert difference <= 1
    torch.testing.assert_close(transmission, reference.transmission[0, 0], atol=1e-5, rtol=0)
    torch.testing.assert_close(light, reference.atmospheric_light, atol=1e-6, rtol=0)
    torch.testing.assert_close(dark, reference.dark_channel[0, 0], atol=0, rtol=0)


@pytest.mark.parametrize("stride", [2, 3, 4])
def test_strided_min_filter_is_the_grid_of_the_full_one(stride):
    plane = torch.rand(1, 1, 45, 61)
    full = ops.min_filter(plane, 3)
    torch.testing.assert_close(ops.min_filter(plane, 3, stride), ops.subsample_grid(full, stride))
    torch.testing.assert_close(
        ops.min_filter(plane, 15, stride), ops.subsample_grid(ops.min_filter(plane, 15), stride)
    )


@pytest.mark.parametrize("stride", [2, 3, 4])
@pytest.mark.parametrize(("height", "width"), [(44, 60), (45, 61), (46, 62), (47, 63)])
def test_grid_upsampling_is_bilinear_by_the_stride_cut_to_the_frame(stride, height, width):
    # Every size residue mod 4, including the one where stride × the grid is a row and a column short.
    grid = ops.subsample_grid(torch.rand(2, 1, height, width), stride)
    ours = grid_to_frame(grid, stride, height, width)
    assert ours.shape == (2, 1, height, width)
    padded = F.pad(grid, (0, 1, 0, 1), mode="replicate")
    theirs = torch.nn.functional.interpolate(
        padded, scale_factor=stride, mode="bilinear", align_corners=False
    )
    # torch places the samples at a float32 1/stride (for 3 not exact: about 1e-6 of a step off).
    torch.testing.assert_close(ours, theirs[..., :height, :width], atol=3e-7 if stride != 3 else 2e-6, rtol=0)


def test_grey_guide_is_the_bt601_luma_of_physics_and_of_the_frame_path():
    frame = hazy_scene(40, 56, seed=6)
    got = ops.grey(_image(frame))[0, 0].numpy()
    np.testing.assert_allclose(got, physics.luma(frame / 255.0), atol=3e-7, rtol=0)
    # The device graph's guide: the integer luma in thousandths.
    levels = torch.from_numpy(frame).permute(2, 0, 1)[None].to(torch.float32)
    np.testing.assert_allclose(got, (ops.luma_permille(levels) / 255000.0)[0, 0].numpy(), atol=3e-7, rtol=0)


@pytest.mark.parametrize(("radius", "eps"), [(3, 1e-2), (20, 1e-3)])
def test_exact_guided_filter_is_kornias_guided_blur(radius, eps):
    # Our separable box means against kornia's guided filter (reflect-101 borders, separable windows):
    # the same filter, so the same output to float32 rounding. With subsample > 1 the two differ by
    # design: ours samples the grid from (s − 1) // 2 as the device graph does, kornia from 0.
    kornia = pytest.importorskip("kornia")
    image = _image(hazy_scene(61, 83, seed=7))
    guide = ops.grey(image)
    src = torch.rand(2, 1, 61, 83, generator=torch.Generator().manual_seed(radius))
    ours = ops.guided_filter(guide, src, radius, eps, 1)
    theirs = kornia.filters.guided_blur(
        guide.expand(2, -1, -1, -1), src, 2 * radius + 1, eps, "reflect", 1, separable=True
    )
    torch.testing.assert_close(ours, theirs, atol=2e-5, rtol=0)
