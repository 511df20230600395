"""Pose libraries from Blender: an Action (one pose per keyed frame) or a JSON file.

Shape-key animation lives on the Key datablock with F-curve data paths
``key_blocks["name"].value``; in Blender 5 those F-curves sit in the channelbags of
the action's layered strips (one per slot).
"""

from __future__ import annotations

import re
from pathlib import Path

import bpy
import numpy as np

from ...core.rig.poses import PoseLibrary, PoseLibraryError, builtin_library, load_library

BUILTIN = "builtin"
_SHAPE_KEY_PATH = re.compile(r'^key_blocks\["((?:[^"\\]|\\.)*)"\]\.value$')


def _unescape(name: str) -> str:
    return re.sub(r"\\(.)", r"\1", name)


def shape_key_fcurves(action: bpy.types.Action) -> dict[str, bpy.types.FCurve]:
    """Shape-key name -> F-curve, from every channelbag of every layer/strip/slot."""
    curves: dict[str, bpy.types.FCurve] = {}
    if hasattr(action, "layers"):
        found = [
            fcurve
            for layer in action.layers
            for strip in layer.strips
            for channelbag in getattr(strip, "channelbags", ())
            for fcurve in channelbag.fcurves
        ]
    else:  # Blender 4.2-4.3: a flat list of curves
        found = list(action.fcurves)
    for fcurve in found:
        match = _SHAPE_KEY_PATH.match(fcurve.data_path)
        if match:
            curves.setdefault(_unescape(match.group(1)), fcurve)
    return curves


def library_from_action(action: bpy.types.Action, key_names: list[str]) -> PoseLibrary:
    """Every keyed frame of ``action`` becomes a pose (``PoseLibrary.frames`` holds the frames).

    Columns are ``key_names`` followed by any other shape keys the action animates (so
    ``for_rig`` can report them instead of dropping them). Each curve is evaluated at
    every keyed frame; keys without a curve are 0. Values are clipped to [0, 1]. A pose
    marker on a frame names that pose, otherwise it is ``"<action> f<frame>"``.
    """
    curves = shape_key_fcurves(action)
    if not curves:
        raise PoseLibraryError(
            f"action {action.name!r}: has no shape-key F-curves (data path "
            'key_blocks["<key>"].value); key the rig\'s shape-key values, one pose per frame'
        )
    columns = list(key_names) + [n for n in curves if n not in set(key_names)]
    frames = sorted(
        {round(float(kp.co[0]), 3) for fcurve in curves.values() for kp in fcurve.keyframe_points}
    )
    markers = {round(float(m.frame), 3): m.name for m in getattr(action, "pose_markers", ())}
    weights = np.zeros((len(frames), len(columns)), dtype=np.float32)
    for j, name in enumerate(columns):
        fcurve = curves.get(name)
        if fcurve is not None:
            weights[:, j] = [fcurve.evaluate(f) for f in frames]
    names = [markers.get(f, f"{action.name} f{f:g}") for f in frames]
    return PoseLibrary(
        names, columns, np.clip(weights, 0.0, 1.0), f"action {action.name!r}", list(frames)
    )


def resolve_pose_library(spec: str, rig_keys: list[str]) -> tuple[PoseLibrary, list[str]]:
    """Load the library named by ``spec`` and map it onto ``rig_keys``.

    ``spec`` is ``"builtin"``, the name of an Action in ``bpy.data.actions`` or a path to
    a ``.json`` pose library (``//`` paths are relative to the .blend). Returns the library
    in the rig's key order and the library keys the rig does not have.
    """
    spec = (spec or "").strip()
    if not spec:
        raise PoseLibraryError(
            "no pose library chosen: use 'builtin', an Action name or a .json file"
        )
    if spec == BUILTIN:
        library = builtin_library()
    elif spec in bpy.data.actions:
        library = library_from_action(bpy.data.actions[spec], list(rig_keys))
    elif spec.lower().endswith(".json") or Path(bpy.path.abspath(spec)).is_file():
        library = load_library(bpy.path.abspath(spec))
    else:
        actions = ", ".join(sorted(a.name for a in bpy.data.actions)[:10]) or "none"
        raise PoseLibraryError(
            f"pose library {spec!r}: no Action of that name (actions: {actions}) and not a "
            ".json file; choose 'builtin', an existing Action or a pose-library .json path"
        )
    mapped, unknown = library.for_rig(list(rig_keys))
    if len(unknown) == len(library.key_names):
        raise PoseLibraryError(
            f"{library.source}: none of its shape keys ({', '.join(library.key_names[:6])} ...) "
            "match the rig's keys; rename the rig's shape keys or use a library made for it"
        )
    return mapped, unknown
