"""The one policy for files and folders that a user names as an output (``--out`` & co.).

* An existing output of **another kind** is refused, whatever the flags: an encoder is
  never written over a motion model, a take's ``take.npz``, a text file or a folder.
  (:func:`identify` tells the kinds apart by their headers, without loading them.)
* An existing output of the **same kind** is replaced only when the caller says so
  (``--overwrite`` on the command line, a confirmation in Blender), except where the job
  resumes into its own output (``resume=True``: a dataset, a take, a motion model).
* Before any long work, :func:`check_output` makes sure the output can be written: its
  folder exists or can be made, a file can be created in it, and (where a rough size is
  known) the disk has room for it.
* :func:`blend_output` writes a .blend atomically and keeps the replaced file as
  Blender's ``.blend1`` backup.

Every refusal is an :class:`OutputError` naming the path, the option and the fix.
"""

from __future__ import annotations

import errno
import os
import re
import shutil
import tempfile
import zipfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from . import fileio


class OutputError(ValueError):
    """An output that must not or cannot be written; the message names the path and fix."""


# ------------------------------------------------------------------- recognising kinds

_HEAD_BYTES = 65536  # enough for the header of every FPC JSON file


def _json_format(path: Path) -> str | None:
    """The ``format`` of an FPC JSON file (from its first bytes), else None."""
    try:
        with open(path, "rb") as handle:
            head = handle.read(_HEAD_BYTES)
    except OSError:
        return None
    match = re.search(rb'"format"\s*:\s*"([^"]{1,64})"', head)
    return match.group(1).decode("utf-8", "replace") if match else None


def _torch_format(path: Path) -> str | None:
    """The FPC ``format`` of a torch zip file, read from its pickle's bytes (never unpickled)."""
    try:
        with zipfile.ZipFile(path) as archive:
            name = next((n for n in archive.namelist() if n.endswith("data.pkl")), None)
            if name is None:
                return None
            data = archive.read(name)
    except (OSError, zipfile.BadZipFile, ValueError, KeyError):
        return None
    for fmt in ("fpc-expression-encoder", "fpc-motion-model", "fpc-encoder-training"):
        if fmt.encode() in data:
            return fmt
    return None


def _npz_format(path: Path) -> str | None:
    """``format`` of an npz written by FPC (e.g. keypoints), ``"npz"`` for other npz files."""
    try:
        import numpy as np

        with np.load(path, allow_pickle=False) as data:
            if "format" in data.files:
                return str(data["format"])
            return "npz"
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, KeyError):
        return None


_FOLDER_MARKERS = {  # FPC folder formats: their JSON file
    "fpc-take": "take.json",
    "fpc-dataset": "manifest.json",
    "fpc-solve-inputs": "solve_inputs.json",
    "fpc-demo-summary": "summary.json",
}
_MAGIC = {
    b"BLENDER": "blend",
    b"\x28\xb5\x2f\xfd": "blend-compressed",  # zstd (Blender 3+ compression)
    b"\x1f\x8b": "blend-compressed",  # gzip (older Blender)
    b"\x89PNG\r\n\x1a\n": "png",
}


def identify(path: str | Path) -> str:
    """What an existing path is, as a short tag: an FPC format name (``fpc-take``,
    ``fpc-motion-model``, ...), ``blend``, ``png``, ``npz``, ``folder`` (empty: ``empty
    folder``), ``empty file``, ``file`` (anything else) or ``missing``."""
    path = Path(path)
    if path.is_dir():
        for fmt, marker in _FOLDER_MARKERS.items():
            if _json_format(path / marker) == fmt:
                return fmt
        if (path / "take.json").is_file():  # a damaged take is still a take (FPC's own name)
            return "fpc-take"
        try:
            return "folder" if any(path.iterdir()) else "empty folder"
        except OSError:
            return "folder"
    if not path.exists():
        return "missing"
    try:
        if path.stat().st_size == 0:
            return "empty file"
        with open(path, "rb") as handle:
            head = handle.read(8)
    except OSError:
        return "file"
    for magic, tag in _MAGIC.items():
        if head.startswith(magic):
            if tag == "blend-compressed":
                return "blend" if path.suffix.lower() == ".blend" else "file"
            return tag
    if head.startswith(b"PK"):
        found = _torch_format(path) or _npz_format(path)
        return found or "file"
    if head.lstrip()[:1] in (b"{", b"["):
        return _json_format(path) or "file"
    if path.suffix.lower() == ".csv" and head.startswith(b"frame,"):
        return "fpc-weights-csv"
    return "file"


_DESCRIPTIONS = {
    "fpc-take": "a take (.fpctake folder)",
    "fpc-dataset": "a rendered dataset",
    "fpc-solve-inputs": "a solve-inputs folder",
    "fpc-demo-summary": "a demo output folder",
    "fpc-motion-model": "a motion model",
    "fpc-expression-encoder": "an expression encoder",
    "fpc-encoder-training": "an encoder's resume file",
    "fpc-motion-status": "a motion model's summary",
    "fpc-motion-keypoints": "a keypoints file",
    "fpc-weights": "a weights JSON file",
    "fpc-weights-csv": "a weights CSV file",
    "fpc-keyframes": "a keyframes file",
    "fpc-poses": "a pose library",
    "fpc-landmark-vertices": "a landmark-vertices file",
    "blend": "a .blend file",
    "png": "a PNG image",
    "npz": "an npz file of other arrays",
    "folder": "a folder with other files",
    "empty folder": "an empty folder",
    "file": "a file of another kind",
    "empty file": "an empty file",
}


def describe(path: str | Path) -> str:
    """What an existing path is, in words (``a motion model``, ``part of the take X``...)."""
    path = Path(path)
    tag = identify(path)
    owner = _fpc_folder_of(path)
    if owner is not None and tag not in ("fpc-take", "fpc-dataset", "fpc-solve-inputs"):
        return f"part of {_DESCRIPTIONS[identify(owner)]} {owner}"
    return _DESCRIPTIONS.get(tag, tag)


def _fpc_folder_of(path: Path) -> Path | None:
    """The FPC folder (take, dataset, solve inputs) that ``path`` lies inside, if any."""
    for parent in list(path.absolute().parents)[:3]:
        if identify(parent) in ("fpc-take", "fpc-dataset", "fpc-solve-inputs"):
            return parent
    return None


# ------------------------------------------------------------------- the output kinds


@dataclass(frozen=True)
class OutputKind:
    """What a command writes: its name in messages, the tags :func:`identify` gives an
    existing output of this kind, the suffixes its path must have (none: any) and
    whether it is a folder."""

    name: str
    tags: tuple[str, ...]
    suffixes: tuple[str, ...] = ()
    folder: bool = False
    example: str = "NAME"
    min_bytes: int = 16_000  # the least it takes on disk: a full disk is refused up front


BLEND = OutputKind(
    "a .blend file", ("blend",), (".blend",), example="NAME.blend", min_bytes=1_000_000
)
ENCODER = OutputKind(
    "an expression encoder", ("fpc-expression-encoder",), example="encoder.pt", min_bytes=500_000
)
MOTION_MODEL = OutputKind(
    "a motion model", ("fpc-motion-model",), example="motion.pt", min_bytes=4_000_000
)
KEYPOINTS = OutputKind(
    "a keypoints file", ("fpc-motion-keypoints",), (".npz",), example="keypoints.npz"
)
WEIGHTS_CSV = OutputKind("a weights CSV file", ("fpc-weights-csv",), (".csv",), example="w.csv")
WEIGHTS_JSON = OutputKind("a weights JSON file", ("fpc-weights",), (".json",), example="w.json")
KEYFRAMES = OutputKind("a keyframes file", ("fpc-keyframes",), (".json",), example="keys.json")
PNG = OutputKind("a PNG image", ("png",), (".png",), example="sheet.png", min_bytes=64_000)
LANDMARK_VERTICES = OutputKind(
    "a landmark-vertices file", ("fpc-landmark-vertices",), (".json",), example="landmarks.json"
)
TAKE = OutputKind("a take", ("fpc-take",), folder=True, example="shot.fpctake", min_bytes=64_000)
DATASET = OutputKind(
    "a rendered dataset", ("fpc-dataset",), folder=True, example="dataset", min_bytes=1_000_000
)
SOLVE_INPUTS = OutputKind(
    "a solve-inputs folder",
    ("fpc-solve-inputs",),
    folder=True,
    example="inputs",
    min_bytes=256_000,
)
DEMO = OutputKind(
    "a demo output folder",
    ("fpc-demo-summary",),
    folder=True,
    example="demo_out",
    min_bytes=20_000_000,
)

# Files FPC keeps beside an output, which belong to it: removed when it is replaced.
SIDECARS: dict[OutputKind, tuple[Callable[[Path], Path], ...]] = {
    MOTION_MODEL: (lambda p: p.with_name(p.name + ".json"),),
}


def check_output(
    path: str | Path,
    kind: OutputKind,
    *,
    overwrite: bool = False,
    resume: bool = False,
    option: str = "--out",
    size_bytes: int = 0,
    is_own: Callable[[Path], bool] | None = None,
) -> Path:
    """Refuse ``path`` as an output of ``kind`` unless it may and can be written; return it.

    ``overwrite``: an existing output of this kind may be replaced. ``resume``: the job
    continues in an existing output of this kind (its own), so that needs no overwrite.
    A folder output may also be an empty folder, or (with ``is_own``) a plain folder (of
    no FPC kind) that test says is this job's own, e.g. an unfinished first run; never a
    plain folder of other files. ``size_bytes``: a rough size of what will be written (at
    least ``kind.min_bytes``, except for a folder this job resumes: only ``size_bytes``),
    checked against the free space. Raises :class:`OutputError`.
    """
    path = Path(path).expanduser()
    label = f"{option} {path}"
    if not kind.folder and path.is_dir():
        raise OutputError(f"{label}: is a folder; pass a file name such as {path / kind.example}")
    if kind.suffixes and path.suffix.lower() not in kind.suffixes:
        raise OutputError(
            f"{label}: the output must be {kind.name} (ending in {' or '.join(kind.suffixes)}); "
            f"pass {option} {path.with_suffix(kind.suffixes[0]).name}"
        )
    if path.exists() and not (path.is_file() or path.is_dir()):
        raise OutputError(
            f"{label}: is a device or other special file, not {kind.name}; choose a file name"
        )
    tag = identify(path)
    if tag != "missing":
        _check_existing(path, tag, kind, option, overwrite or resume, is_own)
    # A job resuming its own folder adds only what is left (``size_bytes``), not the floor
    # of a new one: a complete dataset re-run on a full disk is fine. A file (a model's
    # checkpoint) is written whole again.
    floor = 0 if resume and kind.folder and tag in kind.tags else kind.min_bytes
    check_writable(path, label, max(size_bytes, floor), folder=kind.folder)
    return path


def _check_existing(
    path: Path,
    tag: str,
    kind: OutputKind,
    option: str,
    may_replace: bool,
    is_own: Callable[[Path], bool] | None,
) -> None:
    """Refuse an existing ``path`` (of :func:`identify` ``tag``) as an output of ``kind``:
    another kind always, the same kind unless ``may_replace``."""
    label = f"{option} {path}"
    if kind.folder and tag == "empty folder":
        return
    if not kind.folder and tag == "empty file":
        return  # nothing in it to lose
    if kind.folder and not path.is_dir():
        raise OutputError(
            f"{label}: exists and is {describe(path)}, not a folder; choose another "
            f"{option} (FPC never replaces a file with {kind.name})"
        )
    if tag not in kind.tags:
        if tag == "folder" and is_own is not None and is_own(path):
            return  # a plain folder this job calls its own (never another FPC kind)
        raise OutputError(
            f"{label}: exists and is {describe(path)}, not {kind.name}; FPC does not replace "
            f"it: choose another {option}, or move it away first"
        )
    if not may_replace:
        raise OutputError(f"{label}: {kind.name} exists; pass --overwrite to replace it")


def check_writable(
    path: str | Path, label: str | None = None, size_bytes: int = 0, folder: bool = False
) -> None:
    """Refuse unless ``path`` (a file, or with ``folder`` a folder) can be created or
    replaced: its nearest existing parent is a folder FPC can create files in (tried, not
    guessed: read-only mounts and ACLs count), with ``size_bytes`` free."""
    path = Path(path).expanduser()
    label = label or str(path)
    base = path if folder and path.is_dir() else path.absolute().parent
    existing = base
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise OutputError(
            f"{label}: cannot write into {existing}: it is a file, not a folder; choose a "
            "path in a folder"
        )
    try:
        fd, probe = tempfile.mkstemp(prefix=".fpc-write-test.", dir=existing)
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise OutputError(
            f"{label}: cannot write into {existing} ({_reason(exc)}); {_fix(exc)}"
        ) from exc
    if size_bytes > 0:
        free = shutil.disk_usage(existing).free
        if free < size_bytes:
            raise OutputError(
                f"{label}: needs about {_mb(size_bytes)} but {existing} has {_mb(free)} free; "
                "free some space or choose another folder"
            )


def _reason(exc: OSError) -> str:
    return {
        errno.EROFS: "read-only file system",
        errno.EACCES: "permission denied",
        errno.EPERM: "permission denied",
        errno.ENOSPC: "no space left on the disk",
    }.get(exc.errno, exc.strerror or str(exc))


def _fix(exc: OSError) -> str:
    if exc.errno == errno.ENOSPC:
        return "free some space or choose another folder"
    return "choose a folder you can write to"


def _mb(size: int) -> str:
    return f"{size / 1e6:.0f} MB" if size >= 1e6 else f"{size / 1e3:.0f} kB"


def remove_sidecars(path: str | Path, kind: OutputKind) -> None:
    """Remove the files that belonged to an output at ``path`` that is being replaced (a
    motion model's ``MODEL.json``), so none describes the new one wrongly."""
    for sidecar in SIDECARS.get(kind, ()):
        Path(sidecar(Path(path))).unlink(missing_ok=True)


def clear_stale_sidecars(path: str | Path) -> None:
    """Remove FPC's sidecars beside ``path`` that describe an output no longer there (a
    motion model's ``mm.pt.json`` left when ``mm.pt`` was deleted and is now an encoder)."""
    path = Path(path)
    for kind, makers in SIDECARS.items():
        if identify(path) in kind.tags:
            continue
        for make in makers:
            side = make(path)
            if side.is_file() and _json_format(side) == "fpc-motion-status":
                side.unlink()


# ------------------------------------------------------------------- .blend files


def backup_path(path: str | Path) -> Path:
    """Blender's backup name of a .blend: ``scene.blend`` -> ``scene.blend1``."""
    path = Path(path)
    return path.with_name(path.name + "1")


@contextmanager
def blend_output(path: str | Path) -> Iterator[Path]:
    """Like :func:`fileio.atomic_output` (a temp name to save to, renamed into place), and
    a .blend it replaces is kept as ``NAME.blend1`` as Blender does."""
    path = Path(path)
    with fileio.atomic_output(path) as tmp:
        yield tmp
        if path.is_file():
            backup = backup_path(path)
            copy = backup.with_name(f".{backup.name}.tmp")
            try:
                shutil.copy2(path, copy)
                os.replace(copy, backup)
            finally:
                copy.unlink(missing_ok=True)
