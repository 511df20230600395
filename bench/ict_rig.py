"""Bench helper: Blender identity rigs built from the ICT-FaceKit npz (shared data).

``build_ict_identities(npz, count)`` makes ``count`` mesh objects in the current scene,
one per identity (identity 0 is the generic neutral, the others neutral + sum_i w_i *
identity_delta_i with w_i ~ N(0, 1)), each with the 53 expression shape keys (value 0),
a material per ICT material (its .mtl colour in Workbench and Cycles; lashes black),
the lacrimal/eye-blend/eye-occlusion helper meshes left out, the sclera polygons in
front of each iris removed (so the iris shows), and the ``fpc_landmark`` attribute
from ``landmarks68``. The ICT rig is in centimetres, +Y up, looking +Z; the objects are
in metres, +Z up, looking -Y (FPC's convention), spaced along X.

Data: ``$FPC_BENCH_DATA/ict_facekit/ict_face_rig.npz`` or ``../shared/data`` (never
copied into the repository).
"""

from __future__ import annotations

import os
from pathlib import Path

import bpy
import numpy as np

NPZ_RELPATH = "ict_facekit/ict_face_rig.npz"
HELPER_MATERIALS = ("M_LacrimalFluid", "M_EyeBlend", "M_EyeOcclusion")
BLACK_MATERIALS = ("M_EyeLashes",)
SCLERA_IRIS = (("M_ScleraLeft", "M_IrisLeft"), ("M_ScleraRight", "M_IrisRight"))
# Extra material slots after the 12 ICT ones, and eye sizes measured on the ICT eyeball
# mesh (cm, from its axis): the pupil disc and the limbus (where the iris's rings end).
EYE_WHITE, PUPIL = 12, 13
PUPIL_RADIUS_CM = 0.2
IRIS_RADIUS_CM = 0.58
FRONT_CAP_CM = 0.1
DROP_LOWER_LASHES = True
SCLERA_RGB = (0.85, 0.82, 0.78)
PUPIL_RGB = (0.0, 0.0, 0.0)
# ICT (x, y, z) in cm, +Y up, looking +Z -> FPC (x, -z, y) in m: +Z up, looking -Y.
_TO_FPC = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]], dtype=np.float64) * 0.01


def find_npz(data_dir: str | Path | None = None) -> Path | None:
    """The ICT npz under ``data_dir``, ``$FPC_BENCH_DATA`` or ``../shared/data``; None if absent."""
    candidates = []
    if data_dir:
        candidates.append(Path(data_dir))
    if os.environ.get("FPC_BENCH_DATA"):
        candidates.append(Path(os.environ["FPC_BENCH_DATA"]))
    candidates.append(Path(__file__).resolve().parent.parent.parent / "shared" / "data")
    for folder in candidates:
        path = folder / NPZ_RELPATH
        if path.is_file():
            return path
    return None


def _centroids(faces: np.ndarray, verts: np.ndarray) -> np.ndarray:
    """``(F, 3)`` centroid of each -1-padded polygon."""
    valid = faces >= 0
    pts = np.where(valid[..., None], verts[np.where(valid, faces, 0)], 0.0)
    return pts.sum(1) / valid.sum(1)[:, None]


def _kept_faces(data) -> tuple[np.ndarray, np.ndarray]:
    """Indices of polygons to build and the material slot of every polygon.

    Slots are the ICT materials, plus :data:`EYE_WHITE` and :data:`PUPIL`. The ICT
    "iris" mesh is a whole eyeball (its texture paints the white and the pupil), so
    without textures its polygons are split by distance from the eye's axis: pupil,
    iris (the material's colour) and eye white. The sclera polygons in front of the
    iris's rearmost point are hidden (data README), the helper meshes left out.
    """
    names = [str(n) for n in data["material_names"]]
    faces, material = data["faces"], data["face_material"].astype(np.int64)
    neutral = data["neutral"]
    centre = _centroids(faces, neutral)
    keep = ~np.isin(material, [names.index(n) for n in HELPER_MATERIALS])
    slots = material.copy()
    for sclera, iris in SCLERA_IRIS:
        on_iris = material == names.index(iris)
        iris_verts = neutral[np.unique(faces[on_iris][faces[on_iris] >= 0])]
        iris_back = iris_verts[:, 2].min()
        sclera_idx = np.flatnonzero(material == names.index(sclera))
        keep[sclera_idx[centre[sclera_idx, 2] > iris_back]] = False
        slots[sclera_idx] = PUPIL  # what is left is the eyeball's back, seen via the pupil
        # The eye looks along +Z: its axis goes through the middle of the front cap.
        cap = iris_verts[iris_verts[:, 2] > iris_verts[:, 2].max() - FRONT_CAP_CM]
        axis = cap[:, :2].mean(0)
        idx = np.flatnonzero(on_iris)
        radius = np.linalg.norm(centre[idx, :2] - axis, axis=1)
        # The pupil is a hole: its rim and the eyeball's inside seen through it are dark.
        back = centre[idx, 2] < (iris_verts[:, 2].min() + iris_verts[:, 2].max()) / 2
        slots[idx[radius > IRIS_RADIUS_CM]] = EYE_WHITE
        slots[idx[(radius < PUPIL_RADIUS_CM) | back]] = PUPIL
        if DROP_LOWER_LASHES:
            lashes = np.flatnonzero(material == names.index(BLACK_MATERIALS[0]))
            near = np.abs(centre[lashes, 0] - axis[0]) < 2.0
            keep[lashes[near & (centre[lashes, 1] < axis[1] - 0.3)]] = False
    return np.flatnonzero(keep), slots


def _materials(data, prefix: str) -> list[bpy.types.Material]:
    names = [*(str(n) for n in data["material_names"]), "M_EyeWhite", "M_Pupil"]
    colours = [tuple(float(c) for c in rgb) for rgb in data["material_colors"]]
    colours += [SCLERA_RGB, PUPIL_RGB]
    out = []
    for name, rgb in zip(names, colours, strict=True):
        if name in BLACK_MATERIALS:
            rgb = (0.0, 0.0, 0.0)
        elif name.startswith("M_Sclera"):
            rgb = SCLERA_RGB  # the .mtl grey (the skin's) makes the eyes look blank
        mat = bpy.data.materials.new(f"{prefix}{name}")
        mat.diffuse_color = (*rgb, 1.0)
        # Matte pupil: a highlight on it turns it grey in Workbench's studio light.
        roughness = 1.0 if name == "M_Pupil" else 0.6
        mat.roughness = roughness  # Workbench
        if mat.node_tree is not None:
            for node in mat.node_tree.nodes:
                if node.type == "BSDF_PRINCIPLED":
                    node.inputs["Base Color"].default_value = (*rgb, 1.0)
                    node.inputs["Roughness"].default_value = roughness
        out.append(mat)
    return out


def _mesh(name: str, verts: np.ndarray, faces: np.ndarray, material: np.ndarray) -> bpy.types.Mesh:
    sizes = (faces >= 0).sum(1)
    loops = faces[faces >= 0]
    mesh = bpy.data.meshes.new(name)
    mesh.vertices.add(len(verts))
    mesh.vertices.foreach_set("co", verts.astype(np.float32).ravel())
    mesh.loops.add(len(loops))
    mesh.loops.foreach_set("vertex_index", loops.astype(np.int32))
    mesh.polygons.add(len(faces))
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(np.int32)
    mesh.polygons.foreach_set("loop_start", starts)
    mesh.polygons.foreach_set("material_index", material.astype(np.int32))
    mesh.update(calc_edges=True)
    mesh.validate(verbose=False)
    return mesh


def build_ict_identities(
    npz_path: str | Path, count: int = 2, seed: int = 0, spacing: float = 0.4
) -> list[bpy.types.Object]:
    """Build ``count`` ICT identities as mesh objects with shape keys (see module doc)."""
    data = np.load(npz_path, allow_pickle=False)
    kept, slots = _kept_faces(data)
    faces = data["faces"][kept]
    neutral = data["neutral"].astype(np.float64)
    expr = data["expression_deltas"].astype(np.float32)
    ident = data["identity_deltas"]
    names = [str(n) for n in data["expression_names"]]
    landmarks = data["landmarks68"].astype(np.int64)
    rng = np.random.default_rng(seed)
    objects = []
    for k in range(count):
        w = np.zeros(len(ident)) if k == 0 else rng.standard_normal(len(ident))
        base = neutral + np.tensordot(w, ident.astype(np.float32), axes=1) if k else neutral
        prefix = f"ICT_{k:02d}"
        mesh = _mesh(prefix, base @ _TO_FPC.T, faces, slots[kept])
        for mat in _materials(data, f"{prefix}_"):
            mesh.materials.append(mat)
        values = np.full(len(mesh.vertices), -1, dtype=np.int32)
        values[landmarks] = np.arange(len(landmarks), dtype=np.int32)
        mesh.attributes.new("fpc_landmark", "INT", "POINT").data.foreach_set("value", values)
        obj = bpy.data.objects.new(prefix, mesh)
        bpy.context.scene.collection.objects.link(obj)
        obj.location = (k * spacing, 0.0, 0.0)
        obj["fpc_identity"] = k
        obj.shape_key_add(name="Basis")
        for j, key in enumerate(names):
            block = obj.shape_key_add(name=key)
            block.value = 0.0
            co = ((base + expr[j]) @ _TO_FPC.T).astype(np.float32)
            block.data.foreach_set("co", co.ravel())
        objects.append(obj)
    return objects


# ARKit's names for ICT's keys where ARKit has one key for both sides (ICT's two halves
# move together in it); ARKit's tongueOut has no counterpart in ICT and moves nothing here.
ARKIT_MERGED = {
    "browInnerUp": ("browInnerUp_L", "browInnerUp_R"),
    "cheekPuff": ("cheekPuff_L", "cheekPuff_R"),
}
ARKIT_EXTRA = ("tongueOut",)


def arkit_name(ict_name: str) -> str:
    """ARKit's name of an ICT key: ``eyeBlink_L`` -> ``eyeBlinkLeft``."""
    for suffix, side in (("_L", "Left"), ("_R", "Right")):
        if ict_name.endswith(suffix):
            return ict_name[: -len(suffix)] + side
    return ict_name


def build_arkit_rig(npz_path: str | Path, seed: int = 7) -> bpy.types.Object:
    """A rig of another topology with ARKit's 52 names, for benches of a rig FPC has not
    seen: one ICT identity (``seed``'s random identity weights, not one of
    :func:`build_ict_identities`'), smoothed by one Catmull-Clark subdivision (about four
    times the vertices, new indices), its keys renamed to ARKit's (:func:`arkit_name`,
    :data:`ARKIT_MERGED` summed, :data:`ARKIT_EXTRA` with no motion) and without landmark
    marks (find them: ``fpc find-landmarks``). Each key is the subdivided surface of the
    ICT key at weight 1. Returns the object, ``fpc_identity`` 0, in the current scene."""
    data = np.load(npz_path, allow_pickle=False)
    kept, slots = _kept_faces(data)
    faces = data["faces"][kept]
    ident = data["identity_deltas"].astype(np.float32)
    w = np.random.default_rng(seed).standard_normal(len(ident))
    base = data["neutral"].astype(np.float64) + np.tensordot(w, ident, axes=1)
    expr = dict(
        zip((str(n) for n in data["expression_names"]), data["expression_deltas"], strict=True)
    )
    keys: dict[str, np.ndarray] = {}
    for name, delta in expr.items():
        merged = [m for m, parts in ARKIT_MERGED.items() if name in parts]
        if merged:
            keys[merged[0]] = keys.get(merged[0], 0.0) + delta.astype(np.float64)
        else:
            keys[arkit_name(name)] = delta.astype(np.float64)
    mesh = _mesh("ARKitHead", base @ _TO_FPC.T, faces, slots[kept])
    for mat in _materials(data, "ARKitHead_"):
        mesh.materials.append(mat)
    source = bpy.data.objects.new("ARKitHead_source", mesh)
    bpy.context.scene.collection.objects.link(source)
    source.shape_key_add(name="Basis")
    for name, delta in keys.items():
        block = source.shape_key_add(name=name)
        block.data.foreach_set("co", ((base + delta) @ _TO_FPC.T).astype(np.float32).ravel())
    subdivision = source.modifiers.new("smooth", "SUBSURF")
    subdivision.levels = subdivision.render_levels = 1

    def evaluated(key: str | None) -> bpy.types.Mesh:
        for block in source.data.shape_keys.key_blocks[1:]:
            block.value = 1.0 if block.name == key else 0.0
        depsgraph = bpy.context.evaluated_depsgraph_get()
        return bpy.data.meshes.new_from_object(source.evaluated_get(depsgraph))

    smooth = evaluated(None)
    smooth.name = "ARKitHead"
    obj = bpy.data.objects.new("ARKitHead", smooth)
    bpy.context.scene.collection.objects.link(obj)
    obj["fpc_identity"] = 0
    obj.shape_key_add(name="Basis")
    co = np.empty(len(smooth.vertices) * 3, np.float32)
    for name in [*keys, *ARKIT_EXTRA]:
        block = obj.shape_key_add(name=name)
        block.value = 0.0
        if name in keys:
            posed = evaluated(name)
            posed.vertices.foreach_get("co", co)
            block.data.foreach_set("co", co)
            bpy.data.meshes.remove(posed)
    bpy.data.objects.remove(source)
    bpy.data.meshes.remove(mesh)
    return obj
