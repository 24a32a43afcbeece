"""The `fogsight` command.

Every subcommand's handler is named as "module:function" and imported only when it runs, so the
device-side commands work on the base install (no torch) and `--help` stays instant.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from .errors import FogsightError
from .version import __version__


def _handler(target: str):
    def run(args: argparse.Namespace) -> int:
        module_name, function_name = target.split(":")
        return getattr(importlib.import_module(module_name), function_name)(args)

    return run


def _add_export(sub) -> None:
    p = sub.add_parser("export", help="export a graph to ONNX (host extra)")
    graphs = p.add_subparsers(dest="graph", required=True, metavar="GRAPH")
    d = graphs.add_parser("dehaze", help="the dark-channel dehazing graph")
    d.add_argument("--out", default=None, help="ONNX file to write (default: the model cache)")
    d.add_argument("--params", default=None, help="params.json whose W_d, omega, t0 become the defaults")
    d.add_argument(
        "--patch", type=int, default=3, help="dark-channel patch side (3 as Shiau, 15 as He; default 3)"
    )
    d.add_argument("--radius", type=int, default=20, help="guided filter radius in pixels (default 20)")
    d.add_argument("--eps", type=float, default=1e-3, help="guided filter regularisation (default 1e-3)")
    d.add_argument(
        "--subsample", type=int, default=4, help="fast guided filter factor, 1 = exact (default 4)"
    )
    d.set_defaults(func=_handler("fogsight.export.cli:export_dehaze"))


def _add_dehaze(sub) -> None:
    p = sub.add_parser("dehaze", help="dehaze images with the ONNX graph (onnxruntime, no torch)")
    p.add_argument("inputs", nargs="+", metavar="IN", help="image files")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--params", default=None, help="params.json with W_d, omega, t0")
    p.add_argument("--model", default=None, help="dehaze ONNX model (default: the model cache)")
    p.add_argument("--maps", action="store_true", help="also write the transmission and dark-channel maps")
    p.add_argument("--threads", type=int, default=None, help="onnxruntime intra-op threads")
    p.set_defaults(func=_handler("fogsight.runtime.dehaze:cli_dehaze"))


def _add_bench(sub) -> None:
    p = sub.add_parser("bench", help="benchmarks: print median timings")
    what = p.add_subparsers(dest="what", required=True, metavar="WHAT")
    d = what.add_parser("dehaze", help="dehazing graph: ORT 1 thread / all cores, torch eager, numpy/OpenCV")
    d.add_argument("--runs", type=int, default=30, help="timed runs per contender (default 30)")
    d.add_argument("--size", default="640x480", help="WxH of the frame (default 640x480)")
    d.set_defaults(func=_handler("fogsight.export.bench:bench_dehaze"))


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
    p.set_defaults(func=_handler("fogsight.runtime.synth:cli_synth"))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="fogsight",
        description="Daytime fog detection, visibility, speed advisory and dehazing from one forward camera.",
    )
    parser.add_argument("--version", action="version", version=f"fogsight {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for add in (_add_export, _add_dehaze, _add_synth, _add_bench):
        add(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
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
