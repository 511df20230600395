"""The "Capture" sub-panel: a video in, animation on the Rig panel's target out."""

from __future__ import annotations

import bpy

from .main import FPCSubPanel, draw_job_or_start


class FPC_PT_capture(FPCSubPanel, bpy.types.Panel):
    bl_idname = "FPC_PT_capture"
    bl_label = "Capture"
    settings_name = "fpc_capture"

    def draw(self, context):
        layout = self.layout
        s = context.scene.fpc_capture
        layout.use_property_split = True
        layout.use_property_decorate = False
        layout.prop(s, "video")
        draw_rotation_targets(layout, s)
        draw_job_or_start(layout, "capture", "fpc.capture_video", "REC")


def draw_rotation_targets(layout, s) -> None:
    """The head and eye targets (an object, or an armature and its bone) and the gaze of
    the Capture settings ``s``, which the Live panel drives too."""
    for target, bone in (("head_target", "head_bone"), ("left_eye", "left_eye_bone"),
                         ("right_eye", "right_eye_bone")):  # fmt: skip
        layout.prop(s, target)
        obj = getattr(s, target)
        if obj is not None and obj.pose is not None:
            layout.prop_search(s, bone, obj.pose, "bones")
    layout.prop(s, "gaze")


CLASSES = (FPC_PT_capture,)
