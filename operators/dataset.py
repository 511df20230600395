"""Training-data step: render the augmented dataset inside Blender.

``fpc.render_dataset`` invoked from the UI runs as a job of the FPC job registry: its
timer renders one image per tick and the panel shows the progress and a Cancel button,
which stops after the current image; the next run resumes. A file load stops it (its
camera and lights are removed first). Called from a script (``execute``) it renders
everything before returning.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import bpy

from ..core.common.fileio import FormatError
from ..core.common.progress import eta_seconds, format_seconds
from ..core.rig.dataset import DatasetError
from ..core.rig.poses import PoseLibraryError
from ..core.rig.spec import RigError
from ..fpc_addon.bpy_io import rig as rig_io
from ..fpc_addon.jobs import registry
from ..fpc_addon.render.dataset import DatasetRender, DatasetSettings

KIND = "dataset"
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


class RenderTask:
    """A :class:`DatasetRender` as a registry task: one image per :meth:`poll`."""

    label = "Render training data"
    interval = 0.01  # seconds between images: Blender redraws and handles input in between
    in_process = True  # holds this file's objects

    def __init__(self, render: DatasetRender) -> None:
        self.render = render
        self.started = time.monotonic()
        self._cancel = False
        self._error = ""
        self._open = False

    @property
    def done(self) -> int:
        return self.render.done

    @property
    def total(self) -> int:
        return self.render.total

    def begin(self) -> None:
        """Set up the camera, lights and engine (undone when the task ends)."""
        self.render.__enter__()
        self._open = True

    def _close(self) -> None:
        if self._open:
            self._open = False
            self.render.__exit__(None, None, None)

    def poll(self) -> int | None:
        if self._cancel:
            self._close()
            return -1
        try:
            self.render.step()
            if self.render.pending:
                return None
            self._close()
            self.render.finish()
        except (*_USER_ERRORS, RuntimeError, ReferenceError) as exc:
            self._close()
            self._error = str(exc)
            return 1
        return 0

    def cancel(self) -> None:
        self._cancel = True

    def stop(self, timeout: float = 10.0) -> None:
        self._close()

    def status_text(self) -> str:
        # Only this run's images count towards the rate (earlier ones were on disk).
        r = self.render
        eta = eta_seconds(time.monotonic() - self.started, r.done, r.total, r.done - r.rendered)
        return f"{self.label}: {r.done}/{r.total}, ETA {format_seconds(eta)}"

    def last_error(self) -> str:
        return self._error or "render stopped"


class FPC_OT_render_dataset(bpy.types.Operator):
    """Render augmented poses of every identity into the training-data folder (resumes; Cancel in the panel)"""

    bl_idname = "fpc.render_dataset"
    bl_label = "Render Training Data"
    bl_options = {"REGISTER"}

    @classmethod
    def poll(cls, context):
        scene = context.scene
        if registry.is_running(KIND):
            cls.poll_message_set("The training data is being rendered (Cancel in the panel)")
            return False
        if not hasattr(scene, "fpc_dataset") or not any(
            rig_io.has_shape_keys(o) for o in scene.objects
        ):
            cls.poll_message_set("Add a mesh with shape keys (Rig panel) first")
            return False
        return True

    def execute(self, context):
        job = prepare_render(context, self.report)
        if job is None:
            return {"CANCELLED"}
        wm = context.window_manager
        wm.progress_begin(0, max(job.total, 1))
        try:
            rendered = job.run(lambda done, total, msg: wm.progress_update(done))
        except (*_USER_ERRORS, RuntimeError) as exc:
            self.report({"ERROR"}, f"render failed: {exc}")
            return {"CANCELLED"}
        finally:
            wm.progress_end()
        self.report({"INFO"}, f"rendered {rendered} images; dataset complete in {job.out_dir}")
        return {"FINISHED"}

    def invoke(self, context, event):
        return start_render_job(context, self.report)


Report = Callable[[set[str], str], None]


def prepare_render(context, report: Report) -> DatasetRender | None:
    """The scene's render job, or None after reporting why it cannot be made."""
    try:
        job = DatasetRender(context.scene, settings_from_scene(context.scene))
    except _USER_ERRORS as exc:
        report({"ERROR"}, str(exc))
        return None
    if job.unknown_keys:
        report(
            {"WARNING"},
            f"pose library keys the rig lacks (ignored): {', '.join(job.unknown_keys[:8])}",
        )
    return job


def start_render_job(context, report: Report) -> set[str]:
    """Start the scene's render as the registry's ``dataset`` job (what invoking the
    operator does; the bpy module never invokes, so tests call this)."""
    job = prepare_render(context, report)
    if job is None:
        return {"CANCELLED"}
    if not job.pending:
        job.finish()
        report({"INFO"}, f"dataset already complete in {job.out_dir}")
        return {"FINISHED"}
    task = RenderTask(job)
    try:
        task.begin()
    except (*_USER_ERRORS, RuntimeError) as exc:
        report({"ERROR"}, f"cannot set up the render: {exc}")
        return {"CANCELLED"}

    def finished(scene) -> str:
        return f"rendered {job.rendered} images; dataset complete in {job.out_dir}"

    entry = registry.start(KIND, task, context.scene, on_finished=finished)
    started = f"rendering {len(job.pending)} images (Cancel in the panel)"
    return registry.operator_result(entry, report, started)


CLASSES = (FPC_OT_render_dataset,)
