"""Per-frame arrays too long to hold in memory, read and written a block of frames at a time.

A :class:`FrameArray` is an array ``(T, ...)`` given by its blocks along the first axis, in
order. :func:`core.common.integrity.digest` hashes one exactly as it hashes the whole
array, and :func:`core.common.fileio.save_npz` writes one into an npz member without
holding it, so a take's face mesh (5.7 kB a frame: 2 GB for an hour at 60 fps) goes from
the detector to the solve through a fixed amount of memory.

- :class:`InMemoryFrames`: an ndarray seen as blocks (views, no copies);
- :class:`NpzFrames`: one member of an npz on disk, read sequentially (stored or
  deflated), checked against the file's ``(size, mtime)`` before every pass;
- :class:`RawFrames`: a headerless file of C-order frames (a detector's spool);
- :class:`MappedFrames`: another frame array with a function applied to each block;
- :class:`JsonRows`: a table of per-frame numbers that a JSON file holds as a list of
  lists, written and hashed a block of rows at a time.
"""

from __future__ import annotations

import os
import zipfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import numpy as np

BLOCK_FRAMES = 512  # frames a block; 2.9 MB of float32 face mesh


def _frame_bytes(frame_shape: Sequence[int], dtype: np.dtype) -> int:
    return int(np.prod(frame_shape, dtype=np.int64)) * dtype.itemsize


def _read_frames(handle, count: int, dtype: np.dtype, frame_shape: tuple, what: str):
    """``count`` frames read from ``handle`` where it stands (read-only); ValueError naming
    ``what`` when the file ends first."""
    size = count * _frame_bytes(frame_shape, dtype)
    data = handle.read(size)
    if len(data) != size:
        raise ValueError(f"{what} ends before the frames it should hold")
    return np.frombuffer(data, dtype).reshape(count, *frame_shape)


class FrameArray:
    """An array ``(T, *frame_shape)`` of ``dtype`` read as blocks along its first axis."""

    def __init__(self, dtype, shape: Sequence[int]) -> None:
        self.dtype = np.dtype(dtype)
        self.shape = tuple(int(s) for s in shape)

    @property
    def ndim(self) -> int:
        return len(self.shape)

    @property
    def nbytes(self) -> int:
        return len(self) * _frame_bytes(self.shape[1:], self.dtype)

    def __len__(self) -> int:
        return self.shape[0]

    def _blocks(self, size: int) -> Iterator[np.ndarray]:
        raise NotImplementedError

    def blocks(self, size: int | None = None) -> Iterator[tuple[int, np.ndarray]]:
        """``(start, block)`` pairs covering the frames in order; each block ``(n, ...)``
        with ``n <= size`` (default :data:`BLOCK_FRAMES`) is C-contiguous, of ``dtype``
        and valid until the next one."""
        start = 0
        for block in self._blocks(max(int(size or BLOCK_FRAMES), 1)):
            yield start, block
            start += len(block)
        if start != len(self):
            raise ValueError(f"{self}: gave {start} frames, not {len(self)}")

    def frames(self, indices: Sequence[int] | np.ndarray) -> np.ndarray:
        """A copy of the frames ``indices`` (in the order given), read in one pass that
        stops after the last of them."""
        indices = np.asarray(indices, np.int64).reshape(-1)
        out = np.empty((len(indices), *self.shape[1:]), self.dtype)
        if not len(indices):
            return out
        if indices.min() < 0 or indices.max() >= len(self):
            raise IndexError(f"frame indices outside 0..{len(self) - 1}")
        order = np.argsort(indices, kind="stable")
        sorted_indices = indices[order]
        for start, block in self.blocks():
            a, b = np.searchsorted(sorted_indices, [start, start + len(block)])
            if a < b:
                out[order[a:b]] = block[sorted_indices[a:b] - start]
            if b == len(sorted_indices):  # the rest of the frames is not read
                break
        return out

    def read(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """A copy of frames ``start:stop`` (all by default)."""
        stop = len(self) if stop is None else min(int(stop), len(self))
        return self.frames(np.arange(int(start), stop))

    def any_finite(self) -> bool:
        """Whether any value is finite (stops at the first block that has one)."""
        return any(np.isfinite(block).any() for _, block in self.blocks())


class InMemoryFrames(FrameArray):
    """An ndarray as a :class:`FrameArray` (blocks are views of it)."""

    def __init__(self, array: np.ndarray) -> None:
        self.array = np.ascontiguousarray(array)
        super().__init__(self.array.dtype, self.array.shape)

    def _blocks(self, size: int) -> Iterator[np.ndarray]:
        for a in range(0, len(self.array), size):
            yield self.array[a : a + size]

    def frames(self, indices) -> np.ndarray:
        return self.array[np.asarray(indices, np.int64).reshape(-1)]

    def __repr__(self) -> str:
        return f"InMemoryFrames({self.dtype}{self.shape})"


def as_frames(value) -> FrameArray:
    """``value`` itself when it is a :class:`FrameArray`, else an ndarray's blocks."""
    return value if isinstance(value, FrameArray) else InMemoryFrames(np.asarray(value))


class FileChangedError(OSError):
    """The file a :class:`NpzFrames` reads changed since it was opened."""


def _stamp(path: Path) -> tuple[int, int]:
    st = path.stat()
    return st.st_size, st.st_mtime_ns


class NpzFrames(FrameArray):
    """Member ``name`` of the npz at ``path``, read a block at a time. ``stamp``: the file's
    ``(size, mtime_ns)`` when it was opened (default now); a pass over a file that has
    changed since raises :class:`FileChangedError`, so a take never mixes two runs."""

    def __init__(self, path: str | Path, name: str, stamp: tuple[int, int] | None = None) -> None:
        self.path, self.name = Path(path), name
        self.stamp = _stamp(self.path) if stamp is None else stamp
        with self._member() as (_, dtype, shape):
            super().__init__(dtype, shape)

    def _member(self):
        return _NpyMember(self.path, self.name, self.stamp)

    def _blocks(self, size: int) -> Iterator[np.ndarray]:
        what = f"{self.path}: {self.name}"
        with self._member() as (handle, _, _):
            for a in range(0, len(self), size):
                n = min(size, len(self) - a)
                yield _read_frames(handle, n, self.dtype, self.shape[1:], what)

    def __repr__(self) -> str:
        return f"NpzFrames({self.path}, {self.name!r})"


class _NpyMember:
    """``with`` it: ``(handle at the first frame, dtype, shape)`` of one .npy in a zip."""

    def __init__(self, path: Path, name: str, stamp: tuple[int, int]) -> None:
        self.path, self.name, self.stamp = path, name, stamp
        self._files: list = []

    def __enter__(self):
        if _stamp(self.path) != self.stamp:
            raise FileChangedError(f"{self.path}: changed since it was opened")
        raw = open(self.path, "rb")  # noqa: SIM115 (closed in __exit__)
        self._files.append(raw)
        archive = zipfile.ZipFile(raw)
        self._files.append(archive)
        handle = archive.open(self.name + ".npy")
        self._files.append(handle)
        version = np.lib.format.read_magic(handle)
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(handle)
        elif version == (2, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(handle)
        else:
            raise ValueError(f"{self.path}: {self.name} has npy version {version}")
        if fortran or dtype.hasobject or not shape:
            raise ValueError(f"{self.path}: {self.name} is not a C-order frame array")
        return handle, dtype, shape

    def __exit__(self, *exc) -> None:
        for f in reversed(self._files):
            f.close()
        self._files.clear()


class RawFrames(FrameArray):
    """The first ``count`` frames ``frame_shape`` of ``dtype`` of a headerless file."""

    def __init__(self, path: str | Path, dtype, frame_shape: Sequence[int], count: int) -> None:
        self.path = Path(path)
        super().__init__(dtype, (count, *frame_shape))

    def _blocks(self, size: int) -> Iterator[np.ndarray]:
        with open(self.path, "rb") as handle:
            for a in range(0, len(self), size):
                n = min(size, len(self) - a)
                yield _read_frames(handle, n, self.dtype, self.shape[1:], str(self.path))

    def frame(self, index: int) -> np.ndarray:
        """One frame, read where it lies (read-only)."""
        with open(self.path, "rb") as handle:
            handle.seek(int(index) * _frame_bytes(self.shape[1:], self.dtype))
            return _read_frames(handle, 1, self.dtype, self.shape[1:], str(self.path))[0]


class MappedFrames(FrameArray):
    """``function(start, block)`` of each block of ``source`` (same dtype and shape)."""

    def __init__(
        self, source: FrameArray, function: Callable[[int, np.ndarray], np.ndarray]
    ) -> None:
        super().__init__(source.dtype, source.shape)
        self.source, self.function = source, function

    def _blocks(self, size: int) -> Iterator[np.ndarray]:
        for start, block in self.source.blocks(size):
            yield np.ascontiguousarray(self.function(start, block), self.dtype)


class FrameSpool:
    """Frames appended one at a time to a headerless file, a block at a time, so a
    detector's output never piles up in memory. :meth:`sync` makes what was appended
    durable (for a resume file that counts the frames); :meth:`frames` reads it back."""

    def __init__(self, path: str | Path, dtype, frame_shape: Sequence[int], keep: int = 0) -> None:
        """Open ``path``, keeping its first ``keep`` frames (a resumed run's); raises
        ValueError when it holds fewer."""
        self.path = Path(path)
        self.dtype, self.frame_shape = np.dtype(dtype), tuple(frame_shape)
        self._frame_bytes = _frame_bytes(self.frame_shape, self.dtype)
        have = self.path.stat().st_size if keep and self.path.is_file() else 0
        if keep and have < keep * self._frame_bytes:
            raise ValueError(f"{self.path}: holds {have // self._frame_bytes} frames, not {keep}")
        self._file = open(self.path, "r+b" if keep else "wb")  # noqa: SIM115 (close())
        self._file.truncate(keep * self._frame_bytes)
        self._file.seek(keep * self._frame_bytes)
        self._block = np.empty((BLOCK_FRAMES, *self.frame_shape), self.dtype)
        self._pending = 0
        self.count = keep

    def __len__(self) -> int:
        return self.count

    def append(self, frame) -> None:
        self._block[self._pending] = frame
        self._pending += 1
        self.count += 1
        if self._pending == len(self._block):
            self._flush()

    def extend(self, frames: np.ndarray) -> None:
        for frame in frames:
            self.append(frame)

    def _flush(self) -> None:
        if self._pending:
            self._file.write(self._block[: self._pending].tobytes())
            self._pending = 0

    def sync(self) -> None:
        """Write the pending frames and flush them to disk."""
        self._flush()
        self._file.flush()
        os.fsync(self._file.fileno())

    def close(self) -> None:
        if not self._file.closed:
            self._flush()
            self._file.close()

    def frames(self) -> RawFrames:
        """What was appended, as a :class:`RawFrames` (pending frames written first)."""
        if not self._file.closed:
            self._flush()
            self._file.flush()
        return RawFrames(self.path, self.dtype, self.frame_shape, self.count)


class JsonRows:
    """A table ``(T, m)`` that :func:`core.common.fileio.write_json` writes as a list of T
    lists of numbers a block of rows at a time (an hour of weights as Python lists would
    take 1 GB), each rounded to ``decimals`` when given; :func:`core.common.integrity.digest`
    hashes it as that list of lists, so the file reads back with the same checksum."""

    def __init__(self, table: np.ndarray, decimals: int | None = None) -> None:
        self.table = np.asarray(table)
        if self.table.ndim != 2:
            raise ValueError(f"a JSON table must be (T, m), got {self.table.shape}")
        self.decimals = decimals

    def __len__(self) -> int:
        return len(self.table)

    def rows(self, size: int | None = None) -> Iterator[list]:
        """The rows as Python lists, converted ``size`` (default :data:`BLOCK_FRAMES`) at
        a time."""
        size = size or BLOCK_FRAMES
        for a in range(0, len(self.table), size):
            part = self.table[a : a + size]
            if self.decimals is not None:
                part = np.round(part, self.decimals)
            yield from part.tolist()
