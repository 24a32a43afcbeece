"""The `fogsight` command.

argparse lives here alone: every subcommand calls a plain function, named as "module:function" and
imported only when it runs, with the parsed options as keyword arguments (`_call`), so the device-side
commands work on the base install (no torch) and `--help` stays instant. The host's exporter is
injected into the runtime's model cache here (`export_on_demand`).
"""

from __future__ import annotations

import argparse
import importlib
import sys

from fogsight.runtime import models
from fogsight.runtime.errors import FogsightError, host_extra_missing
from fogsight.runtime.models import default_model_path
from fogsight.runtime.params import load_params
from fogsight.runtime.version import __version__

# What the host extra brings; a device install lacks them.
HOST_PACKAGES = {"torch", "kornia", "onnx", "onnxscript", "scipy", "pyfade", "matplotlib"}


def _call(target: str, *names: str, **renamed: str):
    """A handler that calls the plain function `target` ("module:function", imported when it runs)
    with the parsed options as keyword arguments: each of `names` as itself, each `param=option` of
    `renamed` from that option. The Namespace stops here."""

    def run(args: argparse.Namespace) -> int:
        module_name, function_name = target.split(":")
        keywords = {name: getattr(args, name) for name in names}
        keywords.update({param: getattr(args, option) for param, option in renamed.items()})
        try:  # the host packages are imported where they are used: on a device, the first use says so
            return getattr(importlib.import_module(module_name), function_name)(**keywords)
        except ModuleNotFoundError as error:
            if (error.name or "").split(".")[0] in HOST_PACKAGES:
                raise host_extra_missing(f"fogsight {args.command}") from None
            raise

    return run


def _add_json(parser) -> None:
    parser.add_argument("--json", default=None, metavar="FILE", help="also write the results as JSON here")


def _add_export(sub) -> None:
    p = sub.add_parser("export", help="export a graph to ONNX or ORT format (host extra)")
    graphs = p.add_subparsers(dest="graph", required=True, metavar="GRAPH")
    d = graphs.add_parser("dehaze", help="the dark-channel dehazing graph")
    _add_export_target(d)
    d.add_argument("--params", default=None, help="params.json whose W_d, omega, t0 become the defaults")
    d.add_argument(
        "--patch", type=int, default=3, help="dark-channel patch side (3 as Shiau, 15 as He; default 3)"
    )
    d.add_argument("--radius", type=int, default=20, help="guided filter radius in pixels (default 20)")
    d.add_argument("--eps", type=float, default=1e-3, help="guided filter regularisation (default 1e-3)")
    d.add_argument(
        "--subsample", type=int, default=4, help="fast guided filter factor, 1 = exact (default 4)"
    )
    d.set_defaults(
        func=_call(
            "fogsight.export.cli:export_dehaze",
            *("out", "fmt", "params", "patch", "radius", "eps", "subsample"),
        )
    )
    f = graphs.add_parser("fade", help="the FADE fog-density graph")
    _add_export_target(f)
    f.set_defaults(func=_call("fogsight.export.cli:export_fade", "out", "fmt"))
    _add_export_visibility(graphs)


def _add_export_target(parser) -> None:
    parser.add_argument("--out", default=None, help="model file to write (default: the model cache)")
    parser.add_argument(
        "--format",
        dest="fmt",
        choices=("onnx", "ort"),
        default="onnx",
        help="onnx, or ort: the .onnx, the .ort beside it and its required_operators.config (default onnx)",
    )


def _add_export_visibility(graphs) -> None:
    v = graphs.add_parser("visibility", help="the per-frame fog and visibility graph")
    v.add_argument("--camera", default=None, help="camera.toml whose values become the defaults")
    _add_export_target(v)
    v.set_defaults(func=_call("fogsight.export.cli:export_visibility", "out", "fmt", "camera"))


def _add_dehaze(sub) -> None:
    p = sub.add_parser("dehaze", help="dehaze images with the ONNX graph (onnxruntime, no torch)")
    p.add_argument("inputs", nargs="+", metavar="IN", help="image files")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--params", default=None, help="params.json with W_d, omega, t0")
    p.add_argument("--model", default=None, help="dehaze ONNX model (default: the model cache)")
    p.add_argument("--maps", action="store_true", help="also write the transmission and dark-channel maps")
    p.add_argument("--threads", type=int, default=None, help="onnxruntime intra-op threads")
    p.set_defaults(
        func=_call(
            "fogsight.runtime.dehaze:dehaze_files", *("inputs", "out", "params", "model", "maps", "threads")
        )
    )


def _add_bench(sub) -> None:
    p = sub.add_parser("bench", help="benchmarks: print median timings")
    what = p.add_subparsers(dest="what", required=True, metavar="WHAT")
    d = what.add_parser("dehaze", help="dehazing graph: ORT 1 thread / all cores, torch eager, numpy/OpenCV")
    d.add_argument("--runs", type=int, default=30, help="timed runs per contender (default 30)")
    d.add_argument("--size", default="640x480", help="WxH of the frame (default 640x480)")
    _add_json(d)
    d.set_defaults(func=_call("fogsight.export.bench.graphs:bench_dehaze", "runs", "size", json_path="json"))
    f = what.add_parser("fade", help="FADE: batched torch against pyfade one image at a time")
    f.add_argument("--runs", type=int, default=3, help="timed runs (default 3)")
    f.add_argument("--batch", type=int, default=20, help="frames per batch (default 20)")
    f.add_argument("--size", default="640x480", help="WxH (default 640x480)")
    _add_json(f)
    f.set_defaults(
        func=_call("fogsight.export.bench.graphs:bench_fade", "runs", "batch", "size", json_path="json")
    )
    t = what.add_parser("tune", help="a PSO on FADE: batched against particle by particle with pyfade")
    t.add_argument("--particles", type=int, default=20, help="particles (default 20)")
    t.add_argument("--iters", type=int, default=20, help="iterations (default 20)")
    t.add_argument(
        "--baseline-iters", type=int, default=2, help="iterations of the pyfade search timed (default 2)"
    )
    t.add_argument("--size", default="640x480", help="WxH (default 640x480)")
    _add_objective(t)
    _add_json(t)
    t.set_defaults(
        func=_call(
            "fogsight.export.bench.graphs:bench_tune",
            "particles",
            "iters",
            "baseline_iters",
            "size",
            "objective",
            json_path="json",
        )
    )
    _add_bench_visibility(what)


def _add_bench_visibility(what) -> None:
    v = what.add_parser("visibility", help="the visibility graph: onnxruntime ms per frame on 1 thread")
    v.add_argument("--runs", type=int, default=30, help="timed runs per size (default 30)")
    v.add_argument("--sizes", default="512x383,640x480", help="WxH,... (default 512x383,640x480)")
    v.add_argument("--model", default=None, help="visibility ONNX model (default: a fresh export)")
    _add_json(v)
    v.set_defaults(
        func=_call(
            "fogsight.export.bench.visibility:bench_visibility", "runs", "sizes", "model", json_path="json"
        )
    )
    loop = what.add_parser("loop", help="the whole app loop: fps and latency, 1 and 2 threads, ± dehazing")
    loop.add_argument("--frames", type=int, default=200, help="frames per run (default 200)")
    loop.add_argument("--repeats", type=int, default=3, help="runs per setting; the median (default 3)")
    loop.add_argument("--threads", default="1,2", help="onnxruntime threads per session (default 1,2)")
    loop.add_argument("--size", default="640x480", help="WxH (default 640x480)")
    loop.add_argument("--distinct", type=int, default=50, help="distinct frames rendered (default 50)")
    loop.add_argument(
        "--fade-every", type=int, default=25, help="FADE every N frames with dehazing, 0: none (default 25)"
    )
    _add_json(loop)
    loop.set_defaults(
        func=_call(
            "fogsight.export.bench.loop:bench_loop",
            "frames",
            "repeats",
            "threads",
            "size",
            "distinct",
            "fade_every",
            json_path="json",
        )
    )
    soak = what.add_parser("soak", help="frames through the app loop; the growth of resident memory")
    soak.add_argument("--frames", type=int, default=10000, help="frames (default 10000)")
    soak.add_argument("--warmup", type=int, default=500, help="frames before the first sample (500)")
    soak.add_argument("--every", type=int, default=1000, help="frames between samples (default 1000)")
    soak.add_argument("--size", default="640x480", help="WxH (default 640x480)")
    soak.add_argument("--distinct", type=int, default=50, help="distinct frames rendered (default 50)")
    soak.add_argument("--dehaze", action="store_true", help="with dehazing (and FADE every 25 frames)")
    soak.add_argument(
        "--threads", dest="threads_per_session", type=int, default=1, help="onnxruntime threads (1)"
    )
    _add_json(soak)
    _add_bench_fleet(what)
    soak.set_defaults(
        func=_call(
            "fogsight.export.bench.loop:bench_soak",
            "frames",
            "warmup",
            "every",
            "size",
            "distinct",
            "dehaze",
            threads="threads_per_session",
            json_path="json",
        )
    )


def _add_bench_fleet(what) -> None:
    fleet = what.add_parser("fleet", help="fogsight batch on a local Ray: fps with 1 and 2 workers, overhead")
    fleet.add_argument("--drives", type=int, default=8, help="generated drives (default 8)")
    fleet.add_argument("--frames", type=int, default=40, help="frames per drive (default 40)")
    fleet.add_argument("--repeats", type=int, default=3, help="runs per setting; the median (default 3)")
    fleet.add_argument("--workers", default="1,2", help="worker counts to time (default 1,2)")
    fleet.add_argument("--dehaze", action="store_true", help="with dehazing (and FADE every 25 frames)")
    fleet.add_argument("--model", default=None, help="visibility ONNX model (default: the model cache)")
    _add_json(fleet)
    fleet.set_defaults(
        func=_call(
            "fogsight.export.bench.fleet:bench_fleet",
            *("drives", "frames", "repeats", "workers", "dehaze", "model"),
            json_path="json",
        )
    )


def _add_synth(sub) -> None:
    p = sub.add_parser("synth", help="render a synthetic foggy drive: PNG frames, camera.toml, truth.json")
    p.add_argument("outdir", metavar="OUTDIR", help="output folder (created if missing)")
    p.add_argument("--k", type=float, default=0.03, help="fog extinction coefficient, 1/m, 0..0.15 (0.03)")
    p.add_argument("--k-end", type=float, default=None, help="if given, k ramps linearly from --k to this")
    p.add_argument("--frames", type=int, default=100, help="number of frames (default 100)")
    p.add_argument("--camera", default=None, help="camera.toml (default: the built-in camera)")
    p.add_argument("--vehicle", type=float, default=None, metavar="M", help="a vehicle ahead at M metres")
    p.add_argument("--seed", type=int, default=0, help="random seed of the scenery (default 0)")
    p.add_argument("--fps", type=float, default=25.0, help="frame rate (default 25)")
    p.add_argument("--speed", type=float, default=20.0, help="driving speed in m/s (default 20)")
    p.add_argument("--airlight", type=float, default=0.9, help="airlight A∞, fraction of white (0.9)")
    p.add_argument("--pitch-amp", type=float, default=0.3, help="pitch oscillation amplitude, degrees (0.3)")
    p.add_argument("--overwrite", action="store_true", help="replace frame_*.png already in OUTDIR")
    p.set_defaults(
        func=_call(
            "fogsight.mobile_stub.synth:synth_to_folder",
            *("outdir", "k", "k_end", "frames", "camera", "vehicle", "seed", "fps", "speed", "airlight"),
            *("pitch_amp", "overwrite"),
        )
    )


def _add_run(sub) -> None:
    p = sub.add_parser(
        "run", help="the app loop: frames in, one JSON Lines record per frame, speed advisories out"
    )
    p.add_argument(
        "source",
        metavar="SOURCE",
        help="a video file, an image folder, a camera index, or synth[:k=0,k_end=0.15,frames=250,...]",
    )
    p.add_argument("--camera", default=None, help="camera.toml (default: the folder's; synth: built in)")
    p.add_argument("--jsonl", default=None, help="write one JSON record per frame here")
    p.add_argument("--video", default=None, help="write the annotated video here (MP4)")
    p.add_argument("--dehaze", action="store_true", help="also restore each frame (shown beside the view)")
    p.add_argument("--params", default=None, help="params.json with W_d, omega, t0 for --dehaze")
    p.add_argument("--threads", type=int, default=2, help="onnxruntime threads per session (default 2)")
    p.add_argument(
        "--realtime",
        action="store_true",
        help="camera clock at the source's fps; drop the frames not kept up with",
    )
    p.add_argument("--fps", type=float, default=None, help="frame rate of an image folder (default 25)")
    p.add_argument("--max-frames", type=int, default=None, help="stop after this many frames read")
    p.add_argument(
        "--view-size",
        default=None,
        metavar="WxH",
        help="the screen's size: with --dehaze the view is restored at the camera's size scaled to fit it",
    )
    _add_pipeline_options(p)
    p.set_defaults(
        func=_call(
            "fogsight.mobile_stub.app:run_app",
            *("dehaze", "params", "threads", "realtime", "fps", "max_frames", "fade_every", "friction"),
            *("model", "dehaze_model", "fade_model", "view_size"),
            source_spec="source",
            camera_path="camera",
            jsonl_path="jsonl",
            video_path="video",
        )
    )


def _add_pipeline_options(p) -> None:
    """The per-frame pipeline's options that `run` and `batch` share."""
    p.add_argument(
        "--fade-every", type=int, default=25, help="FADE of the dehazed view every N frames, 0 never (25)"
    )
    p.add_argument("--friction", default="wet", help="wet (0.35), dry (0.7) or a coefficient (default wet)")
    p.add_argument("--model", default=None, help="visibility ONNX model (default: the model cache)")
    p.add_argument("--dehaze-model", default=None, help="dehaze ONNX model (default: the model cache)")
    p.add_argument("--fade-model", default=None, help="FADE ONNX model (default: the model cache)")


def _add_batch(sub) -> None:
    p = sub.add_parser("batch", help="drives through the per-frame pipeline: records, fleet summary, plot")
    p.add_argument("sources", nargs="+", metavar="SOURCE", help="video files, image folders, .txt lists")
    p.add_argument("--out", required=True, help="output folder: <drive>.jsonl, summary.csv, visibility.png")
    p.add_argument("--camera", default=None, help="camera.toml of every drive (default: each folder's)")
    p.add_argument("--dehaze", action="store_true", help="also restore each frame (and measure FADE)")
    p.add_argument("--params", default=None, help="params.json with W_d, omega, t0 for --dehaze")
    p.add_argument("--fps", type=float, default=None, help="frame rate of image folders (default 25)")
    p.add_argument("--resume", action="store_true", help="skip the drives whose records are already in --out")
    _add_pipeline_options(p)
    _add_ray(p)
    p.set_defaults(
        func=_call(
            "fogsight.export.fleet:batch_drives",
            *("sources", "out", "resume", "ray", "workers", "camera", "dehaze", "params", "fps"),
            *("fade_every", "friction", "model", "dehaze_model", "fade_model"),
        )
    )


def _add_ray(p) -> None:
    p.add_argument(
        "--ray",
        nargs="?",
        const="local",
        default=None,
        metavar="ADDRESS",
        help="spread the work over Ray (fleet extra): a local Ray on this machine's cores, or the cluster "
        "at ADDRESS (auto, ray://head:10001)",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        help="with --ray: CPUs of a local Ray (default: all cores); without: local processes (default: 1; "
        "one per core for eval visibility --suite)",
    )


def _add_web(sub) -> None:
    p = sub.add_parser("web", help="the app as a web page (onnxruntime-web): build, serve, check in Chromium")
    what = p.add_subparsers(dest="what", required=True, metavar="WHAT")
    b = what.add_parser("build", help="write the page, onnxruntime-web and the models into a folder")
    b.add_argument("out", metavar="OUT", help="folder to write (created if missing)")
    b.add_argument("--camera", default=None, help="camera.toml whose values fill the page's form")
    b.add_argument("--model", default=None, help="visibility ONNX model (default: the model cache)")
    b.add_argument("--dehaze-model", default=None, help="dehaze ONNX model (default: the model cache)")
    b.set_defaults(func=_call("fogsight.mobile_stub.web:web_build", "out", "camera", "model", "dehaze_model"))
    s = what.add_parser("serve", help="serve a built page on localhost (COOP/COEP for WASM threads)")
    s.add_argument(
        "folder", nargs="?", default=None, metavar="FOLDER", help="built page (default: build one)"
    )
    s.add_argument("--port", type=int, default=8000, help="port on 127.0.0.1 (default 8000)")
    s.set_defaults(func=_call("fogsight.mobile_stub.web:web_serve", "folder", "port"))
    c = what.add_parser("check", help="run SOURCE through the page in headless Chromium; its records")
    c.add_argument("source", metavar="SOURCE", help="a video file, an image folder or synth:...")
    c.add_argument("--camera", default=None, help="camera.toml (default: the folder's; synth: built in)")
    c.add_argument("--jsonl", default=None, help="write the page's records here, one JSON object a line")
    c.add_argument("--screenshot", default=None, help="write a PNG of the page at the end here")
    c.add_argument("--dehaze", action="store_true", help="also run the dehazing graph in the page")
    c.add_argument("--threads", type=int, default=2, help="onnxruntime-web threads (default 2)")
    c.add_argument(
        "--bench",
        action="store_true",
        help="also measure fps (1, 2 threads, ± dehazing), "
        "native onnxruntime on the same frames, and the first advisory after page open",
    )
    c.add_argument("--model", default=None, help="visibility ONNX model (default: the model cache)")
    c.add_argument("--dehaze-model", default=None, help="dehaze ONNX model (default: the model cache)")
    _add_json(c)
    c.set_defaults(
        func=_call(
            "fogsight.export.bench.web:web_check",
            "source",
            "camera",
            "jsonl",
            "screenshot",
            "dehaze",
            "threads",
            "bench",
            "model",
            "dehaze_model",
            json_path="json",
        )
    )


def _add_fade(sub) -> None:
    p = sub.add_parser("fade", help="FADE fog density of images (onnxruntime, no torch)")
    p.add_argument("inputs", nargs="+", metavar="IMAGE", help="image files")
    p.add_argument("--json", action="store_true", help="one JSON object per line: path, fade, width, height")
    p.add_argument("--model", default=None, help="FADE ONNX model (default: the model cache)")
    p.add_argument("--threads", type=int, default=None, help="onnxruntime intra-op threads")
    p.set_defaults(
        func=_call("fogsight.runtime.fade:fade_files", "inputs", "model", "threads", json_lines="json")
    )


def _add_tune(sub) -> None:
    p = sub.add_parser("tune", help="tune W_d, omega, t0 by PSO on FADE (host extra)")
    p.add_argument("inputs", nargs="+", metavar="IMAGE", help="hazy images of one camera and condition")
    p.add_argument("--out", required=True, help="params.json to write")
    p.add_argument("--plot", default=None, help="convergence plot (PNG): best FADE against iteration")
    p.add_argument("--iters", type=int, default=20, help="PSO iterations (default 20)")
    p.add_argument("--particles", type=int, default=20, help="PSO particles (default 20)")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument(
        "--refine", type=int, default=0, metavar="N", help="gradient steps on FADE after PSO (default 0)"
    )
    p.add_argument(
        "--per-image", action="store_true", help="one parameter set per image (params-<name>.json)"
    )
    _add_objective(p)
    _add_ray(p)
    p.set_defaults(
        func=_call(
            "fogsight.export.fleet:tune_files",
            *("inputs", "out", "plot", "iters", "particles", "seed", "refine", "per_image", "objective"),
            *("ray", "workers"),
        )
    )


def _add_objective(p) -> None:
    p.add_argument(
        "--objective",
        choices=("fade", "guarded"),
        default="fade",
        help="fade: FADE alone (the paper's; default); guarded: FADE with penalties for a faithful view, "
        "searched in W_d ≤ 0.1, t0 ≤ 0.1",
    )


def _add_eval_paper(d) -> None:
    d.add_argument(
        "--paper",
        action="store_true",
        help="Padmini & Shankar's Tables III-VIII (and figures): classic five and five FRIDA images",
    )
    d.add_argument("--classic", default="../shared/data/hazy", help="--paper: the classic images' folder")
    d.add_argument("--frida", default="../shared/data/frida", help="--paper: the FRIDA folder")
    d.add_argument("--figures", default=None, metavar="DIR", help="--paper: write Figs. 3, 10, 12, 13 here")


def _add_eval(sub) -> None:
    p = sub.add_parser("eval", help="evaluations over data sets (host extra)")
    what = p.add_subparsers(dest="what", required=True, metavar="WHAT")
    d = what.add_parser("dehaze", help="FADE, e, r, sigma (and PSNR/SSIM with --clear): default vs tuned")
    d.add_argument("hazy_dirs", nargs="*", metavar="HAZY_DIR", help="folders of hazy images")
    d.add_argument("--clear", default=None, metavar="CLEAR_DIR", help="clear images (same name or number)")
    tuned = d.add_mutually_exclusive_group()
    tuned.add_argument("--params", default=None, help="tuned params.json to compare with the defaults")
    tuned.add_argument(
        "--tune", action="store_true", help="tune each folder's parameters first (PSO on FADE)"
    )
    d.add_argument("--tune-images", type=int, default=2, help="images per folder the tuning uses (default 2)")
    d.add_argument("--per-image", action="store_true", help="with --tune: one swarm per image, as the paper")
    _add_objective(d)
    _add_eval_paper(d)
    _add_ray(d)
    d.add_argument("--iters", type=int, default=20, help="PSO iterations for --tune (default 20)")
    d.add_argument("--particles", type=int, default=20, help="PSO particles for --tune (default 20)")
    d.add_argument("--sheet", default=None, help="contact sheet PNG: input | default | tuned")
    d.add_argument("--sheet-rows", type=int, default=6, help="images on the contact sheet (default 6)")
    d.add_argument("--model", default=None, help="dehaze ONNX model (default: the model cache)")
    d.add_argument("--threads", type=int, default=None, help="onnxruntime intra-op threads")
    d.set_defaults(
        func=_call(
            "fogsight.export.evaluation.dehaze:eval_dehaze",
            *("hazy_dirs", "tune_images", "per_image", "objective", "paper", "classic", "frida", "figures"),
            *("iters", "particles", "sheet", "sheet_rows", "model", "threads", "ray", "workers"),
            clear_dir="clear",
            params_path="params",
            tune_first="tune",
        )
    )
    _add_eval_visibility(what)


def _add_eval_visibility(what) -> None:
    v = what.add_parser(
        "visibility", help="visibility on generated drives (and FRIDA): error, classes, unsafe share"
    )
    v.add_argument("--frames", type=int, default=60, help="frames per generated drive (default 60)")
    v.add_argument("--settle", type=int, default=15, help="first frames left out of the statistics (15)")
    v.add_argument("--camera", default=None, help="camera.toml of the drives (default: the built-in camera)")
    v.add_argument("--model", default=None, help="visibility ONNX model (default: the model cache)")
    v.add_argument("--frida", default=None, metavar="DIR", help="also run the FRIDA fog folders in DIR")
    v.add_argument("--threads", type=int, default=None, help="onnxruntime intra-op threads")
    v.add_argument("--seed", type=int, default=0, help="scenery seed of the first drive (default 0)")
    v.add_argument("--ks", default=None, help=argparse.SUPPRESS)  # a subset of the drives, for quick runs
    v.add_argument(
        "--suite",
        type=int,
        default=None,
        metavar="N",
        help="N randomised drives of another renderer (about 300)",
    )
    v.add_argument("--jsonl", default=None, help="with --suite: one line per drive")
    v.add_argument(
        "--plot", default=None, help="with --suite: error against true distance, one point per drive"
    )
    v.add_argument(
        "--cityscapes",
        default=None,
        metavar="DIR",
        help="with --suite: fog by depth on the Cityscapes street",
    )
    _add_ray(v)
    v.set_defaults(
        func=_call(
            "fogsight.export.evaluation.visibility:eval_visibility",
            *("frames", "settle", "camera", "model", "frida", "threads", "seed", "ks", "suite"),
            *("jsonl", "plot", "cityscapes", "ray", "workers"),
        )
    )


# `fogsight export ...` (host extra)


def _export_out(graph: str, out: str | None, fmt: str):
    from pathlib import Path

    from fogsight.export.exporter import FORMATS

    return Path(out) if out else default_model_path(graph).with_suffix(FORMATS[fmt][0])


def export_dehaze(
    out: str | None = None,
    fmt: str = "onnx",
    params: str | None = None,
    patch: int = 3,
    radius: int = 20,
    eps: float = 1e-3,
    subsample: int = 4,
) -> int:
    """``fogsight export dehaze``: the graph with these hyper-parameters, `params`' values as defaults."""
    from fogsight.export.exporter import export_dehaze as export
    from fogsight.model.modules import Dehaze

    chosen = load_params(params) if params else None
    try:
        hyper = {"patch": patch, "radius": radius, "eps": eps, "subsample": subsample}
        Dehaze(**hyper)
    except ValueError as error:
        raise FogsightError(str(error)) from None
    source = str(params) if params else "defaults"
    path = export(_export_out("dehaze", out, fmt), chosen, source, fmt, **hyper)
    print(f"wrote {path}", file=sys.stderr)
    return 0


def export_fade(out: str | None = None, fmt: str = "onnx") -> int:
    """``fogsight export fade``."""
    from fogsight.export.exporter import export_fade as export

    path = export(_export_out("fade", out, fmt), fmt)
    print(f"wrote {path}", file=sys.stderr)
    return 0


def export_visibility(out: str | None = None, fmt: str = "onnx", camera: str | None = None) -> int:
    """``fogsight export visibility``: the camera.toml's values become the graph's defaults."""
    from fogsight.export.exporter import export_visibility as export
    from fogsight.runtime.camera import DEFAULT_CAMERA, load_camera

    chosen = load_camera(camera) if camera else DEFAULT_CAMERA
    path = export(_export_out("visibility", out, fmt), chosen, fmt)
    print(f"wrote {path}", file=sys.stderr)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fogsight",
        description="Daytime fog detection, visibility, speed advisory and dehazing from one forward camera.",
    )
    parser.add_argument("--version", action="version", version=f"fogsight {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    commands = (_add_run, _add_batch, _add_export, _add_dehaze, _add_fade, _add_tune, _add_eval, _add_synth)
    for add in (*commands, _add_bench, _add_web):
        add(sub)
    return parser


def export_on_demand(graph: str, path) -> None:
    """What the runtime calls when a cached model is missing: export it here (ImportError without the
    host extra, which the runtime turns into the command to run on a host)."""
    from fogsight.export.exporter import export_graph

    export_graph(graph, path)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    models.set_exporter(export_on_demand)
    try:
        return int(args.func(args) or 0)
    except FogsightError as error:
        print(f"fogsight: error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("fogsight: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
