"""A golden-record replay of the app loop: a fixed synthetic drive through `fogsight run`, its JSON
Lines against the reference stored in drive.json (regenerate it with `make golden`, i.e.
`python -m tests.golden.regenerate`, after a change that is meant to change the records).

The drive: fog thickening from none to very dense (k 0 → 0.15) over 60 frames at 25 fps with a
vehicle 40 m ahead, seed 0, seen by the 160×120 camera of camera.toml, every frame processed, with
dehazing and FADE every 10 frames, one onnxruntime thread per session.

What must match, and how closely (TOLERANCES):
* exactly: the frame, its time, status, reason, note, fog flag, fog class shown, dropped frames, the
  speed shown to the driver (km/h in steps of 5) and which values are null;
* within 0.1 % relative: the visibility (and its lower bound), the speed in m/s, the braking distance,
  k; within 0.01 px the tracked horizon and inflection rows; within 0.001 the consensus score;
  within 0.1 % the FADE of the dehazed view (the ONNX FADE matches torch to 1e-4).
The latency is left out: it is the machine's, not the drive's.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

from fogsight.export.cli import main
from fogsight.mobile_stub.overlay import display_speed_kmh

HERE = Path(__file__).resolve().parent
REFERENCE = HERE / "drive.json"
CAMERA = HERE / "camera.toml"
DRIVE = "synth:k=0,k_end=0.15,frames=60,vehicle=40,seed=0,fps=25"
DEHAZE_OPTIONS = ("--dehaze", "--fade-every", "10")

EXACT = ("frame", "t", "status", "reason", "note", "fog", "category", "dropped", "shown_kmh")
TOLERANCES = {  # field: (relative, absolute)
    "visibility_m": (1e-3, 0.0),
    "visibility_at_least_m": (1e-3, 0.0),
    "visibility_low_m": (1e-3, 0.0),
    "visibility_high_m": (1e-3, 0.0),
    "speed_ms": (1e-3, 0.0),
    "speed_kmh": (1e-3, 0.0),
    "braking_distance_m": (1e-3, 0.0),
    "k": (1e-3, 0.0),
    "horizon_row": (0.0, 0.01),
    "inflection_row": (0.0, 0.01),
    "consensus": (0.0, 1e-3),
    "fade": (1e-3, 0.0),
}
COLUMNS = (*EXACT, *TOLERANCES)


def replay(models: dict[str, Path], out: Path, dehaze: bool = True) -> list[dict]:
    """Run the drive through `fogsight run` (the CLI itself) and return its records, reduced."""
    jsonl = Path(out) / ("dehaze.jsonl" if dehaze else "plain.jsonl")
    argv = ["run", DRIVE, "--camera", str(CAMERA), "--jsonl", str(jsonl), "--threads", "1"]
    argv += ["--model", str(models["visibility"])]
    if dehaze:
        argv += [
            *DEHAZE_OPTIONS,
            "--dehaze-model",
            str(models["dehaze"]),
            "--fade-model",
            str(models["fade"]),
        ]
    code = main(argv)
    if code != 0:
        raise AssertionError(f"fogsight {' '.join(argv)} exited with {code}")
    return [reduce(json.loads(line)) for line in jsonl.read_text(encoding="utf-8").splitlines()]


def reduce(record: dict) -> dict:
    """The fields compared: the record less its latency, plus the speed as the driver sees it."""
    speed = record["speed_ms"]
    reduced = {key: record[key] for key in COLUMNS if key != "shown_kmh"}
    reduced["shown_kmh"] = None if speed is None else display_speed_kmh(speed)
    return reduced


def save_reference(records: list[dict], path: Path = REFERENCE) -> None:
    """drive.json: the drive, the columns, one row per record (compact: a few KB)."""
    rows = ",\n".join("    " + json.dumps([r[c] for c in COLUMNS], ensure_ascii=False) for r in records)
    head = json.dumps({"drive": DRIVE, "options": list(DEHAZE_OPTIONS), "columns": list(COLUMNS)})
    path.write_text(head[:-1] + ', "records": [\n' + rows + "\n]}\n", encoding="utf-8")


def load_reference(path: Path = REFERENCE) -> list[dict]:
    data = json.loads(path.read_text(encoding="utf-8"))
    if data["drive"] != DRIVE or data["columns"] != list(COLUMNS):
        raise AssertionError(f"{path} is of another drive or layout: run `make golden`")
    return [dict(zip(COLUMNS, row, strict=True)) for row in data["records"]]


def differences(got: list[dict], expected: list[dict], ignore=()) -> list[str]:
    """Each difference beyond the tolerances, one line each (empty: the replay matches)."""
    lines = []
    if len(got) != len(expected):
        lines.append(f"{len(got)} records, the reference has {len(expected)}")
    for new, old in zip(got, expected, strict=False):
        for key in COLUMNS:
            if key in ignore:
                continue
            a, b = new[key], old[key]
            if key in EXACT or a is None or b is None:
                same = a == b
            else:
                relative, absolute = TOLERANCES[key]
                same = math.isclose(a, b, rel_tol=relative, abs_tol=absolute)
            if not same:
                lines.append(f"frame {old['frame']}: {key} {b!r} in the reference, {a!r} now")
    return lines


def summary(lines: list[str], most: int = 15) -> str:
    more = f"\n... and {len(lines) - most} more" if len(lines) > most else ""
    fields = sorted({line.split(": ", 1)[1].split(" ", 1)[0] for line in lines if line.startswith("frame")})
    head = f"{len(lines)} differences from tests/golden/drive.json (fields: {', '.join(fields) or '-'}):"
    tail = "\n(a change meant to change the records: regenerate with `make golden`)"
    return "\n".join([head, *lines[:most]]) + more + tail
