"""The rendered training-data folder: manifest schema, resume check and reader.

Layout of a dataset folder::

    manifest.json                 format "fpc-dataset", version 2 (see make_manifest)
    poses.npy                     (S, m) float32 shape-key weights, one row per sample
    library.npy                   (n, m) float32 weights of the pose library used
    images/<ii>/<sssss>.png       identity ii, sample sssss, (size, size) RGB
    images/<ii>/<sssss>.lm.npz    (68, 2) float32 landmark sidecar of that image
    landmarks.npz                 (I, S, 68, 2) float32, assembled once every image is done

The manifest carries its checksum and those of poses.npy and library.npy; the sidecars
and landmarks.npz carry their own (:func:`core.common.fileio.save_npz`). A damaged
sidecar or landmarks.npz is set aside (``.damaged``) and re-made by the next render.

Landmarks are in pixels, x right and y down, with (0, 0) the top-left *corner* of the
image (the centre of the top-left pixel is (0.5, 0.5)); NaN where a rig has no
landmarks. An image counts as finished only when its PNG and its sidecar both exist
(the sidecar is written second), so an interrupted render resumes exactly.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..common import fileio, integrity
from ..common.fileio import FormatError, read_json
from ..common.images import ImageError, read_png
from ..common.regions import LANDMARK_COUNT
from .spec import RigSpec

DATASET_FORMAT = "fpc-dataset"
DATASET_VERSION = 2  # 2: checksums; landmarks in checked .npz files
LANDMARKS_FORMAT = "fpc-dataset-landmarks"
MANIFEST_NAME = "manifest.json"
POSES_NAME = "poses.npy"
LIBRARY_NAME = "library.npy"
LANDMARKS_NAME = "landmarks.npz"
SIDECAR_SUFFIX = ".lm.npz"
IMAGES_DIR = "images"
RENDER_FIX = "re-run `fpc render-dataset` into this folder with the same options"
DATASET_FIX = "render the dataset again (`fpc render-dataset --overwrite`)"


# Manifest entries that do not define the dataset's content (ignored by the resume check).
_VOLATILE_KEYS = ("created_by", integrity.CHECKSUM_KEY, "arrays")


class DatasetError(ValueError):
    """A folder that is not a usable dataset, or a render that would clobber another one."""


def image_relpath(identity: int, sample: int) -> str:
    """``images/<ii>/<sssss>.png`` relative to the dataset folder."""
    return f"{IMAGES_DIR}/{identity:02d}/{sample:05d}.png"


def sidecar_relpath(identity: int, sample: int) -> str:
    """``images/<ii>/<sssss>.lm.npz``: the (68, 2) landmarks of one image."""
    return f"{IMAGES_DIR}/{identity:02d}/{sample:05d}{SIDECAR_SUFFIX}"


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
    """Build a version-2 manifest (:meth:`Dataset.create` adds the checksums).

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
            manifest = read_json(path, DATASET_FORMAT, DATASET_VERSION, DATASET_FIX)
        except fileio.DamagedFileError:
            raise
        except FormatError as exc:
            raise DatasetError(str(exc)) from exc
        for key in ("rig", "identities", "image_size", "samples", "arrays"):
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
            except (DatasetError, FormatError) as exc:
                if not overwrite:
                    raise DatasetError(
                        f"{exc}. Use --overwrite to replace it or choose another folder"
                    ) from exc
                old = None
            if old is not None:
                diff = manifest_differences(old.manifest, manifest)
                if not diff and old.manifest["arrays"].get(POSES_NAME) == integrity.digest(poses):
                    old._repair_arrays(poses, library_weights)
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
        manifest["arrays"] = {
            POSES_NAME: fileio.save_npy(root / POSES_NAME, poses),
            LIBRARY_NAME: fileio.save_npy(
                root / LIBRARY_NAME, np.asarray(library_weights, dtype=np.float32)
            ),
        }
        manifest = integrity.with_checksum(manifest)  # as Dataset.open reads it back
        fileio.write_json(root / MANIFEST_NAME, manifest)  # last: marks the folder as ours
        return cls(root, manifest)

    def _repair_arrays(self, poses: np.ndarray, library_weights: np.ndarray) -> None:
        """Rewrite a damaged poses.npy / library.npy whose content is known to be ``poses`` /
        ``library_weights`` (their checksums match the manifest's); the old file is set aside."""
        library = np.asarray(library_weights, dtype=np.float32)
        for name, array in ((POSES_NAME, poses), (LIBRARY_NAME, library)):
            try:
                self._load_npy(name)
            except (FormatError, DatasetError) as exc:
                if self.manifest["arrays"].get(name) != integrity.digest(array):
                    raise
                if (self.root / name).exists():
                    integrity.set_aside(self.root / name, f"{fileio.problem(exc)}; rewriting it")
                fileio.save_npy(self.root / name, array)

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
            poses = self._load_npy(POSES_NAME)
            expected = (self.num_samples, len(self.manifest["rig"]["key_names"]))
            if poses.shape != expected:
                raise DatasetError(f"{path}: shape {poses.shape}, expected {expected}")
            self._poses = poses.astype(np.float32, copy=False)
        return self._poses

    def library_weights(self) -> np.ndarray:
        """``(n, m)`` float32 weights of the pose library the samples were drawn from."""
        return self._load_npy(LIBRARY_NAME)

    def _load_npy(self, name: str) -> np.ndarray:
        checksum = self.manifest["arrays"].get(name, "")
        try:
            return fileio.load_npy(self.root / name, checksum, DATASET_FIX)
        except FileNotFoundError as exc:
            raise DatasetError(f"{self.root / name}: missing; {DATASET_FIX}") from exc

    def image_path(self, identity: int, sample: int) -> Path:
        """Path of the PNG of ``identity`` (index) in ``sample``."""
        self._check_index(identity, sample)
        return self.root / image_relpath(identity, sample)

    def sidecar_path(self, identity: int, sample: int) -> Path:
        """Path of the (68, 2) landmark sidecar of one image."""
        self._check_index(identity, sample)
        return self.root / sidecar_relpath(identity, sample)

    def load_image(self, identity: int, sample: int) -> np.ndarray:
        """``(H, W, 3)`` uint8 RGB image of ``identity`` in ``sample``. An unreadable image
        is set aside with its sidecar (so a re-run renders it again) and raises
        :class:`DatasetError` naming it and the fix."""
        path = self.image_path(identity, sample)
        try:
            return read_png(path)
        except ImageError as exc:
            raise self._damaged(identity, sample, str(exc).split(": ", 1)[-1]) from exc

    def write_sidecar(self, identity: int, sample: int, landmarks: np.ndarray) -> Path:
        """Store the ``(68, 2)`` pixel landmarks of one finished image (atomically), with
        the size and SHA-256 of its PNG (written first) for :meth:`check_image`."""
        landmarks = np.asarray(landmarks, dtype=np.float32)
        if landmarks.shape != (LANDMARK_COUNT, 2):
            raise ValueError(f"landmarks must be ({LANDMARK_COUNT}, 2), got {landmarks.shape}")
        image = self.image_path(identity, sample).read_bytes()
        arrays = {
            "landmarks": landmarks,
            "image_bytes": np.int64(len(image)),
            "image_sha256": np.frombuffer(hashlib.sha256(image).digest(), np.uint8),
        }
        path = self.sidecar_path(identity, sample)
        fileio.save_npz(path, arrays, LANDMARKS_FORMAT, DATASET_VERSION, False)
        return path

    def check_image(self, identity: int, sample: int) -> None:
        """Raise :class:`DatasetError` (naming the file and the fix, the image and its
        sidecar set aside so a re-run renders it again) unless the finished image's bytes
        match the size and SHA-256 its sidecar recorded. Sidecars of FPC before checksums
        record none: their images are checked by decoding them."""
        path = self.image_path(identity, sample)
        if not path.is_file():
            raise DatasetError(f"{path}: image missing; {RENDER_FIX} to render it again")
        try:
            arrays = fileio.load_npz(
                self.sidecar_path(identity, sample), LANDMARKS_FORMAT, DATASET_VERSION, RENDER_FIX
            )
        except FileNotFoundError as exc:
            raise DatasetError(f"{path}: not finished (no landmarks); {RENDER_FIX}") from exc
        except FormatError as exc:
            raise self._damaged(identity, sample, f"its landmarks: {fileio.problem(exc)}") from exc
        if "image_sha256" not in arrays:
            self.load_image(identity, sample)
            return
        data = path.read_bytes()
        if len(data) != int(arrays["image_bytes"]):
            raise self._damaged(
                identity, sample, f"{len(data)} bytes, {int(arrays['image_bytes'])} when rendered"
            )
        if hashlib.sha256(data).digest() != arrays["image_sha256"].tobytes():
            raise self._damaged(identity, sample, "its bytes changed since it was rendered")

    def _damaged(self, identity: int, sample: int, reason: str) -> DatasetError:
        """Set the image and its sidecar aside; the error that says so and how to fix it."""
        path = self.image_path(identity, sample)
        for part in (self.sidecar_path(identity, sample), path):
            if part.is_file():
                os.replace(part, integrity.damaged_path(part))
        return DatasetError(
            f"{path}: damaged ({reason}); set aside as {path.name}.damaged; {RENDER_FIX} to "
            "render it again"
        )

    def missing(self) -> list[tuple[int, int]]:
        """``(identity, sample)`` of every image not finished yet, identity-major order."""
        out = []
        for i in range(len(self.identities)):
            folder = self.root / IMAGES_DIR / f"{i:02d}"
            names = set(os.listdir(folder)) if folder.is_dir() else set()
            for s in range(self.num_samples):
                if f"{s:05d}.png" not in names or f"{s:05d}{SIDECAR_SUFFIX}" not in names:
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
        landmarks. Reads ``landmarks.npz`` when present, else the sidecars. A damaged
        landmarks.npz is set aside and the sidecars read instead; a damaged sidecar is set
        aside (its image then counts as not rendered) and raises :class:`DatasetError`."""
        shape = (len(self.identities), self.num_samples, LANDMARK_COUNT, 2)
        path = self.root / LANDMARKS_NAME
        if path.is_file():
            try:
                return self._read_landmarks(path, shape)
            except FormatError as exc:
                integrity.set_aside(
                    path, f"{fileio.problem(exc)}; reading the images' sidecars instead"
                )
        out = np.full(shape, np.nan, dtype=np.float32)
        damaged = []
        for i in range(shape[0]):
            for s in range(shape[1]):
                side = self.root / sidecar_relpath(i, s)
                if not side.is_file():
                    continue
                try:
                    out[i, s] = self._read_landmarks(side, shape[2:])
                except FormatError as exc:
                    integrity.set_aside(
                        side, f"{fileio.problem(exc)}; its image will be rendered again"
                    )
                    damaged.append(side)
        if damaged:
            raise DatasetError(
                f"{damaged[0]}: damaged, with {len(damaged) - 1} more landmark files; set "
                f"aside (.damaged); {RENDER_FIX} to render those images again"
            )
        return out

    @staticmethod
    def _read_landmarks(path: Path, shape: tuple[int, ...]) -> np.ndarray:
        arrays = fileio.load_npz(path, LANDMARKS_FORMAT, DATASET_VERSION, RENDER_FIX)
        fileio.check_arrays(path, arrays, {"landmarks": ("f", shape)}, RENDER_FIX)
        return arrays["landmarks"].astype(np.float32, copy=False)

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
        fileio.save_npz(path, {"landmarks": self.landmarks()}, LANDMARKS_FORMAT, DATASET_VERSION)
        return path

    def _check_index(self, identity: int, sample: int) -> None:
        if not 0 <= identity < len(self.identities):
            raise IndexError(f"identity {identity} out of range 0..{len(self.identities) - 1}")
        if not 0 <= sample < self.num_samples:
            raise IndexError(f"sample {sample} out of range 0..{self.num_samples - 1}")


def _remove_owned_files(root: Path) -> None:
    """Delete the files a dataset writes (never anything else the user keeps there)."""
    for name in (MANIFEST_NAME, POSES_NAME, LIBRARY_NAME, LANDMARKS_NAME, "landmarks.npy"):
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
            if (
                len(stem) == 5
                and stem.isdigit()
                and path.name[5:] in (".png", SIDECAR_SUFFIX, ".lm.npy")
            ):
                path.unlink()
