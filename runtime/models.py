"""Where the exported models live, and how a command finds (or makes) the one it needs."""

from __future__ import annotations

import functools
import hashlib
import importlib
import importlib.resources
import os
import sys
from pathlib import Path

from .errors import FogsightError
from .version import __version__

# graph → the host-side function that exports it (module:function), imported only when needed.
_EXPORTERS = {
    "dehaze": "fogsight.export.exporter:export_dehaze",
    "fade": "fogsight.export.exporter:export_fade",
    "visibility": "fogsight.export.visibility_export:export_visibility",
}


def cache_dir() -> Path:
    """$FOGSIGHT_CACHE, else $XDG_CACHE_HOME/fogsight, else ~/.cache/fogsight."""
    if os.environ.get("FOGSIGHT_CACHE"):
        return Path(os.environ["FOGSIGHT_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache"
    return Path(base) / "fogsight"


@functools.lru_cache(maxsize=1)
def source_fingerprint() -> str:
    """A short hash of the code that builds the graphs (fogsight.model and fogsight.export), so a cached
    model is re-exported when that code changes, not only when the version does."""
    digest = hashlib.sha256()
    for package in ("fogsight.model", "fogsight.export"):
        try:
            files = sorted(
                (f for f in importlib.resources.files(package).iterdir() if f.name.endswith(".py")),
                key=lambda f: f.name,
            )
        except ModuleNotFoundError:
            continue
        for file in files:
            digest.update(file.name.encode())
            digest.update(file.read_bytes())
    return digest.hexdigest()[:12]


def default_model_path(graph: str) -> Path:
    """The cached model of this fogsight version and graph code."""
    return cache_dir() / "models" / f"{graph}-{__version__}-{source_fingerprint()}.onnx"


def resolve_model(graph: str, explicit: str | Path | None) -> Path:
    """The model file to load: the one given, else the cached one (exported first on a host install)."""
    if explicit is not None:
        path = Path(explicit)
        if not path.is_file():
            raise FogsightError(
                f"model {path} does not exist: make it with `fogsight export {graph} --out {path}`"
            )
        return path
    path = default_model_path(graph)
    if path.is_file():
        return path
    module_name, function_name = _EXPORTERS[graph].split(":")
    try:
        export = getattr(importlib.import_module(module_name), function_name)
    except ImportError:
        raise FogsightError(
            f"no {graph} model at {path}: make it on a host with `fogsight export {graph} --out {path}` "
            "(needs the host extra) or pass --model"
        ) from None
    print(f"exporting the {graph} model into {path} (once)", file=sys.stderr)
    export(path)
    return path
