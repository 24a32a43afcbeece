"""The forward camera: pinhole intrinsics, mount height and pitch, and the flat-world road geometry.

Conventions (Hautière et al. 2006, Negru & Nedevschi 2014):

* image rows ``v`` grow downwards and are indexed at pixel centres (row ``v`` covers ``[v - 0.5, v + 0.5]``);
* ``alpha`` (``focal_px``) is the focal length divided by the pixel size, in pixels (square pixels);
* ``(u0, v0) = (cx, cy)`` is the principal point;
* ``theta`` (``pitch_deg``) is the angle between the optical axis and the horizontal, positive looking
  down; ``H`` (``mount_height_m``) is the height of the optical centre above the road.

On a flat road the horizon row is ``v_h = v0 - alpha * tan(theta)`` and a road point imaged in row
``v > v_h`` lies at ``d = lambda / (v - v_h)`` with ``lambda = alpha * H / cos(theta)``. This ``d`` is the
depth along the optical axis, which is the same for every road point of one row; it is the distance
the visibility model works with. A fog whose extinction coefficient is ``k`` puts the inflection point
of the road's intensity-versus-row curve at ``v_i = v_h + k * lambda / 2``, so ``k = 2 (v_i - v_h) /
lambda`` and the meteorological visibility is ``d_vis = 3 / k``.

The pitch in ``camera.toml`` is the mounting pitch, used until a horizon is found in the image; once
``v_h`` is known, the pitch is taken from it (``pitch_from_horizon``), which also follows the small
pitch changes of a moving car.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields
from pathlib import Path
from typing import NamedTuple

import numpy as np

from . import physics
from .errors import FogsightError

MAX_PITCH_DEG = 30.0
MAX_MOUNT_HEIGHT_M = 10.0


class Visibility(NamedTuple):
    """Extinction coefficient ``k`` (1/m) and meteorological visibility ``3 / k`` (m)."""

    k: float
    visibility_m: float


_COMMENTS = {
    "focal_px": "alpha = focal length / vertical pixel size, in pixels",
    "cy": "principal point (u0, v0)",
    "mount_height_m": "H, height of the optical centre above the road",
    "pitch_deg": "theta, positive looking down; used until a horizon is found",
    "tone_gamma": "encoding gamma of the frames' levels: 1 linear, 2.2 sRGB (optional, default 1)",
}
TONE_GAMMA_RANGE = (0.5, 3.5)
# Keys camera.toml may leave out, with their default.
_OPTIONAL = {"tone_gamma": 1.0}


def _is_number(value: object) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


@dataclass(frozen=True)
class Camera:
    """A forward camera over a flat road. Invalid values raise ``FogsightError`` naming the key."""

    width: int
    height: int
    focal_px: float
    cx: float
    cy: float
    mount_height_m: float
    pitch_deg: float
    # The encoding of the frames' levels (luminance ∝ level^γ): 1 for linear levels, 2.2 for the sRGB
    # a phone camera delivers. The visibility graph fits Koschmieder's law to luminance.
    tone_gamma: float = 1.0

    def __post_init__(self) -> None:
        for key in ("width", "height"):
            value = getattr(self, key)
            if not isinstance(value, int | np.integer) or isinstance(value, bool):
                raise FogsightError(f"[camera] {key} must be an integer number of pixels (got {value!r})")
            if value <= 0:
                raise FogsightError(f"[camera] {key} must be > 0 (got {value})")
            object.__setattr__(self, key, int(value))
        for key in ("focal_px", "cx", "cy", "mount_height_m", "pitch_deg", "tone_gamma"):
            value = getattr(self, key)
            if not _is_number(value) and not isinstance(value, np.floating | np.integer):
                raise FogsightError(f"[camera] {key} must be a number (got {value!r})")
            value = float(value)
            if not math.isfinite(value):
                raise FogsightError(f"[camera] {key} must be finite (got {value})")
            object.__setattr__(self, key, value)
        if self.focal_px <= 0:
            raise FogsightError(f"[camera] focal_px must be > 0 (got {self.focal_px})")
        if not 0.0 <= self.cx <= self.width:
            raise FogsightError(f"[camera] cx must lie inside the frame, 0..{self.width} (got {self.cx})")
        if not 0.0 <= self.cy <= self.height:
            raise FogsightError(f"[camera] cy must lie inside the frame, 0..{self.height} (got {self.cy})")
        if not 0.0 < self.mount_height_m <= MAX_MOUNT_HEIGHT_M:
            raise FogsightError(
                f"[camera] mount_height_m must be in (0, {MAX_MOUNT_HEIGHT_M:g}] m "
                f"(got {self.mount_height_m})"
            )
        low, high = TONE_GAMMA_RANGE
        if not low <= self.tone_gamma <= high:
            raise FogsightError(f"[camera] tone_gamma must be in [{low:g}, {high:g}] (got {self.tone_gamma})")
        if abs(self.pitch_deg) > MAX_PITCH_DEG:
            raise FogsightError(
                f"[camera] pitch_deg must be within ±{MAX_PITCH_DEG:g} degrees (got {self.pitch_deg})"
            )

    # -- geometry ---------------------------------------------------------------------------------

    @property
    def pitch_rad(self) -> float:
        """The mounting pitch in radians."""
        return math.radians(self.pitch_deg)

    def horizon_row(self, pitch_rad: float | None = None) -> float:
        """``v_h = v0 - alpha * tan(theta)``, the image row of the horizon (the mounting pitch by default)."""
        theta = self.pitch_rad if pitch_rad is None else pitch_rad
        return float(physics.horizon_row(self.cy, self.focal_px, theta))

    def lam(self, pitch_rad: float | None = None) -> float:
        """``lambda = alpha * H / cos(theta)`` in pixel·metres (the mounting pitch by default)."""
        theta = self.pitch_rad if pitch_rad is None else pitch_rad
        return float(physics.lam(self.focal_px, self.mount_height_m, theta))

    def pitch_from_horizon(self, v_h: float) -> float:
        """The pitch ``theta = atan((v0 - v_h) / alpha)`` in radians that puts the horizon at row ``v_h``."""
        return float(physics.pitch_from_horizon(self.cy, self.focal_px, v_h))

    def distance(self, v, v_h: float | None = None):
        """Flat-world distance ``d = lambda / (v - v_h)`` in metres of the road imaged in row(s) ``v``.

        ``lambda`` uses the pitch that puts the horizon at ``v_h`` (the mounting horizon by default).
        Rows at or above the horizon see no road and get ``inf``. A scalar row gives a float, an array
        of rows an array.
        """
        if v_h is None:
            v_h = self.horizon_row()
        return physics.road_distance(v, v_h, self.lam(self.pitch_from_horizon(v_h)))

    def row_of_distance(self, d_m: float, v_h: float | None = None) -> float:
        """The image row ``v = v_h + lambda / d`` of the road at ``d_m`` metres (inverse of ``distance``)."""
        if v_h is None:
            v_h = self.horizon_row()
        return float(physics.road_row(d_m, v_h, self.lam(self.pitch_from_horizon(v_h))))

    def visibility_from_inflection(self, v_i: float, v_h: float) -> Visibility:
        """``k = 2 (v_i - v_h) / lambda`` and ``d_vis = 3 / k = 3 lambda / (2 (v_i - v_h))``.

        ``theta`` (hence ``lambda``) is taken from ``v_h``. An inflection row that is not below the
        horizon has no meaning in this model and raises ``ValueError``.
        """
        if not (math.isfinite(v_i) and math.isfinite(v_h)):
            raise ValueError(f"inflection row and horizon row must be finite (got v_i={v_i}, v_h={v_h})")
        if v_i <= v_h:
            raise ValueError(
                f"the inflection row must lie below the horizon (v_i={v_i:.2f} <= v_h={v_h:.2f})"
            )
        lam = self.lam(self.pitch_from_horizon(v_h))
        k = float(physics.extinction_from_inflection(v_i, v_h, lam))
        return Visibility(k=k, visibility_m=physics.visibility_from_extinction(k))

    # -- serialisation ----------------------------------------------------------------------------

    def to_dict(self) -> dict:
        """The seven keys and their values, as in ``camera.toml``."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def to_toml(self) -> str:
        """The ``[camera]`` table as ``load_camera`` reads it."""
        lines = ["[camera]"]
        for key, value in self.to_dict().items():
            text = f"{key} = {value!r}"
            comment = _COMMENTS.get(key)
            lines.append(f"{text:<23} # {comment}" if comment else text)
        return "\n".join(lines) + "\n"


DEFAULT_CAMERA = Camera(
    width=640, height=480, focal_px=760.0, cx=320.0, cy=240.0, mount_height_m=1.35, pitch_deg=4.0
)

_KEYS = tuple(f.name for f in fields(Camera))


def camera_from_mapping(table: dict, source: str = "camera") -> Camera:
    """A ``Camera`` from the ``[camera]`` table's mapping; every key required, no unknown keys."""
    table = {**_OPTIONAL, **table}
    missing = [key for key in _KEYS if key not in table]
    if missing:
        raise FogsightError(f"{source}: [camera] is missing the key {missing[0]!r}")
    unknown = sorted(set(table) - set(_KEYS))
    if unknown:
        raise FogsightError(
            f"{source}: [camera] has an unknown key {unknown[0]!r} (known: {', '.join(_KEYS)})"
        )
    for key in ("width", "height"):
        if not isinstance(table[key], int) or isinstance(table[key], bool):
            raise FogsightError(f"{source}: [camera] {key} must be an integer (got {table[key]!r})")
    for key in _KEYS[2:]:
        if not _is_number(table[key]):
            raise FogsightError(f"{source}: [camera] {key} must be a number (got {table[key]!r})")
    try:
        return Camera(**{key: table[key] for key in _KEYS})
    except FogsightError as error:
        raise FogsightError(f"{source}: {error}") from None


def load_camera(path: str | Path) -> Camera:
    """Read ``camera.toml``; any problem is a one-line ``FogsightError`` naming the file and key."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise FogsightError(f"{path}: camera file not found") from None
    except IsADirectoryError:
        raise FogsightError(f"{path}: is a folder, not a camera file") from None
    except (OSError, UnicodeDecodeError) as error:
        raise FogsightError(f"{path}: cannot read the camera file ({error})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as error:
        raise FogsightError(f"{path}: not valid TOML ({error})") from None
    table = data.get("camera")
    if not isinstance(table, dict):
        raise FogsightError(f"{path}: no [camera] table")
    return camera_from_mapping(table, str(path))


def save_camera(camera: Camera, path: str | Path) -> Path:
    """Write ``camera.to_toml()`` to ``path`` and return the path."""
    path = Path(path)
    try:
        path.write_text(camera.to_toml(), encoding="utf-8")
    except OSError as error:
        raise FogsightError(f"{path}: cannot write the camera file ({error})") from None
    return path
