"""The metadata a fogsight ONNX model carries, and the check the runtime makes before using one.

The exporter writes one JSON document under the key "fogsight" of the model's metadata_props;
onnxruntime reads it back (custom_metadata_map) without the onnx package.
"""

from __future__ import annotations

import json
from typing import Any

from .errors import FogsightError

METADATA_KEY = "fogsight"
# The interface of the graphs (inputs, outputs, units). A model of another format is refused.
FORMAT = 1


def make_metadata(graph: str, fogsight_version: str, opset: int, **fields: Any) -> dict[str, str]:
    """The metadata_props entries for a model: {METADATA_KEY: json}."""
    document = {
        "producer": "fogsight",
        "format": FORMAT,
        "graph": graph,
        "fogsight_version": fogsight_version,
    }
    document["opset"] = opset
    document.update(fields)
    return {METADATA_KEY: json.dumps(document, sort_keys=True)}


def parse_metadata(custom_metadata: dict[str, str], graph: str, source: str) -> dict[str, Any]:
    """Validate a model's metadata map (from onnxruntime's get_modelmeta().custom_metadata_map).

    Raises FogsightError when the model is not a fogsight model, is of another format, or is not the
    expected graph.
    """
    raw = custom_metadata.get(METADATA_KEY)
    if raw is None:
        raise FogsightError(f"{source} is not a fogsight model (no '{METADATA_KEY}' metadata)")
    try:
        document = json.loads(raw)
    except json.JSONDecodeError:
        raise FogsightError(f"{source} has unreadable fogsight metadata") from None
    if not isinstance(document, dict) or document.get("producer") != "fogsight":
        raise FogsightError(f"{source} is not a fogsight model")
    if document.get("format") != FORMAT:
        raise FogsightError(
            f"{source} has model format {document.get('format')!r}, this runtime reads format {FORMAT}: "
            "re-export it with this fogsight version"
        )
    if document.get("graph") != graph:
        raise FogsightError(f"{source} is a '{document.get('graph')}' model, expected '{graph}'")
    return document
