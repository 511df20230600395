"""Build the procedural sample rig (:mod:`core.sample_head`) as Blender objects."""

from __future__ import annotations

from pathlib import Path

import bpy
import numpy as np

from ...core.common.fileio import atomic_output
from ...core.sample_head import head as sample_head
from .landmarks import set_landmark_vertices

OBJECT_PREFIX = "FPC_Head_"
IDENTITY_PROPERTY = "fpc_identity"
SPACING = 0.25  # metres between identities along X
COLLECTION_NAME = "FPC Sample Rig"


def _material(name: str, rgb: np.ndarray) -> bpy.types.Material:
    mat = bpy.data.materials.new(name)  # never recolour a material someone else uses
    color = (float(rgb[0]), float(rgb[1]), float(rgb[2]), 1.0)
    mat.diffuse_color = color  # what Workbench shows with color type MATERIAL
    wet = "Sclera" in name or "Iris" in name or "Pupil" in name
    dark = "MouthInterior" in name or "Nostril" in name
    mat.roughness = 0.25 if wet else 0.6
    # Workbench's studio light puts a grey specular sheen on a dark surface facing the
    # camera (the open mouth read grey, not dark); a "metallic" viewport material takes its
    # specular colour from the dark base colour instead. Cycles uses the node tree.
    mat.metallic = 1.0 if dark else 0.0
    if mat.node_tree is None:  # Blender 4.x makes the node tree on request; 5.0 always has it
        mat.use_nodes = True
    tree = mat.node_tree
    bsdf = tree.nodes.get("Principled BSDF") if tree else None
    if bsdf is not None:
        bsdf.inputs["Base Color"].default_value = color
        bsdf.inputs["Roughness"].default_value = 1.0 if dark else (0.15 if wet else 0.55)
    return mat


def head_object(
    geo: sample_head.HeadGeometry, name: str, material_suffix: str = ""
) -> bpy.types.Object:
    """One mesh object for ``geo``, not yet linked to a scene.

    Materials are named ``<material name><material_suffix>``; smooth shading, the
    ``fpc_landmark`` attribute, a Basis and every shape key at value 0.
    """
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(geo.vertices.tolist(), [], geo.polygons())
    mesh.polygons.foreach_set("material_index", geo.polygon_materials.astype(np.int32))
    mesh.polygons.foreach_set("use_smooth", np.ones(len(mesh.polygons), dtype=bool))
    for mat_name, rgb in zip(geo.material_names, geo.material_colors, strict=True):
        mesh.materials.append(_material(f"{mat_name}{material_suffix}", rgb))
    set_landmark_vertices(mesh, geo.landmarks)
    mesh.update()
    obj = bpy.data.objects.new(name, mesh)
    obj.shape_key_add(name="Basis", from_mix=False).value = 0.0
    base = geo.vertices.astype(np.float32)
    for key_name, delta in zip(geo.key_names, geo.key_deltas, strict=True):
        block = obj.shape_key_add(name=key_name, from_mix=False)
        block.data.foreach_set("co", (base + delta).astype(np.float32).ravel())
        block.value = 0.0
    obj.data.shape_keys.use_relative = True
    return obj


def build_names(identities: int, collection_name: str = COLLECTION_NAME) -> tuple[str, str]:
    """``(collection name, name suffix)`` of the next build of ``identities`` heads.

    The first build is ``collection_name`` with heads ``FPC_Head_00`` ...; when any of
    those names is taken (an earlier build, or the user's own data) build n >= 2 uses
    ``"<collection_name> n"`` and the suffix ``"_n"`` (``FPC_Head_00_2``, materials
    ``Skin_00_2``), so no existing datablock is reused or renamed to ``.001``.
    """
    data = bpy.data
    build = 1
    while True:
        suffix = "" if build == 1 else f"_{build}"
        collection = collection_name if build == 1 else f"{collection_name} {build}"
        names = [f"{OBJECT_PREFIX}{i:02d}{suffix}" for i in range(identities)]
        materials = [
            f"{m}_{i:02d}{suffix}" for i in range(identities) for m in sample_head.MATERIAL_NAMES
        ]
        taken = (
            collection in data.collections
            or any(n in data.objects or n in data.meshes for n in names)
            or any(m in data.materials for m in materials)
        )
        if not taken:
            return collection, suffix
        build += 1


def build_sample_rig(
    identities: int = 8,
    seed: int = 0,
    collection_name: str = COLLECTION_NAME,
    origin: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> list[bpy.types.Object]:
    """Create ``identities`` heads ("FPC_Head_00", ...) side by side along X; 0 is the target.

    Heads stand ``SPACING`` m apart along +X from ``origin`` (metres). Each object gets
    the custom property ``fpc_identity`` = its index. Objects go into a new collection
    linked to the active scene; existing data is never touched: a second build gets
    its own collection and names (:func:`build_names`).
    """
    if identities < 1:
        raise ValueError(f"identities must be at least 1, not {identities}")
    params = sample_head.identity_params(identities, seed)
    scene = bpy.context.scene
    name, suffix = build_names(identities, collection_name)
    collection = bpy.data.collections.new(name)
    scene.collection.children.link(collection)
    x0, y0, z0 = (float(c) for c in origin)
    objects = []
    for index, prm in enumerate(params):
        geo = sample_head.build_head(prm)
        tag = f"{index:02d}{suffix}"
        obj = head_object(geo, f"{OBJECT_PREFIX}{tag}", f"_{tag}")
        obj.location = (x0 + index * SPACING, y0, z0)
        obj[IDENTITY_PROPERTY] = index
        collection.objects.link(obj)
        objects.append(obj)
    return objects


def save_sample_rig(path: str | Path, identities: int = 8, seed: int = 0) -> list[bpy.types.Object]:
    """Reset Blender to an empty scene, build the sample rig and save it to ``path`` atomically.

    Meant for headless use (the ``fpc sample-rig`` command): whatever was open is discarded.
    In a UI session call :func:`build_sample_rig` instead.
    """
    path = Path(path).resolve()
    path.parent.mkdir(parents=True, exist_ok=True)
    bpy.ops.wm.read_homefile(use_empty=True)  # keeps preferences and enabled add-ons
    objects = build_sample_rig(identities, seed)
    with atomic_output(path) as tmp:
        bpy.ops.wm.save_as_mainfile(
            filepath=str(tmp), check_existing=False, copy=True, compress=True
        )
    return objects
