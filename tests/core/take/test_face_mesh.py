"""Tests of face_mesh: table and helpers on synthetic arrays; the detector on a fake
MediaPipe, and on real frames where MediaPipe and the shared videos are present."""

from __future__ import annotations

import builtins
import os
import subprocess
import sys
from pathlib import Path
from types import ModuleType, SimpleNamespace

import cv2
import numpy as np
import pytest
from face_mesh_marks import needs_mediapipe

from fpc.core.take import face_mesh as fm

_REPO = Path(__file__).resolve().parents[3]
DATA = Path(os.environ.get("FPC_BENCH_DATA", _REPO.parent / "shared" / "data")) / "videos"


def _entries(table) -> list[tuple[int, ...]]:
    return [(e,) if isinstance(e, int) else tuple(e) for e in table]


# --- the table ------------------------------------------------------------------------
def test_table_has_68_valid_distinct_entries():
    entries = _entries(fm.IBUG68_FROM_MESH)
    assert len(entries) == 68
    for e in entries:
        assert 1 <= len(e) <= 2
        assert all(isinstance(i, int) and 0 <= i < fm.NUM_MESH for i in e)
    assert len({frozenset(e) for e in entries}) == 68  # no two points map alike
    flat = [i for e in entries for i in e]
    assert len(set(flat)) >= 60  # shared vertices only between neighbouring midpoints
    spans = sorted(fm.IBUG68_GROUPS.values())
    assert spans[0][0] == 0 and spans[-1][1] == 68
    assert all(a[1] == b[0] for a, b in zip(spans, spans[1:], strict=False))


def test_table_anchor_points():
    t = fm.IBUG68_FROM_MESH
    assert t[8] == 152  # chin
    assert t[30] == 4  # nose tip
    assert t[48] == 61 and t[54] == 291  # outer mouth corners
    assert t[51] == 0 and t[57] == 17  # outer lip midline


def test_to_ibug68_picks_the_table_vertices():
    idx = np.arange(fm.NUM_POINTS, dtype=np.float32)
    pts = np.stack([idx, 1000 + idx, -idx], axis=1)  # (478, 3), x = vertex index
    out = fm.to_ibug68(pts)
    assert out.shape == (68, 2) and out.dtype == np.float32
    want = np.array([np.mean(e) for e in _entries(fm.IBUG68_FROM_MESH)], np.float32)
    np.testing.assert_allclose(out[:, 0], want)
    np.testing.assert_allclose(out[:, 1], 1000 + want)
    batch = np.stack([pts, pts + 5.0, pts * 2.0])
    outb = fm.to_ibug68(batch)
    assert outb.shape == (3, 68, 2)
    np.testing.assert_allclose(outb[1], out + 5.0)
    assert fm.to_ibug68(pts[:468, :2]).shape == (68, 2)  # 468 points, 2-D also fine
    with pytest.raises(ValueError):
        fm.to_ibug68(np.zeros((68, 2)))


def test_iris_and_corner_helpers_shapes_and_indices():
    idx = np.arange(fm.NUM_POINTS, dtype=np.float32)
    pts = np.stack([idx, idx, idx], axis=1)
    ic = fm.iris_centres(pts)
    assert ic.shape == (2, 2)
    assert list(ic[:, 0]) == [468, 473]
    ec = fm.eye_corners(np.stack([pts, pts]))
    assert ec.shape == (2, 2, 2, 2)
    assert ec[0, :, :, 0].tolist() == [[33, 133], [263, 362]]
    with pytest.raises(ValueError):
        fm.iris_centres(pts[:468])


# --- contours against MediaPipe's own connection lists -------------------------------
@needs_mediapipe
def test_contours_match_mediapipe_connections():
    from mediapipe.python.solutions import face_mesh_connections as c

    def verts(conn):
        return {i for edge in conn for i in edge}

    def edges(conn):
        return {frozenset(e) for e in conn}

    def chain(seq, closed):
        pairs = list(zip(seq, seq[1:], strict=False))
        if closed:
            pairs.append((seq[-1], seq[0]))
        return {frozenset(p) for p in pairs}

    assert set(fm.LIPS_OUTER) | set(fm.LIPS_INNER) == verts(c.FACEMESH_LIPS)
    assert chain(fm.LIPS_OUTER, True) | chain(fm.LIPS_INNER, True) == edges(c.FACEMESH_LIPS)
    for upper, lower, conn in (
        (fm.RIGHT_EYE_UPPER, fm.RIGHT_EYE_LOWER, c.FACEMESH_RIGHT_EYE),
        (fm.LEFT_EYE_UPPER, fm.LEFT_EYE_LOWER, c.FACEMESH_LEFT_EYE),
    ):
        assert upper[0] == lower[0] and upper[-1] == lower[-1]
        assert chain(upper, False) | chain(lower, False) == edges(conn)
    assert set(fm.RIGHT_BROW) == verts(c.FACEMESH_RIGHT_EYEBROW)
    assert set(fm.LEFT_BROW) == verts(c.FACEMESH_LEFT_EYEBROW)
    assert set(fm.RIGHT_IRIS[1:]) == verts(c.FACEMESH_RIGHT_IRIS)
    assert set(fm.LEFT_IRIS[1:]) == verts(c.FACEMESH_LEFT_IRIS)
    assert chain(fm.FACE_OVAL, True) == edges(c.FACEMESH_FACE_OVAL)
    assert fm.EYE_CORNERS[0][0] in verts(c.FACEMESH_RIGHT_EYE)
    assert fm.EYE_CORNERS[1][0] in verts(c.FACEMESH_LEFT_EYE)


# --- the detector on a fake MediaPipe (no model needed) --------------------------------
def _fake_face(cx: float, cy: float, half: float) -> SimpleNamespace:
    """478 normalised landmarks spread over a square of half-size ``half``."""
    rng = np.random.default_rng(0)
    u = rng.uniform(-1.0, 1.0, (fm.NUM_POINTS, 2))
    u[0], u[1] = (-1.0, -1.0), (1.0, 1.0)
    lm = [SimpleNamespace(x=cx + half * a, y=cy + half * b, z=0.01 * a) for a, b in u]
    return SimpleNamespace(landmark=lm)


class _FakeFaceMesh:
    def __init__(self, **kwargs):
        self.kwargs = kwargs
        self.queue: list[list[SimpleNamespace]] = []
        self.closed = False

    def process(self, rgb):
        assert rgb.dtype == np.uint8 and rgb.shape[2] == 3
        faces = self.queue.pop(0) if self.queue else []
        return SimpleNamespace(multi_face_landmarks=faces or None)

    def reset(self):
        pass

    def close(self):
        self.closed = True


@pytest.fixture
def fake_mp(monkeypatch):
    module = ModuleType("fake_face_mesh")
    module.FaceMesh = _FakeFaceMesh
    monkeypatch.setattr(fm, "_load_face_mesh", lambda: module)


def test_fake_detector_scales_and_picks_largest(fake_mp):
    frame = np.zeros((100, 200, 3), np.uint8)
    with fm.FaceMeshDetector(video_mode=False, max_faces=3) as det:
        assert det._mesh.kwargs["static_image_mode"] is True
        assert det._mesh.kwargs["refine_landmarks"] is True
        assert det._mesh.kwargs["max_num_faces"] == 3
        det._mesh.queue = [[_fake_face(0.25, 0.5, 0.1), _fake_face(0.7, 0.5, 0.2)]]
        res = det.detect(frame)
        assert res is not None and res.points.shape == (478, 3)
        assert res.points.dtype == np.float32
        # box of the larger face in pixels: x scaled by width, y by height
        np.testing.assert_allclose(res.box, [0.5 * 200, 0.3 * 100, 0.9 * 200, 0.7 * 100], atol=1e-3)
        assert np.abs(res.points[:, 2]).max() == pytest.approx(0.01 * 200, rel=1e-4)
        assert res.score is None
        assert det.detect(frame) is None  # no faces queued
        mesh = det._mesh
    assert mesh.closed
    with pytest.raises(RuntimeError):
        det.detect(frame)


def test_fake_detector_video_mode_stays_with_its_actor(fake_mp):
    frame = np.zeros((100, 200, 3), np.uint8)
    with fm.FaceMeshDetector(video_mode=True) as det:
        assert det._mesh.kwargs["static_image_mode"] is False
        left_big, right = _fake_face(0.3, 0.5, 0.2), _fake_face(0.7, 0.5, 0.19)
        left_small, right_big = _fake_face(0.3, 0.5, 0.18), _fake_face(0.7, 0.5, 0.2)
        tiny_left = _fake_face(0.3, 0.5, 0.05)
        det._mesh.queue = [[left_big, right], [right_big, left_small], [right_big, tiny_left]]
        out = det.detect_many([frame] * 3)
        centres = [0.5 * (r.box[0] + r.box[2]) / 200 for r in out]
        # frame 2: the right face is slightly larger but the left actor is followed;
        # frame 3: the face in the actor's place is a quarter of its size: another face
        # (the size change costs more than the step to the right one).
        assert centres == pytest.approx([0.3, 0.3, 0.7], abs=0.02)


def test_bad_frames_raise(fake_mp):
    with fm.FaceMeshDetector() as det:
        with pytest.raises(ValueError):
            det.detect(np.zeros((10, 10, 3), np.float32))
        with pytest.raises(ValueError):
            det.detect(np.zeros((10, 10, 2), np.uint8))
        assert det.detect(np.zeros((10, 10), np.uint8)) is None  # grey is accepted


# --- missing MediaPipe -------------------------------------------------------------------
def test_missing_mediapipe_raises_typed_error_with_fix(monkeypatch):
    real_import = builtins.__import__

    def fake_import(name, *args, **kwargs):
        if name == "mediapipe" or name.startswith("mediapipe."):
            raise ImportError("No module named 'mediapipe'")
        return real_import(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", fake_import)
    with pytest.raises(fm.FaceMeshUnavailable) as info:
        fm.FaceMeshDetector()
    assert isinstance(info.value, RuntimeError)
    msg = str(info.value)
    assert "make venv" in msg and "mediapipe==0.10.14" in msg and "--no-deps" in msg


def test_module_import_does_not_import_mediapipe():
    code = (
        "import sys; import fpc.core.take.face_mesh; "
        "assert 'mediapipe' not in sys.modules, 'imported'"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


# --- the real model ----------------------------------------------------------------------
def _real_frame(name: str = "liveportrait_d3.mp4", index: int = 0) -> np.ndarray:
    path = DATA / name
    if not path.exists():
        pytest.skip(f"shared video {path} not present")
    cap = cv2.VideoCapture(str(path))
    cap.set(cv2.CAP_PROP_POS_FRAMES, index)
    ok, frame = cap.read()
    cap.release()
    if not ok:
        pytest.skip(f"could not decode {path}")
    return frame


@needs_mediapipe
def test_blank_images_have_no_face():
    with fm.FaceMeshDetector(video_mode=False) as det:
        assert det.detect(np.zeros((240, 320, 3), np.uint8)) is None
        assert det.detect(np.full((240, 320, 3), 128, np.uint8)) is None


@needs_mediapipe
def test_side_convention_on_a_real_frame():
    frame = _real_frame()
    with fm.FaceMeshDetector(video_mode=False) as det:
        res = det.detect(frame)
    assert res is not None
    p68 = res.ibug68()
    assert p68[36, 0] < p68[39, 0] < p68[42, 0] < p68[45, 0]  # eyes left to right in image
    assert p68[0, 0] < p68[8, 0] < p68[16, 0]
    assert p68[17:22, 0].max() < p68[22:27, 0].min()
    assert p68[48, 0] < p68[51, 0] < p68[54, 0]
    assert p68[27:31, 1].tolist() == sorted(p68[27:31, 1].tolist())  # bridge runs down
    corners = fm.eye_corners(res.points)
    irises = fm.iris_centres(res.points)
    assert corners[0, 0, 0] < corners[1, 0, 0]  # subject right eye is image left
    for eye in range(2):
        xs = sorted(corners[eye, :, 0])
        assert xs[0] < irises[eye, 0] < xs[1]
        assert abs(irises[eye, 1] - corners[eye, :, 1].mean()) < 0.5 * (xs[1] - xs[0])
    x0, y0, x1, y1 = res.box
    assert 0 <= x0 < x1 <= frame.shape[1] and 0 <= y0 < y1 <= frame.shape[0]


@needs_mediapipe
@pytest.mark.parametrize("big_on_left", [True, False])
def test_largest_of_two_faces_is_returned(big_on_left):
    frame = _real_frame()
    h, w = frame.shape[:2]
    small = cv2.resize(frame, (int(w * 0.6), int(h * 0.6)), interpolation=cv2.INTER_AREA)
    canvas = np.zeros((h, w + small.shape[1], 3), np.uint8)
    if big_on_left:
        canvas[:, :w] = frame
        canvas[: small.shape[0], w:] = small
    else:
        canvas[: small.shape[0], : small.shape[1]] = small
        canvas[:, small.shape[1] :] = frame
    with fm.FaceMeshDetector(video_mode=False, max_faces=4) as det:
        faces = det.detect_all(canvas)
        best = det.detect(canvas)
    assert len(faces) == 2
    assert best is not None
    cx = 0.5 * (best.box[0] + best.box[2])
    big_x0 = 0 if big_on_left else small.shape[1]
    assert big_x0 <= cx < big_x0 + w
    assert best.area == pytest.approx(faces[0].area)
    assert faces[1].area == pytest.approx(0.36 * faces[0].area, rel=0.15)


@needs_mediapipe
def test_video_mode_tracks_consecutive_frames():
    path = DATA / "grid_bbaf2n.mpg"
    if not path.exists():
        pytest.skip(f"shared video {path} not present")
    cap = cv2.VideoCapture(str(path))
    frames = [cap.read()[1] for _ in range(10)]
    cap.release()
    with fm.FaceMeshDetector(video_mode=True) as det:
        out = det.detect_many(frames)
    assert all(r is not None for r in out)
    pts = np.stack([r.ibug68() for r in out])
    iod = np.linalg.norm(pts[:, 36] - pts[:, 45], axis=1)
    jitter = np.linalg.norm(np.diff(pts, axis=0), axis=2).mean(1) / iod[1:]
    assert jitter.max() < 0.05  # a talking face moves little from frame to frame
