"""A live capture in the worker, followed from Blender: ``fpc live --stream`` in the worker
Python, its solved frames read from a pipe on a thread and applied by the jobs' timer.

A :class:`LiveSession` is a task of :mod:`.registry` (kind ``live``): the timer calls
:meth:`LiveSession.poll` about 60 times a second, which hands the newest frame to
``apply_frame`` (older ones are skipped: the viewport shows the present), keeps every
frame while recording, and ends when the worker does. Commands go to the worker's stdin.
A file load or unregister stops it (it holds the file's rig); a worker that dies is
reported with its last words, and Blender goes on.
"""

from __future__ import annotations

import json
import queue
import subprocess
import threading
import time
from collections import deque
from collections.abc import Callable

import numpy as np

from ...core.common.progress import PROGRESS_PREFIX
from ...core.pipeline.live_run import (
    FRAME_PREFIX,
    NOTE_PREFIX,
    RECORDED_PREFIX,
    RIG_PREFIX,
    STATS_PREFIX,
    busy_hint,
    percentile_ms,
)
from .runner import CLI_LAUNCHER, wait_or_kill
from .worker_env import _worker_env, find_worker_python

STOP_GRACE_S = 5.0  # a stopped worker that has not ended by then is killed
APPLY_INTERVAL_S = 1.0 / 60.0


class LiveSession:
    """The worker running ``fpc live ARGV --stream`` and what it last said.

    ``apply_frame(frame, keys)`` gets the newest frame (the worker's JSON: ``w`` weights
    in ``keys`` order, ``head`` degrees, ``state``, ``found``, ``t`` read time, ``i``
    source frame index, ``rec`` in a recording) on Blender's main thread;
    ``on_recording(frames, path, first, last, fps)`` each finished recording: the solved
    frames of the video ``path`` (source frames ``first`` to ``last``; the solve may have
    dropped some) and the rate the video was written at, also on the main thread."""

    label = "Live capture"
    done = 0
    total = 0
    interval = APPLY_INTERVAL_S
    in_process = True  # it drives this file's rig: a file load stops it

    def __init__(
        self,
        argv: list[str],
        apply_frame: Callable[[dict, list[str]], None],
        preferred: str = "",
        python: str | None = None,
        launcher: tuple[str, ...] = CLI_LAUNCHER,
    ) -> None:
        self.argv, self.apply_frame = [*argv, "--stream"], apply_frame
        self.preferred, self.python, self.launcher = preferred, python, launcher
        self.process: subprocess.Popen | None = None
        self.keys: list[str] = []
        self.fps = 0.0
        self.stats: dict = {}
        self.state = "starting"
        self.notes: list[str] = []
        self.log: deque = deque(maxlen=200)
        self.recording = False  # between Record and its stop (the panel's state)
        self.record_path = ""
        self.recorded: list[dict] = []  # solved frames of the recording being made
        self.on_recording: Callable[[list[dict], str, int, int, float], None] | None = None
        self.applied = 0
        self.last_frame: dict | None = None  # the frame shown last
        self.latencies: deque = deque(maxlen=300)  # s, frame read to applied in Blender
        self.start_error = ""
        self._lines: queue.Queue = queue.Queue()
        self._launched = threading.Event()
        self._stopping = False
        self._kill_at: float | None = None

    # ------------------------------------------------------------ process

    def start(self) -> None:
        """Launch the worker on a thread (finding the worker Python may take seconds)."""
        threading.Thread(target=self._launch, daemon=True, name="fpc-live").start()

    def _launch(self) -> None:
        try:
            exe = self.python or find_worker_python(self.preferred)
            if not self._stopping:
                self.process = subprocess.Popen(
                    [exe, *self.launcher, *self.argv],
                    stdin=subprocess.PIPE,
                    stdout=subprocess.PIPE,
                    stderr=subprocess.STDOUT,
                    text=True,
                    bufsize=1,
                    env=_worker_env(),
                )
        except (RuntimeError, OSError, ValueError) as exc:
            self.start_error = str(exc)
        finally:
            self._launched.set()
        if self.process is not None and self.process.stdout is not None:
            for line in self.process.stdout:
                self._lines.put(line.rstrip("\n"))

    def send(self, command: str) -> bool:
        """Write one command line to the worker; False when it is gone."""
        process = self.process
        if process is None or process.poll() is not None or process.stdin is None:
            return False
        try:
            process.stdin.write(command + "\n")
            process.stdin.flush()
            return True
        except (BrokenPipeError, OSError, ValueError):
            return False

    # ------------------------------------------------------------ commands

    def calibrate(self) -> bool:
        """Measure the actor's neutral face again (the next second)."""
        return self.send("calibrate")

    def start_recording(self, path: str) -> bool:
        """Save the raw video to ``path``; the frames in it are kept for its action."""
        if not self.send(f"record {path}"):
            return False
        self.recording, self.record_path, self.recorded = True, path, []
        return True

    def stop_recording(self) -> None:
        """End the recording; the worker finishes the video and says so (then
        ``on_recording`` hears it)."""
        if self.recording:
            self.send("record-stop")
        self.recording = False

    def request_stop(self) -> None:
        """Ask the worker to end (a clean end: the session then finishes); killed if it
        has not ended :data:`STOP_GRACE_S` later."""
        self._stopping = True
        self.send("stop")
        self._kill_at = time.monotonic() + STOP_GRACE_S

    def cancel(self) -> None:
        self.request_stop()

    def stop(self, timeout: float = 10.0) -> None:
        """Stop the worker and wait for it (killed after ``timeout`` seconds)."""
        self.request_stop()
        wait_or_kill(self, timeout)

    # ------------------------------------------------------------ the timer

    def poll(self) -> int | None:
        """Read what came; apply the newest frame. None while running, then the worker's
        exit code (1 when it could not start)."""
        newest = None
        while True:
            try:
                line = self._lines.get_nowait()
            except queue.Empty:
                break
            newest = self._line(line) or newest
        if newest is not None and self.keys:
            self.last_frame = newest
            self.apply_frame(newest, self.keys)
            self.applied += 1
            self.latencies.append(time.monotonic() - float(newest["t"]))
        if not self._launched.is_set():
            return None
        if self.process is None:
            return 1
        code = self.process.poll()
        if code is None:
            if self._kill_at is not None and time.monotonic() > self._kill_at:
                self.process.kill()
            return None
        if not self._lines.empty():
            return None
        self.recording = False
        if code < 0 and not self._stopping:
            return 1  # killed from outside: a failure (negative codes read as cancelled)
        return code

    def _line(self, line: str) -> dict | None:
        """Take one worker line in; returns the frame it carried, if any."""
        if line.startswith(PROGRESS_PREFIX):  # the rig's encoder, trained before the camera
            try:
                data = json.loads(line[len(PROGRESS_PREFIX) :])
                self.done, self.total = int(data["done"]), int(data["total"])
                return None
            except (ValueError, KeyError, TypeError):
                pass
        for prefix in (FRAME_PREFIX, STATS_PREFIX, RIG_PREFIX, NOTE_PREFIX, RECORDED_PREFIX):
            if line.startswith(prefix):
                try:
                    data = json.loads(line[len(prefix) :])
                except ValueError:
                    break
                if prefix == FRAME_PREFIX:
                    self.state = str(data.get("state", ""))
                    if data.get("rec"):
                        self.recorded.append(recorded_frame(data))
                    return data
                if prefix == RECORDED_PREFIX:
                    self._recorded(data)
                    return None
                if prefix == STATS_PREFIX:
                    self.stats = data
                elif prefix == RIG_PREFIX:
                    self.keys, self.fps = list(data["keys"]), float(data.get("fps", 0.0))
                else:
                    self.notes.append(str(data.get("text", "")))
                return None
        self.log.append(line)
        return None

    def _recorded(self, data: dict) -> None:
        """A finished recording: its frames to ``on_recording``."""
        first, last = int(data["first"]), int(data["last"])
        fps = float(data.get("fps") or self.fps or 30.0)  # an older worker: the source's
        frames = [f for f in self.recorded if first <= f["i"] <= last]
        self.recorded = [f for f in self.recorded if f["i"] > last]
        if self.on_recording is not None and frames:
            self.on_recording(frames, str(data["path"]), first, last, fps)

    def latency_ms(self, q: float) -> float:
        """The ``q``-th percentile of frame read to applied in Blender, milliseconds."""
        return percentile_ms(self.latencies, q)

    def status_text(self) -> str:
        """``Live capture: tracking, 30 fps, 45 ms p95, 2 dropped`` for the panel."""
        if not self._launched.is_set():
            return f"{self.label}: finding the worker Python..."
        if not self.keys:
            if self.total:
                return f"{self.label}: training the rig's encoder {self.done}/{self.total}"
            note = self.notes[-1] if self.notes else "starting the worker..."
            return f"{self.label}: {note}"
        s = self.stats
        rec = ", recording" if self.recording else ""
        return (
            f"{self.label}: {self.state}{rec}, {s.get('fps', 0):.0f} fps, "
            f"{self.latency_ms(95):.0f} ms p95, {s.get('dropped', 0)} dropped"
            f"{busy_hint(s.get('read', 0), s.get('dropped', 0))}"
        )

    def last_error(self) -> str:
        """Why the worker ended badly: its ``fpc: error:`` line, a note, or its last line."""
        if self.start_error:
            return self.start_error
        for line in reversed(self.log):
            if line.startswith("fpc: error:"):
                return line[len("fpc: error:") :].strip()
        code = self.process.returncode if self.process is not None else None
        if code is not None and code < 0:
            return f"the live worker was killed (signal {-code}); Start again to go on"
        return self.log[-1] if self.log else f"the live worker ended with code {code}"


def recorded_frame(data: dict) -> dict:
    """A worker frame as a recording keeps it until it ends: its index ``i``, filter run
    ``seg``, and weights ``w``, ``raw`` (None without a solved face), ``head`` and the
    eyes' ``gaze`` and ``rawgaze`` (None without one) as float32 arrays. As parsed, the
    lists of Python floats took 4.5 kB a frame of 53 keys (490 MB an hour at 30 fps);
    this takes 1 kB."""

    def array(name: str) -> np.ndarray | None:
        values = data.get(name)
        return None if values is None else np.asarray(values, np.float32)

    return {
        "i": int(data["i"]),
        "seg": int(data.get("seg", 0)),
        "w": np.asarray(data["w"], np.float32),
        "raw": array("raw"),
        "head": np.asarray(data["head"], np.float32),
        "gaze": array("gaze"),
        "rawgaze": array("rawgaze"),
    }
