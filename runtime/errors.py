"""The one error type the CLI turns into a one-line message (exit 2) instead of a traceback."""


class FogsightError(Exception):
    """A problem with the user's input or environment, stated in one line."""


def host_extra_missing(what: str) -> FogsightError:
    """The error for a host-only command run on a device install (no torch/kornia/onnx)."""
    return FogsightError(f"{what} needs the host extra (torch, kornia, onnx): pip install 'fogsight[host]'")
