"""The interface of each exported graph (dehaze, fade, visibility), declared once.

A `GraphSpec` names a graph's inputs and outputs in order, with their shapes ("height" and "width"
are the frame's dynamic sizes), dtypes, layout, channel order and units; its scalar inputs say what
they carry (a dehazing parameter of `DehazeParams`, a value of the camera.toml) with their defaults and
bounds; and it names the hyper-parameters the runtime reads and, where it is fixed, the smallest frame
side. The torch modules take their scalar inputs in this order, the exporter names the graph's inputs
and outputs from it and stamps it into the model's metadata (runtime/modelinfo.py serialises it), and
the runtimes build their feeds and read their outputs from that metadata. The hyper-parameters' values
are the torch module's (model/); the metadata records the ones a model was exported with.

numpy-free and torch-free: this module runs on the device install.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

FRAME = "frame"


@dataclass(frozen=True)
class TensorSpec:
    """One graph input or output. ``shape`` holds ints and the symbolic "height" / "width"."""

    name: str
    shape: tuple[int | str, ...]
    dtype: str
    units: str
    layout: str | None = None  # "HWC" for a frame
    channels: str | None = None  # "RGB"
    range: tuple[float, float] | None = None  # the values' interval, for a normalised plane

    def to_dict(self) -> dict[str, Any]:
        entry: dict[str, Any] = {"name": self.name, "shape": list(self.shape), "dtype": self.dtype}
        entry["units"] = self.units
        for key in ("layout", "channels"):
            if getattr(self, key) is not None:
                entry[key] = getattr(self, key)
        if self.range is not None:
            entry["range"] = list(self.range)
        return entry


@dataclass(frozen=True)
class ScalarInput:
    """A () float32 graph input after the frame. ``source`` is what feeds it ("param": a field of
    `DehazeParams`; "camera": a field of `Camera`, a key of camera.toml) and ``key`` that field."""

    name: str
    source: str
    key: str
    units: str
    default: float | None = None  # None: the default is the camera's at export
    bounds: tuple[float, float] | None = None

    def tensor(self) -> TensorSpec:
        return TensorSpec(self.name, (), "float32", self.units)

    def to_dict(self, default: float) -> dict[str, Any]:
        entry = {**self.tensor().to_dict(), "source": self.source, "key": self.key, "default": default}
        if self.bounds is not None:
            entry["bounds"] = list(self.bounds)
        return entry


@dataclass(frozen=True)
class GraphSpec:
    """A graph's interface: the frame, then ``scalars``, in; ``outputs`` out, in this order."""

    graph: str
    frame: TensorSpec
    scalars: tuple[ScalarInput, ...]
    outputs: tuple[TensorSpec, ...]
    # the hyper-parameters the runtime reads from the metadata (the model's values)
    runtime_hyper: tuple[str, ...] = ()
    # the smallest frame side when fixed by the method; None: from the module's hyper-parameters
    min_side: int | None = None
    notes: dict[str, str] = field(default_factory=dict)  # stamped as they are (e.g. the reference)

    @property
    def input_names(self) -> tuple[str, ...]:
        return (self.frame.name, *(s.name for s in self.scalars))

    @property
    def output_names(self) -> tuple[str, ...]:
        return tuple(o.name for o in self.outputs)

    def scalar_keys(self, source: str) -> tuple[str, ...]:
        return tuple(s.key for s in self.scalars if s.source == source)


def _frame(units: str = "grey levels 0..255") -> TensorSpec:
    return TensorSpec(FRAME, ("height", "width", 3), "uint8", units, layout="HWC", channels="RGB")


def _scalar(name: str, units: str, dtype: str = "float32") -> TensorSpec:
    return TensorSpec(name, (), dtype, units)


def _plane(name: str, units: str) -> TensorSpec:
    return TensorSpec(name, ("height", "width"), "float32", units, range=(0.0, 1.0))


DEHAZE = GraphSpec(
    graph="dehaze",
    frame=_frame(),
    # Padmini & Shankar's PSO search space; defaults ω = 0.95 and t0 = 0.1 as in He et al., W_d = 0.3
    # gives the bright region the larger weight (W_b = 0.7), as in Shiau's weighting.
    scalars=(
        ScalarInput(
            "w_d",
            "param",
            "W_d",
            "weight of the dark region's pixel in the atmospheric light",
            0.3,
            (0.0, 0.5),
        ),
        ScalarInput("omega", "param", "omega", "share of the haze removed", 0.95, (0.0, 0.99)),
        ScalarInput(
            "t0", "param", "t0", "lower bound of the transmission in the recovery", 0.1, (0.0001, 1.0)
        ),
    ),
    outputs=(
        TensorSpec("restored", (3, "height", "width"), "uint8", "grey levels 0..255", "CHW", "RGB"),
        _plane("transmission", "fraction of scene radiance reaching the camera"),
        TensorSpec(
            "atmospheric_light", (3,), "float32", "fraction of full scale", channels="RGB", range=(0.0, 1.0)
        ),
        _plane("dark_channel", "fraction of full scale"),
    ),
)

# FADE trims to whole 8×8 patches and needs at least 16×16 of them.
FADE = GraphSpec(
    graph="fade",
    frame=_frame(),
    scalars=(),
    outputs=(_scalar("fade", "FADE fog density, larger = foggier"),),
    min_side=16,
    notes={"reference": "Choi, You & Bovik 2015; parameters of the pyfade package"},
)

VISIBILITY = GraphSpec(
    graph="visibility",
    frame=_frame(),
    # The camera is an input, not a constant: one model serves any camera.toml.
    scalars=(
        ScalarInput("focal_px", "camera", "focal_px", "px (alpha, focal length / pixel size)"),
        ScalarInput("cx", "camera", "cx", "px (u0)"),
        ScalarInput("cy", "camera", "cy", "px (v0)"),
        ScalarInput("mount_height_m", "camera", "mount_height_m", "m (H)"),
        ScalarInput(
            "pitch_deg",
            "camera",
            "pitch_deg",
            "degrees, positive looking down (used until a horizon is found)",
        ),
        ScalarInput(
            "tone_gamma", "camera", "tone_gamma", "the frames' encoding gamma (1: linear, 2.2: sRGB)"
        ),
    ),
    outputs=(
        _scalar("v_h", "px, row of the horizon used (vanishing point, else calibrated)"),
        _scalar("vp_score", "lines in the vanishing point's consensus set"),
        TensorSpec("vanishing_point", (2,), "float32", "px, (u, v)"),
        _scalar("v_i", "px, row of the inflection point (0 when not valid)"),
        TensorSpec("band", (2,), "int64", "px, first and last column of the band"),
        _scalar("band_top", "px, highest row of the band", "int64"),
        _scalar("fit_error", "grey levels², mean squared residual of the Koschmieder fit"),
        _scalar("road", "grey levels, fitted intrinsic road luminance R"),
        _scalar("airlight", "grey levels, fitted A∞"),
        _scalar("valid", "a band and an inflection point were found", "bool"),
        _scalar("fog", "valid and v_i > v_h", "bool"),
        _scalar(
            "ambiguous",
            "a band into the sky whose best Koschmieder fit has no error minimum: no inflection point,"
            " and no evidence of no fog",
            "bool",
        ),
        _scalar("k", "1/m, extinction coefficient 2(v_i − v_h)/λ (0 without fog)"),
        _scalar("d_vis", "m, meteorological visibility 3/k (+inf without fog)"),
        TensorSpec(
            "profile",
            ("height",),
            "float32",
            "grey levels, the band's smoothed monotone per-row median searched for the inflection"
            " point; -1 above the band's top and on every row without a band (never NaN)",
        ),
    ),
    runtime_hyper=("min_vp_lines",),
)

GRAPHS: dict[str, GraphSpec] = {spec.graph: spec for spec in (DEHAZE, FADE, VISIBILITY)}
