"""Optional heavy dependencies, imported on first use.

Blender's bundled Python has numpy but neither OpenCV nor torch; those run in the
worker Python (``fpc_addon.jobs``). Modules whose *import* must work inside Blender
(so that registering the extension and drawing its panels never needs them) take
``cv2`` from here: the real module loads on the first attribute access, and where it is
missing that access raises :class:`MissingDependency` with the fix.
"""

from __future__ import annotations

import sys
from types import ModuleType

WORKER_HINT = (
    "needs the worker Python with torch/OpenCV: set it in FPC preferences "
    "(or run the `fpc` CLI from the extension's .venv)"
)


class MissingDependency(ImportError, RuntimeError):
    """An optional package (cv2, torch) is not installed in this Python.

    Also a ``RuntimeError`` so that operators' ordinary error handling reports it."""


def available(name: str) -> bool:
    """Whether ``import name`` works in this process (the result is not cached)."""
    try:
        __import__(name)
    except ImportError:
        return False
    return True


def require(name: str, purpose: str = "this step") -> ModuleType:
    """``import name`` or raise :class:`MissingDependency` naming ``purpose`` and the fix."""
    try:
        __import__(name)  # through builtins.__import__, so import hooks see it
    except ImportError as exc:
        pretty = {"cv2": "OpenCV (cv2)", "torch": "torch"}.get(name, name)
        raise MissingDependency(
            f"{purpose} {WORKER_HINT}; {pretty} is not installed in this Python ({exc})"
        ) from None
    return sys.modules[name]


def module_if_available(name: str) -> ModuleType | None:
    """``name`` imported, or None where it is not installed: for code with a fallback
    (PNG I/O without OpenCV) rather than a hard need (:data:`cv2`, :func:`require`)."""
    return sys.modules[name] if available(name) else None


class LazyModule:
    """A stand-in for a module that imports it on first attribute access."""

    def __init__(self, name: str) -> None:
        self._name = name
        self._module: ModuleType | None = None

    def __getattr__(self, attr: str):
        if attr.startswith("__"):
            raise AttributeError(attr)
        if self._module is None:
            self._module = require(self._name, f"using {self._name}.{attr}:")
        return getattr(self._module, attr)

    def __repr__(self) -> str:
        return f"<lazy module {self._name!r}>"


cv2 = LazyModule("cv2")
