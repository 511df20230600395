"""Sub-panel "Motion Model": training settings and the trained model's status."""

from __future__ import annotations

import bpy

from ..fpc_addon.props.motion import dataset_path, model_status, take_count
from .main import FPCSubPanel, draw_job_or_start

_SHOWN_LOSSES = ("reconstruction", "equivariance_value", "bg", "dist", "reg")


class FPC_PT_motion(FPCSubPanel, bpy.types.Panel):
    bl_idname = "FPC_PT_motion"
    bl_label = "Motion Model"
    bl_options = {"DEFAULT_CLOSED"}
    settings_name = "fpc_motion"

    def draw(self, context):
        layout = self.layout
        settings = context.scene.fpc_motion
        col = layout.column(align=True)
        col.prop(settings, "dataset_dir")
        if not settings.dataset_dir:
            col.label(
                text=f"Using: {dataset_path(context.scene) or 'no dataset'}", icon="FILE_FOLDER"
            )
        col.prop(settings, "takes_dir")
        col.label(text=f"{take_count(context.scene)} takes found", icon="FILE_MOVIE")
        col.prop(settings, "sample_faces")
        layout.prop(settings, "model_path")
        col = layout.column(align=True)
        col.prop(settings, "preset")
        col.prop(settings, "regions")
        col.prop(settings, "ablation")
        col.prop(settings, "iterations")
        col.prop(settings, "device")
        layout.prop(settings, "vgg_weights")
        draw_job_or_start(layout, "train_motion", "fpc.train_motion", "PLAY")
        status = model_status(settings.model_path)
        box = layout.box()
        if status is None:
            box.label(text="No trained model yet", icon="INFO")
            return
        box.label(
            text=f"{status.get('preset', '?')} preset, {status.get('image_size', '?')} px, "
            f"ablation {status.get('ablation', '?')}",
            icon="CHECKMARK",
        )
        box.label(text=f"Iteration {status.get('iteration', 0)} / {status.get('iterations', 0)}")
        box.label(text="Regions: " + ", ".join(status.get("regions", [])))
        losses = status.get("losses", {})
        for name in _SHOWN_LOSSES:
            if name in losses:
                box.label(text=f"{name}: {losses[name]:.4f}")


CLASSES = (FPC_PT_motion,)
