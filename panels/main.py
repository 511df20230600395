"""The "FPC" sidebar tab: a parent panel; each workflow step adds a sub-panel."""

from __future__ import annotations

import textwrap

import bpy

from ..fpc_addon.jobs import registry
from ..fpc_addon.props.runtime import LEVEL_ICONS, runtime

MESSAGE_WIDTH = 44  # characters per line of the last job message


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


def draw_job(layout, kind: str) -> bool:
    """The running job ``kind``: its status, progress bar and Cancel button; False (and
    nothing drawn) when no such job runs."""
    entry = registry.JOBS.get(kind)
    if entry is None:
        return False
    task = entry.task
    box = layout.box()
    box.label(text=task.status_text(), icon="TIME")
    if task.total:
        box.progress(factor=task.done / task.total, text=f"{task.done}/{task.total}")
    box.operator("fpc.cancel_job", text="Cancel", icon="CANCEL").kind = kind
    return True


def draw_job_or_start(layout, kind: str, operator: str, icon: str) -> None:
    """The running background job ``kind`` with its Cancel button, or the ``operator``
    button that starts it."""
    if not draw_job(layout, kind):
        layout.operator(operator, icon=icon)


class FPC_PT_main(FPCSidebar, bpy.types.Panel):
    bl_idname = "FPC_PT_main"
    bl_label = "Facial Capture"

    def draw(self, context):
        layout = self.layout
        for kind in registry.JOBS:
            draw_job(layout, kind)
        status = runtime(context)
        if status is not None and status.job_message:
            col = layout.column(align=True)  # wrapped: the sidebar does not wrap labels
            for i, line in enumerate(textwrap.wrap(status.job_message, MESSAGE_WIDTH)):
                col.label(text=line, icon=LEVEL_ICONS[status.job_level] if i == 0 else "BLANK1")
        if not registry.JOBS:
            layout.label(text="Rig → Dataset → Take → Model → Solve", icon="INFO")


CLASSES = (FPC_PT_main,)
