"""`retain_freed_memory`: a frame-sized block comes from the heap and stays there once freed."""

from __future__ import annotations

import subprocess
import sys

import pytest

# In a fresh process: hold a 20 MB block, free it, and print (bytes mmapped for it, heap size after it
# was freed), from glibc's mallinfo2.
_PROBE = """
import ctypes, sys
libc = ctypes.CDLL(None)
class Info(ctypes.Structure):
    _fields_ = [(name, ctypes.c_size_t) for name in (
        "arena", "ordblks", "smblks", "hblks", "hblkhd",
        "usmblks", "fsmblks", "uordblks", "fordblks", "keepcost")]
libc.mallinfo2.restype = Info
libc.malloc.restype, libc.malloc.argtypes = ctypes.c_void_p, (ctypes.c_size_t,)
libc.free.argtypes = (ctypes.c_void_p,)
if sys.argv[1] == "retain":
    from fogsight.model.memory import retain_freed_memory
    assert retain_freed_memory()
before = libc.mallinfo2().hblkhd
block = libc.malloc(20 << 20)
mapped = libc.mallinfo2().hblkhd - before
libc.free(block)
print(mapped, libc.mallinfo2().arena)
"""


def _probe(mode: str) -> tuple[int, int]:
    out = subprocess.run([sys.executable, "-c", _PROBE, mode], capture_output=True, text=True, check=True)
    mapped, heap = out.stdout.split()
    return int(mapped), int(heap)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt and mallinfo2")
def test_frame_sized_blocks_come_from_the_heap_and_stay_there():
    mapped, _ = _probe("default")
    assert mapped >= 20 << 20  # glibc's default: a fresh mapping, unmapped (and re-faulted) each time
    mapped, heap = _probe("retain")
    assert mapped == 0
    assert heap >= 20 << 20  # freed, but kept for the next op
