"""``fpc train-motion`` / ``fpc keypoints`` and the Blender side of the motion step."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from fpc.core.motion.status import read_status
from fpc.core.motion.synthetic import write_synthetic_dataset
from fpc.fpc_addon.cli import main as cli

TINY_SET = [
    "--threads", "1",
    "--set", "image_size=32", "--set", "kp_block_expansion=8", "--set", "kp_max_features=32",
    "--set", "dm_block_expansion=8", "--set", "dm_max_features=32", "--set", "dm_num_blocks=2",
    "--set", "gen_block_expansion=8", "--set", "gen_max_features=32", "--set", "gen_bottleneck_blocks=1",
]  # fmt: skip


def _grid_take(tmp_path, shared_data, count: int):
    """A take of the first ``count`` frames of a shared GRID clip (skips without it)."""
    import cv2

    from fpc.core.take.preprocess import preprocess_take

    video = shared_data / "videos" / "grid_bbaf2n.mpg"
    if not video.is_file():
        pytest.skip(f"{video} not found")
    frames = tmp_path / "frames"
    frames.mkdir()
    capture = cv2.VideoCapture(str(video))
    for i in range(count):
        ok, frame = capture.read()
        assert ok
        cv2.imwrite(str(frames / f"frame_{i:04d}.png"), frame)
    capture.release()
    return preprocess_take(frames, tmp_path / "grid.fpctake", fps=25.0)


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    root = tmp_path_factory.mktemp("motion") / "ds"
    write_synthetic_dataset(root, identities=2, samples=4, size=48)
    return root


def test_train_resume_and_export_keypoints(tmp_path, dataset, capsys):
    out = tmp_path / "m.pt"
    base = [
        "train-motion",
        "--data",
        str(dataset),
        "--out",
        str(out),
        "--regions",
        "full",
        *TINY_SET,
    ]
    assert cli.main([*base, "--iterations", "2"]) == 0
    assert read_status(out)["iteration"] == 2
    assert cli.main([*base, "--iterations", "3"]) == 0  # resumes
    text = capsys.readouterr().out
    assert "8 rendered and 0 recorded frames at 32 px" in text and "3 iterations" in text
    status = read_status(out)
    assert status["iteration"] == 3 and status["regions"] == ["face"]

    # Another configuration into the same file is refused, naming the file and the fix.
    assert cli.main([*base, "--iterations", "4", "--ablation", "fomm"]) == 2
    err = capsys.readouterr().err
    assert f"{out}: was trained with another configuration" in err and "new --out" in err

    images = tmp_path / "imgs"
    images.mkdir()
    for name in ("00000.png", "00001.png", "00002.png"):
        shutil.copy(dataset / "images" / "00" / name, images / name)
    kp_file = tmp_path / "kp.npz"
    assert (
        cli.main(["keypoints", "--model", str(out), "--images", str(images), "--out", str(kp_file)])
        == 0
    )
    with np.load(kp_file, allow_pickle=False) as data:
        assert str(data["format"]) == "fpc-motion-keypoints" and int(data["version"]) == 1
        assert list(data["names"]) == ["00000.png", "00001.png", "00002.png"]
        assert data["face_kp"].shape == (3, 24, 2) and data["face_jac"].shape == (3, 24, 2, 2)
        assert list(data["regions"]) == ["face"]


def test_cli_errors_are_clear(tmp_path, dataset, capsys):
    assert cli.main(["train-motion", "--out", str(tmp_path / "m.pt")]) == 2
    assert "no training frames" in capsys.readouterr().err
    args = ["train-motion", "--data", str(tmp_path / "nowhere"), "--out", str(tmp_path / "m.pt")]
    assert cli.main(args) == 2
    assert "nowhere: dataset folder not found" in capsys.readouterr().err
    args = [
        "train-motion",
        "--data",
        str(dataset),
        "--out",
        str(tmp_path / "m.pt"),
        "--set",
        "oops",
    ]
    assert cli.main(args) == 2
    assert "write KEY=VALUE" in capsys.readouterr().err
    args = [
        "keypoints",
        "--model",
        str(tmp_path / "none.pt"),
        "--images",
        str(tmp_path),
        "--out",
        "x.npz",
    ]
    assert cli.main(args) == 2
    assert "none.pt: motion model not found" in capsys.readouterr().err


def test_blender_operator_panel_and_job_arguments(registered, tmp_path, dataset):
    import bpy

    from fpc.core.motion.status import write_status
    from fpc.fpc_addon.props import ui_cache
    from fpc.fpc_addon.props.motion import model_status
    from fpc.operators.train import train_motion_argv

    scene = bpy.context.scene
    assert hasattr(bpy.types, "FPC_PT_motion") and hasattr(bpy.ops.fpc, "train_motion")
    settings = scene.fpc_motion
    settings.takes_dir = ""
    settings.dataset_dir = str(tmp_path / "empty")
    with pytest.raises(ValueError, match="no training frames"):
        train_motion_argv(scene)
    settings.dataset_dir = str(dataset)
    settings.model_path = str(tmp_path / "m.pt")
    settings.preset, settings.ablation, settings.iterations = "cpu", "no-extra", 7
    (tmp_path / "takes" / "a.fpctake").mkdir(parents=True)
    settings.takes_dir = str(tmp_path / "takes")
    argv = train_motion_argv(scene)
    assert argv[:2] == ["train-motion", "--out"] and "--data" in argv
    assert (
        argv[argv.index("--ablation") + 1] == "no-extra"
        and argv[argv.index("--iterations") + 1] == "7"
    )
    assert argv[argv.index("--takes") + 1].endswith("a.fpctake")
    assert argv[argv.index("--sample-faces") + 1] == "15"  # the panel's default
    assert cli.build_parser().parse_args(argv).regions == "all"  # the worker accepts them
    settings.sample_faces = 0
    assert "--sample-faces" not in train_motion_argv(scene)
    assert model_status(settings.model_path) is None
    write_status(
        tmp_path / "m.pt", {"preset": "cpu", "iteration": 5, "losses": {"reconstruction": 1.0}}
    )
    assert model_status(settings.model_path) is None  # the panel's cache: no disk per redraw
    ui_cache.clear()  # what the end of a training job (or a file load) does
    assert model_status(settings.model_path)["iteration"] == 5


def test_takes_train_and_export_with_real_frames(tmp_path, shared_data, dataset, capsys):
    """A take of real GRID frames feeds training (p_render mixing) and ``keypoints --take``."""
    from fpc.core.motion.data import RECORDING, group_from_take

    take = _grid_take(tmp_path, shared_data, 6)
    group = group_from_take(take.folder, 32, max_frames=4)
    assert group.kind == RECORDING and group.images.shape == (4, 32, 32, 3)
    assert (group.images[~group.masks["face"]] == 0).all()

    out = tmp_path / "m.pt"
    args = ["train-motion", "--data", str(dataset), "--takes", str(take.folder), "--out", str(out)]
    assert cli.main([*args, "--regions", "full", "--iterations", "1", *TINY_SET]) == 0
    assert "8 rendered and 6 recorded frames" in capsys.readouterr().out
    kp_file = tmp_path / "take_kp.npz"
    args = ["keypoints", "--model", str(out), "--take", str(take.folder), "--out", str(kp_file)]
    assert cli.main([*args, "--shifted", "--batch-size", "4"]) == 0
    with np.load(kp_file, allow_pickle=False) as data:
        assert list(data["frames"]) == list(range(6)) and bool(data["shifted"])
        assert data["face_kp"].shape == (6, 24, 2)


def test_actor_takes_join_expression_training(tmp_path, shared_data, dataset, capsys):
    """Sec. 5.3 from the CLI: a real take's actor wears the dataset's expressions and is
    one more encoder identity; exact features refuse actors clearly."""
    from fpc.core.expression.encoder import EncoderBundle

    take = _grid_take(tmp_path, shared_data, 5)
    model = tmp_path / "m.pt"
    args = ["train-motion", "--data", str(dataset), "--out", str(model), "--iterations", "1"]
    assert cli.main([*args, *TINY_SET]) == 0
    out = tmp_path / "enc.pt"
    train = ["train-expression", "--data", str(dataset), "--out", str(out)]
    train += ["--schedule-scale", "0.002", "--actor-takes", str(take.folder)]
    assert cli.main(train) == 2
    assert "--actor-takes needs motion features" in capsys.readouterr().err
    assert cli.main([*train, "--features", "motion", str(model), "--actor-frames", "3"]) == 0
    printed = capsys.readouterr().out
    assert "2 identities + 1 actor take(s) x 4 samples" in printed
    assert "grid.fpctake: actor frame " in printed
    bundle = EncoderBundle.load(out)
    assert bundle.config.identities == 3
    assert bundle.extra["train_identities"][-1] == "actor:grid.fpctake"
    missing = tmp_path / "nothing.fpctake"
    assert (
        cli.main(
            [
                *train,
                "--features",
                "motion",
                str(model),
                "--actor-takes",
                str(missing),
                "--overwrite",
            ]
        )
        == 2
    )
    assert "nothing.fpctake" in capsys.readouterr().err


def test_sample_faces_are_rendered_once_and_join_training(tmp_path, dataset, capsys):
    """``--sample-faces N`` renders N sample-head faces beside the model (resumable) and
    trains on them with the user's data."""
    pytest.importorskip("bpy")
    from fpc.core.rig.dataset import Dataset
    from fpc.fpc_addon.render import sample_faces

    sample_faces.SAMPLES, sample_faces.SIZE = 3, 48  # small for the test
    out = tmp_path / "m.pt"
    args = ["train-motion", "--data", str(dataset), "--out", str(out), "--regions", "full"]
    assert cli.main([*args, "--sample-faces", "2", "--iterations", "1", *TINY_SET]) == 0
    printed = capsys.readouterr().out
    folder = sample_faces.sample_faces_dir(out, 2)
    assert f"2 sample faces for the landmark model in {folder}" in printed
    assert "14 rendered and 0 recorded frames" in printed  # 2 x 4 + 2 x 3
    faces = Dataset.open(folder / "renders")
    assert faces.identities == ["FPC_Head_01", "FPC_Head_02"] and faces.is_complete()
    stamp = (folder / "renders" / "manifest.json").stat().st_mtime_ns
    assert cli.main([*args, "--sample-faces", "2", "--iterations", "2", *TINY_SET]) == 0
    assert (folder / "renders" / "manifest.json").stat().st_mtime_ns == stamp  # not redone
    assert cli.main([*args, "--sample-faces", "-1"]) == 2
    assert "argument --sample-faces: -1 is out of range" in capsys.readouterr().err


def test_actor_take_images_wear_the_chosen_identity(tmp_path, shared_data, dataset):
    """Sec. 5.3's transfer of one dataset identity's renders onto a real take's actor:
    one image per sample at the model's size; another identity's renders move it
    differently; the features of the images are the actor identity of training."""
    from fpc.core.motion.inference import MotionModel
    from fpc.core.pipeline.feature_sets import actor_take_features, actor_take_images
    from fpc.core.rig.dataset import Dataset

    take = _grid_take(tmp_path, shared_data, 4)
    model_path = tmp_path / "m.pt"
    args = ["train-motion", "--data", str(dataset), "--out", str(model_path)]
    assert cli.main([*args, "--iterations", "1", *TINY_SET]) == 0
    model = MotionModel.load(model_path, device="cpu")
    ds = Dataset.open(dataset)
    first = actor_take_images(ds, model, take.folder, max_frames=3, identity=0)
    second = actor_take_images(ds, model, take.folder, max_frames=3, identity=1)
    assert first.shape == (ds.num_samples, 32, 32, 3) and first.dtype == np.uint8
    assert not np.array_equal(first, second)
    feats = actor_take_features(ds, model, take.folder, max_frames=3)
    kp, jac = feats["face"]
    assert kp.shape == (ds.num_samples, 24, 2) and jac.shape == (ds.num_samples, 24, 2, 2)
    assert np.allclose(np.median(kp, axis=0), 0.0, atol=1e-6)  # relative to the median


@pytest.mark.parametrize("command", ["capture", "solve"])
def test_direct_keypoints_turns_the_shifted_detector_off(command, monkeypatch):
    """``--direct-keypoints`` reaches the take's keypoints as ``shifted=False`` (Sec. 5.4
    off); without it a landmark-model encoder reads the take through the shifted detector."""
    from types import SimpleNamespace

    from fpc.core.expression import features as ft
    from fpc.fpc_addon.render import library

    seen = []

    class Stop(Exception):
        pass

    def fake_take_keypoint_codes(take, bundle, rest_frame=None, shifted=True):
        seen.append(shifted)
        raise Stop

    monkeypatch.setattr(library, "take_keypoint_codes", fake_take_keypoint_codes)
    bundle = SimpleNamespace(config=SimpleNamespace(features=ft.MOTION))
    solve = ["--encoder", "e.pt", "--take", "t.fpctake", "--out", "o.blend"]
    base = solve if command == "solve" else ["--video", "v"]
    for flag, expected in (([], True), (["--direct-keypoints"], False)):
        args = cli.build_parser().parse_args([command, *base, "--json", "w.json", *flag])
        with pytest.raises(Stop):
            library.solve_inputs(
                None, None, None, None, None, bundle, shifted=not args.direct_keypoints
            )
        assert seen[-1] is expected
