"""Where an identity's 68 landmark vertices are, in world space, in any shape-key pose.

Shared by the camera framing (:mod:`.framing`), the renderer's exact landmarks
(:mod:`.scene`) and the projection without a render (:mod:`.library`), so all three see
the same points: the mesh as Blender renders it (modifiers with their *render* settings:
armature, subdivision at its render level, ...), placed by the object's evaluated world
matrix (parents, constraints). A mesh without modifiers is posed in numpy (shape keys at
the 68 vertices, microseconds a pose); any other is posed and evaluated by Blender.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager

import bpy
import numpy as np

from ...core.common.regions import LANDMARK_COUNT
from ...core.rig.spec import RigError
from ..bpy_io.landmarks import ATTRIBUTE, landmark_vertices
from ..bpy_io.rig import set_pose

# Modifier settings whose viewport value differs from the render value: the depsgraph
# Python reads is the viewport's, so these are set to the render values while evaluating.
_LEVEL_ATTRS = {"SUBSURF": ("levels", "render_levels"), "MULTIRES": ("levels", "render_levels")}


def basis_coords(obj: bpy.types.Object) -> np.ndarray:
    """``(V, 3)`` float32 rest (Basis) vertex positions in object-local units."""
    mesh = obj.data
    co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    return co.reshape(-1, 3)


def rig_landmarks(obj: bpy.types.Object) -> np.ndarray | None:
    """``(68,)`` vertex index per iBUG landmark of ``obj``, or None if it has none."""
    return landmark_vertices(obj.data)


def key_deltas(obj: bpy.types.Object, key_names: Sequence[str], rows: np.ndarray | None):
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


def needs_evaluation(obj: bpy.types.Object) -> bool:
    """True when the rendered geometry of ``obj`` depends on modifiers (not only keys)."""
    return any(m.show_render for m in obj.modifiers)


def viewport_as_render(objects: Sequence[bpy.types.Object]) -> list[tuple[object, str, object]]:
    """``(owner, attribute, value)`` changes that make the viewport evaluation of
    ``objects`` give the rendered geometry (modifier visibility and subdivision levels),
    with subdivision on the CPU: with GPU subdivision the first Workbench image of a
    subdivided head differed from later ones of the same pose (one level, a few pixels),
    so shards rendered elsewhere would not merge byte-identical."""
    changes: list[tuple[object, str, object]] = []
    system = bpy.context.preferences.system
    if getattr(system, "use_gpu_subdivision", False):
        changes.append((system, "use_gpu_subdivision", False))
    for obj in objects:
        for mod in obj.modifiers:
            if mod.show_viewport != mod.show_render:
                changes.append((mod, "show_viewport", mod.show_render))
            attrs = _LEVEL_ATTRS.get(mod.type)
            if attrs and getattr(mod, attrs[0]) != getattr(mod, attrs[1]):
                changes.append((mod, attrs[0], getattr(mod, attrs[1])))
    return changes


class SavedSettings:
    """Set attributes now, put every one back (in reverse order) on :meth:`restore`."""

    def __init__(self) -> None:
        self._saved: list[tuple[object, str, object]] = []

    def set(self, owner, attr: str, value) -> None:
        """Remember ``owner.attr`` and set it to ``value``."""
        self._saved.append((owner, attr, getattr(owner, attr)))
        setattr(owner, attr, value)

    @property
    def changed(self) -> bool:
        """Whether anything is set (and not restored yet)."""
        return bool(self._saved)

    def restore(self) -> None:
        """Undo every :meth:`set`, newest first (objects deleted meanwhile are skipped)."""
        for owner, attr, value in reversed(self._saved):
            try:
                setattr(owner, attr, value)
            except (ReferenceError, AttributeError, TypeError):
                pass
        self._saved.clear()


def _layer_paths(layer: bpy.types.LayerCollection, obj: bpy.types.Object, path=()):
    """Every chain of layer collections from below the view layer's root to one holding
    ``obj``."""
    for child in layer.children:
        here = (*path, child)
        if obj.name in child.collection.objects:
            yield here
        yield from _layer_paths(child, obj, here)


def visibility_changes(obj: bpy.types.Object) -> list[tuple[object, str, object]]:
    """``(owner, attribute, value)`` changes that let Blender evaluate and render ``obj``:
    the object and one chain of its collections enabled in viewports (a mesh disabled in
    viewports is not evaluated, and renders black) and shown in renders. Raises RigError
    for an object whose every collection is excluded from the view layer."""
    changes: list[tuple[object, str, object]] = []
    if obj.hide_viewport:
        changes.append((obj, "hide_viewport", False))
    scene, view_layer = bpy.context.scene, bpy.context.view_layer
    if obj.name in scene.collection.objects:
        return changes
    paths = list(_layer_paths(view_layer.layer_collection, obj))
    usable = [p for p in paths if not any(lc.exclude for lc in p)]
    if not usable:
        names = ", ".join(sorted({p[-1].name for p in paths})) or "none in this scene"
        raise RigError(
            f"{obj.name}: its collection ({names}) is excluded from view layer "
            f"{view_layer.name!r}, so it cannot be rendered; tick the collection's checkbox "
            "in the Outliner or leave this identity out"
        )
    for lc in usable[0]:
        if lc.hide_viewport:
            changes.append((lc, "hide_viewport", False))
        for attr in ("hide_render", "hide_viewport"):
            if getattr(lc.collection, attr):
                changes.append((lc.collection, attr, False))
    return changes


@contextmanager
def evaluable(objects: Sequence[bpy.types.Object]) -> Iterator[None]:
    """While the block runs, ``objects`` are evaluated as they render (enabled in
    viewports, modifiers at their render settings); everything is put back after."""
    saved = SavedSettings()
    try:
        for obj in objects:
            for owner, attr, value in [*visibility_changes(obj), *viewport_as_render([obj])]:
                saved.set(owner, attr, value)
        if saved.changed:
            bpy.context.view_layer.update()
        yield
    finally:
        changed = saved.changed
        saved.restore()
        if changed:
            bpy.context.view_layer.update()


def world_matrix(obj: bpy.types.Object) -> np.ndarray:
    """``(4, 4)`` float64 evaluated object-to-world matrix (parents and constraints)."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    return np.array(obj.evaluated_get(depsgraph).matrix_world, np.float64)


def to_world(local: np.ndarray, matrix: np.ndarray) -> np.ndarray:
    """Object-local points ``(..., 3)`` -> world ``(..., 3)`` float64 through ``matrix``."""
    return np.asarray(local, np.float64) @ matrix[:3, :3].T + matrix[:3, 3]


def evaluated_landmarks(obj: bpy.types.Object, rows: np.ndarray) -> np.ndarray:
    """``(68, 3)`` world positions of vertices ``rows`` of ``obj`` as evaluated now.

    Modifiers that keep the original vertices first (armature, subdivision, displace)
    are followed; one that reorders or drops them is refused with its name."""
    depsgraph = bpy.context.evaluated_depsgraph_get()
    evaluated = obj.evaluated_get(depsgraph)
    mesh = evaluated.to_mesh()
    try:
        n = len(mesh.vertices)
        co = np.empty(n * 3, np.float32)
        mesh.vertices.foreach_get("co", co)
        attr = mesh.attributes.get(ATTRIBUTE)
        follows = n > int(rows.max())
        if follows and attr is not None and attr.domain == "POINT" and attr.data_type == "INT":
            values = np.empty(n, np.int32)
            attr.data.foreach_get("value", values)
            follows = np.array_equal(values[rows], np.arange(LANDMARK_COUNT))
        if not follows:
            mods = ", ".join(m.name for m in obj.modifiers if m.show_render) or "none"
            raise RigError(
                f"{obj.name}: its modifiers ({mods}) reorder or remove the mesh's vertices, so "
                f"the {ATTRIBUTE} landmark vertices cannot be followed; move such a modifier "
                "below the others, apply it, or disable it for renders"
            )
        return to_world(co.reshape(-1, 3)[rows], np.array(evaluated.matrix_world, np.float64))
    finally:
        evaluated.to_mesh_clear()


def landmark_world_positions(
    objects: Sequence[bpy.types.Object], weights: np.ndarray, key_names: Sequence[str]
) -> np.ndarray:
    """``(len(objects), T, 68, 3)`` float64 world landmark positions of every pose
    (``(T, m)`` weights over ``key_names``) on every object; NaN without landmarks.

    The shape-key values of objects posed through Blender are put back afterwards."""
    weights = np.atleast_2d(np.asarray(weights, np.float32))
    if weights.shape[1] != len(key_names):
        raise ValueError(f"weights have {weights.shape[1]} columns for {len(key_names)} keys")
    out = np.full((len(objects), len(weights), LANDMARK_COUNT, 3), np.nan, np.float64)
    bpy.context.view_layer.update()  # matrices of freshly moved or parented objects
    with evaluable(objects):
        for i, obj in enumerate(objects):
            _object_positions(obj, weights, key_names, out[i])
    return out


def _object_positions(obj, weights: np.ndarray, key_names: Sequence[str], out: np.ndarray):
    """Fill ``out`` ``(T, 68, 3)`` with ``obj``'s world landmarks in every pose."""
    rows = rig_landmarks(obj)
    if rows is None:
        return
    rows = np.asarray(rows, np.int64)
    if not needs_evaluation(obj):
        local = basis_coords(obj)[rows][None] + np.einsum(
            "tk,kpc->tpc", weights, key_deltas(obj, list(key_names), rows)
        )
        out[:] = to_world(local, world_matrix(obj))
        return
    saved = SavedSettings()
    for kb in obj.data.shape_keys.key_blocks if obj.data.shape_keys else ():
        saved.set(kb, "value", kb.value)
    try:
        for t, w in enumerate(weights):
            set_pose(obj, w, list(key_names))
            bpy.context.view_layer.update()
            out[t] = evaluated_landmarks(obj, rows)
    finally:
        saved.restore()
        obj.data.update()
        bpy.context.view_layer.update()
