"""A take as the solve sees it: rest frames, motion from the face mesh, keypoint offsets."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from fpc.core.common.fileio import FormatError
from fpc.core.pipeline import calibration, takes
from fpc.core.pipeline.errors import PipelineError
from fpc.core.pipeline.takes import LandmarkTake
from fpc.core.take import head_pose as hp
from fpc.core.take.face_detect import TEMPLATE

_UPPER_LIDS = (37, 38, 43, 44)
_LOWER_LIDS = (41, 40, 47, 46)
_LOWER_LIP = (55, 56, 57, 58, 59, 65, 66, 67)


def _face() -> np.ndarray:
    """The template face in pixels (about 120 px wide)."""
    return TEMPLATE * [120.0, 130.0] + [40.0, 30.0]


def _expressive_take() -> tuple[np.ndarray, dict[str, int]]:
    """Ten frames whose rest frames are known: mouth closed on 2 and 7 (7 narrower, a
    pucker), open elsewhere; eyes closed on 1, 3, 4; brows raised or lowered on every
    open-eye frame but 6. Returns the landmarks and the expected rest frames."""
    frames = []
    brow = {0: -6, 2: -4, 5: 5, 7: 4, 8: -8, 9: -5, 1: 0, 3: 0, 4: 0, 6: 0}  # px, -: raised
    for t in range(10):
        f = _face()
        if t not in (2, 7):
            f[list(_LOWER_LIP), 1] += 10.0 + t  # jaw open
        if t == 7:
            f[48, 0] += 6.0
            f[54, 0] -= 6.0
        if t in (1, 3, 4):
            f[list(_UPPER_LIDS), 1] = f[list(_LOWER_LIDS), 1]  # blink
        f[17:27, 1] += brow[t]
        frames.append(f)
    return np.stack(frames).astype(np.float32), {"upper": 6, "lower": 2}


def _stand_in(landmarks, mesh=None):
    lm = np.asarray(landmarks, np.float32)
    return SimpleNamespace(
        landmarks=lm, mesh_points=mesh, folder=Path("take.fpctake"), fps=25.0, frame_count=len(lm)
    )


# ----------------------------------------------------------------- rest frames


def test_rest_frames_given_for_both_halves():
    lm, _ = _expressive_take()
    assert calibration.rest_frames(lm, 4) == {"upper": 4, "lower": 4}
    assert calibration.rest_frames(lm, 0) == {"upper": 0, "lower": 0}


@pytest.mark.parametrize("frame", [10, -1, 99])
def test_rest_frame_outside_the_take(frame):
    lm, _ = _expressive_take()
    with pytest.raises(PipelineError, match=rf"--rest-frame {frame} is outside .* 0\.\.9"):
        calibration.rest_frames(lm, frame)


def test_rest_frames_automatic_on_a_known_take():
    lm, expected = _expressive_take()
    assert calibration.rest_frames(lm) == expected
    # head roll, scale and position do not matter
    a = np.radians(12.0)
    rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
    moved = (lm - 100.0) @ rot.T * 1.7 + [300.0, 250.0]
    assert calibration.rest_frames(moved) == expected


def test_rest_frames_without_any_face_names_the_option():
    with pytest.raises(PipelineError, match="cannot choose a rest frame: .*give --rest-frame"):
        calibration.rest_frames(np.full((5, 68, 2), np.nan))


# ----------------------------------------------------------------- take motion


def test_take_motion_without_mesh_is_the_take_landmarks():
    lm, _ = _expressive_take()
    for mesh in (None, np.full((10, 478, 3), np.nan)):
        motion = takes.take_motion(_stand_in(lm, mesh))
        assert motion.landmarks.dtype == np.float32
        np.testing.assert_array_equal(motion.landmarks, lm)
        assert motion.head_euler is None and motion.gaze is None
    plain = SimpleNamespace(landmarks=lm, folder=Path("x.npy"))  # no mesh_points attribute
    np.testing.assert_array_equal(takes.take_motion(plain).landmarks, lm)


def _cloud(seed: int = 0) -> np.ndarray:
    """A face-like ``(478, 3)`` px cloud facing the camera (as in test_head_pose)."""
    rng = np.random.default_rng(seed)
    theta = rng.uniform(-1.2, 1.2, 478)
    phi = rng.uniform(-1.0, 1.0, 478)
    pts = np.stack(
        [80 * np.sin(theta) * np.cos(phi), 100 * np.sin(phi), -60 * np.cos(theta) * np.cos(phi)],
        axis=1,
    )
    return pts + [160.0, 150.0, 0.0]


@pytest.fixture(scope="module")
def real_mesh() -> np.ndarray:
    """MediaPipe's 478 points on frame 0 of a shared GRID clip (skips when absent)."""
    from conftest import shared_data_dir

    from fpc.core.take import face_mesh

    data = shared_data_dir()
    path = None if data is None else data / "videos" / "grid_bbaf2n.mpg"
    if path is None or not path.is_file():
        pytest.skip("shared video grid_bbaf2n.mpg not present")
    if not face_mesh.available():
        pytest.skip("MediaPipe face mesh not available")
    import cv2

    cap = cv2.VideoCapture(str(path))
    ok, frame = cap.read()
    cap.release()
    if not ok:
        pytest.skip(f"could not decode {path}")
    with face_mesh.FaceMeshDetector(video_mode=False, max_faces=1) as det:
        face = det.detect(frame)
    if face is None:
        pytest.skip("no face found on the GRID frame")
    return face.points.astype(np.float64)


# yaw, roll per frame (degrees): symmetric about 0, so the take's median head is frontal
_YAW = np.array([0.0, 12.0, -12.0, 6.0, -6.0, 18.0, -18.0, 0.0, 3.0, -3.0])
_ROLL = np.array([0.0, -5.0, 5.0, 10.0, -10.0, 2.0, -2.0, 8.0, -8.0, 0.0])


def _rotated_take(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    euler = np.stack([_YAW, np.zeros_like(_YAW), _ROLL], 1)
    c = points.mean(0)
    rot = hp.euler_to_rotation(euler)
    shift = np.stack([np.linspace(0, 20, 10), np.linspace(5, -5, 10), np.zeros(10)], 1)
    return np.einsum("tij,nj->tni", rot, points - c) + c + shift[:, None], euler


@pytest.mark.parametrize("source", ["cloud", "real"])
def test_take_motion_follows_head_rotation_and_frontalises(source, request):
    points = _cloud() if source == "cloud" else request.getfixturevalue("real_mesh")
    mesh, euler = _rotated_take(points)
    lm = np.zeros((10, 68, 2), np.float32)  # the take's own landmarks are not used
    motion = takes.take_motion(_stand_in(lm, mesh))
    assert motion.landmarks.shape == (10, 68, 2) and motion.head_euler.shape == (10, 3)
    assert np.isfinite(motion.landmarks).all()
    np.testing.assert_allclose(motion.head_euler[:, 0], _YAW, atol=3.0)
    np.testing.assert_allclose(motion.head_euler[:, 1], 0.0, atol=3.0)
    np.testing.assert_allclose(motion.head_euler[:, 2], _ROLL, atol=3.0)
    # relative to frame 0 the rotations are the applied ones, to numerical precision
    est = hp.euler_to_rotation(motion.head_euler.astype(np.float64))
    rel = est @ np.swapaxes(est[:1], 1, 2)
    assert hp.rotation_angle(rel, hp.euler_to_rotation(euler)).max() < 0.1
    # frontalised: the same face on every frame, whatever the head did
    spread = np.abs(motion.landmarks - motion.landmarks[:1]).max()
    assert spread < 0.05  # px, on a face 100+ px wide
    face_size = np.ptp(motion.landmarks[0], axis=0).max()
    assert face_size > 50
    if source == "real":
        assert motion.gaze is not None and len(motion.gaze) == 8
        for values in motion.gaze.values():
            assert values.shape == (10,)
            np.testing.assert_allclose(values, 0.0, atol=1e-3)  # eyes fixed in the head


def test_take_motion_frame_without_face(real_mesh):
    mesh, _ = _rotated_take(real_mesh)
    mesh[5] = np.nan
    motion = takes.take_motion(_stand_in(np.zeros((10, 68, 2)), mesh))
    assert np.isnan(motion.landmarks[5]).all() and np.isnan(motion.head_euler[5]).all()
    assert np.isfinite(np.delete(motion.landmarks, 5, 0)).all()


# ----------------------------------------------------------------- fit offsets


def test_fit_offsets_per_half_from_each_half_rest_frame():
    from fpc.core.solve.landmark_motion import FIT_POINTS

    lm, expected = _expressive_take()
    off = takes.fit_offsets(takes.TakeMotion(lm))
    assert off["upper"].shape == (10, 2 * len(FIT_POINTS["upper"]))
    assert off["lower"].shape == (10, 2 * len(FIT_POINTS["lower"]))
    np.testing.assert_allclose(off["lower"][expected["lower"]], 0.0, atol=1e-6)
    np.testing.assert_allclose(off["upper"][expected["upper"]], 0.0, atol=1e-6)
    # an open jaw moves the lower lip down (+y) from the closed rest, in inter-ocular units:
    # frame 0 opens by 10 px on a face whose outer eye corners are 120 * (45 - 36) apart
    # (weighed across and along the lip line: the middle of the lower lip, 57, whose
    # neighbours 56 and 58 lie level, counts its drop whole)
    iod = float(np.linalg.norm(lm[2, 45] - lm[2, 36]))
    lower = off["lower"][0].reshape(-1, 2)
    lip = [FIT_POINTS["lower"].index(i) for i in _LOWER_LIP]
    np.testing.assert_allclose(lm[2, 56, 1], lm[2, 58, 1])
    np.testing.assert_allclose(lower[FIT_POINTS["lower"].index(57)], [0.0, 10.0 / iod], atol=1e-6)
    # a point on a slope (55, between 54 and 56): with the unit tangent t and normal
    # n = (-t_y, t_x), a drop d = (0, D) weighed by n n^T + 0.5 t t^T is
    # D (-0.5 t_x t_y, t_x^2 + 0.5 t_y^2)
    t = (lm[2, 56] - lm[2, 54]) / np.linalg.norm(lm[2, 56] - lm[2, 54])
    want = 10.0 / iod * np.array([-0.5 * t[0] * t[1], t[0] ** 2 + 0.5 * t[1] ** 2])
    assert abs(t[1]) > 0.1  # the template's lip does slope there
    np.testing.assert_allclose(lower[FIT_POINTS["lower"].index(55)], want, rtol=1e-4)
    np.testing.assert_allclose(np.delete(lower, lip, 0), 0.0, atol=1e-6)
    # a given rest frame is used for both halves
    off = takes.fit_offsets(takes.TakeMotion(lm), rest_frame=5)
    np.testing.assert_allclose(off["upper"][5], 0.0, atol=1e-6)
    np.testing.assert_allclose(off["lower"][5], 0.0, atol=1e-6)
    # a rest face whose outer eye corners coincide is refused with the fix
    lm[5, 45] = lm[5, 36]
    with pytest.raises(PipelineError, match="outer eye corners coincide.*--rest-frame"):
        takes.fit_offsets(takes.TakeMotion(lm), rest_frame=5)


def test_fit_offsets_read_a_face_mesh_upper_half_as_frontal():
    """A calibration with a head reference (a face-mesh take) reads the upper half without
    the per-frame similarity; a landmark file's (no reference) keeps it."""
    from fpc.core.solve.landmark_motion import motion_offsets

    lm, _ = _expressive_take()
    lm[3, [36, 39, 42, 45], 1] += 2.0  # a squint drags the eye corners
    file_cal = calibration.face_calibration(lm)
    mesh_cal = calibration.face_calibration(lm)
    mesh_cal.reference = np.zeros((478, 3))
    rest = file_cal.rest_landmarks["upper"]
    for cal, frontal in ((file_cal, False), (mesh_cal, True)):
        off = calibration.fit_offsets(lm, cal)
        want = motion_offsets(lm, rest, frontal)["upper"]
        np.testing.assert_allclose(off["upper"], want, atol=1e-6)
    assert not np.allclose(
        calibration.fit_offsets(lm, file_cal)["upper"][3],
        calibration.fit_offsets(lm, mesh_cal)["upper"][3],
    )


def test_a_damaged_landmarks_npy_is_a_clean_refusal(tmp_path):
    path = tmp_path / "lm.npy"
    np.save(path, np.zeros((3, 68, 2), np.float32))
    assert LandmarkTake(path, 25.0).frame_count == 3
    path.write_bytes(path.read_bytes()[:40])
    with pytest.raises(FormatError, match=r"lm.npy: not a readable numpy landmarks file"):
        LandmarkTake(path, 25.0)
    np.save(path, np.full((3, 68, 2), np.inf, np.float32))
    with pytest.raises(FormatError, match="lm.npy: landmarks hold infinite values"):
        LandmarkTake(path, 25.0)
    np.save(path, np.array(["a", "b"]))
    with pytest.raises(FormatError, match="not one numeric array"):
        LandmarkTake(path, 25.0)


def test_frames_are_read_a_block_at_a_time_as_if_whole(monkeypatch, tmp_path):
    """read_frames reads a block of frames at a time (the float64 frontalised mesh is
    11.5 kB a frame): blocks of 3 over 10 frames, in memory or from an npz member, give
    what one pass over the whole take gives, and so does the reference."""
    from fpc.core.common import fileio, frame_arrays
    from fpc.core.solve import gaze
    from fpc.core.take.face_mesh import to_ibug68

    mesh, _ = _rotated_take(_cloud(1))
    mesh[4] = np.nan  # a frame without a face, inside a block
    mesh = mesh.astype(np.float32)
    reference = hp.take_reference(mesh)
    whole = hp.estimate_head_pose(mesh, reference=reference)
    front = hp.frontalise(mesh, whole)
    monkeypatch.setattr(frame_arrays, "BLOCK_FRAMES", 3)
    fileio.save_npz(tmp_path / "m.npz", {"mesh": mesh}, "test", 1)
    stored = fileio.load_npz(tmp_path / "m.npz", "test", 1, lazy=("mesh",))["mesh"]
    assert isinstance(stored, frame_arrays.NpzFrames)
    for source in (mesh, stored):
        np.testing.assert_array_equal(hp.take_reference(source), reference)
        readings = calibration.read_frames(source, reference)
        np.testing.assert_array_equal(readings.landmarks, to_ibug68(front))
        np.testing.assert_array_equal(readings.iris, gaze.iris_offsets(front, whole.reference))
        np.testing.assert_array_equal(readings.openness, gaze.eye_openness(front))
        np.testing.assert_array_equal(readings.head_euler, whole.euler.astype(np.float32))
        assert np.isnan(readings.landmarks[4]).all() and np.isfinite(readings.landmarks[5]).all()


def test_codes_fit_offsets_and_calibration_do_not_depend_on_the_block_size(monkeypatch):
    """A long take's features, fit offsets and calibration crop are computed a block of
    frames at a time: blocks of 3 over 10 frames give what one block gives."""
    lm, _ = _expressive_take()
    lm = lm + np.random.default_rng(3).normal(0, 0.3, lm.shape).astype(np.float32)

    def encode(feats, half):  # any function of each frame's features alone
        return np.concatenate([kp.reshape(len(kp), -1) for kp, _ in feats.values()], 1)

    whole_cal = calibration.face_calibration(lm)
    whole_codes = calibration.face_codes(lm, whole_cal, encode, block=len(lm))
    whole_offsets = calibration.fit_offsets(lm, whole_cal)
    monkeypatch.setattr(calibration, "BLOCK_FRAMES", 3)
    cal = calibration.face_calibration(lm)
    np.testing.assert_array_equal(cal.crop_box, whole_cal.crop_box)
    codes = calibration.face_codes(lm, cal, encode)
    offsets = calibration.fit_offsets(lm, cal)
    feats = calibration.face_features(lm, cal)
    for half in ("upper", "lower"):
        np.testing.assert_array_equal(codes[half], whole_codes[half])
        np.testing.assert_array_equal(codes[half], encode(feats[half], half))
        np.testing.assert_array_equal(offsets[half], whole_offsets[half])
        assert offsets[half].shape[0] == len(lm)


def test_keypoint_codes_and_offsets_of_a_landmark_model_take(monkeypatch):
    """A landmark-model take: codes and the fit's keypoint offsets (relative to the rest
    frame, over the keypoints' spread) on every frame, the frame without a face
    interpolated from its neighbours."""
    eye = np.array([[[1.0, 0.0], [-1.0, 0.0]]] * 3)  # spread 1 on every frame
    mouth = np.array([[[0.0, 1.0], [0.0, -1.0]]] * 3)
    eye[1, 0, 0] += 0.3  # frame 1 raises the brow; frame 3 opens the mouth
    mouth[2, 1, 1] -= 0.6

    def jac(kp):
        return np.tile(np.eye(2, dtype=np.float32), (*kp.shape[:2], 1, 1))

    raw = {"left_eye": (eye, jac(eye)), "mouth": (mouth, jac(mouth))}
    faces = np.array([0, 1, 3])  # take frame 2 has no face
    monkeypatch.setattr(takes, "load_motion_model", lambda path: "model")
    monkeypatch.setattr(takes, "take_motion_features", lambda take, model, shifted: (faces, raw))
    regions = {"upper": ["left_eye"], "lower": ["mouth"]}

    def encode(feats, half):  # the first coordinate of the half's region, as a code
        return feats[regions[half][0]][0][:, :1, 0] * 10.0

    bundle = SimpleNamespace(
        config=SimpleNamespace(motion_model="m.pt", regions=regions), encode=encode
    )
    take = SimpleNamespace(frame_count=4)
    codes, filled, offsets = takes.take_keypoint_codes(take, bundle, rest_frame=0)
    assert filled == 1
    np.testing.assert_allclose(codes["upper"][:, 0], [0.0, 3.0, 1.5, 0.0], atol=1e-6)
    # The unit: the median over the face frames of their RMS distance from the centroid.
    spread = float(np.median([_rms(eye[i], mouth[i]) for i in range(3)]))
    up = offsets["upper"] * spread
    np.testing.assert_allclose(up[:, 0], [0.0, 0.3, 0.15, 0.0], atol=1e-6)
    low = offsets["lower"] * spread
    np.testing.assert_allclose(low[:, 3], [0.0, 0.0, -0.3, -0.6], atol=1e-6)
    assert offsets["upper"].shape == (4, 4) and offsets["lower"].dtype == np.float32


def _rms(*parts: np.ndarray) -> float:
    p = np.concatenate(parts)
    return float(np.sqrt(((p - p.mean(0)) ** 2).sum(1).mean()))


def test_a_landmarks_take_with_a_landmark_model_encoder_names_the_fix(tmp_path):
    path = tmp_path / "perf.npy"
    np.save(path, np.stack([_face()] * 3).astype(np.float32))
    bundle = SimpleNamespace(config=SimpleNamespace(motion_model="m.pt", regions={}))
    with pytest.raises(PipelineError, match="needs an encoder trained on exact landmarks"):
        takes.take_keypoint_codes(LandmarkTake(path, 25.0), bundle)
