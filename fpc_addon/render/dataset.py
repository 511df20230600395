"""The training-data render job shared by ``fpc render-dataset`` and the UI's render job.

:class:`DatasetRender` resolves target, identities and pose library from the open
scene, draws the augmented poses (``core.poses.augment``), frames the camera once,
opens or resumes the dataset folder (``core.dataset.Dataset.create``) and then renders
the missing images one at a time (:meth:`DatasetRender.step`), so the CLI can loop and
the UI can render one image per timer tick.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import bpy
import numpy as np

from ...core.common.progress import Progress
from ...core.rig.dataset import Dataset, DatasetError, make_manifest
from ...core.rig.poses import augment
from ...core.rig.shards import block_missing, sample_block, shard_range, with_shard
from ...core.rig.spec import RigError
from ..bpy_io import rig as rig_io
from ..bpy_io.poses import BUILTIN, resolve_pose_library
from .framing import CameraFraming, check_in_frame, outside_image, project_points
from .landmark_positions import landmark_world_positions, needs_evaluation
from .scene import CYCLES_LIGHTS, ENGINES, WORKBENCH_AA, SceneRenderer, frame_camera, rig_landmarks

IDENTITY_PROP = "fpc_identity"
_LIGHT_FIELDS = ("name", "pitch_deg", "yaw_deg", "strength", "angle_deg")


@dataclass
class DatasetSettings:
    """Parameters of a dataset render (the CLI flags / panel fields)."""

    out_dir: str
    samples: int = 2000
    size: int = 256
    engine: str = "workbench"
    seed: int = 0
    noise: float = 0.15
    mirror_probability: float = 0.5
    poses: str = "builtin"
    identities: list[str] | None = None
    target: str | None = None
    overwrite: bool = False
    cycles_samples: int = 16
    shard: tuple[int, int] | None = None  # (I, N): render only shard I of N (1-based)

    def check(self) -> None:
        """Raise ValueError for out-of-range settings."""
        if self.samples < 1:
            raise ValueError(f"samples must be at least 1, not {self.samples}")
        if not 32 <= self.size <= 4096:
            raise ValueError(f"image size must be 32..4096 px, not {self.size}")
        if self.engine not in ENGINES:
            raise ValueError(f"engine must be one of {', '.join(ENGINES)}, not {self.engine!r}")
        if not 0.0 <= self.mirror_probability <= 1.0:
            raise ValueError("mirror probability must be in [0, 1]")
        if not 0.0 <= self.noise <= 1.0:
            raise ValueError("noise must be in [0, 1]")
        if not str(self.out_dir).strip():
            raise ValueError("no output folder given: choose where the dataset is written")
        if self.shard is not None:
            shard_range(*self.shard, self.samples)  # ValueError for a bad I/N


def _identity_camera(framing: CameraFraming, size: int) -> dict:
    """The manifest's per-identity camera: relative to that identity object."""
    full = framing.to_dict(size)
    return {k: full[k] for k in ("matrix_object", "clip_start", "clip_end")}


def normalise_pose_spec(spec: str) -> str:
    """``spec`` with a pose-library file path made absolute and resolved.

    ``"builtin"`` and Action names are kept; ``lib.json``, ``./lib.json``, ``//lib.json``
    (relative to the .blend) and ``/abs/lib.json`` naming one file all give the same
    string, so the resume check sees the same parameters.
    """
    spec = (spec or "").strip()
    if not spec or spec == BUILTIN or spec in bpy.data.actions:
        return spec
    path = Path(bpy.path.abspath(spec))
    if spec.lower().endswith(".json") or path.is_file():
        return str(path.expanduser().resolve())
    return spec


def find_target(scene: bpy.types.Scene, name: str | None = None) -> bpy.types.Object:
    """The target rig: ``name``, else the mesh with custom prop ``fpc_identity == 0``,
    else the first mesh with shape keys."""
    if name:
        obj = scene.objects.get(name)
        if obj is None:
            meshes = ", ".join(o.name for o in scene.objects if o.type == "MESH") or "none"
            raise RigError(f"target rig {name!r}: no such object in the scene (meshes: {meshes})")
        rig_io.shape_key_names(obj)  # clear error for a non-mesh or a mesh without keys
        return obj
    candidates = [o for o in scene.objects if rig_io.has_shape_keys(o)]
    for obj in candidates:
        if obj.get(IDENTITY_PROP) == 0:
            return obj
    if not candidates:
        raise RigError(
            "the scene has no mesh with shape keys: add a rig (a mesh with a Basis and one shape key per expression) or open a .blend that has one"
        )
    return candidates[0]


def find_dataset_identities(
    scene: bpy.types.Scene, target: bpy.types.Object, names: list[str] | None = None
) -> list[bpy.types.Object]:
    """Named identities (checked against the target's keys), or every matching mesh."""
    if not names:
        return rig_io.find_identities(scene, target)
    objects = []
    for name in names:
        obj = scene.objects.get(name)
        if obj is None:
            raise RigError(f"identity {name!r}: no such object in the scene")
        if obj not in objects:
            objects.append(obj)
    for obj in objects:
        rig_io.shape_key_names(obj)
    rig_io.check_identities(target, objects)
    return objects


def default_identity_names(scene: bpy.types.Scene) -> list[str]:
    """Names of the identities a render would use with no explicit list ([] if none)."""
    try:
        return [o.name for o in find_dataset_identities(scene, find_target(scene))]
    except (RigError, ValueError):
        return []


class DatasetRender:
    """A prepared, resumable dataset render in the current scene.

    After construction ``dataset`` is open and ``pending`` lists the ``(identity,
    sample)`` images still to render; use it as a context manager around
    :meth:`step` calls (that sets up camera, lights and engine and restores the scene).
    """

    def __init__(self, scene: bpy.types.Scene, settings: DatasetSettings) -> None:
        settings.check()
        if scene != bpy.context.scene:
            raise ValueError(f"{scene.name}: make it the active scene before rendering it")
        self.settings = settings
        self.target = find_target(scene, settings.target)
        self.objects = find_dataset_identities(scene, self.target, settings.identities)
        self.rig = rig_io.rig_spec_from_object(self.target)
        self.pose_spec = normalise_pose_spec(settings.poses)
        self.library, self.unknown_keys = resolve_pose_library(self.pose_spec, self.rig.key_names)
        self.poses, self.recipes = augment(
            self.library.weights,
            self.rig,
            settings.samples,
            seed=settings.seed,
            noise=settings.noise,
            mirror_probability=settings.mirror_probability,
        )
        # Every identity framed on its own; the manifest's "camera" is the target's.
        self.framings = [frame_camera(o) for o in self.objects]
        if self.target in self.objects:
            self.framing = self.framings[self.objects.index(self.target)]
        else:
            self.framing = frame_camera(self.target)
        self._check_frames()  # before any file is written
        identities = [
            {
                "name": o.name,
                "has_landmarks": rig_landmarks(o) is not None,
                "camera": _identity_camera(f, settings.size),
            }
            for o, f in zip(self.objects, self.framings, strict=True)
        ]
        if settings.engine == "cycles":
            lights = [dict(zip(_LIGHT_FIELDS, light, strict=True)) for light in CYCLES_LIGHTS]
            render = {"cycles_samples": settings.cycles_samples, "sun_lights": lights}
        else:
            render = {"workbench_aa": WORKBENCH_AA, "lighting": "studio, material colour"}
        manifest = make_manifest(
            self.rig,
            identities,
            settings.size,
            settings.engine,
            {**self.framing.to_dict(settings.size), "target": self.target.name},
            {
                "source": self.library.source,
                "spec": self.pose_spec,
                "pose_names": list(self.library.names),
                "weights_file": "library.npy",
                "unknown_keys": list(self.unknown_keys),
            },
            settings.seed,
            settings.noise,
            settings.mirror_probability,
            self.recipes,
            render,
        )
        manifest["created_by"] = {"tool": "fpc render-dataset", "time": time.time()}
        if settings.shard is not None:
            manifest = with_shard(manifest, *settings.shard)
        self.out_dir = Path(bpy.path.abspath(settings.out_dir))
        self.dataset = Dataset.create(
            self.out_dir, manifest, self.poses, self.library.weights, settings.overwrite
        )
        self.pending = block_missing(self.dataset)
        self.total = len(self.objects) * len(sample_block(self.dataset.manifest))
        self.rendered = 0
        self._renderer: SceneRenderer | None = None

    @property
    def done(self) -> int:
        """Images finished on disk (including those from earlier runs)."""
        return self.total - len(self.pending)

    def __enter__(self) -> DatasetRender:
        self._renderer = SceneRenderer(
            self.objects,
            self.framings,
            self.settings.size,
            self.settings.engine,
            self.settings.cycles_samples,
            check_frame=True,
        ).__enter__()
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if self._renderer is not None:
            self._renderer.__exit__(exc_type, exc, tb)
            self._renderer = None

    def step(self) -> tuple[int, int] | None:
        """Render the next missing image and its landmark sidecar; None when all are done."""
        if not self.pending:
            return None
        if self._renderer is None:
            raise RuntimeError("DatasetRender.step() outside its `with` block")
        i, s = self.pending[0]
        landmarks = self._renderer.render(
            i, self.poses[s], self.rig.key_names, self.dataset.image_path(i, s), self.describe(i, s)
        )
        self.dataset.write_sidecar(i, s, landmarks)  # second: marks the image as finished
        self.pending.pop(0)
        self.rendered += 1
        return i, s

    def _check_frames(self) -> None:
        """Raise :class:`FramingError` for the first sample (of this shard) whose landmarks
        leave the image on an identity posed in numpy (no modifiers; microseconds a pose).
        Identities with modifiers are checked image by image as they render."""
        block = range(self.settings.samples)
        if self.settings.shard is not None:
            block = range(*shard_range(*self.settings.shard, self.settings.samples))
        size = self.settings.size
        for i, obj in enumerate(self.objects):
            if needs_evaluation(obj) or rig_landmarks(obj) is None:
                continue
            world = landmark_world_positions([obj], self.poses[block], self.rig.key_names)[0]
            pixels, depth = project_points(world, self.framings[i], obj, size)
            bad = outside_image(pixels, depth, size).any(axis=-1)
            if bad.any():
                t = int(np.argmax(bad))
                check_in_frame(pixels[t], depth[t], size, self.describe(i, block[t]))

    def describe(self, identity: int, sample: int) -> str:
        """``identity 1 'Head_01', sample 7 (upper 'smile', lower 'jaw', mirrored)``."""
        recipe = self.recipes[sample]
        names = self.library.names
        flips = [h for h in ("upper", "lower") if recipe.get(f"mirror_{h}")]
        return (
            f"identity {identity} {self.objects[identity].name!r}, sample {sample} (upper "
            f"{names[recipe['upper']]!r}, lower {names[recipe['lower']]!r}"
            f"{', mirrored ' + ' and '.join(flips) if flips else ''})"
        )

    def finish(self) -> Path:
        """Assemble ``landmarks.npz`` once every image is on disk."""
        return self.dataset.assemble_landmarks()

    def run(
        self,
        on_update: Callable[[int, int, str], None] | None = None,
        should_cancel: Callable[[], bool] | None = None,
    ) -> int:
        """Render everything still missing; returns how many images this call rendered.

        Raises ``core.progress.Cancelled`` when ``should_cancel()`` turns true (after
        the current image; finished images stay and the next run resumes).
        """
        progress = Progress(self.total, on_update, should_cancel, done=self.done)
        if on_update is not None:
            on_update(progress.done, self.total, "resuming" if progress.done else "")
        with self:
            while self.pending:
                i, s = self.step()
                progress.step(message=f"identity {i} sample {s}")
        if self.settings.shard is None:  # a shard keeps its sidecars: merge-dataset assembles
            self.finish()
        return self.rendered


_STATUS_CACHE: dict[str, tuple[float, str]] = {}


def disk_status(out_dir: str, max_age: float = 2.0) -> str:
    """``"n of N images on disk"`` for the panel (cached ``max_age`` seconds per folder)."""
    now = time.monotonic()
    hit = _STATUS_CACHE.get(out_dir)
    if hit is not None and now - hit[0] < max_age:
        return hit[1]
    root = Path(bpy.path.abspath(out_dir)) if out_dir else None
    if root is None or not root.is_dir():
        text = "no dataset yet"
    else:
        try:
            ds = Dataset.open(root)
            total = len(ds.identities) * len(sample_block(ds.manifest))
            text = f"{total - len(block_missing(ds))} of {total} images on disk"
            if ds.manifest.get("shard"):
                text += f" (shard {ds.manifest['shard']['index']}/{ds.manifest['shard']['count']})"
        except DatasetError:
            text = "folder holds no FPC dataset"
    _STATUS_CACHE[out_dir] = (now, text)
    return text
