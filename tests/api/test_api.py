"""``fpc.api`` (run on bpy 5.0 only; the CLI tests reach it on the LTS releases): capture, solve with picked keyframes, apply, export, errors and cancel, on
a rendered performance of a held-out sample-head identity (tests/conftest.py)."""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def captured(rendered_performance):
    """One :func:`fpc.api.capture` of the performance, with what its callbacks heard."""
    from fpc import api

    root, blend, frames, keys, truth = rendered_performance
    heard, notes = [], []
    result = api.capture(
        frames,
        blend=blend,
        take=root / "api.fpctake",
        cache=root / "api_cache",
        schedule_scale=0.02,
        progress=lambda done, total, message: heard.append((done, total, message)),
        notify=notes.append,
    )
    return result, heard, notes


def test_capture_returns_weights_head_action_notes_and_timings(rendered_performance, captured):
    import bpy

    _root, _blend, _frames, keys, truth = rendered_performance
    result, heard, notes = captured
    assert result.key_names == keys and result.weights.shape == truth.shape
    jaw = keys.index("jawOpen")
    assert np.corrcoef(result.weights[:, jaw], truth[:, jaw])[0, 1] > 0.8
    assert result.head_euler.shape == (len(truth), 3) and np.abs(result.head_euler).max() < 5
    assert result.frame_count == len(truth) and result.fps > 0
    assert set(result.timings) == {"preprocess_s", "encoder_s", "solve_s"}
    assert {m.split(":")[0] for _, _, m in heard} == {"preprocess", "encoder"}
    assert heard[-1][0] == heard[-1][1]  # the last step ran to its end
    assert any("training the expression encoder: 3 identities" in n for n in notes)
    assert result.notes == notes
    shape_keys = result.target.data.shape_keys
    assert shape_keys.animation_data.action == result.action
    assert result.action.name in bpy.data.actions


def test_apply_again_makes_a_new_action_and_keeps_the_first(captured):
    import bpy

    from fpc import api

    result, _, _ = captured
    first = result.action.name
    second = api.apply(result)
    assert second.name != first and first in bpy.data.actions
    assert result.action == second


def test_solve_with_a_picked_keyframe_follows_the_pick(captured):
    from fpc import api

    result, _, _ = captured
    inputs = result.inputs
    proposed = api.proposals(inputs, 6)
    assert set(proposed) == {"upper", "lower"} and all(len(v) >= 1 for v in proposed.values())
    assert all(name in inputs.library_names for v in proposed.values() for name in v)
    # A pick far from what the automatic solve found at frame 6.
    lower = inputs.half_masks()["lower"]
    auto = result.weights[6]
    far = max(
        range(len(inputs.library_names)),
        key=lambda j: np.abs(inputs.library_weights[j][lower] - auto[lower]).sum(),
    )
    pick = api.keyframe(inputs, 6, {"lower": inputs.library_names[far]})
    picked = api.solve(inputs, [pick])
    before = np.abs(auto[lower] - inputs.library_weights[far][lower]).sum()
    after = np.abs(picked.weights[6][lower] - inputs.library_weights[far][lower]).sum()
    assert after < 0.25 * before
    gp = api.solve(inputs, [pick, api.keyframe(inputs, 20, {"lower": proposed["lower"][0]})],
                   method="gp")  # fmt: skip
    assert gp.weights.shape == result.weights.shape


def test_export_weights_round_trips(captured, tmp_path):
    from fpc import api
    from fpc.core.solve import export as wx

    result, _, _ = captured
    names, start, fps, weights = wx.read_weights_json(
        api.export_weights(result, tmp_path / "w.json")
    )
    assert names == result.key_names and start == result.frame_start and fps == result.fps
    np.testing.assert_allclose(weights, result.weights, atol=1e-6)
    csv = api.export_weights(result, tmp_path / "w.csv").read_text().splitlines()
    assert len(csv) == 1 + result.frame_count and "jawOpen" in csv[0]
    back = api.read_weights(tmp_path / "w.json")  # what the Capture panel applies
    assert result.eye_euler is not None and result.eye_euler.shape == (result.frame_count, 2, 2)
    np.testing.assert_allclose(back.eye_euler, result.eye_euler, atol=1e-3)


def test_eyes_turned_by_bones_are_keyed_from_the_irises(captured):
    from eye_rig import eye_armature

    from fpc import api

    result, _, _ = captured
    arm = eye_armature("Eyes")
    api.apply(result, left_eye="Eyes:eye.L", right_eye="Eyes:eye.R")
    action = arm.animation_data.action
    assert action.name == f"{result.take_name} eyes"
    curves = {(c.data_path, c.array_index) for c in every_curve(action)}
    assert curves == {
        (f'pose.bones["{b}"].rotation_euler', i) for b in ("eye.L", "eye.R") for i in range(3)
    }
    with pytest.raises(api.FPCError, match="the head and eye targets must differ"):
        api.apply(result, left_eye="Eyes:eye.L", right_eye="Eyes:eye.L")
    flat = api.CaptureResult(result.key_names, result.weights, result.fps)
    with pytest.raises(api.FPCError, match="no gaze.*capture again with gaze on"):
        api.apply(flat, right_eye="Eyes:eye.R")


def test_capture_refuses_bad_rotation_targets_before_it_starts(rendered_performance, tmp_path):
    from fpc import api

    _root, blend, frames, _keys, _truth = rendered_performance
    take = tmp_path / "never.fpctake"
    with pytest.raises(api.FPCError, match=r"--left-eye-target 'Nobody': no object 'Nobody'"):
        api.capture(frames, blend=blend, take=take, left_eye="Nobody")
    with pytest.raises(api.FPCError, match="eye targets turn with the gaze.*leave gaze on"):
        api.capture(frames, blend=blend, take=take, right_eye="FPC_Head_01", gaze=False)
    assert not take.exists()  # refused before the take was read


def every_curve(action):
    from fpc.fpc_addon.bpy_io.fcurves import every_curve as curves

    return curves(action)


def test_bad_requests_name_the_problem_and_the_fix(captured, rendered_performance, tmp_path):
    from fpc import api

    result, _, _ = captured
    root, blend, frames, _keys, _truth = rendered_performance
    with pytest.raises(api.FPCError, match=r"nope\.blend: \.blend file not found"):
        api.open_blend(tmp_path / "nope.blend")
    with pytest.raises(api.FPCError, match="frame 99 is outside the take"):
        api.keyframe(result.inputs, 99, {"lower": result.inputs.library_names[0]})
    with pytest.raises(api.FPCError, match="'noSuchPose' is not a pose of the library"):
        api.keyframe(result.inputs, 0, {"lower": "noSuchPose"})
    with pytest.raises(api.FPCError, match="the GP solve needs keyframes"):
        api.solve(result.inputs, method="gp")
    with pytest.raises(api.FPCError, match=r"w\.txt: weights are written as \.csv or \.json"):
        api.export_weights(result, tmp_path / "w.txt")
    with pytest.raises(api.FPCError, match="is a take of another video; pass overwrite=True"):
        api.preprocess(tmp_path, root / "api.fpctake")


def test_keys_no_pose_moves_are_left_as_the_user_set_them(rendered_performance, tmp_path):
    """A character rig also has keys that are no expression (a head-shape morph set to
    the character's design, a viseme made of other keys): the capture neither solves nor
    keys them, and says so."""
    import bpy

    from fpc import api

    root, blend, frames, keys, _truth = rendered_performance
    api.open_blend(blend)
    heads = sorted((o for o in bpy.data.objects if "fpc_identity" in o), key=lambda o: o.name)
    for head in heads:  # every identity carries the rig's keys
        base = np.array([v.co for v in head.data.shape_keys.key_blocks["Basis"].data])
        wide = head.shape_key_add(name="headWide", from_mix=False)
        wide.data.foreach_set("co", (base * [1.05, 1.0, 1.0]).astype(np.float32).ravel())
        jaw = head.data.shape_keys.key_blocks["jawOpen"]
        aa = head.shape_key_add(name="viseme_aa", from_mix=False)
        aa.data.foreach_set("co", np.array([v.co for v in jaw.data], np.float32).ravel())
    target = api.target_rig()
    target.data.shape_keys.key_blocks["headWide"].value = 0.5  # the character's design
    notes = []
    result = api.capture(
        frames, take=tmp_path / "t.fpctake", cache=tmp_path / "cache", schedule_scale=0.02,
        notify=notes.append,
    )  # fmt: skip
    assert result.key_names == keys  # the two new keys are not solved
    left = [n for n in notes if "rig keys left as they are" in n]
    assert len(left) == 1 and left[0].endswith("headWide, viseme_aa")
    curves = {c.data_path for c in api_curves(result.action, target)}
    assert 'key_blocks["jawOpen"].value' in curves
    assert not {'key_blocks["headWide"].value', 'key_blocks["viseme_aa"].value'} & curves
    bpy.context.scene.frame_set(bpy.context.scene.frame_start + 5)
    assert target.data.shape_keys.key_blocks["headWide"].value == pytest.approx(0.5)


def api_curves(action, target):
    from fpc.fpc_addon.bpy_io.fcurves import action_curves

    return action_curves(action, target.data.shape_keys.animation_data)


def test_cancel_stops_and_a_rerun_resumes(rendered_performance, tmp_path):
    from fpc import api

    _root, blend, frames, keys, _truth = rendered_performance
    api.open_blend(blend)
    asked = []

    def should_cancel() -> bool:
        asked.append(1)
        return len(asked) > 3

    with pytest.raises(api.Cancelled):
        api.preprocess(frames, tmp_path / "t.fpctake", should_cancel=should_cancel)
    take = api.preprocess(frames, tmp_path / "t.fpctake")
    assert take.frame_count == 24 and take.mesh_points.shape[0] == 24


def test_without_torch_here_the_capture_runs_in_the_worker_python(
    rendered_performance, captured, monkeypatch
):
    """Blender's own Python has no torch/OpenCV: the worker Python captures the saved file
    and the weights come back to be applied here."""
    import sys

    from fpc import api
    from fpc.fpc_addon.jobs import runner

    root, blend, frames, keys, _truth = rendered_performance
    result, _, _ = captured
    monkeypatch.setattr(api, "_worker_packages_here", lambda: False)
    monkeypatch.setattr(runner, "find_worker_python", lambda preferred="": sys.executable)
    heard, notes = [], []
    worker = api.capture(
        frames,
        blend=blend,
        take=root / "api.fpctake",  # the take and the encoder are cached: seconds
        cache=root / "api_cache",
        schedule_scale=0.02,
        progress=lambda *a: heard.append(a),
        notify=notes.append,
    )
    assert worker.inputs is None and worker.key_names == keys
    np.testing.assert_allclose(worker.weights, result.weights, atol=1e-5)
    np.testing.assert_allclose(worker.head_euler, result.head_euler, atol=1e-3)  # JSON: 3 places
    assert any("the rig's expression encoder" in n for n in notes), notes
    shape_keys = worker.target.data.shape_keys
    assert shape_keys.animation_data.action == worker.action
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    with pytest.raises(api.FPCError, match="the scene has no mesh with shape keys"):
        api.capture(frames)
    bpy.ops.mesh.primitive_cube_add()
    bpy.context.object.shape_key_add(name="Basis")
    bpy.context.object.shape_key_add(name="jawOpen")
    with pytest.raises(api.FPCError, match="reads the saved .blend: save the file first"):
        api.capture(frames)  # an unsaved file: nothing for the worker to read


def test_two_processes_needing_the_rigs_encoder_train_it_once(rendered_performance, tmp_path):
    """Two captures of one rig started together: one trains the encoder, the other waits
    for it and loads it (no duplicated training)."""
    import subprocess
    import sys

    _root, blend, _frames, _keys, _truth = rendered_performance
    code = (
        "import sys\n"
        "from fpc import api\n"
        "api.open_blend(sys.argv[1])\n"
        "api.rig_encoder(cache=sys.argv[2], schedule_scale=0.05, notify=print)\n"
    )
    runs = [
        subprocess.Popen(
            [sys.executable, "-c", code, str(blend), str(tmp_path / "cache")],
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )  # fmt: skip
        for _ in range(2)
    ]
    said = [run.communicate(timeout=300)[0] for run in runs]
    assert [run.returncode for run in runs] == [0, 0], said
    assert sum(s.count("training the expression encoder") for s in said) == 1, said
    waited = [s for s in said if "waiting for another FPC process training encoder-" in s]
    assert len(waited) == 1 and "(trained meanwhile)" in waited[0], said
    assert len(list((tmp_path / "cache").glob("encoder-*.pt"))) == 1


def test_the_panel_the_cli_and_the_api_give_the_same_weights(
    rendered_performance, captured, registered, monkeypatch
):
    """The Capture panel's button (in place, as under blender --background: the worker
    runs ``fpc capture``, which calls the API) writes the weights the API returned."""
    import sys
    from types import SimpleNamespace

    import bpy

    from fpc import api
    from fpc.fpc_addon.jobs import registry, runner
    from fpc.operators import capture as op_capture

    root, blend, frames, _keys, _truth = rendered_performance
    result, _, _ = captured
    api.open_blend(blend)
    scene = bpy.context.scene
    scene.fpc_rig.target = bpy.data.objects["FPC_Head_00"]
    scene.fpc_capture.video = str(frames)
    panel_argv = op_capture.capture_argv
    monkeypatch.setattr(  # the API's cached encoder (a short schedule, trained above)
        op_capture,
        "capture_argv",
        lambda s, b: [
            *panel_argv(s, b),
            "--schedule-scale",
            "0.02",
            "--cache",
            str(root / "api_cache"),
        ],
    )

    class _Saved:  # the bpy module keeps is_dirty True after a save (no window manager)
        def __getattr__(self, name):
            return False if name == "is_dirty" else getattr(bpy.data, name)

    monkeypatch.setattr(op_capture, "bpy", SimpleNamespace(**{**vars(bpy), "data": _Saved()}))
    monkeypatch.setattr(runner, "find_worker_python", lambda preferred="": sys.executable)
    monkeypatch.setattr(registry, "IN_PLACE", None)  # no UI: the job runs inside the call
    assert bpy.ops.fpc.capture_video() == {"FINISHED"}
    action = scene.fpc_rig.target.data.shape_keys.animation_data.action
    panel = api.action_weights(action)
    order = [result.key_names.index(k) for k in panel.key_names]
    np.testing.assert_allclose(panel.weights, result.weights[:, order], atol=1e-5)


class _CoarseKeypoints:
    """Stands in for core.motion's model: keypoints from 8x8 block means of the images
    (any size), the shifted detector's arguments accepted and ignored."""

    def keypoints(self, images, shifted=False, reference=None, masks=None):
        from fpc.core.common.regions import KEYPOINTS_PER_REGION

        images = np.asarray(images, np.float32)
        b, side = len(images), images.shape[1] // 8
        blocks = images[:, : 8 * side, : 8 * side].reshape(b, 8, side, 8, side, 3)
        small = blocks.mean(axis=(2, 4, 5)).reshape(b, -1) / 255.0
        out = {}
        for region, k in KEYPOINTS_PER_REGION.items():
            kp = np.resize(small, (b, 2 * k)).reshape(b, k, 2) + np.arange(2 * k).reshape(k, 2)
            jac = np.tile(np.eye(2, dtype=np.float32), (b, k, 1, 1))
            out[region] = (kp.astype(np.float32), jac)
        return out


def test_capture_with_a_landmark_model_encoder_on_equal_footing(
    rendered_performance, captured, tmp_path, monkeypatch
):
    """``encoder=`` a landmark-model encoder's path (issue 22): the same dense solve as the
    face-mesh path (examples, the direct fit in keypoint space, gaze and head pose from the
    mesh), the rig read through the model once and cached, so a second capture renders
    nothing."""
    from fpc import api
    from fpc.core.pipeline import takes, training
    from fpc.fpc_addon.bpy_io.poses import resolve_pose_library
    from fpc.fpc_addon.bpy_io.rig import shape_key_names
    from fpc.fpc_addon.cli import main as cli
    from fpc.fpc_addon.render import library as library_module
    from fpc.fpc_addon.render import motion_library

    root, blend, frames, keys, _truth = rendered_performance
    for module in (training, takes, motion_library):
        monkeypatch.setattr(module, "load_motion_model", lambda path: _CoarseKeypoints())
    monkeypatch.setattr(library_module, "DENSE_EXAMPLES", 8)
    monkeypatch.setattr(motion_library, "RENDER_SIZE", 64)  # faster; crops are 256 px
    model = tmp_path / "m.pt"
    model.write_bytes(b"a landmark model")
    data, encoder = tmp_path / "data", tmp_path / "motion_enc.pt"
    render = ["render-dataset", "--blend", str(blend), "--out", str(data)]
    assert cli.main([*render, "--samples", "30", "--size", "32"]) == 0
    train = ["train-expression", "--data", str(data), "--features", "motion", str(model)]
    assert cli.main([*train, "--out", str(encoder), "--schedule-scale", "0.005"]) == 0
    rendered = []
    real_render = motion_library.render_poses

    def counting(objects, weights, *args, **kwargs):
        rendered.append(len(weights))
        return real_render(objects, weights, *args, **kwargs)

    monkeypatch.setattr(motion_library, "render_poses", counting)
    api.open_blend(blend)
    library, _ = resolve_pose_library("builtin", shape_key_names(api.target_rig(None)))
    library.names, library.weights = library.names[:10], library.weights[:10]
    moved = library.moved_keys()  # the keys these 10 poses move: the ones solved
    assert 5 < len(moved) < len(keys)
    cache, notes = tmp_path / "cache", []

    def capture():
        return api.capture(
            frames,
            blend=blend,
            take=root / "api.fpctake",  # the face-mesh capture's take
            cache=cache,
            poses=library,
            encoder=str(encoder),  # a path, as `fpc capture --encoder` passes it
            apply_to_rig=False,
            notify=notes.append,
        )

    result = capture()
    assert rendered == [1 + len(moved) + 10 + 8]  # neutral, each key, the library, examples
    inputs = result.inputs
    assert inputs.key_names == moved
    assert inputs.example_codes["upper"].shape[0] == 1 + 10 + 8
    assert inputs.fit_basis["lower"].shape == (len(moved), 2 * 24)  # the mouth's keypoints
    assert inputs.fit_offsets["upper"].shape == (24, 2 * 2 * 12)  # both eyes' keypoints
    assert inputs.head_euler is not None and inputs.head_euler.shape == (24, 3)
    assert result.weights.shape == (24, len(moved)) and np.isfinite(result.weights).all()
    (left,) = [n for n in notes if "rig keys left as they are" in n]
    still = [k for k in keys if k not in moved]
    named = left.split("): ")[1].split(" and ")[0].split(", ")
    assert named == still[:8] and left.endswith(f"and {len(still) - 8} more")
    assert any("rendering" in n and "once per rig and model" in n for n in notes)
    (kept,) = cache.glob("keypoints-*.npz")
    notes.clear()
    again = capture()
    assert len(rendered) == 1 and any(str(kept) in n for n in notes)
    np.testing.assert_array_equal(again.weights, result.weights)
