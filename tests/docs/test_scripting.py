"""The three scripts of docs/scripting.md, taken from the page and run as a user runs them
(``python script.py ...`` with the bpy module): batch capture of two real takes, a
re-solve with picked keyframes, and every action exported to CSV, checked against the
batch's own CSVs."""

from __future__ import annotations

import csv
import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

PAGE = Path(__file__).parents[2] / "docs" / "scripting.md"
SCRIPT = re.compile(r"<!-- script: (\S+) -->\s*```python\n(.*?)```", re.S)


def scripts() -> dict[str, str]:
    """Script name -> code, as the page shows them."""
    return dict(SCRIPT.findall(PAGE.read_text()))


def test_the_page_has_its_three_scripts():
    assert set(scripts()) == {
        "batch_capture.py",
        "resolve_with_keyframes.py",
        "export_actions_csv.py",
    }


def _run(folder: Path, name: str, *args) -> str:
    path = folder / name
    path.write_text(scripts()[name])
    env = dict(os.environ, OMP_NUM_THREADS="1")
    done = subprocess.run(
        [sys.executable, str(path), *map(str, args)],
        capture_output=True, text=True, timeout=600, env=env, cwd=folder,
    )  # fmt: skip
    assert done.returncode == 0, (done.stdout + done.stderr)[-3000:]
    return done.stdout


def _read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header = rows[0]
    values = np.array([[float(v) for v in row] for row in rows[1:]])
    return header, values


def test_the_scripts_capture_resolve_and_export(tmp_path):
    bpy = pytest.importorskip("bpy")
    cv2 = pytest.importorskip("cv2")
    pytest.importorskip("mediapipe")
    from synthetic_media import shipped_clip_frames

    from fpc.fpc_addon.bpy_io.sample_rig import save_sample_rig

    takes = tmp_path / "takes"
    takes.mkdir()
    frames = shipped_clip_frames(40)
    for name, part in (("first", frames[:16]), ("second", frames[24:40])):
        h, w = part[0].shape[:2]
        writer = cv2.VideoWriter(
            str(takes / f"{name}.mp4"), cv2.VideoWriter_fourcc(*"mp4v"), 25, (w, h)
        )
        for frame in part:
            writer.write(frame)
        writer.release()
    (takes / "notes.txt").write_text("not a video")
    blend = tmp_path / "rig.blend"
    save_sample_rig(blend, identities=3, seed=0)
    out = tmp_path / "out"

    said = _run(tmp_path, "batch_capture.py", blend, takes, out)
    assert "first.mp4: 16 frames -> action 'first'" in said, said
    assert "second.mp4: 16 frames -> action" in said
    captured = out / "rig_captured.blend"
    assert captured.is_file() and (out / "first.csv").is_file()
    header, batch = _read_csv(out / "first.csv")
    assert len(batch) == 16 and "jawOpen" in header

    said = _run(tmp_path, "resolve_with_keyframes.py", blend, out / "first.fpctake")
    assert "\n0 {'upper': [" in said and "'lower': [" in said, said
    resolved = tmp_path / "resolved.blend"
    said = _run(
        tmp_path, "resolve_with_keyframes.py", blend, out / "first.fpctake", resolved,
        "4", "10:lower=joy_60",
    )  # fmt: skip
    assert "2 keyframes -> action 'first'" in said and resolved.is_file()

    exported = tmp_path / "csv"
    said = _run(tmp_path, "export_actions_csv.py", captured, exported)
    assert {p.name for p in exported.iterdir()} >= {"first.csv", "second.csv"}, said
    names, again = _read_csv(exported / "first.csv")
    for key in ("jawOpen", "eyeBlink_L", "mouthSmile_L"):
        # the action evaluated at its frames gives back the captured weights
        np.testing.assert_allclose(
            again[:, names.index(key)], batch[:, header.index(key)], atol=1e-4
        )

    from fpc import api

    bpy.ops.wm.open_mainfile(filepath=str(resolved))  # the picks changed frame 10
    picked = api.action_weights("first")
    row = np.array([batch[10, header.index(k)] for k in picked.key_names])
    assert np.abs(picked.weights[10] - row).sum() > 0.05
    assert (
        np.abs(picked.weights[15] - [batch[15, header.index(k)] for k in picked.key_names]).sum()
        < np.abs(picked.weights[10] - row).sum()
    )
    bpy.ops.wm.read_factory_settings(use_empty=True)
