"""Handing freed memory back to the system between the long stages of a capture.

glibc keeps memory that Python and numpy have freed in its heap for reuse, and a long take
leaves much of it there: after a 4,000-frame capture, 52 MB that nothing used any more
(docs/benchmarks.md, "Preprocessing and memory of long takes"). ``malloc_trim(0)`` returns
it. Elsewhere (macOS, Windows, musl) there is no such call and this does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys
from functools import lru_cache


@lru_cache(maxsize=1)
def _malloc_trim():
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        return libc.malloc_trim
    except (OSError, AttributeError):  # not glibc
        return None


def release_freed_memory() -> bool:
    """Return the heap's freed memory to the system; True where the C library can."""
    trim = _malloc_trim()
    if trim is None:
        return False
    trim(0)
    return True
