"""``fpc demo``: stage 1 resumes its own output, and training data it cannot resume (other
settings, an older FPC) is refused with the fix, then replaced with --overwrite."""

from __future__ import annotations

import pytest

pytest.importorskip("bpy")

from fpc.core.rig.dataset import Dataset  # noqa: E402
from fpc.fpc_addon.cli import main as cli  # noqa: E402

STAGE_1 = ["demo", "--stage", "1", "--identities", "3", "--held-out", "1", "--size", "32"]


@pytest.mark.pipeline
def test_demo_resumes_refuses_other_settings_and_overwrites(clean_scene, tmp_path, capsys):
    out = tmp_path / "demo"
    assert cli.main([*STAGE_1, "--samples", "2", "--out", str(out)]) == 0
    assert Dataset.open(out / "dataset").num_samples == 2
    assert cli.main([*STAGE_1, "--samples", "2", "--out", str(out)]) == 0  # its own: resumed
    assert "(0 rendered now" in capsys.readouterr().out
    assert cli.main([*STAGE_1, "--samples", "3", "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"fpc: error: {out / 'dataset'}: an earlier demo's training data")
    assert err.rstrip().endswith(f"run `fpc demo --out {out} --overwrite` to render it again")
    assert Dataset.open(out / "dataset").num_samples == 2  # nothing changed
    assert cli.main([*STAGE_1, "--samples", "3", "--out", str(out), "--overwrite"]) == 0
    assert Dataset.open(out / "dataset").num_samples == 3
