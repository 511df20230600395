"""Background jobs for the Blender UI: an ``fpc`` CLI command in a worker process.

Blender stays responsive while torch trains or a take is processed: the operator
starts ``<python> -m fpc.fpc_addon.cli COMMAND ...`` with ``FPC_PROGRESS_JSON=1``,
reads its progress lines from a thread, and a modal timer shows them as Blender's
progress bar and a status line with ETA. Esc or the panel's Cancel button stops the
worker; every FPC job writes atomically and resumes, so stopping loses nothing.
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


def run_command(argv: list[str], preferred: str = "", timeout: float = 600.0) -> str:
    """Run a short ``fpc`` command in the worker Python and wait; returns its output.

    For quick steps that need OpenCV/torch (no progress bar); RuntimeError with the
    worker's error line when it fails."""
    python = find_worker_python(preferred)
    try:
        result = subprocess.run(
            [python, "-m", "fpc.fpc_addon.cli", *argv],
            capture_output=True,
            text=True,
            timeout=timeout,
            env=_worker_env(),
        )
    except subprocess.TimeoutExpired as exc:
        raise RuntimeError(f"fpc {argv[0]} took over {timeout:g} s in the worker; stopped") from exc
    output = (result.stdout + result.stderr).strip()
    if result.returncode != 0:
        lines = output.splitlines()
        error = next((ln for ln in reversed(lines) if ln.startswith("fpc: error:")), None)
        detail = error[len("fpc: error:") :].strip() if error else (lines[-1] if lines else "")
        raise RuntimeError(f"fpc {argv[0]} failed in the worker: {detail or 'no output'}")
    return output


@dataclass
class Job:
    """A running worker process and what it last reported."""

    label: str
    argv: list[str]
    process: subprocess.Popen | None = None
    done: int = 0
    total: int = 0
    resumed_from: int = 0  # units already done when the worker began (a resumed job)
    message: str = ""
    log: list[str] = field(default_factory=list)
    cancelled_by_user: bool = False
    started: float = field(default_factory=time.monotonic)
    _lines: queue.Queue = field(default_factory=queue.Queue)

    def start(self, python: str) -> None:
        """Launch the worker; progress is read on a daemon thread."""
        self.process = subprocess.Popen(
            [python, "-m", "fpc.fpc_addon.cli", *self.argv],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            env=_worker_env(),
        )
        threading.Thread(target=self._pump, daemon=True).start()

    def _pump(self) -> None:
        assert self.process is not None and self.process.stdout is not None
        for line in self.process.stdout:
            self._lines.put(line.rstrip("\n"))

    def poll(self) -> int | None:
        """Consume new output; return the exit code once the worker has ended."""
        while True:
            try:
                line = self._lines.get_nowait()
            except queue.Empty:
                break
            if line.startswith(PROGRESS_PREFIX):
                data = json.loads(line[len(PROGRESS_PREFIX) :])
                self.done, self.total = int(data["done"]), int(data["total"])
                self.message = str(data.get("message", ""))
                self.resumed_from = int(data.get("start", 0))
            else:
                self.log.append(line)
                del self.log[:-200]
        if self.process is None:
            return None
        code = self.process.poll()
        if code is not None and not self._lines.empty():
            return None  # drain the rest first
        return code

    def status_text(self) -> str:
        """``label  done/total  pct  ETA m:ss  message`` for the status bar."""
        if not self.total:
            return f"{self.label}: starting..."
        eta = eta_seconds(time.monotonic() - self.started, self.done, self.total, self.resumed_from)
        pct = 100.0 * self.done / self.total
        text = f"{self.label}: {self.done}/{self.total} ({pct:.0f}%), ETA {format_seconds(eta)}"
        return f"{text}  {self.message}" if self.message else text

    def cancel(self) -> None:
        """Stop the worker (its finished work stays on disk)."""
        if self.process is not None and self.process.poll() is None:
            self.process.terminate()
            try:
                self.process.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.process.kill()

    def last_error(self) -> str:
        """The worker's last ``fpc: error:`` line, or its last output line."""
        for line in reversed(self.log):
            if line.startswith("fpc: error:"):
                return line[len("fpc: error:") :].strip()
        return self.log[-1] if self.log else "worker ended without output"


# One job at a time per kind; the panel reads these to draw progress and Cancel.
ACTIVE: dict[str, Job] = {}
