"""Synthetic cartoon faces with known expression and 68 landmarks, for tests and benchmarks.

Each identity has its own skin colour, face shape and feature placement; each frame a
random expression (mouth opening and width, eye opening, brow height). Landmarks follow
the iBUG-68 layout of ``core.regions``; the background outside the landmarks' hull is
black and region masks come from ``core.face_masks.region_masks``, as for renders.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..common import regions as R
from ..common.optional import cv2
from ..common.regions import LANDMARK_COUNT
from ..take.face_masks import DEFAULT_MARGIN, region_masks
from .data import RENDER, FrameGroup


def _ring(cx, cy, ax, ay, n, start=0.0, end=2 * np.pi, closed=True) -> np.ndarray:
    t = np.linspace(start, end, n, endpoint=not closed)
    return np.stack([cx + ax * np.cos(t), cy + ay * np.sin(t)], axis=1)


def synthetic_face(
    params: dict, expression: np.ndarray, size: int
) -> tuple[np.ndarray, np.ndarray]:
    """Draw one face -> ``(image (size, size, 3) uint8, landmarks (68, 2) px)``.

    ``expression``: (mouth open, mouth width, eye open, brow raise), each in [0, 1].
    """
    mo, mw, eo, br = (float(v) for v in expression)
    s = size / 64.0
    cx, cy, fw, fh = params["cx"], params["cy"], params["fw"], params["fh"]
    eye_dx, eye_y, mouth_y = params["eye_dx"], params["eye_y"], params["mouth_y"]
    img = np.zeros((size, size, 3), np.uint8)
    cv2.ellipse(
        img,
        (round(cx), round(cy)),
        (round(fw), round(fh)),
        0,
        0,
        360,
        params["skin"],
        -1,
        cv2.LINE_AA,
    )
    lm = np.zeros((LANDMARK_COUNT, 2), np.float64)
    lm[0:17] = _ring(cx, cy, fw, fh, 17, np.pi + 0.35, -0.35, closed=False)
    eye_h = (0.5 + 2.5 * eo) * s
    for side, brow, eye in (
        (-1, R.RIGHT_BROW, R.RIGHT_EYE_POINTS),
        (1, R.LEFT_BROW, R.LEFT_EYE_POINTS),
    ):
        ex = cx + side * eye_dx
        cv2.ellipse(
            img,
            (round(ex), round(eye_y)),
            (round(4 * s), max(1, round(eye_h))),
            0,
            0,
            360,
            (250, 250, 250),
            -1,
            cv2.LINE_AA,
        )
        cv2.circle(
            img,
            (round(ex), round(eye_y)),
            max(1, round(1.5 * s * (0.4 + 0.6 * eo))),
            (30, 20, 10),
            -1,
            cv2.LINE_AA,
        )
        by = eye_y - (4 + 4 * br) * s
        cv2.line(
            img,
            (round(ex - 5 * s), round(by)),
            (round(ex + 5 * s), round(by)),
            (40, 30, 20),
            max(1, round(1.5 * s)),
            cv2.LINE_AA,
        )
        xs = np.linspace(ex - 5 * s, ex + 5 * s, 5)
        lm[list(brow)] = np.stack([xs, np.full(5, by)], axis=1)
        lm[list(eye)] = _ring(ex, eye_y, 4 * s, eye_h, 6, np.pi, -np.pi)
    nose_top, nose_tip = eye_y, (eye_y + mouth_y) / 2
    lm[27:31] = np.stack([np.full(4, cx), np.linspace(nose_top, nose_tip, 4)], axis=1)
    lm[31:36] = np.stack(
        [np.linspace(cx - 3 * s, cx + 3 * s, 5), np.full(5, nose_tip + 1.5 * s)], axis=1
    )
    cv2.line(
        img,
        (round(cx), round(nose_top + 2 * s)),
        (round(cx), round(nose_tip)),
        (60, 40, 30),
        1,
        cv2.LINE_AA,
    )
    mwid, mh = (4 + 5 * mw) * s, (0.5 + 4 * mo) * s
    cv2.ellipse(
        img,
        (round(cx), round(mouth_y)),
        (round(mwid), max(1, round(mh))),
        0,
        0,
        360,
        (120, 20, 30),
        -1,
        cv2.LINE_AA,
    )
    lm[48:60] = _ring(cx, mouth_y, mwid, mh + 0.5 * s, 12, np.pi, -np.pi)
    lm[60:68] = _ring(cx, mouth_y, 0.7 * mwid, 0.7 * mh, 8, np.pi, -np.pi)
    # Landmarks are continuous pixel coordinates (pixel centres at i + 0.5).
    return img, (lm + 0.5).astype(np.float32)


def identity_params(identity: int, size: int, seed: int = 0) -> dict:
    """Random appearance of one synthetic identity."""
    rng = np.random.default_rng([seed, identity])
    s = size / 64.0
    cx, cy = size / 2 + rng.uniform(-2, 2) * s, size / 2 + rng.uniform(-1, 1) * s
    return {
        "skin": [float(v) for v in rng.uniform(90, 230, 3)],
        "cx": cx,
        "cy": cy,
        "fw": rng.uniform(20, 24) * s,
        "fh": rng.uniform(25, 28) * s,
        "eye_dx": rng.uniform(8, 10) * s,
        "eye_y": cy - rng.uniform(5, 7) * s,
        "mouth_y": cy + rng.uniform(11, 13) * s,
    }


def synthetic_group(
    identity: int, frames: int, size: int, seed: int = 0, kind: str = RENDER
) -> tuple[FrameGroup, np.ndarray, np.ndarray]:
    """One identity's frames -> ``(group, expressions (frames, 4), landmarks (frames, 68, 2))``."""
    params = identity_params(identity, size, seed)
    rng = np.random.default_rng([seed, identity, 1])
    expr = rng.uniform(0, 1, (frames, 4)).astype(np.float32)
    images = np.zeros((frames, size, size, 3), np.uint8)
    landmarks = np.zeros((frames, LANDMARK_COUNT, 2), np.float32)
    masks = {r: np.zeros((frames, size, size), bool) for r in R.REGIONS}
    for f in range(frames):
        img, lm = synthetic_face(params, expr[f], size)
        m = region_masks(lm, size, DEFAULT_MARGIN * size / 256.0)
        img[~m[R.FACE]] = 0
        images[f], landmarks[f] = img, lm
        for r in R.REGIONS:
            masks[r][f] = m[r]
    return FrameGroup(kind, f"synthetic-{identity}", images, masks), expr, landmarks


def synthetic_groups(
    identities: int, frames: int, size: int, seed: int = 0, kind: str = RENDER
) -> list[FrameGroup]:
    """``identities`` groups of ``frames`` synthetic faces of ``size`` px."""
    return [synthetic_group(i, frames, size, seed, kind)[0] for i in range(identities)]


def write_synthetic_dataset(
    root: str | Path, identities: int, samples: int, size: int, seed: int = 0
):
    """A ``core.dataset`` folder of synthetic faces with landmark sidecars (for tests and
    benchmarks where no rendered rig is at hand). Returns the opened Dataset."""
    from ..common.images import write_png
    from ..rig.dataset import Dataset, make_manifest
    from ..rig.spec import RigSpec

    keys = ["jawOpen", "mouthStretch", "eyeWide", "browRaise"]
    rig = RigSpec.from_names(keys)
    # One expression per sample, shared by every identity (as a rendered dataset's poses).
    poses = np.random.default_rng([seed, 99]).uniform(0, 1, (samples, 4)).astype(np.float32)
    manifest = make_manifest(
        rig,
        [{"name": f"synthetic-{i}", "has_landmarks": True} for i in range(identities)],
        size,
        "synthetic",
        {
            "fx": float(size),
            "fy": float(size),
            "cx": size / 2,
            "cy": size / 2,
            "matrix_object": np.eye(4).tolist(),
        },
        {"source": "synthetic", "pose_names": keys, "weights_file": "library.npy"},
        seed,
        0.0,
        0.0,
        [{"upper": 0, "lower": 0, "mirror_upper": False, "mirror_lower": False}] * samples,
    )
    ds = Dataset.create(root, manifest, poses, np.eye(4, dtype=np.float32))
    for i in range(identities):
        params = identity_params(i, size, seed)
        for s in range(samples):
            img, lm = synthetic_face(params, poses[s], size)
            write_png(ds.image_path(i, s), img)
            ds.write_sidecar(i, s, lm)
    return ds
