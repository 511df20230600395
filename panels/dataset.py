"""The "Training Data" sub-panel: render settings, Render button, progress, disk status."""

from __future__ import annotations

import bpy

from ..fpc_addon.props import ui_cache
from ..fpc_addon.render import dataset as render_dataset
from .main import FPCSubPanel, draw_job


def disk_status(out_dir: str) -> str:
    """How much of the dataset is on disk, read once per folder (a finished job, an undo
    or a file load reads it again)."""
    return ui_cache.cached(
        "dataset_disk", out_dir, lambda: render_dataset.disk_status(out_dir, max_age=0)
    )


class FPC_PT_dataset(FPCSubPanel, bpy.types.Panel):
    bl_idname = "FPC_PT_dataset"
    bl_label = "Training Data"
    settings_name = "fpc_dataset"

    def draw(self, context):
        layout = self.layout
        props = context.scene.fpc_dataset
        layout.use_property_split = True
        layout.use_property_decorate = False
        layout.prop(props, "output_dir")
        col = layout.column(align=True)
        col.prop(props, "samples")
        col.prop(props, "size")
        layout.prop(props, "engine")
        if props.engine == "cycles":
            layout.prop(props, "cycles_samples")
        col = layout.column(align=True)
        col.prop(props, "seed")
        col.prop(props, "noise")
        col.prop(props, "mirror_probability")
        layout.prop(props, "overwrite")
        self._draw_identities(layout, context)
        if not draw_job(layout, "dataset"):
            n = props.samples * max(len(self._identity_names(context)), 1)
            layout.operator("fpc.render_dataset", text=f"Render {n} Images", icon="RENDER_STILL")
            layout.label(text=disk_status(props.output_dir), icon="FILE_FOLDER")

    @staticmethod
    def _identity_names(context) -> list[str]:
        """The rig step's included identities, else every mesh matching the target."""
        rig = getattr(context.scene, "fpc_rig", None)
        if rig is not None and rig.target is not None and len(rig.identities):
            return [o.name for o in rig.included_identities()]
        return render_dataset.default_identity_names(context.scene)

    def _draw_identities(self, layout, context) -> None:
        names = self._identity_names(context)
        box = layout.box()
        if not names:
            box.label(text="No rig: add a mesh with shape keys (Rig panel)", icon="ERROR")
            return
        box.label(text=f"Identities used ({len(names)}):", icon="COMMUNITY")
        for name in names[:12]:
            box.label(text=name)
        if len(names) > 12:
            box.label(text=f"... and {len(names) - 12} more")


CLASSES = (FPC_PT_dataset,)
