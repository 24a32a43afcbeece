"""The device-graph form: the camera's uint8 frame in, the restored uint8 planes out (`dehaze_frame`,
exported by `fogsight export dehaze`), on integer levels with fewer full-frame passes; and the
conversions between camera frames and the float images of the tuning path."""

from __future__ import annotations

import torch
import torch.ao.quantization.fx._decomposed  # registers the quantized_decomposed ops (scaled_levels)

from .chain import transmission_and_light
from .equations import _LUMA_PERMILLE, T0_FLOOR, channel_min, max_filter


def frame_to_image(frame: torch.Tensor) -> torch.Tensor:
    """Camera frame to model image.

    Args:
        frame: (H, W, 3) uint8, RGB.
    Returns:
        (1, 3, H, W) float32 in [0, 1].
    """
    return frame.permute(2, 0, 1).unsqueeze(0).to(torch.float32) / 255.0


def image_to_frame(image: torch.Tensor) -> torch.Tensor:
    """(..., 3, H, W) float already clamped to [0, 1] → (..., H, W, 3) uint8, rounded half up:
    floor(255·x + 0.5) (the cast truncates, and every value is non-negative)."""
    return (image * 255.0 + 0.5).to(torch.uint8).movedim(-3, -1)


def scaled_levels(levels: torch.Tensor, scale: float) -> torch.Tensor:
    """uint8 levels times a constant, as float32, in one pass: exported as DequantizeLinear (zero point
    0), where a Cast followed by a Mul would cost onnxruntime two full-frame passes (the dehazing graph
    took 12 % less time). onnxruntime's QDQ rewrites then wrap the max pools that read these planes in
    Quantize/DequantizeLinear; that is lossless, as a pool's output is one of its inputs.

    Args:
        levels: uint8, any shape.
    Returns:
        float32 levels·scale, same shape (the same bits as `levels.to(torch.float32) * scale`).
    """
    return torch.ops.quantized_decomposed.dequantize_per_tensor(levels, scale, 0, 0, 255, torch.uint8)


def recover_frame(levels: torch.Tensor, transmission: torch.Tensor, light: torch.Tensor, t0: torch.Tensor):
    """`recover` and `image_to_frame` for one parameter row on integer levels, in fewer full-frame
    passes: 255·J + 0.5 = (255·H − 255·A) / max(t, t0) + 255·A + 0.5, clamped to [0.5, 255.5], truncated.

    Args:
        levels: (1, 3, H, W) the frame's levels 255·H; transmission: (1, 1, H, W);
        light: (1, 3) atmospheric light in levels (255·A); t0: (1,).
    Returns:
        (3, H, W) uint8 RGB planes.
    """
    # One reciprocal and a multiply per plane: in onnxruntime a full-frame Div costs about twice a Mul,
    # so three divisions cost more than the extra pass.
    inverse = 1.0 / torch.maximum(transmission, t0.clamp_min(T0_FLOOR).reshape(1, 1, 1, 1))
    # Plane by plane: onnxruntime's broadcasting of a plane over three channels costs more than three
    # plane-sized operations. The uint8 planes are stacked (a block copy) and left planar: the device
    # interleaves them with OpenCV's merge, faster than onnxruntime's Transpose (and a Concat along the
    # last axis copies one byte at a time).
    channels = []
    for c in range(3):
        a = light[:, c].reshape(1, 1, 1, 1)
        plane = ((levels[:, c : c + 1] - a) * inverse + (a + 0.5)).clamp(0.5, 255.5)
        channels.append(plane.to(torch.uint8))
    return torch.cat(channels, dim=1).reshape(3, levels.shape[2], levels.shape[3])


def dehaze_frame(
    frame: torch.Tensor,
    w_d: torch.Tensor,
    omega: torch.Tensor,
    t0: torch.Tensor,
    patch: int = 3,
    radius: int = 20,
    eps: float = 1e-3,
    subsample: int = 4,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """The same chain on the camera's frame (the device graph), for one parameter row.

    The channel minimum, the grey levels and the guide are taken on the integer levels (exact, fewer
    passes); the result equals `dehaze(frame_to_image(frame), ...)` followed by `image_to_frame`.

    Args:
        frame: (H, W, 3) uint8 RGB.
        w_d, omega, t0: (1,).
    Returns:
        restored (3, H, W) uint8 RGB planes, transmission (H, W), atmospheric light (1, 3), dark
        channel (H, W).
    """
    height, width = frame.shape[0], frame.shape[1]
    # Everything in levels 0..255: the transmission is a ratio, so only the outputs are rescaled. The
    # planes stay uint8 (a quarter of the memory traffic) and each op promotes what it reads.
    planes = frame.permute(2, 0, 1).unsqueeze(0)
    # The dark channel straight in [0, 1]: x / −255 is exactly −(x / 255), so the one division both
    # scales and negates for the max filter, and a single negation after it gives the output.
    # The (H, W) outputs are reshaped before their last op, and the 4D views the rest of the graph
    # reads are taken from them: onnxruntime copies a reshape that produces a graph output.
    dark = -max_filter(channel_min(planes).to(torch.float32) / -255.0, patch).reshape(height, width)
    # −299 R, −587 G, −114 B: their sum is minus the luma (the split, Otsu's levels and, scaled, the
    # guide), and their max filters on the grid are −299, −587, −114 times each channel's min filter
    # (exact integers): one set of products serves both, and no negation pass is needed.
    weighted = [scaled_levels(planes[:, c : c + 1], -w) for c, w in enumerate(_LUMA_PERMILLE)]
    negated_luma = weighted[0] + weighted[1] + weighted[2]
    grid_minimum = torch.cat(
        [max_filter(x, patch, subsample) / -w for x, w in zip(weighted, _LUMA_PERMILLE, strict=True)],
        dim=1,
    )
    transmission, light = transmission_and_light(
        frame.reshape(height * width, 3),
        dark.reshape(1, 1, height, width),
        negated_luma,
        # The guided filter is scale-invariant when ε scales with the square of the guide: guiding
        # by −luma (−255000 × the grey image) with ε·255000² gives the same q up to rounding and
        # saves the full-frame pass that would rescale it.
        negated_luma,
        grid_minimum,
        w_d,
        omega,
        radius,
        eps * 255000.0**2,
        subsample,
        255.0,
        negated_luma=True,
    )
    transmission = transmission.reshape(height, width).clamp(0.0, 1.0)
    restored = recover_frame(planes, transmission.reshape(1, 1, height, width), light, t0)
    return restored, transmission, light / 255.0, dark
