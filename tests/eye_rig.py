"""An armature whose two bones turn a character's eyes, as rigs without eyeLook keys have."""

from __future__ import annotations

import bpy


def eye_armature(name: str, scene=None) -> bpy.types.Object:
    """Armature object ``name`` in ``scene`` (default the context's) with bones ``eye.L``
    and ``eye.R``, 3 cm either side of the middle, pointing out of a -Y-facing face."""
    arm = bpy.data.objects.new(name, bpy.data.armatures.new(name))
    (scene or bpy.context.scene).collection.objects.link(arm)
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        for bone, x in (("eye.L", 0.03), ("eye.R", -0.03)):
            edit = arm.data.edit_bones.new(bone)
            edit.head, edit.tail = (x, -0.08, 0.1), (x, -0.1, 0.1)
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
    return arm
