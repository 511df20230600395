"""Head rotation F-curves on an object or a pose bone: signs, evaluated world rotations."""

from __future__ import annotations

import math

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

from mathutils import Euler, Matrix  # noqa: E402

from fpc.core.rig.spec import RigError  # noqa: E402
from fpc.core.take import head_pose as hp  # noqa: E402
from fpc.fpc_addon.bpy_io import head  # noqa: E402

EULER = np.array(
    [[0, 0, 0], [15, 0, 0], [-10, 8, 0], [5, -12, 20], [30, 10, -15], [np.nan, 0, 0]], np.float64
)  # yaw, pitch, roll degrees; the last frame has no face


def _m(matrix) -> np.ndarray:
    return np.array(matrix, np.float64)


def test_world_rotation_signs():
    nose, top = np.array([0.0, -1.0, 0.0]), np.array([0.0, 0.0, 1.0])
    (yaw,) = head.world_rotations(np.array([[20.0, 0, 0]]))
    (pitch,) = head.world_rotations(np.array([[0, 20.0, 0]]))
    (roll,) = head.world_rotations(np.array([[0, 0, 20.0]]))
    s = math.sin(math.radians(20))
    np.testing.assert_allclose((_m(yaw) @ nose)[0], s, atol=1e-6)  # nose to +X
    np.testing.assert_allclose((_m(pitch) @ nose)[2], -s, atol=1e-6)  # nose down
    np.testing.assert_allclose((_m(roll) @ top)[0], -s, atol=1e-6)  # head top to -X
    for m in (yaw, pitch, roll):
        np.testing.assert_allclose(np.linalg.det(_m(m)), 1.0, atol=1e-6)


def test_world_rotations_are_the_camera_rotations_in_blender_axes():
    # camera (x right, y down, z away) seen from the front of a -Y-facing head: X, -Z, +Y
    cam_to_world = np.array([[1.0, 0, 0], [0, 0, 1], [0, -1, 0]])
    e = np.random.default_rng(0).uniform(-40, 40, (8, 3))
    got = np.stack([_m(m) for m in head.world_rotations(e)])
    want = cam_to_world @ hp.euler_to_rotation(e) @ cam_to_world.T
    np.testing.assert_allclose(got, want, atol=1e-6)
    (nan,) = head.world_rotations(np.array([[np.nan, np.nan, np.nan]]))
    np.testing.assert_allclose(_m(nan), np.eye(3), atol=1e-12)


def _world_at_frames(get_world, frames) -> np.ndarray:
    scene = bpy.context.scene
    out = []
    for f in frames:
        scene.frame_set(int(f))
        out.append(_m(get_world().to_3x3().normalized()))
    return np.stack(out)


def _expected(rest_world: np.ndarray) -> np.ndarray:
    return np.stack([_m(r) @ rest_world for r in head.world_rotations(EULER)])


def test_write_head_rotation_on_an_object(clean_scene):
    obj = bpy.data.objects.new("Head", None)
    clean_scene.collection.objects.link(obj)
    obj.rotation_euler = (0.2, -0.3, 0.5)
    obj.keyframe_insert("location", frame=1)  # the user's own animation
    old = obj.animation_data.action
    bpy.context.view_layer.update()
    rest = _m(obj.matrix_world.to_3x3())
    action = head.write_head_rotation("Head", EULER, frame_start=3, action_name="take head")
    assert action.name == "take head" and obj.animation_data.action == action
    assert old.use_fake_user and old.name in bpy.data.actions
    got = _world_at_frames(lambda: obj.matrix_world, range(3, 3 + len(EULER)))
    np.testing.assert_allclose(got, _expected(rest), atol=1e-5)


def test_write_head_rotation_quaternion_object_keeps_its_rest(clean_scene):
    obj = bpy.data.objects.new("Head", None)
    clean_scene.collection.objects.link(obj)
    obj.rotation_mode = "QUATERNION"
    obj.rotation_quaternion = Euler((0.4, 0.1, -0.6)).to_quaternion()
    bpy.context.view_layer.update()
    rest = _m(obj.matrix_world.to_3x3())
    head.write_head_rotation("Head", EULER)
    assert obj.rotation_mode == "XYZ"
    got = _world_at_frames(lambda: obj.matrix_world, range(1, 1 + len(EULER)))
    np.testing.assert_allclose(got, _expected(rest), atol=1e-5)


def _parented(scene, parent_inverse: bool):
    parent = bpy.data.objects.new("Body", None)
    child = bpy.data.objects.new("Head", None)
    for o in (parent, child):
        scene.collection.objects.link(o)
    parent.rotation_euler = (0.3, 0.5, -0.7)
    parent.location = (1.0, 2.0, 0.5)
    bpy.context.view_layer.update()
    child.parent = parent
    if parent_inverse:  # as Ctrl+P (keep transform) sets it
        child.matrix_parent_inverse = parent.matrix_world.inverted()
    child.rotation_euler = (0.1, 0.0, 0.4)
    bpy.context.view_layer.update()
    return child


def test_write_head_rotation_on_a_parented_object(clean_scene):
    child = _parented(clean_scene, parent_inverse=False)
    rest = _m(child.matrix_world.to_3x3())
    head.write_head_rotation("Head", EULER)
    got = _world_at_frames(lambda: child.matrix_world, range(1, 1 + len(EULER)))
    np.testing.assert_allclose(got, _expected(rest), atol=1e-5)


def test_write_head_rotation_on_an_object_parented_with_an_inverse(clean_scene):
    child = _parented(clean_scene, parent_inverse=True)
    rest = _m(child.matrix_world.to_3x3())
    head.write_head_rotation("Head", EULER)
    got = _world_at_frames(lambda: child.matrix_world, range(1, 1 + len(EULER)))
    np.testing.assert_allclose(got, _expected(rest), atol=1e-5)


def _armature(scene, bones: dict[str, tuple[tuple, tuple, float]]):
    """Armature object "Arm" (rotated in the world) with ``name -> (head, tail, roll)``."""
    arm = bpy.data.objects.new("Arm", bpy.data.armatures.new("Arm"))
    scene.collection.objects.link(arm)
    arm.rotation_euler = (0.0, 0.0, 0.6)
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        for name, (h, t, roll) in bones.items():
            eb = arm.data.edit_bones.new(name)
            eb.head, eb.tail, eb.roll = h, t, roll
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
    bpy.context.view_layer.update()
    return arm


@pytest.mark.parametrize(
    "bone",
    [((0, 0, 0), (0, 0, 1), 0.0), ((0, 0, 0), (0, 0, 1), 1.2), ((0, 0, 1), (0, -0.5, 1.5), 0.3)],
    ids=["up", "up-rolled", "tilted"],
)
def test_write_head_rotation_on_a_pose_bone(clean_scene, bone):
    arm = _armature(clean_scene, {"Root": ((0, 0, -1), (0, 0, 0), 0.0), "Head": bone})
    pb = arm.pose.bones["Head"]
    pb.rotation_quaternion = Euler((0.1, 0.2, 0.0)).to_quaternion()  # a posed rest
    bpy.context.view_layer.update()
    rest = _m((arm.matrix_world @ pb.matrix).to_3x3().normalized())
    action = head.write_head_rotation("Arm:Head", EULER)
    assert arm.animation_data.action == action and pb.rotation_mode == "XYZ"
    assert arm.pose.bones["Root"].matrix_basis == Matrix.Identity(4)  # other bones untouched
    got = _world_at_frames(lambda: arm.matrix_world @ pb.matrix, range(1, 1 + len(EULER)))
    # the head's world motion is the same whatever the bone's direction and roll
    np.testing.assert_allclose(got, _expected(rest), atol=1e-5)


def test_write_head_rotation_on_a_bone_under_a_posed_parent(clean_scene):
    arm = _armature(clean_scene, {"Neck": ((0, 0, -1), (0, 0, 0), 0.0)})
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        eb = arm.data.edit_bones.new("Head")
        eb.head, eb.tail = (0, 0, 0), (0, 0, 1)
        eb.parent = arm.data.edit_bones["Neck"]
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
    neck = arm.pose.bones["Neck"]
    neck.rotation_mode = "XYZ"
    neck.rotation_euler = (0.3, 0.0, 0.5)
    bpy.context.view_layer.update()
    pb = arm.pose.bones["Head"]
    rest = _m((arm.matrix_world @ pb.matrix).to_3x3().normalized())
    head.write_head_rotation("Arm:Head", EULER)
    got = _world_at_frames(lambda: arm.matrix_world @ pb.matrix, range(1, 1 + len(EULER)))
    np.testing.assert_allclose(got, _expected(rest), atol=1e-5)


def test_head_target_errors_name_what_exists(clean_scene):
    _armature(clean_scene, {"Neck": ((0, 0, 0), (0, 0, 1), 0.0), "Jaw": ((0, 0, 1), (0, -1, 1), 0)})
    mesh = bpy.data.objects.new("Plain", None)
    clean_scene.collection.objects.link(mesh)
    with pytest.raises(RigError, match=r"--head-target 'Nobody': no object 'Nobody' in the file"):
        head.write_head_rotation("Nobody", EULER)
    with pytest.raises(RigError, match=r"'Plain:Bone'.*'Plain' is not an armature"):
        head.write_head_rotation("Plain:Bone", EULER)
    with pytest.raises(RigError, match=r"no bone 'Head' \(bones: Neck, Jaw\)"):
        head.write_head_rotation("Arm:Head", EULER)
    obj, bone = head.resolve_head_target("Arm:Jaw")
    assert obj.name == "Arm" and bone.name == "Jaw"
    assert head.resolve_head_target("Plain") == (mesh, None)


def test_head_and_eye_bones_of_one_armature_share_one_action(clean_scene):
    """The eyes turn from the head's pose (children of the head bone), by their own gaze."""
    arm = _armature(clean_scene, {"Head": ((0, 0, 0), (0, 0, 0.2), 0.0)})
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        for name, x in (("eye.L", 0.03), ("eye.R", -0.03)):
            eb = arm.data.edit_bones.new(name)
            eb.head, eb.tail = (x, -0.08, 0.1), (x, -0.1, 0.1)  # pointing out of the face
            eb.parent = arm.data.edit_bones["Head"]
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
    bpy.context.view_layer.update()
    bones = {n: arm.pose.bones[n] for n in ("Head", "eye.L", "eye.R")}
    rest = {n: _m((arm.matrix_world @ b.matrix).to_3x3().normalized()) for n, b in bones.items()}
    look = np.zeros((len(EULER), 3))
    look[:, 0], look[:, 1] = np.linspace(-20, 20, len(EULER)), 7.0  # yaw across, a bit down
    actions = head.write_rotations(
        [("Arm:Head", EULER, "--head-target"), ("Arm:eye.L", look, "--left-eye-target"),
         ("Arm:eye.R", -look, "--right-eye-target")],
        frame_start=1, action_name="take head and eyes",
    )  # fmt: skip
    assert len(actions) == 1 and arm.animation_data.action == actions[0]
    head_rot = _expected(rest["Head"])
    for name, turn in (("eye.L", look), ("eye.R", -look)):
        got = _world_at_frames(lambda n=name: arm.matrix_world @ bones[n].matrix, range(1, 7))
        eye = np.stack([_m(r) for r in head.world_rotations(turn)])
        head_turn = np.einsum("tij,jk->tik", head_rot, rest["Head"].T)  # the head's own turn
        want = np.einsum("tij,tjk,kl->til", head_turn, eye, rest[name])
        np.testing.assert_allclose(got, want, atol=1e-5)
    with pytest.raises(RigError, match=r"--left-eye-target 'Arm:eye.X': no bone 'eye.X'"):
        head.write_rotations([("Arm:eye.X", look, "--left-eye-target")])


def test_a_turn_frame_turns_a_bone_from_its_start_pose_however_often_it_is_posed(clean_scene):
    """Live capture poses the head every frame from one TurnFrame made at Start: each turn
    is from the Start pose in world space, not from the pose the frame before left (the
    bone's world matrix has moved with it by then)."""
    arm = _armature(clean_scene, {"Root": ((0, 0, -1), (0, 0, 0), 0.0)})
    bpy.context.view_layer.objects.active = arm
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        eb = arm.data.edit_bones.new("Head")
        eb.head, eb.tail, eb.roll = (0, 0, 0), (0, -0.5, 1.0), 0.4
        eb.parent = arm.data.edit_bones["Root"]
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
    pb = arm.pose.bones["Head"]
    pb.rotation_mode = "XYZ"
    pb.rotation_euler = (0.2, 0.0, -0.1)  # the pose the head turns from
    bpy.context.view_layer.update()
    rest = _m((arm.matrix_world @ pb.matrix).to_3x3().normalized())
    start = tuple(pb.rotation_euler)
    frame = head.TurnFrame("Arm:Head")
    want = _expected(rest)
    for t in (1, 2, 3, 4, 3, 0):  # out of order, as a live face moves
        frame.turn(EULER[t])
        bpy.context.view_layer.update()
        got = _m((arm.matrix_world @ pb.matrix).to_3x3().normalized())
        np.testing.assert_allclose(got, want[t], atol=1e-5)
    frame.restore()
    assert tuple(pb.rotation_euler) == pytest.approx(start)
