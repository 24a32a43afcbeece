"""`fogsight run`: one JSON Lines record per frame read, whatever the frame; one-line errors (exit 2)
for what cannot be run at all; the annotated video; the summary; Ctrl-C."""

from __future__ import annotations

import itertools
import re
import subprocess
import sys

import cv2
import numpy as np
import pytest

from fogsight.export.cli import main
from fogsight.runtime.camera import save_camera
from fogsight.runtime.pipeline import FogPipeline

from .loop_helpers import RECORD_KEYS, SMALL, read_jsonl, synth_frames, write_folder, write_mp4, write_rgb


@pytest.fixture(scope="module")
def frames() -> list[np.ndarray]:
    return synth_frames(4, k=0.06)


@pytest.fixture(scope="module")
def camera_toml(tmp_path_factory):
    return save_camera(SMALL, tmp_path_factory.mktemp("camera") / "camera.toml")


def run(capsys, *argv) -> tuple[int, str, str]:
    code = main(["run", *map(str, argv)])
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_line_error(code: int, err: str, *needles: str) -> None:
    assert code == 2
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("fogsight: error: "), err
    for needle in needles:
        assert needle in lines[0], lines[0]


def mixed_folder(folder, frames):
    """Good frames and every kind of bad one, in name order; the expected status and reason/note."""
    folder.mkdir()
    save_camera(SMALL, folder / "camera.toml")
    good, other = frames[0], frames[1]
    png = cv2.imencode(".png", other)[1].tobytes()
    jpeg = cv2.imencode(".jpg", other)[1].tobytes()
    write_rgb(folder / "a_good.png", good)
    (folder / "b_empty.png").write_bytes(b"")
    (folder / "c_truncated.png").write_bytes(png[: len(png) // 3])
    (folder / "d_truncated.jpg").write_bytes(jpeg[: len(jpeg) // 3])
    (folder / "e_corrupt.jpg").write_bytes(b"\xff\xd8" + bytes(range(256)) * 4 + b"\xff\xd9")
    write_rgb(folder / "f_one_pixel.png", good[:1, :1])
    write_rgb(folder / "g_grey.png", good[:, :, 1].copy())
    cv2.imwrite(
        str(folder / "h_rgba.png"), np.dstack([good[:, :, ::-1], np.full(good.shape[:2], 255, np.uint8)])
    )
    cv2.imwrite(str(folder / "i_16bit.png"), good[:, :, ::-1].astype(np.uint16) * 257)
    write_rgb(folder / "j_bigger.png", np.repeat(np.repeat(good, 2, axis=0), 2, axis=1))
    write_rgb(folder / "k_black.png", np.zeros_like(good))
    write_rgb(folder / "l_white.png", np.full_like(good, 255))
    eight_k = np.zeros((4320, 7680, 3), np.uint8)
    eight_k[:, 960:6720] = np.repeat(np.repeat(other, 36, axis=0), 36, axis=1)
    write_rgb(folder / "m_8k.jpg", eight_k)
    write_rgb(folder / "n_good.png", frames[2])
    return {
        "a_good.png": ("ok", None),
        "b_empty.png": ("bad_frame", "empty file"),
        "c_truncated.png": ("bad_frame", "truncated PNG"),
        "d_truncated.jpg": ("bad_frame", "truncated JPEG"),
        "e_corrupt.jpg": ("bad_frame", "not a readable image"),
        "f_one_pixel.png": ("bad_frame", "frame is 1×1 px"),
        "g_grey.png": (None, "grey frame used as RGB"),
        "h_rgba.png": (None, "alpha channel dropped"),
        "i_16bit.png": (None, "16-bit levels scaled to 8 bit"),
        "j_bigger.png": ("ok", "resized from 320×240 to the camera's 160×120"),
        "k_black.png": ("bad_frame", "blank frame: all black"),
        "l_white.png": ("bad_frame", "blank frame: all white"),
        "m_8k.jpg": ("ok", "resized from 7680×4320 to the camera's 160×120"),
        "n_good.png": ("ok", None),
    }


def test_every_frame_read_gets_one_record_bad_ones_with_their_reason(
    visibility_model, frames, tmp_path, capsys
):
    expected = mixed_folder(tmp_path / "mixed", frames)
    jsonl, video = tmp_path / "records.jsonl", tmp_path / "drive.mp4"
    argv = ["--model", visibility_model, "--jsonl", jsonl, "--video", video, "--threads", 1]
    code, out, err = run(capsys, tmp_path / "mixed", *argv)
    assert code == 0, err
    assert "Traceback" not in err
    records = read_jsonl(jsonl)
    assert len(records) == len(expected)  # one per frame read, bad or good
    assert [r["frame"] for r in records] == list(range(len(expected)))
    for record, (name, (status, text)) in zip(records, expected.items(), strict=True):
        assert set(record) == RECORD_KEYS
        if status == "bad_frame":
            assert record["status"] == "bad_frame" and text in record["reason"], (name, record)
            assert "\n" not in record["reason"]
        else:
            assert record["status"] in (status or "ok", "no_estimate"), (name, record)
            assert record["status"] != "no_estimate" or record["reason"]
            assert record["note"] == text or record["note"].startswith(text), (name, record)
        assert record["t"] == pytest.approx(record["frame"] / 25)
    assert records[0]["category"] == "unknown"  # one frame never sets the advisory
    assert any(r["fog"] for r in records)  # the tracked estimate sees the fog
    assert records[-1]["status"] == "ok"  # the loop went on
    bad = sum(status == "bad_frame" for status, _ in expected.values())
    line = next(line for line in out.splitlines() if line.startswith("frames in "))
    assert line.startswith(f"frames in {len(expected)}, processed {len(expected)} (")
    assert f"{bad} bad frame" in line and "dropped 0;" in line and "latency p50" in line
    assert f"wrote {len(expected)} records in {jsonl} and {len(expected)} frames in {video}" in out
    capture = cv2.VideoCapture(str(video))
    assert int(capture.get(cv2.CAP_PROP_FRAME_COUNT)) == len(expected)
    ok, view = capture.read()
    assert ok and view.shape == (SMALL.height, SMALL.width, 3)


def test_max_frames_stops_after_that_many_frames_read(visibility_model, frames, tmp_path, capsys):
    folder = write_folder(tmp_path / "drive", frames)
    jsonl = tmp_path / "r.jsonl"
    code, out, _ = run(capsys, folder, "--model", visibility_model, "--jsonl", jsonl, "--max-frames", 2)
    assert code == 0
    assert [r["frame"] for r in read_jsonl(jsonl)] == [0, 1]
    assert "frames in 2, processed 2" in out


def test_a_video_gets_one_record_per_frame_at_its_fps(
    visibility_model, frames, camera_toml, tmp_path, capsys
):
    video = write_mp4(tmp_path / "drive.mp4", frames, fps=10.0)
    jsonl = tmp_path / "r.jsonl"
    code, _, err = run(capsys, video, "--camera", camera_toml, "--model", visibility_model, "--jsonl", jsonl)
    assert code == 0, err
    records = read_jsonl(jsonl)
    assert len(records) == len(frames)
    assert [r["t"] for r in records] == pytest.approx([0.0, 0.1, 0.2, 0.3])
    assert all(r["status"] in ("ok", "no_estimate") for r in records)
    assert "10 fps" in err


def test_a_damaged_video_gives_the_frames_it_has_and_a_note(visibility_model, camera_toml, tmp_path, capsys):
    noisy = [np.random.default_rng(i).integers(0, 256, (120, 160, 3), dtype=np.uint8) for i in range(20)]
    data = bytearray(write_mp4(tmp_path / "noisy.mp4", noisy).read_bytes())
    data[len(data) // 3 : len(data) // 2] = b"\x55" * (len(data) // 2 - len(data) // 3)
    damaged = tmp_path / "damaged.mp4"
    damaged.write_bytes(bytes(data))
    jsonl = tmp_path / "r.jsonl"
    code, out, err = run(
        capsys, damaged, "--camera", camera_toml, "--model", visibility_model, "--jsonl", jsonl
    )
    assert code == 0
    records = read_jsonl(jsonl)
    assert 0 < len(records) < 20
    assert f"frames in {len(records)}, processed {len(records)}" in out
    assert f"note: {damaged}: ended after {len(records)} of the 20 frames" in err


def test_the_synthetic_drive(visibility_model, camera_toml, tmp_path, capsys):
    jsonl = tmp_path / "r.jsonl"
    spec = "synth:k=0.06,k_end=none,frames=3,fps=10"
    code, _, _ = run(capsys, spec, "--camera", camera_toml, "--model", visibility_model, "--jsonl", jsonl)
    assert code == 0
    records = read_jsonl(jsonl)
    assert [r["t"] for r in records] == pytest.approx([0.0, 0.1, 0.2])
    assert all(r["status"] == "ok" and r["fog"] for r in records)


def test_realtime_counts_every_frame_as_processed_or_dropped(visibility_model, frames, tmp_path, capsys):
    folder = write_folder(tmp_path / "drive", frames * 3)  # 12 frames at 200 fps: more than it keeps up with
    jsonl = tmp_path / "r.jsonl"
    code, out, err = run(
        capsys,
        folder,
        "--model",
        visibility_model,
        "--jsonl",
        jsonl,
        "--realtime",
        "--fps",
        200,
        "--threads",
        1,
    )
    assert code == 0, err
    assert "real-time camera clock" in err
    records = read_jsonl(jsonl)
    frames_in, processed, dropped = (
        int(x) for x in re.search(r"frames in (\d+), processed (\d+) .*dropped (\d+);", out).groups()
    )
    assert frames_in == 12 and processed == len(records) and frames_in == processed + dropped
    assert sum(r["dropped"] for r in records) == dropped
    indices = [r["frame"] for r in records]
    assert indices == sorted(indices) and indices[-1] == 11  # the newest frame, always the last one
    for before, after in itertools.pairwise(records):
        assert after["frame"] - before["frame"] - 1 == after["dropped"]


def test_dehaze_doubles_the_video_and_fade_is_measured(
    visibility_model, dehaze_model, fade_model, frames, tmp_path, capsys
):
    folder = write_folder(tmp_path / "drive", frames[:3])
    jsonl, video = tmp_path / "r.jsonl", tmp_path / "v.mp4"
    code, _, err = run(
        capsys,
        folder,
        "--model",
        visibility_model,
        "--dehaze",
        "--dehaze-model",
        dehaze_model,
        "--fade-model",
        fade_model,
        "--fade-every",
        2,
        "--jsonl",
        jsonl,
        "--video",
        video,
    )
    assert code == 0, err
    fades = [r["fade"] for r in read_jsonl(jsonl)]
    assert fades[0] > 0 and fades[1] is None and fades[2] > 0
    capture = cv2.VideoCapture(str(video))
    assert int(capture.get(cv2.CAP_PROP_FRAME_WIDTH)) == 2 * SMALL.width
    assert int(capture.get(cv2.CAP_PROP_FRAME_COUNT)) == 3


def test_ctrl_c_ends_cleanly_with_the_summary_and_complete_outputs(
    visibility_model, frames, tmp_path, capsys, monkeypatch
):
    folder = write_folder(tmp_path / "drive", frames)
    process = FogPipeline.process

    def interrupted(self, index, *args, **kwargs):
        if index == 2:
            raise KeyboardInterrupt
        return process(self, index, *args, **kwargs)

    monkeypatch.setattr(FogPipeline, "process", interrupted)
    jsonl, video = tmp_path / "r.jsonl", tmp_path / "v.mp4"
    code, out, err = run(capsys, folder, "--model", visibility_model, "--jsonl", jsonl, "--video", video)
    assert code == 130
    assert "Traceback" not in err
    records = read_jsonl(jsonl)  # every line complete
    assert [r["frame"] for r in records] == [0, 1]
    assert "(stopped by Ctrl-C)" in out
    assert "frames in 3, processed 2 (" in out and "dropped 1;" in out  # read, processed, dropped add up
    assert f"wrote 2 records in {jsonl} and 2 frames in {video}" in out
    assert int(cv2.VideoCapture(str(video)).get(cv2.CAP_PROP_FRAME_COUNT)) == 2


# -- one-line errors ------------------------------------------------------------------------------


def test_a_missing_source(capsys, tmp_path, camera_toml):
    code, out, err = run(capsys, tmp_path / "nope.mp4", "--camera", camera_toml)
    assert_one_line_error(code, err, "nope.mp4", "no such file or folder")
    assert out == ""


def test_a_missing_source_is_the_error_without_a_camera_too(capsys, tmp_path):
    code, out, err = run(capsys, tmp_path / "nope.mp4")
    assert_one_line_error(code, err, "nope.mp4", "no such file or folder")
    assert out == ""


def test_a_video_needs_its_camera(capsys, frames, tmp_path):
    video = write_mp4(tmp_path / "drive.mp4", frames)
    code, _, err = run(capsys, video)
    assert_one_line_error(code, err, "say which camera took it with --camera")


def test_a_folder_without_images(capsys, tmp_path):
    save_camera(SMALL, tmp_path / "camera.toml")
    code, _, err = run(capsys, tmp_path)
    assert "Traceback" not in err and code == 2
    assert err.splitlines()[-1].startswith("fogsight: error: ") and "no image files" in err


def _device_cli(*argv, cwd) -> subprocess.CompletedProcess:
    """The command in its own process, so that what native code prints to stderr is seen too."""
    code = "import sys; from fogsight.export.cli import main; sys.exit(main(sys.argv[1:]))"
    return subprocess.run(
        [sys.executable, "-c", code, *map(str, argv)], capture_output=True, text=True, timeout=60, cwd=cwd
    )


def test_corrupt_truncated_and_empty_videos_are_one_line_errors(frames, camera_toml, tmp_path):
    data = write_mp4(tmp_path / "good.mp4", frames).read_bytes()
    (tmp_path / "truncated.mp4").write_bytes(data[: len(data) // 2])
    (tmp_path / "garbage.mp4").write_bytes(np.random.default_rng(0).bytes(30_000))
    (tmp_path / "empty.mp4").write_bytes(b"")
    cases = {
        "truncated.mp4": "not a readable video",
        "garbage.mp4": "not a readable video",
        "empty.mp4": "empty",
    }
    for name, needle in cases.items():
        result = _device_cli("run", tmp_path / name, "--camera", camera_toml, cwd=tmp_path)
        assert result.returncode == 2, result.stderr
        assert result.stderr.splitlines() == [result.stderr.strip()], result.stderr  # FFmpeg says nothing
        assert result.stderr.startswith(f"fogsight: error: {tmp_path / name}: ") and needle in result.stderr
        assert result.stdout == ""


def test_a_camera_index_that_is_not_there(camera_toml, tmp_path):
    result = _device_cli("run", "97", "--camera", camera_toml, cwd=tmp_path)
    assert result.returncode == 2
    assert result.stderr.strip() == "fogsight: error: camera 97: not a camera"


@pytest.mark.parametrize(
    ("edit", "needle"),
    [
        (lambda text: text.replace("focal_px", "# focal_px"), "missing the key 'focal_px'"),
        (lambda text: text.replace("width = 160", "width = 0"), "width must be > 0"),
        (lambda text: text.replace("height = 120", 'height = "tall"'), "height must be an integer"),
        (lambda text: text.replace("pitch_deg = 4.0", "pitch_deg = 85.0"), "pitch_deg"),
        (lambda text: text.replace("mount_height_m = 1.35", "mount_height_m = -2"), "mount_height_m"),
        (lambda text: text.replace("cx = 80.0", "cx = 1e9"), "cx must lie inside the frame"),
        (lambda text: text.replace("focal_px = 190.0", "focal_px = nan"), "focal_px"),
        (lambda text: text.replace("[camera]", "[camera"), "not valid TOML"),
        (lambda text: "", "no [camera] table"),
    ],
)
def test_a_camera_toml_with_missing_or_absurd_values(edit, needle, frames, tmp_path, capsys):
    folder = write_folder(tmp_path / "drive", frames[:1])
    toml = folder / "camera.toml"
    toml.write_text(edit(toml.read_text()))
    code, out, err = run(capsys, folder)
    assert code == 2 and "Traceback" not in err and out == ""
    assert err.splitlines()[-1].startswith(f"fogsight: error: {toml}: ") and needle in err.splitlines()[-1]


@pytest.mark.parametrize(
    ("width", "height", "needle"),
    [(8, 6, "the camera is 8×6 px; the visibility graph needs at least"), (20000, 15000, "more than 64 Mpx")],
)
def test_a_camera_of_absurd_size(visibility_model, frames, tmp_path, capsys, width, height, needle):
    folder = write_folder(tmp_path / "drive", frames[:1], camera=None)
    toml = tmp_path / "camera.toml"
    text = (
        SMALL.to_toml()
        .replace("width = 160", f"width = {width}")
        .replace("height = 120", f"height = {height}")
    )
    toml.write_text(text.replace("cx = 80.0", f"cx = {width / 2}").replace("cy = 60.0", f"cy = {height / 2}"))
    code, _, err = run(capsys, folder, "--camera", toml, "--model", visibility_model)
    assert_one_line_error(code, err, needle)


@pytest.mark.parametrize(
    ("options", "needle"),
    [
        (["--fps", "0"], "fps must be > 0"),
        (["--fps", "nan"], "fps must be > 0"),
        (["--threads", "0"], "--threads must be at least 1"),
        (["--fade-every", "-1"], "--fade-every must be >= 0"),
        (["--friction", "icy"], "--friction must be wet, dry or a coefficient"),
        (["--friction", "3"], "--friction must be"),
        (["--max-frames", "0"], "--max-frames must be at least 1"),
        (["--max-frames", "-5"], "--max-frames must be at least 1"),
        (["--model", "missing.onnx"], "does not exist"),
        (["--params", "missing.json"], "missing.json"),
    ],
)
def test_bad_options_are_one_line_errors(options, needle, frames, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    folder = write_folder(tmp_path / "drive", frames[:1])
    code, _, err = run(capsys, folder, *options)
    assert code == 2 and "Traceback" not in err
    assert err.splitlines()[-1].startswith("fogsight: error: ") and needle in err.splitlines()[-1]


def test_outputs_in_a_missing_folder_are_one_line_errors(visibility_model, frames, tmp_path, capsys):
    folder = write_folder(tmp_path / "drive", frames[:1])
    for option in ("--jsonl", "--video"):
        code, _, err = run(capsys, folder, "--model", visibility_model, option, tmp_path / "no" / "out")
        assert code == 2 and "Traceback" not in err
        assert err.splitlines()[-1].startswith("fogsight: error: ") and "no" in err.splitlines()[-1]
