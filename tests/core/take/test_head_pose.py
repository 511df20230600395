"""Unit tests of head_pose.py on synthetic 478-point clouds (no renders, no videos)."""

from __future__ import annotations

import numpy as np
import pytest

from fpc.core.take import head_pose as hp


def face_cloud(seed: int = 0) -> np.ndarray:
    """A face-like (478, 3) cloud in pixels: x right, y down, z away from the camera.

    Random points on a half ellipsoid facing the camera (-z), with the landmarks that
    level_reference uses placed where they sit on a real face, so that the cloud is
    frontal and upright by construction.
    """
    rng = np.random.default_rng(seed)
    theta = rng.uniform(-1.2, 1.2, hp.N_POINTS)
    phi = rng.uniform(-1.0, 1.0, hp.N_POINTS)
    pts = np.stack(
        [80 * np.sin(theta) * np.cos(phi), 100 * np.sin(phi), -60 * np.cos(theta) * np.cos(phi)],
        axis=1,
    )
    named = {
        33: (-45, -10, -20), 133: (-15, -10, -25), 263: (45, -10, -20), 362: (15, -10, -25),
        151: (0, -55, -44), 9: (0, -30, -46), 2: (0, 30, -45),
    }  # fmt: skip
    for i, xyz in named.items():
        pts[i] = xyz
    return pts + np.array([160.0, 150.0, 0.0])


def transform(points: np.ndarray, euler: np.ndarray, scale: float, shift: np.ndarray) -> np.ndarray:
    r = hp.euler_to_rotation(euler)
    c = points.mean(axis=0)
    return scale * (points - c) @ r.T + c + shift


def take(n: int = 12, seed: int = 1, noise: float = 0.0):
    rng = np.random.default_rng(seed)
    ref = face_cloud()
    euler = rng.uniform([-30, -20, -15], [30, 20, 15], size=(n, 3))
    euler[0] = 0.0
    scales = rng.uniform(0.8, 1.25, n)
    shifts = rng.uniform(-20, 20, (n, 3))
    pts = np.stack([transform(ref, e, s, t) for e, s, t in zip(euler, scales, shifts, strict=True)])
    pts += rng.normal(0.0, noise, pts.shape)
    return ref, pts, euler, scales


def test_euler_round_trip() -> None:
    e = np.random.default_rng(3).uniform([-80, -80, -80], [80, 80, 80], size=(50, 3))
    np.testing.assert_allclose(hp.rotation_to_euler(hp.euler_to_rotation(e)), e, atol=1e-9)
    r = hp.euler_to_rotation(e)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-12)


def test_euler_sign_conventions() -> None:
    nose = np.array([0.0, 0.0, -1.0])  # the face looks at the camera (-z)
    top = np.array([0.0, -1.0, 0.0])  # the top of the head is image up (-y)
    # Yaw +: the subject turns to their left, the nose goes to image right (+x).
    assert (hp.euler_to_rotation([20, 0, 0]) @ nose)[0] > 0.3
    # Pitch +: nods down, the nose goes down in the image (+y).
    assert (hp.euler_to_rotation([0, 20, 0]) @ nose)[1] > 0.3
    # Roll +: tilts towards the subject's right shoulder, the head top goes image left.
    tilted = hp.euler_to_rotation([0, 0, 20]) @ top
    assert tilted[0] < -0.3
    # ... which on screen is counter-clockwise, like cv2.getRotationMatrix2D(+angle).
    a = np.radians(20)
    cv2_like = np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])  # y down
    np.testing.assert_allclose(tilted[:2], cv2_like @ top[:2], atol=1e-12)


def test_pose_signs_from_points() -> None:
    ref = face_cloud()
    nose_tip = np.array([0.0, 0.0, -70.0])  # in front of the face, towards the camera
    for axis, moves in ((0, (0, +1)), (1, (1, +1))):  # yaw: nose to +x; pitch: nose to +y
        e = np.zeros(3)
        e[axis] = 12.0
        pts = transform(ref, e, 1.0, np.zeros(3))
        pose = hp.estimate_head_pose(pts[None], ref, depth_scale=1.0)
        assert pose.euler[0, axis] == pytest.approx(12.0, abs=1e-6)
        tip = hp.apply_pose(ref.mean(axis=0) + nose_tip[None], pose)[0, 0]
        coord, sign = moves
        assert sign * (tip[coord] - ref.mean(axis=0)[coord]) > 5.0
    # Roll +: the forehead point moves towards image left (-x).
    pts = transform(ref, np.array([0.0, 0.0, 12.0]), 1.0, np.zeros(3))
    pose = hp.estimate_head_pose(pts[None], ref, depth_scale=1.0)
    assert pose.euler[0, 2] == pytest.approx(12.0, abs=1e-6)
    assert pts[151, 0] < ref[151, 0] - 5.0


def test_recovers_rotations_noise_free() -> None:
    ref, pts, euler, scales = take()
    pose = hp.estimate_head_pose(pts, reference=ref, depth_scale=1.0)
    np.testing.assert_allclose(pose.euler, euler, atol=1e-3)
    np.testing.assert_allclose(pose.scale, scales, rtol=1e-9)
    assert np.all(pose.valid)
    assert np.max(pose.residual) < 1e-6


def test_recovers_rotations_with_half_pixel_noise() -> None:
    ref, pts, euler, _ = take(n=40, noise=0.5)
    pose = hp.estimate_head_pose(pts, reference=ref, depth_scale=1.0)
    err = np.abs(pose.euler - euler)
    assert err.mean() < 0.5
    assert err.max() < 1.5
    geo = hp.rotation_angle(pose.rotation, hp.euler_to_rotation(euler))
    assert geo.max() < 1.5


def test_robust_to_moved_non_anchor_and_one_anchor() -> None:
    ref, pts, euler, _ = take()
    moved = pts.copy()
    mouth = np.setdiff1d(np.arange(hp.N_POINTS), hp.STABLE_INDICES)[:60]
    moved[:, mouth] += np.random.default_rng(5).normal(0, 15, (len(pts), len(mouth), 3))
    moved[:, hp.STABLE_INDICES[0]] += 25.0  # one anchor badly off (an expression)
    pose = hp.estimate_head_pose(moved, reference=ref, depth_scale=1.0)
    assert np.abs(pose.euler - euler).max() < 0.5


def test_default_reference_is_take_median_orientation() -> None:
    ref, pts, euler, _ = take(n=31, seed=7)
    pose = hp.estimate_head_pose(pts, depth_scale=1.0)  # no reference: median of the take
    # Relative poses are exact up to one constant rotation (the reference's orientation).
    rel = np.einsum("bji,bjk->bik", hp.euler_to_rotation(euler), pose.rotation)
    np.testing.assert_allclose(rel, np.broadcast_to(rel[0], rel.shape), atol=1e-6)
    # That orientation is the take's median, not the first frame's.
    assert np.abs(np.median(pose.euler, axis=0)).max() < 3.0


def test_absolute_levels_reference() -> None:
    ref, pts, euler, _ = take()
    tilted_ref = transform(ref, np.array([10.0, -7.0, 5.0]), 1.0, np.zeros(3))
    pose = hp.estimate_head_pose(pts, reference=tilted_ref, absolute=True, depth_scale=1.0)
    # face_cloud is upright and frontal, so the levelled angles are the true ones.
    np.testing.assert_allclose(pose.euler, euler, atol=1e-3)
    assert pose.absolute
    relative = hp.estimate_head_pose(pts, reference=tilted_ref, depth_scale=1.0)
    assert np.abs(relative.euler - euler).max() > 4.0


def test_level_reference_axes() -> None:
    lv = hp.level_reference(transform(face_cloud(), np.array([25.0, 15, -10]), 1.3, np.ones(3)))
    across = lv[263] - lv[33]
    assert abs(across[1]) < 1e-9 and abs(across[2]) < 1e-9 and across[0] > 0
    down = lv[2] - lv[[151, 9]].mean(axis=0)
    assert abs(down[2]) < 1e-9 and down[1] > 0


def test_frontalise_inverts_known_transform() -> None:
    ref, pts, _, _ = take()
    for depth in (1.0, 0.8):
        pose = hp.estimate_head_pose(pts, reference=ref, depth_scale=depth)
        np.testing.assert_allclose(hp.apply_pose(hp.frontalise(pts, pose), pose), pts, atol=1e-8)
    pose = hp.estimate_head_pose(pts, reference=ref, depth_scale=1.0)
    front = hp.frontalise(pts, pose)
    np.testing.assert_allclose(front, np.broadcast_to(ref, front.shape), atol=1e-8)
    assert hp.landmarks_2d(front).shape == (len(pts), hp.N_POINTS, 2)


def test_never_a_reflection() -> None:
    ref = face_cloud()
    mirrored = ref * np.array([-1.0, 1.0, 1.0])  # a mirror image: best fit is a reflection
    pose = hp.estimate_head_pose(np.stack([mirrored, ref]), reference=ref, depth_scale=1.0)
    np.testing.assert_allclose(np.linalg.det(pose.rotation), 1.0, atol=1e-9)
    rng = np.random.default_rng(2)
    src, dst = rng.normal(size=(2, 20, 6, 3))
    r, _, s = hp.similarity_transform(src, dst)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, atol=1e-9)
    assert np.all(np.isfinite(s))


def test_missing_frames_give_nan() -> None:
    ref, pts, euler, _ = take()
    pts[3] = np.nan
    pose = hp.estimate_head_pose(pts, reference=ref, depth_scale=1.0)
    assert not pose.valid[3] and np.isnan(pose.euler[3]).all()
    np.testing.assert_allclose(pose.euler[pose.valid], euler[pose.valid], atol=1e-3)
    assert np.isnan(hp.frontalise(pts, pose)[3]).all()


def test_typed_errors() -> None:
    ref, pts, _, _ = take()
    with pytest.raises(hp.HeadPoseError, match="points must be"):
        hp.estimate_head_pose(pts[0])
    with pytest.raises(hp.HeadPoseError, match="no frame"):
        hp.estimate_head_pose(np.full_like(pts, np.nan))
    with pytest.raises(hp.HeadPoseError, match="anchor"):
        hp.estimate_head_pose(pts, anchors=(1, 2, 3))
    with pytest.raises(hp.HeadPoseError, match="reference must have shape"):
        hp.estimate_head_pose(pts, reference=ref[:100])
    with pytest.raises(hp.HeadPoseError, match="depth_scale"):
        hp.estimate_head_pose(pts, depth_scale=0.0)
    pose = hp.estimate_head_pose(pts, reference=ref)
    with pytest.raises(hp.HeadPoseError, match="frames"):
        hp.frontalise(pts[:3], pose)
    assert issubclass(hp.HeadPoseError, ValueError)


def test_stable_indices_are_sane() -> None:
    idx = np.array(hp.STABLE_INDICES)
    assert len(np.unique(idx)) == len(idx) and idx.max() < hp.N_MESH_POINTS
    lips_lids = {0, 13, 14, 17, 61, 291, 159, 145, 386, 374, 152}
    assert not lips_lids & set(hp.STABLE_INDICES)


def test_a_long_take_is_measured_on_a_spread_sample_and_frontalised_in_chunks(
    monkeypatch,
) -> None:
    """Past MAX_REFERENCE_FRAMES faces the median face comes from that many frames spread
    over the take (the pose barely moves), and frontalising holds only a chunk of float64
    temporaries beside its output, however long the take."""
    import tracemalloc

    _ref, pts, _euler, _ = take(n=1500, noise=0.3)
    pts = pts.astype(np.float32)  # as a take stores its mesh
    sampled = hp.estimate_head_pose(pts)
    monkeypatch.setattr(hp, "MAX_REFERENCE_FRAMES", 10**9)
    every = hp.estimate_head_pose(pts)
    # The take's median orientation (the zero) moves by a fraction of a degree on these
    # uniformly spread poses; how the head moves from frame to frame does not.
    shift = sampled.euler - every.euler
    assert np.abs(shift).max() < 1.0 and shift.std(axis=0).max() < 0.1  # degrees
    monkeypatch.setattr(hp, "CHUNK_FRAMES", 100)
    tracemalloc.start()
    front = hp.frontalise(pts, every)
    _current, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    chunk = 100 * hp.N_POINTS * 3 * 8
    assert peak < front.nbytes + 6 * chunk  # the output and a few chunks, not copies of it
    monkeypatch.setattr(hp, "CHUNK_FRAMES", 10**9)
    np.testing.assert_array_equal(front, hp.frontalise(pts, every))  # the same numbers
