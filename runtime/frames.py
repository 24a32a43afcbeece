"""Making any frame a source delivers into the one frame the graphs take: the camera's (H, W, 3) uint8 RGB.

A frame that can be made usable is converted and the conversion is noted (grey, alpha, 16-bit or
float levels, another size: resized to the camera's). A frame that cannot be used raises `BadFrame`
with the reason, which the frame loop writes into that frame's record before going on.
"""

from __future__ import annotations

import cv2
import numpy as np

from .camera import Camera
from .errors import FogsightError
from .images import to_rgb8

# Below this many pixels a side a frame holds no road scene worth resizing to the camera's size.
MIN_SIDE_PX = 16
# Above this a frame is not a camera frame (and would cost seconds to resize); 8K is 33 Mpx.
MAX_PIXELS = 64_000_000


class BadFrame(Exception):
    """A frame that cannot be processed; the message is the record's reason (one line)."""


def conform_frame(image: object, camera: Camera) -> tuple[np.ndarray, str | None]:
    """The camera's (height, width, 3) uint8 RGB frame made from ``image``, and a note of what was done.

    image: a numpy array in RGB channel order, as the sources deliver it: (H, W) grey, (H, W, 1),
        (H, W, 3) RGB or (H, W, 4) RGBA; uint8, uint16 or float in [0, 1].
    Returns (frame, note): note is None when the frame was used as it came.
    Raises BadFrame for an empty, tiny, huge, blank (one grey level) or unreadable frame.
    """
    if image is None:
        raise BadFrame("no image")
    if not isinstance(image, np.ndarray):
        raise BadFrame(f"not an image array ({type(image).__name__})")
    if image.ndim < 2 or image.ndim > 3:
        plural = "" if image.ndim == 1 else "s"
        raise BadFrame(f"not an image: {image.ndim} dimension{plural} (shape {image.shape})")
    if image.size == 0:
        raise BadFrame(f"empty frame (shape {image.shape})")
    height, width = image.shape[:2]
    if min(height, width) < MIN_SIDE_PX:
        raise BadFrame(f"frame is {width}×{height} px; needs at least {MIN_SIDE_PX} px a side")
    if height * width > MAX_PIXELS:
        raise BadFrame(f"frame is {width}×{height} px, more than {MAX_PIXELS // 1_000_000} Mpx")
    notes = []
    channels = 1 if image.ndim == 2 else image.shape[2]
    if channels in (1, 2):
        notes.append("grey frame used as RGB")
    elif channels == 4:
        notes.append("alpha channel dropped")
    if image.dtype == np.uint16:
        notes.append("16-bit levels scaled to 8 bit")
    elif image.dtype in (np.float32, np.float64):
        notes.append("float levels scaled to 8 bit")
    try:
        rgb = to_rgb8(image, "frame", order="rgb")
    except FogsightError as error:
        raise BadFrame(str(error).removeprefix("frame: ")) from None
    low, high, _, _ = cv2.minMaxLoc(rgb.reshape(height, -1))  # fast on an 8K frame, unlike numpy's
    if low == high:  # one grey level: nothing to measure (a covered lens, a dead or blinded sensor)
        raise BadFrame(f"blank frame: {_blank(int(low))}")
    if (width, height) != (camera.width, camera.height):
        # INTER_AREA averages when shrinking (no aliasing of lane markings); bilinear when enlarging.
        shrink = width * height > camera.width * camera.height
        rgb = cv2.resize(
            rgb,
            (camera.width, camera.height),
            interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR,
        )
        note = f"resized from {width}×{height} to the camera's {camera.width}×{camera.height}"
        aspect = camera.width / camera.height
        if abs(width / height - aspect) > 0.01 * aspect:
            note += " (another aspect ratio: the camera geometry does not hold exactly)"
        notes.append(note)
    return rgb, "; ".join(notes) or None


def _blank(level: int) -> str:
    if level == 0:
        return "all black (covered lens or no signal?)"
    if level == 255:
        return "all white (overexposed or blinded sensor?)"
    return f"every pixel is {level}"
