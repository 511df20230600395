"""The operator side of background jobs: a mixin that starts an ``fpc`` command as a job
in :mod:`.registry`, and ``fpc.cancel_job``, the panels' Cancel button.

A subclass sets ``job_kind`` / ``job_label``, implements ``job_argv(context)`` (the ``fpc``
CLI arguments) and optionally the classmethod ``job_finished(scene, job)``, which loads
the results into ``scene`` once the worker succeeded and returns the message shown. The
operator itself ends at once (no modal handler, so no key press cancels a job); the
registry's timer follows the job. Without a UI (``blender --background``) the operator
runs the job to its end before it returns (:func:`.registry.runs_in_place`).
"""

from __future__ import annotations

import bpy

from ..polls import allowed_unless
from ..prefs import get_prefs
from . import registry
from . import runner as jobs


class JobOperatorMixin:
    """Mix into a ``bpy.types.Operator`` to run an ``fpc`` command in the background."""

    job_kind: str = "job"
    job_label: str = "FPC job"

    def job_argv(self, context) -> list[str]:  # pragma: no cover - overridden
        raise NotImplementedError

    @classmethod
    def job_finished(cls, scene: bpy.types.Scene, job: jobs.Job) -> str:
        """Load the results of a successful run into ``scene``; returns the message."""
        return ""

    @classmethod
    def job_running(cls) -> bool:
        return registry.is_running(cls.job_kind)

    @classmethod
    def job_poll(cls) -> bool:
        """False, with the reason as the poll message, while this kind of job runs."""
        return allowed_unless(
            cls, cls.job_running(), f"{cls.job_label} is running (Cancel it in the FPC panel)"
        )

    def job_launcher(self) -> tuple[str, ...]:
        """What the worker Python runs (the ``fpc`` CLI)."""
        return jobs.CLI_LAUNCHER

    def execute(self, context):
        if self.job_running():
            self.report({"WARNING"}, f"{self.job_label} is already running")
            return {"CANCELLED"}
        try:
            argv = self.job_argv(context)
        except (RuntimeError, ValueError, OSError) as exc:
            self.report({"ERROR"}, str(exc))
            return {"CANCELLED"}
        job = jobs.Job(
            self.job_label,
            argv,
            preferred=get_prefs(context).worker_python,
            launcher=self.job_launcher(),
        )
        job.start()
        cls = type(self)  # the operator itself is gone by the time the job ends
        entry = registry.start(
            self.job_kind,
            job,
            context.scene,
            on_finished=lambda scene: cls.job_finished(scene, job),
            undo="UNDO" in self.bl_options,
        )
        started = f"{self.job_label} started (Cancel in the FPC panel)"
        return registry.operator_result(entry, self.report, started)


class FPC_OT_cancel_job(bpy.types.Operator):
    """Stop a running FPC job (finished work is kept; running it again resumes)"""

    bl_idname = "fpc.cancel_job"
    bl_label = "Cancel Job"
    bl_options = {"INTERNAL"}

    kind: bpy.props.StringProperty(name="Job", default="")

    @classmethod
    def poll(cls, context):
        return allowed_unless(cls, not registry.JOBS, "No FPC job is running")

    def execute(self, context):
        kind = self.kind or next(iter(registry.JOBS), "")
        entry = registry.cancel(kind)
        if entry is None:
            self.report({"WARNING"}, f"no FPC job {kind!r} is running")
            return {"CANCELLED"}
        self.report({"INFO"}, f"{entry.task.label}: cancelling")
        return {"FINISHED"}


CLASSES = (FPC_OT_cancel_job,)
