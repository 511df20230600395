"""Training-data step: render the augmented dataset inside Blender.

``fpc.render_dataset`` invoked from the UI is modal: a timer renders one image per
tick, drives Blender's progress bar and the status line, and Esc (or
``fpc.cancel_render_dataset``) stops after the current image; the next run resumes.
Called from a script (``execute``) it renders everything before returning.
"""

from __future__ import annotations

import time

import bpy

from ..core.common.fileio import FormatError
from ..core.common.progress import Cancelled, eta_seconds, format_seconds
from ..core.rig.dataset import DatasetError
from ..core.rig.poses import PoseLibraryError
from ..core.rig.spec import RigError
from ..fpc_addon.bpy_io import rig as rig_io
from ..fpc_addon.jobs.modal import end_modal_ui
from ..fpc_addon.render.dataset import ACTIVE, DatasetRender, DatasetSettings

_KIND = "dataset"
_USER_ERRORS = (RigError, PoseLibraryError, DatasetError, FormatError, ValueError, OSError)


def settings_from_scene(scene: bpy.types.Scene) -> DatasetSettings:
    """Job parameters from ``scene.fpc_dataset`` plus target/identities/poses of ``fpc_rig``."""
    rig = getattr(scene, "fpc_rig", None)
    target = identities = None
    poses = "builtin"
    if rig is not None:
        poses = rig.pose_library_spec()
        if rig.target is not None:
            target = rig.target.name
            listed = rig.included_identities()
            identities = [o.name for o in listed] if len(rig.identities) else None
    return scene.fpc_dataset.to_settings(target, identities, poses)


class FPC_OT_render_dataset(bpy.types.Operator):
    """Render augmented poses of every identity into the training-data folder (resumes; Esc cancels)"""

    bl_idname = "fpc.render_dataset"
    bl_label = "Render Training Data"
    bl_options = {"REGISTER"}

    _timer = None
    _job: DatasetRender | None = None
    _eta_start = 0.0

    @classmethod
    def poll(cls, context):
        scene = context.scene
        return (
            _KIND not in ACTIVE
            and hasattr(scene, "fpc_dataset")
            and any(rig_io.has_shape_keys(o) for o in scene.objects)
        )

    def _prepare(self, context) -> DatasetRender | None:
        try:
            job = DatasetRender(context.scene, settings_from_scene(context.scene))
        except _USER_ERRORS as exc:
            self.report({"ERROR"}, str(exc))
            return None
        if job.unknown_keys:
            self.report(
                {"WARNING"},
                f"pose library keys the rig lacks (ignored): {', '.join(job.unknown_keys[:8])}",
            )
        return job

    def execute(self, context):
        job = self._prepare(context)
        if job is None:
            return {"CANCELLED"}
        wm = context.window_manager
        wm.progress_begin(0, max(job.total, 1))
        ACTIVE[_KIND] = job
        try:
            rendered = job.run(
                lambda done, total, msg: wm.progress_update(done),
                lambda: job.cancel_requested,
            )
        except Cancelled:
            self.report({"WARNING"}, "render cancelled; run it again to resume")
            return {"CANCELLED"}
        except (*_USER_ERRORS, RuntimeError) as exc:
            self.report({"ERROR"}, f"render failed: {exc}")
            return {"CANCELLED"}
        finally:
            ACTIVE.pop(_KIND, None)
            wm.progress_end()
        self.report({"INFO"}, f"rendered {rendered} images; dataset complete in {job.out_dir}")
        return {"FINISHED"}

    def invoke(self, context, event):
        job = self._prepare(context)
        if job is None:
            return {"CANCELLED"}
        if not job.pending:
            job.finish()
            self.report({"INFO"}, f"dataset already complete in {job.out_dir}")
            return {"FINISHED"}
        try:
            job.__enter__()
        except (*_USER_ERRORS, RuntimeError) as exc:
            self.report({"ERROR"}, f"cannot set up the render: {exc}")
            return {"CANCELLED"}
        self._job = job
        self._eta_start = time.monotonic()
        ACTIVE[_KIND] = job
        wm = context.window_manager
        wm.progress_begin(0, job.total)
        self._timer = wm.event_timer_add(0.01, window=context.window)
        wm.modal_handler_add(self)
        self.report({"INFO"}, f"rendering {len(job.pending)} images (Esc to cancel)")
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        job = self._job
        if event.type == "ESC" or job.cancel_requested:
            self.report(
                {"WARNING"}, f"render cancelled at {job.done}/{job.total}; run again to resume"
            )
            return self._end(context, cancelled=True)
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        try:
            job.step()
        except (*_USER_ERRORS, RuntimeError, ReferenceError) as exc:
            self.report({"ERROR"}, f"render failed: {exc}")
            return self._end(context, cancelled=True)
        context.window_manager.progress_update(job.done)
        context.workspace.status_text_set(self._status(job))
        for area in context.screen.areas if context.screen else ():
            if area.type == "VIEW_3D":
                area.tag_redraw()
        if job.pending:
            return {"RUNNING_MODAL"}
        end = self._end(context, cancelled=False)
        try:
            job.finish()
        except DatasetError as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        self.report({"INFO"}, f"rendered {job.rendered} images; dataset complete in {job.out_dir}")
        return end

    def _status(self, job: DatasetRender) -> str:
        # Only this run's images count towards the rate (earlier ones were on disk).
        eta = eta_seconds(
            time.monotonic() - self._eta_start, job.done, job.total, job.done - job.rendered
        )
        return (
            f"FPC training data: {job.done}/{job.total}, ETA {format_seconds(eta)} (Esc to cancel)"
        )

    def _end(self, context, cancelled: bool):
        end_modal_ui(self, context)
        if self._job is not None:
            self._job.__exit__(None, None, None)
        ACTIVE.pop(_KIND, None)
        return {"CANCELLED"} if cancelled else {"FINISHED"}


class FPC_OT_cancel_render_dataset(bpy.types.Operator):
    """Stop the running training-data render after the current image (finished images stay)"""

    bl_idname = "fpc.cancel_render_dataset"
    bl_label = "Cancel Render"
    bl_options = {"INTERNAL"}

    @classmethod
    def poll(cls, context):
        return _KIND in ACTIVE

    def execute(self, context):
        ACTIVE[_KIND].cancel_requested = True
        self.report({"INFO"}, "training-data render: cancelling")
        return {"FINISHED"}


CLASSES = (FPC_OT_render_dataset, FPC_OT_cancel_render_dataset)
