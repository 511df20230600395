"""The keypoint motion the direct fit explains on the landmark-model path (numpy only).

The counterpart of :mod:`core.solve.landmark_motion` for a motion model's keypoints
(issue 22's equal footing): a frame's motion is its keypoints' displacement from a rest
face, the half's regions (``upper``: both eye regions, ``lower``: the mouth, as the
encoder reads them) in a row, over the *spread* of the keypoints (their RMS distance from
their centroid, all regions: the median over a take's frames, the rig's neutral render).
The crops of a take and of the rig's renders frame the face alike, but a model's keypoint
layout is its own; the spread makes the units that of the layout, so the take and the
rig's basis agree whatever the crop.

The rig's side is :func:`key_basis`: each key alone at weight 1, rendered and read by the
model, against the rendered neutral. Both sides are keypoints from ``features`` already
relative to some reference (:func:`core.expression.features.relative_to`): the
reference cancels in the fit, which measures from a rest frame of its own.
"""

from __future__ import annotations

import numpy as np

from ..expression.features import Features


class KeypointMotionError(ValueError):
    """Features of the wrong shape, or a degenerate keypoint layout."""


def keypoint_spread(raw: Features) -> float:
    """Median over frames of the RMS distance of all keypoints (every region of ``raw``,
    region -> ``(kp (N, k, 2), jac)``, absolute, not relative) from their centroid: the
    unit of :func:`keypoint_offsets`."""
    kp = np.concatenate([np.asarray(v[0], np.float64) for v in raw.values()], axis=1)
    if kp.ndim != 3 or kp.shape[-1] != 2 or not len(kp):
        raise KeypointMotionError(f"keypoints must be (N, k, 2), got {kp.shape}")
    centred = kp - np.nanmean(kp, axis=1, keepdims=True)
    spread = float(np.nanmedian(np.sqrt(np.nanmean((centred**2).sum(-1), axis=1))))
    if not np.isfinite(spread) or spread < 1e-6:
        raise KeypointMotionError("the keypoints do not spread out (a degenerate model?)")
    return spread


def keypoint_offsets(
    relative: Features, regions: dict[str, list[str]], spread: float
) -> dict[str, np.ndarray]:
    """Half -> ``(N, 2 K)`` float32: the keypoints of the half's ``regions`` (half -> region
    names, e.g. an encoder's ``config.regions``) of ``relative`` features, (x, y)
    interleaved, over ``spread``."""
    out = {}
    for half, names in regions.items():
        missing = [r for r in names if r not in relative]
        if missing:
            raise KeypointMotionError(f"the features have no {', '.join(missing)} keypoints")
        parts = [np.asarray(relative[r][0], np.float64) for r in names]
        out[half] = (np.concatenate([p.reshape(len(p), -1) for p in parts], 1) / spread).astype(
            np.float32
        )
    return out


def key_basis(
    single_key: Features, halves: list[str], regions: dict[str, list[str]], spread: float
) -> dict[str, np.ndarray]:
    """Half -> ``(m, 2 K)``: each key's keypoint motion at weight 1 against the neutral,
    from ``single_key`` features of ``1 + m`` renders (the neutral, then key j alone at 1);
    rows of the other half's keys are zero. ``halves``: each key's half."""
    offsets = keypoint_offsets(single_key, regions, spread)
    count = len(next(iter(offsets.values())))
    if len(halves) != count - 1:
        raise KeypointMotionError(f"{count - 1} single-key renders but {len(halves)} key halves")
    side = np.asarray(halves)
    return {
        h: np.where((side == h)[:, None], offsets[h][1:] - offsets[h][0], 0.0).astype(np.float32)
        for h in offsets
    }
