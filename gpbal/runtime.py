"""Process-wide settings the closed loop's speed depends on (applied by the pipelines, not on import).

Large batches allocate tensors of tens of MB many times per control step (the bikebot at B = 1024: 25 MB
``B x D x D`` matrices, 51 MB ``(H+1) x B x 2m x D`` sensitivities). glibc's allocator serves blocks above its mmap
threshold (at most 32 MB by default) with fresh ``mmap`` pages and unmaps them on free, so every such tensor is
paid again in page faults: measured 12,545 minor faults (4.4 us each) for one 51 MB tensor, a 55 ms fill that
takes 4-6 ms in retained memory. Keeping freed blocks in the heap removes that: the bikebot's B = 1024 closed loop
went from 359 to 555 robot-steps/s. The cost is a resident size that stays at its peak.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

#: glibc's ``mallopt`` parameters (malloc.h)
M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3


def retain_freed_memory(mmap_threshold: int = 1 << 30) -> bool:
    """Serve allocations below ``mmap_threshold`` bytes from the heap and never give freed heap back to the OS
    (glibc ``mallopt``). Returns whether the allocator took the settings (``False`` off Linux/glibc: a no-op)."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    except OSError:
        return False
    mallopt = getattr(libc, "mallopt", None)
    if mallopt is None:  # a libc without it (musl)
        return False
    return bool(mallopt(M_MMAP_THRESHOLD, int(mmap_threshold))) and bool(mallopt(M_TRIM_THRESHOLD, 2**31 - 1))
