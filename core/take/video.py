"""Frame-accurate, streaming access to a recorded take: a video file or an image sequence.

Frames come out as RGB ``uint8`` arrays of shape ``(H, W, 3)`` with their 0-based
index. Nothing keeps more than one frame in memory: :meth:`FrameSource.iter_frames`
decodes forward and skips unwanted frames with ``grab()`` (no colour conversion), which
is frame-accurate for every container, where ``CAP_PROP_POS_FRAMES`` seeking is not
(MPEG-PS, FLV and variable-GOP files land on key frames).

An image sequence is a folder of images (sorted by name, numbers compared as numbers)
or a ``printf`` pattern such as ``shots/frame_%04d.png``; its fps is given by the caller
(default 25). A path that names an existing file is that file, whatever its name holds
(``50%_speed.mpg`` is a video, not a pattern).

A container's frame count can be wrong: a truncated or damaged file decodes fewer
frames than it claims. :func:`short_read_note` words the difference, which preprocessing
records in the take.
"""

from __future__ import annotations

import hashlib
import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..common.optional import cv2

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".exr", ".webp")
DEFAULT_SEQUENCE_FPS = 25.0


def video_exists(path: str | Path) -> bool:
    """Whether ``path`` is a video file, or an image-sequence pattern (``%05d.png``) that
    OpenCV reads as one (no OpenCV needed: Blender's own Python asks too)."""
    path = Path(path)
    return path.is_file() or "%" in path.name


class VideoError(ValueError):
    """A take that cannot be read: missing, not a video, or without frames."""


@dataclass(frozen=True)
class VideoInfo:
    """What a take is: ``fps`` (frames per second), ``frame_count`` (as reported by the
    container; exact for image sequences), ``width`` and ``height`` in pixels."""

    path: str
    kind: str  # "video" or "images"
    fps: float
    frame_count: int
    width: int
    height: int


def _natural_key(name: str) -> list:
    return [int(part) if part.isdigit() else part.lower() for part in re.split(r"(\d+)", name)]


_PRINTF = re.compile(r"%%|%0?\d*d")


def frame_pattern(name: str) -> re.Pattern | None:
    """The regex of a ``printf`` frame pattern (``frame_%04d.png``: one ``%d``, ``%%`` a
    literal percent), its one group the frame number; None when ``name`` is no pattern."""
    parts, numbers, last = [], 0, 0
    for match in _PRINTF.finditer(name):
        parts.append(re.escape(name[last : match.start()]))
        if match.group() == "%%":
            parts.append("%")
        else:
            parts.append(r"(\d+)")
            numbers += 1
        last = match.end()
    parts.append(re.escape(name[last:]))
    return re.compile("^" + "".join(parts) + "$") if numbers == 1 else None


def _sequence_files(path: Path) -> list[Path] | None:
    """The files of an image sequence, or None if ``path`` names a single video file."""
    if path.is_dir():
        files = [p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES]
        return sorted(files, key=lambda p: _natural_key(p.name))
    if path.is_file():
        return [path] if path.suffix.lower() in IMAGE_SUFFIXES else None
    regex = frame_pattern(path.name)
    if regex is not None:
        folder = path.parent
        if not folder.is_dir():
            return []
        files = [p for p in folder.iterdir() if regex.match(p.name)]
        return sorted(files, key=lambda p: int(regex.match(p.name).group(1)))
    if path.suffix.lower() in IMAGE_SUFFIXES:
        return [path]
    return None


def fingerprint(path: str | Path) -> str:
    """What identifies a take's video without its path (a moved file keeps it): the size
    and SHA-1 of the first MiB of a file; the names and sizes of a sequence's images."""
    path = Path(path)
    h = hashlib.sha1()
    files = _sequence_files(path)
    if files is None:
        h.update(str(path.stat().st_size).encode())
        with open(path, "rb") as handle:
            h.update(handle.read(1 << 20))
    else:
        for file in files:
            h.update(f"{file.name}:{file.stat().st_size};".encode())
    return h.hexdigest()


_PS_PACK = b"\x00\x00\x01\xba"  # MPEG program stream: pack start code
_PS_END = 0xB9  # MPEG program end code
_PS_TAIL = 1 << 18  # bytes read from the end of a file to check its last packets


def mpeg_ps_cut_short(path: str | Path) -> bool | None:
    """Whether an MPEG program stream (.mpg/.vob) ends inside a packet: the last pack or
    PES packet declares more bytes than the file holds, which is what cutting the file
    at any byte leaves. None where ``path`` is not a program stream or its tail does not
    parse. An MPEG-PS container stores no frame count (OpenCV estimates one from the
    file's size), so a cut file cannot be told from a short one by counting frames."""
    try:
        with open(path, "rb") as handle:
            if handle.read(4) != _PS_PACK:
                return None
            size = handle.seek(0, 2)
            handle.seek(max(size - _PS_TAIL, 0))
            tail = handle.read()
    except OSError:
        return None
    pos = tail.rfind(_PS_PACK)  # start codes of the system layer never occur in payloads
    if pos < 0:
        return None
    n = len(tail)
    while pos < n:
        if tail[pos : pos + 4] == b"\x00\x00\x01" + bytes([_PS_END]):
            return False
        if n - pos < 6:
            return True  # a packet header cut off
        if tail[pos : pos + 3] != b"\x00\x00\x01":
            return None  # lost sync: not a stream this check understands
        code = tail[pos + 3]
        if code == 0xBA:
            if tail[pos + 4] & 0xC0 == 0x40:  # MPEG-2 pack header, then its stuffing
                if n - pos < 14:
                    return True
                length = 14 + (tail[pos + 13] & 0x07)
            elif tail[pos + 4] & 0xF0 == 0x20:  # MPEG-1 pack header
                length = 12
            else:
                return None
        elif code >= 0xBB:  # system header or a PES packet: 16-bit length after the code
            length = 6 + int.from_bytes(tail[pos + 4 : pos + 6], "big")
        else:
            return None
        pos += length
    return pos > n


def short_read_note(info: VideoInfo, frames_read: int) -> str | None:
    """A note when a video decoded to fewer frames than its container claims, or ends
    inside an MPEG packet (truncated or damaged), else None."""
    if info.kind != "video":
        return None
    if frames_read < info.frame_count:
        return (
            f"{info.path}: the container claims {info.frame_count} frames but only "
            f"{frames_read} could be read (the file is truncated or damaged after frame "
            f"{frames_read - 1}); the take has the frames read. Re-export or re-encode the "
            "video for the whole take"
        )
    if mpeg_ps_cut_short(info.path):
        return (
            f"{info.path}: the file ends inside an MPEG packet (it was cut short, e.g. an "
            f"interrupted copy or download); the take has the {frames_read} frames read. "
            "Copy or export the video again for the whole take"
        )
    return None


class FrameSource:
    """An open take. Use :func:`open_video`; close with :meth:`close` or ``with``."""

    def __init__(self, path: str | Path, fps: float | None = None) -> None:
        self.path = Path(path)
        self._files = _sequence_files(self.path)
        if self._files is not None:
            if not self._files:
                raise VideoError(
                    f"{self.path}: no images found for this image sequence; give a folder of "
                    f"{'/'.join(s[1:] for s in IMAGE_SUFFIXES[:3])} files or a pattern like frame_%04d.png"
                )
            first = self._read_image(0)
            self.info = VideoInfo(
                str(self.path),
                "images",
                float(fps or DEFAULT_SEQUENCE_FPS),
                len(self._files),
                first.shape[1],
                first.shape[0],
            )
            return
        if not self.path.is_file():
            raise VideoError(f"{self.path}: file not found; check the video path")
        capture = self._open_capture()
        ok, frame = capture.read()
        if not ok or frame is None:
            capture.release()
            raise VideoError(
                f"{self.path}: the video has no readable frames (empty, truncated or an "
                "unsupported codec); re-encode it, e.g. ffmpeg -i IN -c:v libx264 OUT.mp4"
            )
        reported_fps = capture.get(cv2.CAP_PROP_FPS)
        count = int(capture.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        capture.release()
        if fps is None:
            fps = reported_fps if reported_fps and 0 < reported_fps < 1000 else DEFAULT_SEQUENCE_FPS
        self.info = VideoInfo(
            str(self.path), "video", float(fps), max(count, 1), frame.shape[1], frame.shape[0]
        )

    def _open_capture(self) -> cv2.VideoCapture:
        capture = cv2.VideoCapture(str(self.path))
        if not capture.isOpened():
            capture.release()
            raise VideoError(
                f"{self.path}: OpenCV cannot open this file as a video; check that it is a "
                "video (mp4, mov, avi, mkv, mpg, flv...) or give a folder of images"
            )
        return capture

    def _read_image(self, index: int) -> np.ndarray:
        file = self._files[index]
        try:
            image = cv2.imread(str(file), cv2.IMREAD_COLOR)
        except cv2.error:
            image = None
        if image is None:
            raise VideoError(
                f"{file}: cannot read this image (frame {index} of {len(self._files)} in the "
                "sequence; damaged or not an image); replace or remove it and re-run"
            )
        if hasattr(self, "info") and image.shape[:2] != (self.info.height, self.info.width):
            raise VideoError(
                f"{file}: {image.shape[1]}x{image.shape[0]} px, but the sequence's first image "
                f"is {self.info.width}x{self.info.height}; give frames of one size"
            )
        return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)

    def iter_frames(
        self, indices: Iterable[int] | None = None, start: int = 0, step: int = 1
    ) -> Iterator[tuple[int, np.ndarray]]:
        """Yield ``(index, rgb (H, W, 3) uint8)`` in increasing index order.

        ``indices`` (sorted or not; duplicates dropped) selects frames; otherwise every
        ``step``-th frame from ``start``. Frames past the end are silently absent.
        """
        wanted: list[int] | None = None
        if indices is not None:
            wanted = sorted({int(i) for i in indices if int(i) >= 0})
            if not wanted:
                return
        if self._files is not None:
            chosen = wanted if wanted is not None else range(start, len(self._files), max(step, 1))
            for index in chosen:
                if index < len(self._files):
                    yield index, self._read_image(index)
            return
        wanted_set = set(wanted) if wanted is not None else None
        last = wanted[-1] if wanted is not None else None
        capture = self._open_capture()
        try:
            index = 0
            while last is None or index <= last:
                if wanted_set is not None:
                    take = index in wanted_set
                else:
                    take = index >= start and (index - start) % max(step, 1) == 0
                if take:
                    ok, frame = capture.read()
                    if not ok or frame is None:
                        return
                    yield index, cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
                elif not capture.grab():
                    return
                index += 1
        finally:
            capture.release()

    def scan(self, step: int = 1, skip_before: int = 0) -> Iterator[tuple[int, np.ndarray | None]]:
        """Yield ``(index, rgb or None)`` for *every* frame to the end: the frame itself
        for multiples of ``step`` at or after ``skip_before``, None (only grabbed, not
        decoded to RGB) for the others. Lets a caller count frames exactly while
        sampling."""
        step = max(int(step), 1)
        if self._files is not None:
            for index in range(len(self._files)):
                keep = index >= skip_before and index % step == 0
                yield index, self._read_image(index) if keep else None
            return
        capture = self._open_capture()
        try:
            index = 0
            while True:
                if index >= skip_before and index % step == 0:
                    ok, frame = capture.read()
                    if not ok or frame is None:
                        return
                    yield index, cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)
                else:
                    if not capture.grab():
                        return
                    yield index, None
                index += 1
        finally:
            capture.release()

    def count_frames(self) -> int:
        """The exact number of frames, by decoding the whole video (cheap for sequences)."""
        if self._files is not None:
            return len(self._files)
        capture = self._open_capture()
        try:
            count = 0
            while capture.grab():
                count += 1
            return count
        finally:
            capture.release()

    def read(self, index: int) -> np.ndarray:
        """One frame by index, RGB ``(H, W, 3)`` uint8 (decodes from the start for videos)."""
        for _, frame in self.iter_frames([index]):
            return frame
        raise VideoError(f"{self.path}: frame {index} is past the end of the take")

    def close(self) -> None:
        """Nothing stays open between calls; kept for ``with`` symmetry."""

    def __enter__(self) -> FrameSource:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def open_video(path: str | Path, fps: float | None = None) -> FrameSource:
    """Open a video file, an image folder or a ``%d`` pattern; raises :class:`VideoError`."""
    return FrameSource(path, fps)


class RandomAccessReader:
    """Interactive frame access for previews: keeps one decoder open, reads forward
    for small steps (frame-accurate) and seeks for big jumps (``CAP_PROP_POS_FRAMES``:
    exact for mp4/mov, may land near the frame for MPEG-PS/FLV). Not for model input."""

    FORWARD_LIMIT = 90  # frames decoded forward before seeking is preferred

    def __init__(self, source: FrameSource) -> None:
        self.source = source
        self._capture: cv2.VideoCapture | None = None
        self._next = 0

    def read(self, index: int) -> np.ndarray:
        """RGB ``(H, W, 3)`` uint8 of frame ``index``; VideoError past the end."""
        if self.source._files is not None:
            if not 0 <= index < len(self.source._files):
                raise VideoError(f"{self.source.path}: frame {index} is past the end of the take")
            return self.source._read_image(index)
        if self._capture is None or index < self._next or index - self._next > self.FORWARD_LIMIT:
            if self._capture is None:
                self._capture = self.source._open_capture()
            self._capture.set(cv2.CAP_PROP_POS_FRAMES, float(index))
            self._next = index
        while self._next < index:
            if not self._capture.grab():
                break
            self._next += 1
        ok, frame = self._capture.read()
        if not ok or frame is None:
            raise VideoError(f"{self.source.path}: frame {index} is past the end of the take")
        self._next = index + 1
        return cv2.cvtColor(frame, cv2.COLOR_BGR2RGB)

    def close(self) -> None:
        """Release the decoder."""
        if self._capture is not None:
            self._capture.release()
            self._capture = None
