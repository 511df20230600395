"""Runtime status of the UI (``bpy.types.WindowManager.fpc_runtime``): what FPC shows
about this session, never part of a scene, so it neither dirties nor travels with the
.blend and a file load starts it afresh."""

from __future__ import annotations

import bpy

MESSAGE_LEVELS = (
    ("INFO", "Info", ""),
    ("WARNING", "Warning", ""),
    ("ERROR", "Error", ""),
)
LEVEL_ICONS = {"INFO": "INFO", "WARNING": "ERROR", "ERROR": "CANCEL"}


class FPC_PG_runtime(bpy.types.PropertyGroup):
    """Last job message and the take preview's status line."""

    job_message: bpy.props.StringProperty(name="Job Message", default="")
    job_level: bpy.props.EnumProperty(name="Level", items=MESSAGE_LEVELS, default="INFO")
    take_preview_status: bpy.props.StringProperty(name="Take Preview Status", default="")


def runtime(context=None) -> FPC_PG_runtime | None:
    """The window manager's runtime status (None before registration); ``context``
    without a window manager (a test's stand-in) falls back to ``bpy.context``."""
    wm = getattr(context, "window_manager", None) or bpy.context.window_manager
    return getattr(wm, "fpc_runtime", None)


CLASSES = (FPC_PG_runtime,)


def register_properties() -> None:
    bpy.types.WindowManager.fpc_runtime = bpy.props.PointerProperty(type=FPC_PG_runtime)


def unregister_properties() -> None:
    del bpy.types.WindowManager.fpc_runtime
