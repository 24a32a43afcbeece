"""Thin nn.Modules over the ops: they store hyper-parameters (Python ints/floats) and call the op."""

from __future__ import annotations

import torch
from torch import nn

from . import dehaze as ops


class Dehaze(nn.Module):
    """Dehazing of one float image for P parameter rows (the PSO's batched fitness).

    forward(image (1, 3, H, W) float in [0, 1] RGB, w_d (P,), omega (P,), t0 (P,)) → ops.DehazeResult.
    """

    def __init__(self, patch: int = 3, radius: int = 20, eps: float = 1e-3, subsample: int = 4):
        super().__init__()
        if patch < 1 or patch % 2 == 0:
            raise ValueError(f"patch must be a positive odd number of pixels, got {patch}")
        if radius < 1 or subsample < 1 or eps <= 0:
            raise ValueError(
                f"guided filter needs radius ≥ 1, subsample ≥ 1, eps > 0; got {radius}, {subsample}, {eps}"
            )
        self.patch, self.radius, self.eps, self.subsample = patch, radius, eps, subsample

    def hyper_parameters(self) -> dict[str, float | int]:
        return {"patch": self.patch, "radius": self.radius, "eps": self.eps, "subsample": self.subsample}

    def min_side(self) -> int:
        """Smallest frame side the graph runs on (the guided filter's reflect padding)."""
        return ops.guided_filter_min_side(self.radius, self.subsample)

    def forward(self, image: torch.Tensor, w_d: torch.Tensor, omega: torch.Tensor, t0: torch.Tensor):
        return ops.dehaze(image, w_d, omega, t0, self.patch, self.radius, self.eps, self.subsample)

    def transmission(self, image: torch.Tensor, w_d: torch.Tensor, omega: torch.Tensor):
        """forward without the recovery: (transmission (P, 1, H, W), light (P, 3), dark (1, 1, H, W))."""
        return ops.refined_transmission(image, w_d, omega, self.patch, self.radius, self.eps, self.subsample)


class DehazeFrame(nn.Module):
    """The exported device graph: the camera's uint8 frame in, the restored uint8 frame out.

    forward(frame (H, W, 3) uint8 RGB, w_d (), omega (), t0 ()) →
        restored (3, H, W) uint8 RGB planes (the device interleaves them), transmission (H, W) float32,
        atmospheric_light (3,) float32, dark_channel (H, W) float32.
    """

    def __init__(self, dehaze: Dehaze):
        super().__init__()
        self.dehaze = dehaze

    def forward(self, frame: torch.Tensor, w_d: torch.Tensor, omega: torch.Tensor, t0: torch.Tensor):
        d = self.dehaze
        restored, transmission, light, dark = ops.dehaze_frame(
            frame, w_d.reshape(1), omega.reshape(1), t0.reshape(1), d.patch, d.radius, d.eps, d.subsample
        )
        # reshape, not indexing: onnxruntime copies a Gather.
        return restored, transmission, light.reshape(3), dark


class FadeFrame(nn.Module):
    """The exported fog-density graph: the camera's uint8 frame in, its FADE density out.

    forward(frame (H, W, 3) uint8 RGB) → () float32, larger = foggier.
    """

    def __init__(self, fade: nn.Module):
        super().__init__()
        self.fade = fade

    def forward(self, frame: torch.Tensor) -> torch.Tensor:
        return self.fade(frame.permute(2, 0, 1).unsqueeze(0)).reshape(())
