"""The benchmarks run and report every contender, with a verdict per target and the same results as
JSON (their figures are not asserted: timings belong to the benchmark, not to the tests)."""

from __future__ import annotations

import pytest

pytest.importorskip("torch")

import json

from fogsight.export.bench.kit import Report, targets
from fogsight.export.cli import main


def test_bench_dehaze_reports_every_contender(dehaze_model, capsys):
    # dehaze_model exported the graph in this process, so the benchmark's export is quick.
    assert main(["bench", "dehaze", "--runs", "1", "--size", "64x48"]) == 0
    out = capsys.readouterr().out
    for contender in ("onnxruntime, 1 thread", "torch eager, 1 thread", "numpy/OpenCV reference"):
        assert contender in out
    assert "machine:" in out and "versions:" in out


def test_bench_rejects_a_bad_size(capsys):
    assert main(["bench", "dehaze", "--size", "big"]) == 2
    assert "--size" in capsys.readouterr().err


def test_bench_tune_reports_every_contender(capsys):
    pytest.importorskip("pyfade")
    args = ["bench", "tune", "--size", "64x48", "--particles", "3", "--iters", "2", "--baseline-iters", "1"]
    assert main(args) == 0
    out = capsys.readouterr().out
    for contender in ("batched torch dehazing + FADE", "particle by particle, pyfade fitness", "speed-up"):
        assert contender in out
    from fogsight.model import fitness

    assert ("compiled fitness (fogsight tune)" in out) == fitness.available


def test_bench_visibility_reports_the_target_and_writes_json(visibility_model, tmp_path, capsys):
    out_json = tmp_path / "visibility.json"
    args = ["bench", "visibility", "--runs", "1", "--sizes", "512x383", "--model", str(visibility_model)]
    assert main([*args, "--json", str(out_json)]) == 0
    out = capsys.readouterr().out
    assert "machine:" in out and "versions:" in out and "512x383" in out
    limit = targets("visibility")["ms_512x383"]["max"]
    assert f"target visibility graph, onnxruntime, 1 thread, 512x383: <= {limit:g}:" in out
    document = json.loads(out_json.read_text())
    assert document["bench"] == "visibility" and document["rows"][0]["size"] == "512x383"
    verdicts = {v["figure"]: v for v in document["targets"]}
    assert set(verdicts) == {"ms_512x383", "ratio_to_opencv_512x383"}
    assert verdicts["ms_512x383"]["met"] == (document["figures"]["ms_512x383"] <= limit)
    # the ratio is the graph's time over OpenCV's Canny + HoughLines, both timed in that run
    row = document["rows"][0]
    assert row["opencv_ms"] > 0 and row["ratio_to_opencv"] == document["figures"]["ratio_to_opencv_512x383"]
    assert verdicts["ratio_to_opencv_512x383"]["met"] == (row["ratio_to_opencv"] <= 1.0)


def test_report_judges_each_measured_figure_against_its_target(capsys):
    report = Report("soak", "a test", {})
    report.figure("rss_growth_mb", 12.0)
    report.figure("unjudged", 1.0)
    (verdict,) = report.verdicts()
    assert verdict["figure"] == "rss_growth_mb" and verdict["met"] is False
    report.figures["rss_growth_mb"] = 0.5
    assert report.verdicts()[0]["met"] is True
    assert report.finish() == 0 and "MISSED" not in capsys.readouterr().out


def test_bench_soak_reports_memory_growth(visibility_model, tmp_path, capsys, monkeypatch):
    from fogsight.runtime import models

    monkeypatch.setattr(models, "default_model_path", lambda graph: visibility_model)
    out_json = tmp_path / "soak.json"
    args = ["bench", "soak", "--frames", "6", "--warmup", "2", "--every", "2", "--size", "64x48"]
    assert main([*args, "--distinct", "2", "--json", str(out_json)]) == 0
    document = json.loads(out_json.read_text())
    assert [row["frame"] for row in document["rows"]] == [2, 4, 6]
    assert "rss_growth_mb" in document["figures"] and document["targets"][0]["figure"] == "rss_growth_mb"


def test_bench_loop_runs_without_fade_and_judges_only_the_default(
    visibility_model, dehaze_model, tmp_path, capsys, monkeypatch
):
    from fogsight.runtime import models

    paths = {"visibility": visibility_model, "dehaze": dehaze_model}
    monkeypatch.setattr(models, "default_model_path", paths.__getitem__)  # no FADE model is asked for
    out_json = tmp_path / "loop.json"
    args = ["bench", "loop", "--frames", "4", "--repeats", "1", "--threads", "1", "--size", "64x48"]
    assert main([*args, "--distinct", "2", "--fade-every", "0", "--json", str(out_json)]) == 0
    document = json.loads(out_json.read_text())
    assert document["settings"]["fade_every"] == 0 and "no FADE" in capsys.readouterr().out
    assert [row["dehaze"] for row in document["rows"]] == ["no", "yes"]
    assert document["rows"][1]["frame_over_reference"] > 0
    assert document["targets"] == []  # judged at 640x480 with FADE every 25 frames only


def test_bench_loop_rejects_a_negative_fade_cadence(capsys):
    assert main(["bench", "loop", "--fade-every", "-1"]) == 2
    assert "--fade-every must be >= 0" in capsys.readouterr().err
