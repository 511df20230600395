"""The live loop: frames from a :class:`core.take.live_source.FrameGrabber`, the face mesh,
a :class:`core.pipeline.live.LiveSolver`, and each solved frame handed to the caller.

Commands between frames (from Blender's panel or a script): ``calibrate`` (a second of
the actor's neutral face), ``record PATH`` (the raw video from now on), ``record-stop``
and ``stop``. Statistics (frame rate, latency from frame read to weights solved, dropped
frames, faces found) are measured as it runs (:class:`LiveStats`).
"""

from __future__ import annotations

import contextlib
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .live import LiveFrame, LiveSolver

LATENCY_WINDOW = 300  # frames the latency percentiles are taken over
# Lines of ``fpc live --stream`` on stdout, each followed by one JSON object: the rig's
# keys (once), a solved frame, the figures (every second), a note.
RIG_PREFIX = "FPC-LIVE-RIG "
FRAME_PREFIX = "FPC-LIVE "
STATS_PREFIX = "FPC-LIVE-STATS "
NOTE_PREFIX = "FPC-LIVE-NOTE "
RECORDED_PREFIX = "FPC-LIVE-RECORDED "  # a finished recording: path, frames, first, last, fps


# Above this share of dropped frames a live run says why. On two free cores bench_live
# drops none of 1,800; beside two background trainings (nice 19) it dropped 210, 12 %
# (docs/benchmarks.md, "Points that slide along their contour, and the jaw line").
BUSY_DROP_SHARE = 0.05
BUSY_MIN_FRAMES = 30  # frames read before the share means anything


def busy_hint(read: int, dropped: int) -> str:
    """``": 12 % of frames dropped, the CPU is too busy for the camera's rate (close other
    programs)"`` when more than :data:`BUSY_DROP_SHARE` of at least
    :data:`BUSY_MIN_FRAMES` frames ``read`` were ``dropped``, else ``""``."""
    if read < BUSY_MIN_FRAMES or dropped <= BUSY_DROP_SHARE * read:
        return ""
    share = 100.0 * dropped / read
    return (
        f": {share:.0f} % of frames dropped, the CPU is too busy for the camera's rate "
        "(close other programs)"
    )


def percentile_ms(seconds, q: float) -> float:
    """The ``q``-th percentile (0-100) of latencies given in seconds, in milliseconds
    (0 when there are none)."""
    return float(np.percentile(list(seconds), q) * 1000.0) if len(seconds) else 0.0


@dataclass
class LiveStats:
    """What a live run measured: frames ``read`` from the source, ``solved``, ``dropped``
    (read but never solved, the solve being busy), ``faces`` (solved frames with a face),
    ``seconds`` of running, and the latency (s, frame read to weights solved) of the
    last :data:`LATENCY_WINDOW` frames."""

    read: int = 0
    solved: int = 0
    dropped: int = 0
    faces: int = 0
    seconds: float = 0.0
    latencies: deque = field(default_factory=lambda: deque(maxlen=LATENCY_WINDOW))

    @property
    def fps(self) -> float:
        """Solved frames a second."""
        return self.solved / self.seconds if self.seconds > 0 else 0.0

    def latency_ms(self, q: float) -> float:
        """The ``q``-th percentile (0-100) of the recent latencies, milliseconds."""
        return percentile_ms(self.latencies, q)

    def line(self) -> str:
        """One line for a console: rate, latency, drops and faces."""
        return (
            f"{self.fps:.1f} fps, latency {self.latency_ms(50):.0f} ms median / "
            f"{self.latency_ms(95):.0f} ms p95, {self.dropped} of {self.read} frames dropped, "
            f"face in {self.faces} of {self.solved}{busy_hint(self.read, self.dropped)}"
        )

    def as_dict(self) -> dict:
        """The figures as JSON-ready numbers."""
        return {
            "read": self.read,
            "solved": self.solved,
            "dropped": self.dropped,
            "faces": self.faces,
            "seconds": round(self.seconds, 3),
            "fps": round(self.fps, 2),
            "latency_ms_p50": round(self.latency_ms(50), 1),
            "latency_ms_p95": round(self.latency_ms(95), 1),
        }


def run_live(
    grabber,
    detector,
    solver: LiveSolver,
    on_frame: Callable[[LiveFrame, int], None],
    commands: Callable[[], list[str]] | None = None,
    seconds: float | None = None,
    on_stats: Callable[[LiveStats], None] | None = None,
    stats_every_s: float = 1.0,
    on_note: Callable[[str], None] | None = None,
    on_recorded: Callable[[str, int, int, int, float], None] | None = None,
) -> LiveStats:
    """Run until the source ends, ``seconds`` pass or a ``stop`` command comes.

    ``detector``: a :class:`core.take.face_mesh.FaceMeshDetector` (video mode);
    ``on_frame(frame, index)`` gets every solved frame and the source frame's index;
    ``commands()`` returns the commands that came in since its last call; ``on_stats``
    hears the figures every ``stats_every_s`` seconds and at the end; ``on_note`` hears
    what the commands did; ``on_recorded(path, frames, first, last, fps)`` each recording a
    ``record-stop`` finished (:func:`finish_recording`). Returns the final
    :class:`LiveStats`."""
    stats = LiveStats()
    started = last_stats = time.monotonic()
    note = on_note or (lambda _m: None)
    try:
        while True:
            for command in commands() if commands is not None else ():
                if command == "stop":
                    return stats
                _command(command, grabber, solver, note, on_recorded)
            if seconds is not None and time.monotonic() - started >= seconds:
                return stats
            frame = grabber.get(timeout=1.0)
            if frame is None:
                if grabber.ended:
                    if grabber.error:
                        note(f"error: {grabber.error}")
                    return stats
                continue
            face = detector.detect(frame.image)
            # the frame that ends a calibration takes a few frames' time: none is dropped
            slow = grabber.excusing() if solver.calibration_due else contextlib.nullcontext()
            with slow:
                solved = solver.step(None if face is None else face.points, frame.clock)
            solved.recorded = frame.recorded
            now = time.monotonic()
            stats.solved += 1
            stats.faces += int(solved.found)
            stats.latencies.append(now - frame.time)
            on_frame(solved, frame.index)
            stats.read, stats.dropped = grabber.read_count, grabber.dropped
            stats.seconds = now - started
            if on_stats is not None and now - last_stats >= stats_every_s:
                on_stats(stats)
                last_stats = now
    finally:
        stats.read, stats.dropped = grabber.read_count, grabber.dropped
        stats.seconds = time.monotonic() - started
        if on_stats is not None:
            on_stats(stats)


def _command(command: str, grabber, solver: LiveSolver, note, on_recorded) -> None:
    word, _, rest = command.strip().partition(" ")
    if word == "calibrate":
        solver.calibrate()
        note("calibrating: hold a neutral face for a second")
    elif word == "record" and rest:
        note(f"recording to {grabber.record(rest.strip())}")
    elif word == "record-stop":
        path = grabber.stop_recording()
        if path is None:
            note("no recording to stop")
            return
        finish_recording(grabber, path, note, on_recorded)
    elif word:
        note(f"unknown command {word!r} (calibrate, record PATH, record-stop, stop)")


def finish_recording(grabber, path, note, on_recorded) -> None:
    """A recording ``grabber`` closed at ``path``: ``note`` says so (with its rate, and a
    warning if a camera's rate changed during it), ``on_recorded(path, frames, first,
    last, fps)`` gets its frame count, its source frames ``first`` to ``last`` and the rate
    its video was written at (a camera's as measured)."""
    note(grabber.recording_note(path))
    if on_recorded is not None and grabber.record_span is not None:
        on_recorded(str(path), grabber.recorded, *grabber.record_span, grabber.record_fps)
