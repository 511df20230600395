"""The Capture panel's operator: the worker command it builds, and how it applies the
worker's weights and head rotation to the rig in this file."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")


@pytest.fixture
def rig_scene(registered, tmp_path):
    from fpc.fpc_addon.bpy_io.sample_rig import build_sample_rig

    scene = registered
    objects = build_sample_rig(2)
    scene.fpc_rig.target = objects[0]
    video = tmp_path / "shot1.mp4"
    video.write_bytes(b"not decoded here")
    scene.fpc_capture.video = str(video)
    blend = tmp_path / "scene.blend"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    return bpy.context.scene, blend, video


def test_capture_job_command(rig_scene, tmp_path):
    from fpc.operators.capture import FPC_OT_capture_video, capture_argv

    scene, blend, video = rig_scene
    argv = capture_argv(scene, str(blend))
    work = tmp_path / "scene_fpc"
    assert argv[:6] == ["capture", "--blend", str(blend), "--video", str(video), "--target"]
    assert argv[6] == "FPC_Head_00"
    assert argv[argv.index("--take") + 1] == str(work / "shot1.fpctake")
    assert argv[argv.index("--cache") + 1] == str(work)
    assert argv[argv.index("--json") + 1] == str(work / "shot1_weights.json")
    assert "--no-gaze" not in argv
    scene.fpc_capture.gaze = False
    assert capture_argv(scene, str(blend))[-1] == "--no-gaze"
    scene.fpc_capture.video = str(tmp_path / "gone.mp4")
    with pytest.raises(ValueError, match="gone.mp4: video not found"):
        capture_argv(scene, str(blend))
    bpy.ops.wm.read_factory_settings(use_empty=True)  # an unsaved file
    with pytest.raises(ValueError, match="save the .blend first"):
        FPC_OT_capture_video.job_argv(None, SimpleNamespace(scene=bpy.context.scene))


def test_capture_result_becomes_an_action_and_a_head_rotation(rig_scene, tmp_path):
    from fpc.core.solve.export import write_weights_json
    from fpc.fpc_addon.bpy_io.fcurves import read_shape_key_action
    from fpc.fpc_addon.bpy_io.rig import shape_key_names
    from fpc.operators.capture import FPC_OT_capture_video

    scene, _blend, _video = rig_scene
    target = scene.fpc_rig.target
    keys = shape_key_names(target)
    weights = np.zeros((6, len(keys)), np.float32)
    weights[:, keys.index("jawOpen")] = np.linspace(0, 1, 6)
    head = np.zeros((6, 3), np.float32)
    head[:, 0] = np.linspace(0, 20, 6)  # a turn to the actor's left
    path = tmp_path / "scene_fpc" / "shot1_weights.json"
    eyes = np.zeros((6, 2, 2), np.float32)
    eyes[:, :, 0] = np.linspace(0, -15, 6)[:, None]  # both eyes to the actor's right
    write_weights_json(path, keys, weights, 1, 30.0, head_euler=head, eye_euler=eyes)
    empty = bpy.data.objects.new("HeadCtl", None)
    scene.collection.objects.link(empty)
    scene.fpc_capture.head_target = empty
    eye_objects = []
    for side in ("left", "right"):  # eyes as objects of their own, turned by the gaze
        eye_objects.append(bpy.data.objects.new(f"Eye_{side}", None))
        scene.collection.objects.link(eye_objects[-1])
        setattr(scene.fpc_capture, f"{side}_eye", eye_objects[-1])
    said = FPC_OT_capture_video.job_finished(scene, None)
    assert said == "action 'shot1' on FPC_Head_00: 6 frames"
    key = target.data.shape_keys
    back = read_shape_key_action(key, keys, np.arange(1, 7))
    np.testing.assert_allclose(back, weights, atol=1e-6)
    assert (scene.frame_start, scene.frame_end, scene.render.fps) == (1, 6, 30)
    scene.frame_set(6)
    assert empty.rotation_euler.z == pytest.approx(np.radians(20), abs=1e-4)
    for eye in eye_objects:
        assert eye.rotation_euler.z == pytest.approx(np.radians(-15), abs=1e-4)
