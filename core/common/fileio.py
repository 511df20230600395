"""Atomic writes, versioned file headers and checksums shared by every on-disk format.

Every writer goes through a temporary file in the destination folder followed by
``os.replace``, so a crash or cancel never leaves a half-written file behind; the file
gets the permissions of a plain ``open()`` (``0o666`` less the umask), also when it
replaces an older one. Every versioned file carries a checksum of its content
(:mod:`.integrity`); a reader that finds a file damaged (unreadable, truncated, or
content that no longer matches its checksum) raises :class:`DamagedFileError` naming the
file and how to re-create it, never a different result.
"""

from __future__ import annotations

import io
import json
import os
import tempfile
import threading
import time
import uuid
import warnings
import zipfile
from collections.abc import Callable, Collection, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from . import integrity
from .frame_arrays import FrameArray, JsonRows, NpzFrames


class FormatError(ValueError):
    """A file of the wrong kind or of a version this FPC cannot read."""


class DamagedFileError(FormatError):
    """A file of FPC's that is unreadable, truncated or no longer matches its checksum."""

    def __init__(self, path: str | Path, reason: str, fix: str) -> None:
        super().__init__(f"{path}: damaged ({reason}); {fix}")
        self.path, self.reason, self.fix = Path(path), reason, fix


def damaged(path: str | Path, reason: str, fix: str) -> DamagedFileError:
    """The one error for a damaged file: ``<path>: damaged (<reason>); <fix>``."""
    return DamagedFileError(path, reason, fix)


def problem(exc: FormatError) -> str:
    """What is wrong with the file, without its path and the fix (for one-line notes)."""
    if isinstance(exc, DamagedFileError):
        return f"damaged ({exc.reason})"
    return str(exc).split(": ", 1)[-1].split("; ", 1)[0]


_UMASK_LOCK = threading.Lock()


def current_umask() -> int:
    """The process umask, read without changing it where the OS shows it (Linux), else
    by the set-and-restore round trip under a lock."""
    try:
        with open("/proc/self/status", encoding="ascii") as handle:
            for line in handle:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    with _UMASK_LOCK:
        mask = os.umask(0o077)
        os.umask(mask)
    return mask


def _give_default_mode(path: str | Path) -> None:
    """What ``open(path, "w")`` would give a new file: ``0o666 & ~umask``."""
    os.chmod(path, 0o666 & ~current_umask())


def atomic_write(path: str | Path, write: Callable[[io.BufferedWriter], None]) -> Path:
    """Call ``write(f)`` on a temp file next to ``path``, then rename it into place."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as handle:
            write(handle)
            handle.flush()
            os.fsync(handle.fileno())
        _give_default_mode(tmp)  # mkstemp makes 0600
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


@contextmanager
def atomic_output(path: str | Path) -> Iterator[Path]:
    """For writers that want a file name (Blender, OpenCV): yield a fresh temp path beside
    ``path`` with the same suffix (the writers pick the format by it), rename it into place
    when the block ends, remove it if the block raises."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # A name that does not exist yet: Blender would back up an existing file as .blend1.
    tmp = path.with_name(f".{path.stem}.{uuid.uuid4().hex[:8]}.tmp{path.suffix}")
    try:
        yield tmp
        _give_default_mode(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically."""
    return atomic_write(path, lambda f: f.write(data))


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write UTF-8 ``text`` to ``path`` atomically."""
    return atomic_write_bytes(path, text.encode("utf-8"))


def atomic_write_json(path: str | Path, data: Any) -> Path:
    """Write ``data`` as indented JSON atomically."""
    return atomic_write_text(path, json.dumps(data, indent=2) + "\n")


def atomic_save_npy(path: str | Path, array: np.ndarray) -> Path:
    """``np.save`` atomically (no pickled objects)."""
    return atomic_write(path, lambda f: np.save(f, np.asarray(array), allow_pickle=False))


def atomic_save_npz(path: str | Path, **arrays: np.ndarray) -> Path:
    """``np.savez_compressed`` atomically."""
    return atomic_write(path, lambda f: np.savez_compressed(f, **arrays))


DEFAULT_FIX = "delete it and re-create it with this FPC"


def check_header(
    data: dict, expected_format: str, supported_version: int, source: str, fix: str = DEFAULT_FIX
) -> None:
    """Refuse ``data`` unless it carries ``format == expected_format`` and a known version."""
    if not isinstance(data, dict) or data.get("format") != expected_format:
        found = data.get("format") if isinstance(data, dict) else type(data).__name__
        raise FormatError(f"{source}: not an FPC {expected_format} file (format is {found!r})")
    version = data.get("version")
    if version != supported_version:
        raise FormatError(
            f"{source}: {expected_format} version {version!r} is not supported; this FPC "
            f"reads version {supported_version}; {fix}"
        )


def check_content(
    data: dict,
    expected_format: str,
    supported_version: int,
    source: str,
    fix: str = DEFAULT_FIX,
    hand_written: bool = False,
) -> None:
    """Header and checksum of a loaded dict: a checksum mismatch is :class:`DamagedFileError`
    (tested first: a damaged header is damage, not a foreign file), then the header.
    ``hand_written``: a file without a checksum is accepted (one the user wrote)."""
    if isinstance(data, dict) and integrity.CHECKSUM_KEY in data:
        if not integrity.checksum_matches(data):
            raise damaged(source, "its content does not match its checksum", fix)
        check_header(data, expected_format, supported_version, source, fix)
        return
    check_header(data, expected_format, supported_version, source, fix)
    if not hand_written:
        raise damaged(source, "no checksum", fix)


def write_json(path: str | Path, data: dict) -> Path:
    """Write a versioned ``data`` dict (with ``format``/``version``) as indented JSON with
    its ``checksum``, atomically. Read it back with :func:`read_json`. A
    :class:`~.frame_arrays.JsonRows` value is written one row a line, a block of rows at a
    time, and never held as Python lists."""
    tables = {k: v for k, v in data.items() if isinstance(v, JsonRows)}
    plain = json.loads(json.dumps({k: v for k, v in data.items() if k not in tables}))
    if not tables:  # exactly what reading back gives
        return atomic_write_json(path, integrity.with_checksum(plain))
    content = {k: tables[k] if k in tables else plain[k] for k in data}
    content[integrity.CHECKSUM_KEY] = integrity.digest(content)
    return atomic_write(path, lambda f: _write_json_rows(f, content))


def _write_json_rows(handle, content: dict) -> None:
    """``content`` as a JSON object, its :class:`JsonRows` one row a line (UTF-8)."""
    handle.write(b"{\n")
    for i, (key, value) in enumerate(content.items()):
        handle.write(f"  {json.dumps(key)}: ".encode())
        if isinstance(value, JsonRows):
            lines = (f"\n    {json.dumps(row)}" for row in value.rows())
            handle.write(b"[")
            handle.writelines((("," if j else "") + line).encode() for j, line in enumerate(lines))
            handle.write(b"\n  ]" if len(value) else b"]")
        else:
            handle.write(json.dumps(value, indent=2).replace("\n", "\n  ").encode())
        handle.write(b",\n" if i < len(content) - 1 else b"\n")
    handle.write(b"}\n")


def read_json(
    path: str | Path,
    expected_format: str,
    supported_version: int,
    fix: str = DEFAULT_FIX,
    hand_written: bool = False,
) -> dict:
    """Load a versioned JSON file written by :func:`write_json`, with clear errors for
    missing, damaged (:class:`DamagedFileError`) and foreign or old files (``fix``: what
    the user does to re-create it). ``hand_written``: a file without a checksum is read
    (a format users may write or edit, dropping the checksum)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: file not found")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise damaged(path, f"not valid JSON: {exc}", fix) from exc
    check_content(data, expected_format, supported_version, str(path), fix, hand_written)
    return data


# --------------------------------------------------------------------- arrays

HEADER_ARRAY = "__fpc__"  # the npz member holding {"format", "version", "checksum"} as JSON


def save_npz(
    path: str | Path, arrays: dict[str, Any], fmt: str, version: int, compress: bool = True
) -> str:
    """Write ``arrays`` as an npz (atomically) with a header member: format, version and
    the :func:`integrity.digest` of the arrays. Returns that digest (a JSON file that
    refers to the npz stores it too). A :class:`~.frame_arrays.FrameArray` value is
    written a block at a time into an uncompressed member (``np.load`` reads it as any
    other), so an array longer than memory can be stored."""
    arrays = {k: v if isinstance(v, FrameArray) else np.asarray(v) for k, v in arrays.items()}
    if HEADER_ARRAY in arrays:
        raise ValueError(f"{HEADER_ARRAY!r} is reserved")
    checksum = integrity.digest(arrays)
    header = json.dumps({"format": fmt, "version": version, "checksum": checksum})
    members = {HEADER_ARRAY: np.frombuffer(header.encode(), np.uint8), **arrays}
    atomic_write(path, lambda f: _write_npz(f, members, compress))
    return checksum


def _write_npz(handle, members: dict[str, Any], compress: bool) -> None:
    """What ``np.savez(_compressed)`` writes, with :class:`FrameArray` members streamed."""
    method = zipfile.ZIP_DEFLATED if compress else zipfile.ZIP_STORED
    with zipfile.ZipFile(handle, "w", method, allowZip64=True) as archive:
        for name, value in members.items():
            if not isinstance(value, FrameArray):
                with archive.open(name + ".npy", "w", force_zip64=True) as member:
                    np.lib.format.write_array(member, value, allow_pickle=False)
                continue
            info = zipfile.ZipInfo(name + ".npy", time.localtime()[:6])
            info.compress_type = zipfile.ZIP_STORED  # float frames hardly compress
            with archive.open(info, "w", force_zip64=True) as member:
                header = {
                    "descr": np.lib.format.dtype_to_descr(value.dtype),
                    "fortran_order": False,
                    "shape": value.shape,
                }
                np.lib.format.write_array_header_2_0(member, header)
                for _, block in value.blocks():
                    member.write(block.tobytes())


def load_npz(
    path: str | Path,
    fmt: str,
    version: int,
    fix: str = DEFAULT_FIX,
    checksum: str | None = None,
    lazy: Collection[str] = (),
) -> dict[str, Any]:
    """The arrays of an npz written by :func:`save_npz`, checked against its own header and,
    when given, the ``checksum`` another file recorded for it. Anything unreadable or not
    matching is :class:`DamagedFileError` (``<path>: damaged (...); <fix>``). Members named
    in ``lazy`` come back as :class:`~.frame_arrays.NpzFrames`, read a block at a time
    (for the checksum too) and not held."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: file not found; {fix}")
    try:
        stamp = (path.stat().st_size, path.stat().st_mtime_ns)
        with open(path, "rb") as handle, np.load(handle, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files if k not in lazy}
            arrays.update({k: NpzFrames(path, k, stamp) for k in data.files if k in lazy})
        header = json.loads(arrays.pop(HEADER_ARRAY).tobytes().decode("utf-8"))
    except KeyError as exc:
        raise damaged(path, "no FPC header", fix) from exc
    except Exception as exc:  # zip, zlib, npy-header and JSON errors of damaged bytes
        raise damaged(path, f"unreadable: {type(exc).__name__}", fix) from exc
    if not isinstance(header, dict):
        raise damaged(path, "no FPC header", fix)
    check_header(header, fmt, version, str(path), fix)
    try:
        actual = integrity.digest(arrays)
    except TypeError as exc:
        raise damaged(path, str(exc), fix) from exc
    except (OSError, ValueError, zipfile.BadZipFile) as exc:  # a lazy member's bytes
        raise damaged(path, f"unreadable: {type(exc).__name__}", fix) from exc
    if actual != header.get("checksum"):
        raise damaged(path, "its arrays do not match their checksum", fix)
    if checksum is not None and actual != checksum:
        raise damaged(path, "its arrays are not the ones its JSON file records", fix)
    return arrays


ArraySpec = dict[str, tuple[str, tuple[int | str | None, ...]]]


def check_arrays(
    path: str | Path, arrays: dict[str, np.ndarray], spec: ArraySpec, fix: str = DEFAULT_FIX
) -> dict[str, int]:
    """Check that ``arrays`` has every name of ``spec`` (name -> (numpy dtype kinds, e.g.
    ``"f"`` or ``"iu"``; shape with ints, None for any size and names for sizes that must
    agree across arrays)). Returns the named sizes; :class:`DamagedFileError` otherwise."""
    dims: dict[str, int] = {}
    for name, (kinds, shape) in spec.items():
        if name not in arrays:
            raise damaged(path, f"array {name!r} missing", fix)
        array = arrays[name]
        if array.dtype.kind not in kinds or array.ndim != len(shape):
            raise damaged(path, f"array {name!r} is {array.dtype}{array.shape}", fix)
        for size, want in zip(array.shape, shape, strict=True):
            if isinstance(want, str):
                want = dims.setdefault(want, size)
            if want is not None and size != want:
                raise damaged(path, f"array {name!r} has shape {array.shape}", fix)
    return dims


def save_npy(path: str | Path, array: np.ndarray) -> str:
    """``np.save`` atomically; returns the array's :func:`integrity.digest` (for the JSON
    file that refers to it: an .npy has no room for one)."""
    array = np.asarray(array)
    atomic_save_npy(path, array)
    return integrity.digest(array)


def load_npy(path: str | Path, checksum: str, fix: str = DEFAULT_FIX) -> np.ndarray:
    """An .npy written by :func:`save_npy`, checked against the recorded ``checksum``."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: file not found; {fix}")
    try:
        with open(path, "rb") as handle:
            array = np.load(handle, allow_pickle=False)
    except Exception as exc:  # npy-header and size errors of damaged bytes
        raise damaged(path, f"unreadable: {type(exc).__name__}", fix) from exc
    if not isinstance(array, np.ndarray) or integrity.digest(array) != checksum:
        raise damaged(path, "its array does not match the checksum recorded for it", fix)
    return array


# ---------------------------------------------------------------------- torch


def save_torch(path: str | Path, data: dict) -> Path:
    """``torch.save`` a versioned dict with its ``checksum``, atomically (written to memory
    first, so a failing save leaves the old file)."""
    import torch

    buffer = io.BytesIO()
    torch.save(integrity.with_checksum(data), buffer)
    return atomic_write_bytes(path, buffer.getvalue())


def load_torch(
    path: str | Path,
    fmt: str,
    version: int,
    fix: str = DEFAULT_FIX,
    map_location: Any = "cpu",
) -> dict:
    """A dict written by :func:`save_torch` (``weights_only=True``). A file that is not a
    torch file at all, or one of another format, is :class:`FormatError`; one that shows
    ``fmt`` but cannot be read or fails its checksum is :class:`DamagedFileError`."""
    import torch

    path = Path(path)
    try:
        with warnings.catch_warnings():  # torch warns about the odd bytes it then refuses
            warnings.simplefilter("ignore")
            data = torch.load(path, map_location=map_location, weights_only=True)
    except Exception as exc:  # torch raises many kinds for damaged or foreign bytes
        if shows_format(path, fmt):
            raise damaged(path, f"unreadable: {type(exc).__name__}", fix) from exc
        raise FormatError(f"{path}: not an FPC {fmt} file ({type(exc).__name__}); {fix}") from exc
    check_content(data, fmt, version, str(path), fix)
    return data


def shows_format(path: str | Path, fmt: str, head: int = 1 << 16) -> bool:
    """True when the first ``head`` bytes of ``path`` contain the format name: a torch
    file keeps its (uncompressed) pickle first, so one of ours shows it even when damaged
    further on."""
    try:
        with open(path, "rb") as handle:
            return fmt.encode() in handle.read(head)
    except OSError:
        return False
