"""Rendering shape-key poses of identity rigs, with exact 2-D landmarks.

The camera is framed once on the target rig (:func:`frame_camera`) in the rig's *local*
frame and re-applied relative to every identity, so all images share one framing.
:class:`SceneRenderer` sets up engine, camera, lights and a black world for the
duration of a ``with`` block and restores the user's scene afterwards;
:func:`render_poses` is the one-call API for other tools (demo, library thumbnails).

Conventions: the face looks toward the object's local -Y with +Z up. Landmark pixels
are x right, y down, origin at the image's top-left corner (``core.dataset``).

One module because framing, the scene set-up and tear-down, and rendering share the
camera and the hidden-object state; the landmark projection that needs no render is
:mod:`.library`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import bpy
import numpy as np
from bpy_extras.object_utils import world_to_camera_view
from mathutils import Euler, Matrix, Vector

from ...core.common.fileio import atomic_output
from ...core.common.progress import Progress
from ...core.common.quiet import quiet_descriptor
from ...core.common.regions import LANDMARK_COUNT
from ...core.rig.spec import RigError
from ..bpy_io.landmarks import landmark_vertices
from ..bpy_io.rig import set_pose

ENGINES = {"workbench": "BLENDER_WORKBENCH", "cycles": "CYCLES"}
OWNED_PREFIX = "FPC_Render"
# Workbench anti-aliasing samples: "5" costs ~0.6x of Blender's default "8" per image.
WORKBENCH_AA = "5"
# Cycles sun lights: (name, pitch, yaw, strength, angular size), angles in degrees relative
# to the camera: a soft key from the upper right and a broad, almost frontal fill that
# reaches into the eye sockets (a side fill left the whites of the eyes in shadow).
CYCLES_LIGHTS = (("Key", -25.0, 35.0, 0.9, 20.0), ("Fill", -3.0, -10.0, 1.1, 30.0))
# Object types that put geometry in a render (attachments of an identity shown with it).
_GEOMETRY_TYPES = frozenset(
    ("MESH", "CURVE", "SURFACE", "META", "FONT", "CURVES", "POINTCLOUD", "VOLUME", "GREASEPENCIL")
)


@dataclass
class CameraFraming:
    """A camera described relative to an identity object.

    ``matrix_object`` is the camera-to-object transform (4x4, object-local units;
    Blender camera axes: looks down -Z, +Y up). ``lens_mm``/``sensor_mm`` give the
    horizontal field of view; images are square.
    """

    matrix_object: Matrix
    lens_mm: float = 85.0
    sensor_mm: float = 36.0
    clip_start: float = 0.01
    clip_end: float = 100.0

    def intrinsics(self, size: int) -> dict:
        """Pinhole intrinsics in pixels for a ``size`` x ``size`` image."""
        f = self.lens_mm / self.sensor_mm * size
        return {"fx": f, "fy": f, "cx": size / 2.0, "cy": size / 2.0}

    def to_dict(self, size: int) -> dict:
        """JSON-ready description for manifests."""
        return {
            **self.intrinsics(size),
            "lens_mm": float(self.lens_mm),
            "sensor_width_mm": float(self.sensor_mm),
            "clip_start": float(self.clip_start),
            "clip_end": float(self.clip_end),
            "matrix_object": [[round(float(v), 6) for v in row] for row in self.matrix_object],
            "axes": "Blender camera: looks down -Z, +Y up; pose relative to each identity",
        }

    def world_matrix(self, obj: bpy.types.Object) -> Matrix:
        """Camera-to-world for ``obj`` (scale removed, so the camera stays a rigid frame)."""
        loc, rot, _scale = (obj.matrix_world @ self.matrix_object).decompose()
        return Matrix.LocRotScale(loc, rot, None)


def basis_coords(obj: bpy.types.Object) -> np.ndarray:
    """``(V, 3)`` float32 rest (Basis) vertex positions in object-local units."""
    mesh = obj.data
    co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    return co.reshape(-1, 3)


def rig_landmarks(obj: bpy.types.Object) -> np.ndarray | None:
    """``(68,)`` vertex index per iBUG landmark of ``obj``, or None if it has none."""
    return landmark_vertices(obj.data)


def _key_deltas(obj: bpy.types.Object, key_names: Sequence[str], rows: np.ndarray | None):
    """``(len(key_names), P, 3)`` float32 offsets of the named shape keys from the keys they
    are relative to, at vertices ``rows`` (all when None); keys the mesh lacks give 0."""
    mesh = obj.data
    n = len(mesh.vertices)
    count = n if rows is None else len(rows)
    out = np.zeros((len(key_names), count, 3), dtype=np.float32)
    keys = mesh.shape_keys
    if keys is None:
        return out
    buf = np.empty(n * 3, dtype=np.float32)
    cache: dict[str, np.ndarray] = {}

    def coords(block) -> np.ndarray:
        if block.name not in cache:
            block.data.foreach_get("co", buf)
            co = buf.reshape(-1, 3)
            cache[block.name] = (co if rows is None else co[rows]).copy()
        return cache[block.name]

    for k, name in enumerate(key_names):
        block = keys.key_blocks.get(name)
        if block is None:
            continue
        base = block.relative_key if keys.use_relative else keys.reference_key
        if base is None or base == block or block.mute:
            continue  # Blender skips a muted key
        out[k] = coords(block) - coords(base)
        if block.vertex_group:  # a key limited by a vertex group (e.g. split left/right)
            out[k] *= _group_weights(obj, block.vertex_group, rows, n)[:, None]
    return out


def _group_weights(obj, group_name: str, rows: np.ndarray | None, n: int) -> np.ndarray:
    """``(P,)`` weights of vertex group ``group_name`` at ``rows`` (0 where unassigned)."""
    group = obj.vertex_groups.get(group_name)
    indices = range(n) if rows is None else [int(v) for v in rows]
    if group is None:
        return np.zeros(len(indices), np.float32)
    out = np.zeros(len(indices), np.float32)
    for i, v in enumerate(indices):
        try:
            out[i] = group.weight(v)
        except RuntimeError:  # the vertex is not in the group
            pass
    return out


def frame_points(
    target: bpy.types.Object, poses: np.ndarray | None = None, key_names: Sequence[str] = ()
) -> tuple[np.ndarray, bool]:
    """Object-local points the framing must keep in view, and whether they are landmarks.

    The points are the 68 landmarks (every vertex when the rig has none) in the rest
    pose, with each shape key alone at weight 1 (the per-key extremes, so e.g. a wide
    jawOpen keeps the chin in frame) and in every pose of ``poses`` (``(n, len(key_names))``
    weights, e.g. a pose library). Returns ``((P, 3) float32, has_landmarks)``.
    """
    co = basis_coords(target)
    idx = rig_landmarks(target)
    rows = None if idx is None else np.asarray(idx, dtype=np.int64)
    rest = co if rows is None else co[rows]
    keys = target.data.shape_keys
    all_keys = [kb.name for kb in keys.key_blocks[1:]] if keys is not None else []
    parts = [rest[None]]
    if all_keys:
        parts.append(rest[None] + _key_deltas(target, all_keys, rows))
    if poses is not None and len(key_names):
        weights = np.atleast_2d(np.asarray(poses, dtype=np.float32))
        if weights.shape[1] != len(key_names):
            raise ValueError(f"poses have {weights.shape[1]} columns for {len(key_names)} keys")
        deltas = _key_deltas(target, list(key_names), rows)
        parts.append(rest[None] + np.einsum("nk,kpc->npc", weights, deltas))
    return np.concatenate([p.reshape(-1, 3) for p in parts]), idx is not None


def frame_camera(
    target: bpy.types.Object,
    lens_mm: float = 85.0,
    margin: float = 1.4,
    poses: np.ndarray | None = None,
    key_names: Sequence[str] = (),
) -> CameraFraming:
    """Frame the target's face so that it stays in view in every expression.

    Centred on the box around :func:`frame_points` (the landmarks, or all vertices, in
    the rest pose, at every shape key's extreme, and in ``poses``), seen from local -Y;
    the square view spans ``margin`` times the box's larger side (x or z; ``margin``
    1.25 when the rig has no landmarks, as the vertices already include the whole
    head). It depends only on the target mesh (and ``poses``), so every caller framing
    the same rig gets the same camera.
    """
    if target is None or target.type != "MESH":
        raise RigError("frame_camera needs a mesh object")
    co = basis_coords(target)
    if len(co) == 0:
        raise RigError(f"{target.name}: mesh has no vertices to frame")
    pts, has_landmarks = frame_points(target, poses, key_names)
    if not has_landmarks:
        margin = 1.25
    lo, hi = pts.min(axis=0), pts.max(axis=0)
    centre = (lo + hi) / 2.0
    extent = max(float(hi[0] - lo[0]), float(hi[2] - lo[2]), 1e-6) * margin
    sensor_mm = 36.0
    half_fov = math.atan(sensor_mm / 2.0 / lens_mm)
    distance = extent / 2.0 / math.tan(half_fov)
    front = float(co[:, 1].min())
    # Look along +Y from in front of the face: rotate the camera's -Z onto +Y, +Y onto +Z.
    rot = Euler((math.pi / 2.0, 0.0, 0.0)).to_matrix().to_4x4()
    loc = Matrix.Translation(
        Vector((float(centre[0]), float(centre[1]) - distance, float(centre[2])))
    )
    depth = float(co[:, 1].max() - front)
    return CameraFraming(
        matrix_object=loc @ rot,
        lens_mm=lens_mm,
        sensor_mm=sensor_mm,
        clip_start=max(distance * 0.05, 1e-4),
        clip_end=distance + depth * 2.0 + extent * 4.0,
    )


class SceneRenderer:
    """Render identities of the current scene in poses; a context manager.

    On enter it switches the scene to the engine (``"workbench"``: studio light,
    material colours; ``"cycles"``: CPU, ``cycles_samples`` samples, no denoising, the
    sun lights of :data:`CYCLES_LIGHTS`), a black world, a square ``size`` image, adds
    its own camera and lights and hides every other object of the scene from the render
    (the user's lights, props, meshes that are not the identity shown; meshes parented
    under an identity show with it). On exit, also after an error or a cancel, it
    restores every setting, every object's ``hide_render`` and the identities'
    shape-key values, and removes what it added.
    """

    def __init__(
        self,
        objects: Sequence[bpy.types.Object],
        framing: CameraFraming,
        size: int = 256,
        engine: str = "workbench",
        cycles_samples: int = 16,
    ) -> None:
        if engine not in ENGINES:
            raise ValueError(f"engine must be one of {', '.join(ENGINES)}, not {engine!r}")
        if size < 8:
            raise ValueError(f"image size must be at least 8 px, not {size}")
        self.objects = list(objects)
        self.framing = framing
        self.size = int(size)
        self.engine = engine
        self.cycles_samples = int(cycles_samples)
        self.scene = bpy.context.scene
        self._saved: list[tuple[object, str, object]] = []
        self._added: list[bpy.types.ID] = []
        self._landmarks = [rig_landmarks(o) for o in self.objects]
        # Renderable descendants of each identity the user had visible in renders.
        self._attachments = [
            [
                c
                for c in o.children_recursive
                if c.type in _GEOMETRY_TYPES and not c.hide_render and c not in self.objects
            ]
            for o in self.objects
        ]
        self.camera: bpy.types.Object | None = None
        self.lights: list[bpy.types.Object] = []

    # -- setup / teardown ---------------------------------------------------------
    def _set(self, owner, attr: str, value) -> None:
        self._saved.append((owner, attr, getattr(owner, attr)))
        setattr(owner, attr, value)

    def __enter__(self) -> SceneRenderer:
        scene, r = self.scene, self.scene.render
        try:
            self._set(r, "engine", ENGINES[self.engine])
            self._set(r, "resolution_x", self.size)
            self._set(r, "resolution_y", self.size)
            self._set(r, "resolution_percentage", 100)
            self._set(r, "pixel_aspect_x", 1.0)
            self._set(r, "pixel_aspect_y", 1.0)
            self._set(r, "film_transparent", False)
            self._set(r, "use_file_extension", True)
            self._set(r, "filepath", r.filepath)
            self._set(r.image_settings, "file_format", "PNG")
            self._set(r.image_settings, "color_mode", "RGB")
            self._set(r.image_settings, "color_depth", "8")
            self._set(scene.view_settings, "view_transform", "Standard")
            self._set(scene.view_settings, "look", "None")
            self._set(scene.view_settings, "exposure", 0.0)
            self._set(scene.view_settings, "gamma", 1.0)
            shading = scene.display.shading
            self._set(shading, "light", "STUDIO")
            self._set(shading, "color_type", "MATERIAL")
            self._set(scene.display, "render_aa", WORKBENCH_AA)
            if self.engine == "cycles":
                self._set(scene.cycles, "device", "CPU")
                self._set(scene.cycles, "samples", self.cycles_samples)
                self._set(scene.cycles, "use_denoising", False)
                self._set(scene.cycles, "use_adaptive_sampling", False)
            world = bpy.data.worlds.new(f"{OWNED_PREFIX}World")
            self._added.append(world)
            world.color = (0.0, 0.0, 0.0)
            if world.node_tree is not None:
                for node in world.node_tree.nodes:
                    if node.type == "BACKGROUND":
                        node.inputs["Color"].default_value = (0.0, 0.0, 0.0, 1.0)
                        node.inputs["Strength"].default_value = 0.0
            self._set(scene, "world", world)
            self._add_camera()
            if self.engine == "cycles":
                self._add_lights()
            self._hide_scene_objects()
            for obj in self.objects:
                keys = obj.data.shape_keys
                if keys is not None:
                    for kb in keys.key_blocks:
                        self._set(kb, "value", kb.value)
            # Evaluate the new visibility once now: without it the first image of freshly
            # built meshes (never evaluated before) could come out empty in Workbench.
            bpy.context.view_layer.update()
        except BaseException:
            self.__exit__(None, None, None)
            raise
        return self

    def _hide_scene_objects(self) -> None:
        """Save every scene object's ``hide_render`` and hide all but our own camera and
        lights; :meth:`show` then unhides one identity and its attached meshes."""
        ours = {o.as_pointer() for o in self._added if isinstance(o, bpy.types.Object)}
        attached = [c for group in self._attachments for c in group]
        for obj in [*self.scene.objects, *self.objects, *attached]:
            if obj.as_pointer() not in ours:
                ours.add(obj.as_pointer())  # each object saved once, restored exactly
                try:
                    self._set(obj, "hide_render", True)
                except AttributeError:  # linked from a library: read-only, left as is
                    pass

    def _add_camera(self) -> None:
        data = bpy.data.cameras.new(f"{OWNED_PREFIX}Camera")
        self._added.append(data)
        data.lens = self.framing.lens_mm
        data.sensor_width = self.framing.sensor_mm
        data.sensor_fit = "HORIZONTAL"
        data.clip_start = self.framing.clip_start
        data.clip_end = self.framing.clip_end
        self.camera = bpy.data.objects.new(f"{OWNED_PREFIX}Camera", data)
        self._added.append(self.camera)
        self.scene.collection.objects.link(self.camera)
        self._set(self.scene, "camera", self.camera)

    def _add_lights(self) -> None:
        for name, pitch, yaw, strength, angle in CYCLES_LIGHTS:
            data = bpy.data.lights.new(f"{OWNED_PREFIX}{name}", type="SUN")
            self._added.append(data)
            data.energy = strength
            data.angle = math.radians(angle)
            obj = bpy.data.objects.new(f"{OWNED_PREFIX}{name}", data)
            self._added.append(obj)
            self.scene.collection.objects.link(obj)
            obj["fpc_offset"] = (math.radians(pitch), math.radians(yaw))
            self.lights.append(obj)

    def __exit__(self, exc_type, exc, tb) -> None:
        for owner, attr, value in reversed(self._saved):
            try:
                setattr(owner, attr, value)
            except (ReferenceError, AttributeError, TypeError):
                pass
        self._saved.clear()
        for idb in reversed(self._added):
            try:
                if isinstance(idb, bpy.types.Object):
                    bpy.data.objects.remove(idb)
                elif isinstance(idb, bpy.types.Camera):
                    bpy.data.cameras.remove(idb)
                elif isinstance(idb, bpy.types.Light):
                    bpy.data.lights.remove(idb)
                elif isinstance(idb, bpy.types.World):
                    bpy.data.worlds.remove(idb)
            except ReferenceError:
                pass
        self._added.clear()

    # -- rendering ----------------------------------------------------------------
    def show(self, index: int) -> None:
        """Show only identity ``index`` (and the meshes parented under it that the user
        renders, e.g. separate eyes or teeth) and put camera and lights in front of it.

        Everything else in the scene (other identities, the user's lights, props) stays
        hidden from the render while the renderer is active."""
        for j, obj in enumerate(self.objects):
            obj.hide_render = j != index
            for child in self._attachments[j]:
                child.hide_render = j != index
        cam_world = self.framing.world_matrix(self.objects[index])
        self.camera.matrix_world = cam_world
        loc, rot, _ = cam_world.decompose()
        for light in self.lights:
            pitch, yaw = light["fpc_offset"]
            offset = Euler((pitch, yaw, 0.0), "YXZ").to_matrix().to_4x4()
            light.matrix_world = Matrix.Translation(loc) @ rot.to_matrix().to_4x4() @ offset

    def render(
        self,
        index: int,
        weights: np.ndarray,
        key_names: Sequence[str],
        path: str | Path,
    ) -> np.ndarray:
        """Render identity ``index`` in pose ``weights`` (m,) to PNG ``path`` (atomically).

        Returns the ``(68, 2)`` float32 pixel landmarks (NaN if the rig has none).
        """
        obj = self.objects[index]
        self.show(index)
        set_pose(obj, weights, list(key_names))
        bpy.context.view_layer.update()
        landmarks = self.project_landmarks(index)
        with atomic_output(path) as tmp:
            self.scene.render.filepath = str(tmp)
            with quiet_descriptor(1):  # Blender's per-image "Saved: ..."
                bpy.ops.render.render(write_still=True)
            if not tmp.is_file():
                raise RuntimeError(f"{path}: Blender did not write the rendered image")
        return landmarks

    def project_landmarks(self, index: int) -> np.ndarray:
        """``(68, 2)`` pixel positions of identity ``index``'s landmarks as posed now."""
        out = np.full((LANDMARK_COUNT, 2), np.nan, dtype=np.float32)
        idx = self._landmarks[index]
        if idx is None:
            return out
        obj = self.objects[index]
        depsgraph = bpy.context.evaluated_depsgraph_get()
        evaluated = obj.evaluated_get(depsgraph)
        mesh = evaluated.to_mesh()
        try:
            world = evaluated.matrix_world
            for k, v in enumerate(idx):
                p = world_to_camera_view(self.scene, self.camera, world @ mesh.vertices[int(v)].co)
                out[k] = (p.x * self.size, (1.0 - p.y) * self.size)
        finally:
            evaluated.to_mesh_clear()
        return out


def render_poses(
    objects: Sequence[bpy.types.Object],
    weights: np.ndarray,
    key_names: Sequence[str],
    out_dir: str | Path,
    size: int = 256,
    engine: str = "workbench",
    camera: CameraFraming | None = None,
    progress: Progress | None = None,
    name_pattern: str = "{identity:02d}/{:05d}.png",
    cycles_samples: int = 16,
    skip_existing: bool = False,
) -> np.ndarray:
    """Render every pose on every object; the reusable entry point.

    Args:
        objects: identity meshes sharing ``key_names`` (hidden in turn while another one
            renders).
        weights: ``(T, m)`` shape-key weights in ``key_names`` order.
        out_dir: images go to ``out_dir / name_pattern.format(t, identity=i)``; use
            ``"{:05d}.png"`` for a single object.
        camera: framing shared by all objects; default ``frame_camera(objects[0])``.
        progress: ``core.progress.Progress``; ``step()`` after each image (it raises
            ``Cancelled`` when its ``should_cancel`` says so; finished images stay).
        skip_existing: keep images already on disk (their landmarks are re-projected
            without rendering).
    Returns:
        ``(len(objects), T, 68, 2)`` float32 landmark pixels (x right, y down; NaN for
        rigs without landmarks).
    """
    objects = list(objects)
    if not objects:
        raise ValueError("render_poses needs at least one object")
    weights = np.atleast_2d(np.asarray(weights, dtype=np.float32))
    if weights.shape[1] != len(key_names):
        raise ValueError(f"weights have {weights.shape[1]} columns for {len(key_names)} keys")
    paths = [
        [Path(out_dir) / name_pattern.format(t, identity=i) for t in range(len(weights))]
        for i in range(len(objects))
    ]
    if len({p for row in paths for p in row}) != len(objects) * len(weights):
        raise ValueError(f"name_pattern {name_pattern!r} gives several images the same file name")
    framing = camera or frame_camera(objects[0])
    out = np.full((len(objects), len(weights), LANDMARK_COUNT, 2), np.nan, dtype=np.float32)
    with SceneRenderer(objects, framing, size, engine, cycles_samples) as renderer:
        for i in range(len(objects)):
            for t, w in enumerate(weights):
                if skip_existing and paths[i][t].is_file():
                    renderer.show(i)
                    set_pose(objects[i], w, list(key_names))
                    bpy.context.view_layer.update()
                    out[i, t] = renderer.project_landmarks(i)
                else:
                    out[i, t] = renderer.render(i, w, key_names, paths[i][t])
                if progress is not None:
                    progress.step(message=paths[i][t].name)
    return out
