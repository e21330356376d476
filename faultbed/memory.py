"""Giving freed memory back to the operating system, for long processes on a budget.

A process's resident size counts memory its allocators keep after it was freed:
glibc keeps freed blocks below its adaptive mmap threshold inside the heap, and
pyarrow's pool keeps what it decoded with. ``faultbed online`` is budgeted by its
peak resident size over a 10-hour stream (docs/command-line.md, "Long online
runs"), so it gives that memory back at the points where large temporaries have
just been freed (after loading, after each recording's columns are decoded, before
the final VUS-PR). This module imports nothing of faultbed's.

Examples
--------
>>> give_back_freed_memory()  # nothing to see: only the resident size changes
"""

from __future__ import annotations

import ctypes
import sys

__all__ = ["give_back_arrow_memory", "give_back_freed_memory"]


def give_back_arrow_memory() -> None:
    """Return what pyarrow's pool keeps of memory it freed (if pyarrow is loaded):
    cheap enough to call after each column or row group a long loop decodes."""
    pa = sys.modules.get("pyarrow")
    if pa is not None:
        pa.default_memory_pool().release_unused()


def give_back_freed_memory() -> None:
    """Return the free pages of pyarrow's pool (if pyarrow is loaded) and of the C
    heap (glibc's ``malloc_trim``; nothing elsewhere) to the operating system."""
    give_back_arrow_memory()
    try:
        trim = ctypes.CDLL(None).malloc_trim
    except (OSError, AttributeError):  # not glibc
        return
    trim(0)
