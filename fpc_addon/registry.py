"""One place that registers the extension's classes and properties.

Every UI/operator module exports ``CLASSES`` (registered in order) and may define
``register_properties()`` / ``unregister_properties()`` for the PointerProperties it
hangs on Blender's ID types. The list below is the only thing to edit when a module
is added.
"""

from __future__ import annotations

import importlib
from types import ModuleType

import bpy

# Relative module names, in registration order (PropertyGroups before their users).
# Sub-panels (bl_parent_id = "FPC_PT_main") must come after panels.main.
MODULE_NAMES: tuple[str, ...] = (
    "..fpc_addon.prefs",
    "..fpc_addon.jobs.modal",
    "..panels.main",
    "..fpc_addon.props.rig",
    "..operators.rig",
    "..panels.rig",
    "..fpc_addon.props.dataset",
    "..operators.dataset",
    "..panels.dataset",
    "..fpc_addon.props.take",
    "..operators.take",
    "..panels.take",
    "..fpc_addon.props.motion",
    "..operators.train",
    "..panels.motion",
    "..fpc_addon.props.solve",
    "..operators.keyframes",
    "..operators.solve",
    "..operators.encoder",
    "..panels.solve",
)

_registered: list[type] = []
_property_modules: list[ModuleType] = []


def _modules() -> list[ModuleType]:
    return [importlib.import_module(name, __package__) for name in MODULE_NAMES]


def register() -> None:
    """Register all classes; a second call first unregisters what the first did."""
    if _registered or _property_modules:
        unregister()
    for module in _modules():
        for cls in getattr(module, "CLASSES", ()):
            bpy.utils.register_class(cls)
            _registered.append(cls)
        if hasattr(module, "register_properties"):
            module.register_properties()
            _property_modules.append(module)


def unregister() -> None:
    """Unregister in reverse order; tolerant of partial registration."""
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
