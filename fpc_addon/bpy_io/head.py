"""The actor's head rotation as F-curves on an object or a pose bone.

Angles come from :mod:`core.take.head_pose` (degrees, relative to the take's median head):
yaw positive when the actor turns to their own left, pitch positive when they nod down,
roll positive towards their right shoulder. A character faces -Y in Blender's front view,
so in world axes yaw turns about +Z, pitch about +X and roll about -Y. The world rotation
is carried into the target's own frame (parent and parent inverse for an object; the
bone's rest and its parents' current pose for a pose bone), so any rig orientation gets
the same head motion in world space.
"""

from __future__ import annotations

from collections.abc import Sequence

import bpy
import numpy as np
from mathutils import Matrix

from ...core.rig.spec import RigError
from .fcurves import write_action


def world_rotations(euler_deg: np.ndarray) -> list[Matrix]:
    """3x3 world-space rotations of a -Y-facing head, one per frame of ``euler_deg (T, 3)``
    (yaw, pitch, roll degrees); NaN frames give the identity."""
    out = []
    for yaw, pitch, roll in np.nan_to_num(np.asarray(euler_deg, np.float64)):
        rz = Matrix.Rotation(np.radians(yaw), 3, "Z")
        rx = Matrix.Rotation(np.radians(pitch), 3, "X")
        ry = Matrix.Rotation(np.radians(-roll), 3, "Y")
        out.append(rz @ rx @ ry)
    return out


def resolve_head_target(name: str, option: str = "--head-target"):
    """``"Object"`` or ``"Armature:Bone"`` -> ``(object, pose bone or None)``; RigError with
    the names that exist otherwise (naming ``option``, the setting it came from)."""
    obj_name, _, bone_name = name.partition(":")
    obj = bpy.data.objects.get(obj_name)
    if obj is None:
        raise RigError(f"{option} {name!r}: no object {obj_name!r} in the file")
    if not bone_name:
        return obj, None
    if obj.type != "ARMATURE" or obj.pose is None:
        raise RigError(f"{option} {name!r}: {obj_name!r} is not an armature")
    bone = obj.pose.bones.get(bone_name)
    if bone is None:
        bones = ", ".join(b.name for b in obj.pose.bones) or "none"
        raise RigError(f"{option} {name!r}: no bone {bone_name!r} (bones: {bones})")
    return obj, bone


def local_rotations(name: str, euler_deg: np.ndarray, option: str = "--head-target"):
    """Target ``name``'s own Euler rotations ``(T, 3)`` radians (its rotation mode; a
    quaternion mode becomes XYZ) that turn the head by ``euler_deg (T, 3)`` in world
    space from its current pose. Returns ``(object, pose bone or None, data path,
    eulers)``."""
    obj, bone = resolve_head_target(name, option)
    rotations = world_rotations(euler_deg)
    quaternion_modes = ("QUATERNION", "AXIS_ANGLE")
    if bone is None:
        posed, world = obj, obj.matrix_world
        path = "rotation_euler"
    else:
        posed, world = bone, obj.matrix_world @ bone.matrix  # includes the parents' pose
        path = f'pose.bones["{bpy.utils.escape_identifier(bone.name)}"].rotation_euler'
    rest = posed.matrix_basis.to_3x3().normalized()  # the pose the head turns from
    # The frame the local rotation lives in, in world axes: parent, parent inverse, bone
    # rest and parent bones' pose included (world = frame @ basis).
    frame = world.to_3x3().normalized() @ rest.inverted()
    local = [frame.inverted() @ r @ frame @ rest for r in rotations]
    if posed.rotation_mode in quaternion_modes:
        posed.rotation_mode = "XYZ"
    mode = posed.rotation_mode
    eulers = np.array([tuple(m.to_euler(mode)) for m in local], np.float32)
    return obj, bone, path, np.unwrap(eulers, axis=0)  # no 360-degree jumps between frames


def write_head_rotation(
    name: str, euler_deg: np.ndarray, frame_start: int = 1, action_name: str = "FPC head"
) -> bpy.types.Action:
    """Key the head rotation of every frame on target ``name`` (see
    :func:`resolve_head_target`) into a new action (the target's old action is kept with a
    fake user). Returns the action."""
    (action,) = write_rotations([(name, euler_deg, "--head-target")], frame_start, action_name)
    return action


def write_rotations(
    targets: Sequence[tuple[str, np.ndarray, str]], frame_start: int = 1, action_name: str = "FPC"
) -> list[bpy.types.Action]:
    """Key rotations on several targets at once: ``(name, euler_deg (T, 3), option)`` each,
    as :func:`write_head_rotation` keys one (an eye turns as a head does, from its current
    pose, in world axes). The targets of one object (the head and eye bones of one
    armature) share one new action, so that none replaces another's. Returns the new
    actions, one per object."""
    resolved = [local_rotations(name, euler, option) for name, euler, option in targets]
    owners: dict[str, tuple[bpy.types.Object, list]] = {}
    for obj, _, path, eulers in resolved:
        curves = owners.setdefault(obj.name, (obj, []))[1]
        curves += [(path, axis, eulers[:, axis]) for axis in range(3)]
    return [write_action(obj, curves, frame_start, action_name) for obj, curves in owners.values()]
