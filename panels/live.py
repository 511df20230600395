"""The "Live" sub-panel: a webcam drives the Rig panel's target; Record keeps it."""

from __future__ import annotations

import bpy

from ..fpc_addon.jobs import registry
from .capture import draw_rotation_targets
from .main import FPCSubPanel


class FPC_PT_live(FPCSubPanel, bpy.types.Panel):
    bl_idname = "FPC_PT_live"
    bl_label = "Live"
    settings_name = "fpc_live"

    def draw(self, context):
        layout = self.layout
        s = context.scene.fpc_live
        entry = registry.JOBS.get("live")
        col = layout.column()
        col.use_property_split = True
        col.use_property_decorate = False
        col.enabled = entry is None
        col.prop(s, "source")
        if s.source == "CAMERA":
            col.prop(s, "camera")
            row = col.row(align=True)
            row.prop(s, "width")
            row.prop(s, "height")
        else:
            col.prop(s, "video")
        draw_rotation_targets(col, context.scene.fpc_capture)  # shared with Capture
        layout.prop(s, "capture_after")
        if entry is None:
            layout.operator("fpc.live_start", icon="PLAY")
            return
        session = entry.task
        box = layout.box()
        box.label(text=session.status_text(), icon="REC" if session.recording else "TIME")
        if session.total and not session.keys:  # the rig's encoder, trained first
            box.progress(
                factor=session.done / session.total, text=f"{session.done}/{session.total}"
            )
        row = box.row(align=True)
        row.operator("fpc.live_calibrate", icon="USER")
        record = "Stop Recording" if session.recording else "Record"
        row.operator("fpc.live_record", text=record, icon="REC")
        box.operator("fpc.live_stop", icon="PAUSE")


CLASSES = (FPC_PT_live,)
