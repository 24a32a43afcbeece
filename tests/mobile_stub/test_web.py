"""The web page: its temporal logic against the Python runtime's (Node), and the page itself in headless
Chromium: its records against `fogsight run`'s, the overlay on its screenshot, and its messages for a
model of another version, no camera and an unreadable video.

The browser tests skip without Chromium (apt-get install chromium), Playwright (the dev extra) or
onnxruntime-web (`make web`); the parity test skips without Node.js.
"""

from __future__ import annotations

import itertools
import json
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from fogsight.mobile_stub import web
from fogsight.mobile_stub.synth import SynthDrive, write_drive
from fogsight.runtime.camera import DEFAULT_CAMERA
from fogsight.runtime.pipeline import FogPipeline

REPLAY = Path(__file__).with_name("replay_core.mjs")
NODE = shutil.which("node")


def _browser_missing() -> str | None:
    if web.chromium_path() is None:
        return "Chromium is not installed (apt-get install chromium)"
    if not all((web.ORT_DIST / name).is_file() for name in web.ORT_FILES):
        return f"onnxruntime-web is not installed in {web.NODE_MODULES} (make web)"
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "Playwright for Python is not installed (the dev extra)"
    return None


needs_browser = pytest.mark.skipif(_browser_missing() is not None, reason=str(_browser_missing()))


# -- the temporal logic: fogsight-core.js against runtime/ ---------------------------------------


def daylight_frames(seed: int = 5) -> dict[str, np.ndarray]:
    """The frames the recorded sequence shows, by name: a daylight one (the graph's outputs are
    replayed for it) and one for each of runtime/daylight.py's verdicts, in colour and with noise so
    that the grey conversion, the medians (one a tie of two levels), the saturated share and the
    spread are all computed from the pixels on both sides."""
    rng = np.random.default_rng(seed)
    height, width = DEFAULT_CAMERA.height, DEFAULT_CAMERA.width

    def noisy(level: float, spread: float) -> np.ndarray:
        return np.clip(level + rng.normal(0, spread, (height, width, 3)), 0, 255).astype(np.uint8)

    daylight = np.tile(np.arange(width, dtype=np.uint8)[None, :, None], (height, 1, 3))
    night = np.full((height, width, 3), 20, np.uint8)
    night[height // 2 :] = 21  # the median grey is 20.5: Python formats it as "20"
    backlit = noisy(40.0, 15.0)
    backlit[: height // 2] = 255
    overexposed = noisy(130.0, 40.0)
    overexposed[height // 2 + height // 8 :] = 255
    return {
        "daylight": daylight,
        "dark": noisy(22.0, 10.0),
        "night": night,
        "backlit": backlit,
        "overexposed": overexposed,
        "covered": noisy(128.0, 1.5),
    }


DAYLIGHT_PROBLEMS = ("dark", "night", "backlit", "overexposed", "covered")


def recorded_sequence(frames: int = 400, seed: int = 3) -> list[dict]:
    """Per-frame visibility-graph outputs of a drive whose fog comes and goes: vanishing points with
    tied, low and missing scores, frames without a band or an inflection point, jumps of the
    separation (the advisory hold moves both ways), gaps in time, bad frames, and frames that are not
    daylight (their ``image`` names one of `daylight_frames`; the others show the daylight one)."""
    rng = np.random.default_rng(seed)
    light = np.random.default_rng(seed + 1)  # its own stream: the graph's outputs are as before
    problems = 0
    camera = DEFAULT_CAMERA
    calibrated = camera.horizon_row()
    separation = 12.0
    t = 0.0
    sequence = []
    for index in range(frames):
        t += 0.04 if rng.random() > 0.05 else 0.04 * rng.integers(2, 30)
        if rng.random() < 0.03:
            sequence.append({"index": index, "t": round(t, 6), "error": "no image"})
            continue
        separation = float(np.clip(separation + rng.normal(0, 0.8), -2.0, 45.0))
        if rng.random() < 0.04:
            separation = float(rng.uniform(-1.0, 45.0))
        score = float(rng.choice([0.0, 2.0, 3.0, 3.0, 4.0, 5.0, 7.0]))
        vp_row = calibrated - 1.0 + rng.normal(0, 2.0)
        v_h = vp_row if score >= 3 else calibrated
        valid = rng.random() < 0.8
        v_i = v_h + separation
        fog = valid and separation > 0
        lam = camera.lam(camera.pitch_from_horizon(v_h))
        k = 2 * separation / lam if fog else 0.0
        outputs = {
            "v_h": np.float32(v_h),
            "vp_score": np.float32(score),
            "vanishing_point": np.array([320 + rng.normal(0, 5), vp_row], np.float32),
            "v_i": np.float32(v_i if valid else -1.0),
            "band": np.array([250, 390], np.int64),
            "band_top": np.int64(
                rng.integers(200, 300) if valid or rng.random() < 0.5 else camera.height - 1
            ),
            "valid": np.bool_(valid),
            "fog": np.bool_(fog),
            "ambiguous": np.bool_(not valid and rng.random() < 0.3),
            "fit_error": np.float32(rng.uniform(0, 2) if valid else -1.0),
            "road": np.float32(0.3 if valid else -1.0),
            "airlight": np.float32(0.9 if valid else -1.0),
            "k": np.float32(k),
            "d_vis": np.float32(3.0 / k if k > 0 else np.inf),
        }
        image = "daylight"
        if light.random() < 0.05:  # each verdict in turn
            image = DAYLIGHT_PROBLEMS[problems % len(DAYLIGHT_PROBLEMS)]
            problems += 1
        sequence.append({"index": index, "t": round(t, 6), "image": image, "outputs": outputs})
    return sequence


def _jsonable(outputs: dict) -> dict:
    def plain(value):
        value = np.asarray(value)
        flat = [float(x) for x in value.reshape(-1)]
        return flat if value.ndim else flat[0]

    return {name: plain(value) for name, value in outputs.items()}


def python_records(sequence: list[dict], visibility_model: Path) -> list[dict]:
    """The runtime's records for the sequence: FogPipeline with its graph replaced by the recording."""
    pipeline = FogPipeline(DEFAULT_CAMERA, visibility_model, threads=1)
    images = daylight_frames()
    records = []
    for entry in sequence:
        if "error" in entry:
            result = pipeline.process(entry["index"], entry["t"], None, error=entry["error"])
        else:
            pipeline.estimator.run = lambda _frame, outputs=entry["outputs"]: outputs
            result = pipeline.process(entry["index"], entry["t"], images[entry["image"]])
        records.append(result.record.to_dict())
    return records


def assert_same_records(js: list[dict], py: list[dict]) -> None:
    assert len(js) == len(py)
    for a, b in zip(js, py, strict=True):
        assert list(a) == list(b), "the record's keys and their order"
        for key in a:
            if key == "latency_ms":
                continue
            x, y = a[key], b[key]
            if isinstance(y, float) and isinstance(x, int | float):
                # Both compute in double precision and round to 4 decimals.
                assert x == pytest.approx(y, rel=1e-9, abs=1.01e-4), (a["frame"], key, x, y)
            else:
                assert x == y, (a["frame"], key, x, y)


@pytest.mark.skipif(NODE is None, reason="Node.js is not installed (node runs the page's JS module)")
def test_page_temporal_logic_matches_the_runtime(tmp_path, visibility_model):
    sequence = recorded_sequence()
    path = tmp_path / "sequence.json"
    frames = [
        {**entry, "outputs": _jsonable(entry["outputs"])} if "outputs" in entry else entry
        for entry in sequence
    ]
    images = {}  # the frames' pixels beside the sequence: the page's daylight check reads them
    for name, image in daylight_frames().items():
        (tmp_path / f"{name}.rgb").write_bytes(image.tobytes())
        images[name] = f"{name}.rgb"
    document = {
        "camera": DEFAULT_CAMERA.to_dict(),
        "fps": 25.0,
        "min_vp_lines": 3.0,
        "images": images,
        "frames": frames,
    }
    path.write_text(json.dumps(document).replace("Infinity", "1e999"))  # JSON has no inf; 1e999 reads as it
    done = subprocess.run(
        [NODE, str(REPLAY), str(path)], capture_output=True, text=True, timeout=60, check=True
    )
    js = json.loads(done.stdout)
    py = python_records(sequence, visibility_model)
    assert_same_records(js, py)
    # The sequence exercises what the logic decides: every status, several classes, limits that rise.
    assert {r["status"] for r in py} == {"ok", "no_estimate", "bad_frame"}
    problems = {
        entry["image"]: record["reason"]
        for entry, record in zip(sequence, py, strict=True)
        if entry.get("image", "daylight") != "daylight"
    }
    assert set(problems) == set(DAYLIGHT_PROBLEMS)  # every verdict, each with its reason
    assert problems["dark"].startswith("not daylight: too dark")
    assert problems["night"] == "not daylight: too dark (median grey 20 < 35)"
    assert problems["backlit"].startswith("not daylight: backlit")
    assert problems["overexposed"].startswith("not daylight: overexposed")
    assert problems["covered"].startswith("covered lens?")
    assert len({r["category"] for r in py}) >= 3
    speeds = [r["speed_ms"] for r in py if r["speed_ms"] is not None]
    assert any(b > a for a, b in itertools.pairwise(speeds))


# -- the page in headless Chromium -------------------------------------------------------------------


@pytest.fixture(scope="module")
def drive_folder(tmp_path_factory) -> Path:
    """A short synthetic drive into thickening fog (PNG frames and camera.toml)."""
    drive = SynthDrive(DEFAULT_CAMERA, 0.02, 20, k_schedule=np.linspace(0.02, 0.08, 20), vehicle_m=40.0)
    return write_drive(drive, tmp_path_factory.mktemp("drive"))


@pytest.fixture(scope="module")
def site(tmp_path_factory, visibility_model, dehaze_model) -> Path:
    if _browser_missing():
        pytest.skip(_browser_missing())
    models = {"visibility": visibility_model, "dehaze": dehaze_model}
    return web.build(tmp_path_factory.mktemp("site"), DEFAULT_CAMERA, models)


@pytest.fixture(scope="module")
def browser():
    if _browser_missing():
        pytest.skip(_browser_missing())
    with web.chromium() as browser:
        yield browser


def _display_speed(record: dict) -> int | None:
    return None if record["speed_ms"] is None else int(record["speed_ms"] * 3.6 // 5 * 5)


@needs_browser
def test_page_records_equal_fogsight_run(tmp_path, drive_folder, site, browser, visibility_model):
    from fogsight.export.cli import main

    files = sorted(drive_folder.glob("frame_*.png"))
    with web.Server(site) as server:
        run = web.drive(
            browser,
            server.url,
            camera_file=drive_folder / "camera.toml",
            files=files,
            query={"threads": 2, "fps": 25, "dehaze": 1},
            screenshot=tmp_path / "shot.png",
        )
    assert run.messages == []
    assert run.isolated is True and run.threads == 2  # COOP/COEP served: WASM threads
    assert all("dehaze_ms" in timing for timing in run.timings)  # the dehazing graph ran on each frame
    jsonl = tmp_path / "run.jsonl"
    argv = ["run", str(drive_folder), "--jsonl", str(jsonl), "--model", str(visibility_model)]
    assert main(argv) == 0
    expected = [json.loads(line) for line in jsonl.read_text().splitlines()]
    assert len(run.records) == len(expected) == len(files)
    same = 0
    for page, native in zip(run.records, expected, strict=True):
        assert page["frame"] == native["frame"] and page["t"] == pytest.approx(native["t"])
        keys = ("status", "category")
        if all(page[k] == native[k] for k in keys) and _display_speed(page) == _display_speed(native):
            same += 1
        for key in ("visibility_m", "visibility_at_least_m"):
            if native[key] is None:
                assert page[key] is None
            else:
                assert page[key] == pytest.approx(native[key], rel=0.01)
    assert same >= 0.99 * len(expected)
    assert any(r["speed_ms"] is not None for r in expected)  # the drive is foggy enough for a limit

    # The screenshot is not blank and shows the overlay: the horizon's blue and the inflection's pink
    # lines across the view, the advisory's green text.
    import cv2

    shot = cv2.cvtColor(cv2.imread(str(tmp_path / "shot.png")), cv2.COLOR_BGR2RGB).astype(int)
    assert shot.std() > 20

    def pixels(rgb) -> int:
        return int((np.abs(shot - np.array(rgb)).sum(axis=2) < 40).sum())

    assert pixels((0, 64, 255)) > DEFAULT_CAMERA.width  # horizon and band
    assert pixels((255, 105, 180)) > DEFAULT_CAMERA.width // 2  # inflection
    assert pixels((0, 210, 0)) > 50  # advisory text
    # The dehazed view beside it: the restored road, darker and more contrasted than the foggy view.
    width = DEFAULT_CAMERA.width
    view = shot[100:400, 20 : 20 + width - 40]
    dehazed = shot[100:400, 20 + width + 20 : 20 + 2 * width - 20]
    assert dehazed.shape[1] > width // 2 and dehazed.std() > view.std()


def _other_version(model: Path, out: Path) -> Path:
    import onnx

    proto = onnx.load(str(model))
    for prop in proto.metadata_props:
        if prop.key == "fogsight":
            document = json.loads(prop.value)
            document["fogsight_version"] = "0.0.1"
            prop.value = json.dumps(document)
    onnx.save(proto, str(out))
    return out


@needs_browser
def test_page_refuses_a_model_of_another_version(
    tmp_path, drive_folder, browser, visibility_model, dehaze_model
):
    other = _other_version(visibility_model, tmp_path / "old.onnx")
    site = web.build(tmp_path / "site", DEFAULT_CAMERA, {"visibility": other, "dehaze": dehaze_model})
    with web.Server(site) as server:
        run = web.drive(browser, server.url, files=sorted(drive_folder.glob("frame_*.png"))[:2])
    assert run.records == []
    # The page against models.json, and the worker against the metadata in the model's own bytes.
    assert any(
        m.startswith("the visibility model is of another fogsight version (0.0.1)") for m in run.messages
    )
    worker = "the visibility model models/visibility.onnx is a model of another fogsight version (0.0.1)"
    assert any(m.startswith(worker) for m in run.messages)


@needs_browser
def test_page_says_so_without_a_camera(site, browser):
    # Chromium without a (fake) capture device: getUserMedia fails, the page says why.
    with web.Server(site) as server:
        run = web.drive(browser, server.url, query={"source": "camera"})
    assert run.records == []
    assert run.messages and run.messages[0].startswith(("No camera found", "No permission to use the camera"))


@needs_browser
def test_page_says_so_for_an_unreadable_video(tmp_path, site, browser):
    video = tmp_path / "drive.mp4"
    video.write_bytes(b"\x00\x00\x00\x18ftypmp42" + bytes(range(256)) * 20)
    with web.Server(site) as server:
        run = web.drive(browser, server.url, files=[video])
    assert run.records == []
    assert run.messages and run.messages[0].startswith("cannot read the video drive.mp4")


@needs_browser
def test_page_runs_on_the_fake_camera(tmp_path, drive_folder, site, browser):
    # The rear-camera path: Chromium's fake capture device plays the drive as the camera.
    from fogsight.runtime.images import read_image
    from fogsight.runtime.physics import fog_category

    frames = [read_image(p) for p in sorted(drive_folder.glob("frame_*.png"))[:5]]
    y4m = web.write_y4m(tmp_path / "camera.y4m", frames)
    camera = browser.browser_type.launch(executable_path=web.chromium_path(), args=web.fake_camera_args(y4m))
    try:
        with web.Server(site) as server:
            run = web.drive(camera, server.url, query={"source": "camera", "frames": 4})
    finally:
        camera.close()
    assert run.messages == []
    assert len(run.records) == 4 and all(r["status"] == "ok" for r in run.records)
    last = run.records[-1]
    assert last["fog"] is True and fog_category(3.0 / last["k"]).value in {"moderate", "dense"}
    # The advisory steps down to the fog once every frame of 0.5 s of the camera's time showed it; before,
    # nothing is shown as measured ("unknown").
    onset = next(r["t"] for r in run.records if r["fog"])
    assert last["category"] in ({"unknown"} if last["t"] - onset < 0.5 else {"moderate", "dense"})


CHECK_MODEL = """
import { readFileSync } from "node:fs";
import { checkModel } from "%s";
const [path, graph, version] = process.argv.slice(1);
try {
  console.log(JSON.stringify(checkModel(new Uint8Array(readFileSync(path)), graph, version, "m")));
} catch (error) {
  console.log(error.message);
}
"""


@pytest.mark.skipif(NODE is None, reason="Node.js is not installed (node runs the page's JS module)")
def test_worker_reads_the_metadata_from_the_model_bytes(tmp_path, visibility_model):
    from fogsight.runtime.session import open_session
    from fogsight.runtime.version import __version__

    script = CHECK_MODEL % (web.WEB_DIR / "onnx-metadata.js").as_uri()

    def check(path, graph, version=__version__) -> str:
        argv = [NODE, "--input-type=module", "-e", script, str(path), graph, version]
        return subprocess.run(argv, capture_output=True, text=True, timeout=60, check=True).stdout.strip()

    # The document the runtime reads through onnxruntime, read by the page from the bytes.
    assert (
        json.loads(check(visibility_model, "visibility"))
        == open_session(visibility_model, "visibility", 1)[1].document
    )
    assert check(visibility_model, "dehaze") == "m is a 'visibility' model, expected 'dehaze'"
    assert check(visibility_model, "visibility", "9.9").startswith("m is a model of another fogsight version")
    junk = tmp_path / "junk.onnx"
    junk.write_bytes(b"\xff" * 64)
    assert check(junk, "visibility").startswith("m is not an ONNX model")


VIEW_GUARD = """
import { readFileSync } from "node:fs";
import { interleavePlanes, keepRoadBright, roadRegion } from "%s";
const [path] = process.argv.slice(1);
const cases = JSON.parse(readFileSync(path, "utf8"));
const out = cases.map((c) => {
  const frame = new Uint8Array(readFileSync(c.frame));
  const restored = interleavePlanes(new Uint8Array(readFileSync(c.restored)));  // as the worker does
  const region = roadRegion(c.height, c.width, c.band, c.band_top);
  const { view, alpha } = keepRoadBright(frame, restored, c.width, region);
  return { region, alpha, view: Buffer.from(view).toString("base64") };
});
console.log(JSON.stringify(out));
"""


@pytest.mark.skipif(NODE is None, reason="Node.js is not installed (node runs the page's JS module)")
def test_page_view_guard_matches_the_runtime(tmp_path):
    import base64

    from fogsight.runtime.view_guard import MIN_ROAD_LUMA_RATIO, _mean_luma, keep_road_bright, road_region

    rng = np.random.default_rng(11)
    height, width = 48, 64
    frame = rng.integers(90, 200, (height, width, 3), dtype=np.uint8)
    dark = (frame // 3).astype(np.uint8)  # a restoration far darker than the scene: blended
    bright = np.clip(frame.astype(int) + 10, 0, 255).astype(np.uint8)  # shown as it is
    cases = []
    for name, restored, band, top in (
        ("dark-band", dark, (20, 44), 10),
        ("dark-no-band", dark, (0, 0), height - 1),
        ("bright", bright, (20, 44), 10),
    ):
        (tmp_path / f"{name}.f").write_bytes(frame.tobytes())
        # The dehazing graph's layout: (3, H, W) planes.
        (tmp_path / f"{name}.r").write_bytes(np.ascontiguousarray(np.moveaxis(restored, -1, 0)).tobytes())
        cases.append(
            dict(
                name=name,
                frame=str(tmp_path / f"{name}.f"),
                restored=str(tmp_path / f"{name}.r"),
                height=height,
                width=width,
                band=list(band),
                band_top=top,
                restored_array=restored,
            )
        )
    spec = tmp_path / "cases.json"
    spec.write_text(json.dumps([{k: v for k, v in c.items() if k != "restored_array"} for c in cases]))
    script = VIEW_GUARD % (web.WEB_DIR / "fogsight-core.js").as_uri()
    done = subprocess.run(
        [NODE, "--input-type=module", "-e", script, str(spec)],
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    )
    for case, js in zip(cases, json.loads(done.stdout), strict=True):
        rows, cols = road_region(height, width, tuple(case["band"]), case["band_top"])
        assert js["region"] == dict(top=rows.start, bottom=rows.stop, left=cols.start, right=cols.stop)
        view, alpha = keep_road_bright(frame, case["restored_array"], (rows, cols))
        assert js["alpha"] == pytest.approx(alpha, rel=1e-12, abs=1e-12)
        page = np.frombuffer(base64.b64decode(js["view"]), np.uint8).reshape(height, width, 3)
        # OpenCV's blend rounds in float32: a level apart at most, where a product falls on a half.
        assert np.abs(page.astype(int) - view.astype(int)).max() <= 1
        assert np.mean(page == view) > 0.99
        if case["name"].startswith("dark"):
            assert alpha < 1.0
            assert _mean_luma(page[rows, cols]) >= MIN_ROAD_LUMA_RATIO * _mean_luma(frame[rows, cols])
        else:
            assert alpha == 1.0 and np.array_equal(page, case["restored_array"])
