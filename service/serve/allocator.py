"""glibc malloc tuned for a server that builds arrays of the same sizes on every request: memory
a detection freed is kept for the next one, instead of handed back to the kernel and then
faulted in again, page by page, zeroed."""

from __future__ import annotations

import ctypes
import ctypes.util
import logging

log = logging.getLogger("graspd.server")

REUSE_BELOW_BYTES = 64 * 2**20
"""glibc's mmap and trim thresholds (bytes): blocks up to this size come from malloc's heap
and stay there when freed, and up to this much free memory is kept at a heap's top. A
detection's clouds, masks and grids are 1-40 MB; by default glibc maps most of them afresh
each time (its threshold adapts only up to 32 MiB) and trims the heap behind them. Larger
blocks (full-resolution views) are still mapped and returned on free, so what an idle
server keeps stays near its working set. A worker thread's arena keeps less: glibc unmaps
each of its heaps (64 MiB at most) once it is empty. Measured on the bundled sample and the
real scenes: docs/benchmarks.md, Memory kept for the next request."""

_M_TRIM_THRESHOLD, _M_MMAP_THRESHOLD = -1, -3  # mallopt's parameters (glibc's malloc.h)


def reuse_freed_memory() -> bool:
    """Set glibc malloc's mmap and trim thresholds to REUSE_BELOW_BYTES for this process; False
    (and nothing changed) where the C library is not glibc (musl, macOS)."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c"))
    except OSError:
        libc = None
    if not hasattr(libc, "gnu_get_libc_version"):  # musl's mallopt does nothing
        log.info("malloc left at its defaults: the C library is not glibc")
        return False
    libc.mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    done = libc.mallopt(_M_MMAP_THRESHOLD, REUSE_BELOW_BYTES) == 1
    done = libc.mallopt(_M_TRIM_THRESHOLD, REUSE_BELOW_BYTES) == 1 and done
    if not done:
        log.warning("glibc refused malloc's thresholds", extra={"bytes": REUSE_BELOW_BYTES})
    return done
