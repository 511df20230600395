"""The real-recording judge (bench/judge.py): its signals on hand-made landmarks with
hand-computed values, its head pose against FPC's Euler conventions, its iris locator on
a drawn eye, and (only with dlib installed) its video measurements and their cache."""

from __future__ import annotations

import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))

import judge as J  # noqa: E402


def face() -> np.ndarray:
    """A hand-made frontal face (68, 2): eye corners 36 (0, 0), 39 (30, 0), 42 (70, 0),
    45 (100, 0), so the inter-ocular distance is 100; y is down."""
    p = np.zeros((68, 2))
    p[36], p[39], p[42], p[45] = (0, 0), (30, 0), (70, 0), (100, 0)
    # lids 5 above and below the corner line: eye aspect ratio (10 + 10) / (2 * 30)
    p[37], p[38], p[40], p[41] = (10, -5), (20, -5), (20, 5), (10, 5)
    p[43], p[44], p[46], p[47] = (80, -5), (90, -5), (90, 5), (80, 5)
    p[17:22] = np.column_stack([np.linspace(0, 30, 5), np.full(5, -30.0)])  # right brow
    p[22:27] = np.column_stack([np.linspace(70, 100, 5), np.full(5, -40.0)])  # left brow
    p[48], p[54] = (25, 80), (75, 80)  # mouth corners: width 50
    p[49], p[50], p[51], p[52], p[53] = (32, 74), (40, 72), (50, 70), (60, 72), (68, 74)
    p[55], p[56], p[57], p[58], p[59] = (68, 86), (60, 88), (50, 90), (40, 88), (32, 86)
    p[60], p[64] = (27, 80), (73, 80)
    p[61], p[62], p[63] = (40, 78), (50, 78), (60, 78)  # inner upper lip
    p[65], p[66], p[67] = (60, 82), (50, 82), (40, 82)  # inner lower lip: gap 4
    return p


def test_face_signals_hand_computed():
    sig = J.face_signals(face()[None])
    assert sig["lip_gap"][0] == pytest.approx(4 / 100)
    assert sig["eye_closure"][0] == pytest.approx(-1 / 3)
    # brows 30 (right) and 40 (left) above the outer eye corners: (0.3 + 0.4) / 2
    assert sig["brow"][0] == pytest.approx(0.35)
    assert sig["mouth_width"][0] == pytest.approx(0.5)
    # lip red: upper 6, 8, 6 (50-61, 51-62, 52-63), lower 6, 8, 6: -(20/3 + 20/3) / 100
    assert sig["lip_press"][0] == pytest.approx(-(40 / 3) / 100)
    assert sig["mouth_narrow"][0] == pytest.approx(0.0)


def test_lip_press_only_with_the_lips_closed():
    frames = np.stack([face()] * 2)
    frames[1, 65:68, 1] += 10  # lip gap 0.14: open
    press = J.face_signals(frames)["lip_press"]
    assert press[0] == pytest.approx(-(40 / 3) / 100) and np.isnan(press[1])


def test_mouth_narrow_is_narrowing_below_the_median_width():
    frames = np.stack([face()] * 3)
    frames[1, 48], frames[1, 54] = (30, 80), (70, 80)  # width 0.4
    frames[2, 48], frames[2, 54] = (20, 80), (80, 80)  # width 0.6
    sig = J.face_signals(frames)
    np.testing.assert_allclose(sig["mouth_width"], [0.5, 0.4, 0.6])
    np.testing.assert_allclose(sig["mouth_narrow"], [0.0, 0.1, 0.0], atol=1e-12)


def test_signals_scale_with_the_face_not_the_pixels():
    a, b = J.face_signals(face()[None]), J.face_signals((face() * 2.5 + 7)[None])
    for name in a:
        assert b[name][0] == pytest.approx(a[name][0])


def test_gaze_signal_signs_and_closed_eyes():
    frames = np.stack([face()] * 4)
    iris = np.zeros((4, 2, 2))
    # eye middles (15, 0) and (85, 0), width 30; + is towards image right (subject's left)
    iris[:, 0] = (15 + 3, 0)  # +0.1
    iris[:, 1] = (85 + 6, 0)  # +0.2
    iris[1, :, 0] -= 6  # both 0.2 towards image left: -0.1 and 0.0
    frames[2, [43, 44, 46, 47], 1] = 0  # left eye shut: only the right eye counts
    iris[3, 0] = np.nan  # no right iris found: only the left
    h = J.gaze_signal(frames, iris)
    np.testing.assert_allclose(h, [0.15, -0.05, 0.1, 0.2])


def test_eye_aspect_per_eye():
    frames = face()[None].copy()
    frames[0, [37, 38], 1] = -10  # right eye opened: (15 + 15) / 60
    np.testing.assert_allclose(J.eye_aspect(frames), [[0.5, 1 / 3]])


def test_key_signal_means_and_sides():
    names = ["eyeLookIn_L", "eyeLookIn_R", "eyeLookOut_L", "eyeLookOut_R", "browDown_L"]
    names += ["browDown_R", "browInnerUp_L", "browInnerUp_R", "browOuterUp_L", "browOuterUp_R"]
    w = np.array([[0.1, 0.2, 0.3, 0.4, 0.0, 0.2, 0.4, 0.6, 0.8, 1.0]])
    # + towards the subject's left: (In_R + Out_L) / 2 - (Out_R + In_L) / 2
    gaze = J.key_signal(w, names, "gaze_h")
    assert gaze[0] == pytest.approx((0.2 + 0.3) / 2 - (0.4 + 0.1) / 2)
    brow = J.key_signal(w, names, "brow")
    assert brow[0] == pytest.approx((0.4 + 0.6 + 0.8 + 1.0) / 4 - (0.0 + 0.2) / 2)
    assert J.key_signal(w, names, "lip_gap") is None  # no jawOpen
    # other side spellings of the same keys
    other = [n.replace("_L", "Left").replace("_R", "Right") for n in names]
    assert J.key_signal(w, other, "gaze_h")[0] == pytest.approx(gaze[0])


def test_correlation_skips_missing_frames_and_flat_signals():
    a = np.array([0.0, 1.0, np.nan, 3.0, 4.0])
    assert J.correlation(a, 2 * a + 1) == pytest.approx(1.0)
    assert J.correlation(a, -a) == pytest.approx(-1.0)
    assert np.isnan(J.correlation(a, np.ones(5)))
    assert J.correlation(a, np.array([0.0, 1.0, 5.0, 3.0, 4.0, 9.0])) == pytest.approx(1.0)


def test_remove_pose_takes_out_the_pose_part():
    pitch = np.linspace(-10, 10, 21)
    own = np.sin(np.arange(21.0))
    left = J.remove_pose(own + 0.03 * pitch, pitch[:, None])
    assert J.correlation(left, pitch) == pytest.approx(0.0, abs=1e-9)


def _project(euler_deg: np.ndarray, size=(640, 480), distance=600.0) -> np.ndarray:
    """The generic face turned by FPC's Euler angles, seen by the judge's camera (px)."""
    from fpc.core.take.head_pose import euler_to_rotation

    rot = euler_to_rotation(euler_deg)
    k = J.camera_matrix(size)
    cam = np.einsum("tij,nj->tni", rot, J.MEAN_FACE_MM) + [0.0, 0.0, distance]
    return cam[..., :2] / cam[..., 2:] * k[0, 0] + k[:2, 2]


def test_head_pose_uses_fpc_euler_conventions():
    from fpc.core.take.head_pose import rotation_to_euler

    rng = np.random.default_rng(0)
    euler = rng.uniform(-25, 25, (12, 3))
    rot, _ = J.solve_head_pose(_project(euler), (640, 480))
    np.testing.assert_allclose(J.rotation_to_euler(rot), euler, atol=1e-6)
    np.testing.assert_allclose(J.rotation_to_euler(rot), rotation_to_euler(rot), atol=1e-9)


def test_head_pose_signs_on_screen():
    """Positive yaw moves the nose to image right, pitch down, roll turns counter-clockwise
    (core/take/head_pose.py)."""
    base = _project(np.zeros((1, 3)))[0]
    for axis, check in (
        (0, lambda p: p[30, 0] > base[30, 0] + 5),  # nose tip to image right
        (1, lambda p: p[30, 1] > base[30, 1] + 5),  # nose tip down
        (2, lambda p: p[45, 1] < base[45, 1] - 5),  # image-right eye corner up
    ):
        e = np.zeros((1, 3))
        e[0, axis] = 15
        assert check(_project(e)[0])


def test_relative_euler_is_relative_to_the_median_head():
    euler = np.zeros((5, 3))
    euler[:, 0] = [10, 12, 14, 16, 18]
    rel = J.relative_euler(J.solve_head_pose(_project(euler), (640, 480))[0])
    np.testing.assert_allclose(rel[:, 0], [-4, -2, 0, 2, 4], atol=1e-6)
    np.testing.assert_allclose(rel[:, 1:], 0, atol=1e-6)


def test_frontalise_undoes_the_pose_and_brow_ignores_pitch():
    euler = np.zeros((9, 3))
    euler[:, 1] = np.linspace(-20, 20, 9)  # nodding, no expression
    euler[:, 0] = np.linspace(15, -15, 9)
    px = _project(euler)
    rot, trans = J.solve_head_pose(px, (640, 480))
    front = J.frontalise(px, J.MEAN_FACE_MM[:, 2], rot, trans, J.camera_matrix((640, 480)))
    np.testing.assert_allclose(
        front, np.broadcast_to(J.MEAN_FACE_MM[:, :2], front.shape), atol=1e-6
    )
    flat = J.face_signals(px)["brow"]  # in the image the brows move with pitch ...
    assert np.ptp(flat) > 0.02
    sig = J.signals(px, (640, 480))  # ... not in the frontalised face
    assert np.ptp(sig["brow"]) < 1e-6 and np.ptp(sig["mouth_width"]) < 1e-6
    np.testing.assert_allclose(sig["head_pitch"], euler[:, 1] - np.median(euler[:, 1]), atol=0.5)


def test_frontalised_brow_follows_a_raise():
    euler = np.zeros((3, 3))
    euler[:, 1] = [0, 15, -15]
    px = _project(euler)
    shifted = J.MEAN_FACE_MM.copy()
    shifted[17:27, 1] -= 5  # brows 5 mm up
    from fpc.core.take.head_pose import euler_to_rotation

    cam = np.einsum("tij,nj->tni", euler_to_rotation(euler), shifted) + [0.0, 0.0, 600.0]
    k = J.camera_matrix((640, 480))
    raised = cam[..., :2] / cam[..., 2:] * k[0, 0] + k[:2, 2]
    lift = J.signals(raised, (640, 480))["brow"] - J.signals(px, (640, 480))["brow"]
    np.testing.assert_allclose(lift, 5 / 90, atol=1e-3)  # 5 mm over a 90 mm eye distance


def _drawn_eye(iris_xy, size=(120, 80)):
    img = np.full((size[1], size[0]), 150, np.uint8)  # skin
    contour = np.array([(20, 40), (40, 30), (80, 30), (100, 40), (80, 50), (40, 50)], np.float64)
    cv2.fillPoly(img, [contour.astype(np.int32)], 230)  # sclera
    mask = np.zeros_like(img)
    cv2.fillPoly(mask, [contour.astype(np.int32)], 1)
    disc = np.zeros_like(img)
    cv2.circle(disc, tuple(int(v) for v in iris_xy), 13, 1, -1)
    img[(disc > 0) & (mask > 0)] = 40  # the iris, cut by the lids
    return img, contour


@pytest.mark.parametrize("x", [45, 60, 72])
def test_locate_iris_finds_the_dark_disc(x):
    img, contour = _drawn_eye((x, 40))
    found = J.locate_iris(img, contour)
    assert found[0] == pytest.approx(x + 0.5, abs=1.0)  # pixel centres at +0.5
    assert found[1] == pytest.approx(40.5, abs=1.5)


def test_locate_iris_without_an_eye():
    img, contour = _drawn_eye((60, 40))
    assert np.isnan(J.locate_iris(img, np.full((6, 2), np.nan))).all()
    assert np.isnan(J.locate_iris(img, np.tile(contour[:1], (6, 1)))).all()  # zero width


def test_score_matches_the_solve_with_the_judge():
    euler = np.zeros((6, 3))
    euler[:, 0] = np.linspace(-5, 5, 6)
    px = _project(euler)
    px[:, 61:64, 1] -= np.arange(6)[:, None]  # the lips open frame by frame
    px[:, 65:68, 1] += np.arange(6)[:, None]
    names = ["jawOpen", "mouthSmile_L"]
    weights = np.column_stack([np.arange(6) / 5, np.zeros(6)])
    r = J.score(weights, names, px, (640, 480), head_euler=euler)
    assert r["jaw"] == pytest.approx(1.0, abs=1e-3)
    assert r["yaw"] == pytest.approx(1.0, abs=1e-6)
    assert np.isnan(r["smile"]) and np.isnan(r["brow"]) and np.isnan(r["gaze"])


# ---------------------------------------------------------------------------------------
# with dlib only


@pytest.fixture(scope="module")
def judge():
    try:
        return J.Judge()
    except J.JudgeUnavailable as exc:
        pytest.skip(str(exc))


def test_judge_finds_no_face_in_a_blank_frame(judge):
    lm = judge.landmarks(np.full((240, 320, 3), 128, np.uint8))
    assert lm.shape == (68, 2) and np.isnan(lm).all()


def test_cached_video_keeps_its_measurements_and_versions(judge, tmp_path, monkeypatch):
    video = tmp_path / "blank.avi"
    out = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (64, 48))
    for _ in range(3):
        out.write(np.full((48, 64, 3), 100, np.uint8))
    out.release()
    cache = tmp_path / "c.npz"
    found = judge.cached_video(video, cache)
    assert found.landmarks.shape == (3, 68, 2) and found.iris.shape == (3, 2, 2)
    assert found.size == (64, 48) and cache.is_file()
    calls = []
    monkeypatch.setattr(judge, "landmarks", lambda frame: calls.append(1) or np.full((68, 2), 1.0))
    judge.cached_video(video, cache)
    assert not calls  # read from the cache
    monkeypatch.setattr(J, "IRIS_VERSION", J.IRIS_VERSION + 1)
    judge.cached_video(video, cache)
    assert not calls  # irises again, the landmarks kept
    monkeypatch.setattr(J, "LANDMARKS_VERSION", J.LANDMARKS_VERSION + 1)
    again = judge.cached_video(video, cache)
    assert len(calls) == 3 and (again.landmarks == 1).all()
