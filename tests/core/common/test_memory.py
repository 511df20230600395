"""core.common.memory: freed heap memory handed back to the system where glibc allows."""

from __future__ import annotations

import platform
import sys

import numpy as np

from fpc.core.common import memory


def test_freed_memory_is_released_on_glibc_and_nothing_breaks_elsewhere():
    blocks = [np.ones(20_000) for _ in range(200)]  # 160 kB each, from the heap
    del blocks
    released = memory.release_freed_memory()
    glibc = sys.platform.startswith("linux") and platform.libc_ver()[0] == "glibc"
    assert released is glibc
    assert memory.release_freed_memory() is released  # and again, harmlessly
