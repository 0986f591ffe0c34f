"""Keep the memory a training step frees in the process for the next step (glibc's malloc on Linux).

By default glibc hands big freed blocks back to the OS: blocks above its mmap threshold are unmapped on
free, and free space at the top of the heap beyond the trim threshold is given back. A training step
allocates and frees hundreds of MB of activations and gradients, so the next step page-faults all of them
in again, and the kernel zeroes every page. On this project's 2-core CPU machine that made the stock
`lerobot-train` steps of the quick preset 1.1-1.3x slower (benchmarks/bench_training.py prints both). The
process keeps its peak memory either way: PyTorch's CUDA allocator caches freed blocks in the same spirit.
"""

import ctypes
import logging
import sys

# mallopt parameters from glibc's malloc.h.
M_TRIM_THRESHOLD = -1
M_TOP_PAD = -2
M_MMAP_THRESHOLD = -3

# The largest mmap threshold glibc accepts on 64-bit (half its 64 MiB heap size): blocks up to it come from
# the heap, so they are reused instead of being mapped afresh. Setting it also stops glibc from moving the
# threshold itself.
MMAP_THRESHOLD_BYTES = 32 << 20
# Free space at the top of the heap is given back to the OS only beyond this.
TRIM_THRESHOLD_BYTES = 1 << 30
# Extra room the heap grows by each time it must grow, so a growing step does not grow it page by page.
TOP_PAD_BYTES = 256 << 20

_applied: bool | None = None


def keep_freed_memory() -> bool:
    """Set glibc's malloc to keep freed memory for reuse (process-wide, once); True where it applied.

    A no-op returning False off Linux or on a C library without glibc's mallopt (musl, for example).
    """
    global _applied
    if _applied is not None:
        return _applied
    _applied = False
    if not sys.platform.startswith("linux"):
        return False
    try:
        mallopt = ctypes.CDLL("libc.so.6").mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    settings = (
        (M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES),
        (M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES),
        (M_TOP_PAD, TOP_PAD_BYTES),
    )
    _applied = all(mallopt(param, value) == 1 for param, value in settings)
    if not _applied:
        logging.info("glibc's mallopt refused the allocator settings; training runs with the defaults.")
    return _applied
