"""Thin nn.Modules over the visibility ops: they store the hyper-parameters and call the op."""

from __future__ import annotations

import torch
from torch import nn

from fogsight.runtime.spec import VISIBILITY

from . import visibility as ops

# The camera's scalars, in the order of the graph inputs after the frame (the keys of camera.toml),
# as the graph's spec declares them.
CAMERA_INPUTS = VISIBILITY.scalar_keys("camera")


class Visibility(nn.Module):
    """Fog detection and visibility on one frame, the camera given as 0-d float32 tensors (the
    tone gamma optional: None is linear levels).

    The camera is an input, not a stored constant: the frame's H and W are dynamic too, so one model
    serves any camera.toml, and a recalibration needs no re-export.

    forward(frame (H, W, 3) uint8 RGB, focal_px (), cx (), cy (), mount_height_m (), pitch_deg ())
        → ops.VisibilityResult.
    """

    def __init__(self, **hyper):
        super().__init__()
        unknown = sorted(set(hyper) - set(ops.Hyper._fields))
        if unknown:
            raise ValueError(f"unknown visibility hyper-parameter {unknown[0]!r}")
        self.hyper = ops.Hyper(**hyper)
        h = self.hyper
        sizes = (
            "hysteresis_rounds",
            "theta_bins",
            "rho_bins",
            "lines",
            "seed_rows",
            "band_width",
            "band_windows",
            "candidates",
        )
        for name in sizes:
            if not isinstance(getattr(h, name), int) or getattr(h, name) < 1:
                raise ValueError(f"{name} must be a whole number ≥ 1, got {getattr(h, name)!r}")
        if h.peak_window < 1 or h.peak_window % 2 == 0:
            raise ValueError(f"peak_window must be a positive odd number of bins, got {h.peak_window}")
        if h.band_windows % 2 == 0:
            raise ValueError(f"band_windows must be odd (the central window decides), got {h.band_windows}")
        if h.lines < 2:
            raise ValueError(f"lines must be ≥ 2 (a vanishing point needs a pair), got {h.lines}")
        if h.deriche_alpha <= 0 or not 0 < h.canny_low <= h.canny_high:
            raise ValueError("Canny-Deriche needs alpha > 0 and 0 < canny_low ≤ canny_high")
        if h.vote_spread < 0 or 2 * h.vote_spread + 1 > h.theta_bins:
            raise ValueError(f"vote_spread must be in 0..{(h.theta_bins - 1) // 2}, got {h.vote_spread}")
        if h.profile_sigma <= 0 or h.band_slack < 0:
            raise ValueError("profile_sigma must be > 0 and band_slack ≥ 0")

    def hyper_parameters(self) -> dict[str, float | int]:
        return self.hyper._asdict()

    def min_side(self) -> int:
        """Smallest frame side the graph runs on."""
        return self.hyper.min_side()

    def forward(
        self,
        frame: torch.Tensor,
        focal_px: torch.Tensor,
        cx: torch.Tensor,
        cy: torch.Tensor,
        mount_height_m: torch.Tensor,
        pitch_deg: torch.Tensor,
        tone_gamma: torch.Tensor | None = None,
    ) -> ops.VisibilityResult:
        return ops.estimate_visibility(
            frame, focal_px, cx, cy, mount_height_m, pitch_deg, tone_gamma, hyper=self.hyper
        )


class VisibilityFrame(nn.Module):
    """The exported device graph: the camera's uint8 frame and its camera.toml values in, the
    per-frame estimate out, as a flat tuple in the order of ops.VisibilityResult's fields.

    forward(frame (H, W, 3) uint8 RGB, focal_px, cx, cy, mount_height_m, pitch_deg, tone_gamma
        (all () float32))
        → v_h, vp_score, vanishing_point (2,), v_i, band (2,) int64, band_top int64, fit_error, road,
        airlight, valid bool, fog bool, ambiguous bool, k, d_vis, profile (H,) (the others () float32).
    """

    def __init__(self, visibility: Visibility):
        super().__init__()
        self.visibility = visibility

    def forward(self, frame, focal_px, cx, cy, mount_height_m, pitch_deg, tone_gamma):
        return tuple(self.visibility(frame, focal_px, cx, cy, mount_height_m, pitch_deg, tone_gamma))
