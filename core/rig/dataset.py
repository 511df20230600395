"""The rendered training-data folder: manifest schema, resume check and reader.

Layout of a dataset folder::

    manifest.json                 format "fpc-dataset", version 1 (see make_manifest)
    poses.npy                     (S, m) float32 shape-key weights, one row per sample
    library.npy                   (n, m) float32 weights of the pose library used
    images/<ii>/<sssss>.png       identity ii, sample sssss, (size, size) RGB
    images/<ii>/<sssss>.lm.npy    (68, 2) float32 landmark sidecar of that image
    landmarks.npy                 (I, S, 68, 2) float32, assembled once every image is done

Landmarks are in pixels, x right and y down, with (0, 0) the top-left *corner* of the
image (the centre of the top-left pixel is (0.5, 0.5)); NaN where a rig has no
landmarks. An image counts as finished only when its PNG and its sidecar both exist
(the sidecar is written second), so an interrupted render resumes exactly.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..common.fileio import FormatError, atomic_save_npy, atomic_write_json, read_json
from ..common.images import read_png
from ..common.regions import LANDMARK_COUNT
from .spec import RigSpec

DATASET_FORMAT = "fpc-dataset"
DATASET_VERSION = 1
MANIFEST_NAME = "manifest.json"
POSES_NAME = "poses.npy"
LIBRARY_NAME = "library.npy"
LANDMARKS_NAME = "landmarks.npy"
IMAGES_DIR = "images"


# Manifest entries that do not define the dataset's content (ignored by the resume check).
_VOLATILE_KEYS = ("created_by",)


class DatasetError(ValueError):
    """A folder that is not a usable dataset, or a render that would clobber another one."""


def image_relpath(identity: int, sample: int) -> str:
    """``images/<ii>/<sssss>.png`` relative to the dataset folder."""
    return f"{IMAGES_DIR}/{identity:02d}/{sample:05d}.png"


def sidecar_relpath(identity: int, sample: int) -> str:
    """``images/<ii>/<sssss>.lm.npy``: the (68, 2) landmarks of one image."""
    return f"{IMAGES_DIR}/{identity:02d}/{sample:05d}.lm.npy"


def make_manifest(
    rig: RigSpec,
    identities: list[dict],
    image_size: int,
    engine: str,
    camera: dict,
    library: dict,
    seed: int,
    noise: float,
    mirror_probability: float,
    recipes: list[dict],
    render: dict | None = None,
) -> dict:
    """Build a version-1 manifest.

    Args:
        rig: key names, halves and mirror pairs (stored with ``RigSpec.to_dict``).
        identities: one dict per identity, at least ``{"name": str}``; the renderer adds
            ``"has_landmarks"`` and ``"matrix_world"`` (4x4 row-major, Blender units).
        image_size: square image side in pixels.
        engine: ``"workbench"`` or ``"cycles"``.
        camera: intrinsics in pixels (``fx, fy, cx, cy``), ``lens_mm``,
            ``sensor_width_mm`` and ``matrix_object``: the camera pose (camera-to-object,
            4x4 row-major, Blender camera axes: looks down -Z, +Y up) in each identity's
            local frame.
        library: ``{"source", "pose_names", "weights_file"}`` of the pose library.
        recipes: per sample ``{"upper", "lower", "mirror_upper", "mirror_lower"}`` as
            returned by ``core.poses.augment``.
        render: engine settings (e.g. Cycles samples) that change the pixels.
    """
    return {
        "format": DATASET_FORMAT,
        "version": DATASET_VERSION,
        "rig": rig.to_dict(),
        "identities": [dict(x) for x in identities],
        "image_size": int(image_size),
        "engine": str(engine),
        "render": dict(render or {}),
        "camera": dict(camera),
        "library": dict(library),
        "seed": int(seed),
        "noise": float(noise),
        "mirror_probability": float(mirror_probability),
        "num_samples": len(recipes),
        "samples": [dict(r) for r in recipes],
        "landmarks": {
            "file": LANDMARKS_NAME,
            "count": LANDMARK_COUNT,
            "units": "pixels, x right, y down, origin at the top-left image corner",
        },
        "images": f"{IMAGES_DIR}/<identity:02d>/<sample:05d>.png",
    }


def manifest_differences(old: dict, new: dict) -> list[str]:
    """Human-readable list of top-level entries where two manifests disagree.

    Numbers are compared with a relative tolerance of 1e-6 (camera framing is computed
    in float32 by Blender).
    """
    keys = sorted((set(old) | set(new)) - set(_VOLATILE_KEYS))
    return [k for k in keys if not _same(old.get(k), new.get(k))]


def _same(a, b) -> bool:
    if isinstance(a, bool) or isinstance(b, bool):
        return a == b
    if isinstance(a, int | float) and isinstance(b, int | float):
        return math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-6) or (a != a and b != b)
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, list | tuple) and isinstance(b, list | tuple):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return a == b


@dataclass
class Dataset:
    """A dataset folder opened for reading (and for writing images by the renderer)."""

    root: Path
    manifest: dict
    _poses: np.ndarray | None = field(default=None, repr=False)

    @classmethod
    def open(cls, root: str | Path) -> Dataset:
        """Open ``root``; clear errors for a missing folder, a non-dataset or another version."""
        root = Path(root)
        if not root.is_dir():
            raise DatasetError(f"{root}: dataset folder not found")
        path = root / MANIFEST_NAME
        if not path.is_file():
            raise DatasetError(
                f"{root}: not an FPC dataset (no {MANIFEST_NAME}); render one with "
                "`fpc render-dataset --out` this folder"
            )
        try:
            manifest = read_json(path, DATASET_FORMAT, DATASET_VERSION)
        except FormatError as exc:
            raise DatasetError(str(exc)) from exc
        for key in ("rig", "identities", "image_size", "samples"):
            if key not in manifest:
                raise DatasetError(f"{path}: manifest has no {key!r} entry; re-render the dataset")
        return cls(root, manifest)

    @classmethod
    def create(
        cls,
        root: str | Path,
        manifest: dict,
        poses: np.ndarray,
        library_weights: np.ndarray,
        overwrite: bool = False,
    ) -> Dataset:
        """Start (or resume) a dataset in ``root`` with ``manifest``.

        * No folder or an empty one: write manifest, poses and library.
        * A dataset made with the same parameters: keep it; finished images are kept.
        * Anything else refuses with :class:`DatasetError` unless ``overwrite``, which
          replaces the dataset's own files only (manifest, arrays, ``images/ii/sssss.*``)
          and never touches other files in the folder.
        """
        root = Path(root)
        poses = np.asarray(poses, dtype=np.float32)
        manifest = json.loads(json.dumps(manifest))  # exactly what reading back gives
        if poses.shape != (manifest["num_samples"], len(manifest["rig"]["key_names"])):
            raise ValueError(f"poses have shape {poses.shape}, the manifest says otherwise")
        if root.exists() and not root.is_dir():
            raise DatasetError(f"{root}: exists and is not a folder; choose another output folder")
        existing = root / MANIFEST_NAME
        if existing.is_file():
            try:
                old = cls.open(root)
            except DatasetError as exc:
                if not overwrite:
                    raise DatasetError(
                        f"{exc}. Use --overwrite to replace it or choose another folder"
                    ) from exc
                old = None
            if old is not None:
                diff = manifest_differences(old.manifest, manifest)
                if not diff and np.array_equal(old.poses, poses):
                    return old
                if not overwrite:
                    what = ", ".join(diff) if diff else "poses"
                    raise DatasetError(
                        f"{root}: holds a dataset rendered with different parameters "
                        f"({what}). Re-run with the same parameters to resume, choose "
                        "another output folder, or use --overwrite to replace it"
                    )
            _remove_owned_files(root)
        elif root.is_dir() and any(root.iterdir()) and not overwrite:
            raise DatasetError(
                f"{root}: folder is not empty and is not an FPC dataset; choose an empty "
                "or new output folder (or use --overwrite to write into it anyway)"
            )
        root.mkdir(parents=True, exist_ok=True)
        atomic_save_npy(root / POSES_NAME, poses)
        atomic_save_npy(root / LIBRARY_NAME, np.asarray(library_weights, dtype=np.float32))
        atomic_write_json(root / MANIFEST_NAME, manifest)  # last: marks the folder as ours
        return cls(root, manifest)

    @property
    def rig(self) -> RigSpec:
        """The rig's key names, halves and mirror pairs."""
        return RigSpec.from_dict(self.manifest["rig"])

    @property
    def identities(self) -> list[str]:
        """Identity (object) names, in image-folder order."""
        return [str(x["name"]) for x in self.manifest["identities"]]

    @property
    def image_size(self) -> int:
        """Square image side in pixels."""
        return int(self.manifest["image_size"])

    @property
    def num_samples(self) -> int:
        """Number of augmented poses S."""
        return len(self.manifest["samples"])

    @property
    def poses(self) -> np.ndarray:
        """``(S, m)`` float32 shape-key weights in ``rig.key_names`` order."""
        if self._poses is None:
            path = self.root / POSES_NAME
            if not path.is_file():
                raise DatasetError(f"{path}: missing; re-render the dataset")
            poses = np.load(path, allow_pickle=False)
            expected = (self.num_samples, len(self.manifest["rig"]["key_names"]))
            if poses.shape != expected:
                raise DatasetError(f"{path}: shape {poses.shape}, expected {expected}")
            self._poses = poses.astype(np.float32, copy=False)
        return self._poses

    def library_weights(self) -> np.ndarray:
        """``(n, m)`` float32 weights of the pose library the samples were drawn from."""
        return np.load(self.root / LIBRARY_NAME, allow_pickle=False)

    def image_path(self, identity: int, sample: int) -> Path:
        """Path of the PNG of ``identity`` (index) in ``sample``."""
        self._check_index(identity, sample)
        return self.root / image_relpath(identity, sample)

    def sidecar_path(self, identity: int, sample: int) -> Path:
        """Path of the (68, 2) landmark sidecar of one image."""
        self._check_index(identity, sample)
        return self.root / sidecar_relpath(identity, sample)

    def load_image(self, identity: int, sample: int) -> np.ndarray:
        """``(H, W, 3)`` uint8 RGB image of ``identity`` in ``sample``."""
        return read_png(self.image_path(identity, sample))

    def write_sidecar(self, identity: int, sample: int, landmarks: np.ndarray) -> Path:
        """Store the ``(68, 2)`` pixel landmarks of one finished image (atomically)."""
        landmarks = np.asarray(landmarks, dtype=np.float32)
        if landmarks.shape != (LANDMARK_COUNT, 2):
            raise ValueError(f"landmarks must be ({LANDMARK_COUNT}, 2), got {landmarks.shape}")
        return atomic_save_npy(self.sidecar_path(identity, sample), landmarks)

    def missing(self) -> list[tuple[int, int]]:
        """``(identity, sample)`` of every image not finished yet, identity-major order."""
        out = []
        for i in range(len(self.identities)):
            folder = self.root / IMAGES_DIR / f"{i:02d}"
            names = set(os.listdir(folder)) if folder.is_dir() else set()
            for s in range(self.num_samples):
                if f"{s:05d}.png" not in names or f"{s:05d}.lm.npy" not in names:
                    out.append((i, s))
        return out

    def count_finished(self) -> int:
        """Number of finished images (PNG and sidecar on disk)."""
        return len(self.identities) * self.num_samples - len(self.missing())

    def is_complete(self) -> bool:
        """True when every image and its landmarks are on disk."""
        return not self.missing()

    def landmarks(self) -> np.ndarray:
        """``(I, S, 68, 2)`` float32 pixel landmarks; NaN for unfinished images or no rig
        landmarks. Reads ``landmarks.npy`` when present, else the sidecars."""
        shape = (len(self.identities), self.num_samples, LANDMARK_COUNT, 2)
        path = self.root / LANDMARKS_NAME
        if path.is_file():
            data = np.load(path, allow_pickle=False)
            if data.shape != shape:
                raise DatasetError(f"{path}: shape {data.shape}, expected {shape}")
            return data.astype(np.float32, copy=False)
        out = np.full(shape, np.nan, dtype=np.float32)
        for i in range(shape[0]):
            for s in range(shape[1]):
                side = self.root / sidecar_relpath(i, s)
                if side.is_file():
                    out[i, s] = np.load(side, allow_pickle=False)
        return out

    def assemble_landmarks(self) -> Path:
        """Write ``landmarks.npy`` from the sidecars (call once the dataset is complete)."""
        missing = self.missing()
        if missing:
            raise DatasetError(
                f"{self.root}: {len(missing)} images are not rendered yet; finish the render first"
            )
        path = self.root / LANDMARKS_NAME
        if path.exists():
            path.unlink()  # stale copy from before; rebuilt from the sidecars below
        return atomic_save_npy(path, self.landmarks())

    def _check_index(self, identity: int, sample: int) -> None:
        if not 0 <= identity < len(self.identities):
            raise IndexError(f"identity {identity} out of range 0..{len(self.identities) - 1}")
        if not 0 <= sample < self.num_samples:
            raise IndexError(f"sample {sample} out of range 0..{self.num_samples - 1}")


def _remove_owned_files(root: Path) -> None:
    """Delete the files a dataset writes (never anything else the user keeps there)."""
    for name in (MANIFEST_NAME, POSES_NAME, LIBRARY_NAME, LANDMARKS_NAME):
        path = root / name
        if path.is_file():
            path.unlink()
    images = root / IMAGES_DIR
    if not images.is_dir():
        return
    for folder in images.iterdir():
        if not (folder.is_dir() and len(folder.name) == 2 and folder.name.isdigit()):
            continue
        for path in folder.iterdir():
            stem = path.name.split(".", 1)[0]
            if len(stem) == 5 and stem.isdigit() and path.name[5:] in (".png", ".lm.npy"):
                path.unlink()
