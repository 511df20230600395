"""``fpc train-expression`` and ``fpc solve`` end to end on a tiny sample-rig dataset."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from fpc.core.common import integrity


@pytest.fixture(scope="module")
def workspace(tmp_path_factory):
    """A 3-identity sample rig saved as .blend, a 32-px dataset of it, a trained encoder."""
    bpy = pytest.importorskip("bpy")
    from fpc.fpc_addon.bpy_io.sample_rig import save_sample_rig
    from fpc.fpc_addon.cli import main as cli

    torch.set_num_threads(1)
    root = tmp_path_factory.mktemp("solve")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    blend = root / "rig.blend"
    save_sample_rig(blend, identities=3, seed=1)
    data = root / "data"
    assert (
        cli.main(
            [
                "render-dataset",
                "--blend",
                str(blend),
                "--out",
                str(data),
                "--samples",
                "40",
                "--size",
                "32",
            ]
        )
        == 0
    )
    encoder = root / "enc.pt"
    code = cli.main(
        [
            "train-expression",
            "--data",
            str(data),
            "--out",
            str(encoder),
            "--schedule-scale",
            "0.01",
            "--hold-out",
            "1",
        ]
    )
    assert code == 0
    yield root, blend, data, encoder
    bpy.ops.wm.read_factory_settings(use_empty=True)


def test_train_expression_writes_a_loadable_encoder(workspace):
    from fpc.core.expression.encoder import EncoderBundle

    _, _, _, encoder = workspace
    bundle = EncoderBundle.load(encoder)
    assert set(bundle.models) == {"full", "upper", "lower"}
    assert bundle.config.identities == 2 and bundle.config.features == "exact"
    assert bundle.extra["schedule"]["stages"] == [[300, 2e-3], [150, 5e-4], [150, 5e-5]]
    assert set(bundle.extra["held_out_eq11"]) == {"full", "upper", "lower"}
    assert not encoder.with_name("enc.pt.partial").exists()


def test_solve_writes_a_new_action_and_weights(workspace, capsys):
    import bpy

    from fpc.core.solve import export as wx
    from fpc.core.solve import keyframes as kf
    from fpc.fpc_addon.bpy_io.fcurves import action_curves, read_shape_key_action
    from fpc.fpc_addon.bpy_io.poses import resolve_pose_library
    from fpc.fpc_addon.bpy_io.rig import rig_spec_from_object, shape_key_names
    from fpc.fpc_addon.cli import main as cli
    from fpc.fpc_addon.render.library import project_landmarks

    root, blend, _, encoder = workspace
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    target = bpy.data.objects["FPC_Head_00"]
    keys = shape_key_names(target)
    rig = rig_spec_from_object(target)
    # the user's own animation, which the solve must keep
    key = target.data.shape_keys
    key.key_blocks[keys[0]].keyframe_insert("value", frame=1)
    user_action = key.animation_data.action.name
    bpy.ops.wm.save_as_mainfile(filepath=str(blend))
    # a small pose library file, and a known performance of its poses on identity 2
    # (held out of training)
    library, _ = resolve_pose_library("builtin", keys)
    puff = int(np.flatnonzero(library.weights[:, keys.index("cheekPuff_L")] > 0)[0])
    chosen = [*range(12), puff]  # emotions, and a pose that puffs the cheeks
    library.names = [library.names[i] for i in chosen]
    library.weights = library.weights[chosen]
    library.save(root / "lib.json")
    solved = library.moved_keys()  # the keys these poses move: the ones solved and keyed
    assert "cheekPuff_L" in solved and "mouthLeft" not in solved
    rig = rig.subset(solved)
    perf_weights = library.weights[[0, 5, 9, 5, 0, 11] * 5]
    lms = project_landmarks([bpy.data.objects["FPC_Head_02"]], perf_weights, keys, 256)[0]
    np.save(root / "perf.npy", lms)

    out = root / "solved.blend"
    args = ["solve", "--blend", str(blend), "--take", str(root / "perf.npy"), "--fps", "6"]
    args += ["--encoder", str(encoder), "--out", str(out), "--thumbnails", "24"]
    args += ["--poses", str(root / "lib.json")]
    args += ["--csv", str(root / "w.csv"), "--json", str(root / "w.json")]
    args += ["--save-keyframes", str(root / "k.json")]
    assert cli.main([*args, "--method", "gp"]) == 0
    assert "solve (gp): 30 frames, 6 keyframes" in capsys.readouterr().out
    assert len(list((root / "solved.solve" / "thumbnails").glob("*.png"))) == 13

    names, frames, weights = wx.read_weights_csv(root / "w.csv")
    assert names == solved and weights.shape == (30, len(solved))
    assert frames[0] == 1
    assert wx.read_weights_json(root / "w.json")[3].shape == (30, len(solved))
    keyframes = kf.load_keyframes(root / "k.json", solved)
    # 1/s at 6 fps, each snapped (within 0.5 s) to the pose farthest from neutral (pose 11)
    assert [k.frame for k in keyframes] == [0, 5, 11, 17, 23, 29]
    for k in keyframes:  # the solve reproduces the picked poses at keyframes, per half
        for half, pick in k.picks.items():
            assert pick.pose in library.names
            mask = rig.half_mask(half)
            np.testing.assert_allclose(weights[k.frame, mask], pick.weights[mask], atol=1e-3)
    bpy.ops.wm.open_mainfile(filepath=str(out))
    key = bpy.data.objects["FPC_Head_00"].data.shape_keys
    assert key.animation_data.action.name == "perf"
    scene = bpy.context.scene  # the take's speed and frames
    assert (scene.frame_start, scene.frame_end) == (1, 30)
    assert scene.render.fps / scene.render.fps_base == pytest.approx(6.0)
    assert user_action in bpy.data.actions and bpy.data.actions[user_action].use_fake_user
    back = read_shape_key_action(key, solved, frames)
    np.testing.assert_allclose(back, weights, atol=1e-5)
    curves = {c.data_path for c in action_curves(key.animation_data.action, key.animation_data)}
    assert len(curves) == len(solved) and 'key_blocks["mouthLeft"].value' not in curves

    # The default dense solve follows the held-out actor's performance frame by frame.
    dense_json = root / "dense.json"
    dense_args = [a if a != str(root / "w.json") else str(dense_json) for a in args]
    assert cli.main([*dense_args, "--out", str(root / "dense.blend")]) == 2  # w.csv exists
    assert "--csv" in capsys.readouterr().err
    assert cli.main([*dense_args, "--out", str(root / "dense.blend"), "--overwrite"]) == 0
    assert "solve (dense): 30 frames, 0 keyframes" in capsys.readouterr().out
    dense = wx.read_weights_json(dense_json)[3]
    # (this encoder trains for 1 % of the schedule: quality is measured in the demo/bench)
    assert dense.shape == (len(perf_weights), len(solved))
    assert 0 <= dense.min() and dense.max() <= 1
    assert dense.std(0).max() > 0.05  # it moves with the performance, not a flat pose
    held = [j for j, n in enumerate(solved) if n.startswith("cheekPuff")]
    assert held and not dense[:, held].any()  # landmarks do not see it (UNSEEN_KEYS)


def test_cli_errors_are_clear(workspace, tmp_path, capsys):
    from fpc.fpc_addon.cli import main as cli

    root, blend, data, encoder = workspace
    bad = tmp_path / "bad.pt"
    payload = torch.load(encoder, weights_only=True)
    payload["version"] = 3
    torch.save(integrity.with_checksum(payload), bad)
    np.save(tmp_path / "t.npy", np.zeros((4, 68, 2), np.float32))
    base = [
        "solve",
        "--blend",
        str(blend),
        "--take",
        str(tmp_path / "t.npy"),
        "--out",
        str(tmp_path / "o.blend"),
    ]
    assert cli.main([*base, "--encoder", str(bad)]) == 2
    assert "fpc-expression-encoder version 3 is not supported" in capsys.readouterr().err
    assert cli.main([*base, "--encoder", str(encoder), "--rest-frame", "4"]) == 2
    assert "--rest-frame 4 is outside the take's frames 0..3" in capsys.readouterr().err
    np.save(tmp_path / "t.npy", np.zeros((4, 5, 2), np.float32))
    assert cli.main([*base, "--encoder", str(encoder)]) == 2
    assert "expected (T, 68, 2) pixels" in capsys.readouterr().err
    train = ["train-expression", "--data", str(data), "--out", str(tmp_path / "e.pt")]
    assert cli.main([*train, "--features", "motion"]) == 2
    assert "--features must be 'exact' or 'motion MODEL.pt'" in capsys.readouterr().err
    assert cli.main([*train, "--hold-out", "2"]) == 2
    assert "at least 2 are needed" in capsys.readouterr().err


class _FakeMotionModel:
    """Stands in for core.motion's model: keypoints from coarse image statistics."""

    def keypoints(self, images):
        from fpc.core.common.regions import KEYPOINTS_PER_REGION

        b = len(images)
        small = images.reshape(b, 8, 32, 8, 32, 3).mean(axis=(2, 4, 5)) / 255.0  # (B, 8, 8)
        out = {}
        for region, k in KEYPOINTS_PER_REGION.items():
            kp = np.resize(small.reshape(b, -1), (b, 2 * k)).reshape(b, k, 2)
            out[region] = (
                kp.astype(np.float32),
                np.tile(np.eye(2, dtype=np.float32), (b, k, 1, 1)),
            )
        return out


def test_train_expression_on_motion_model_features(workspace, tmp_path, monkeypatch):
    from fpc.core.expression.encoder import EncoderBundle
    from fpc.core.pipeline import training
    from fpc.fpc_addon.cli import main as cli

    _, _, data, _ = workspace
    monkeypatch.setattr(training, "load_motion_model", lambda path: _FakeMotionModel())
    out = tmp_path / "motion_enc.pt"
    args = ["train-expression", "--data", str(data), "--features", "motion", str(tmp_path / "m.pt")]
    assert cli.main([*args, "--out", str(out), "--schedule-scale", "0.005"]) == 0
    bundle = EncoderBundle.load(out)
    assert bundle.config.features == "motion"
    assert bundle.config.input_dims == {"full": 24 * 6, "upper": 24 * 6, "lower": 24 * 6}
    assert bundle.config.identities == 3
    # Jitter "auto": off for motion features (measured), on for exact landmarks (Sec. 5.3);
    # --jitter on overrides.
    assert bundle.extra["schedule"]["jitter"] is False
    assert EncoderBundle.load(workspace[3]).extra["schedule"]["jitter"] is True
    again = [*args, "--out", str(out), "--schedule-scale", "0.005", "--jitter", "on"]
    assert cli.main([*again, "--overwrite"]) == 0
    assert EncoderBundle.load(out).extra["schedule"]["jitter"] is True
    # A motion encoder of an earlier FPC (absolute Jacobians) is refused with the fix.
    import torch

    from fpc.core.common.fileio import FormatError

    payload = torch.load(out, weights_only=True)
    del payload["config"]["jacobians"]
    old = tmp_path / "old_motion_enc.pt"
    torch.save(integrity.with_checksum(payload), old)
    with pytest.raises(FormatError, match="absolute Jacobians.*retrain it"):
        EncoderBundle.load(old)


@pytest.mark.pipeline
def test_landmark_model_reads_the_rig_once_per_rig_and_model(workspace, tmp_path, monkeypatch):
    """Equal footing (issue 22): the library, the augmented examples and each key alone are
    rendered and read by the landmark model once, then come from the rig's cache; another
    model renders again, and a damaged cache file is set aside and rendered again."""
    import bpy

    from fpc.core.common.integrity import DamagedFileWarning
    from fpc.core.expression.encoder import EncoderBundle
    from fpc.core.pipeline import training
    from fpc.core.pipeline.errors import PipelineError
    from fpc.fpc_addon.bpy_io.poses import resolve_pose_library
    from fpc.fpc_addon.bpy_io.rig import rig_spec_from_object, shape_key_names
    from fpc.fpc_addon.cli import main as cli
    from fpc.fpc_addon.render import library as library_module
    from fpc.fpc_addon.render import motion_library

    _, blend, data, _ = workspace
    monkeypatch.setattr(training, "load_motion_model", lambda path: _FakeMotionModel())
    monkeypatch.setattr(motion_library, "load_motion_model", lambda path: _FakeMotionModel())
    monkeypatch.setattr(motion_library, "RENDER_SIZE", 64)  # faster; crops are 256 px
    model = tmp_path / "m.pt"
    model.write_bytes(b"model one")
    encoder = tmp_path / "motion_enc.pt"
    args = ["train-expression", "--data", str(data), "--features", "motion", str(model)]
    assert cli.main([*args, "--out", str(encoder), "--schedule-scale", "0.005"]) == 0
    bundle = EncoderBundle.load(encoder)
    rendered = []

    def counting(objects, weights, *a, **k):
        rendered.append(len(weights))
        return real_render(objects, weights, *a, **k)

    real_render = motion_library.render_poses
    monkeypatch.setattr(motion_library, "render_poses", counting)
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    target = bpy.data.objects["FPC_Head_00"]
    keys = shape_key_names(target)
    spec = rig_spec_from_object(target)
    library, _ = resolve_pose_library("builtin", keys)
    library.names, library.weights = library.names[:10], library.weights[:10]
    cache = tmp_path / "cache"

    def codes():
        return library_module.library_codes(
            target, library, bundle, None, 0, rig=spec, examples=6, keypoint_cache=cache
        )

    lib_codes, _thumbs, (ex_codes, ex_weights, basis) = codes()
    m = len(keys)
    assert rendered == [1 + m + 10 + 6]  # the neutral, each key, the library, the examples
    assert {h: c.shape[0] for h, c in lib_codes.items()} == {"upper": 10, "lower": 10}
    assert ex_weights.shape == (1 + 10 + 6, m) and not ex_weights[0].any()
    np.testing.assert_array_equal(ex_weights[1:11], library.weights)
    np.testing.assert_array_equal(ex_codes["upper"][1:11], lib_codes["upper"])
    # The fake model's eye regions have 12 keypoints each, its mouth 24.
    assert basis["upper"].shape == (m, 2 * 2 * 12) and basis["lower"].shape == (m, 2 * 24)
    lower = np.array([h == "lower" for h in spec.halves])
    assert not basis["upper"][lower].any() and not basis["lower"][~lower].any()
    (cached,) = cache.glob("keypoints-*.npz")

    again, _, (ex_again, _, basis_again) = codes()
    assert rendered == [1 + m + 10 + 6]  # nothing rendered: read from the cache
    np.testing.assert_array_equal(again["lower"], lib_codes["lower"])
    np.testing.assert_array_equal(basis_again["upper"], basis["upper"])

    model.write_bytes(b"model two")  # another model: its own keypoints
    codes()
    assert len(rendered) == 2 and len(list(cache.glob("keypoints-*.npz"))) == 2
    cached.write_bytes(cached.read_bytes()[:-40])  # cut short
    model.write_bytes(b"model one")
    with pytest.warns(DamagedFileWarning, match="moved it to"):
        codes()
    assert len(rendered) == 3 and cached.is_file()
    assert cached.with_name(cached.name + ".damaged").is_file()
    model.unlink()
    with pytest.raises(PipelineError, match=r"m\.pt: motion model not found; train one"):
        codes()


@pytest.mark.pipeline
def test_cancelled_train_expression_keeps_a_resumable_state(workspace, tmp_path):
    """SIGTERM (the panel's Cancel) stops training at a safe point with its state saved."""
    import json
    import os
    import signal
    import subprocess
    import sys

    root, blend, data, encoder = workspace
    out = tmp_path / "e.pt"
    env = dict(os.environ, FPC_PROGRESS_JSON="1", OMP_NUM_THREADS="1")
    cmd = [sys.executable, "-m", "fpc.fpc_addon.cli.main", "train-expression"]
    cmd += ["--data", str(data), "--out", str(out), "--schedule-scale", "0.5"]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    done = 0
    for line in proc.stdout:
        if line.startswith("FPC-PROGRESS "):
            done = json.loads(line.split(" ", 1)[1])["done"]
            if done >= 1000:
                break
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "cancelled; re-run the same command to resume" in err
    partial = out.with_name(out.name + ".partial")
    assert partial.is_file() and not out.exists()
    state = torch.load(partial, map_location="cpu", weights_only=True)
    assert state["iteration"] >= done


def test_estimated_take_landmarks_are_flagged(workspace, capsys):
    """An exact-landmark encoder on a take whose 68 points were only estimated warns."""
    from types import SimpleNamespace

    from fpc.core.expression.encoder import EncoderBundle
    from fpc.core.pipeline.takes import take_codes, take_features
    from fpc.core.rig.dataset import Dataset

    root, blend, data, encoder = workspace
    bundle = EncoderBundle.load(encoder)
    landmarks = Dataset.open(data).landmarks()[1]  # one identity's samples as a "take"
    take = SimpleNamespace(
        folder=root / "t.fpctake",
        landmarks=landmarks,
        frame_count=len(landmarks),
        landmark_source="estimated",
    )
    said: list[str] = []
    codes, filled = take_codes(take, bundle, notify=said.append)
    assert codes["upper"].shape[0] == len(landmarks) and filled == 0
    assert any("landmarks were estimated from the face box" in m for m in said)
    said.clear()
    take_features(take, notify=said.append)  # the solve's own path (solve_inputs) warns too
    assert any("re-run `fpc preprocess` where MediaPipe is installed" in m for m in said)
    said.clear()
    take.landmark_source = "lbf"
    take_codes(take, bundle, notify=said.append)
    assert not any("estimated" in m for m in said)


def test_ui_and_cli_solve_the_same_take_to_the_same_weights(workspace, tmp_path):
    """The Solve panel (solve-prepare job, load, Auto keyframes, Solve) and `fpc solve` are
    one pipeline: the same take gives the same weights, for both methods."""
    bpy = pytest.importorskip("bpy")
    import fpc
    from fpc.core.solve import export as wx
    from fpc.fpc_addon.bpy_io.poses import resolve_pose_library
    from fpc.fpc_addon.bpy_io.rig import shape_key_names
    from fpc.fpc_addon.cli import main as cli
    from fpc.fpc_addon.props import solve as props_solve
    from fpc.fpc_addon.render.library import project_landmarks

    root, blend, _data, encoder = workspace
    bpy.ops.wm.open_mainfile(filepath=str(blend))
    keys = shape_key_names(bpy.data.objects["FPC_Head_00"])
    library, _ = resolve_pose_library("builtin", keys)
    perf = library.weights[[0, 7, 21, 7, 0, 40] * 4]
    take = tmp_path / "perf.npy"
    np.save(take, project_landmarks([bpy.data.objects["FPC_Head_02"]], perf, keys, 256)[0])
    base = ["--blend", str(blend), "--take", str(take), "--fps", "6", "--encoder", str(encoder)]
    base += ["--thumbnails", "0"]
    cache = tmp_path / "inputs"
    assert cli.main(["solve-prepare", *base, "--out", str(cache)]) == 0  # the UI's job
    cli_weights = {}
    for method in ("gp", "dense"):
        out = tmp_path / f"{method}.json"
        args = ["solve", *base, "--method", method, "--out", str(tmp_path / f"{method}.blend")]
        assert cli.main([*args, "--json", str(out)]) == 0
        cli_weights[method] = wx.read_weights_json(out)[3]
    fpc.register()
    try:
        bpy.ops.wm.open_mainfile(filepath=str(blend))
        s = bpy.context.scene.fpc_solve
        s.inputs_dir = str(cache)
        assert bpy.ops.fpc.load_solve_inputs() == {"FINISHED"}
        for method, expected in cli_weights.items():
            s.method = method.upper()
            if method == "gp":
                s.suggest_method, s.per_second = "UNIFORM", 1.0
                assert bpy.ops.fpc.suggest_keyframes() == {"FINISHED"}
            else:
                s.keyframes.clear()
            assert bpy.ops.fpc.solve_take() == {"FINISHED"}
            np.testing.assert_allclose(props_solve.STATE.weights, expected, atol=2e-6)
    finally:
        fpc.unregister()
