"""The job runner with a fake worker process (tests/operators/fake_worker.py): start,
progress, cancel, failure messages, resume, a file load while a job runs, unregister.

The bpy module runs ``bpy.app.timers`` only when told to, so the tests call the
registry's timer function (``registry.poll_jobs``) themselves, as Blender would every
quarter second.
"""

from __future__ import annotations

import sys
import threading
import time
from pathlib import Path

import pytest

bpy = pytest.importorskip("bpy")

FAKE_WORKER = Path(__file__).with_name("fake_worker.py")
KIND = "fake"


class _Finder:
    """Stands in for ``runner.find_worker_python``: this test's Python, once released."""

    def __init__(self, release: bool = True, error: str = ""):
        self.released = threading.Event()
        if release:
            self.released.set()
        self.error = error
        self.asked: list[str] = []

    def __call__(self, preferred: str = "") -> str:
        self.asked.append(preferred)
        self.released.wait(60)
        if self.error:
            raise RuntimeError(self.error)
        return sys.executable


@pytest.fixture
def fake_job(registered, monkeypatch, tmp_path):
    """A registered job operator ``fpc.fake_job`` running the fake worker; yields a
    namespace with the worker's arguments to set and the finder."""
    from fpc.fpc_addon.jobs import runner
    from fpc.fpc_addon.jobs.job_operator import JobOperatorMixin

    class Setup:
        args: list[str] = []
        finder = _Finder()
        state = tmp_path / "state.txt"
        gate = tmp_path / "gate"

    monkeypatch.setattr(runner, "find_worker_python", lambda p="": Setup.finder(p))

    class FPC_OT_fake_job(JobOperatorMixin, bpy.types.Operator):
        bl_idname = "fpc.fake_job"
        bl_label = "Fake Job"
        bl_options = {"REGISTER", "UNDO"}  # its result changes the file
        job_kind = KIND
        job_label = "Fake job"

        @classmethod
        def poll(cls, context):
            return cls.job_poll()

        def job_launcher(self):
            return (str(FAKE_WORKER),)

        def job_argv(self, context):
            return ["--state", str(Setup.state), "--gate", str(Setup.gate), *Setup.args]

        @classmethod
        def job_finished(cls, scene, job):
            scene["fake_units"] = int(Setup.state.read_text())
            return f"{scene['fake_units']} units"

    bpy.utils.register_class(FPC_OT_fake_job)
    yield Setup
    from fpc.fpc_addon.jobs import registry

    registry.stop_all()
    bpy.utils.unregister_class(FPC_OT_fake_job)


def _poll_until(condition, what: str, limit: float = 60.0) -> None:
    """Run the registry's timer until ``condition()`` holds (fails after ``limit`` s)."""
    from fpc.fpc_addon.jobs import registry

    deadline = time.monotonic() + limit
    while not condition():
        if time.monotonic() > deadline:
            pytest.fail(f"timed out waiting for {what}")
        registry.poll_jobs()
        time.sleep(0.01)


def _message() -> tuple[str, str]:
    runtime = bpy.context.window_manager.fpc_runtime
    return runtime.job_level, runtime.job_message


def _task():
    from fpc.fpc_addon.jobs import registry

    return registry.JOBS[KIND].task


def test_job_starts_without_waiting_reports_progress_and_loads_its_result(fake_job):
    from fpc.fpc_addon.jobs import registry

    fake_job.args = ["--total", "4"]
    fake_job.finder = _Finder(release=False)  # checking the worker Python takes a while
    bpy.ops.ed.undo_push(message="before the job")
    assert bpy.ops.fpc.fake_job() == {"FINISHED"}  # returned while the finder still waits
    assert registry.is_running(KIND) and bpy.app.timers.is_registered(registry.poll_jobs)
    assert _task().status_text() == "Fake job: finding the worker Python..."
    assert not bpy.ops.fpc.fake_job.poll()  # one job of a kind at a time
    assert _message() == ("INFO", "Fake job started")
    bpy.context.scene.name = "Renamed"  # the job follows its scene, whatever its name
    fake_job.finder.released.set()
    _poll_until(lambda: not registry.is_running(KIND), "the job to end")
    assert fake_job.finder.asked == [""]  # the preference (empty: the defaults)
    assert bpy.context.scene["fake_units"] == 4  # job_finished ran in this file
    assert _message() == ("INFO", "Fake job finished: 4 units")
    assert registry.poll_jobs() is None  # nothing left: the timer ends
    assert bpy.ops.ed.undo() == {"FINISHED"}  # loading the result was one undo step
    assert "fake_units" not in bpy.context.scene


def test_progress_lines_become_status_text(fake_job):
    fake_job.args = ["--total", "5", "--stop-at", "3"]
    assert bpy.ops.fpc.fake_job() == {"FINISHED"}
    _poll_until(lambda: _task().done == 3, "three units")
    task = _task()
    assert (task.done, task.total, task.message) == (3, 5, "unit 3")
    assert task.status_text().startswith("Fake job: 3/5 (60%), ETA ")
    assert task.log[0] == "starting"  # other output is kept for error messages


def test_cancel_stops_the_worker_and_a_rerun_resumes(fake_job):
    from fpc.fpc_addon.jobs import registry

    fake_job.args = ["--total", "5", "--stop-at", "2"]
    assert bpy.ops.fpc.fake_job() == {"FINISHED"}
    _poll_until(lambda: _task().done == 2, "two units")
    process = _task().process
    assert bpy.ops.fpc.cancel_job(kind=KIND) == {"FINISHED"}
    _poll_until(lambda: not registry.is_running(KIND), "the cancelled job to end")
    assert process.poll() is not None  # the worker is gone
    assert _message() == (
        "WARNING",
        "Fake job cancelled at 2/5; run it again to resume where it stopped",
    )
    assert "fake_units" not in bpy.context.scene  # nothing loaded
    assert not bpy.ops.fpc.cancel_job.poll()

    fake_job.args = ["--total", "5"]
    assert bpy.ops.fpc.fake_job() == {"FINISHED"}
    entry = registry.JOBS[KIND]
    _poll_until(lambda: not registry.is_running(KIND), "the resumed job")
    assert entry.task.resumed_from == 2 and "resuming at 2" in entry.task.log
    assert bpy.context.scene["fake_units"] == 5
    assert _message() == ("INFO", "Fake job finished: 5 units")


def test_failures_say_why(fake_job):
    from fpc.fpc_addon.jobs import registry

    fake_job.args = ["--total", "3", "--fail", "video.mp4: no such file; use Add Take"]
    assert bpy.ops.fpc.fake_job() == {"FINISHED"}
    _poll_until(lambda: not registry.is_running(KIND), "the failing job")
    assert _message() == ("ERROR", "Fake job failed: video.mp4: no such file; use Add Take")

    no_worker = "no Python with torch, OpenCV and the bpy module found for background jobs"
    fake_job.finder = _Finder(error=no_worker)
    assert bpy.ops.fpc.fake_job() == {"FINISHED"}
    _poll_until(lambda: not registry.is_running(KIND), "the job without a worker")
    assert _message() == ("ERROR", f"Fake job failed: {no_worker}")


def test_without_a_ui_the_operator_runs_the_job_to_its_end_with_progress(
    fake_job, monkeypatch, capsys
):
    """``blender --background`` runs no timers: the operator returns with the job done."""
    from fpc.fpc_addon.jobs import registry

    monkeypatch.setattr(registry, "IN_PLACE", None)  # decided by bpy.app.background
    monkeypatch.setattr(registry, "PROGRESS_EVERY_S", 0.0)
    assert bpy.app.background and registry.runs_in_place()
    fake_job.args = ["--total", "3", "--delay", "0.3"]
    assert bpy.ops.fpc.fake_job() == {"FINISHED"}
    assert not registry.is_running(KIND) and not bpy.app.timers.is_registered(registry.poll_jobs)
    assert bpy.context.scene["fake_units"] == 3  # the result is loaded when it returns
    assert _message() == ("INFO", "Fake job finished: 3 units")
    printed = capsys.readouterr().out
    assert "FPC: Fake job: 1/3 (33%), ETA " in printed, printed  # progress as it goes
    assert "Fake job finished: 3 units" in printed  # the operator's report

    fake_job.args = ["--total", "3", "--fail", "take.mp4: unreadable; re-export it"]
    Path(fake_job.state).unlink()
    with pytest.raises(RuntimeError, match="Fake job failed: take.mp4: unreadable"):
        bpy.ops.fpc.fake_job()  # a script sees the failure: an ERROR report raises
    assert _message() == ("ERROR", "Fake job failed: take.mp4: unreadable; re-export it")
    assert not registry.is_running(KIND)


def test_a_worker_outlives_a_file_load_but_is_not_loaded_into_the_new_file(fake_job):
    from fpc.fpc_addon.jobs import registry

    fake_job.args = ["--total", "3", "--stop-at", "1"]
    assert bpy.ops.fpc.fake_job() == {"FINISHED"}
    _poll_until(lambda: _task().done == 1, "one unit")
    bpy.ops.wm.read_homefile()
    assert registry.is_running(KIND) and _task().process.poll() is None  # still working
    assert bpy.app.timers.is_registered(registry.poll_jobs)  # a persistent timer
    fake_job.gate.touch()  # let it finish
    _poll_until(lambda: not registry.is_running(KIND), "the job to end")
    assert int(fake_job.state.read_text()) == 3
    assert "fake_units" not in bpy.context.scene  # the new file's scene is not touched
    level, text = _message()
    assert level == "WARNING"
    assert text.startswith("Fake job finished after its file was closed: its results are on disk")


class _InProcessTask:
    """A task holding the file's data, like the training-data render."""

    label, interval, in_process = "Bound task", 0.01, True

    def __init__(self):
        self.done, self.total, self.stopped = 1, 3, False

    def poll(self):
        return None

    def cancel(self):
        self.stopped = True

    def stop(self, timeout=10.0):
        self.stopped = True

    def status_text(self):
        return "Bound task: 1/3"

    def last_error(self):
        return ""


def test_a_job_bound_to_the_file_is_stopped_by_a_load_with_a_message(registered):
    from fpc.fpc_addon.jobs import registry

    task = _InProcessTask()
    registry.start("bound", task, bpy.context.scene)
    bpy.ops.wm.read_homefile()
    assert task.stopped and not registry.is_running("bound")
    assert _message() == (
        "WARNING",
        "Bound task stopped at 1/3: its file was closed; open it and run again to resume",
    )


def _fpc_handlers() -> list[str]:
    found = []
    for name in dir(bpy.app.handlers):
        handlers = getattr(bpy.app.handlers, name)
        if isinstance(handlers, list):
            found += [f"{name}:{h.__module__}" for h in handlers if h.__module__.startswith("fpc")]
    return found


def test_unregister_stops_running_jobs_and_removes_timers_and_handlers(fake_job):
    import fpc
    from fpc.fpc_addon.jobs import registry

    assert {h.split(":")[0] for h in _fpc_handlers()} >= {"load_pre", "load_post", "undo_post"}
    fake_job.args = ["--total", "3", "--stop-at", "1"]
    assert bpy.ops.fpc.fake_job() == {"FINISHED"}
    _poll_until(lambda: _task().done == 1, "one unit")
    process = _task().process
    assert process.poll() is None
    fpc.unregister()
    assert process.poll() is not None  # the worker was stopped, not orphaned
    assert not registry.JOBS and not bpy.app.timers.is_registered(registry.poll_jobs)
    assert _fpc_handlers() == []
    fpc.register()  # the fixtures unregister again


def test_workers_end_when_blender_quits(fake_job):
    """Blender quitting does not unregister extensions; the registry's atexit hook ends
    the workers (called directly here)."""
    from fpc.fpc_addon.jobs import registry

    fake_job.args = ["--total", "3", "--stop-at", "1"]
    assert bpy.ops.fpc.fake_job() == {"FINISHED"}
    _poll_until(lambda: _task().done == 1, "one unit")
    process = _task().process
    registry._stop_at_exit()
    assert process.wait(timeout=60) == 1  # SIGTERM: the fake worker saved and exited
    assert int(fake_job.state.read_text()) == 1
