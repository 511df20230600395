"""`fpc capture` end to end on a rendered performance of a held-out sample-head identity:
face-mesh landmarks, the rig's encoder trained from projected landmarks and cached, the
dense solve, a new action; the solved jaw follows the performed jaw."""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = [pytest.mark.usefixtures("one_torch_thread"), pytest.mark.pipeline]

FRAMES = 24  # tests/conftest.py: rendered_performance


def test_capture_follows_the_performance_and_caches_the_encoder(rendered_performance, capsys):
    from fpc.core.solve import export as wx
    from fpc.core.take.store import Take
    from fpc.fpc_addon.cli import main as cli

    root, blend, frames, keys, truth = rendered_performance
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


def test_capture_refuses_bad_requests(rendered_performance, capsys):
    from fpc.fpc_addon.cli import main as cli

    root, blend, frames, _keys, _truth = rendered_performance
    base = ["capture", "--blend", str(blend), "--video", str(frames)]
    assert cli.main(base) == 2
    assert "give --out (a .blend) and/or --json" in capsys.readouterr().err
    assert cli.main([*base, "--out", str(root / "x.txt")]) == 2
    assert "must be a .blend" in capsys.readouterr().err
    assert cli.main([*base, "--json", str(root / "y.json"), "--schedule-scale", "2"]) == 2
    assert "argument --schedule-scale: 2 is out of range" in capsys.readouterr().err
