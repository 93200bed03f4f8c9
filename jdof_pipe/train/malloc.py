"""Keep freed heap memory for reuse during CPU training (glibc only; a no-op elsewhere).

A CPU training step allocates and frees the same large tensors every step (the k+1 region copies
and their loss maps at full resolution). glibc serves every allocation above its mmap threshold
(at most 32 MB) with fresh ``mmap``'ed pages and unmaps them on free, so each step pays for
zero-filling page faults again: measured at 416x128, batch 4, k = 3, 0.2-0.5 M minor faults and
1.4-2 s of system time per step (~30 % of it). With mmap disabled and the trim threshold raised,
freed blocks stay in the heap and are reused; the process keeps its peak heap (what the next
step needs anyway).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

M_TRIM_THRESHOLD = -1
M_MMAP_MAX = -4


def keep_freed_memory() -> bool:
    """Apply the two ``mallopt`` settings; True when glibc accepted both."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
    return mallopt(M_MMAP_MAX, 0) == 1 and mallopt(M_TRIM_THRESHOLD, 2**31 - 1) == 1
