"""`fpc capture` end to end on a rendered performance of a held-out sample-head identity:
face-mesh landmarks, the rig's encoder trained from projected landmarks and cached, the
dense solve, a new action; the solved jaw follows the performed jaw."""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.usefixtures("one_torch_thread")

FRAMES = 24


@pytest.fixture(scope="module")
def performance(tmp_path_factory):
    """A 3-identity rig .blend and 24 rendered frames of identity 2 opening its jaw."""
    bpy = pytest.importorskip("bpy")
    pytest.importorskip("mediapipe")
    from fpc.fpc_addon.bpy_io.rig import shape_key_names
    from fpc.fpc_addon.bpy_io.sample_rig import save_sample_rig
    from fpc.fpc_addon.render.scene import frame_camera, render_poses

    root = tmp_path_factory.mktemp("capture")
    bpy.ops.wm.read_factory_settings(use_empty=True)
    blend = root / "rig.blend"
    objects = save_sample_rig(blend, identities=3, seed=2)
    keys = shape_key_names(objects[0])
    jaw = (0.5 - 0.5 * np.cos(np.linspace(0, 4 * np.pi, FRAMES))).astype(np.float32)
    weights = np.zeros((FRAMES, len(keys)), np.float32)
    weights[:, keys.index("jawOpen")] = 0.8 * jaw
    weights[FRAMES // 2 : FRAMES // 2 + 3, keys.index("eyeBlink_L")] = 1.0
    weights[FRAMES // 2 : FRAMES // 2 + 3, keys.index("eyeBlink_R")] = 1.0
    frames = root / "frames"
    render_poses(
        [objects[2]], weights, keys, frames, size=256, camera=frame_camera(objects[2]),
        name_pattern="{:05d}.png",
    )  # fmt: skip
    yield root, blend, frames, keys, weights
    bpy.ops.wm.read_factory_settings(use_empty=True)


def test_capture_follows_the_performance_and_caches_the_encoder(performance, capsys):
    from fpc.core.solve import export as wx
    from fpc.core.take.store import Take
    from fpc.fpc_addon.cli import main as cli

    root, blend, frames, keys, truth = performance
    args = ["capture", "--blend", str(blend), "--video", str(frames), "--schedule-scale", "0.02"]
    args += ["--json", str(root / "w.json"), "--out", str(root / "out.blend")]
    args += ["--take", str(root / "perf.fpctake"), "--head-target", "FPC_Head_00"]
    assert cli.main(args) == 0
    out = capsys.readouterr().out
    assert "training the expression encoder: 3 identities" in out
    assert f"capture: {FRAMES} frames" in out
    take = Take.open(root / "perf.fpctake")
    assert take.landmark_source == "mesh" and take.mesh_points.shape == (FRAMES, 478, 3)
    names, start, fps, solved = wx.read_weights_json(root / "w.json")
    assert names == keys and solved.shape == truth.shape and start == 1
    jaw = keys.index("jawOpen")
    assert np.corrcoef(solved[:, jaw], truth[:, jaw])[0, 1] > 0.8
    blink = solved[:, [keys.index("eyeBlink_L"), keys.index("eyeBlink_R")]].mean(1)
    assert blink[FRAMES // 2 : FRAMES // 2 + 3].mean() > blink[: FRAMES // 2 - 2].mean() + 0.2
    head = wx.read_head_euler(root / "w.json")
    assert head.shape == (FRAMES, 3) and np.abs(head).max() < 5  # the head did not turn

    before = (root / "out.blend").read_bytes()
    assert cli.main(args) == 2  # the outputs exist now: replaced only when asked
    assert "out.blend: a .blend file exists; pass --overwrite" in capsys.readouterr().err
    assert (root / "out.blend").read_bytes() == before
    args.append("--overwrite")
    assert cli.main(args) == 0  # second take on the same rig: cached encoder, cached take
    out = capsys.readouterr().out
    assert "the rig's expression encoder" in out and "training" not in out
    np.testing.assert_allclose(wx.read_weights_json(root / "w.json")[3], solved, atol=1e-6)
    assert (root / "out.blend1").read_bytes() == before  # Blender's backup of the old file
    assert cli.main([*args, "--seed", "1"]) == 0  # another seed: another encoder, cached too
    assert "training the expression encoder" in capsys.readouterr().out
    assert len(list((root / "rig_fpc").glob("encoder-*.pt"))) == 2


def test_capture_refuses_bad_requests(performance, capsys):
    from fpc.fpc_addon.cli import main as cli

    root, blend, frames, _keys, _truth = performance
    base = ["capture", "--blend", str(blend), "--video", str(frames)]
    assert cli.main(base) == 2
    assert "give --out (a .blend) and/or --json" in capsys.readouterr().err
    assert cli.main([*base, "--out", str(root / "x.txt")]) == 2
    assert "must be a .blend" in capsys.readouterr().err
    assert cli.main([*base, "--json", str(root / "y.json"), "--schedule-scale", "2"]) == 2
    assert "argument --schedule-scale: 2 is out of range" in capsys.readouterr().err
