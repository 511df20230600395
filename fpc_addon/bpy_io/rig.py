"""Blender rigs <-> plain arrays: shape-key names, poses, overrides and identities.

A rig is a mesh object with shape keys; its first key (the reference, usually
"Basis") is the neutral and is not a pose dimension. Identities are other meshes
with exactly the same shape keys in the same order.
"""

from __future__ import annotations

from collections.abc import Iterable

import bpy
import numpy as np

from ...core.rig.spec import (
    RigError,
    RigSpec,
    check_same_keys,
    overrides_from_json,
    overrides_to_json,
)

OVERRIDES_PROP = "fpc_rig_overrides"


def _key_blocks(obj: bpy.types.Object):
    if obj is None:
        raise RigError("no rig object given: pick a mesh with shape keys as the target rig")
    if obj.type != "MESH":
        raise RigError(f"{obj.name}: is not a mesh (type {obj.type}); pick a mesh with shape keys")
    keys = obj.data.shape_keys
    if keys is None or len(keys.key_blocks) < 2:
        raise RigError(
            f"{obj.name}: has no shape keys; add shape keys (a Basis plus one per expression) "
            "in Object Data Properties > Shape Keys"
        )
    return keys


def has_shape_keys(obj: bpy.types.Object | None) -> bool:
    """True for a mesh with a reference key plus at least one shape key."""
    return (
        obj is not None
        and obj.type == "MESH"
        and obj.data.shape_keys is not None
        and len(obj.data.shape_keys.key_blocks) > 1
    )


def shape_key_names(obj: bpy.types.Object) -> list[str]:
    """The rig's ordered shape-key names without the reference (Basis) key."""
    keys = _key_blocks(obj)
    reference = keys.reference_key.name
    return [kb.name for kb in keys.key_blocks if kb.name != reference]


def load_overrides(obj: bpy.types.Object) -> tuple[dict[str, str], dict[str, str]]:
    """The half and mirror overrides stored on ``obj`` (empty dicts when none)."""
    text = obj.get(OVERRIDES_PROP, "")
    if not isinstance(text, str):
        raise RigError(
            f"{obj.name}: custom property {OVERRIDES_PROP!r} must be text; clear the rig overrides"
        )
    try:
        return overrides_from_json(text)
    except RigError as exc:
        raise RigError(f"{obj.name}: {exc}") from exc


def store_overrides(
    obj: bpy.types.Object, half_overrides: dict[str, str], mirror_overrides: dict[str, str]
) -> None:
    """Save overrides as JSON in the object's custom property; empty overrides remove it."""
    if not half_overrides and not mirror_overrides:
        if OVERRIDES_PROP in obj:
            del obj[OVERRIDES_PROP]
        return
    # Validate against the rig before storing, so a bad override never reaches the file.
    RigSpec.from_names(shape_key_names(obj), half_overrides, mirror_overrides)
    obj[OVERRIDES_PROP] = overrides_to_json(half_overrides, mirror_overrides)


def rig_spec_from_object(obj: bpy.types.Object) -> RigSpec:
    """Halves and mirror pairs of ``obj``'s shape keys, name rules plus stored overrides.

    Overrides that name keys the rig no longer has (renamed or deleted keys) are ignored.
    """
    names = shape_key_names(obj)
    halves, mirror = load_overrides(obj)
    known = set(names)
    halves = {k: v for k, v in halves.items() if k in known}
    mirror = {k: v for k, v in mirror.items() if k in known and (v == "" or v in known)}
    try:
        return RigSpec.from_names(names, halves, mirror)
    except RigError as exc:
        raise RigError(f"{obj.name}: {exc}") from exc


def _indices(obj: bpy.types.Object, key_names: list[str]) -> np.ndarray:
    keys = _key_blocks(obj)
    index = {kb.name: i for i, kb in enumerate(keys.key_blocks)}
    missing = [n for n in key_names if n not in index]
    if missing:
        raise RigError(
            f"{obj.name}: has no shape keys named {', '.join(missing[:8])}"
            f"{' ...' if len(missing) > 8 else ''}; rename the keys or pick the matching rig"
        )
    return np.array([index[n] for n in key_names], dtype=np.int64)


def _key_values(obj: bpy.types.Object) -> np.ndarray:
    """Values of every key block (reference included), ``(K,)`` float32."""
    blocks = obj.data.shape_keys.key_blocks
    values = np.empty(len(blocks), dtype=np.float32)
    blocks.foreach_get("value", values)
    return values


def set_pose(obj: bpy.types.Object, weights: np.ndarray, key_names: list[str]) -> None:
    """Set shape-key values: ``weights`` is ``(m,)`` in [0, 1] over ``key_names``."""
    weights = np.asarray(weights, dtype=np.float32).reshape(-1)
    if weights.shape != (len(key_names),):
        raise ValueError(f"weights have shape {weights.shape}, expected ({len(key_names)},)")
    idx = _indices(obj, list(key_names))
    values = _key_values(obj)
    values[idx] = weights
    obj.data.shape_keys.key_blocks.foreach_set("value", values)
    obj.data.update()


def set_matching_keys(obj: bpy.types.Object, weights: np.ndarray, key_names: list[str]) -> None:
    """Set the keys of ``obj`` that ``key_names`` names to ``weights`` ``(m,)``; its other
    keys are left as they are (an eye or teeth object with some of the rig's keys)."""
    keys = obj.data.shape_keys if obj.type == "MESH" else None
    if keys is None:
        return
    index = {kb.name: i for i, kb in enumerate(keys.key_blocks)}
    values = _key_values(obj)
    for name, weight in zip(key_names, np.asarray(weights, np.float32).reshape(-1), strict=True):
        if name in index and index[name] != 0:
            values[index[name]] = weight
    keys.key_blocks.foreach_set("value", values)
    obj.data.update()


def get_pose(obj: bpy.types.Object, key_names: list[str]) -> np.ndarray:
    """Current shape-key values ``(m,)`` float32 over ``key_names``."""
    idx = _indices(obj, list(key_names))  # first: it raises RigError for a bad rig
    return _key_values(obj)[idx]


def _objects(scene_or_objects) -> Iterable[bpy.types.Object]:
    if isinstance(scene_or_objects, bpy.types.Scene):
        return scene_or_objects.objects
    return scene_or_objects


def find_identities(scene_or_objects, target: bpy.types.Object) -> list[bpy.types.Object]:
    """``target`` first, then every other mesh whose shape keys equal the target's exactly.

    A mesh parented (at any depth) under another such mesh is part of that head, not an
    identity: eyes or teeth with the rig's keys render with their head and follow its
    poses. ``scene_or_objects`` is a Scene (its objects are searched) or an iterable.
    """
    names = shape_key_names(target)
    found = [target]
    for obj in _objects(scene_or_objects):
        if obj == target or not has_shape_keys(obj):
            continue
        if shape_key_names(obj) == names:
            found.append(obj)
    return [found[0]] + [o for o in found[1:] if not _parented_under(o, found)]


def _parented_under(obj: bpy.types.Object, heads: list[bpy.types.Object]) -> bool:
    parent = obj.parent
    while parent is not None:
        if parent in heads:
            return True
        parent = parent.parent
    return False


def check_identities(target: bpy.types.Object, objects: Iterable[bpy.types.Object]) -> None:
    """Raise RigError naming the first object whose shape keys differ from ``target``'s."""
    names = shape_key_names(target)
    for obj in objects:
        if obj == target:
            continue
        check_same_keys(names, shape_key_names(obj), obj.name)
