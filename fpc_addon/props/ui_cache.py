"""Facts the panels show that cost disk access or a walk over mesh data (images of a
dataset on disk, takes in a folder, landmarks marked on a mesh), computed once and kept
until something that changes them happens.

``draw()`` and ``poll()`` read only :func:`cached`; FPC's own changes invalidate
(:func:`invalidate`: a job that wrote files, an operator that marked landmarks, an edit
of a path), and :mod:`..file_state` clears everything on file load, undo and redo.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from typing import TypeVar

T = TypeVar("T")

_VALUES: dict[tuple[str, Hashable], object] = {}


def cached(topic: str, key: Hashable, compute: Callable[[], T]) -> T:
    """The value of ``compute()`` for ``(topic, key)``, computed on first use only."""
    slot = (topic, key)
    if slot not in _VALUES:
        _VALUES[slot] = compute()
    return _VALUES[slot]  # type: ignore[return-value]


def invalidate(topic: str) -> None:
    """Forget every cached value of ``topic``."""
    for slot in [s for s in _VALUES if s[0] == topic]:
        del _VALUES[slot]


def clear() -> None:
    """Forget everything (file load, undo, redo, unregister)."""
    _VALUES.clear()
