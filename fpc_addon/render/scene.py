"""Rendering shape-key poses of identity rigs, with exact 2-D landmarks.

Each identity is framed on its own (:func:`.framing.frame_camera`; one framing can also
be shared). :class:`SceneRenderer` sets up engine, camera, lights and a black world for
the duration of a ``with`` block, shows one identity at a time and restores the user's
scene afterwards; :func:`render_poses` is the one-call API for other tools (demo,
library thumbnails).

Conventions: the face looks toward the object's local -Y with +Z up. Landmark pixels
are x right, y down, origin at the image's top-left corner (``core.dataset``).

One module because the scene set-up and tear-down and rendering share the camera and
the hidden-object state; the framing is :mod:`.framing`, the landmark positions
:mod:`.landmark_positions` and the projection that needs no render :mod:`.library`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import bpy
import numpy as np
from mathutils import Euler, Matrix

from ...core.common.fileio import atomic_output
from ...core.common.progress import Progress
from ...core.common.quiet import quiet_descriptor
from ...core.common.regions import LANDMARK_COUNT
from ..bpy_io.rig import set_matching_keys, set_pose
from .framing import (
    CameraFraming,
    FramingError,
    check_in_frame,
    frame_camera,
    framings_for,
    project_points,
    rendered_children,
)
from .landmark_positions import (
    basis_coords,
    evaluated_landmarks,
    rig_landmarks,
    viewport_as_render,
    visibility_changes,
)

# Re-exported: other modules and tools import these from here.
__all__ = [
    "CYCLES_LIGHTS",
    "ENGINES",
    "WORKBENCH_AA",
    "CameraFraming",
    "FramingError",
    "SceneRenderer",
    "basis_coords",
    "frame_camera",
    "render_poses",
    "rig_landmarks",
]

ENGINES = {"workbench": "BLENDER_WORKBENCH", "cycles": "CYCLES"}
OWNED_PREFIX = "FPC_Render"
# Workbench anti-aliasing samples: "5" costs ~0.6x of Blender's default "8" per image.
WORKBENCH_AA = "5"
# Cycles sun lights: (name, pitch, yaw, strength, angular size), angles in degrees relative
# to the camera: a soft key from the upper right and a broad, almost frontal fill that
# reaches into the eye sockets (a side fill left the whites of the eyes in shadow).
CYCLES_LIGHTS = (("Key", -25.0, 35.0, 0.9, 20.0), ("Fill", -3.0, -10.0, 1.1, 30.0))
# RenderSettings flags that burn in (use_stamp) or write metadata into the image files.
_STAMP_FLAGS = tuple(
    f"use_stamp{suffix}"
    for suffix in (
        "", "_camera", "_date", "_filename", "_frame", "_frame_range", "_hostname", "_lens",
        "_marker", "_memory", "_note", "_render_time", "_scene", "_sequencer_strip", "_time",
    )
)  # fmt: skip


class SceneRenderer:
    """Render identities of the current scene in poses; a context manager.

    On enter it switches the scene to the engine (``"workbench"``: studio light,
    material colours; ``"cycles"``: CPU, ``cycles_samples`` samples, no denoising, the
    sun lights of :data:`CYCLES_LIGHTS`), a black world, a square ``size`` image, adds
    its own camera and lights and hides every other object of the scene from the render
    (the user's lights, props, meshes that are not the identity shown; meshes parented
    under an identity show with it). An identity disabled in viewports or in a collection
    hidden from renders is shown for its images; one in a collection excluded from the
    view layer is refused.
    Modifiers are evaluated with their render settings, so the landmarks are those of
    the rendered mesh. ``framing`` is one :class:`CameraFraming` per object, one shared
    by all, or None (each object framed on its own); with ``check_frame`` a render whose
    landmarks fall outside the image raises :class:`FramingError` before anything is
    written. On exit, also after an error or a cancel, it restores every setting, every
    object's ``hide_render`` and the identities' shape-key values, and removes what it
    added.
    """

    def __init__(
        self,
        objects: Sequence[bpy.types.Object],
        framing: CameraFraming | Sequence[CameraFraming] | None,
        size: int = 256,
        engine: str = "workbench",
        cycles_samples: int = 16,
        check_frame: bool = False,
    ) -> None:
        if engine not in ENGINES:
            raise ValueError(f"engine must be one of {', '.join(ENGINES)}, not {engine!r}")
        if size < 8:
            raise ValueError(f"image size must be at least 8 px, not {size}")
        self.objects = list(objects)
        if not self.objects:
            raise ValueError("SceneRenderer needs at least one object to render")
        self.framings = framings_for(self.objects, framing)
        self.framing = self.framings[0]
        self.check_frame = bool(check_frame)
        self.size = int(size)
        self.engine = engine
        self.cycles_samples = int(cycles_samples)
        self.scene = bpy.context.scene
        self._saved: list[tuple[object, str, object]] = []
        self._added: list[bpy.types.ID] = []
        self._landmarks = [rig_landmarks(o) for o in self.objects]
        # Renderable descendants of each identity the user had visible in renders.
        self._attachments = [
            [c for c in rendered_children(o) if c not in self.objects] for o in self.objects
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
            # No metadata in the PNGs (render time, date, temp file name, host): the same
            # pose gives the same bytes on any machine, so farm shards merge exactly.
            for flag in _STAMP_FLAGS:
                if hasattr(r, flag):
                    self._set(r, flag, False)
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
            for obj in [*self.objects, *(c for group in self._attachments for c in group)]:
                for owner, attr, value in visibility_changes(obj):
                    self._set(owner, attr, value)
            for owner, attr, value in viewport_as_render(self.objects):
                self._set(owner, attr, value)
            for obj in [*self.objects, *(c for group in self._attachments for c in group)]:
                keys = obj.data.shape_keys if obj.type == "MESH" else None
                if keys is not None:
                    self._pause_key_animation(keys)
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

    def _pause_key_animation(self, keys: bpy.types.Key) -> None:
        """Switch off what would overwrite the posed shape-key values at render time: the
        shape keys' Action (and its slot), NLA strips and drivers (all restored on exit).
        The render evaluates animation afresh, so an animated rig (after Apply Animation)
        would otherwise render its animated frame instead of the training pose."""
        anim = keys.animation_data
        if anim is None:
            return
        if anim.action is not None:
            if hasattr(anim, "action_slot"):  # Blender 4.4+: restore the slot after the action
                self._set(anim, "action_slot", anim.action_slot)
            self._set(anim, "action", None)
        if anim.use_nla:
            self._set(anim, "use_nla", False)
        for driver in anim.drivers:
            if driver.data_path.startswith("key_blocks") and not driver.mute:
                self._set(driver, "mute", True)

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
        framing = self.framings[index]
        data = self.camera.data
        data.lens, data.sensor_width = framing.lens_mm, framing.sensor_mm
        data.clip_start, data.clip_end = framing.clip_start, framing.clip_end
        cam_world = framing.world_matrix(self.objects[index])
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
        what: str | None = None,
    ) -> np.ndarray:
        """Render identity ``index`` in pose ``weights`` (m,) to PNG ``path`` (atomically).

        Returns the ``(68, 2)`` float32 pixel landmarks (NaN if the rig has none). With
        ``check_frame``, landmarks outside the image raise :class:`FramingError` naming
        ``what`` (default: the object and the image file) and no image is written.
        """
        obj = self.objects[index]
        self.show(index)
        self.pose(index, weights, key_names)
        landmarks, depth = self._project(index)
        if self.check_frame:
            check_in_frame(landmarks, depth, self.size, what or f"{obj.name}, {Path(path).name}")
        with atomic_output(path) as tmp:
            self.scene.render.filepath = str(tmp)
            with quiet_descriptor(1):  # Blender's per-image "Saved: ..."
                bpy.ops.render.render(write_still=True)
            if not tmp.is_file():
                raise RuntimeError(f"{path}: Blender did not write the rendered image")
        return landmarks

    def pose(self, index: int, weights: np.ndarray, key_names: Sequence[str]) -> None:
        """Set identity ``index`` to ``weights`` ``(m,)``, and its attached objects that
        have some of those keys (eyes, teeth), and evaluate the scene."""
        set_pose(self.objects[index], weights, list(key_names))
        for child in self._attachments[index]:
            set_matching_keys(child, weights, list(key_names))
        bpy.context.view_layer.update()

    def project_landmarks(self, index: int) -> np.ndarray:
        """``(68, 2)`` pixel positions of identity ``index``'s landmarks as posed now."""
        return self._project(index)[0]

    def _project(self, index: int) -> tuple[np.ndarray, np.ndarray]:
        """Pixels ``(68, 2)`` and depths ``(68,)`` of identity ``index``'s landmarks."""
        idx = self._landmarks[index]
        if idx is None:
            nan = np.full((LANDMARK_COUNT, 2), np.nan, dtype=np.float32)
            return nan, np.full(LANDMARK_COUNT, np.nan)
        obj = self.objects[index]
        world = evaluated_landmarks(obj, np.asarray(idx, np.int64))
        return project_points(world, self.framings[index], obj, self.size)


def render_poses(
    objects: Sequence[bpy.types.Object],
    weights: np.ndarray,
    key_names: Sequence[str],
    out_dir: str | Path,
    size: int = 256,
    engine: str = "workbench",
    camera: CameraFraming | Sequence[CameraFraming] | None = None,
    progress: Progress | None = None,
    name_pattern: str = "{identity:02d}/{:05d}.png",
    cycles_samples: int = 16,
    skip_existing: bool = False,
    check_frame: bool = False,
) -> np.ndarray:
    """Render every pose on every object; the reusable entry point.

    Args:
        objects: identity meshes sharing ``key_names`` (hidden in turn while another one
            renders).
        weights: ``(T, m)`` shape-key weights in ``key_names`` order.
        out_dir: images go to ``out_dir / name_pattern.format(t, identity=i)``; use
            ``"{:05d}.png"`` for a single object.
        camera: one framing shared by all objects (placed relative to each), one per
            object, or None: every object framed on its own (``frame_camera``).
        progress: ``core.progress.Progress``; ``step()`` after each image (it raises
            ``Cancelled`` when its ``should_cancel`` says so; finished images stay).
        skip_existing: keep images already on disk (their landmarks are re-projected
            without rendering).
        check_frame: raise :class:`FramingError` for a pose whose landmarks leave the
            image (before rendering it).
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
    framings = framings_for(objects, camera)
    out = np.full((len(objects), len(weights), LANDMARK_COUNT, 2), np.nan, dtype=np.float32)
    with SceneRenderer(objects, framings, size, engine, cycles_samples, check_frame) as renderer:
        for i in range(len(objects)):
            for t, w in enumerate(weights):
                if skip_existing and paths[i][t].is_file():
                    renderer.show(i)
                    renderer.pose(i, w, key_names)
                    out[i, t] = renderer.project_landmarks(i)
                else:
                    out[i, t] = renderer.render(i, w, key_names, paths[i][t])
                if progress is not None:
                    progress.step(message=paths[i][t].name)
    return out
