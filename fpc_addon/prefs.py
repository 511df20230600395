"""Add-on preferences: the worker that runs FPC's background jobs (torch, OpenCV, MediaPipe).

The status line tells whether a worker was found (checked once on a thread, cached:
:mod:`.jobs.worker_env`). *Install Worker* builds one with Blender's own Python under the
extension's user folder, which updates of the extension keep: a background job of the
one registry (:mod:`.jobs.registry`), with progress, a log file and Cancel.
"""

from __future__ import annotations

import os

import bpy

from .jobs import registry, worker_env
from .jobs.worker_install import WorkerInstall

STATUS_ICONS = {
    worker_env.READY: "CHECKMARK",
    worker_env.MISSING: "ERROR",
    worker_env.BROKEN: "ERROR",
    worker_env.CHECKING: "TIME",
}
INSTALL_JOB = "worker_install"  # its kind in the job registry
# The last install started, for its log path and error in draw() (the registry runs it).
LAST_INSTALL: dict[str, WorkerInstall] = {}


def _package_name() -> str:
    # ``bl_ext.<repo>.fpc`` inside Blender, ``fpc`` when loaded from the bpy module.
    return __package__.rsplit(".", 1)[0]


def _worker_python_changed(self, context) -> None:
    worker_env.forget_worker()


def install_running() -> bool:
    return registry.is_running(INSTALL_JOB)


class FPC_AP_preferences(bpy.types.AddonPreferences):
    bl_idname = _package_name()

    worker_python: bpy.props.StringProperty(
        name="Worker Python",
        description=(
            "Python interpreter with torch and OpenCV that runs training and take processing "
            "in the background. Empty: the worker made by Install Worker, then this "
            "Blender's Python, then a .venv in the extension folder"
        ),
        subtype="FILE_PATH",
        default="",
        update=_worker_python_changed,
    )

    def draw(self, context):
        draw_preferences(self.layout, self)


def draw_preferences(layout, prefs) -> None:
    """The worker's status line, Install Worker / Cancel, the log and Worker Python."""
    status = worker_env.worker_status(prefs.worker_python)  # cached; never waits
    box = layout.box()
    box.label(text=status.line(), icon=STATUS_ICONS[status.state])
    install = LAST_INSTALL.get("worker")
    if install is not None and install_running():
        box.label(text=f"Installing ({install.done}/{install.total}): {install.message}")
        box.operator("fpc.cancel_job", text="Cancel Install", icon="CANCEL").kind = INSTALL_JOB
    else:
        row = box.row()
        label = "Reinstall Worker" if status.state == worker_env.READY else "Install Worker"
        row.operator("fpc.install_worker", text=label, icon="IMPORT")
        row.operator("fpc.check_worker", icon="FILE_REFRESH")
        if install is not None and install.error:
            box.label(text=f"Install failed: {install.error}", icon="ERROR")
    if install is not None:
        box.label(text=f"Log: {install.log_path}")
    layout.prop(prefs, "worker_python")


class _DefaultPrefs:
    worker_python = ""


def get_prefs(context=None):
    """The add-on preferences, or defaults when the add-on is not enabled (bpy module)."""
    context = context or bpy.context
    addon = context.preferences.addons.get(_package_name())
    return addon.preferences if addon is not None else _DefaultPrefs()


class FPC_OT_install_worker(bpy.types.Operator):
    """Make the worker environment for FPC's background jobs: a Python environment of this
    Blender's Python with the pinned torch, OpenCV and MediaPipe, in the extension's user
    folder (kept across updates). Uses pip's cache and the extension's wheels first"""

    bl_idname = "fpc.install_worker"
    bl_label = "Install Worker"
    bl_options = {"REGISTER"}

    @classmethod
    def poll(cls, context):
        if not worker_env.is_extension():
            cls.poll_message_set(
                "Only an installed extension has a user folder; from a clone run `make venv`"
            )
            return False
        if install_running():
            cls.poll_message_set("The worker is being installed")
            return False
        if not (bpy.app.online_access or os.environ.get("PIP_NO_INDEX")):
            cls.poll_message_set(
                "Install Worker downloads with pip: turn on Allow Online Access "
                "(Preferences > System > Network), or start Blender with PIP_NO_INDEX=1 "
                "and PIP_FIND_LINKS=<folder of wheels>"
            )
            return False
        return True

    def execute(self, context):
        folder = worker_env.user_folder("worker")
        install = WorkerInstall(folder / "venv", folder / "install.log")
        LAST_INSTALL["worker"] = install
        if bpy.app.background:  # no event loop to poll from: install now
            install.run()
            worker_env.forget_worker()
            if install.result is None:
                self.report({"ERROR"}, f"Worker: {install.error}")
                return {"CANCELLED"}
            self.report({"INFO"}, install.result.line())
            return {"FINISHED"}
        install.start()
        registry.start(INSTALL_JOB, install, context.scene)
        self.report({"INFO"}, f"Installing the worker; log: {install.log_path}")
        return {"FINISHED"}


class FPC_OT_check_worker(bpy.types.Operator):
    """Look for the worker again (after installing torch yourself or changing Worker Python)"""

    bl_idname = "fpc.check_worker"
    bl_label = "Check Again"
    bl_options = {"REGISTER"}

    def execute(self, context):
        worker_env.forget_worker()
        status = worker_env.worker_status(get_prefs(context).worker_python, wait=bpy.app.background)
        self.report({"INFO"}, status.line())
        return {"FINISHED"}


CLASSES = (
    FPC_AP_preferences,
    FPC_OT_install_worker,
    FPC_OT_check_worker,
)


def register_properties() -> None:
    """Find the extension's user folder (bpy, main thread) and start the worker check on
    its thread, so the first job or the preferences find the answer ready (not in
    background sessions, which check when a job asks)."""
    worker_env.user_folder("worker")
    if not bpy.app.background:
        worker_env.worker_status(get_prefs().worker_python)
