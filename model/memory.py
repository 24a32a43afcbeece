"""Process-wide allocator settings for the host's batched torch work (tuning, evaluation, benchmarks)."""

from __future__ import annotations

import ctypes
import ctypes.util

# glibc's mallopt parameters (malloc.h).
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
# Frame-sized tensors (a 640×480 float64 plane is 2.5 MB, a stack of planes a few times that) come from
# the heap, and up to this much freed memory stays there.
_MMAP_THRESHOLD_BYTES = 32 << 20  # glibc's largest
_TRIM_THRESHOLD_BYTES = 1 << 30


def retain_freed_memory() -> bool:
    """Keep freed memory in the process instead of handing it back to the kernel after every op.

    Batched FADE and dehazing allocate and free frame-sized tensors op after op. By default glibc
    serves the larger ones with fresh mappings and trims the heap when they are freed, so each op's
    output is page-faulted and zeroed anew: FADE of 640×480 frames took about 405 000 minor faults and
    43 ms per frame, against 84 000 and 33 ms with these settings, at the same peak memory. Call it
    once, early, in a host command. Returns False where the C library has no mallopt (not glibc).
    """
    name = ctypes.util.find_library("c")
    try:
        mallopt = ctypes.CDLL(name).mallopt
    except (OSError, AttributeError, TypeError):
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    set_mmap = mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD_BYTES)
    set_trim = mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD_BYTES)
    return bool(set_mmap and set_trim)
