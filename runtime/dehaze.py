"""Dehazing on the device: the exported graph in onnxruntime, and `fogsight dehaze`."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import NamedTuple

import cv2
import numpy as np

from .errors import FogsightError
from .images import read_image, write_image
from .models import resolve_model
from .params import DehazeParams, load_params
from .session import first_line, open_session


class Dehazed(NamedTuple):
    restored: np.ndarray  # (H, W, 3) uint8 RGB
    transmission: np.ndarray  # (H, W) float32 in [0, 1]
    atmospheric_light: np.ndarray  # (3,) float32 RGB in [0, 1]
    dark_channel: np.ndarray  # (H, W) float32 in [0, 1]


class Dehazer:
    """One dehazing session. The parameters are graph inputs: the model's stamped defaults unless
    `params` overrides them."""

    def __init__(self, model: str | Path, threads: int | None = None, params: DehazeParams | None = None):
        self.session, self.metadata = open_session(model, "dehaze", threads)
        self.params = params or DehazeParams(**self.metadata.defaults("param"))
        self._param_feed = self.metadata.feed("param", self.params)
        self.min_side = self.metadata.min_side

    def __call__(self, frame: np.ndarray) -> Dehazed:
        if frame.dtype != np.uint8 or frame.ndim != 3 or frame.shape[2] != 3:
            raise FogsightError(f"frame must be (H, W, 3) uint8 RGB, got {frame.shape} {frame.dtype}")
        if min(frame.shape[:2]) < self.min_side:
            raise FogsightError(
                f"frame is {frame.shape[1]}×{frame.shape[0]} px; the dehazing graph needs at least "
                f"{self.min_side} px on each side"
            )
        feed = {self.metadata.frame: np.ascontiguousarray(frame), **self._param_feed}
        planes, *rest = self.session.run(list(Dehazed._fields), feed)
        # The graph leaves the restored frame planar: OpenCV interleaves it for the display.
        return Dehazed(cv2.merge(list(planes)), *rest)


def _unique_stem(path: Path, taken: set[str]) -> str:
    stem, n = path.stem, 2
    while stem in taken:
        stem, n = f"{path.stem}-{n}", n + 1
    taken.add(stem)
    return stem


def _as_grey8(plane: np.ndarray) -> np.ndarray:
    return (np.clip(plane, 0.0, 1.0) * 255.0 + 0.5).astype(np.uint8)


def dehaze_files(
    inputs: list[str],
    out: str | Path,
    *,
    params: str | None = None,
    model: str | None = None,
    maps: bool = False,
    threads: int | None = None,
) -> int:
    """``fogsight dehaze``: restore each image into ``out``; a failed image is reported in one line and
    the others are written (exit status 2 if any failed)."""
    chosen = load_params(params) if params else None
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise FogsightError(f"--out {out} is a file, not a folder")
    dehazer = Dehazer(resolve_model("dehaze", model), threads, chosen)
    out.mkdir(parents=True, exist_ok=True)
    print(
        f"dehazing with W_d={dehazer.params.W_d:g} omega={dehazer.params.omega:g} t0={dehazer.params.t0:g}",
        file=sys.stderr,
    )
    failed: list[str] = []
    taken: set[str] = set()
    for name in inputs:
        source = Path(name)
        try:
            result = dehazer(read_image(source))
            stem = _unique_stem(source, taken)
            write_image(out / f"{stem}.png", result.restored)
            if maps:
                write_image(out / f"{stem}_transmission.png", _as_grey8(result.transmission))
                write_image(out / f"{stem}_dark.png", _as_grey8(result.dark_channel))
        except FogsightError as error:
            failed.append(name)
            print(f"fogsight: {error}", file=sys.stderr)
            continue
        except Exception as error:  # onnxruntime's own failures (e.g. out of memory) end this image only
            failed.append(name)
            print(f"fogsight: {source}: dehazing failed ({first_line(error)})", file=sys.stderr)
            continue
        light = " ".join(f"{v:.3f}" for v in result.atmospheric_light)
        print(f"{source} -> {out / (stem + '.png')}  A = ({light})")
    done = len(inputs) - len(failed)
    summary = f"dehazed {done} of {len(inputs)} images into {out}"
    print(summary + (f"; failed: {', '.join(failed)}" if failed else ""), file=sys.stderr)
    return 2 if failed else 0
