"""Handlers of `fogsight export ...` (host extra)."""

from __future__ import annotations

import argparse
import sys

from fogsight.runtime.errors import FogsightError
from fogsight.runtime.models import default_model_path
from fogsight.runtime.params import load_params


def export_dehaze(args: argparse.Namespace) -> int:
    from fogsight.model.modules import Dehaze

    from .exporter import export_dehaze as export

    params = load_params(args.params) if args.params else None
    out = args.out or default_model_path("dehaze")
    try:
        hyper = {"patch": args.patch, "radius": args.radius, "eps": args.eps, "subsample": args.subsample}
        Dehaze(**hyper)
    except ValueError as error:
        raise FogsightError(str(error)) from None
    path = export(out, params, params_source=str(args.params) if args.params else "defaults", **hyper)
    print(f"wrote {path}", file=sys.stderr)
    return 0


def export_fade(args: argparse.Namespace) -> int:
    from .exporter import export_fade as export

    path = export(args.out or default_model_path("fade"))
    print(f"wrote {path}", file=sys.stderr)
    return 0


def export_visibility(args: argparse.Namespace) -> int:
    from pathlib import Path

    from fogsight.runtime.camera import DEFAULT_CAMERA, load_camera

    from .visibility_export import export_visibility as export

    camera = load_camera(args.camera) if args.camera else DEFAULT_CAMERA
    out = Path(args.out) if args.out else default_model_path("visibility")
    out.parent.mkdir(parents=True, exist_ok=True)
    path = export(out, camera)
    print(f"wrote {path}", file=sys.stderr)
    return 0
