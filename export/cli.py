"""Handlers of `fogsight export ...` (host extra)."""

from __future__ import annotations

import argparse
import sys

from fogsight.runtime.models import default_model_path
from fogsight.runtime.params import load_params


def export_dehaze(args: argparse.Namespace) -> int:
    from .exporter import export_dehaze as export

    params = load_params(args.params) if args.params else None
    out = args.out or default_model_path("dehaze")
    path = export(out, params, params_source=str(args.params) if args.params else "defaults")
    print(f"wrote {path}", file=sys.stderr)
    return 0
