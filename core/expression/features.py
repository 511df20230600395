"""Keypoint features of face images: the single input interface of the expression encoder.

A *feature set* maps a region name (``core.regions.REGIONS``) to ``(kp, jac)``:
``kp`` is ``(N, k, 2)`` float32 keypoints and ``jac`` ``(N, k, 2, 2)`` float32 Jacobians.
Keypoints are normalised to [-1, 1] over the square face crop (x right, y down, FOMM's
convention, see ``core.regions``): the crop itself is the centre/scale normalisation, so
features of different frames and identities are comparable as long as the face was
cropped the same way (the take preprocessing and the dataset renderer both do so).

Two sources give the same structure:

* exact or detected 68-point landmarks (:func:`features_from_landmarks`): the landmark
  groups of ``core.regions.REGION_LANDMARKS`` become the region's keypoints, Jacobians are
  the identity (a landmark carries no local affine frame);
* a motion model (:func:`features_from_motion_model`): any object with
  ``.keypoints(images) -> dict region -> (kp, jac)``.

The encoder input is :func:`flatten_features`: all keypoints of the chosen regions, then
all their Jacobians.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable

import numpy as np

from ..common.regions import LANDMARK_COUNT, REGION_LANDMARKS, REGIONS, pixels_to_normalised
from ..take.face_masks import crop_box_from_landmarks, to_crop

Features = dict[str, tuple[np.ndarray, np.ndarray]]

EXACT = "exact"
MOTION = "motion"
FEATURE_KINDS = (EXACT, MOTION)


class FeatureError(ValueError):
    """Keypoint input of the wrong shape, or with missing values."""


def features_from_landmarks(
    landmarks: np.ndarray, size: float, regions: Iterable[str] = REGIONS
) -> Features:
    """Region features from 68-point landmarks.

    Args:
        landmarks: ``(N, 68, 2)`` pixel coordinates (x right, y down) in an image of
            ``size`` x ``size`` pixels (the face crop or the rendered image).
        size: image side in pixels.
    Returns:
        region -> ``(kp (N, k, 2) in [-1, 1], jac (N, k, 2, 2) identity)``.
    """
    landmarks = np.asarray(landmarks, dtype=np.float32)
    if landmarks.ndim != 3 or landmarks.shape[1:] != (LANDMARK_COUNT, 2):
        raise FeatureError(f"landmarks must have shape (N, 68, 2), got {landmarks.shape}")
    if not np.isfinite(landmarks).all():
        bad = int((~np.isfinite(landmarks).all(axis=(1, 2))).sum())
        raise FeatureError(
            f"{bad} of {len(landmarks)} landmark sets contain NaN/inf (the rig has no "
            "landmarks or a face was not found); mark landmarks on the rig or drop those frames"
        )
    points = pixels_to_normalised(landmarks, size)
    out: Features = {}
    for region in regions:
        if region not in REGION_LANDMARKS:
            raise FeatureError(f"unknown region {region!r}; known: {', '.join(REGIONS)}")
        kp = np.ascontiguousarray(points[:, list(REGION_LANDMARKS[region])])
        jac = np.broadcast_to(np.eye(2, dtype=np.float32), kp.shape[:2] + (2, 2)).copy()
        out[region] = (kp, jac)
    return out


def crop_landmarks(landmarks: np.ndarray, size: int = 256) -> np.ndarray:
    """Landmarks of one fixed-camera sequence ``(N, 68, 2)`` source px -> face-crop px.

    One square crop for the whole sequence (as the take's helmet mode does), taken with
    ``core.face_masks.crop_box_from_landmarks`` around the sequence's median landmarks,
    so identities of different size and position land in the same crop frame while the
    expression motion inside the sequence is kept.
    """
    landmarks = np.asarray(landmarks, dtype=np.float32)
    if landmarks.ndim != 3 or landmarks.shape[1:] != (LANDMARK_COUNT, 2):
        raise FeatureError(f"landmarks must have shape (N, 68, 2), got {landmarks.shape}")
    reference = np.nanmedian(landmarks, axis=0)
    if not np.isfinite(reference).all():
        raise FeatureError("landmarks are NaN in every frame; mark the rig's landmarks first")
    return to_crop(landmarks, crop_box_from_landmarks(reference), size)


def relative_to_median(features: Features) -> Features:
    """Keypoints of one sequence relative to their per-point median over the sequence.

    ``kp - median_N(kp)`` and ``jac @ inv(median_N(jac))`` per region. A sequence is one identity's
    frames: a take, one identity's dataset samples, or the library posed on the target
    rig. The median face of a sequence of varied expressions is close to the identity's
    rest face, so subtracting it removes most of the identity's face shape and leaves the
    encoder the expression (on the sample rig, held-out eq. 11 of the full-face model
    went from 0.14 to 0.01). A sequence needs enough varied frames for this to hold.
    """
    return relative_to(features, median_features(features))


def median_features(features: Features) -> Features:
    """The per-point median over the sequence: region -> ``(kp (1, k, 2), jac (1, k, 2, 2))``."""
    return {
        region: (
            np.nanmedian(np.asarray(kp, np.float32), axis=0, keepdims=True),
            np.nanmedian(np.asarray(jac, np.float32), axis=0, keepdims=True),
        )
        for region, (kp, jac) in features.items()
    }


def relative_to(features: Features, reference: Features) -> Features:
    """Keypoints relative to one reference face ``reference`` (region -> ``(kp (1, k, 2),
    jac (1, k, 2, 2))``, e.g. :func:`median_features` of a longer sequence of the same
    identity): ``kp - kp_ref`` and ``jac @ inv(jac_ref)`` per region."""
    out: Features = {}
    for region, (kp, jac) in features.items():
        ref_kp, ref_jac = reference[region]
        out[region] = _relative(
            np.asarray(kp, np.float32),
            np.asarray(jac, np.float32),
            np.asarray(ref_kp, np.float32),
            np.asarray(ref_jac, np.float32),
        )
    return out


def relative_to_rest(features: Features, rest_frame: int | None = None) -> Features:
    """Keypoints relative to the actor's rest face: frame ``rest_frame`` of the sequence.

    ``kp - kp[rest_frame]`` and ``jac @ inv(jac[rest_frame])`` per region. With ``rest_frame=None``
    this is :func:`relative_to_median`. A take whose actor holds a neutral face at a known
    frame should use it: the median face of a take that spends most of its time in
    expressions is not the actor's rest face, and its offset shows up as a wrong
    expression in every frame.
    """
    if rest_frame is None:
        return relative_to_median(features)
    out: Features = {}
    for region, (kp, jac) in features.items():
        kp = np.asarray(kp, np.float32)
        if not -len(kp) <= rest_frame < len(kp):
            raise FeatureError(
                f"rest frame {rest_frame} is outside the sequence of {len(kp)} frames"
            )
        jac = np.asarray(jac, np.float32)
        rest, rest_jac = kp[[rest_frame]], jac[[rest_frame]]  # (1, k, 2), (1, k, 2, 2)
        if not np.isfinite(rest).all():
            raise FeatureError(f"rest frame {rest_frame} has no face; choose another frame")
        out[region] = _relative(kp, jac, rest, rest_jac)
    return out


def _relative(kp, jac, kp_ref, jac_ref) -> tuple[np.ndarray, np.ndarray]:
    """``(kp - kp_ref, jac @ inv(jac_ref))``: FOMM's relative motion of a driving sequence.

    Shapes ``(N, k, 2)``, ``(N, k, 2, 2)`` with references ``(1, k, 2)``, ``(1, k, 2, 2)``.
    A motion model's Jacobians carry the identity's local face shape as much as its
    keypoints carry the face's layout (raw nearest-neighbour eq. 11 across identities went
    from 0.09 to 0.33 when absolute Jacobians were added to the keypoints), so both are
    taken relative to the reference. Identity Jacobians (exact landmarks) stay identity.
    """
    try:
        ref_inv = np.linalg.inv(jac_ref.astype(np.float64))
    except np.linalg.LinAlgError as exc:
        raise FeatureError(
            "a reference Jacobian is singular; the motion model's output is degenerate "
            "(retrain or resume it)"
        ) from exc
    return (kp - kp_ref).astype(np.float32), (jac @ ref_inv).astype(np.float32)


def fill_missing(landmarks: np.ndarray) -> tuple[np.ndarray, int]:
    """Linearly interpolate frames ``(T, 68, 2)`` whose landmarks are NaN from their valid
    neighbours in time; returns the filled copy and the number of frames filled."""
    landmarks = np.array(landmarks, dtype=np.float32)
    valid = np.isfinite(landmarks).all(axis=(1, 2))
    if not valid.any():
        raise FeatureError("no frame has landmarks (no face found in the take)")
    bad = np.flatnonzero(~valid)
    if len(bad):
        good = np.flatnonzero(valid)
        flat = landmarks.reshape(len(landmarks), -1)
        for j in range(flat.shape[1]):
            flat[bad, j] = np.interp(bad, good, flat[good, j])
    return landmarks, len(bad)


def check_features(features: Features, regions: Iterable[str]) -> int:
    """Validate shapes for ``regions``; return the number of samples N."""
    n = None
    for region in regions:
        if region not in features:
            raise FeatureError(
                f"features have no region {region!r} (have: {', '.join(features) or 'none'})"
            )
        kp, jac = features[region]
        if kp.ndim != 3 or kp.shape[2] != 2 or jac.shape != kp.shape + (2,):
            raise FeatureError(
                f"region {region!r}: keypoints {kp.shape} / Jacobians {jac.shape} must be "
                "(N, k, 2) / (N, k, 2, 2)"
            )
        if n is None:
            n = kp.shape[0]
        elif kp.shape[0] != n:
            raise FeatureError(f"region {region!r} has {kp.shape[0]} samples, others {n}")
    if n is None:
        raise FeatureError("no regions given")
    return n


def flatten_features(features: Features, regions: Iterable[str]) -> np.ndarray:
    """Encoder input ``(N, D)``: keypoints of ``regions`` (in order), then their Jacobians.

    ``D = 6 K`` with ``K`` the total keypoint count; the first ``2K`` values are the
    keypoints (x, y per point), the remaining ``4K`` the row-major 2x2 Jacobians.
    """
    regions = tuple(regions)
    n = check_features(features, regions)
    kps = [np.asarray(features[r][0], np.float32).reshape(n, -1) for r in regions]
    jacs = [np.asarray(features[r][1], np.float32).reshape(n, -1) for r in regions]
    return np.concatenate(kps + jacs, axis=1)


def keypoint_count(features: Features, regions: Iterable[str]) -> int:
    """Total keypoints K over ``regions``."""
    return sum(features[r][0].shape[1] for r in regions)


def split_flat(x: np.ndarray, count: int) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`flatten_features` (regions concatenated): ``(..., K, 2), (..., K, 2, 2)``."""
    lead = x.shape[:-1]
    if x.shape[-1] != 6 * count:
        raise FeatureError(f"flat features have {x.shape[-1]} values, expected 6*{count}")
    return x[..., : 2 * count].reshape(*lead, count, 2), x[..., 2 * count :].reshape(
        *lead, count, 2, 2
    )


def select(features: Features, index: np.ndarray | slice) -> Features:
    """The same feature set restricted to samples ``index``."""
    return {r: (kp[index], jac[index]) for r, (kp, jac) in features.items()}


def concatenate(parts: list[Features]) -> Features:
    """Stack feature sets sample-wise (all with the same regions)."""
    if not parts:
        raise FeatureError("nothing to concatenate")
    return {
        r: (
            np.concatenate([p[r][0] for p in parts]),
            np.concatenate([p[r][1] for p in parts]),
        )
        for r in parts[0]
    }


def combine(first: Features, second: Features) -> Features:
    """One feature set of two sources of the same frames (e.g. the face mesh's landmarks and
    a motion model's keypoints): each region's keypoints ``(N, k1 + k2, 2)`` and Jacobians
    ``(N, k1 + k2, 2, 2)``, ``first``'s points before ``second``'s. Both need the same
    regions and samples."""
    if set(first) != set(second):
        raise FeatureError(
            f"the two feature sets have different regions ({', '.join(first)} against "
            f"{', '.join(second)})"
        )
    out: Features = {}
    for region, (kp, jac) in first.items():
        kp2, jac2 = second[region]
        if len(kp) != len(kp2):
            raise FeatureError(
                f"region {region!r}: {len(kp)} samples against {len(kp2)}; combine features "
                "of the same frames"
            )
        out[region] = (
            np.concatenate([np.asarray(kp, np.float32), np.asarray(kp2, np.float32)], axis=1),
            np.concatenate([np.asarray(jac, np.float32), np.asarray(jac2, np.float32)], axis=1),
        )
    return out


def at_frames(frames: np.ndarray, values: np.ndarray, count: int) -> np.ndarray:
    """``values (N, ...)`` known at the increasing frame indices ``frames (N,)``, linearly
    interpolated to every frame ``0 .. count - 1`` (held at the ends): ``(count, ...)``
    float32. Frames without a face get the motion of their neighbours."""
    values = np.asarray(values, np.float32)
    if len(frames) != len(values) or not len(frames):
        raise FeatureError(f"{len(values)} values at {len(frames)} frames; need one per frame")
    flat = values.reshape(len(values), -1)
    t = np.arange(count)
    out = np.stack([np.interp(t, frames, flat[:, j]) for j in range(flat.shape[1])], axis=1)
    return out.reshape((count, *values.shape[1:])).astype(np.float32)


def features_at_frames(frames: np.ndarray, features: Features, count: int) -> Features:
    """:func:`at_frames` of every region's keypoints and Jacobians."""
    return {
        r: (at_frames(frames, kp, count), at_frames(frames, jac, count))
        for r, (kp, jac) in features.items()
    }


def features_from_motion_model(
    model,
    images: Iterable,
    progress: Callable[[int, int, str], None] | None = None,
    total: int = 0,
    shifted: bool = False,
    reference: np.ndarray | None = None,
) -> Features:
    """Region features from a motion model, batch by batch.

    Args:
        model: any object with ``.keypoints(images (B, H, W, 3) uint8) -> dict region ->
            (kp (B, k, 2), jac (B, k, 2, 2))`` (``core.motion``'s loaded model; ``kp`` in
            [-1, 1], as FOMM). A ``{"value", "jacobian"}`` dict per region is accepted too.
        images: an iterable of image batches ``(B, H, W, 3)``, or of ``(images, masks)``
            pairs with the frames' region masks (e.g. ``core.motion.data.iter_take_frames``).
        progress: optional ``(done, total, message)`` callback, ``total`` in batches.
        shifted: the shifted detector of Sec. 5.4 (for recordings): each frame re-made
            from ``reference`` (one frame of the same recording; default the first image)
            by the merged model with its masks, then detected
            (``MotionModel.keypoints(shifted=True)``).
    """
    if not hasattr(model, "keypoints"):
        raise FeatureError(
            f"{type(model).__name__} has no .keypoints(images) method; load a motion model "
            "with core.motion"
        )
    parts: list[Features] = []
    for i, batch in enumerate(images):
        masks = None
        if isinstance(batch, tuple):
            batch, masks = batch
        if shifted:
            if reference is None:
                reference = np.asarray(batch[0])
            out = model.keypoints(batch, shifted=True, reference=reference, masks=masks)
        else:
            out = model.keypoints(batch)
        part: Features = {}
        for region, value in out.items():
            if isinstance(value, dict):
                kp, jac = value["value"], value["jacobian"]
            else:
                kp, jac = value
            part[region] = (_to_numpy(kp), _to_numpy(jac))
        parts.append(part)
        if progress is not None:
            progress(i + 1, max(total, i + 1), "keypoints")
    return concatenate(parts)


def _to_numpy(value) -> np.ndarray:
    if hasattr(value, "detach"):
        value = value.detach().cpu().numpy()
    return np.asarray(value, dtype=np.float32)
