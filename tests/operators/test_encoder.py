"""The Solve panel's Train Expression Encoder button builds a valid worker command."""

from __future__ import annotations

import pytest


def test_train_expression_argv_from_the_scene(registered, tmp_path):
    import bpy

    from fpc.fpc_addon.cli import main as cli
    from fpc.operators.encoder import train_expression_argv

    scene = bpy.context.scene
    assert hasattr(bpy.ops.fpc, "train_expression")
    scene.fpc_motion.dataset_dir = ""
    scene.fpc_dataset.output_dir = str(tmp_path / "nothing")
    with pytest.raises(ValueError, match="no rendered dataset; render one"):
        train_expression_argv(scene)

    data = tmp_path / "ds"
    data.mkdir()
    (data / "manifest.json").write_text("{}")
    scene.fpc_dataset.output_dir = str(data)
    scene.fpc_solve.encoder_path = ""
    with pytest.raises(ValueError, match="set the Encoder path"):
        train_expression_argv(scene)

    scene.fpc_solve.encoder_path = str(tmp_path / "enc.pt")
    argv = train_expression_argv(scene)
    assert argv == ["train-expression", "--data", str(data), "--out", str(tmp_path / "enc.pt")]
    args = cli.build_parser().parse_args(argv)  # the worker accepts them
    assert args.features == ["exact"]

    scene.fpc_solve.use_motion_model = True
    scene.fpc_motion.model_path = str(tmp_path / "missing.pt")
    with pytest.raises(ValueError, match="no landmark model"):
        train_expression_argv(scene)
    (tmp_path / "missing.pt").write_bytes(b"x")
    argv = train_expression_argv(scene)
    assert argv[-3:] == ["--features", "motion", str(tmp_path / "missing.pt")]
    assert cli.build_parser().parse_args(argv).features == ["motion", str(tmp_path / "missing.pt")]

    # Sec. 5.3: the Solve panel's take joins training as an actor (on by default).
    scene.fpc_solve.take_path = str(tmp_path / "t.fpctake")
    with pytest.raises(ValueError, match="not a preprocessed take"):
        train_expression_argv(scene)
    (tmp_path / "t.fpctake").mkdir()
    (tmp_path / "t.fpctake" / "take.json").write_text("{}")
    argv = train_expression_argv(scene)
    assert argv[-2:] == ["--actor-takes", str(tmp_path / "t.fpctake")]
    assert cli.build_parser().parse_args(argv).actor_takes == [str(tmp_path / "t.fpctake")]
    scene.fpc_solve.learn_take_actor = False
    assert "--actor-takes" not in train_expression_argv(scene)
    scene.fpc_solve.use_motion_model = False
    scene.fpc_solve.learn_take_actor = True
    assert "--actor-takes" not in train_expression_argv(scene)  # exact landmarks: no actor
    scene.fpc_solve.take_path = ""
