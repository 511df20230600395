"""Settings of the one-step capture (``bpy.types.Scene.fpc_capture``): the video, where
its take goes, and an optional head target for the actor's head rotation."""

from __future__ import annotations

from pathlib import Path

import bpy


class FPC_PG_capture(bpy.types.PropertyGroup):
    """Capture Video: a video in, a new shape-key action on the Rig panel's target out."""

    video: bpy.props.StringProperty(
        name="Video",
        description="The actor's video (file, image folder or %d pattern)",
        default="",
        subtype="FILE_PATH",
    )
    head_target: bpy.props.PointerProperty(
        name="Head",
        description="Optional: an object or armature that gets the actor's head rotation",
        type=bpy.types.Object,
    )
    head_bone: bpy.props.StringProperty(
        name="Bone",
        description="The head bone when the head target is an armature",
        default="",
    )
    gaze: bpy.props.BoolProperty(
        name="Gaze from Irises",
        description="Drive the eyeLook keys from the irises instead of the expression solve",
        default=True,
    )


def work_folder(scene: bpy.types.Scene) -> Path:
    """``<blend dir>/<blend name>_fpc``: takes, weights and the rig's cached encoder."""
    blend = Path(bpy.data.filepath)
    return blend.with_name(blend.stem + "_fpc")


def head_target_name(settings: FPC_PG_capture) -> str:
    """``"Object"`` or ``"Armature:Bone"`` for ``fpc capture --head-target``, or ""."""
    obj = settings.head_target
    if obj is None:
        return ""
    if obj.type == "ARMATURE" and settings.head_bone:
        return f"{obj.name}:{settings.head_bone}"
    return obj.name


CLASSES = (FPC_PG_capture,)


def register_properties() -> None:
    bpy.types.Scene.fpc_capture = bpy.props.PointerProperty(type=FPC_PG_capture)


def unregister_properties() -> None:
    del bpy.types.Scene.fpc_capture
