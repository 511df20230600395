"""Install Worker: the worker environment built with Blender's own Python.

A venv of this Python under the extension's user folder (kept across updates), the
pinned ``worker-requirements.txt`` installed by pip (its cache, its settings and the
extension's ``wheels/`` first), then the worker's import check. It runs on a thread,
as a job of the one registry (:mod:`.registry`: progress, a log file and Cancel in the
preferences); see :mod:`.worker_env` for how the worker is found.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import threading
from pathlib import Path

from .worker_env import (
    READY,
    REQUIREMENTS,
    REQUIREMENTS_NO_DEPS,
    WHEELS,
    WorkerStatus,
    _worker_env,
    forget_worker,
    probe,
    venv_python,
)


def _host_pip_version() -> tuple[int, ...]:
    """The version of the pip this Python has, ``()`` without one."""
    from importlib import metadata

    try:
        return tuple(int(p) for p in metadata.version("pip").split(".")[:2] if p.isdigit())
    except metadata.PackageNotFoundError:
        return ()


class WorkerInstall:
    """Build the worker venv: Blender's Python ``-m venv``, then pip installs the pinned
    worker requirements (pip's cache and the extension's ``wheels/`` are used first), then
    the import check. Runs on a thread; ``done``/``total``/``message`` are its progress,
    every line goes to ``log_path``. The venv is built beside the old one and swapped in
    at the end, so a failed or cancelled install leaves the previous worker as it was.

    It is a :class:`.registry.Task`: the registry's timer polls it like a worker job."""

    label = "Install Worker"
    interval = 0.5  # seconds between polls
    in_process = False  # holds no file's data: it outlives a file load

    def __init__(self, venv: Path, log_path: Path, python: str = sys.executable) -> None:
        self.venv, self.log_path, self.python = Path(venv), Path(log_path), python
        self.partial = self.venv.with_name(self.venv.name + ".partial")
        self.done, self.total, self.message = 0, 4, "starting"
        self.error = ""
        self.result: WorkerStatus | None = None
        self.cancelled = False
        self._process: subprocess.Popen | None = None
        self._thread: threading.Thread | None = None
        self._env = _worker_env()

    def steps(self) -> list[tuple[str, list[str]]]:
        """``(message, command)`` of the venv and pip steps. Blender's own pip (it ships
        one) installs into the new venv with ``--python``: one pip, one cache; without
        it, the venv's bundled pip."""
        vpy = str(venv_python(self.partial))
        host_pip = _host_pip_version() >= (22, 3)  # pip's --python option
        venv = [self.python, "-m", "venv", *(["--without-pip"] if host_pip else [])]
        pip = [self.python, "-m", "pip", "--python", vpy] if host_pip else [vpy, "-m", "pip"]
        pip += ["install", "--no-input", "--disable-pip-version-check", "--progress-bar", "off"]
        if WHEELS.is_dir():
            pip += ["--find-links", str(WHEELS)]
        return [
            ("creating the environment", [*venv, str(self.partial)]),
            ("installing torch, OpenCV and numpy", [*pip, "-r", str(REQUIREMENTS)]),
            ("installing MediaPipe", [*pip, "--no-deps", "-r", str(REQUIREMENTS_NO_DEPS)]),
        ]

    def start(self) -> None:
        """Run :meth:`run` on a daemon thread."""
        self._thread = threading.Thread(target=self.run, daemon=True)
        self._thread.start()

    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def wait(self) -> None:
        if self._thread is not None:
            self._thread.join()

    def poll(self) -> int | None:
        """None while installing, then 0 (installed), -1 (cancelled) or 1 (failed)."""
        if self.running():
            return None
        if self.result is not None:
            return 0
        return -1 if self.error == "cancelled" else 1

    def stop(self, timeout: float = 10.0) -> None:
        """Cancel and wait up to ``timeout`` seconds for the thread to end."""
        self.cancel()
        if self._thread is not None:
            self._thread.join(timeout)

    def status_text(self) -> str:
        """``Install Worker: done/total  step`` for the preferences."""
        return f"{self.label}: {self.done}/{self.total}  {self.message}"

    def last_error(self) -> str:
        """Why the install failed (the log has the details)."""
        return self.error or f"see {self.log_path}"

    def cancel(self) -> None:
        """Stop the running step; the old worker, if any, stays."""
        self.cancelled = True
        process = self._process
        if process is not None and process.poll() is None:
            process.terminate()

    def run(self) -> None:
        """Every step in turn (blocking); sets ``result`` or ``error``."""
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.log_path, "w", encoding="utf-8") as log:
            try:
                self._run(log)
            except OSError as exc:
                self.error = f"{exc}"
            if self.error:
                log.write(f"FAILED: {self.error}\n")
                shutil.rmtree(self.partial, ignore_errors=True)

    def _run(self, log) -> None:
        shutil.rmtree(self.partial, ignore_errors=True)
        for message, command in self.steps():
            self.message = message
            log.write(f"$ {' '.join(command)}\n")
            log.flush()
            if not self._step(command, log):
                return
            self.done += 1
        self.message = "checking the worker"
        answer = probe(str(venv_python(self.partial)), self._env)
        if isinstance(answer, str):
            self.error = f"the new worker fails the import check: {answer}"
            return
        log.write(f"import check: {json.dumps(answer)}\n")
        if self.venv.exists():
            shutil.rmtree(self.venv)
        self.partial.rename(self.venv)
        self.done = self.total
        self.message = "done"
        self.result = WorkerStatus(READY, str(venv_python(self.venv)), torch=str(answer["torch"]))
        forget_worker()

    def _step(self, command: list[str], log) -> bool:
        if self.cancelled:
            self.error = "cancelled"
            return False
        self._process = subprocess.Popen(
            command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=self._env
        )
        assert self._process.stdout is not None
        for line in self._process.stdout:
            log.write(line)
            log.flush()
            if line.startswith(("Collecting", "Installing", "Successfully", "Processing")):
                self.message = line.strip()[:80]
        code = self._process.wait()
        if self.cancelled:
            self.error = "cancelled"
        elif code != 0:
            self.error = f"{self.message} failed (exit code {code}); see {self.log_path}"
        return not self.error
