"""The memory of a process that runs mission after mission (campaign workers, the soak).

A mission allocates and frees many large numpy arrays: maps, distance fields, scans. glibc's allocator
keeps what is freed inside its heap arenas for reuse, and its mmap threshold rises with the largest block
freed, so after missions in large buildings a long-lived process holds hundreds of MB that no object
uses. Measured (60 missions with every fault class of the matrix, one process): resident memory wandered
349-408 MB, but 341-348 MB after the allocator was asked to give back its free pages, with the count of
Python objects flat. :func:`release_freed_memory` after each mission returns those pages, so resident
memory measures what the process holds.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import gc
import os

def _malloc_trim():  # type: ignore[no-untyped-def]
    """glibc's ``malloc_trim``, or None where the C library has none."""
    name = ctypes.util.find_library("c")
    return getattr(ctypes.CDLL(name), "malloc_trim", None) if name is not None else None


_MALLOC_TRIM = _malloc_trim()


def rss_mb() -> float:
    """Resident memory of this process now (Linux /proc), MB."""
    with open("/proc/self/statm") as f:
        pages = int(f.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 1e6


def release_freed_memory() -> bool:
    """Collect the garbage cycles a mission leaves (its objects refer to each other, so reference counts
    alone never free them), then hand the allocator's free heap pages back to the system (glibc
    ``malloc_trim(0)``). True if pages went back; False where the C library has no such call (musl,
    macOS), where nothing is needed."""
    gc.collect()
    return bool(_MALLOC_TRIM(0)) if _MALLOC_TRIM is not None else False
