"""Progress reporting and cancellation for long jobs, shared by UI, CLI and workers."""

from __future__ import annotations

import signal
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field

ProgressCallback = Callable[[int, int, str], None]  # (done, total, message)


class Cancelled(Exception):
    """Raised inside a long job when the user asked it to stop."""


@dataclass
class Progress:
    """Counts work done and calls ``on_update(done, total, message)``.

    ``should_cancel()`` is polled by :meth:`step`; when it returns True the job raises
    :class:`Cancelled` after the current unit (finished units stay on disk, so the job
    can resume).
    """

    total: int
    on_update: Callable[[int, int, str], None] | None = None
    should_cancel: Callable[[], bool] | None = None
    done: int = 0
    started: float = field(default_factory=time.monotonic)

    def step(self, n: int = 1, message: str = "") -> None:
        """Mark ``n`` more units done, report, and raise Cancelled if asked to."""
        self.done += n
        if self.on_update is not None:
            self.on_update(self.done, self.total, message)
        self.check_cancel()

    def check_cancel(self) -> None:
        """Raise :class:`Cancelled` if the user asked the job to stop."""
        if self.should_cancel is not None and self.should_cancel():
            raise Cancelled()


@contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Turn SIGTERM (the UI's Cancel terminates the worker) into KeyboardInterrupt inside the
    block, so a job unwinds and saves what it has; a no-op off the main thread."""

    def handler(signum, frame):
        raise KeyboardInterrupt

    try:
        previous = signal.signal(signal.SIGTERM, handler)
    except ValueError:  # not the main thread
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextmanager
def cancel_on_signals() -> Iterator[Callable[[], bool]]:
    """Inside the block, Ctrl-C (SIGINT) and SIGTERM (the UI's Cancel) only *ask* the job to
    stop: the yielded ``should_cancel()`` turns True, and the job stops at its next safe
    point after saving its state. A no-op (never cancels) off the main thread."""
    asked = [False]

    def handler(signum, frame):
        asked[0] = True

    try:
        previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    except ValueError:  # not the main thread
        yield lambda: False
        return
    try:
        yield lambda: asked[0]
    finally:
        for sig, old in previous.items():
            signal.signal(sig, old)


def format_seconds(seconds: float | None) -> str:
    """``75`` -> ``"1:15"``; None -> ``"?"``."""
    if seconds is None:
        return "?"
    seconds = int(round(seconds))
    hours, rest = divmod(seconds, 3600)
    minutes, secs = divmod(rest, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}" if hours else f"{minutes}:{secs:02d}"


def eta_seconds(elapsed: float, done: int, total: int, start: int = 0) -> float | None:
    """Seconds left at this run's rate: ``elapsed`` seconds for ``done - start`` units
    (``start`` units were already done when the run began); None before the first unit."""
    work = done - start
    return elapsed / work * (total - done) if work > 0 else None


def console_progress(
    label: str, stream=None, start: int | None = None
) -> Callable[[int, int, str], None]:
    """A progress callback that prints ``label  done/total  pct  ETA`` lines.

    ``start`` is how many units were already done when this run began (e.g. images a
    resumed render finds on disk; None: the first update's ``done``): the ETA uses only
    this run's rate, i.e. the time since the callback was made over ``done - start``. On a
    terminal the line is rewritten in place; in logs one line per ~5 % is printed.
    """
    stream = stream or sys.stderr
    started = time.monotonic()
    last_pct = [-100.0]
    tty = hasattr(stream, "isatty") and stream.isatty()
    first = [start]

    def update(done: int, total: int, message: str) -> None:
        if first[0] is None:
            first[0] = done
        pct = 100.0 * done / max(total, 1)
        eta = eta_seconds(time.monotonic() - started, done, total, first[0])
        line = f"{label} {done}/{total} {pct:5.1f}% ETA {format_seconds(eta)}"
        if message:
            line += f"  {message}"
        if tty:
            stream.write("\r" + line.ljust(79))
            if done >= total:
                stream.write("\n")
        elif pct - last_pct[0] >= 5 or done >= total:
            stream.write(line + "\n")
            last_pct[0] = pct
        stream.flush()

    return update


PROGRESS_ENV = "FPC_PROGRESS_JSON"
PROGRESS_PREFIX = "FPC-PROGRESS "


def cli_progress(label: str, start: int | None = None) -> Callable[[int, int, str], None]:
    """Progress callback for CLI commands.

    Prints human lines (:func:`console_progress`), or, when the environment variable
    ``FPC_PROGRESS_JSON=1`` is set (the Blender job runner sets it), one machine-readable
    line per update: ``FPC-PROGRESS {"label":..., "done":..., "total":..., "message":...,
    "start":...}``. ``start``: units already done when this run began (a resume; None:
    the first update's ``done``), so rates and ETAs count only ``done - start``.
    """
    import json
    import os

    if os.environ.get(PROGRESS_ENV) != "1":
        return console_progress(label, start=start)

    first = [start]

    def update(done: int, total: int, message: str) -> None:
        if first[0] is None:
            first[0] = done
        payload = {
            "label": label,
            "done": done,
            "total": total,
            "message": message,
            "start": first[0],
        }
        sys.stdout.write(PROGRESS_PREFIX + json.dumps(payload) + "\n")
        sys.stdout.flush()

    return update
