"""Modal-operator plumbing shared by every operator that runs a background job.

A subclass sets ``job_kind`` / ``job_label`` and implements ``job_argv(context)``
(the ``fpc`` CLI arguments) and optionally ``job_finished(context, job)``. The mixin
starts the worker, drives Blender's progress bar from a timer, shows ETA in the
status bar, cancels on Esc or ``fpc.cancel_job``, and reports the outcome.
"""

from __future__ import annotations

import bpy

from ..prefs import get_prefs
from . import runner as jobs


def end_modal_ui(operator, context) -> None:
    """Undo what a modal job operator showed: its timer (``operator._timer``), the
    progress bar and the status-bar text."""
    wm = context.window_manager
    if operator._timer is not None:
        wm.event_timer_remove(operator._timer)
        operator._timer = None
    wm.progress_end()
    context.workspace.status_text_set(None)


class JobOperatorMixin:
    """Mix into a ``bpy.types.Operator`` to run an ``fpc`` command in the background."""

    job_kind: str = "job"
    job_label: str = "FPC job"
    _timer = None

    def job_argv(self, context) -> list[str]:  # pragma: no cover - overridden
        raise NotImplementedError

    def job_finished(self, context, job: jobs.Job) -> None:
        """Called once after a successful run (load results into the scene here)."""

    @classmethod
    def job_running(cls) -> bool:
        job = jobs.ACTIVE.get(cls.job_kind)
        return job is not None and job.process is not None and job.process.poll() is None

    def invoke(self, context, event):
        return self.execute(context)

    def execute(self, context):
        if self.job_running():
            self.report({"WARNING"}, f"{self.job_label} is already running")
            return {"CANCELLED"}
        try:
            argv = self.job_argv(context)
            python = jobs.find_worker_python(get_prefs(context).worker_python)
        except (RuntimeError, ValueError, OSError) as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        job = jobs.Job(self.job_label, argv)
        job.start(python)
        jobs.ACTIVE[self.job_kind] = job
        wm = context.window_manager
        self._timer = wm.event_timer_add(0.25, window=context.window)
        wm.progress_begin(0, 1000)
        wm.modal_handler_add(self)
        self.report({"INFO"}, f"{self.job_label} started (Esc to cancel)")
        return {"RUNNING_MODAL"}

    def modal(self, context, event):
        job = jobs.ACTIVE.get(self.job_kind)
        if job is None:
            return self._end(context, None, cancelled=True)
        if event.type == "ESC":
            job.cancel()
            return self._end(context, job, cancelled=True)
        if event.type != "TIMER":
            return {"PASS_THROUGH"}
        code = job.poll()
        if job.total:
            context.window_manager.progress_update(int(1000 * job.done / job.total))
        context.workspace.status_text_set(job.status_text())
        for area in context.screen.areas:
            if area.type == "VIEW_3D":
                area.tag_redraw()
        if code is None:
            return {"PASS_THROUGH"}
        if code == 0:
            try:
                self.job_finished(context, job)
            except (RuntimeError, ValueError, OSError) as exc:
                self.report({"ERROR"}, f"{self.job_label} finished but loading failed: {exc}")
                return self._end(context, job, cancelled=True)
            self.report({"INFO"}, f"{self.job_label} finished")
            return self._end(context, job, cancelled=False)
        if code < 0 or job.cancelled_by_user:
            self.report({"WARNING"}, f"{self.job_label} cancelled; it resumes where it stopped")
        else:
            self.report({"ERROR"}, f"{self.job_label} failed: {job.last_error()}")
        return self._end(context, job, cancelled=True)

    def _end(self, context, job, cancelled: bool):
        end_modal_ui(self, context)
        jobs.ACTIVE.pop(self.job_kind, None)
        if cancelled and job is not None and job.process is not None and job.process.poll() is None:
            job.cancel()
        return {"CANCELLED"} if cancelled else {"FINISHED"}


class FPC_OT_cancel_job(bpy.types.Operator):
    """Stop a running FPC background job (finished work is kept)"""

    bl_idname = "fpc.cancel_job"
    bl_label = "Cancel Job"
    bl_options = {"INTERNAL"}

    kind: bpy.props.StringProperty(name="Job", default="")

    @classmethod
    def poll(cls, context):
        return bool(jobs.ACTIVE)

    def execute(self, context):
        job = jobs.ACTIVE.get(self.kind) if self.kind else next(iter(jobs.ACTIVE.values()), None)
        if job is None:
            self.report({"WARNING"}, "no such job is running")
            return {"CANCELLED"}
        job.cancelled_by_user = True
        job.cancel()
        self.report({"INFO"}, f"{job.label}: cancelling")
        return {"FINISHED"}


CLASSES = (FPC_OT_cancel_job,)
