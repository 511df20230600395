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
        layout.prop(s, "head_target")
        if s.head_target is not None and s.head_target.pose is not None:
            layout.prop_search(s, "head_bone", s.head_target.pose, "bones")
        layout.prop(s, "gaze")
        draw_job_or_start(layout, "capture", "fpc.capture_video", "REC")


CLASSES = (FPC_PT_capture,)
