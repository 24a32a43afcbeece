"""Helpers shared by the frame-loop tests: a small camera (cheap frames), synthetic frames, image
folders and MP4 files written to disk, and a JSON Lines reader that refuses NaN."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np

from fogsight.mobile_stub.synth import SynthDrive
from fogsight.runtime.camera import Camera, save_camera

# A 160×120 camera: the default one scaled by 1/4, so a frame costs ~15 ms in the visibility graph.
SMALL = Camera(width=160, height=120, focal_px=190.0, cx=80.0, cy=60.0, mount_height_m=1.35, pitch_deg=4.0)

# The keys every record has (the list, plus the reason of a status and the note of a frame).
RECORD_KEYS = {
    "frame",
    "t",
    "status",
    "reason",
    "fog",
    "category",
    "visibility_m",
    "visibility_at_least_m",
    "visibility_low_m",
    "visibility_high_m",
    "speed_ms",
    "speed_kmh",
    "braking_distance_m",
    "braking_time_s",
    "horizon_row",
    "inflection_row",
    "k",
    "consensus",
    "fade",
    "latency_ms",
    "dropped",
    "note",
}


def synth_frames(count: int, k: float = 0.05, camera: Camera = SMALL, seed: int = 0) -> list[np.ndarray]:
    """``count`` frames of a generated foggy drive, (H, W, 3) uint8 RGB."""
    return [rgb for _, rgb, _ in SynthDrive(camera, k, count, seed=seed)]


def write_rgb(path: Path, rgb: np.ndarray) -> Path:
    """Write an RGB (or grey, or 16-bit) array as an image file."""
    image = cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR) if rgb.ndim == 3 and rgb.shape[2] == 3 else rgb
    assert cv2.imwrite(str(path), image), path
    return path


def write_folder(folder: Path, frames: list[np.ndarray], camera: Camera | None = SMALL) -> Path:
    """frame_00000.png, ... and (unless camera is None) camera.toml."""
    folder.mkdir(parents=True, exist_ok=True)
    for i, rgb in enumerate(frames):
        write_rgb(folder / f"frame_{i:05d}.png", rgb)
    if camera is not None:
        save_camera(camera, folder / "camera.toml")
    return folder


def write_mp4(path: Path, frames: list[np.ndarray], fps: float = 10.0) -> Path:
    """An MP4 (mp4v) of RGB frames."""
    height, width = frames[0].shape[:2]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), fps, (width, height))
    assert writer.isOpened()
    for rgb in frames:
        writer.write(cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    writer.release()
    return path


def _no_constant(name: str):
    raise AssertionError(f"a record holds {name}: JSON has no NaN or Infinity")


def read_jsonl(path: Path) -> list[dict]:
    """The records of a JSON Lines file; fails on NaN/Infinity and on a line that is not an object."""
    records = []
    for line in Path(path).read_text(encoding="utf-8").splitlines():
        record = json.loads(line, parse_constant=_no_constant)
        assert isinstance(record, dict), line
        records.append(record)
    return records
