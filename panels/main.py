"""The "FPC" sidebar tab: a parent panel; each workflow step adds a sub-panel."""

from __future__ import annotations

import bpy

from ..fpc_addon.jobs import runner as jobs


class FPCSidebar:
    """Mixin: a panel in the 3D view's "FPC" sidebar tab."""

    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "FPC"


class FPCSubPanel(FPCSidebar):
    """Mixin of the workflow sub-panels: under :class:`FPC_PT_main`, shown while the scene
    has the settings group ``settings_name`` (i.e. its module is registered)."""

    bl_parent_id = "FPC_PT_main"
    settings_name = ""

    @classmethod
    def poll(cls, context):
        return hasattr(context.scene, cls.settings_name)


def draw_job_or_start(layout, kind: str, operator: str, icon: str) -> None:
    """The running background job ``kind`` with its Cancel button, or the ``operator``
    button that starts it."""
    job = jobs.ACTIVE.get(kind)
    if job is None:
        layout.operator(operator, icon=icon)
        return
    box = layout.box()
    box.label(text=job.status_text(), icon="TIME")
    box.operator("fpc.cancel_job", text="Cancel", icon="CANCEL").kind = kind


class FPC_PT_main(FPCSidebar, bpy.types.Panel):
    bl_idname = "FPC_PT_main"
    bl_label = "Facial Capture"

    def draw(self, context):
        layout = self.layout
        if not jobs.ACTIVE:
            layout.label(text="Rig → Dataset → Take → Model → Solve", icon="INFO")
            return
        for kind, job in jobs.ACTIVE.items():
            box = layout.box()
            box.label(text=job.status_text(), icon="TIME")
            if job.total:
                box.progress(factor=job.done / job.total, text=f"{job.done}/{job.total}")
            box.operator("fpc.cancel_job", text="Cancel", icon="CANCEL").kind = kind


CLASSES = (FPC_PT_main,)
