"""A rig laid out as users lay theirs out, built in the test: several small heads with the
same shape keys and 68 landmarks, side by side 0.3 m apart, rotated, scaled, parented to
an empty, deformed by an armature, subdivided at render time, one with its transform
applied into the mesh (its origin at the world origin), and separate eye and teeth
objects parented to the first head (the teeth with the rig's shape keys)."""

from __future__ import annotations

import math

import bpy
import numpy as np

KEYS = ["jawOpen", "eyeBlink_L", "eyeBlink_R"]
RADIUS = 0.1  # metres: a head about 0.2 m high


def head(
    name: str, keys=KEYS, radius: float = RADIUS, offset=(0.0, 0.0, 0.0), shift: float = 0.0
) -> bpy.types.Object:
    """A UV-sphere head facing -Y with shape keys (``jawOpen`` drops the chin, ``eyeBlink``
    moves the upper sides; any other key moves the whole front by ``shift`` radii along
    +X) and its 68 most frontal vertices marked as landmarks; ``offset`` is added to the
    mesh data (an applied transform)."""
    bpy.ops.mesh.primitive_uv_sphere_add(segments=32, ring_count=16, radius=radius)
    obj = bpy.context.object
    obj.name = name
    mesh = obj.data
    co = np.empty(len(mesh.vertices) * 3, dtype=np.float32)
    mesh.vertices.foreach_get("co", co)
    co = co.reshape(-1, 3) / radius
    moves = {
        "jawOpen": np.where(co[:, 2:3] < -0.2, [0.0, 0.0, -0.25], 0.0),
        "eyeBlink_L": np.where((co[:, 0:1] > 0.3) & (co[:, 2:3] > 0.0), [0.3, 0.0, 0.0], 0.0),
        "eyeBlink_R": np.where((co[:, 0:1] < -0.3) & (co[:, 2:3] > 0.0), [-0.3, 0.0, 0.0], 0.0),
    }
    base = (co * radius + np.asarray(offset, np.float32)).astype(np.float32)
    mesh.vertices.foreach_set("co", base.ravel())
    obj.shape_key_add(name="Basis")
    for key in keys:
        move = moves.get(key, np.where(co[:, 1:2] < 0.0, [shift, 0.0, 0.0], 0.0))
        block = obj.shape_key_add(name=key)
        block.value = 0.0
        block.data.foreach_set("co", (base + move * radius).astype(np.float32).ravel())
    values = np.full(len(co), -1, dtype=np.int32)
    front = np.argsort(co[:, 1], kind="stable")[:68]
    values[front] = np.arange(68, dtype=np.int32)
    mesh.attributes.new("fpc_landmark", "INT", "POINT").data.foreach_set("value", values)
    mesh.materials.append(_material(f"{name}_skin", (0.8, 0.6, 0.5)))
    mesh.update()
    return obj


def _material(name: str, rgb) -> bpy.types.Material:
    material = bpy.data.materials.new(name)
    material.diffuse_color = (*rgb, 1.0)
    return material


def _child(parent, name: str, primitive, location, rgb, **kw) -> bpy.types.Object:
    primitive(location=location, **kw)
    obj = bpy.context.object
    obj.name = name
    obj.data.materials.append(_material(f"{name}_mat", rgb))
    obj.parent = parent
    return obj


def users_rig() -> dict[str, bpy.types.Object]:
    """Five identities with the same keys, each placed another way (names are the keys)."""
    r = RADIUS
    target = head("Target")
    target["fpc_identity"] = 0
    for side, x in (("L", 0.4), ("R", -0.4)):
        _child(
            target,
            f"Eye_{side}",
            bpy.ops.mesh.primitive_ico_sphere_add,
            (x * r, -0.9 * r, 0.25 * r),
            (0.1, 0.2, 0.9),  # blue: visible in the render
            radius=0.2 * r,
        )
    teeth = _child(
        target,
        "Teeth",
        bpy.ops.mesh.primitive_cube_add,
        (0.0, -0.95 * r, -0.45 * r),
        (0.95, 0.95, 0.95),
        size=0.2 * r,
    )
    teeth.shape_key_add(name="Basis")  # the rig's keys: jawOpen drops the lower teeth
    for key in KEYS:
        block = teeth.shape_key_add(name=key)
        block.value = 0.0
        if key == "jawOpen":
            for point in block.data:
                point.co.z -= 0.25 * r

    turned = head("Turned")  # rotated, 1.3 times larger, subdivided at render time only
    turned.location = (0.3, 0.0, 0.0)
    turned.rotation_euler = (0.0, 0.0, math.radians(30.0))
    turned.scale = (1.3, 1.3, 1.3)
    sub = turned.modifiers.new("Subdivision", "SUBSURF")
    sub.levels, sub.render_levels = 0, 1

    empty = bpy.data.objects.new("HeadRoot", None)  # parented: an empty places the head
    bpy.context.scene.collection.objects.link(empty)
    empty.location = (0.6, 0.1, -0.05)
    empty.rotation_euler = (math.radians(15.0), 0.0, 0.0)
    empty.scale = (0.8, 0.8, 0.8)
    parented = head("Parented")
    parented.parent = empty
    parented.location = (0.0, 0.0, 0.02)

    arm_data = bpy.data.armatures.new("Skeleton")
    rig = bpy.data.objects.new("Skeleton", arm_data)
    bpy.context.scene.collection.objects.link(rig)
    rig.location = (0.9, 0.0, -0.1)
    bpy.context.view_layer.objects.active = rig
    bpy.ops.object.mode_set(mode="EDIT")
    bone = arm_data.edit_bones.new("head")
    bone.head, bone.tail = (0.0, 0.0, 0.0), (0.0, 0.0, 0.1)
    bpy.ops.object.mode_set(mode="OBJECT")
    posed = head("Posed", offset=(0.0, 0.0, 0.1))  # deformed by a bone turned 20 degrees
    posed.parent = rig
    group = posed.vertex_groups.new(name="head")
    group.add(list(range(len(posed.data.vertices))), 1.0, "REPLACE")
    posed.modifiers.new("Armature", "ARMATURE").object = rig
    pose_bone = rig.pose.bones["head"]
    pose_bone.rotation_mode = "XYZ"
    pose_bone.rotation_euler = (0.0, 0.0, math.radians(20.0))

    applied = head("Applied", offset=(1.2, 0.0, -0.08))  # origin at the world origin
    bpy.context.view_layer.update()
    return {o.name: o for o in (target, turned, parented, posed, applied)}
