"""Background jobs for the Blender UI: an ``fpc`` CLI command in a worker process.

Blender stays responsive while torch trains or a take is processed: a :class:`Job`
starts ``<python> -m fpc.fpc_addon.cli COMMAND ...`` with ``FPC_PROGRESS_JSON=1`` and
reads its progress lines on a thread; :mod:`.registry` polls it from a timer and the
panels show its progress and a Cancel button. Every FPC job writes atomically and
resumes, so stopping loses nothing.
"""

from __future__ import annotations

import json
import queue
import subprocess
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from ...core.common.progress import PROGRESS_PREFIX, eta_seconds, format_seconds
from .worker_env import _worker_env, find_worker_python

EXTENSION_ROOT = Path(__file__).resolve().parents[2]


CLI_LAUNCHER = ("-m", "fpc.fpc_addon.cli")  # what a worker runs: ``python -m ...``
CANCEL_GRACE_S = 30.0  # a cancelled worker saves its state; killed if it takes longer


def wait_or_kill(task, timeout: float) -> None:
    """Wait for ``task``'s worker (once launched, ``task._launched``) to end after it was
    asked to; killed after ``timeout`` seconds. :class:`Job` and the live session share it."""
    task._launched.wait(timeout)
    process = task.process
    if process is not None and process.poll() is None:
        try:
            process.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


@dataclass
class Job:
    """A worker process and what it last reported.

    :meth:`start` returns at once: a thread finds the worker Python (which may start a
    Python to check it, seconds) and launches it, so no UI call waits on either.
    """

    label: str
    argv: list[str]
    preferred: str = ""  # the 'Worker Python' preference
    launcher: tuple[str, ...] = CLI_LAUNCHER
    process: subprocess.Popen | None = None
    done: int = 0
    total: int = 0
    resumed_from: int = 0  # units already done when the worker began (a resumed job)
    message: str = ""
    log: list[str] = field(default_factory=list)
    start_error: str = ""  # why the worker could not be started
    started: float = field(default_factory=time.monotonic)
    interval: float = 0.25  # seconds between polls
    in_process: bool = False  # a worker outlives the file it was started from
    _lines: queue.Queue = field(default_factory=queue.Queue)
    _lock: threading.Lock = field(default_factory=threading.Lock)
    _launched: threading.Event = field(default_factory=threading.Event)
    _cancelled: bool = False
    _kill_at: float | None = None

    def start(self, python: str | None = None) -> None:
        """Launch the worker on a thread (``python`` given: that one, else
        :func:`find_worker_python` of :attr:`preferred`); progress is read on the same thread."""
        threading.Thread(target=self._launch_and_pump, args=(python,), daemon=True).start()

    def _launch_and_pump(self, python: str | None) -> None:
        try:
            exe = python or find_worker_python(self.preferred)
            with self._lock:
                if not self._cancelled:
                    self.process = subprocess.Popen(
                        [exe, *self.launcher, *self.argv],
                        stdout=subprocess.PIPE,
                        stderr=subprocess.STDOUT,
                        text=True,
                        env=_worker_env(),
                    )
        except (RuntimeError, OSError, ValueError) as exc:
            self.start_error = str(exc)
        finally:
            self._launched.set()
        process = self.process
        if process is None or process.stdout is None:
            return
        for line in process.stdout:
            self._lines.put(line.rstrip("\n"))

    def poll(self) -> int | None:
        """Consume new output; return the exit code once the worker has ended (1 when it
        could not be started, see :attr:`start_error`)."""
        while True:
            try:
                line = self._lines.get_nowait()
            except queue.Empty:
                break
            if line.startswith(PROGRESS_PREFIX):
                try:
                    data = json.loads(line[len(PROGRESS_PREFIX) :])
                    self.done, self.total = int(data["done"]), int(data["total"])
                except (ValueError, KeyError, TypeError):
                    self.log.append(line)
                    continue
                self.message = str(data.get("message", ""))
                self.resumed_from = int(data.get("start", 0))
            else:
                self.log.append(line)
                del self.log[:-200]
        if not self._launched.is_set():
            return None
        if self.process is None:
            return 1 if self.start_error or not self._cancelled else -1
        code = self.process.poll()
        if code is None:
            if self._kill_at is not None and time.monotonic() > self._kill_at:
                self.process.kill()
            return None
        if not self._lines.empty():
            return None  # drain the rest first
        return code

    def status_text(self) -> str:
        """``label  done/total  pct  ETA m:ss  message`` for the panel."""
        if self._cancelled:
            return f"{self.label}: cancelling..."
        if not self.total:
            if not self._launched.is_set():
                return f"{self.label}: finding the worker Python..."
            return f"{self.label}: starting..."
        eta = eta_seconds(time.monotonic() - self.started, self.done, self.total, self.resumed_from)
        pct = 100.0 * self.done / self.total
        text = f"{self.label}: {self.done}/{self.total} ({pct:.0f}%), ETA {format_seconds(eta)}"
        return f"{text}  {self.message}" if self.message else text

    def cancel(self) -> None:
        """Ask the worker to stop (SIGTERM: it saves its state and exits); it is killed if it
        is still running :data:`CANCEL_GRACE_S` later. Returns at once."""
        with self._lock:
            self._cancelled = True
            process = self.process
        if process is not None and process.poll() is None:
            process.terminate()
            self._kill_at = time.monotonic() + CANCEL_GRACE_S

    def stop(self, timeout: float = 10.0) -> None:
        """Stop the worker and wait for it (killed after ``timeout`` seconds)."""
        self.cancel()
        wait_or_kill(self, timeout)

    def last_error(self) -> str:
        """Why the job failed: the worker's last ``fpc: error:`` line, its last output
        line, or why it could not be started."""
        if self.start_error:
            return self.start_error
        for line in reversed(self.log):
            if line.startswith("fpc: error:"):
                return line[len("fpc: error:") :].strip()
        return self.log[-1] if self.log else "worker ended without output"
