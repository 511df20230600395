"""The demo's real recording: the shipped clip, the helpers that frame and pick what is
shown, and one short run of :func:`fpc.fpc_addon.demo_real.run_real_demo`."""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def test_the_shipped_clip_is_there_readable_and_credited():
    from pathlib import Path

    cv2 = pytest.importorskip("cv2")
    from fpc.fpc_addon.demo_real import SAMPLE_VIDEO

    capture = cv2.VideoCapture(str(SAMPLE_VIDEO))
    count = 0
    while capture.read()[0]:
        count += 1
    assert count == 75 and capture.get(cv2.CAP_PROP_FPS) == 25.0
    notice = (Path(__file__).parents[2] / "NOTICE").read_text()
    assert SAMPLE_VIDEO.name in notice and "CC BY 4.0" in notice


def test_actor_box_is_the_grown_median_face_box_kept_in_the_frame():
    pytest.importorskip("cv2")
    from fpc.fpc_addon.demo_real import CONTEXT, actor_box

    boxes = np.array([[100, 50, 200, 150], [110, 60, 210, 160], [np.nan] * 4, [90, 40, 190, 140]])
    side = 100 * CONTEXT  # median box (100, 50, 200, 150): side 100, centre (150, 100)
    half = round(side / 2)
    np.testing.assert_array_equal(
        actor_box(boxes, 400, 300), [150 - half, 100 - half, 150 + half, 100 + half]
    )
    x0, y0, x1, y1 = actor_box(boxes + [0, -40, 0, -40], 400, 300)  # near the top edge
    assert y0 == 0 and y1 - y0 == x1 - x0
    with pytest.raises(ValueError, match="no face crops"):
        actor_box(np.full((3, 4), np.nan), 400, 300)


def test_plotted_keys_are_the_main_keys_then_the_most_moving_one_per_pair():
    pytest.importorskip("cv2")
    from fpc.fpc_addon.demo_real import plotted_keys

    names = ["jawOpen", "eyeBlink_L", "eyeBlink_R", "cheekPuff", "eyeLookIn_L", "eyeLookIn_R"]
    w = np.zeros((10, 6))
    w[:, 3] = np.linspace(0, 0.2, 10)
    w[:, 4] = np.linspace(0, 0.5, 10)
    w[:, 5] = np.linspace(0, 0.6, 10)  # moves most, but its pair is taken once
    assert plotted_keys(w, names, count=4) == [0, 1, 5, 3]


def test_strip_frames_pick_the_most_expressive_frame_of_each_stretch():
    pytest.importorskip("cv2")
    from fpc.fpc_addon.demo_real import strip_frames

    w = np.zeros((10, 2))
    w[3, 0], w[8, 1] = 1.0, 0.5
    assert strip_frames(w, count=2) == [3, 8]


def test_a_short_real_demo_writes_the_video_plot_strip_and_summary(clean_scene, tmp_path):
    bpy = pytest.importorskip("bpy")
    cv2 = pytest.importorskip("cv2")
    pytest.importorskip("mediapipe")
    from synthetic_media import shipped_clip_frames

    from fpc.core.common.images import read_png
    from fpc.fpc_addon.bpy_io.sample_rig import save_sample_rig
    from fpc.fpc_addon.demo_real import STRIP_SIZE, run_real_demo

    frames = tmp_path / "clip"
    frames.mkdir()
    for t, frame in enumerate(shipped_clip_frames(10)):
        cv2.imwrite(str(frames / f"{t:05d}.png"), frame)
    blend = tmp_path / "rig.blend"
    save_sample_rig(blend, identities=3, seed=0)
    said = []
    summary = run_real_demo(
        blend, tmp_path / "real", frames, said.append, height=96, schedule_scale=0.02
    )
    assert summary["frames"] == 10 and summary["fps"] > 0
    assert summary["action"] in bpy.data.actions and "jawOpen" in summary["key_range"]
    video = cv2.VideoCapture(summary["side_by_side"])
    assert video.get(cv2.CAP_PROP_FRAME_COUNT) == 10
    assert (video.get(cv2.CAP_PROP_FRAME_WIDTH), video.get(cv2.CAP_PROP_FRAME_HEIGHT)) == (192, 96)
    assert read_png(summary["strip"]).shape == (2 * STRIP_SIZE, 5 * STRIP_SIZE + 4 * 4, 3)
    assert read_png(summary["plot"]).shape[1] == 900
    assert any("captured onto FPC_Head_00" in line for line in said)
