"""glibc's allocator set up for torch on the CPU.

torch's CPU allocator caches nothing: every tensor is malloc'd and freed. glibc serves a block above its mmap
threshold with fresh pages from the kernel and returns the heap's free top past its trim threshold, so each
training step faults in the pages of its activations anew (a VAE step at batch 128: ~2,400 page faults, 6-8 ms
of system time in ~60 ms). Fixed thresholds keep freed blocks in the heap for the next step; the process's
peak heap stays mapped until it ends. RIG_AUTOTUNE_MALLOC=default leaves glibc as it is (`make bench`'s "before").
"""

from __future__ import annotations

import ctypes
import os

MALLOC_VAR = "RIG_AUTOTUNE_MALLOC"

M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD = 32 * 2**20
"""the largest that glibc takes on 64-bit (DEFAULT_MMAP_THRESHOLD_MAX); larger blocks are still mmap'd"""
TRIM_THRESHOLD = 2**31 - 1
"""mallopt's int: the heap's free top is never handed back"""


def keep_freed_memory() -> bool:
    """Keeps freed memory in the process for reuse; False where the C library is not glibc or MALLOC_VAR says
    `default` (nothing changes)."""
    if os.environ.get(MALLOC_VAR) == "default":
        return False
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
    return mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD) == 1 and mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD) == 1
