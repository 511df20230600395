"""The "Take" sub-panel: video, preprocessing settings, status and the crop/mask preview."""

from __future__ import annotations

import bpy

from ..fpc_addon.props import take as props_take
from ..fpc_addon.props.runtime import runtime
from .main import FPCSubPanel, draw_job_or_start


class FPC_PT_take(FPCSubPanel, bpy.types.Panel):
    bl_idname = "FPC_PT_take"
    bl_label = "Take"
    settings_name = "fpc_take"

    def draw(self, context):
        layout = self.layout
        scene = context.scene
        props = scene.fpc_take
        layout.operator("fpc.add_take", icon="FILE_MOVIE")
        if not props.video:
            layout.label(text="Add the actor's video to start", icon="INFO")
            return
        layout.use_property_split = True
        layout.use_property_decorate = False
        layout.prop(props, "video")
        layout.prop(props, "take_path")
        col = layout.column(align=True)
        col.prop(props, "helmet")
        col.prop(props, "face_model")
        col.prop(props, "margin")
        col.prop(props, "every")
        row = col.row(align=True)
        row.prop(props, "actor")
        if props.actor == "number":
            row.prop(props, "actor_number", text="")
        draw_job_or_start(layout, "take", "fpc.preprocess_take", "FACE_MAPS")
        self._draw_status(layout, scene, props)

    def _draw_status(self, layout, scene, props) -> None:
        try:
            take = props_take.open_take(scene)
        except (ValueError, OSError) as exc:
            layout.label(text=str(exc), icon="ERROR")
            return
        if take is None:
            layout.label(text="Not preprocessed yet", icon="INFO")
            return
        box = layout.box()
        s = take.summary
        box.label(
            text=f"{take.frame_count} frames, {take.fps:.3g} fps, {take.mode}", icon="SEQUENCE"
        )
        box.label(
            text=f"Faces {s['detected']}/{s['examined']}, filled {s['filled']}, missing {s['missing']}"
        )
        source = take.landmark_source
        box.label(
            text=f"Landmarks: {source}"
            + (" (from face box, eyes, mouth)" if source == "estimated" else ""),
            icon="ERROR" if s["missing"] else "CHECKMARK",
        )
        if take.meta.get("landmark_note"):
            box.label(text="Fallback: MediaPipe is missing in the worker Python", icon="ERROR")
        row = box.row(align=True)
        row.operator("fpc.set_take_crop", icon="SELECT_SET")
        row.operator("fpc.clear_take_overrides", icon="X")
        if take.overrides.get("crop") or take.overrides.get("masks"):
            box.label(text="Overrides: " + ", ".join(k for k, v in take.overrides.items() if v))
        layout.prop(props, "show_preview")
        if not props.show_preview:
            return
        if not props_take.preview_available():
            layout.label(text=props_take.PREVIEW_NEEDS_OPENCV, icon="INFO")
            return
        image = bpy.data.images.get(props_take.PREVIEW_NAME)
        row = layout.row()
        status = runtime()
        text = status.take_preview_status if status is not None else ""
        row.label(text=text or "preview updates on frame change")
        row.operator("fpc.refresh_take_preview", text="", icon="FILE_REFRESH")
        if image is not None and image.preview is not None and image.preview.icon_id:
            layout.template_icon(icon_value=image.preview.icon_id, scale=10.0)


CLASSES = (FPC_PT_take,)
