"""Frames as they come: a camera, or a video file played at its own rate as if it were one.

A :class:`FrameGrabber` reads on a thread. The consumer (:meth:`FrameGrabber.get`) always
gets the newest frame; frames it had no time for are dropped and counted, so a slow
solve falls behind by frames, never by seconds. Every frame read can also be written to
a recording (:meth:`FrameGrabber.record`), which is kept up to the last frame when the
camera stops delivering (unplugged): it is written under a temporary name and renamed
when it is closed.
"""

from __future__ import annotations

import os
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from .video import video_exists

RECORD_FOURCC = "mp4v"  # OpenCV writes it without extra codecs; .mp4 and .avi both read back
FIRST_FRAME_TIMEOUT_S = 10.0


class LiveSourceError(RuntimeError):
    """A camera or video that cannot be read, with the fix in its message."""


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
    file played as a camera); ``drop``: keep only the newest unread frame (live), else
    every frame is handed over in order (a file processed as fast as it goes); ``camera``:
    a failed read is a camera that stopped (:attr:`error`), not the end of a file;
    ``record``: record from the first frame on (:meth:`record`).
    ``name`` names the source in messages. Use as a context manager, or :meth:`close`."""

    def __init__(
        self,
        capture,
        fps: float,
        name: str,
        paced: bool = False,
        drop: bool = True,
        camera: bool = False,
        record: str | Path | None = None,
    ) -> None:
        self.capture, self.fps, self.name, self.is_camera = capture, float(fps), name, camera
        self.paced, self.drop = paced, drop
        self.read_count = 0
        self.dropped = 0
        self.ended = False
        self.error = ""  # why the source stopped early, "" at a clean end
        self._frames: list[GrabbedFrame] = []
        self._cond = threading.Condition()
        self._closing = False
        self._writer = None
        self._record_path: Path | None = None
        self._record_tmp: Path | None = None
        self.recorded = 0
        self.record_span: tuple[int, int] | None = None  # first and last frame recorded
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
            raise LiveSourceError(
                f"camera {index}: no camera there, or another program is using it; close "
                "that program, or try another --camera number (0 is the first)"
            )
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
                    frame.recorded = self._write(image, frame.index)
                    if not self.drop:
                        while self._frames and not self._closing:
                            self._cond.wait(0.1)  # every frame handed over, in order
                    self.dropped += len(self._frames)
                    self._frames = [frame]
                    self._cond.notify_all()
        except cv2.error as exc:
            self.error = f"{self.name}: {exc}"
        finally:
            with self._cond:
                self.ended = True
                self._cond.notify_all()

    def get(self, timeout: float = FIRST_FRAME_TIMEOUT_S) -> GrabbedFrame | None:
        """The newest frame not yet taken, waiting up to ``timeout`` s; None at the end of
        the source (see :attr:`error`) or when nothing came in time."""
        with self._cond:
            if not self._cond.wait_for(lambda: self._frames or self.ended, timeout):
                return None
            if not self._frames:
                return None
            frame = self._frames.pop()
            self._cond.notify_all()
            return frame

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
            self.record_span = None
        return path

    def _write(self, image: np.ndarray, index: int) -> bool:
        """Add frame ``index`` to the recording, if one is on (called holding the lock);
        whether it was written."""
        tmp = self._record_tmp
        if tmp is None:
            return False
        if self._writer is None:
            h, w = image.shape[:2]
            fourcc = cv2.VideoWriter_fourcc(*RECORD_FOURCC)
            self._writer = cv2.VideoWriter(str(tmp), fourcc, self.fps, (w, h))
            if not self._writer.isOpened():
                self.error = f"{tmp}: cannot write the recording there"
                self._writer, self._record_tmp = None, None
                return False
            self.record_span = (index, index)
        self._writer.write(image)
        self.recorded += 1
        self.record_span = (self.record_span[0], index)
        return True

    def stop_recording(self) -> Path | None:
        """End the recording; returns its path (None when none was made). Its frames are
        :attr:`recorded`, from index ``record_span[0]`` to ``record_span[1]``."""
        with self._cond:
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
