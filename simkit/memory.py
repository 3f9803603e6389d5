"""Keep freed memory in the process: a batched step allocates many temporaries of 0.1–10 MB;
glibc returns each one to the OS on free (mmap threshold 128 KiB, adapting upward only slowly),
so every step pays fresh page faults. Raising the thresholds makes large B ~40 % faster. The
NumPy engine asks for it when it starts its first batch (`simkit.engine.NumpySim`), not at import:
importing the package changes nothing in the process."""
from __future__ import annotations

import ctypes
import functools
import sys

M_TRIM_THRESHOLD, M_TOP_PAD, M_MMAP_THRESHOLD = -1, -2, -3


@functools.cache
def keep_freed_memory(mmap_threshold: int = 256 << 20) -> bool:
    """Ask glibc malloc to serve big blocks from the heap and not trim it; False elsewhere."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return False
    ok = libc.mallopt(M_MMAP_THRESHOLD, mmap_threshold) == 1
    libc.mallopt(M_TRIM_THRESHOLD, 2 * mmap_threshold)
    libc.mallopt(M_TOP_PAD, 64 << 20)
    return ok
