"""Export of the per-frame visibility graph: dynamic H and W, the camera as scalar inputs, metadata."""

from __future__ import annotations

import functools
from pathlib import Path

import numpy as np
import onnx
import torch

from fogsight.model.visibility import VisibilityResult
from fogsight.model.visibility_module import CAMERA_INPUTS, Visibility, VisibilityFrame
from fogsight.runtime.camera import DEFAULT_CAMERA, Camera
from fogsight.runtime.modelinfo import make_metadata
from fogsight.runtime.version import __version__

from .exporter import OPSET, _save_atomically, export_frame_graph

VISIBILITY_OUTPUTS = VisibilityResult._fields

_SCALAR = {"shape": [], "dtype": "float32"}
_CAMERA_UNITS = {
    "focal_px": "px (alpha, focal length / pixel size)",
    "cx": "px (u0)",
    "cy": "px (v0)",
    "mount_height_m": "m (H)",
    "pitch_deg": "degrees, positive looking down (used until a horizon is found)",
}
_OUTPUTS = {
    "v_h": {**_SCALAR, "units": "px, row of the horizon used (vanishing point, else calibrated)"},
    "vp_score": {**_SCALAR, "units": "lines in the vanishing point's consensus set"},
    "vanishing_point": {"shape": [2], "dtype": "float32", "units": "px, (u, v)"},
    "v_i": {**_SCALAR, "units": "px, row of the inflection point (0 when not valid)"},
    "band": {"shape": [2], "dtype": "int64", "units": "px, first and last column of the band"},
    "band_top": {"shape": [], "dtype": "int64", "units": "px, highest row of the band"},
    "fit_error": {**_SCALAR, "units": "grey levels², mean squared residual of the Koschmieder fit"},
    "road": {**_SCALAR, "units": "grey levels, fitted intrinsic road luminance R"},
    "airlight": {**_SCALAR, "units": "grey levels, fitted A∞"},
    "valid": {"shape": [], "dtype": "bool", "units": "a band and an inflection point were found"},
    "fog": {"shape": [], "dtype": "bool", "units": "valid and v_i > v_h"},
    "k": {**_SCALAR, "units": "1/m, extinction coefficient 2(v_i − v_h)/λ (0 without fog)"},
    "d_vis": {**_SCALAR, "units": "m, meteorological visibility 3/k (+inf without fog)"},
    "profile": {
        "shape": ["height"],
        "dtype": "float32",
        "units": "grey levels, the band's smoothed monotone per-row median searched for the inflection"
        " point; -1 above the band's top and on every row without a band (never NaN)",
    },
}


def visibility_metadata(module: Visibility, camera: Camera) -> dict[str, str]:
    frame = {"shape": ["height", "width", 3], "dtype": "uint8", "layout": "HWC", "channels": "RGB"}
    return make_metadata(
        "visibility",
        __version__,
        OPSET,
        inputs={
            "frame": {**frame, "units": "grey levels 0..255"},
            **{
                name: {**_SCALAR, "units": _CAMERA_UNITS[name], "default": getattr(camera, name)}
                for name in CAMERA_INPUTS
            },
        },
        outputs={name: _OUTPUTS[name] for name in VISIBILITY_OUTPUTS},
        camera=camera.to_dict(),
        hyper=module.hyper_parameters(),
        min_side=module.min_side(),
    )


def export_visibility(out: str | Path, camera: Camera = DEFAULT_CAMERA, **hyper) -> Path:
    """Export the per-frame visibility graph to `out` and check it.

    The camera's values are graph inputs; `camera` only sets the defaults stamped into the metadata
    (the runtime feeds its camera.toml).
    """
    module = Visibility(**hyper)
    model = onnx.load_from_string(_visibility_graph(tuple(sorted(hyper.items()))))
    onnx.helper.set_model_props(model, visibility_metadata(module, camera))
    onnx.checker.check_model(model, full_check=True)
    return _save_atomically(model, Path(out))


def camera_inputs(camera: Camera) -> dict[str, np.ndarray]:
    """The graph's camera inputs for `camera`: {name: 0-d float32 array}."""
    return {name: np.asarray(getattr(camera, name), dtype=np.float32) for name in CAMERA_INPUTS}


@functools.lru_cache(maxsize=4)
def _visibility_graph(hyper: tuple[tuple[str, float | int], ...]) -> bytes:
    """The serialised graph for one set of hyper-parameters, exported once per process."""
    module = VisibilityFrame(Visibility(**dict(hyper)))
    scalars = tuple(torch.from_numpy(v) for v in camera_inputs(DEFAULT_CAMERA).values())
    return export_frame_graph(
        module, scalars, module.visibility.min_side(), list(CAMERA_INPUTS), tuple(VISIBILITY_OUTPUTS)
    )
