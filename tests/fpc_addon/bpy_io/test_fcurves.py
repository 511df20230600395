"""Shape-key F-curves: bulk write into a new action, read back through Blender, old action kept."""

from __future__ import annotations

import numpy as np
import pytest
from synthetic_solve import KEYS, make_rig, write_solve_cache


def test_write_then_read_back_and_evaluate_in_scene(clean_scene, tmp_path):
    bpy = pytest.importorskip("bpy")
    from fpc.fpc_addon.bpy_io.fcurves import read_shape_key_action, write_shape_key_action

    obj = make_rig(bpy)
    key = obj.data.shape_keys
    # the user's own animation on the Key
    key.key_blocks["jawOpen"].value = 0.7
    key.key_blocks["jawOpen"].keyframe_insert("value", frame=1)
    old = key.animation_data.action
    old_name = old.name

    rng = np.random.default_rng(0)
    weights = rng.random((40, 3)).astype(np.float32)
    action = write_shape_key_action(key, KEYS, weights, frame_start=5, action_name="take_01")
    assert action.name == "take_01" and key.animation_data.action == action
    assert old.use_fake_user and old.name in bpy.data.actions
    frames = np.arange(5, 45)
    back = read_shape_key_action(key, KEYS, frames)
    np.testing.assert_allclose(back, weights, atol=1e-6)
    # linear between frames
    mid = read_shape_key_action(key, KEYS, [5.5])
    np.testing.assert_allclose(mid[0], (weights[0] + weights[1]) / 2, atol=1e-6)
    # the scene evaluates the new action
    bpy.context.scene.frame_set(17)
    assert key.key_blocks['eye"Blink_L'].value == pytest.approx(weights[12, 1], abs=1e-6)
    # a second apply makes another action; both earlier ones survive a save and reload
    write_shape_key_action(key, KEYS, weights * 0.5, frame_start=5, action_name="take_01")
    assert key.animation_data.action.name != "take_01"
    path = tmp_path / "solved.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(path))
    bpy.ops.wm.open_mainfile(filepath=str(path))
    assert {old_name, "take_01"} <= set(bpy.data.actions.keys())
    key = bpy.data.objects["Face"].data.shape_keys
    np.testing.assert_allclose(read_shape_key_action(key, KEYS, frames), weights * 0.5, atol=1e-6)


def test_errors_name_the_problem(clean_scene):
    bpy = pytest.importorskip("bpy")
    from fpc.core.rig.spec import RigError
    from fpc.fpc_addon.bpy_io.fcurves import write_shape_key_action

    key = make_rig(bpy).data.shape_keys
    with pytest.raises(RigError, match="Face: shape keys browDown_L not found"):
        write_shape_key_action(key, ["browDown_L"], np.zeros((2, 1)))
    with pytest.raises(ValueError, match="do not match 3 shape keys"):
        write_shape_key_action(key, KEYS, np.zeros((2, 2)))


def test_keyframe_and_solve_operators(registered, tmp_path):
    bpy = pytest.importorskip("bpy")
    from fpc.fpc_addon.bpy_io.fcurves import read_shape_key_action
    from fpc.fpc_addon.props import solve as props_solve

    scene = registered
    obj = make_rig(bpy)
    key = obj.data.shape_keys
    key.key_blocks["jawOpen"].keyframe_insert("value", frame=3)
    old = key.animation_data.action
    scene.fpc_rig.target = obj
    inputs = write_solve_cache(tmp_path / "cache", KEYS)
    s = scene.fpc_solve
    s.inputs_dir = str(tmp_path / "cache")
    assert bpy.ops.fpc.load_solve_inputs() == {"FINISHED"}
    assert len(props_solve.STATE.icons) == 4  # thumbnails became preview icons

    assert bpy.ops.fpc.suggest_keyframes() == {"FINISHED"}
    # 1/s, each snapped within 0.5 s to the frame farthest from the neutral code
    assert [k.frame for k in s.keyframes] == [10, 30, 45]
    # frame 45 is nearest the last library pose (mouthSmile_L) for both halves
    assert s.keyframes[2].upper_pose == 3 and s.keyframes[2].lower_pose == 3
    scene.frame_set(1 + 12)
    assert bpy.ops.fpc.add_keyframe() == {"FINISHED"}
    assert [k.frame for k in s.keyframes] == [10, 12, 30, 45] and s.active_keyframe == 1
    proposals = props_solve.active_proposals(s, "lower")
    assert 1 <= len(proposals) <= 6 and len(set(proposals)) == len(proposals)
    assert bpy.ops.fpc.pick_proposal(half="lower", pose=1) == {"FINISHED"}
    assert s.keyframes[1].lower_pose == 1
    assert bpy.ops.fpc.remove_keyframe() == {"FINISHED"}
    assert [k.frame for k in s.keyframes] == [10, 30, 45]
    assert bpy.ops.fpc.jump_to_keyframe(index=1) == {"FINISHED"} and scene.frame_current == 31

    s.method = "GP"  # the paper's path: the picks hold exactly at their keyframes
    assert bpy.ops.fpc.solve_take() == {"FINISHED"}
    weights = props_solve.STATE.weights
    assert weights.shape == (48, 3)
    np.testing.assert_allclose(weights[45], inputs.library_weights[3], atol=1e-4)
    # live preview: scrubbing sets the shape keys from the solve
    scene.frame_set(1 + 47)
    assert key.key_blocks["mouthSmile_L"].value == pytest.approx(weights[47, 2], abs=1e-5)

    assert bpy.ops.fpc.apply_solve() == {"FINISHED"}
    assert key.animation_data.action.name == "take_07"
    assert old.name in bpy.data.actions and old.use_fake_user
    back = read_shape_key_action(key, KEYS, np.arange(1, 49))
    np.testing.assert_allclose(back, weights, atol=1e-6)
    out = tmp_path / "w.json"
    assert bpy.ops.fpc.export_weights(filepath=str(out)) == {"FINISHED"}
    assert out.is_file()
