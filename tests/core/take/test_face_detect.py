"""core.face_detect: Haar face finding, estimated 68 points, model-file checks."""

from __future__ import annotations

import numpy as np
import pytest
from synthetic_media import draw_face

from fpc.core.take import face_detect
from fpc.core.take.face_detect import FaceModelError, estimate_landmarks, load_face_finder


def test_template_is_a_plausible_face():
    t = face_detect.TEMPLATE
    assert t.shape == (68, 2)
    assert t[36:42, 0].max() < 0.5 < t[42:48, 0].min()  # right eye on the image left
    assert t[17:27, 1].max() < t[36:48, 1].min()  # brows above eyes
    assert t[36:48, 1].max() < t[30, 1] < t[48:68, 1].min() < t[8, 1]  # eyes, nose, lips, chin
    assert np.allclose(t[[0, 16], 0], [1 - t[16, 0], 1 - t[0, 0]])  # symmetric jaw


def test_estimate_landmarks_follows_box_eyes_and_mouth():
    box = (100, 50, 300, 250)
    plain = estimate_landmarks(box)
    assert plain.dtype == np.float32
    assert np.allclose(plain, face_detect.TEMPLATE * 200 + [100, 50], atol=1e-3)
    # Eyes where the template already puts them change nothing.
    eyes = (plain[36:42].mean(0), plain[42:48].mean(0))
    assert np.allclose(estimate_landmarks(box, eyes), plain, atol=1e-3)
    # Eyes 10 px to the right and 20 % further apart: shape moves and scales with them.
    mid = (eyes[0] + eyes[1]) / 2 + [10, 0]
    half = (eyes[1] - eyes[0]) / 2 * 1.2
    moved = estimate_landmarks(box, (mid - half, mid + half))
    assert np.allclose(moved[36:42].mean(0), mid - half, atol=1e-3)
    assert np.allclose(moved[42:48].mean(0), mid + half, atol=1e-3)
    assert (moved[16, 0] - moved[0, 0]) == pytest.approx(
        1.2 * (plain[16, 0] - plain[0, 0]), rel=1e-4
    )
    # A rotated eye line rotates the face: the chin swings the other way.
    c, s = np.cos(0.2), np.sin(0.2)
    centre = (eyes[0] + eyes[1]) / 2
    rot = [centre + np.array([[c, -s], [s, c]]) @ (e - centre) for e in eyes]
    tilted = estimate_landmarks(box, tuple(rot))
    assert tilted[8, 0] < plain[8, 0] - 10
    # A mouth lower than the template's stretches the lower face, not the eyes.
    mouth = plain[48:60].mean(0) + [0, 12]
    stretched = estimate_landmarks(box, None, mouth)
    assert np.allclose(stretched[48:60].mean(0), mouth, atol=0.5)
    assert np.allclose(stretched[17:48], plain[17:48], atol=0.5)


def test_haar_finds_the_synthetic_face_and_places_points():
    finder = load_face_finder(mesh=False)
    assert finder.detector_name == "haar" and finder.landmark_source == "estimated"
    image, truth = draw_face()
    found = finder.find(image)
    assert found is not None and found.landmark_source == "estimated"
    width = found.box[2] - found.box[0]
    assert np.linalg.norm(found.landmarks[36:42].mean(0) - truth["right_eye"]) < 0.1 * width
    assert np.linalg.norm(found.landmarks[42:48].mean(0) - truth["left_eye"]) < 0.1 * width
    assert np.linalg.norm(found.landmarks[48:60].mean(0) - truth["mouth"]) < 0.1 * width
    assert finder.find(np.zeros((120, 160, 3), np.uint8)) is None
    with pytest.raises(ValueError, match="RGB"):
        finder.find(np.zeros((50, 50), np.uint8))


def test_face_model_files_of_the_wrong_kind(tmp_path):
    with pytest.raises(FaceModelError, match="nope.onnx: face model file not found"):
        load_face_finder([tmp_path / "nope.onnx"])
    text = tmp_path / "model.txt"
    text.write_text("hello")
    with pytest.raises(FaceModelError, match="model.txt: unknown kind of face model"):
        load_face_finder([text])
    onnx = tmp_path / "yunet.onnx"
    onnx.write_bytes(b"\x00garbage")
    with pytest.raises(FaceModelError, match="yunet.onnx: not a YuNet"):
        load_face_finder([onnx])
    yaml = tmp_path / "lbfmodel.yaml"
    yaml.write_text("%YAML:1.0\nsomething: 1\n")
    with pytest.raises(FaceModelError, match="lbfmodel.yaml: not a FacemarkLBF"):
        load_face_finder([yaml])
    dat = tmp_path / "shape_predictor_68_face_landmarks.dat"
    dat.write_bytes(b"\x00" * 32)
    with pytest.raises(FaceModelError, match="shape_predictor_68_face_landmarks.dat"):
        load_face_finder([dat])


def test_shared_clips_get_a_face_on_95_percent_of_frames(shared_data):
    videos = shared_data / "videos"
    clips = sorted(videos.glob("liveportrait_*.mp4")) + sorted(videos.glob("grid_*.mpg"))
    if not clips:
        pytest.skip("no LivePortrait / GRID clips in the shared data")
    from fpc.core.take.video import open_video

    finder = load_face_finder(mesh=False)
    for clip in clips:
        found, prior, frames = 0, None, 0
        for _, rgb in open_video(clip).iter_frames(step=10):
            face = finder.find(rgb, prior)  # searches near the last face first, as a take does
            frames += 1
            if face is not None:
                found += 1
                prior = face.box
        assert found >= 0.95 * frames, f"{clip.name}: face on {found}/{frames} frames"


class _FakeYuNet:
    """Stands in for cv2.FaceDetectorYN: one face at a fixed place of a 400 px input."""

    def __init__(self, row):
        self.row = np.asarray(row, np.float32)[None]
        self.sizes = []

    def setInputSize(self, size):  # noqa: N802 - OpenCV's name
        self.sizes.append(tuple(size))

    def detect(self, image):
        return 1, self.row


class _FakeLBF:
    def fit(self, image, faces):
        x, y, w, h = faces[0]
        pts = face_detect.TEMPLATE * [w, h] + [x, y]
        return True, [pts[None].astype(np.float32)]


def test_yunet_five_points_and_lbf_landmarks_are_used():
    finder = load_face_finder(mesh=False)
    image = np.zeros((800, 600, 3), np.uint8)  # detected at scale 0.5 (400 px long side)
    t = face_detect.TEMPLATE
    # A face box of 100 px at (50, 60) in the detector's input, points from the template.
    five = np.stack([t[36:42].mean(0), t[42:48].mean(0), t[30], t[48], t[54]]) * 100 + [50, 60]
    finder._yunet = _FakeYuNet([50, 60, 100, 100, *five.ravel(), 0.9])
    found = finder.find(image)
    assert finder._yunet.sizes == [(300, 400)]
    assert np.allclose(found.box, [100, 120, 300, 320])
    assert found.landmark_source == "estimated" and found.score == pytest.approx(0.9)
    assert np.allclose(found.landmarks, t * 200 + [100, 120], atol=0.5)
    finder._lbf = _FakeLBF()
    assert finder.landmark_source == "lbf"
    found = finder.find(image)
    assert found.landmark_source == "lbf"
    assert np.allclose(found.landmarks, t * 200 + [100, 120] + 0.5, atol=1e-3)
