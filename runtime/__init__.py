"""Device side of fogsight: numpy, onnxruntime and OpenCV only (never torch)."""

from .version import __version__

__all__ = ["__version__"]
