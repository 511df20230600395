"""Frames as they come: a camera, or a video file played at its own rate as if it were one.

A :class:`FrameGrabber` reads on a thread. The consumer (:meth:`FrameGrabber.get`) gets
the frames in order while they are fresh, and the newest once they are not: frames that
waited longer than :data:`MAX_WAIT_S` are dropped and counted, so one slow solve costs no
frame, and a slow machine falls behind by frames, never by seconds. Every frame read can
also be written to a recording (:meth:`FrameGrabber.record`), which is kept up to the
last frame when the camera stops delivering (unplugged): it is written under a temporary
name and renamed when it is closed.

A camera's recording is written at the rate the camera delivers, measured over a second
of frames (:func:`measured_rate`), not the rate its driver claims: a webcam in dim
light may claim 30 fps and deliver 15, and a video marked 30 would then play twice as
fast as the performance.
"""

from __future__ import annotations

import contextlib
import math
import os
import sys
import threading
import time
from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..common.frame_rate import RATE_TOLERANCE, RATE_WINDOW_S, measured_rate
from .video import video_exists

RECORD_FOURCC = "mp4v"  # OpenCV writes it without extra codecs; .mp4 and .avi both read back
FIRST_FRAME_TIMEOUT_S = 10.0
# A live frame is handed over while it has waited at most this long (a frame and a half
# at 30 fps), else dropped for a newer one: one slow solve (the face tracker re-detecting,
# a garbage collection) then costs no frame, at most this much latency for a frame or two.
MAX_WAIT_S = 0.05
# Above this many pixels a camera is asked for MJPG: uncompressed YUYV over USB 2 gives
# most webcams 5-10 fps at 1280 x 720, MJPG their full rate.
MJPG_ABOVE_PIXELS = 640 * 480


class LiveSourceError(RuntimeError):
    """A camera or video that cannot be read, with the fix in its message."""


def camera_unavailable_message(
    index: int, platform: str = sys.platform, device: Path | None = None
) -> str:
    """Why camera ``index`` may not open, and the fix, for ``platform``: on Linux its
    device file (``device``, default ``/dev/video<index>``) tells a missing camera from
    one this user may not open."""
    text = f"camera {index}: "
    if platform.startswith("linux"):
        device = device or Path(f"/dev/video{index}")
        if device.exists() and not os.access(device, os.R_OK | os.W_OK):
            return text + (
                f"{device} is there but this user may not open it; add yourself to its "
                f"group ('sudo usermod -aG video $USER', then log in again)"
            )
        if not device.exists():
            return text + (
                f"no camera there ({device} does not exist); plug it in, or try another "
                "--camera number (0 is the first)"
            )
    text += (
        "no camera there, or another program is using it; close that program, or try "
        "another --camera number (0 is the first)"
    )
    if platform == "darwin":
        text += (
            "; on macOS, allow the camera for Blender (or your terminal) in System "
            "Settings > Privacy & Security > Camera"
        )
    elif platform.startswith("win"):
        text += "; on Windows, allow desktop apps to use the camera in Settings > Privacy"
    return text


def check_camera(index: int) -> None:
    """Raise :class:`LiveSourceError` (the fix in its message) unless camera ``index``
    opens: asked before a long preparation, so a missing camera is said at once."""
    capture = cv2.VideoCapture(int(index))
    try:
        if not capture.isOpened():
            raise LiveSourceError(camera_unavailable_message(int(index)))
    finally:
        capture.release()


@dataclass
class GrabbedFrame:
    """One frame: ``index`` (0-based, counting every frame read), ``time`` (s,
    ``time.monotonic()`` when it was read), ``image`` ``(H, W, 3)`` uint8 BGR and
    ``clock`` (s, the performance's own time: ``time`` live, ``index / fps`` for a file
    read as fast as it goes); ``recorded``: the frame went into the recording."""

    index: int
    time: float
    image: np.ndarray
    clock: float
    recorded: bool = False  # written to the recording


class FrameGrabber:
    """Frames of ``capture`` (an opened ``cv2.VideoCapture``) read on a thread.

    ``fps``: the source's frame rate; ``paced``: wait ``1 / fps`` between frames (a video
    file played as a camera); ``drop``: drop unread frames older than ``max_wait_s`` (live;
    the newest is always kept), else every frame is handed over in order (a file processed
    as fast as it goes); ``camera``: a failed read is a camera that stopped
    (:attr:`error`), not the end of a file; ``record``: record from the first frame on
    (:meth:`record`).
    ``name`` names the source in messages. Use as a context manager, or :meth:`close`.
    A camera's recording is written at its measured rate (:attr:`record_fps`): from the
    second of frames before the recording began, or, without one, from its own first
    second, held in memory until then."""

    def __init__(
        self,
        capture,
        fps: float,
        name: str,
        paced: bool = False,
        drop: bool = True,
        camera: bool = False,
        record: str | Path | None = None,
        max_wait_s: float = MAX_WAIT_S,
    ) -> None:
        self.capture, self.fps, self.name, self.is_camera = capture, float(fps), name, camera
        self.paced, self.drop, self.max_wait_s = paced, drop, float(max_wait_s)
        self.read_count = 0
        self.dropped = 0
        self.ended = False
        self.error = ""  # why the source stopped early, "" at a clean end
        self._frames: list[GrabbedFrame] = []
        self._excused = (math.inf, math.inf)  # frames read in this span are never stale
        self._cond = threading.Condition()
        self._closing = False
        self._writer = None
        self._record_path: Path | None = None
        self._record_tmp: Path | None = None
        self.recorded = 0
        self.record_span: tuple[int, int] | None = None  # first and last frame recorded
        self.record_fps = self.fps  # the recording's rate (a camera's: measured)
        self.record_times: tuple[float, float] | None = None  # its first and last read
        self._read_times: deque[float] = deque()  # the last RATE_WINDOW_S of reads
        self._reads: tuple[float, float] | None = None  # the first and last read
        self._held: list[np.ndarray] = []  # a camera's first frames, until its rate is known
        if record is not None:  # from the first frame on
            self.record(record)
        self._thread = threading.Thread(target=self._run, daemon=True, name=f"fpc-grab-{name}")
        self._thread.start()

    # -------------------------------------------------------------- opening

    @classmethod
    def camera(
        cls, index: int, width: int = 640, height: int = 480, record: str | Path | None = None
    ) -> FrameGrabber:
        """Camera number ``index`` at ``width`` x ``height`` (the driver may pick the
        nearest size it has), recorded to ``record`` from the first frame."""
        capture = cv2.VideoCapture(int(index))
        if not capture.isOpened():
            capture.release()
            raise LiveSourceError(camera_unavailable_message(int(index)))
        if int(width) * int(height) > MJPG_ABOVE_PIXELS:
            capture.set(cv2.CAP_PROP_FOURCC, cv2.VideoWriter_fourcc(*"MJPG"))
        capture.set(cv2.CAP_PROP_FRAME_WIDTH, int(width))
        capture.set(cv2.CAP_PROP_FRAME_HEIGHT, int(height))
        fps = capture.get(cv2.CAP_PROP_FPS)
        fps = fps if 1.0 <= fps <= 240.0 else 30.0
        return cls(capture, fps, f"camera {index}", camera=True, record=record)

    @classmethod
    def video(
        cls, path: str | Path, realtime: bool = True, record: str | Path | None = None
    ) -> FrameGrabber:
        """The video file ``path``: at its own frame rate, dropping what the consumer
        misses (``realtime``), or every frame as fast as the consumer takes them; recorded
        to ``record`` from the first frame."""
        path = Path(path)
        if not video_exists(path):
            raise LiveSourceError(f"{path}: video not found")
        capture = cv2.VideoCapture(str(path))
        if not capture.isOpened():
            capture.release()
            raise LiveSourceError(f"{path}: OpenCV cannot read this video; convert it to .mp4")
        fps = capture.get(cv2.CAP_PROP_FPS)
        fps = fps if 1.0 <= fps <= 240.0 else 25.0
        return cls(capture, fps, str(path), paced=realtime, drop=realtime, record=record)

    # -------------------------------------------------------------- reading

    def _run(self) -> None:
        started = time.monotonic()
        try:
            while not self._closing:
                ok, image = self.capture.read()
                if not ok or image is None:
                    if not self.is_camera:
                        break  # the file's end
                    self.error = f"{self.name} stopped delivering frames (unplugged?)"
                    break
                if self.paced:  # a file as a camera: frame i is there at i / fps
                    wait = started + self.read_count / self.fps - time.monotonic()
                    if wait > 0:
                        time.sleep(wait)
                now = time.monotonic()
                clock = (
                    now if self.paced or self.is_camera else started + self.read_count / self.fps
                )
                frame = GrabbedFrame(self.read_count, now, image, clock)
                self.read_count += 1
                with self._cond:
                    self._read_times.append(now)
                    self._reads = (self._reads or (now, now))[0], now
                    while now - self._read_times[0] > RATE_WINDOW_S:
                        self._read_times.popleft()
                    frame.recorded = self._write(image, frame.index, now)
                    if not self.drop:
                        while self._frames and not self._closing:
                            self._cond.wait(0.1)  # every frame handed over, in order
                    self._frames.append(frame)
                    self._drop_stale(now)
                    self._cond.notify_all()
        except cv2.error as exc:
            self.error = f"{self.name}: {exc}"
        finally:
            with self._cond:
                self.ended = True
                self._cond.notify_all()

    def get(self, timeout: float = FIRST_FRAME_TIMEOUT_S) -> GrabbedFrame | None:
        """The oldest frame not yet taken that is still fresh (the newest when all waited
        longer than ``max_wait_s``), waiting up to ``timeout`` s for one; None at the end
        of the source (see :attr:`error`) or when nothing came in time."""
        with self._cond:
            if not self._cond.wait_for(lambda: self._frames or self.ended, timeout):
                return None
            if not self._frames:
                return None
            if self.drop:
                self._drop_stale(time.monotonic())
            frame = self._frames.pop(0)
            self._cond.notify_all()
            return frame

    def _drop_stale(self, now: float) -> None:
        """Drop the waiting frames read more than ``max_wait_s`` before ``now``, all but
        the newest (called holding the lock)."""
        first, last = self._excused
        stale = 0
        while stale < len(self._frames) - 1:
            read = self._frames[stale].time
            if now - read <= self.max_wait_s or first <= read <= last:
                break
            stale += 1
        if stale:
            self.dropped += stale
            del self._frames[:stale]

    @contextlib.contextmanager
    def excusing(self) -> Iterator[None]:
        """Frames read while this block runs (a solve known to be slow, such as the one
        that ends a calibration), and for as long again while the consumer catches up on
        them, are not dropped as stale: they are handed over in order, a little late."""
        start = time.monotonic()
        with self._cond:
            self._excused = (start, math.inf)
        try:
            yield
        finally:
            end = time.monotonic()
            with self._cond:
                self._excused = (start, end + (end - start))

    # -------------------------------------------------------------- recording

    def record(self, path: str | Path) -> Path:
        """Write every frame read from now on to the video ``path`` (kept as
        ``<path>.partial<suffix>`` until :meth:`stop_recording` or :meth:`close`)."""
        self.stop_recording()
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(f"{path.stem}.partial{path.suffix or '.mp4'}")
        with self._cond:
            self._record_path, self._record_tmp, self.recorded = path, tmp, 0
            self.record_span = self.record_times = None
            self.record_fps = self.fps
        return path

    def _write(self, image: np.ndarray, index: int, now: float) -> bool:
        """Add frame ``index`` (read at ``now``) to the recording, if one is on (called
        holding the lock); whether it is in it. A camera's first frames are held until
        its rate is known (:meth:`_open_writer`)."""
        if self._record_tmp is None:
            return False
        if self.record_span is None:
            self.record_span, self.record_times = (index, index), (now, now)
            before = self._read_times  # this frame is its last
            span = before[-1] - before[0]
            if not self.is_camera:
                self._open_writer(image.shape[:2], self.fps)
            elif span >= RATE_WINDOW_S * 0.9:  # a second of frames before: the rate at once
                self._open_writer(image.shape[:2], measured_rate(len(before), span, self.fps))
            if self._record_tmp is None:
                return False
        self.record_span, self.record_times = (
            (self.record_span[0], index),
            (self.record_times[0], now),
        )
        self.recorded += 1
        if self._writer is None:
            self._held.append(image)
            if now - self.record_times[0] >= RATE_WINDOW_S:
                self._open_writer(image.shape[:2], self._held_rate())
            return self._record_tmp is not None
        self._writer.write(image)
        return True

    def _held_rate(self) -> float:
        """The rate of the held frames: their count over the time they took."""
        first, last = self.record_times
        return measured_rate(len(self._held), last - first, self.fps)

    def _open_writer(self, shape: tuple[int, int], fps: float) -> None:
        """Open the recording's video at ``fps`` and write the held frames into it; on
        failure the recording ends (:attr:`error` says where)."""
        h, w = shape
        tmp = self._record_tmp
        fourcc = cv2.VideoWriter_fourcc(*RECORD_FOURCC)
        writer = cv2.VideoWriter(str(tmp), fourcc, float(fps), (w, h))
        if not writer.isOpened():
            self.error = f"{tmp}: cannot write the recording there"
            self._record_tmp, self._held = None, []
            return
        self._writer, self.record_fps = writer, float(fps)
        for held in self._held:
            writer.write(held)
        self._held = []

    def delivered_fps(self) -> float | None:
        """Frames per second the recording's frames came at (first read to last), None
        before two frames were recorded."""
        if self.record_times is None or self.recorded < 2:
            return None
        first, last = self.record_times
        return (self.recorded - 1) / (last - first) if last > first else None

    def measured_fps(self) -> float:
        """The source's rate over every frame read so far: a camera's as measured
        (:func:`measured_rate`), a file's own."""
        if not self.is_camera or self._reads is None:
            return self.fps
        return measured_rate(self.read_count, self._reads[1] - self._reads[0], self.fps)

    def recording_note(self, path: str | Path) -> str:
        """``recorded N frames to PATH at R fps``, and a warning when a camera's rate
        changed during the recording by more than twice :data:`RATE_TOLERANCE` (its
        video then runs faster or slower than the performance)."""
        text = f"recorded {self.recorded} frames to {path} at {self.record_fps:.4g} fps"
        delivered = self.delivered_fps()
        if (
            self.is_camera
            and delivered is not None
            and self.record_times[1] - self.record_times[0] >= RATE_WINDOW_S
            and abs(delivered / self.record_fps - 1.0) > 2 * RATE_TOLERANCE
        ):
            text += (
                f"; warning: {self.name} delivered {delivered:.1f} fps over the recording, "
                f"so the video runs {self.record_fps / delivered:.2f}x as fast as the "
                "performance (the camera lowers its rate in dim light: light the face, or "
                "ask for a smaller size)"
            )
        return text

    def stop_recording(self) -> Path | None:
        """End the recording; returns its path (None when none was made). Its frames are
        :attr:`recorded`, from index ``record_span[0]`` to ``record_span[1]``."""
        with self._cond:
            if self._writer is None and self._held:  # under a second: the rate it had
                self._open_writer(self._held[0].shape[:2], self._held_rate())
            writer, tmp, path = self._writer, self._record_tmp, self._record_path
            self._writer = self._record_tmp = self._record_path = None
        if writer is not None:
            writer.release()
        if tmp is not None and tmp.is_file() and path is not None:
            os.replace(tmp, path)
            return path
        return None

    def close(self) -> Path | None:
        """Stop reading, release the source; returns the finished recording, if any."""
        self._closing = True
        with self._cond:
            self._cond.notify_all()
        self._thread.join(timeout=5.0)
        self.capture.release()
        return self.stop_recording()

    def __enter__(self) -> FrameGrabber:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
