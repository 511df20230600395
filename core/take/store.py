"""A preprocessed take on disk: the ``.fpctake`` folder, its arrays and its face crops.

:class:`Take` opens ``take.json`` + ``take.npz`` (written by
:func:`core.take.preprocess.preprocess_take`; formats in docs/file_formats.md) at no cost;
the pixels are re-read from the video when needed (:func:`iter_faces`, :func:`face_at`),
so a long take never sits in memory.

Per-frame status: ``DETECTED`` (the detector found the face in this frame),
``FILLED`` (not examined, or no face here: landmarks interpolated from the nearest
detections), ``MISSING`` (no detection near enough: the frame is skipped by
:func:`iter_faces`).
"""

from __future__ import annotations

import zipfile
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import numpy as np

from ..common import fileio, regions
from ..common.frame_arrays import FrameArray, InMemoryFrames, NpzFrames
from ..common.optional import cv2
from ..common.regions import LANDMARK_COUNT
from . import face_masks
from .video import open_video

TAKE_FORMAT = "fpc-take"
TAKE_ARRAYS_FORMAT = "fpc-take-arrays"
TAKE_VERSION = 2  # 2: take.json and take.npz carry checksums
TAKE_FIX = "re-run `fpc preprocess` for this take"
TAKE_SUFFIX = ".fpctake"
SIZE = face_masks.CROP_SIZE
HELMET, FREE = "helmet", "free"
DETECTED, FILLED, MISSING = 0, 1, 2
STATUS_NAMES = ("detected", "filled", "missing")
MASK_REGIONS = (regions.MOUTH, regions.LEFT_EYE, regions.RIGHT_EYE, regions.FACE)


class TakeError(ValueError):
    """A take that cannot be made or read; the message names the file and the fix."""


class _TakeMesh(FrameArray):
    """A take's face mesh in its ``take.npz``: a read that fails (the file changed or was
    damaged since the take was opened) is a :class:`TakeError` naming the file."""

    def __init__(self, source: NpzFrames) -> None:
        super().__init__(source.dtype, source.shape)
        self.source = source

    def _blocks(self, size: int) -> Iterator[np.ndarray]:
        try:
            for _, block in self.source.blocks(size):
                yield block
        except (OSError, ValueError, zipfile.BadZipFile) as exc:
            raise TakeError(
                f"{self.source.path}: cannot read the face mesh again ({exc}); open the take "
                "again"
            ) from exc


def take_dir(path: str | Path) -> Path:
    """The take folder for ``path`` (a folder, its take.json, or a name without suffix)."""
    path = Path(path)
    if path.name == "take.json":
        return path.parent
    return path


def default_take_path(video: str | Path, blend_dir: str | Path | None = None) -> Path:
    """``<blend dir or video dir>/<video stem>.fpctake``."""
    video = Path(video)
    return Path(blend_dir or video.parent) / (video.stem + TAKE_SUFFIX)


# ----------------------------------------------------------------------------- file


class Take:
    """A preprocessed take, opened from its folder. Arrays (T = frame count):

    ``status`` (T,) int8 DETECTED/FILLED/MISSING; ``face_found`` (T,) bool (not
    MISSING); ``detected`` (T,) bool; ``raw_landmarks`` (T, 68, 2) float32 source px
    (NaN where not detected); ``crop_boxes`` (T, 4) float32 x0, y0, x1, y1 source px
    (square, may extend past the frame); ``landmarks`` (T, 68, 2) float32 in 256-crop
    px (NaN where MISSING); ``mesh_points`` (T, 478, 3) float32 source px of the face mesh
    (NaN where MISSING), or None for takes made without it. Masks: :meth:`masks_at`.

    The mesh is most of a take's bytes (5.7 kB a frame: 2 GB for an hour at 60 fps), so a
    take opened from its folder reads it from ``take.npz`` a block at a time when asked
    (:attr:`mesh_frames`) and never holds it; :attr:`mesh_points` reads it whole.
    """

    def __init__(self, folder: Path, meta: dict, arrays: dict[str, np.ndarray]) -> None:
        self.folder = folder
        self.meta = meta
        # copy=False: a take's arrays are most of its memory
        self.status = arrays["status"].astype(np.int8, copy=False)
        self.detected = arrays["detected"].astype(bool, copy=False)
        self.examined = arrays["examined"].astype(bool, copy=False)
        self.raw_landmarks = arrays["raw_landmarks"].astype(np.float32, copy=False)
        self.crop_boxes = arrays["crop_boxes"].astype(np.float32, copy=False)
        self.landmarks = arrays["landmarks"].astype(np.float32, copy=False)
        mesh = arrays.get("mesh_points")
        if isinstance(mesh, NpzFrames):
            self._mesh: FrameArray | None = _TakeMesh(mesh)
        elif mesh is not None:
            self._mesh = InMemoryFrames(np.asarray(mesh).astype(np.float32, copy=False))
        else:
            self._mesh = None
        self._packed = {r: arrays[f"mask_{r}"] for r in MASK_REGIONS}

    @property
    def has_mesh(self) -> bool:
        """Whether the take has face-mesh points (without reading them)."""
        return self._mesh is not None

    @property
    def mesh_frames(self) -> FrameArray | None:
        """The face mesh ``(T, 478, 3)`` float32 source px as blocks of frames
        (:mod:`core.common.frame_arrays`), None without one; a take opened from its folder
        reads them from ``take.npz`` on each pass, while the file is the one it opened."""
        return self._mesh

    @property
    def mesh_points(self) -> np.ndarray | None:
        """``(T, 478, 3)`` float32 source px of the face mesh, read whole; None without one.
        For a long take, :attr:`mesh_frames` reads it a block at a time."""
        if isinstance(self._mesh, InMemoryFrames):
            return self._mesh.array
        return None if self._mesh is None else self._mesh.read()

    @classmethod
    def open(cls, path: str | Path) -> Take:
        """Open ``<name>.fpctake`` (or its take.json). Raises TakeError / FormatError."""
        folder = take_dir(path)
        meta_path = folder / "take.json"
        if not meta_path.is_file():
            raise TakeError(
                f"{folder}: not a preprocessed take (no take.json); run `fpc preprocess`"
            )
        meta = fileio.read_json(meta_path, TAKE_FORMAT, TAKE_VERSION, TAKE_FIX)
        npz = folder / "take.npz"
        if not npz.is_file():
            raise TakeError(f"{npz}: file missing; {TAKE_FIX}")
        arrays = fileio.load_npz(
            npz, TAKE_ARRAYS_FORMAT, TAKE_VERSION, TAKE_FIX, checksum=meta.get("arrays", ""),
            lazy=("mesh_points",),
        )  # fmt: skip
        spec = {
            "status": ("i", ("T",)),
            "detected": ("b", ("T",)),
            "examined": ("b", ("T",)),
            "raw_landmarks": ("f", ("T", LANDMARK_COUNT, 2)),
            "crop_boxes": ("f", ("T", 4)),
            "landmarks": ("f", ("T", LANDMARK_COUNT, 2)),
            **{f"mask_{r}": ("u", (None, None)) for r in MASK_REGIONS},
        }
        if "mesh_points" in arrays:
            spec["mesh_points"] = ("f", ("T", None, 3))
        dims = fileio.check_arrays(npz, arrays, spec, TAKE_FIX)
        if dims["T"] != meta.get("frame_count"):
            raise fileio.damaged(npz, "its frame count does not match take.json", TAKE_FIX)
        if "mesh_points" in arrays and arrays["mesh_points"].dtype != np.float32:
            raise fileio.damaged(npz, "its face mesh is not float32", TAKE_FIX)
        return cls(folder, meta, arrays)

    @property
    def fps(self) -> float:
        return float(self.meta["fps"])

    @property
    def frame_count(self) -> int:
        return int(self.meta["frame_count"])

    @property
    def face_found(self) -> np.ndarray:
        return self.status != MISSING

    @property
    def mode(self) -> str:
        return str(self.meta["mode"])

    @property
    def landmark_source(self) -> str:
        return str(self.meta["landmark_source"])

    @property
    def overrides(self) -> dict:
        return dict(self.meta.get("overrides") or {})

    @property
    def summary(self) -> dict:
        return dict(self.meta["summary"])

    @property
    def video_path(self) -> Path:
        """The video, found by its stored absolute path or relative to the take folder."""
        stored = Path(self.meta["video"])
        if stored.exists():
            return stored
        relative = (self.folder / self.meta.get("video_relative", "")).resolve()
        if self.meta.get("video_relative") and relative.exists():
            return relative
        raise TakeError(
            f"{self.folder / 'take.json'}: its video {stored} is missing; put it back or "
            "re-run `fpc preprocess --video NEW_PATH` (overrides are kept)"
        )

    def masks_at(self, frame: int) -> dict[str, np.ndarray]:
        """Region name -> (256, 256) bool masks of one frame (all False if MISSING).

        Fixed masks (helmet mode, user polygons) are stored; per-frame masks (free
        mode) are rebuilt from the cached landmarks, which is exact and keeps a long
        take's cache small."""
        if self.status[frame] == MISSING:
            return {r: np.zeros((SIZE, SIZE), bool) for r in MASK_REGIONS}
        out = {}
        computed = None
        for region, packed in self._packed.items():
            if len(packed):
                out[region] = np.unpackbits(packed[0], count=SIZE * SIZE).reshape(SIZE, SIZE) > 0
                continue
            if computed is None:
                computed = face_masks.region_masks(self.landmarks[frame], SIZE, self.margin)
            out[region] = computed[region]
        return out

    @property
    def margin(self) -> float:
        """Region mask margin in crop pixels."""
        return float(self.meta["margin"])

    def notes(self) -> list[str]:
        """The notes the take carries, for the user: estimated landmarks, a short or
        damaged video, several faces."""
        return [
            self.meta[k] for k in ("landmark_note", "video_note", "face_note") if self.meta.get(k)
        ]

    def describe(self) -> str:
        """One line: frames, fps, faces detected/examined, filled, missing, landmarks."""
        s = self.summary
        text = (
            f"{self.frame_count} frames @ {self.fps:.3g} fps, {self.mode} mode, "
            f"faces {s['detected']}/{s['examined']}, filled {s['filled']}, missing {s['missing']}, "
            f"landmarks {self.landmark_source}"
        )
        if self.landmark_source == "estimated":
            text += " (no 68-point model: placed from face box, eyes and mouth)"
        return text


def iter_faces(
    take: Take,
    batch: int = 32,
    frames: Sequence[int] | None = None,
    masks_at: Callable[[int], dict[str, np.ndarray]] | None = None,
) -> Iterator[tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]]:
    """Stream the take's model inputs, re-reading the video.

    Yields ``(frame_indices (B,) int64, images (B, 256, 256, 3) uint8 RGB with black
    background, masks dict region -> (B, 256, 256) bool)`` for the frames with a face
    (``take.face_found``), optionally restricted to ``frames``; B <= ``batch``.
    ``masks_at(frame)``: the region masks of a frame (default ``take.masks_at``, the
    stored ones); the background outside its face mask is black.
    """
    masks_at = masks_at or take.masks_at
    wanted = np.flatnonzero(take.face_found)
    if frames is not None:
        wanted = np.intersect1d(wanted, np.asarray(frames, np.int64))
    if not len(wanted):
        return
    source = open_video(take.video_path, fps=take.fps)
    idx: list[int] = []
    images: list[np.ndarray] = []
    masks: dict[str, list[np.ndarray]] = {r: [] for r in MASK_REGIONS}

    def flush():
        out = (
            np.asarray(idx, np.int64),
            np.stack(images),
            {r: np.stack(v) for r, v in masks.items()},
        )
        idx.clear()
        images.clear()
        for v in masks.values():
            v.clear()
        return out

    for index, frame in source.iter_frames(wanted.tolist()):
        m = masks_at(index)
        image = face_masks.crop_image(frame, take.crop_boxes[index], SIZE)
        image[~m[regions.FACE]] = 0
        idx.append(index)
        images.append(image)
        for r in MASK_REGIONS:
            masks[r].append(m[r])
        if len(idx) >= batch:
            yield flush()
    if idx:
        yield flush()


def face_at(take: Take, frame: int) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """The unmasked 256 crop (RGB uint8) and masks of one frame, for previews."""
    image = open_video(take.video_path, fps=take.fps).read(frame)
    return face_masks.crop_image(image, take.crop_boxes[frame], SIZE), take.masks_at(frame)


def contact_sheet(take: Take, count: int = 8, columns: int = 4, tile: int = 192) -> np.ndarray:
    """RGB uint8 grid of ``count`` evenly spread crops with mask outlines (for checks)."""
    found = np.flatnonzero(take.face_found)
    picks = found[np.linspace(0, len(found) - 1, min(count, len(found))).round().astype(int)]
    source = open_video(take.video_path, fps=take.fps)
    tiles = []
    for index, frame in source.iter_frames(picks.tolist()):
        crop = face_masks.crop_image(frame, take.crop_boxes[index], SIZE)
        drawn = face_masks.draw_outlines(crop, take.masks_at(index))
        tiles.append(cv2.resize(drawn, (tile, tile), interpolation=cv2.INTER_AREA))
    while len(tiles) % columns:
        tiles.append(np.zeros((tile, tile, 3), np.uint8))
    rows = [np.hstack(tiles[i : i + columns]) for i in range(0, len(tiles), columns)]
    return np.vstack(rows)
