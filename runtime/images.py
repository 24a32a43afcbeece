"""Reading images from disk into the one frame format the graphs take: (H, W, 3) uint8 RGB."""

from __future__ import annotations

import os
from pathlib import Path

import cv2
import numpy as np

from .errors import FogsightError

# OpenCV's decoders print their own warnings for broken files; ours say it in one line instead.
cv2.utils.logging.setLogLevel(cv2.utils.logging.LOG_LEVEL_SILENT)
# FFmpeg (OpenCV's video backend) logs on its own ("moov atom not found", "header damaged"); quiet it
# (AV_LOG_QUIET) unless the user asked for its log. Read when the backend first starts, so set here.
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")

_JPEG_START, _JPEG_END = b"\xff\xd8", b"\xff\xd9"
_PNG_SIGNATURE, _PNG_END = b"\x89PNG\r\n\x1a\n", b"IEND"


def to_rgb8(image: np.ndarray, source: str = "image", order: str = "bgr") -> np.ndarray:
    """Any decoded image (grey, grey+alpha, colour, colour+alpha; 8 or 16 bit; float in [0, 1]) →
    (H, W, 3) uint8 RGB.

    order: the channel order of a colour image, "bgr" as OpenCV decodes it or "rgb" as numpy callers
    hold it. 16-bit levels are scaled by 255/65535 and rounded; alpha is dropped (frames have no
    transparency).
    """
    if image.ndim not in (2, 3) or image.size == 0:
        raise FogsightError(f"{source}: empty image (shape {image.shape})")
    if image.dtype == np.uint16:
        image = ((image.astype(np.uint32) * 255 + 32767) // 65535).astype(np.uint8)
    elif image.dtype in (np.float32, np.float64):
        image = (np.clip(np.nan_to_num(image), 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)
    elif image.dtype != np.uint8:
        raise FogsightError(f"{source}: unsupported pixel type {image.dtype}")
    if image.ndim == 2 or image.shape[2] == 1:
        return np.ascontiguousarray(np.repeat(image.reshape(image.shape[0], image.shape[1], 1), 3, axis=2))
    channels = image.shape[2]
    if channels == 2:  # grey + alpha
        return np.ascontiguousarray(np.repeat(image[:, :, :1], 3, axis=2))
    if channels == 3:
        return np.ascontiguousarray(image) if order == "rgb" else cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    if channels == 4:
        return cv2.cvtColor(image, cv2.COLOR_RGBA2RGB if order == "rgb" else cv2.COLOR_BGRA2RGB)
    raise FogsightError(f"{source}: unsupported number of channels {channels}")


def decode_image(path: str | Path) -> np.ndarray:
    """Decode an image file as it is stored (OpenCV's BGR order, any depth and channel count);
    FogsightError in one line when it cannot be had."""
    path = Path(path)
    if not path.exists():
        raise FogsightError(f"{path}: no such file")
    if path.is_dir():
        raise FogsightError(f"{path}: is a folder, not an image")
    try:
        data = path.read_bytes()
    except OSError as error:
        raise FogsightError(f"{path}: cannot read ({error.strerror})") from None
    if not data:
        raise FogsightError(f"{path}: empty file")
    # The decoders fill a truncated JPEG with grey and say nothing to the caller: catch it here.
    if data.startswith(_JPEG_START) and _JPEG_END not in data[-64:]:
        raise FogsightError(f"{path}: truncated JPEG (no end-of-image marker)")
    if data.startswith(_PNG_SIGNATURE) and _PNG_END not in data[-16:]:
        raise FogsightError(f"{path}: truncated PNG (no IEND chunk)")
    image = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise FogsightError(f"{path}: not a readable image (corrupt or unsupported format)")
    return image


def read_image(path: str | Path) -> np.ndarray:
    """Read an image file as (H, W, 3) uint8 RGB; FogsightError in one line when it cannot be had."""
    return to_rgb8(decode_image(path), str(path))


def bgr_to_rgb_order(image: np.ndarray) -> np.ndarray:
    """Swap a decoded colour image's channels from B, G, R(, A) to R, G, B(, A); depth unchanged."""
    if image.ndim == 3 and image.shape[2] in (3, 4):
        return np.ascontiguousarray(image[..., [2, 1, 0, 3][: image.shape[2]]])
    return image


def write_image(path: str | Path, rgb: np.ndarray) -> None:
    """Write an (H, W, 3) RGB or (H, W) grey uint8 image; the format follows the suffix."""
    path = Path(path)
    bgr = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR) if rgb.ndim == 3 else rgb
    if not cv2.imwrite(str(path), bgr):
        raise FogsightError(f"{path}: cannot write the image")
