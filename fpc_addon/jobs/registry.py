"""The one registry of running FPC jobs and the timer that drives them.

Every job the UI starts (a worker process, :class:`.runner.Job`, or a task stepped inside
Blender such as the training-data render) is registered here under its kind, at most one
per kind. One persistent ``bpy.app.timers`` function (:func:`poll_jobs`) advances them all,
so a job does not depend on an operator staying alive: a worker keeps running across a
file load (its results are then not loaded into the new file; the message says where
they are), a task bound to the old file's data is stopped before the load
(:func:`stop_file_bound_jobs`) with a message. The outcome of each job is shown in the
panels (``WindowManager.fpc_runtime``); :func:`stop_all` ends every job at unregister.

Where no timer would ever fire (``blender --background``, and the ``bpy`` module, which
runs timers only when told to), :func:`start` instead drives the job to its end in place,
printing its progress, so a script that calls an operator gets its result when the
operator returns (:func:`runs_in_place`).
"""

from __future__ import annotations

import atexit
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Protocol

import bpy

from ..props import ui_cache

FINISHED_ERRORS = (RuntimeError, ValueError, OSError, ReferenceError)
# None: jobs run in place exactly when Blender runs without its UI (``bpy.app.background``);
# tests of the timer path set False.
IN_PLACE: bool | None = None
PROGRESS_EVERY_S = 2.0  # seconds between the progress lines of a job run in place


class Task(Protocol):
    """What the registry needs of a job (:class:`.runner.Job` is one)."""

    label: str
    done: int
    total: int
    interval: float  # seconds until the next :meth:`poll`
    in_process: bool  # True: holds this file's data, so it cannot outlive a file load

    def poll(self) -> int | None:
        """Advance; None while running, then 0 (success) or the failure code."""

    def cancel(self) -> None:
        """Ask the task to stop soon (finished work stays)."""

    def stop(self, timeout: float = 10.0) -> None:
        """Stop now and wait for it."""

    def status_text(self) -> str:
        """One line for the panel: label, progress, ETA."""

    def last_error(self) -> str:
        """Why a failed task failed."""


@dataclass
class Entry:
    """A registered job: its task and what to do when it succeeds."""

    kind: str
    task: Task
    scene_uid: int  # session_uid of the scene it was started from (kept across renames)
    file_generation: int
    on_finished: Callable[[bpy.types.Scene], str] | None = None
    undo: bool = False  # push an undo step after on_finished changed the file
    cancelled_by_user: bool = False
    outcome: tuple[str, str] | None = None  # (level, message) once the job has ended


JOBS: dict[str, Entry] = {}
_file_generation = [0]  # bumped by every file load: a job from an older file is not loaded
_after_load: list[tuple[str, str]] = []  # messages of jobs stopped by a load, shown after it


def file_generation() -> int:
    """How many files were loaded in this session (changes on every load)."""
    return _file_generation[0]


def file_loaded() -> None:
    """Called after a file load (``load_post``): running workers now belong to no file, and
    the messages of jobs the load stopped are shown (the load reset the window manager)."""
    _file_generation[0] += 1
    while _after_load:
        set_message(*_after_load.pop(0))


def is_running(kind: str) -> bool:
    """Whether a job of ``kind`` is registered (running or cancelling)."""
    return kind in JOBS


def runs_in_place() -> bool:
    """Whether :func:`start` drives a job to its end itself: where Blender has no UI (no
    timer would fire), unless :data:`IN_PLACE` says otherwise."""
    return bool(bpy.app.background) if IN_PLACE is None else IN_PLACE


def start(
    kind: str,
    task: Task,
    scene: bpy.types.Scene,
    on_finished: Callable[[bpy.types.Scene], str] | None = None,
    undo: bool = False,
) -> Entry:
    """Register ``task`` (already started) as the job ``kind`` of ``scene`` and make sure
    the timer runs. ``on_finished(scene)`` runs once after success, only while the same
    file is open, and returns the message shown; it may raise one of
    :data:`FINISHED_ERRORS`. ValueError if a job of ``kind`` is already running.

    Where :func:`runs_in_place`, the job is run to its end before this returns (progress
    printed every :data:`PROGRESS_EVERY_S` s; Ctrl-C cancels it, and it resumes when run
    again) and :attr:`Entry.outcome` holds how it ended."""
    if kind in JOBS:
        raise ValueError(f"{JOBS[kind].task.label} is already running")
    entry = Entry(kind, task, scene.session_uid, file_generation(), on_finished, undo)
    JOBS[kind] = entry
    set_message("INFO", f"{task.label} started")
    if runs_in_place():
        _run_in_place(entry)
    elif not bpy.app.timers.is_registered(poll_jobs):
        bpy.app.timers.register(poll_jobs, first_interval=task.interval, persistent=True)
    return entry


def _run_in_place(entry: Entry) -> None:
    """Poll ``entry``'s task until it ends, printing its status line as it changes."""
    task, shown, last_print = entry.task, "", 0.0
    try:
        while True:
            if _advance(entry):
                return
            text = task.status_text()
            now = time.monotonic()
            if text != shown and now - last_print >= PROGRESS_EVERY_S:
                print(f"FPC: {text}", flush=True)
                shown, last_print = text, now
            time.sleep(task.interval)
    except KeyboardInterrupt:
        entry.cancelled_by_user = True
        task.stop()
        JOBS.pop(entry.kind, None)
        _report_end(entry, -1)
        raise


def _advance(entry: Entry) -> bool:
    """Poll ``entry``'s task once; when it has ended (or its poll failed), unregister and
    report it. Returns whether it ended."""
    try:
        code = entry.task.poll()
    except FINISHED_ERRORS as exc:
        entry.task.stop()
        JOBS.pop(entry.kind, None)
        _end(entry, "ERROR", f"{entry.task.label} failed: {exc}")
        return True
    if code is None:
        return False
    JOBS.pop(entry.kind, None)
    ui_cache.clear()  # the job may have written what the panels show
    _report_end(entry, code)
    return True


def cancel(kind: str) -> Entry | None:
    """Ask the job ``kind`` to stop (the timer reports when it has); None if none runs."""
    entry = JOBS.get(kind)
    if entry is not None:
        entry.cancelled_by_user = True
        entry.task.cancel()
    return entry


def poll_jobs() -> float | None:
    """The timer: advance every job, report those that ended; the next interval in
    seconds, or None (the timer ends) when no job is left.

    The bpy module runs timers only when told to, so tests call this directly."""
    for entry in list(JOBS.values()):
        _advance(entry)
    _redraw_panels()
    if not JOBS:
        return None
    return min(entry.task.interval for entry in JOBS.values())


def _report_end(entry: Entry, code: int) -> None:
    label = entry.task.label
    if code != 0:
        if entry.cancelled_by_user or code < 0:
            task = entry.task
            at = f" at {task.done}/{task.total}" if task.total else ""
            _end(
                entry, "WARNING", f"{label} cancelled{at}; run it again to resume where it stopped"
            )
        else:
            _end(entry, "ERROR", f"{label} failed: {entry.task.last_error()}")
        return
    if entry.on_finished is None:
        _end(entry, "INFO", f"{label} finished")
        return
    if entry.file_generation != file_generation():
        _end(
            entry,
            "WARNING",
            f"{label} finished after its file was closed: its results are on disk but not "
            "loaded into this file (open that file and run it again to load them; it resumes)",
        )
        return
    scene = next((s for s in bpy.data.scenes if s.session_uid == entry.scene_uid), None)
    if scene is None:
        _end(entry, "WARNING", f"{label} finished, but the scene it was started from is gone")
        return
    try:
        text = entry.on_finished(scene)
    except FINISHED_ERRORS as exc:
        _end(entry, "ERROR", f"{label} finished but loading its results failed: {exc}")
        return
    except Exception as exc:  # a bug in one loader must not stop the timer following the rest
        _end(entry, "ERROR", f"{label} finished but loading its results failed: {exc!r}")
        return
    if entry.undo and bpy.ops.ed.undo_push.poll():
        bpy.ops.ed.undo_push(message=label)
    _end(entry, "INFO", f"{label} finished: {text}" if text else f"{label} finished")


def stop_file_bound_jobs() -> None:
    """Before a file load: stop the jobs that hold the old file's data, with a message."""
    for kind, entry in list(JOBS.items()):
        if entry.task.in_process:
            JOBS.pop(kind, None)
            entry.task.stop()
            done = f" at {entry.task.done}/{entry.task.total}" if entry.task.total else ""
            text = (
                f"{entry.task.label} stopped{done}: its file was closed; open it and run "
                "again to resume"
            )
            set_message("WARNING", text)
            _after_load.append(("WARNING", text))


def stop_all() -> None:
    """Stop every job and wait for its worker to end (unregister); removes the timer."""
    while JOBS:
        _, entry = JOBS.popitem()
        entry.task.stop()
    if bpy.app.timers.is_registered(poll_jobs):
        bpy.app.timers.unregister(poll_jobs)


@atexit.register
def _stop_at_exit() -> None:
    """Blender quitting does not unregister extensions: end the workers with it."""
    for entry in list(JOBS.values()):
        entry.task.cancel()


def _end(entry: Entry, level: str, text: str) -> None:
    """Record how ``entry`` ended and show it."""
    entry.outcome = (level, text)
    set_message(level, text)


def operator_result(entry: Entry, report: Callable, started: str) -> set[str]:
    """What an operator that started ``entry`` reports and returns: ``started`` while the
    job runs (the panels follow it), or how it ended where it ran in place
    (``{'FINISHED'}`` only for a success)."""
    if entry.outcome is None:
        report({"INFO"}, started)
        return {"FINISHED"}
    level, text = entry.outcome
    report({level}, text)
    return {"FINISHED"} if level == "INFO" else {"CANCELLED"}


def set_message(level: str, text: str) -> None:
    """Show ``text`` as the jobs' last message (``level``: INFO, WARNING or ERROR)."""
    runtime = getattr(bpy.context.window_manager, "fpc_runtime", None)
    if runtime is not None:
        runtime.job_message, runtime.job_level = text, level


def _redraw_panels() -> None:
    wm = bpy.context.window_manager
    for window in getattr(wm, "windows", ()):
        screen = window.screen
        for area in screen.areas if screen is not None else ():
            if area.type in {"VIEW_3D", "PREFERENCES"}:  # the panels; Install Worker's line
                area.tag_redraw()
