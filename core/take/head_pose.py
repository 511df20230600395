"""Rigid head pose of a take from MediaPipe Face Mesh points, and frontalisation.

Points are MediaPipe Face Mesh landmarks, ``(T, 478, 3)`` float, in source pixels:
x right, y down, z away from the camera in the same pixel scale (MediaPipe's
normalised z times the image width). The axes form a right-handed camera frame. Frames
whose anchor points are not all finite (no face found) get NaN poses.

Model, per frame ``t`` (a 3-D similarity fitted on the rigid :data:`STABLE_INDICES`)::

    points[t] ~= scale[t] * rotation[t] @ (reference - centre) + translation[t]

``centre`` is the centroid of the reference's anchor points, so ``translation[t]`` is
where that centroid is in frame ``t`` (pixels) and ``scale[t]`` is the face size
relative to the reference. The rotation is never a reflection. With
``depth_scale`` k != 1 the model holds for points whose z is multiplied by k (MediaPipe's
z is a learnt guess, see :func:`estimate_head_pose`).

Euler angles, in degrees, ``R = R_yaw @ R_pitch @ R_roll`` with all three axes fixed in
the camera frame (for the absolute pose) or in the reference frame (relative pose):

- ``yaw``: about the up axis (-y). Positive: the subject turns to their own left, the
  nose moves towards image right in a frontal view.
- ``pitch``: about the x axis (+x). Positive: the subject nods down, the nose moves
  down in the image.
- ``roll``: about the axis towards the camera (-z). Positive: the head tilts towards
  the subject's right shoulder, the top of the head moves towards image left; on screen
  this is a counter-clockwise turn, the sign of ``cv2.getRotationMatrix2D``'s angle.

Yaw and pitch are the longitude and latitude of the nose direction ``R @ (0, 0, -1)``;
roll is the twist about it.

Long because the Euler conventions, the robust fit and the references are documented and
checked in one place; each function is short.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..common.frame_arrays import as_frames

N_POINTS = 478
N_MESH_POINTS = 468  # the face mesh; 468-477 are the refined irises

# Rigid anchors: points on bone or cartilage that expressions hardly move (NOTES.md has
# the measurements behind the choice):
# - nose bridge and the sides of the nasal bones/cartilage: the most rigid points on
#   real emotional speech (90th-percentile motion about 1% of the eye distance after
#   alignment) and the most consistent under known rotations on renders;
# - the eye corners and the canthus points next to them: wide left-right leverage for
#   yaw and roll, barely moved by blinks or squints (unlike the lid middles);
# - the mid forehead and between the brows: vertical leverage for pitch;
# - the cheekbones: lateral leverage and depth.
# Left out: lips, chin and jaw line (mouth and jaw motion: 9-13% of the eye distance
# on real speech), lids and brows (blinks, raises), nostril wings and subnasale
# (noseSneer, upper lip), the cheeks below the cheekbone (smile, cheekPuff), the upper
# forehead and hairline (MediaPipe's depth there is poor: more error on renders of
# known pose) and the face-oval contour (a silhouette that slides when the head turns).
NOSE_BRIDGE_INDICES: tuple[int, ...] = (168, 6, 197, 195, 5, 4)
NOSE_SIDE_INDICES: tuple[int, ...] = (
    122, 351, 196, 419, 3, 248, 174, 399, 236, 456, 188, 412, 114, 343, 217, 437, 198, 420,
)  # fmt: skip
EYE_CORNER_INDICES: tuple[int, ...] = (33, 133, 263, 362)
CANTHUS_INDICES: tuple[int, ...] = (130, 359, 243, 463, 244, 464, 226, 446, 112, 341)
FOREHEAD_INDICES: tuple[int, ...] = (151, 9, 108, 337)
CHEEKBONE_INDICES: tuple[int, ...] = (116, 345, 143, 372, 123, 352)
STABLE_INDICES: tuple[int, ...] = (
    NOSE_BRIDGE_INDICES
    + NOSE_SIDE_INDICES
    + EYE_CORNER_INDICES
    + CANTHUS_INDICES
    + FOREHEAD_INDICES
    + CHEEKBONE_INDICES
)

# Landmarks used to level a reference (:func:`level_reference`).
RIGHT_EYE_OUTER, RIGHT_EYE_INNER = 33, 133  # the subject's right eye (image left)
LEFT_EYE_OUTER, LEFT_EYE_INNER = 263, 362  # the subject's left eye (image right)
LEVEL_TOP_INDICES: tuple[int, ...] = (151, 9)  # mid forehead, between the brows
LEVEL_BOTTOM_INDICES: tuple[int, ...] = (2,)  # subnasale, under the nose

# z factor for head *angles* from MediaPipe points (NOTES.md): on renders of known head
# pose, yaw read 10% (realistic ICT head) to 25% (stylised sample head) too large with
# MediaPipe's z as it is, and 0.8 removed the over-reading on the realistic head. It is
# not the default: frontalising with MediaPipe's own z (1.0) keeps its geometry
# self-consistent, and expression distances and iris offsets came out better that way.
ANGLE_DEPTH_SCALE = 0.8

# Memory for long takes: the median face is taken over at most this many frames spread
# over the take, and frames are frontalised this many at a time, so the float64
# temporaries do not grow with the take (the output does: one (478, 3) array a frame).
MAX_REFERENCE_FRAMES = 600
CHUNK_FRAMES = 512
_ROBUST_ITERATIONS = 4
_CAUCHY_C = 2.5  # residual (in robust sigmas) at which an anchor's weight halves


class HeadPoseError(ValueError):
    """Points, reference or anchors unusable for a head-pose fit."""


@dataclass(frozen=True)
class HeadPose:
    """Per-frame head pose of a take (see the module docstring for the model).

    Attributes:
        rotation: ``(T, 3, 3)`` rotation matrices (det +1), reference to frame.
        euler: ``(T, 3)`` degrees, (yaw, pitch, roll) of ``rotation``.
        translation: ``(T, 3)`` pixels, the reference anchor centroid in each frame.
        scale: ``(T,)`` face size relative to the reference.
        reference: ``(478, 3)`` the reference shape, pixels.
        centre: ``(3,)`` pixels, the centroid of the reference's anchor points.
        anchors: indices the similarity was fitted on.
        residual: ``(T,)`` pixels, RMS anchor residual of each frame's fit.
        absolute: True when the reference was levelled, so the angles are relative to
            the camera rather than to the reference's own orientation.
        valid: ``(T,)`` bool, frames with a pose (others are NaN).
        depth_scale: factor applied to z (of points and reference) before fitting; the
            rotation lives in that rescaled space, ``reference`` and ``centre`` are
            given back in the input's scale.
    """

    rotation: np.ndarray
    euler: np.ndarray
    translation: np.ndarray
    scale: np.ndarray
    reference: np.ndarray
    centre: np.ndarray
    anchors: tuple[int, ...]
    residual: np.ndarray
    absolute: bool
    valid: np.ndarray
    depth_scale: float = 1.0

    def __len__(self) -> int:
        return len(self.scale)


# ---------------------------------------------------------------------------------------
# Euler angles


def _axis_rotations(angles_rad: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    a = np.asarray(angles_rad, dtype=np.float64)
    shape = a.shape[:-1]
    yaw, pitch, roll = a[..., 0], a[..., 1], a[..., 2]
    ry = np.zeros((*shape, 3, 3))
    rx = np.zeros((*shape, 3, 3))
    rz = np.zeros((*shape, 3, 3))
    # yaw about -y: standard Ry(-yaw).
    cy, sy = np.cos(yaw), np.sin(yaw)
    ry[..., 0, 0], ry[..., 0, 2], ry[..., 1, 1] = cy, -sy, 1.0
    ry[..., 2, 0], ry[..., 2, 2] = sy, cy
    # pitch about +x: standard Rx(pitch).
    cp, sp = np.cos(pitch), np.sin(pitch)
    rx[..., 0, 0], rx[..., 1, 1], rx[..., 1, 2] = 1.0, cp, -sp
    rx[..., 2, 1], rx[..., 2, 2] = sp, cp
    # roll about -z: standard Rz(-roll).
    cr, sr = np.cos(roll), np.sin(roll)
    rz[..., 0, 0], rz[..., 0, 1], rz[..., 1, 0] = cr, sr, -sr
    rz[..., 1, 1], rz[..., 2, 2] = cr, 1.0
    return ry, rx, rz


def euler_to_rotation(euler_deg: np.ndarray | Sequence[float]) -> np.ndarray:
    """``(..., 3)`` degrees (yaw, pitch, roll) -> ``(..., 3, 3)`` rotation matrices."""
    e = np.asarray(euler_deg, dtype=np.float64)
    if e.shape[-1:] != (3,):
        raise HeadPoseError(f"Euler angles need a last axis of 3, got shape {e.shape}")
    ry, rx, rz = _axis_rotations(np.radians(e))
    return ry @ rx @ rz


def rotation_to_euler(rotation: np.ndarray) -> np.ndarray:
    """``(..., 3, 3)`` rotation matrices -> ``(..., 3)`` degrees (yaw, pitch, roll).

    Pitch is in [-90, 90], yaw and roll in (-180, 180]; NaN matrices give NaN angles.
    """
    r = np.asarray(rotation, dtype=np.float64)
    if r.shape[-2:] != (3, 3):
        raise HeadPoseError(f"rotations need trailing shape (3, 3), got {r.shape}")
    pitch = np.arcsin(np.clip(-r[..., 1, 2], -1.0, 1.0))
    yaw = -np.arctan2(r[..., 0, 2], r[..., 2, 2])
    roll = -np.arctan2(r[..., 1, 0], r[..., 1, 1])
    return np.degrees(np.stack([yaw, pitch, roll], axis=-1))


def rotation_angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Geodesic angle in degrees between rotations ``a`` and ``b`` (``(..., 3, 3)``)."""
    rel = np.swapaxes(np.asarray(a, dtype=np.float64), -1, -2) @ np.asarray(b, dtype=np.float64)
    cos = (np.trace(rel, axis1=-2, axis2=-1) - 1.0) / 2.0
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


# ---------------------------------------------------------------------------------------
# similarity fits


def similarity_transform(
    src: np.ndarray, dst: np.ndarray, weights: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Weighted least-squares similarity ``dst ~= s * R @ src + t`` (Umeyama, no reflection).

    Args:
        src, dst: ``(..., N, 3)`` corresponding points (any leading batch shape).
        weights: ``(..., N)`` non-negative weights, default all 1.
    Returns:
        ``R (..., 3, 3)`` with det +1, ``t (..., 3)``, ``s (...)``.
    """
    src = np.asarray(src, dtype=np.float64)
    dst = np.asarray(dst, dtype=np.float64)
    if src.shape != dst.shape or src.shape[-1:] != (3,) or src.ndim < 2:
        raise HeadPoseError(
            f"src and dst must both be (..., N, 3), got {src.shape} and {dst.shape}"
        )
    if src.shape[-2] < 3:
        raise HeadPoseError(f"a similarity needs at least 3 points, got {src.shape[-2]}")
    if weights is None:
        w = np.ones(src.shape[:-1])
    else:
        w = np.broadcast_to(np.asarray(weights, dtype=np.float64), src.shape[:-1])
    total = w.sum(axis=-1, keepdims=True)
    if np.any(total <= 0):
        raise HeadPoseError("similarity weights sum to zero")
    w = w / total
    mu_s = np.einsum("...n,...nc->...c", w, src)
    mu_d = np.einsum("...n,...nc->...c", w, dst)
    cs = src - mu_s[..., None, :]
    cd = dst - mu_d[..., None, :]
    cov = np.einsum("...n,...ni,...nj->...ij", w, cd, cs)
    u, sig, vt = np.linalg.svd(cov)
    d = np.ones(sig.shape)
    d[..., 2] = np.sign(np.linalg.det(u) * np.linalg.det(vt))
    d[..., 2] = np.where(d[..., 2] == 0, 1.0, d[..., 2])
    rot = u @ (d[..., :, None] * vt)
    var_s = np.einsum("...n,...nc->...", w, cs * cs)
    scale = (sig * d).sum(axis=-1) / np.maximum(var_s, 1e-300)
    t = mu_d - scale[..., None] * np.einsum("...ij,...j->...i", rot, mu_s)
    return rot, t, scale


def _robust_similarity(
    src: np.ndarray, dst: np.ndarray, iterations: int = _ROBUST_ITERATIONS
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Batched similarity with Cauchy re-weighting of anchors that an expression moved.

    ``src`` ``(N, 3)``, ``dst`` ``(B, N, 3)``. Returns R, t, s and the RMS residual (B,).
    """
    src_b = np.broadcast_to(src, dst.shape)
    w = np.ones(dst.shape[:-1])
    size = np.sqrt(((src - src.mean(axis=0)) ** 2).sum(axis=-1).mean())
    floor = 1e-4 * max(float(size), 1e-12)
    for it in range(iterations + 1):
        rot, t, s = similarity_transform(src_b, dst, w)
        fit = s[:, None, None] * np.einsum("bij,nj->bni", rot, src) + t[:, None, :]
        res = np.linalg.norm(dst - fit, axis=-1)
        if it == iterations:
            break
        sigma = np.maximum(1.4826 * np.median(res, axis=-1, keepdims=True), floor)
        w = 1.0 / (1.0 + (res / (_CAUCHY_C * sigma)) ** 2)
    rms = np.sqrt((res**2).mean(axis=-1))
    return rot, t, s, rms


# ---------------------------------------------------------------------------------------
# references


def _check_shape(shape: tuple[int, ...]) -> None:
    if len(shape) == 2:
        raise HeadPoseError(f"points must be (T, {N_POINTS}, 3); for one frame pass points[None]")
    if len(shape) != 3 or shape[2] != 3 or shape[1] < N_MESH_POINTS:
        raise HeadPoseError(f"points must be (T, {N_POINTS}, 3), got shape {shape}")


def _check_points(points: np.ndarray, dtype=np.float64) -> np.ndarray:
    """``points`` as an array of ``dtype`` (None: as given, no copy), shape checked."""
    p = np.asarray(points, dtype=dtype)
    _check_shape(p.shape)
    return p


def _check_anchors(anchors: Sequence[int], n_points: int) -> np.ndarray:
    idx = np.asarray(list(anchors), dtype=np.int64)
    if idx.ndim != 1 or len(idx) < 4:
        raise HeadPoseError(f"need at least 4 anchor indices, got {len(idx)}")
    if idx.min() < 0 or idx.max() >= n_points:
        raise HeadPoseError(
            f"anchor indices must lie in [0, {n_points}), got {idx.min()}..{idx.max()}"
        )
    if len(np.unique(idx)) != len(idx):
        raise HeadPoseError("anchor indices must be unique")
    return idx


def _median_rotation(rot: np.ndarray) -> np.ndarray:
    """Robust mean rotation: element-wise median of ``(B, 3, 3)`` projected onto SO(3)."""
    m = np.median(rot, axis=0)
    u, _, vt = np.linalg.svd(m)
    d = np.sign(np.linalg.det(u @ vt)) or 1.0
    return u @ np.diag([1.0, 1.0, d]) @ vt


def _frontalise_with(points, rot, t, s, centre) -> np.ndarray:
    local = np.einsum("bji,bnj->bni", rot, points - t[:, None, :])
    return local / s[:, None, None] + centre


def median_reference(
    points: np.ndarray, anchors: Sequence[int] = STABLE_INDICES, iterations: int = 3
) -> np.ndarray:
    """The take's median face shape ``(478, 3)`` (pixels), in the take's median head pose.

    Generalised Procrustes with medians: every valid frame is aligned rigidly (similarity
    on ``anchors``) to the current reference and the reference becomes the per-coordinate
    median of the aligned frames; it is then turned to the median of the frames'
    rotations and scaled to their median size, so a relative pose is 0 for a typical
    frame of the take. Medians keep blinks, open mouths and odd frames out of the shape.
    A take of more than :data:`MAX_REFERENCE_FRAMES` faces is measured on that many,
    spread over it.
    """
    p = _check_points(points, dtype=None)
    idx = _check_anchors(anchors, p.shape[1])
    valid = np.flatnonzero(np.isfinite(p[:, idx]).all(axis=(1, 2)))
    if not len(valid):
        raise HeadPoseError("no frame has all anchor points finite (no face found in the take)")
    if len(valid) > MAX_REFERENCE_FRAMES:  # a median needs no more, however long the take
        valid = valid[np.linspace(0, len(valid) - 1, MAX_REFERENCE_FRAMES).round().astype(int)]
    pv = np.asarray(p[valid], np.float64)
    # Start: frames centred on their anchor centroid and brought to a common size.
    cen = pv[:, idx].mean(axis=1, keepdims=True)
    size = np.sqrt(((pv[:, idx] - cen) ** 2).sum(axis=-1).mean(axis=-1))[:, None, None]
    ref = np.median((pv - cen) / size, axis=0) * np.median(size) + np.median(cen, axis=0)
    for _ in range(max(1, iterations)):
        c = ref[idx].mean(axis=0)
        rot, t, s, _ = _robust_similarity(ref[idx] - c, pv[:, idx])
        aligned = _frontalise_with(pv, rot, t, s, c)
        ref = np.nanmedian(aligned, axis=0)
    # Turn to the take's median orientation and size, about the anchor centroid.
    c = ref[idx].mean(axis=0)
    rot, t, s, _ = _robust_similarity(ref[idx] - c, pv[:, idx])
    r_med = _median_rotation(rot)
    return (ref - c) @ r_med.T * float(np.median(s)) + c


def take_reference(
    points, anchors: Sequence[int] = STABLE_INDICES, depth_scale: float = 1.0
) -> np.ndarray:
    """The reference :func:`estimate_head_pose` measures ``points (T, 478, 3)`` against when
    it is given none: :func:`median_reference` of at most :data:`MAX_REFERENCE_FRAMES`
    frames with a face, spread over the take (z times ``depth_scale`` while fitting),
    ``(478, 3)`` px. ``points``: an array or a :class:`~core.common.frame_arrays.FrameArray`
    (read in two passes, never whole)."""
    frames = as_frames(points)
    _check_shape(frames.shape)
    idx = _check_anchors(anchors, frames.shape[1])
    depth = np.array([1.0, 1.0, float(depth_scale)])
    has_face = np.zeros(len(frames), bool)
    for a, block in frames.blocks():
        has_face[a : a + len(block)] = np.isfinite(block[:, idx]).all(axis=(1, 2))
    found = np.flatnonzero(has_face)
    if len(found) > MAX_REFERENCE_FRAMES:
        found = found[np.linspace(0, len(found) - 1, MAX_REFERENCE_FRAMES).round().astype(int)]
    return median_reference(np.asarray(frames.frames(found), np.float64) * depth, idx) / depth


def level_reference(reference: np.ndarray) -> np.ndarray:
    """Turn a reference ``(478, 3)`` about its centroid so that it faces the camera.

    After levelling, the eye line (mean of the outer-corner and the inner-corner lines)
    runs along +x and the face's vertical (between-the-brows/forehead to subnasale)
    lies along +y, so the face plane is the image plane; poses against a levelled
    reference are relative to the camera. Pitch zero is therefore defined by the
    forehead-to-subnasale line being upright, a soft-tissue convention (NOTES.md).
    """
    ref = np.asarray(reference, dtype=np.float64)
    if ref.ndim != 2 or ref.shape[1] != 3 or ref.shape[0] < N_MESH_POINTS:
        raise HeadPoseError(f"reference must be ({N_POINTS}, 3), got shape {ref.shape}")
    needed = [RIGHT_EYE_OUTER, RIGHT_EYE_INNER, LEFT_EYE_OUTER, LEFT_EYE_INNER]
    needed += [*LEVEL_TOP_INDICES, *LEVEL_BOTTOM_INDICES]
    if not np.isfinite(ref[needed]).all():
        raise HeadPoseError("reference has non-finite eye-corner or midline points")
    across = (ref[LEFT_EYE_OUTER] - ref[RIGHT_EYE_OUTER]) + (
        ref[LEFT_EYE_INNER] - ref[RIGHT_EYE_INNER]
    )
    down = ref[list(LEVEL_BOTTOM_INDICES)].mean(axis=0) - ref[list(LEVEL_TOP_INDICES)].mean(axis=0)
    x = across / np.linalg.norm(across)
    y = down - x * (down @ x)
    norm_y = np.linalg.norm(y)
    if norm_y < 1e-9 * np.linalg.norm(across):
        raise HeadPoseError("reference's face vertical is parallel to its eye line")
    y /= norm_y
    z = np.cross(x, y)
    basis = np.stack([x, y, z], axis=1)  # columns: face axes in the reference's frame
    c = np.nanmean(ref, axis=0)
    return (ref - c) @ basis + c


# ---------------------------------------------------------------------------------------
# pose


def estimate_head_pose(
    points: np.ndarray,
    reference: np.ndarray | None = None,
    anchors: Sequence[int] = STABLE_INDICES,
    absolute: bool = False,
    depth_scale: float = 1.0,
) -> HeadPose:
    """Per-frame rigid head pose of ``points`` ``(T, 478, 3)`` (pixels) against a reference.

    Args:
        points: MediaPipe Face Mesh points, pixels (module docstring); frames with a
            non-finite anchor get a NaN pose.
        reference: ``(478, 3)`` neutral shape to measure against (pixels); default the
            take's :func:`median_reference`, so angles are relative to the take's typical
            head orientation.
        anchors: rigid landmark indices the similarity is fitted on (robustly, so one
            moved anchor does not tilt the head).
        absolute: level the reference first (:func:`level_reference`), so the angles
            are relative to the camera instead of to the reference's orientation.
        depth_scale: multiply z by this before fitting. 1.0 (MediaPipe's z as it is)
            for frontalisation and gaze; :data:`ANGLE_DEPTH_SCALE` when the angles
            themselves matter (e.g. to drive a head bone).
    Returns:
        A :class:`HeadPose`; ``euler`` in degrees (yaw, pitch, roll).
    """
    p = _check_points(points, dtype=None)  # only the anchors are copied below
    idx = _check_anchors(anchors, p.shape[1])
    if not (np.isfinite(depth_scale) and depth_scale > 0):
        raise HeadPoseError(f"depth_scale must be a positive number, got {depth_scale}")
    depth = np.array([1.0, 1.0, float(depth_scale)])
    anchor_points = np.asarray(p[:, idx], np.float64) * depth
    if reference is None:
        ref = take_reference(p, idx, depth_scale) * depth
    else:
        ref = np.asarray(reference, dtype=np.float64)
        if ref.shape != p.shape[1:]:
            raise HeadPoseError(f"reference must have shape {p.shape[1:]}, got {ref.shape}")
        if not np.isfinite(ref[idx]).all():
            raise HeadPoseError("reference has non-finite anchor points")
        ref = ref * depth
    if absolute:
        ref = level_reference(ref)
    centre = ref[idx].mean(axis=0)
    n = len(p)
    valid = np.isfinite(anchor_points).all(axis=(1, 2))
    rot = np.full((n, 3, 3), np.nan)
    trans = np.full((n, 3), np.nan)
    scale = np.full(n, np.nan)
    residual = np.full(n, np.nan)
    if valid.any():
        r, t, s, rms = _robust_similarity(ref[idx] - centre, anchor_points[valid])
        rot[valid], trans[valid], scale[valid], residual[valid] = r, t, s, rms
    return HeadPose(
        rotation=rot,
        euler=rotation_to_euler(rot),
        translation=trans / depth,
        scale=scale,
        reference=ref / depth,
        centre=centre / depth,
        anchors=tuple(int(i) for i in idx),
        residual=residual,
        absolute=bool(absolute),
        valid=valid,
        depth_scale=float(depth_scale),
    )


def frontalise(points: np.ndarray, pose: HeadPose) -> np.ndarray:
    """Remove the head's rotation, translation and scale: ``(T, 478, 3)`` in the reference.

    Inverts the pose model, ``reference ~= R.T @ (points - translation) / scale + centre``,
    so every frame is seen as the reference is (orthographically: drop z, see
    :func:`landmarks_2d`). Frames without a pose come back NaN.
    """
    p = _check_points(points, dtype=None)
    if len(p) != len(pose):
        raise HeadPoseError(f"{len(p)} frames of points for a pose of {len(pose)} frames")
    depth = np.array([1.0, 1.0, pose.depth_scale])
    out = np.empty(p.shape, np.float64)
    for a in range(0, len(p), CHUNK_FRAMES):  # :data:`CHUNK_FRAMES` at a time
        b = a + CHUNK_FRAMES
        part = np.asarray(p[a:b], np.float64) * depth
        out[a:b] = _frontalise_with(
            part, pose.rotation[a:b], pose.translation[a:b] * depth, pose.scale[a:b],
            pose.centre * depth,
        ) / depth  # fmt: skip
    return out


def apply_pose(reference_points: np.ndarray, pose: HeadPose) -> np.ndarray:
    """The forward model: ``(478, 3)`` or ``(T, 478, 3)`` reference-frame points -> frames."""
    q = np.asarray(reference_points, dtype=np.float64)
    if q.ndim == 2:
        q = np.broadcast_to(q, (len(pose), *q.shape))
    if q.ndim != 3 or len(q) != len(pose) or q.shape[-1] != 3:
        raise HeadPoseError(f"points must be (N, 3) or ({len(pose)}, N, 3), got {q.shape}")
    depth = np.array([1.0, 1.0, pose.depth_scale])
    out = np.einsum("bij,bnj->bni", pose.rotation, (q - pose.centre) * depth)
    return (out * pose.scale[:, None, None]) / depth + pose.translation[:, None, :]


def landmarks_2d(points: np.ndarray) -> np.ndarray:
    """``(..., N, 3)`` -> ``(..., N, 2)``: x, y of (frontalised) points, an orthographic view."""
    p = np.asarray(points)
    if p.shape[-1] != 3:
        raise HeadPoseError(f"points need a last axis of 3, got shape {p.shape}")
    return p[..., :2].copy()
