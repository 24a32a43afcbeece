"""`fogsight batch` and the Ray engine: the records equal `fogsight run`'s drive by drive, a corrupt
drive is reported and the others complete, a worker killed mid-batch loses nothing, --resume and
Ctrl-C leave complete files; `fogsight tune --per-image --ray` finds what one process finds.

One local Ray of 2 CPUs serves the whole module (its start-up costs seconds)."""

from __future__ import annotations

import csv
import functools
import json
import os
import sys

import pytest

from fogsight.export import fleet
from fogsight.export.cli import main
from fogsight.mobile_stub.synth import SynthDrive, k_ramp, write_drive
from fogsight.runtime.errors import FogsightError

from ..conftest import hazy_scene
from ..runtime.loop_helpers import SMALL, read_jsonl, write_rgb

# (name, k at the start, k at the end, frames, seed): fog, thickening fog, clear.
DRIVES = [("fog", 0.05, None, 5, 1), ("thickening", 0.02, 0.08, 6, 2), ("clear", 0.0, None, 4, 3)]


def without_latency(records: list[dict]) -> list[dict]:
    """Records without the one field that is a timing, not a result."""
    return [{key: value for key, value in record.items() if key != "latency_ms"} for record in records]


@pytest.fixture(scope="module")
def local_ray():
    pytest.importorskip("ray", reason="the fleet tests need ray (pip install 'fogsight[fleet]')")
    import ray

    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])  # the workers run this file's hook
    fleet.connect(fleet.LOCAL, workers=2)
    yield ray
    ray.shutdown()


@pytest.fixture(scope="module")
def drive_folders(tmp_path_factory) -> dict[str, str]:
    """Three generated drives (image folders with their camera.toml) and a corrupt video."""
    root = tmp_path_factory.mktemp("drives")
    folders = {}
    for name, k, k_end, frames, seed in DRIVES:
        schedule = None if k_end is None else k_ramp(frames, k_end, k)
        drive = SynthDrive(SMALL, k, frames, seed=seed, k_schedule=schedule)
        folders[name] = str(write_drive(drive, root / name))
    (root / "broken.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42" + bytes(range(256)) * 8)
    folders["broken"] = str(root / "broken.mp4")
    return folders


@pytest.fixture(scope="module")
def run_records(drive_folders, visibility_model, tmp_path_factory) -> dict[str, list[dict]]:
    """`fogsight run` on each good drive: the records a batch must give."""
    out = tmp_path_factory.mktemp("run")
    records = {}
    for name, *_ in DRIVES:
        jsonl = out / f"{name}.jsonl"
        assert (
            main(["run", drive_folders[name], "--jsonl", str(jsonl), "--model", str(visibility_model)]) == 0
        )
        records[name] = without_latency(read_jsonl(jsonl))
    return records


def settings_for(visibility_model) -> fleet.DriveSettings:
    return fleet.DriveSettings(fleet.model_files({"visibility": visibility_model}, remote=False))


def test_batch_on_ray_equals_fogsight_run_and_reports_the_corrupt_drive(
    local_ray, drive_folders, run_records, visibility_model, tmp_path, capsys
):
    listing = tmp_path / "drives.txt"
    listing.write_text("# the fleet\n" + "\n".join(drive_folders.values()) + "\n")
    out = tmp_path / "out"
    code = main(["batch", str(listing), "--out", str(out), "--model", str(visibility_model), "--ray"])
    assert code == 2  # one drive failed
    for name, expected in run_records.items():
        records = read_jsonl(out / f"{name}.jsonl")
        assert without_latency(records) == expected
        assert [r["frame"] for r in records] == list(range(len(expected)))
    assert not (out / "broken.jsonl").exists()
    assert not [p.name for p in out.iterdir() if p.name.startswith(".")]  # no temporary file left
    rows = {row["drive"]: row for row in csv.DictReader((out / "summary.csv").open())}
    assert set(rows) == {*run_records, "broken"}
    assert "broken.mp4" in rows["broken"]["error"] and rows["broken"]["frames"] == "0"
    for name, expected in run_records.items():
        row = rows[name]
        assert row["error"] == "" and int(row["frames"]) == len(expected)
        assert int(row["no_estimate"]) == sum(r["status"] == "no_estimate" for r in expected)
        shown = [r["visibility_m"] for r in expected if r["visibility_m"] is not None]
        assert (float(row["lowest_visibility_m"]) if row["lowest_visibility_m"] else None) == min(
            shown, default=None
        )
        # every frame counts 1/25 s at the folders' 25 fps, in the class shown
        assert float(row["minutes"]) == pytest.approx(len(expected) / 25 / 60, abs=1e-4)
    assert (out / "visibility.png").stat().st_size > 0
    assert "broken" in capsys.readouterr().out


def exit_once_after(drive, settings, marker):
    """The drive's work done, then its worker process dies — once (the marker file says whether)."""
    result = fleet.process_drive(drive, settings)
    if drive.name == "thickening":
        try:
            os.remove(marker)
        except FileNotFoundError:
            return result
        os._exit(1)
    return result


def test_a_worker_killed_mid_batch_loses_no_drive_and_duplicates_no_record(
    local_ray, drive_folders, run_records, visibility_model, tmp_path
):
    marker = tmp_path / "exit-once"
    marker.touch()
    drives = fleet.list_drives([drive_folders[name] for name in run_records])
    hook = functools.partial(exit_once_after, marker=str(marker))
    batch = fleet.run_batch(
        drives, tmp_path / "out", settings_for(visibility_model), ray=fleet.LOCAL, drive_fn=hook
    )
    assert not marker.exists()  # a worker did die
    assert not batch.failed and not batch.interrupted
    for name, expected in run_records.items():
        assert without_latency(read_jsonl(tmp_path / "out" / f"{name}.jsonl")) == expected


def test_resume_skips_the_finished_drives_and_ctrl_c_leaves_complete_files(
    drive_folders, run_records, visibility_model, tmp_path
):
    drives = fleet.list_drives([drive_folders[name] for name in run_records])
    settings, out = settings_for(visibility_model), tmp_path / "out"
    ran = []

    def interrupt_second(drive, settings):
        if ran:
            raise KeyboardInterrupt
        ran.append(drive.name)
        return fleet.process_drive(drive, settings)

    batch = fleet.run_batch(drives, out, settings, drive_fn=interrupt_second)
    assert batch.interrupted and [r.drive.name for r in batch.results] == ["fog"]
    assert sorted(p.name for p in out.iterdir()) == ["fog.jsonl"]  # complete, no temporary file
    assert without_latency(read_jsonl(out / "fog.jsonl")) == run_records["fog"]

    ran.clear()
    batch = fleet.run_batch(
        drives,
        out,
        settings,
        resume=True,
        drive_fn=lambda d, s: ran.append(d.name) or fleet.process_drive(d, s),
    )
    assert ran == ["thickening", "clear"] and not batch.interrupted
    assert [r.resumed for r in batch.results] == [True, False, False]
    for name, expected in run_records.items():
        assert without_latency(read_jsonl(out / f"{name}.jsonl")) == expected


def test_batch_here_without_matplotlib_writes_all_but_the_plot_and_says_so(
    drive_folders, run_records, visibility_model, tmp_path, monkeypatch, capsys
):
    monkeypatch.setattr(fleet, "has_matplotlib", lambda: False)
    out = tmp_path / "out"
    assert main(["batch", drive_folders["fog"], "--out", str(out), "--model", str(visibility_model)]) == 0
    assert without_latency(read_jsonl(out / "fog.jsonl")) == run_records["fog"]
    assert sorted(p.name for p in out.iterdir()) == ["fog.jsonl", "summary.csv"]
    assert "no visibility plot: it needs matplotlib" in capsys.readouterr().err


def test_models_travel_as_bytes_to_workers_that_do_not_share_the_files(visibility_model, tmp_path):
    sent = fleet.model_files({"visibility": visibility_model}, remote=True)
    digest, _ = sent["visibility"]
    local = fleet.local_models(sent)["visibility"]
    assert local != str(visibility_model) and open(local, "rb").read() == visibility_model.read_bytes()
    assert digest[:16] in local


def test_map_items_keeps_the_order_and_reports_failures_on_ray_as_here(local_ray):
    items = [3, -1, 4, -1, 5, -9, 2, -6]
    assert (
        fleet.map_items(abs, items, ray=fleet.LOCAL) == fleet.map_items(abs, items) == list(map(abs, items))
    )
    words = ["1", "x", "3"]
    here = fleet.map_items(int, words, errors="return")
    there = fleet.map_items(int, words, ray=fleet.LOCAL, errors="return")
    assert here[::2] == there[::2] == [1, 3]
    assert str(here[1]) == str(there[1]) and str(here[1]).startswith("ValueError: invalid literal")


def test_map_items_in_local_processes_keeps_the_order_and_reports_failures_as_here():
    items = [3, -1, 4, -1, 5, -9, 2, -6]
    seen = []
    in_processes = fleet.map_items(abs, items, workers=2, on_result=lambda i, r: seen.append(i))
    assert in_processes == list(map(abs, items)) and sorted(seen) == list(range(len(items)))
    words = ["1", "x", "3"]
    here, there = (
        fleet.map_items(int, words, errors="return"),
        fleet.map_items(int, words, workers=2, errors="return"),
    )
    assert here[::2] == there[::2] == [1, 3] and str(here[1]) == str(there[1])
    with pytest.raises(ValueError, match="invalid literal"):
        fleet.map_items(int, words, workers=2)
    with pytest.raises(FogsightError, match="--workers must be at least 1"):
        fleet.map_items(abs, items, workers=0)


def _tune_here_and_there(tmp_path, capsys, *where: str) -> None:
    """`fogsight tune --per-image` of two images in this process and with ``where``: the same search."""
    pytest.importorskip("torch")
    images = [str(write_rgb(tmp_path / f"hazy{i}.png", hazy_scene(40, 48, seed=i))) for i in range(2)]
    settings = ["--per-image", "--particles", "4", "--iters", "2", "--seed", "3"]
    assert main(["tune", *images, "--out", str(tmp_path / "here.json"), *settings]) == 0
    assert main(["tune", *images, "--out", str(tmp_path / "there.json"), *settings, *where]) == 0
    capsys.readouterr()
    for i in range(2):
        here = json.loads((tmp_path / f"here-hazy{i}.json").read_text())
        there = json.loads((tmp_path / f"there-hazy{i}.json").read_text())
        for key in ("W_d", "omega", "t0", "fade", "input_fade", "history", "images"):
            assert there[key] == here[key], key


def test_tune_per_image_on_ray_finds_the_same_parameters(local_ray, tmp_path, capsys):
    _tune_here_and_there(tmp_path, capsys, "--ray")


def test_tune_per_image_in_local_processes_finds_the_same_parameters(tmp_path, capsys):
    _tune_here_and_there(tmp_path, capsys, "--workers", "2")
    # never silently one process: --workers spreads the images of --per-image only
    assert (
        main(["tune", str(tmp_path / "hazy0.png"), "--out", str(tmp_path / "x.json"), "--workers", "2"]) == 2
    )
    assert "add --per-image" in capsys.readouterr().err


def test_bench_fleet_reports_every_setting_and_the_fleet_on_paper(local_ray, visibility_model, capsys):
    args = ["--drives", "2", "--frames", "2", "--repeats", "1", "--model", str(visibility_model)]
    assert main(["bench", "fleet", *args]) == 0
    out = capsys.readouterr().out
    for setting in ("this process, no Ray", "Ray, 1 worker(s)", "Ray, 2 worker(s)", "load average"):
        assert setting in out
    assert "1000 vehicles × 1 h a day at 5 fps = 18.0 M frames a day" in out


def test_the_suite_on_ray_gives_what_it_gives_here(local_ray, visibility_model):
    from fogsight.export.evaluation.suite import run_drive, run_suite

    here = run_suite(2, 5, visibility_model, frames=3, settle=1)
    assert here == [run_drive(5, i, visibility_model, frames=3, settle=1) for i in range(2)]
    assert run_suite(2, 5, visibility_model, frames=3, settle=1, ray="local") == here


def test_eval_dehaze_per_image_on_ray_prints_what_it_prints_here(local_ray, dehaze_model, tmp_path, capsys):
    pytest.importorskip("torch")
    hazy = tmp_path / "hazy"
    hazy.mkdir()
    for i in range(2):
        write_rgb(hazy / f"H-{i}.png", hazy_scene(40, 48, seed=i))
    argv = ["eval", "dehaze", str(hazy), "--tune", "--per-image", "--iters", "2", "--particles", "3"]
    argv += ["--model", str(dehaze_model)]
    assert main(argv) == 0
    here = capsys.readouterr().out
    assert main([*argv, "--ray"]) == 0
    assert capsys.readouterr().out == here and here.count(": tuned W_d=") == 2
