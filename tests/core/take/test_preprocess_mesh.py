"""Takes made with the face mesh on rendered frames of the sample head: real landmarks and
mesh points, and bad input: a stretch without a face, two faces, a dark video, no face."""

from __future__ import annotations

import numpy as np
import pytest

FRAMES = 30
FPS = 25.0


@pytest.fixture(scope="module")
def renders(tmp_path_factory):
    """``(FRAMES, 256, 256, 3)`` uint8 renders of one sample head opening its jaw."""
    bpy = pytest.importorskip("bpy")
    pytest.importorskip("mediapipe")
    from fpc.core.common.images import read_png
    from fpc.fpc_addon.bpy_io.rig import shape_key_names
    from fpc.fpc_addon.bpy_io.sample_rig import build_sample_rig
    from fpc.fpc_addon.render.scene import frame_camera, render_poses

    bpy.ops.wm.read_factory_settings(use_empty=True)
    (head,) = build_sample_rig(1)
    keys = shape_key_names(head)
    weights = np.zeros((FRAMES, len(keys)), np.float32)
    weights[:, keys.index("jawOpen")] = np.linspace(0, 0.8, FRAMES)
    folder = tmp_path_factory.mktemp("mesh_renders")
    render_poses(
        [head], weights, keys, folder, size=256, camera=frame_camera(head),
        name_pattern="{:05d}.png",
    )  # fmt: skip
    images = np.stack([read_png(folder / f"{i:05d}.png") for i in range(FRAMES)])
    bpy.ops.wm.read_factory_settings(use_empty=True)
    return images


def _sequence(folder, images):
    from fpc.core.common.images import write_png

    folder.mkdir(parents=True, exist_ok=True)
    for i, image in enumerate(images):
        write_png(folder / f"f{i:04d}.png", image)
    return folder


def test_mesh_take_has_real_landmarks_and_mesh_points(renders, tmp_path):
    from fpc.core.take.preprocess import preprocess_take

    take = preprocess_take(_sequence(tmp_path / "v", renders), tmp_path / "t.fpctake", fps=FPS)
    assert take.landmark_source == "mesh" and take.meta["detector"] == "mediapipe"
    assert take.meta["landmark_note"] == ""
    assert take.detected.all() and take.mesh_points.shape == (FRAMES, 478, 3)
    lip_gap = take.raw_landmarks[:, 66, 1] - take.raw_landmarks[:, 62, 1]
    assert np.corrcoef(lip_gap, np.arange(FRAMES))[0, 1] > 0.9  # follows the opening jaw
    # the crop comes from eyes and nose: it does not grow with the jaw
    sides = take.crop_boxes[:, 2] - take.crop_boxes[:, 0]
    assert sides.max() - sides.min() <= 0.03 * sides.mean()
    # the opened take reads its mesh from take.npz when asked, and notices a changed file
    from fpc.core.common.frame_arrays import InMemoryFrames
    from fpc.core.take.store import Take, TakeError

    opened = Take.open(tmp_path / "t.fpctake")
    assert opened.has_mesh and not isinstance(opened.mesh_frames, InMemoryFrames)  # not held
    np.testing.assert_array_equal(opened.mesh_points, take.mesh_points)
    blocks = [block.copy() for _, block in opened.mesh_frames.blocks(7)]
    assert [len(b) for b in blocks] == [7, 7, 7, 7, 2]
    np.testing.assert_array_equal(np.concatenate(blocks), take.mesh_points)
    npz = tmp_path / "t.fpctake" / "take.npz"
    npz.write_bytes(npz.read_bytes() + b"\0")
    with pytest.raises(TakeError, match="take.npz: cannot read the face mesh again.*open the"):
        _ = opened.mesh_points


def test_the_mesh_goes_to_a_spool_file_and_a_cancelled_run_resumes_from_it(renders, tmp_path):
    """Detection writes the face mesh to ``detect.partial.mesh`` as it comes (never held
    for the whole take); a cancelled run keeps it beside the resume file, the rerun
    resumes from it, and a spool with fewer frames than the resume file counts starts over."""
    from fpc.core.common.progress import Cancelled
    from fpc.core.take.preprocess import preprocess_take

    video = _sequence(tmp_path / "v", renders)
    fresh = preprocess_take(video, tmp_path / "fresh.fpctake", fps=FPS)
    out = tmp_path / "t.fpctake"
    calls = []
    with pytest.raises(Cancelled):
        preprocess_take(
            video, out, fps=FPS, should_cancel=lambda: calls.append(1) or len(calls) >= 10
        )
    spool = out / "detect.partial.mesh"
    done = len(np.load(out / "detect.partial.npz")["examined"])
    assert 5 <= done < FRAMES and spool.stat().st_size == done * 478 * 3 * 4
    seen = []
    take = preprocess_take(video, out, fps=FPS, on_update=lambda d, t, m: seen.append(d))
    assert seen[0] == done + 1 and not spool.exists()
    assert not (out / "detect.partial.npz").exists()
    np.testing.assert_array_equal(take.mesh_points[:done], fresh.mesh_points[:done])
    # the face mesh's own tracker starts afresh at the resumed frame: a few px at most
    np.testing.assert_allclose(take.mesh_points, fresh.mesh_points, atol=4.0)
    # the resume file counts more mesh frames than the spool holds: detection starts over
    import shutil

    shutil.rmtree(out)
    calls.clear()
    with pytest.raises(Cancelled):
        preprocess_take(
            video, out, fps=FPS, should_cancel=lambda: calls.append(1) or len(calls) >= 10
        )
    with open(spool, "r+b") as handle:
        handle.truncate(4 * 478 * 3 * 4)
    seen.clear()
    take = preprocess_take(video, out, fps=FPS, on_update=lambda d, t, m: seen.append(d))
    assert seen[0] == 1
    np.testing.assert_array_equal(take.mesh_points, fresh.mesh_points)


def test_a_helmet_take_fills_its_mesh_between_the_frames_it_examines(renders, tmp_path):
    """Helmet mode examines every 7th frame; the mesh of every other frame is the linear
    blend of the two examined frames around it (the last ones: a copy of the last)."""
    from fpc.core.take.preprocess import preprocess_take

    take = preprocess_take(
        _sequence(tmp_path / "v", renders), tmp_path / "h.fpctake", fps=FPS, helmet=True, every=7
    )
    mesh = take.mesh_points
    seen = np.flatnonzero(take.detected)
    assert seen.tolist() == list(range(0, FRAMES, 7)) and np.isfinite(mesh).all()
    t, before, after = 10, 7, 14
    w = (t - before) / (after - before)
    np.testing.assert_allclose(mesh[t], (1 - w) * mesh[before] + w * mesh[after], rtol=1e-6)
    np.testing.assert_array_equal(mesh[29], mesh[28])


def test_a_stretch_without_a_face_is_filled_when_short_and_reported_when_long(renders, tmp_path):
    from fpc.core.take.preprocess import preprocess_take
    from fpc.core.take.store import DETECTED, FILLED, MISSING

    images = renders.copy()
    images[5:8] = 0  # 3 black frames: 0.12 s, filled
    images[12:27] = 0  # 15 black frames (0.6 s) between detections at frames 11 and 27
    take = preprocess_take(_sequence(tmp_path / "v", images), tmp_path / "t.fpctake", fps=FPS)
    assert (take.status[5:8] == FILLED).all() and (take.status[:5] == DETECTED).all()
    # a frame is filled only with a detection within 0.5 s (12 frames) on both sides:
    # never invented farther from what was seen
    gap = np.arange(12, 27)
    far = (gap - 11 > 12) | (27 - gap > 12)
    assert (take.status[gap[far]] == MISSING).all() and (take.status[gap[~far]] == FILLED).all()
    assert take.summary["missing"] == far.sum() == 6
    assert np.isnan(take.mesh_points[gap[far]]).all() and np.isfinite(take.mesh_points[5:8]).all()
    assert "missing 6" in take.describe()


def test_two_faces_keep_the_larger_one_on_every_frame(renders, tmp_path):
    import cv2

    from fpc.core.take.preprocess import preprocess_take

    small = np.stack([cv2.resize(f, (128, 128), interpolation=cv2.INTER_AREA) for f in renders])
    pad = np.zeros((FRAMES, 256, 128, 3), np.uint8)
    pad[:, 64:192] = small
    both = np.concatenate([pad, renders], axis=2)  # small face left, the actor right
    take = preprocess_take(_sequence(tmp_path / "v", both), tmp_path / "t.fpctake", fps=FPS)
    assert take.detected.all()
    assert (take.raw_landmarks[:, :, 0].min(1) > 128).all()  # always the larger face


def test_a_dark_video_still_gives_landmarks_and_no_face_is_refused(renders, tmp_path):
    from fpc.core.take.preprocess import preprocess_take
    from fpc.core.take.store import TakeError

    dark = (renders.astype(np.float32) * 0.25).astype(np.uint8)
    take = preprocess_take(_sequence(tmp_path / "d", dark), tmp_path / "d.fpctake", fps=FPS)
    assert take.detected.mean() > 0.9
    empty = _sequence(tmp_path / "e", np.zeros_like(renders[:6]))
    with pytest.raises(TakeError, match="no face found in any of the 6 frames"):
        preprocess_take(empty, tmp_path / "e.fpctake", fps=FPS)


def test_detector_choice_is_checked_and_recorded(renders, tmp_path, monkeypatch):
    from fpc.core.take import face_mesh
    from fpc.core.take.preprocess import preprocess_take
    from fpc.core.take.store import TakeError

    video = _sequence(tmp_path / "v", renders[:4])
    with pytest.raises(TakeError, match="detector 'dlib'"):
        preprocess_take(video, tmp_path / "a.fpctake", fps=FPS, detector="dlib")
    monkeypatch.setattr(face_mesh, "available", lambda: False)  # a Python without MediaPipe
    take = preprocess_take(video, tmp_path / "b.fpctake", fps=FPS)
    assert take.landmark_source == "estimated" and "MediaPipe" in take.meta["landmark_note"]


def test_a_profile_view_is_reported_missing_and_a_profile_take_refused(tmp_path):
    """The face mesh follows a head turned up to about 75 degrees; a profile (90) is no
    face: a long profile stretch is reported missing, a profile-only take refused."""
    bpy = pytest.importorskip("bpy")
    pytest.importorskip("mediapipe")
    from fpc.core.common.images import read_png
    from fpc.core.take import face_mesh
    from fpc.core.take.preprocess import preprocess_take
    from fpc.core.take.store import MISSING, TakeError
    from fpc.fpc_addon.bpy_io.sample_rig import build_sample_rig
    from fpc.fpc_addon.render.turned_head import render_turned

    bpy.ops.wm.read_factory_settings(use_empty=True)
    (head,) = build_sample_rig(1)
    with face_mesh.FaceMeshDetector(video_mode=False, max_faces=1) as detector:
        turned = render_turned(
            head, [(0, 0, 0), (90, 0, 0)], [{}, {}], 256, tmp_path / "r", detector
        )
    assert np.isfinite(turned.points[0]).all() and np.isnan(turned.points[1]).all()
    frontal, profile = (read_png(tmp_path / "r" / f"{i:04d}.png") for i in (0, 1))
    clip = _sequence(tmp_path / "v", [frontal] * 6 + [profile] * 20)
    take = preprocess_take(clip, tmp_path / "t.fpctake", fps=FPS)
    assert take.detected[:6].all() and not take.detected[6:].any()
    # held from the last frontal frame for 0.5 s (12 frames), then missing: never invented
    assert (take.status[18:] == MISSING).all() and take.summary["missing"] == 8
    with pytest.raises(TakeError, match="no face found in any of the 4 frames"):
        preprocess_take(_sequence(tmp_path / "p", [profile] * 4), tmp_path / "p.fpctake", fps=FPS)
