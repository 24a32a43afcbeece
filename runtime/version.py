"""The distribution's version, read from its metadata so there is one source (pyproject.toml)."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("fogsight")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0.0.0+unknown"
