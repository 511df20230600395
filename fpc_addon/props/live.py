"""Settings of live capture (``bpy.types.Scene.fpc_live``): the camera, or a video played
as one, and what happens when a recording stops."""

from __future__ import annotations

import bpy


class FPC_PG_live(bpy.types.PropertyGroup):
    """Live: a webcam drives the Rig panel's target in the viewport."""

    source: bpy.props.EnumProperty(
        name="Source",
        description="Where the frames come from",
        items=(
            ("CAMERA", "Camera", "A webcam or capture card"),
            ("VIDEO", "Video File", "A video played at its own rate, as if it were a camera"),
        ),
        default="CAMERA",
    )
    camera: bpy.props.IntProperty(
        name="Camera", description="Camera number (0: the first)", default=0, min=0, max=64
    )
    width: bpy.props.IntProperty(
        name="Width", description="Camera width in pixels", default=640, min=64, max=7680
    )
    height: bpy.props.IntProperty(
        name="Height", description="Camera height in pixels", default=480, min=48, max=4320
    )
    video: bpy.props.StringProperty(
        name="Video", description="A video to play as the camera", default="", subtype="FILE_PATH"
    )
    capture_after: bpy.props.BoolProperty(
        name="Capture Recording",
        description="When a recording ends, also run the full offline Capture Video on it; "
        "its action goes beside the live one",
        default=False,
    )


CLASSES = (FPC_PG_live,)


def register_properties() -> None:
    bpy.types.Scene.fpc_live = bpy.props.PointerProperty(type=FPC_PG_live)


def unregister_properties() -> None:
    del bpy.types.Scene.fpc_live
