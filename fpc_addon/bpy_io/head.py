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


class TurnFrame:
    """Where a target's own rotation lives, taken from its pose when made: the object or
    pose bone, its data path, its current rotation (the pose it turns from) and the frame,
    in world axes, that its local rotation lives in (parent, parent inverse, bone rest and
    the parent bones' pose included: world = frame @ basis). Made once, it turns the
    target the same way however its parents have moved since: an eye bone's turn is then
    carried by the head's (a live session makes one at Start and turns by it every frame).
    """

    def __init__(self, name: str, option: str = "--head-target") -> None:
        self.obj, self.bone = resolve_head_target(name, option)
        bone = self.bone
        if bone is None:
            posed, world = self.obj, self.obj.matrix_world
            self.path = "rotation_euler"
        else:
            posed, world = bone, self.obj.matrix_world @ bone.matrix  # the parents' pose
            self.path = f'pose.bones["{bpy.utils.escape_identifier(bone.name)}"].rotation_euler'
        if posed.rotation_mode in ("QUATERNION", "AXIS_ANGLE"):
            posed.rotation_mode = "XYZ"
        self.posed, self.mode = posed, posed.rotation_mode
        self.start = tuple(posed.rotation_euler)
        self.rest = posed.matrix_basis.to_3x3().normalized()
        self.frame = world.to_3x3().normalized() @ self.rest.inverted()

    def eulers(self, euler_deg: np.ndarray) -> np.ndarray:
        """The target's own Euler rotations ``(T, 3)`` radians (its rotation mode) that
        turn it by ``euler_deg (T, 3)`` (yaw, pitch, roll degrees) in world space from the
        pose it had when this was made; no 360-degree jumps between frames."""
        inverse = self.frame.inverted()
        local = [inverse @ r @ self.frame @ self.rest for r in world_rotations(euler_deg)]
        eulers = np.array([tuple(m.to_euler(self.mode)) for m in local], np.float32)
        return np.unwrap(eulers, axis=0)

    def turn(self, euler_deg: np.ndarray) -> None:
        """Pose the target turned by one frame's ``euler_deg (3,)`` (as :meth:`eulers`)."""
        self.posed.rotation_euler = tuple(float(x) for x in self.eulers(euler_deg[None])[0])

    def restore(self) -> None:
        """Put back the rotation the target had when this was made."""
        self.posed.rotation_euler = self.start


def local_rotations(name: str, euler_deg: np.ndarray, option: str = "--head-target"):
    """Target ``name``'s own Euler rotations ``(T, 3)`` radians (its rotation mode; a
    quaternion mode becomes XYZ) that turn the head by ``euler_deg (T, 3)`` in world
    space from its current pose (:class:`TurnFrame`). Returns ``(object, pose bone or
    None, data path, eulers)``."""
    frame = TurnFrame(name, option)
    return frame.obj, frame.bone, frame.path, frame.eulers(euler_deg)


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
