"""Reading images into (H, W, 3) uint8 RGB, and the one-line errors for files that cannot be read."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from fogsight.runtime.errors import FogsightError
from fogsight.runtime.images import read_image, to_rgb8

from ..conftest import hazy_scene


def test_png_round_trip_keeps_rgb_order(tmp_path):
    rgb = hazy_scene(30, 40)
    cv2.imwrite(str(tmp_path / "a.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    np.testing.assert_array_equal(read_image(tmp_path / "a.png"), rgb)


def test_grey_rgba_and_16_bit_become_rgb8():
    grey = np.arange(12, dtype=np.uint8).reshape(3, 4)
    assert to_rgb8(grey).shape == (3, 4, 3) and (to_rgb8(grey)[..., 1] == grey).all()
    bgra = np.zeros((2, 2, 4), np.uint8)
    bgra[..., 0] = 200  # blue
    assert (to_rgb8(bgra)[..., 2] == 200).all() and (to_rgb8(bgra)[..., 0] == 0).all()
    deep = np.full((2, 2), 65535, np.uint16)
    assert (to_rgb8(deep) == 255).all()
    assert (to_rgb8(np.full((2, 2), 257 * 100, np.uint16)) == 100).all()


@pytest.mark.parametrize(
    "content, message",
    [
        (b"", "empty file"),
        (b"not an image at all", "not a readable image"),
    ],
)
def test_unreadable_files_say_why(tmp_path, content, message):
    path = tmp_path / "x.png"
    path.write_bytes(content)
    with pytest.raises(FogsightError, match=message):
        read_image(path)


@pytest.mark.parametrize("suffix", [".jpg", ".png"])
def test_truncated_files_are_refused(tmp_path, suffix):
    ok, encoded = cv2.imencode(suffix, hazy_scene(120, 160))
    assert ok
    path = tmp_path / f"cut{suffix}"
    path.write_bytes(encoded.tobytes()[: len(encoded) // 2])
    with pytest.raises(FogsightError, match="truncated"):
        read_image(path)


def test_missing_file_and_folder(tmp_path):
    with pytest.raises(FogsightError, match="no such file"):
        read_image(tmp_path / "nothing.png")
    with pytest.raises(FogsightError, match="folder"):
        read_image(tmp_path)
