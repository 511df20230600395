"""bench/bench_groundtruth.py's plumbing, without rendering: eye turns, scores of files
laid out as the bench writes them, and the skip without shared data."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

import bench_groundtruth as bg  # noqa: E402
import performance as pf  # noqa: E402


def test_eye_rotation_deltas_turn_each_eye_about_its_centre():
    # two unit "eyeballs": 6 axis points around (+-3, 0, 0); the front is -Y
    ball = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1.0]])
    basis = np.concatenate([ball + [3, 0, 0], ball + [-3, 0, 0], [[0, 0, 5.0]]])
    eyes = {"L": np.arange(6), "R": np.arange(6, 12)}
    d = bg.eye_rotation_deltas(basis, eyes)
    assert len(d) == 8
    front_l, front_r = 3, 9  # the (0, -1, 0) point of each ball
    moved = basis + d["eyeLookOut_L"]
    assert moved[front_l, 0] > basis[front_l, 0]  # the left eye looks out: towards +X
    assert not d["eyeLookOut_L"][6:].any()  # the other eye and the rest stay
    assert (basis + d["eyeLookOut_R"])[front_r, 0] < basis[front_r, 0]
    assert (basis + d["eyeLookIn_R"])[front_r, 0] > basis[front_r, 0]
    assert (basis + d["eyeLookUp_L"])[front_l, 2] > 0
    assert (basis + d["eyeLookDown_R"])[front_r, 2] < 0
    for delta in d.values():  # rigid turns: distances to the centre kept
        r = np.linalg.norm((basis + delta)[:6] - [3, 0, 0], axis=1)
        np.testing.assert_allclose(r, 1.0, atol=1e-9)


def test_score_rig_maps_names_and_pools_renders(tmp_path):
    from fpc.core.solve.export import write_weights_json

    names = ["jawOpen", "eyeBlink_L", "eyeBlink_R", "mouthLeft"]
    target = ["jawOpen", "eyeBlinkLeft", "eyeBlinkRight"]  # no mouthLeft
    renders = [("a-studio", "a", "studio"), ("a-side", "a", "side")]
    rng = np.random.default_rng(0)
    for name, _, _ in renders:
        w = np.zeros((30, 4), np.float32)
        w[:, 0] = pf.triangle(30)
        w[10:13, 1:3] = 1.0
        w[:, 3] = 0.5 * pf.triangle(30)
        euler = np.zeros((30, 3))
        euler[:, 0] = np.linspace(-10, 10, 30)
        pf.Performance(names, w, euler, [("replay:x", 0, 20), ("blinks", 20, 30)]).save(
            tmp_path / "renders" / f"{name}.truth.npz"
        )
        solved = np.stack([w[:, 0] + 0.01 * rng.standard_normal(30), w[:, 1], w[:, 2]], 1)
        path = tmp_path / "captures" / "r" / f"{name}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        write_weights_json(path, target, np.clip(solved, 0, 1), fps=25.0, head_euler=euler + 3.0)
    rep = bg.score_rig(tmp_path, "r", renders)
    assert rep["frames"] == 60
    assert rep["unmapped_keys"] == ["mouthLeft"]
    assert rep["per_key"]["jawOpen"]["r"] > 0.99
    assert rep["per_key"]["eyeBlink_L"]["r"] == pytest.approx(1.0)
    assert rep["per_key"]["mouthLeft"]["r"] == 0.0  # moves, but the rig lacks it: solved 0
    assert rep["head_mae_yaw"] == pytest.approx(0.0, abs=1e-3)  # the +3 offset is removed
    assert rep["head_offset_yaw"] == pytest.approx(3.0, abs=1e-3)
    assert set(rep["per_render"]) == {"a-studio", "a-side"}
    assert set(rep["segments"]) == {"replay", "blinks"}
    assert {b["field"] for b in rep["bars"]} >= {"median_r", "false_activation"}


def test_main_skips_without_the_data(monkeypatch, capsys):
    pytest.importorskip("bpy")
    monkeypatch.setattr(bg, "find_data", lambda data: None)
    assert bg.main(["--quick", "--out", "unused"]) == 0
    assert "skipped" in capsys.readouterr().out
