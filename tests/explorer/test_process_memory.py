"""The allocator's free pages go back to the system between missions (campaign workers, the soak)."""

from __future__ import annotations

import sys

import numpy as np
import pytest

from explorer.process_memory import release_freed_memory, rss_mb


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's malloc_trim and /proc are Linux's")
def test_freed_heap_held_by_the_allocator_is_given_back() -> None:
    # 64 KB blocks sit below glibc's mmap threshold, so they come from the heap; freeing every other one
    # leaves holes no heap-top trim can return: the pattern of a mission's maps and fields.
    blocks = [np.ones(8192) for _ in range(4000)]  # 4000 x 64 KB = 262 MB, touched
    kept = blocks[1::2]
    del blocks
    held = rss_mb()
    assert release_freed_memory()
    after = rss_mb()
    assert held - after > 0.5 * 131, f"resident {held:.0f} MB before the release, {after:.0f} MB after"
    assert all(float(b[0]) == 1.0 for b in kept)  # what is still in use is untouched
