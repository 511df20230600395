"""Settings of the one-step capture (``bpy.types.Scene.fpc_capture``): the video, where
its take goes, and optional head and eye targets for the actor's head rotation and gaze."""

from __future__ import annotations

from pathlib import Path

import bpy


def _eye_target(side: str):
    return bpy.props.PointerProperty(
        name=f"{side.title()} Eye",
        description=f"Optional: an object or armature turned by the character's {side} eye's "
        "gaze (for eyes turned by bones or objects, not eyeLook keys)",
        type=bpy.types.Object,
    )


def _eye_bone(side: str):
    return bpy.props.StringProperty(
        name="Bone", description=f"The {side} eye's bone when it is an armature", default=""
    )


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
    left_eye: _eye_target("left")
    left_eye_bone: _eye_bone("left")
    right_eye: _eye_target("right")
    right_eye_bone: _eye_bone("right")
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
    return target_name(settings.head_target, settings.head_bone)


def eye_target_names(settings: FPC_PG_capture) -> tuple[str, str]:
    """``(left, right)`` eye targets for :func:`fpc.api.apply`, as :func:`target_name`."""
    return (
        target_name(settings.left_eye, settings.left_eye_bone),
        target_name(settings.right_eye, settings.right_eye_bone),
    )


def target_name(obj, bone: str) -> str:
    """``"Object"``, ``"Armature:Bone"`` (an armature with ``bone``), or "" without one."""
    if obj is None:
        return ""
    if obj.type == "ARMATURE" and bone:
        return f"{obj.name}:{bone}"
    return obj.name


CLASSES = (FPC_PG_capture,)


def register_properties() -> None:
    bpy.types.Scene.fpc_capture = bpy.props.PointerProperty(type=FPC_PG_capture)


def unregister_properties() -> None:
    del bpy.types.Scene.fpc_capture
