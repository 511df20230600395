"""The ``fpc_landmark`` mesh attribute: which vertices are the 68 iBUG landmarks.

An integer POINT attribute holding the iBUG index (0-67) on the 68 landmark vertices
and -1 everywhere else, so the marking survives saving, appending and editing that
keeps vertices. Any rig can carry it; the sample rig sets it when it is built, users
mark their own rigs one vertex at a time (``fpc.assign_landmark``).

Every function here works on a mesh in Object Mode (through ``Mesh.attributes``) and
in Edit Mode (through the edit BMesh's integer vertex layer of the same name), so the
operators, the panel and the renderers share one reading of the attribute.
"""

from __future__ import annotations

# bpy first: outside Blender, importing the bpy module is what makes bmesh importable
import bpy

# isort: split
import bmesh
import numpy as np

ATTRIBUTE = "fpc_landmark"
COUNT = 68


def _edit_layer(mesh: bpy.types.Mesh, create: bool):
    """``(bm, layer)`` of a mesh in Edit Mode; ``layer`` is None when absent and not created."""
    bm = bmesh.from_edit_mesh(mesh)
    layer = bm.verts.layers.int.get(ATTRIBUTE)
    if layer is None and create:
        # Adding a layer reallocates the vertices: BMVert references taken before die here.
        layer = bm.verts.layers.int.new(ATTRIBUTE)
        for v in bm.verts:
            v[layer] = -1
    return bm, layer


def _attribute(mesh: bpy.types.Mesh):
    attr = mesh.attributes.get(ATTRIBUTE)
    if attr is None or attr.domain != "POINT" or attr.data_type != "INT":
        return None
    return attr


def _vertex_count(mesh: bpy.types.Mesh) -> int:
    if mesh.is_editmode:
        return len(bmesh.from_edit_mesh(mesh).verts)
    return len(mesh.vertices)


def _read(mesh: bpy.types.Mesh) -> np.ndarray | None:
    """(V,) int32 attribute values, or None when the mesh has no landmark attribute."""
    if mesh.is_editmode:
        bm, layer = _edit_layer(mesh, create=False)
        if layer is None:
            return None
        return np.fromiter((v[layer] for v in bm.verts), dtype=np.int32, count=len(bm.verts))
    attr = _attribute(mesh)
    if attr is None:
        return None
    values = np.empty(len(mesh.vertices), dtype=np.int32)
    attr.data.foreach_get("value", values)
    return values


def _write(mesh: bpy.types.Mesh, values: np.ndarray) -> None:
    """Store (V,) int32 ``values`` as the attribute, creating (or retyping) it as needed."""
    if mesh.is_editmode:
        bm, layer = _edit_layer(mesh, create=True)
        for v, value in zip(bm.verts, values.tolist(), strict=True):
            v[layer] = value
        bmesh.update_edit_mesh(mesh, loop_triangles=False, destructive=False)
        return
    attr = mesh.attributes.get(ATTRIBUTE)
    if attr is not None and (attr.domain != "POINT" or attr.data_type != "INT"):
        mesh.attributes.remove(attr)
        attr = None
    if attr is None:
        attr = mesh.attributes.new(ATTRIBUTE, "INT", "POINT")
    attr.data.foreach_set("value", np.ascontiguousarray(values, dtype=np.int32))
    mesh.update()


def _check_landmark(mesh: bpy.types.Mesh, landmark: int) -> None:
    if not 0 <= landmark < COUNT:
        raise ValueError(f"{mesh.name}: landmark {landmark} is not an iBUG-68 index (0..67)")


def set_landmark_vertices(mesh: bpy.types.Mesh, indices: np.ndarray) -> None:
    """Mark ``indices`` (68,) vertex indices, in iBUG order, on ``mesh`` (-1 elsewhere)."""
    idx = np.asarray(indices).astype(np.int64).ravel()
    n = _vertex_count(mesh)
    if idx.shape != (COUNT,):
        raise ValueError(f"{mesh.name}: need {COUNT} landmark vertex indices, got {idx.size}")
    if idx.min() < 0 or idx.max() >= n:
        raise ValueError(f"{mesh.name}: landmark vertex indices must lie in 0..{n - 1}")
    if len(np.unique(idx)) != COUNT:
        raise ValueError(f"{mesh.name}: landmark vertex indices must be distinct")
    values = np.full(n, -1, dtype=np.int32)
    values[idx] = np.arange(COUNT, dtype=np.int32)
    _write(mesh, values)


def landmark_vertices(mesh: bpy.types.Mesh) -> np.ndarray | None:
    """The (68,) int64 vertex index of each iBUG landmark, or None if ``mesh`` has none.

    Raises ValueError when the attribute exists but does not mark each of 0..67 once
    (renderers need all 68); the panel uses the non-raising :func:`marked_count`.
    """
    values = _read(mesh)
    if values is None:
        return None
    marked = np.nonzero(values >= 0)[0]
    labels = values[marked]
    if len(marked) != COUNT or not np.array_equal(np.sort(labels), np.arange(COUNT)):
        raise ValueError(
            f"{mesh.name}: attribute {ATTRIBUTE!r} must hold each landmark 0..67 on exactly one "
            f"vertex and -1 elsewhere (found {len(marked)} marked vertices); re-mark the landmarks"
        )
    out = np.empty(COUNT, dtype=np.int64)
    out[labels] = marked
    return out


def marked_count(mesh: bpy.types.Mesh | None) -> int:
    """How many distinct landmarks 0..67 have a vertex on ``mesh`` (0 without the attribute)."""
    if mesh is None:
        return 0
    values = _read(mesh)
    if values is None:
        return 0
    return int(np.unique(values[(values >= 0) & (values < COUNT)]).size)


def assign_vertex(mesh: bpy.types.Mesh, vertex: int, landmark: int) -> int | None:
    """Mark ``vertex`` as iBUG landmark ``landmark`` (0..67), creating the attribute if needed.

    One vertex per landmark: a vertex that held ``landmark`` before is reset to -1 and
    its index returned (None when the landmark was not set, or already on ``vertex``).
    """
    _check_landmark(mesh, landmark)
    n = _vertex_count(mesh)
    if not 0 <= vertex < n:
        raise ValueError(f"{mesh.name}: vertex {vertex} does not exist (0..{n - 1})")
    values = _read(mesh)
    if values is None:
        values = np.full(n, -1, dtype=np.int32)
    previous = np.nonzero(values == landmark)[0]
    values[previous] = -1
    values[vertex] = landmark
    _write(mesh, values)
    moved = [int(i) for i in previous if i != vertex]
    return moved[0] if moved else None


def clear_landmarks(mesh: bpy.types.Mesh) -> bool:
    """Remove the attribute; returns whether there was one."""
    if mesh.is_editmode:
        bm, layer = _edit_layer(mesh, create=False)
        if layer is None:
            return False
        bm.verts.layers.int.remove(layer)
        bmesh.update_edit_mesh(mesh, loop_triangles=False, destructive=False)
        return True
    attr = mesh.attributes.get(ATTRIBUTE)
    if attr is None:
        return False
    mesh.attributes.remove(attr)
    return True


def selected_vertices(mesh: bpy.types.Mesh) -> list[int]:
    """Indices of the selected vertices (the edit selection in Edit Mode)."""
    if mesh.is_editmode:
        return [v.index for v in bmesh.from_edit_mesh(mesh).verts if v.select]
    flags = np.empty(len(mesh.vertices), dtype=bool)
    mesh.vertices.foreach_get("select", flags)
    return np.nonzero(flags)[0].tolist()
