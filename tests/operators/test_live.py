"""The Live panel's operators: Start, Calibrate, Record and Stop drive a worker and the
rig; the recording becomes an action and a take; a killed worker leaves Blender clean."""

from __future__ import annotations

import functools
import sys
import time
from pathlib import Path

import numpy as np
import pytest

bpy = pytest.importorskip("bpy")

FAKE = Path(__file__).with_name("fake_live_worker.py")
EXTRA: list[str] = []  # more arguments for the stand-in worker


@pytest.fixture
def live_scene(registered, tmp_path, monkeypatch):
    from fpc.fpc_addon.bpy_io.rig import shape_key_names
    from fpc.fpc_addon.bpy_io.sample_rig import build_sample_rig
    from fpc.fpc_addon.jobs.live_session import LiveSession
    from fpc.operators import live as live_ops

    scene = registered
    target = build_sample_rig(1)[0]
    scene.fpc_rig.target = target
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "scene.blend"))
    keys = shape_key_names(target)[:4]
    fake = functools.partial(
        LiveSession, python=sys.executable, launcher=(str(FAKE),)
    )  # the worker: the stand-in, told the rig's first keys

    def session(argv, apply_frame, preferred=""):
        return fake([*argv, "--keys", ",".join(keys), *EXTRA], apply_frame)

    monkeypatch.setattr(live_ops, "LiveSession", session)
    return bpy.context.scene, target, keys


def _run_until(condition, timeout=20.0):
    from fpc.fpc_addon.jobs import registry

    end = time.monotonic() + timeout
    while time.monotonic() < end:
        registry.poll_jobs()
        if condition():
            return True
        time.sleep(0.01)
    return False


def _session():
    from fpc.fpc_addon.jobs import registry

    entry = registry.JOBS.get("live")
    return None if entry is None else entry.task


def test_a_recording_is_filtered_forward_and_back_from_its_raw_frames():
    """The recording's action: the frames' weights before the filter, filtered forward and
    back (no causal lag); a dropped frame filled between its neighbours; frames without
    a solved face (and a stand-in worker's, with no ``raw``) as shown."""
    from fpc.core.pipeline import solving
    from fpc.core.solve import dense
    from fpc.operators.live import frames_to_result

    keys = ["jawOpen", "mouthSmile_L"]
    rng = np.random.default_rng(3)
    raw = rng.uniform(0, 1, (12, 2)).round(4)
    frames = [
        {"i": i, "w": [0.5, 0.5], "raw": list(raw[i]), "seg": 1, "head": [0, 0, 0]}
        for i in range(12)
        if i != 7  # dropped by the solve
    ]
    frames[0]["raw"] = None  # no face at the first frame
    result = frames_to_result(frames, keys, 25.0, "rec", 1)
    assert result.frame_count == 12 and result.key_names == keys
    solved = [i for i in range(1, 12) if i != 7]
    want = dense.filter_weights(raw[solved], 25.0, *solving.filter_settings(keys))
    np.testing.assert_allclose(result.weights[solved], np.clip(want, 0, 1), atol=1e-6)
    np.testing.assert_allclose(result.weights[7], (result.weights[6] + result.weights[8]) / 2)
    np.testing.assert_allclose(result.weights[0], [0.5, 0.5])
    for frame in frames:
        del frame["raw"], frame["seg"]
    np.testing.assert_allclose(frames_to_result(frames, keys, 25.0, "rec", 1).weights, 0.5)


def test_live_command_of_the_panel(live_scene, tmp_path):
    from fpc.operators.live import live_argv

    scene, target, _ = live_scene
    argv = live_argv(scene, "scene.blend")
    assert argv[:5] == ["live", "--blend", "scene.blend", "--target", target.name]
    assert argv[argv.index("--camera") + 1] == "0" and "--width" in argv
    scene.fpc_live.source = "VIDEO"
    scene.fpc_live.video = str(tmp_path / "gone.mp4")
    with pytest.raises(ValueError, match="gone.mp4: video not found"):
        live_argv(scene, "scene.blend")
    (tmp_path / "shot.mp4").write_bytes(b"x")
    scene.fpc_live.video = str(tmp_path / "shot.mp4")
    argv = live_argv(scene, "scene.blend")
    assert argv[argv.index("--video") + 1] == str(tmp_path / "shot.mp4") and "--realtime" in argv


def test_start_record_stop_writes_an_action_and_a_take(live_scene):
    from fpc.fpc_addon.bpy_io.fcurves import read_shape_key_action
    from fpc.fpc_addon.jobs import registry

    scene, target, keys = live_scene
    blocks = target.data.shape_keys.key_blocks
    assert bpy.ops.fpc.live_start() == {"FINISHED"}
    assert not bpy.ops.fpc.live_start.poll()  # one live session at a time
    assert _run_until(lambda: _session() is not None and _session().applied > 3)
    assert any(blocks[k].value > 0 for k in keys[1:])  # the rig moves in the viewport
    assert bpy.ops.fpc.live_calibrate() == {"FINISHED"}
    assert bpy.ops.fpc.live_record() == {"FINISHED"}
    assert _run_until(lambda: len(_session().recorded) >= 30)
    assert "recording" in _session().status_text()
    kept = _session().recorded[0]  # as compact arrays until the recording ends
    assert kept["w"].dtype == np.float32 and kept["w"].shape == (len(keys),)
    assert bpy.ops.fpc.live_record() == {"FINISHED"}  # stop recording; live goes on
    shape_keys = target.data.shape_keys
    assert _run_until(lambda: shape_keys.animation_data and shape_keys.animation_data.action)
    action = shape_keys.animation_data.action
    assert action.name.startswith("scene_") and "live" in registry.JOBS
    video = Path(scene.fpc_capture.video)
    assert video.is_file() and video.parent.name == "live"  # the take, for Capture Video
    recorded = np.array(eval_json(video))  # the stand-in's "video": the frame indices
    frames = np.arange(scene.frame_start, scene.frame_start + len(recorded))
    assert (int(action.frame_range[0]), int(action.frame_range[1])) == (frames[0], frames[-1])
    got = read_shape_key_action(shape_keys, keys, frames)
    expected = (recorded[:, None] % 50) / 50 * (np.arange(len(keys)) + 1) / len(keys)
    np.testing.assert_allclose(got, expected, atol=2e-4)  # frame for frame the video's
    assert bpy.ops.fpc.live_stop() == {"FINISHED"}
    assert _run_until(lambda: "live" not in registry.JOBS)
    runtime = bpy.context.window_manager.fpc_runtime
    assert runtime.job_level == "INFO" and action.name in runtime.job_message
    assert not bpy.ops.fpc.live_stop.poll() and bpy.ops.fpc.live_start.poll()


def eval_json(path: Path):
    import json

    return json.loads(path.read_text())


def test_stop_without_recording_gives_the_rig_back(live_scene):
    from fpc.fpc_addon.jobs import registry

    scene, target, keys = live_scene
    blocks = target.data.shape_keys.key_blocks
    blocks[keys[2]].value = 0.25  # the artist's own value
    head = bpy.data.objects.new("HeadCtl", None)
    scene.collection.objects.link(head)
    head.rotation_euler = (0.1, 0.0, 0.0)
    scene.fpc_capture.head_target = head
    bpy.ops.fpc.live_start()
    assert _run_until(lambda: _session() is not None and _session().applied > 3)
    assert blocks[keys[2]].value != 0.25
    yaw = np.radians(_session().last_frame["head"][0])  # the head turns about world Z
    assert head.rotation_euler.z == pytest.approx(yaw, abs=1e-5) and yaw > 0
    bpy.ops.fpc.live_stop()
    assert _run_until(lambda: "live" not in registry.JOBS)
    assert blocks[keys[2]].value == pytest.approx(0.25)
    assert tuple(head.rotation_euler) == pytest.approx((0.1, 0.0, 0.0))
    assert target.data.shape_keys.animation_data is None or (
        target.data.shape_keys.animation_data.action is None
    )
    assert "nothing was recorded" in bpy.context.window_manager.fpc_runtime.job_message


def test_a_killed_worker_is_reported_and_blender_goes_on(live_scene):
    from fpc.fpc_addon.jobs import registry

    scene, target, keys = live_scene
    bpy.ops.fpc.live_start()
    assert _run_until(lambda: _session() is not None and _session().applied > 3)
    _session().process.kill()
    assert _run_until(lambda: "live" not in registry.JOBS)
    runtime = bpy.context.window_manager.fpc_runtime
    assert runtime.job_level == "ERROR" and "killed" in runtime.job_message
    assert bpy.ops.fpc.live_start.poll() and not bpy.ops.fpc.live_record.poll()


def test_the_panel_shows_a_running_session(live_scene):
    from strict_layout import draw_panel

    from fpc.fpc_addon.jobs import registry
    from fpc.panels.live import FPC_PT_live

    bpy.ops.fpc.live_start()
    assert _run_until(lambda: _session() is not None and _session().applied > 3)
    drawn = draw_panel(FPC_PT_live, bpy.context)
    assert any(label.startswith("Live capture: ") and "fps" in label for label in drawn.labels())
    bpy.ops.fpc.live_stop()
    assert _run_until(lambda: "live" not in registry.JOBS)
    drawn = draw_panel(FPC_PT_live, bpy.context)
    assert drawn.operators() == ["fpc.live_start"]
    # the head and eye targets it turns: the Capture panel's own settings, drawn here too
    assert {"head_target", "left_eye", "right_eye", "gaze"} <= set(drawn.props())


@pytest.mark.usefixtures("one_torch_thread")
@pytest.mark.pipeline
def test_a_video_as_the_camera_through_the_panel(
    rendered_performance, registered, tmp_path, monkeypatch
):
    """The real worker: ``fpc live`` on the rendered performance, Record, the video's end."""
    from fpc.fpc_addon.bpy_io.fcurves import read_shape_key_action
    from fpc.fpc_addon.jobs import registry
    from fpc.operators import live as live_ops

    root, blend, frames, keys, truth = rendered_performance
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    scene = bpy.context.scene
    scene.fpc_rig.target = bpy.data.objects["FPC_Head_00"]
    bpy.ops.wm.save_as_mainfile(filepath=str(tmp_path / "live.blend"))
    scene.fpc_live.source = "VIDEO"
    scene.fpc_live.video = str(frames / "%05d.png")
    quick = live_ops.live_argv

    def argv(*args):
        # A small encoder, a short calibration: the take is 24 frames. Every frame solved
        # (not --realtime): on a machine busy with other suites, the video played at its
        # rate dropped the first frames, and the calibration took a half-open jaw as the
        # neutral (r 0.50); frames dropped are test_live_run's and frames_to_result's.
        played = [a for a in quick(*args) if a != "--realtime"]
        return [*played, "--schedule-scale", "0.02", "--calibration", "0.1"]

    monkeypatch.setattr(live_ops, "live_argv", argv)
    spans = []  # the source frames each recording covers, as the worker said
    done = live_ops._recording_done

    def recording_done(session, driver, frames, path, first, last, fps):
        spans.append((first, last))
        return done(session, driver, frames, path, first, last, fps)

    monkeypatch.setattr(live_ops, "_recording_done", recording_done)
    assert bpy.ops.fpc.live_start() == {"FINISHED"}
    assert _run_until(lambda: _session() is not None and bool(_session().keys), timeout=120)
    assert bpy.ops.fpc.live_record() == {"FINISHED"}
    assert _run_until(lambda: "live" not in registry.JOBS, timeout=60)  # the video ended
    runtime = bpy.context.window_manager.fpc_runtime
    assert runtime.job_level == "INFO" and "action" in runtime.job_message, runtime.job_message
    video = Path(scene.fpc_capture.video)
    assert video.is_file() and video.suffix == ".mp4"
    shape_keys = bpy.data.objects["FPC_Head_00"].data.shape_keys
    action = shape_keys.animation_data.action
    first, last = (int(x) for x in action.frame_range)
    got = read_shape_key_action(shape_keys, keys, np.arange(first, last + 1))
    assert len(got) >= 12 and len(spans) == 1
    first, last = spans[0]
    assert last - first + 1 == len(got)  # one row per source frame, dropped ones filled
    jaw = keys.index("jawOpen")
    performed = truth[first : last + 1, jaw]
    assert np.corrcoef(got[:, jaw], performed)[0, 1] > 0.7


def test_a_file_load_stops_the_session_and_its_worker(live_scene, tmp_path):
    from fpc.fpc_addon.jobs import registry

    bpy.ops.fpc.live_start()
    assert _run_until(lambda: _session() is not None and _session().applied > 3)
    session = _session()
    bpy.ops.wm.open_mainfile(filepath=str(tmp_path / "scene.blend"))
    assert "live" not in registry.JOBS
    assert session.process.poll() is not None  # the worker ended with it
    assert "Live capture stopped" in bpy.context.window_manager.fpc_runtime.job_message


def test_a_camera_unplugged_mid_take_keeps_the_recording(live_scene, monkeypatch):
    from fpc.fpc_addon.jobs import registry

    scene, target, keys = live_scene
    monkeypatch.setattr(sys.modules[__name__], "EXTRA", ["--unplug-after", "60"])
    bpy.ops.fpc.live_start()
    assert _run_until(lambda: _session() is not None and _session().applied > 3)
    bpy.ops.fpc.live_record()
    assert _run_until(lambda: "live" not in registry.JOBS)  # the camera went away
    runtime = bpy.context.window_manager.fpc_runtime
    assert runtime.job_level == "INFO"
    assert runtime.job_message.startswith(
        "Live capture finished: camera 0 stopped delivering frames (unplugged?); action"
    )
    recorded = eval_json(Path(scene.fpc_capture.video))
    action = target.data.shape_keys.animation_data.action
    assert recorded[-1] == 59 and action.frame_range[1] - action.frame_range[0] + 1 == len(recorded)


def test_eye_bones_turn_live_and_a_recording_keys_them(live_scene):
    """The Capture panel's eye targets follow the worker's gaze in the viewport and are
    keyed with the recording; Stop puts them back."""
    from eye_rig import eye_armature

    from fpc.core.solve.gaze import EYE_YAW_DEG
    from fpc.fpc_addon.jobs import registry

    scene, target, _ = live_scene
    arm = eye_armature("Arm", scene)
    bpy.context.view_layer.update()
    rest = {n: (arm.matrix_world @ b.matrix).to_3x3() for n, b in arm.pose.bones.items()}
    s = scene.fpc_capture
    s.left_eye, s.left_eye_bone, s.right_eye, s.right_eye_bone = arm, "eye.L", arm, "eye.R"
    s.gaze = False
    with pytest.raises(RuntimeError, match="eye targets turn with the gaze"):
        bpy.ops.fpc.live_start()
    s.gaze = True
    assert bpy.ops.fpc.live_start() == {"FINISHED"}
    assert _run_until(lambda: _session() is not None and _session().applied > 3)
    look = _session().last_frame["gaze"][2]  # eyeLookOutLeft
    bpy.context.view_layer.update()
    assert look > 0
    for name, bone in arm.pose.bones.items():  # both turn to the actor's left: world +Z
        turn = (arm.matrix_world @ bone.matrix).to_3x3() @ rest[name].inverted()
        assert np.degrees(turn.to_euler().z) == pytest.approx(EYE_YAW_DEG * look, abs=1e-3)
    assert bpy.ops.fpc.live_record() == {"FINISHED"}
    assert _run_until(lambda: len(_session().recorded) >= 20)
    assert bpy.ops.fpc.live_record() == {"FINISHED"}
    assert _run_until(lambda: arm.animation_data and arm.animation_data.action)
    paths = {fc.data_path for fc in _fcurves(arm.animation_data.action)}
    assert paths == {f'pose.bones["{n}"].rotation_euler' for n in ("eye.L", "eye.R")}
    bpy.ops.fpc.live_stop()
    assert _run_until(lambda: "live" not in registry.JOBS)


def _fcurves(action):
    from fpc.fpc_addon.bpy_io.fcurves import every_curve

    return every_curve(action)
