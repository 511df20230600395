"""What a take folder already holds when preprocessing runs again: its take.json (an older
version's read for its video and overrides), whether it was made from a given video (its
path or fingerprint), whether it is an interrupted first run, and the user's overrides a
re-run keeps. Used by :func:`.preprocess.preprocess_take` and by the commands and
operators that check a take output before starting."""

from __future__ import annotations

import json
from pathlib import Path

from ..common import fileio, integrity
from .store import TAKE_FIX, TAKE_FORMAT, TAKE_VERSION, TakeError
from .video import fingerprint

PARTIAL_NAME = "detect.partial.npz"  # the detection resume file of an unfinished run
MESH_SPOOL_NAME = "detect.partial.mesh"  # its face-mesh frames, appended as they come


def discard_partial(folder: Path) -> None:
    """Remove an unfinished run's detections (the resume file and its mesh frames)."""
    for name in (PARTIAL_NAME, MESH_SPOOL_NAME):
        (folder / name).unlink(missing_ok=True)


def _read_meta(folder: Path) -> dict | None:
    """The take.json of an earlier run in ``folder`` (None: there is none); an older
    version's is read as it is, for its video and overrides. DamagedFileError for a damaged
    one, FormatError for another kind of file or a newer FPC's take."""
    meta_path = folder / "take.json"
    if not meta_path.is_file():
        return None
    try:
        return fileio.read_json(meta_path, TAKE_FORMAT, TAKE_VERSION, TAKE_FIX)
    except fileio.DamagedFileError:
        raise
    except fileio.FormatError:
        meta = json.loads(meta_path.read_text(encoding="utf-8"))
        old = isinstance(meta, dict) and meta.get("format") == TAKE_FORMAT
        if not (old and isinstance(meta.get("version"), int) and meta["version"] < TAKE_VERSION):
            raise
        return meta


def same_video(meta: dict, video: Path, video_fingerprint: str) -> bool:
    """True where the take ``meta`` was made from ``video``: the same path, the same
    fingerprint (a moved or renamed copy), or a take without a fingerprint whose video is
    gone from its stored path (the user moved it and points at the new place)."""
    stored = Path(meta.get("video", ""))
    if stored == video.resolve():
        return True
    if meta.get("video_fingerprint"):
        return meta["video_fingerprint"] == video_fingerprint
    return not stored.exists()


def take_of_another_video(folder: str | Path, video: str | Path) -> bool:
    """True where ``folder`` holds a take made from another video than ``video`` (which
    preprocessing replaces only with ``overwrite``)."""
    try:
        meta = _read_meta(Path(folder))
        return meta is not None and not same_video(meta, Path(video), fingerprint(video))
    except (OSError, ValueError):
        return False


def is_unfinished_take(folder: str | Path) -> bool:
    """True for a folder that an interrupted first run of :func:`preprocess_take` left
    (detections so far, no take.json yet): its own output, resumed by the next run."""
    folder = Path(folder)
    return (folder / PARTIAL_NAME).is_file() and not (folder / "take.json").exists()


def existing_overrides(folder: Path, video: Path, video_fingerprint: str, overwrite: bool) -> dict:
    """The overrides to keep from a take already in ``folder``: its own when it is of
    ``video``; none when it is of another video and ``overwrite`` (else refused)."""
    try:
        meta = _read_meta(folder)
    except fileio.DamagedFileError as exc:  # kept as take.json.damaged; the take is made again
        integrity.set_aside(folder / "take.json", f"{fileio.problem(exc)}; its overrides are lost")
        return {}
    except fileio.FormatError as exc:
        if overwrite:  # another kind of take.json: made again from the video
            discard_partial(folder)
            return {}
        raise TakeError(f"{exc}; pass --overwrite to make the take again from the video") from exc
    if meta is None:
        return {}
    if same_video(meta, video, video_fingerprint):
        return dict(meta.get("overrides") or {})
    if not overwrite:
        raise TakeError(
            f"{folder}: is a take of another video ({meta.get('video')}), not of {video}; "
            "pass --overwrite to replace it (its crop and mask overrides are dropped) or "
            "choose another --out"
        )
    discard_partial(folder)  # nothing of the other video is resumed
    return {}
