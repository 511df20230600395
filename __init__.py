"""FPC: monocular facial performance capture for Blender.

Inside Blender this package is the extension (``bl_ext.<repo>.fpc``); outside it
(tests, CLI, background workers) it is importable as ``fpc``. Importing the package
costs nothing: bpy-side modules load only in :func:`register`, so ``fpc.core`` works
in a process without bpy.

This file is the one place that registers the extension: every UI/operator module in
``MODULE_NAMES`` exports ``CLASSES`` (registered in order) and may define
``register_properties()`` / ``unregister_properties()`` for the PointerProperties it hangs
on Blender's ID types. It sits at the top because it imports every layer below.
:func:`register` also adds the file-state handlers (``fpc_addon.file_state``) and, inside
Blender, names the extension ``fpc`` too, so scripts import ``from fpc import api``;
:func:`unregister` first stops every running job (workers terminated, the jobs' timer
removed), then removes the handlers, properties and classes.
"""

from __future__ import annotations

import importlib
import sys
from types import ModuleType

# Relative module names, in registration order (PropertyGroups before their users).
# Sub-panels (bl_parent_id = "FPC_PT_main") must come after panels.main.
MODULE_NAMES: tuple[str, ...] = (
    ".fpc_addon.prefs",
    ".fpc_addon.props.runtime",
    ".fpc_addon.jobs.job_operator",
    ".panels.main",
    ".fpc_addon.props.rig",
    ".operators.rig",
    ".panels.rig",
    ".fpc_addon.props.capture",
    ".operators.capture",
    ".panels.capture",
    ".fpc_addon.props.live",
    ".operators.live",
    ".panels.live",
    ".fpc_addon.props.dataset",
    ".operators.dataset",
    ".panels.dataset",
    ".fpc_addon.props.take",
    ".operators.take",
    ".panels.take",
    ".fpc_addon.props.motion",
    ".operators.train",
    ".panels.motion",
    ".fpc_addon.props.solve",
    ".operators.keyframes",
    ".operators.solve",
    ".operators.encoder",
    ".panels.solve",
)

_registered: list[type] = []
_property_modules: list[ModuleType] = []


def _modules() -> list[ModuleType]:
    return [importlib.import_module(name, __name__) for name in MODULE_NAMES]


def register() -> None:
    """Register every class, property and handler of the extension; a second call first
    unregisters what the first did."""
    import bpy

    if _registered or _property_modules:
        unregister()
    for module in _modules():
        for cls in getattr(module, "CLASSES", ()):
            bpy.utils.register_class(cls)
            _registered.append(cls)
        if hasattr(module, "register_properties"):
            module.register_properties()
            _property_modules.append(module)
    importlib.import_module(".fpc_addon.file_state", __name__).register_handlers()
    _alias_as_fpc()


def _alias_as_fpc() -> None:
    """Inside Blender this package is ``bl_ext.<repo>.fpc``: also name it ``fpc`` (and its
    API ``fpc.api``), so that ``from fpc import api`` reads the same in Blender's scripts
    as with the bpy module. Left alone where a module named ``fpc`` is already loaded."""
    if __name__ == "fpc" or "fpc" in sys.modules:
        return
    sys.modules["fpc.api"] = importlib.import_module(".api", __name__)
    sys.modules["fpc"] = sys.modules[__name__]


def _remove_alias() -> None:
    if __name__ != "fpc" and sys.modules.get("fpc") is sys.modules[__name__]:
        del sys.modules["fpc"]
        sys.modules.pop("fpc.api", None)


def unregister() -> None:
    """Stop every job, then undo :func:`register` in reverse order; safe after a failed or
    repeated register."""
    import bpy

    _remove_alias()
    importlib.import_module(".fpc_addon.jobs.registry", __name__).stop_all()
    file_state = importlib.import_module(".fpc_addon.file_state", __name__)
    file_state.unregister_handlers()
    file_state.reset_file_state()
    while _property_modules:
        module = _property_modules.pop()
        try:
            module.unregister_properties()
        except (AttributeError, RuntimeError):
            pass
    while _registered:
        cls = _registered.pop()
        try:
            bpy.utils.unregister_class(cls)
        except RuntimeError:
            pass
