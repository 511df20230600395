"""The solve of Sec. 5.2: a Gaussian-process mean from keyframes to every frame.

For one half, the keyframes give pairs (code ``z_k``, weights ``w_k``). With the
squared-exponential kernel ``k(z, z') = exp(-||z - z'||^2 / (2 sigma^2))`` the GP mean
(eq. 7-8, zero prior mean = the neutral pose) at a frame with code ``z`` is

    w(z) = k(z, Z) (K + eps I)^-1 W,    K_ij = k(z_i, z_j),

so keyframes are reproduced (up to ``eps``) and other frames blend the keyframe poses
by latent similarity. ``eps`` is a small jitter that keeps K invertible when two
keyframes have nearly the same code.

The neutral anchor (``solve(..., neutral=codes)``, which the CLI and the UI pass when
the library has an all-zero pose): the neutral pose's code on the target rig is one more
keyframe with all-zero weights. It is eq. 7-8 unchanged (the zero prior mean already
says "neutral"), but it pins the rest face, which real takes return to between
expressions, so a rest frame far from every user keyframe is neutral by data, not only
by the prior. Optional ``trend=True`` adds a linear kernel term through the neutral code
(a prior linear trend from codes to weights), which does not fall to zero between
keyframes; it is not the default because it was not better overall (below).

``sigma`` heuristic (when not given): the median over the distinct keyframe codes
(including the anchor) of the distance to the nearest other one, i.e. the typical
keyframe spacing in latent space; a frame one spacing away from a keyframe still gets
``exp(-1/2) = 0.61`` of its influence. Repeated poses (the same upper face at several
keyframes) are merged first: without that the median collapsed to ~1e-7 on the demo
and the GP gave neutral everywhere but at the keyframes. Measured with
bench/bench_solve.py (ICT-FaceKit, held-out identity, weight MAE averaged over a random
walk and two acted takes, true / automatic key weights, with the anchor): keyframes 1/s
snapped: sigma x1 0.0164 / 0.0224, x0.5 0.0174 / 0.0229, x2 0.0179 / 0.0244; plain
uniform 1/s: x1 0.0191 / 0.0264, x0.5 0.0207 / 0.0264, x2 0.0210 / 0.0309; so x1 is
kept. The linear trend: 0.0174 / 0.0230 snapped, 0.0177 / 0.0272 uniform, 0.0128 /
0.0216 farthest-point (vs 0.0140 / 0.0227): mixed, so off by default. The median of
*all* pairwise distances over-smoothed in an earlier measurement (0.052 vs 0.036).

Upper and lower halves are solved separately and each writes its own keys; weights are
clamped to [0, 1]; optional temporal Gaussian smoothing (sigma in frames).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from ..common.smoothing import gaussian_smooth
from ..expression.matching import pairwise_distances
from ..rig.spec import HALVES, RigSpec
from .keyframes import Keyframe, KeyframeError

if TYPE_CHECKING:
    from .inputs import SolveInputs

DEFAULT_JITTER = 1e-6


def default_sigma(codes: np.ndarray) -> float:
    """Median over distinct keyframe codes ``(K, c)`` of the distance to the nearest other
    one (1.0 for fewer than 2 distinct codes).

    Keyframes that repeat a pose for a half (the neutral upper face at several keyframes
    is common) have the same code up to rounding; they count once (distances below 1e-3
    of the largest count as equal), or the median would collapse to ~0 and the GP would
    reproduce the keyframes only at themselves and give neutral everywhere else.
    """
    codes = np.asarray(codes, np.float64)
    if len(codes) < 2:
        return 1.0
    d = pairwise_distances(codes, codes)
    tol = 1e-3 * d.max()
    distinct: list[int] = []
    for i in range(len(codes)):
        if not distinct or d[i, distinct].min() > tol:
            distinct.append(i)
    if len(distinct) < 2:
        return 1.0
    d = d[np.ix_(distinct, distinct)]
    np.fill_diagonal(d, np.inf)
    return float(np.median(d.min(axis=1)))


def rbf(a: np.ndarray, b: np.ndarray, sigma: float) -> np.ndarray:
    """Kernel matrix ``(N, M)``: ``exp(-||a_i - b_j||^2 / (2 sigma^2))``."""
    d = pairwise_distances(a, b)
    return np.exp(-(d**2) / (2.0 * sigma**2))


def gp_mean(
    key_codes: np.ndarray,
    key_weights: np.ndarray,
    query_codes: np.ndarray,
    sigma: float,
    jitter: float = DEFAULT_JITTER,
    trend_origin: np.ndarray | None = None,
) -> np.ndarray:
    """Eq. 7-8: GP mean ``(T, m)`` at ``query_codes (T, c)`` from keyframes
    ``key_codes (K, c)`` / ``key_weights (K, m)`` (not clamped).

    With ``trend_origin`` (a ``(c,)`` code, the neutral one) the kernel gets a linear
    term ``(z - z0) . (z' - z0) / s^2`` (``s^2``: mean squared keyframe distance from
    ``z0``), i.e. a prior linear trend through neutral: far from every keyframe the mean
    follows the best linear map from codes to weights instead of falling to zero.
    """
    if sigma <= 0:
        raise ValueError(f"sigma must be positive, got {sigma}")
    key_codes = np.asarray(key_codes, np.float64)
    query_codes = np.asarray(query_codes, np.float64)
    kmat = rbf(key_codes, key_codes, sigma)
    kstar = rbf(query_codes, key_codes, sigma)
    if trend_origin is not None:
        origin = np.asarray(trend_origin, np.float64)
        rel_k, rel_q = key_codes - origin, query_codes - origin
        scale = float((rel_k**2).sum(1).mean())
        if scale > 1e-12:
            kmat = kmat + rel_k @ rel_k.T / scale
            kstar = kstar + rel_q @ rel_k.T / scale
    kmat = kmat + jitter * np.eye(len(key_codes))
    alpha = np.linalg.solve(kmat, np.asarray(key_weights, np.float64))
    return kstar @ alpha


def smooth_in_time(weights: np.ndarray, sigma_frames: float) -> np.ndarray:
    """Per-key weights ``(T, m)`` smoothed along frames (:func:`gaussian_smooth`)."""
    return gaussian_smooth(weights, sigma_frames)


@dataclass
class SolveResult:
    """Solved weights ``(T, m)`` float32 in [0, 1] and the sigma used per half."""

    weights: np.ndarray
    sigma: dict[str, float]
    keyframes_per_half: dict[str, int]


def solve(
    codes: dict[str, np.ndarray],
    keyframes: list[Keyframe],
    rig: RigSpec,
    sigma: dict[str, float | None] | None = None,
    jitter: float = DEFAULT_JITTER,
    smoothing: float = 0.0,
    neutral: dict[str, np.ndarray] | None = None,
    trend: bool = False,
) -> SolveResult:
    """Weights for every frame from the keyframes, upper and lower half separately.

    Args:
        codes: "upper"/"lower" -> ``(T, c)`` codes of the take's frames.
        keyframes: frames (0-based into the codes) with a pick per half.
        rig: gives which keys each half writes.
        sigma: per-half kernel width; None/missing -> :func:`default_sigma`.
        smoothing: temporal Gaussian sigma in frames (0 = none).
        neutral: half -> ``(c,)`` code of the neutral pose on the target rig; when given
            it is an extra keyframe with all-zero weights (the rest face is always a
            known pose), and the origin of the linear trend.
        trend: add the linear kernel term of :func:`gp_mean` (needs ``neutral``).
    """
    if trend and neutral is None:
        raise ValueError("trend=True needs the neutral codes (neutral=...)")
    if not keyframes:
        raise KeyframeError("no keyframes: add keyframes (or use auto keyframes) before solving")
    lengths = {len(c) for h, c in codes.items() if h in HALVES}
    if len(lengths) != 1:
        raise KeyframeError(
            f"upper and lower codes must cover the same frames, got {sorted(lengths)}"
        )
    t = lengths.pop()
    weights = np.zeros((t, rig.size))
    used_sigma: dict[str, float] = {}
    counts: dict[str, int] = {}
    for half in HALVES:
        keys = [kf for kf in keyframes if half in kf.picks]
        counts[half] = len(keys)
        if not keys or half not in codes:
            continue
        frames = np.array([kf.frame for kf in keys])
        if frames.min() < 0 or frames.max() >= t:
            raise KeyframeError(
                f"keyframe frame {int(frames.max())} is outside the take (0..{t - 1})"
            )
        if len(set(frames.tolist())) != len(frames):
            raise KeyframeError(f"two {half} keyframes on the same frame; keep one per frame")
        key_codes = np.asarray(codes[half], np.float64)[frames]
        key_w = np.stack([kf.picks[half].weights for kf in keys]).astype(np.float64)
        origin = None
        if neutral is not None and half in neutral:
            origin = np.asarray(neutral[half], np.float64)
            if pairwise_distances(key_codes, origin[None]).min() > 1e-9:
                key_codes = np.vstack([origin[None], key_codes])
                key_w = np.vstack([np.zeros((1, key_w.shape[1])), key_w])
        s = (sigma or {}).get(half) or default_sigma(key_codes)
        used_sigma[half] = float(s)
        mask = rig.half_mask(half)
        weights[:, mask] = gp_mean(
            key_codes, key_w[:, mask], codes[half], s, jitter, origin if trend else None
        )
    weights = np.clip(smooth_in_time(weights, smoothing), 0.0, 1.0).astype(np.float32)
    return SolveResult(weights, used_sigma, counts)


def solve_take(
    inputs: SolveInputs,
    keyframes: list[Keyframe],
    sigma_upper: float = 0.0,
    sigma_lower: float = 0.0,
    smoothing: float = 0.0,
) -> SolveResult:
    """:func:`solve` on a take's solve inputs (the CLI's and the UI's path): the rig from
    its keys and halves, the library's neutral pose as anchor; a sigma of 0 -> default."""
    rig = RigSpec.from_names(
        inputs.key_names, half_overrides=dict(zip(inputs.key_names, inputs.halves, strict=True))
    )
    sigma = {"upper": sigma_upper or None, "lower": sigma_lower or None}
    return solve(
        inputs.take_codes,
        keyframes,
        rig,
        sigma,
        smoothing=smoothing,
        neutral=inputs.neutral_codes(),
    )


def linear_in_time(frames: np.ndarray, key_weights: np.ndarray, frame_count: int) -> np.ndarray:
    """Baseline: weights ``(T, m)`` linearly interpolated in time between keyframes."""
    frames = np.asarray(frames)
    order = np.argsort(frames)
    frames, key_weights = frames[order], np.asarray(key_weights)[order]
    t = np.arange(frame_count)
    return np.stack(
        [np.interp(t, frames, key_weights[:, j]) for j in range(key_weights.shape[1])], 1
    )
