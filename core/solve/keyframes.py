"""Keyframes of a take: where to put them, which library pose each half gets, on disk.

A keyframe is a take frame with, per half ("upper", "lower"), a chosen library pose:
its name and its full weight vector ``(m,)`` in the rig's key order (the GP of that half
only reads the half's keys). Suggestions:

* :func:`uniform_keyframes`: about one per second (the paper's workflow), which
  :func:`snap_keyframes` moves (by at most 0.5 s) to still frames far from neutral, so a
  keyframe shows a held expression rather than a blend mid-transition;
* :func:`farthest_point_keyframes`: greedy farthest-point sampling over the still frames
  in latent space, which covers the distinct expressions with fewer keyframes.

:func:`suggest_keyframes` is the entry point the UI and the CLI use.

:func:`auto_keyframes` is the fully automatic mode: the top proposal for every half of
every suggested keyframe.

File: JSON ``{"format": "fpc-keyframes", "version": 1, "key_names": [...],
"keyframes": [{"frame": F, "upper": {"pose": name, "weights": {key: w}}, "lower": ...}]}``
with only non-zero weights written.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..common.fileio import damaged, read_json, write_json
from ..expression.matching import pairwise_distances
from ..rig.spec import HALVES
from .inputs import SolveInputs
from .proposals import MIN_FRAME_GAP, MIN_WEIGHT_DISTANCE, propose

KEYFRAMES_FORMAT = "fpc-keyframes"
KEYFRAMES_VERSION = 2  # 2: checksum
KEYFRAMES_FIX = (
    "pick the keyframes again and save them from the Solve panel; if you edited the file "
    'by hand, delete its "checksum" entry'
)
SNAP_RADIUS_S = 0.5  # how far (s) a suggested keyframe may move to a more informative frame


class KeyframeError(ValueError):
    """Keyframes that do not fit the take or the rig."""


@dataclass
class Pick:
    """The library pose chosen for one half of a keyframe."""

    pose: str
    weights: np.ndarray  # (m,) float32, rig key order
    index: int = -1  # index in the library it came from, -1 if unknown


@dataclass
class Keyframe:
    """A take frame (0-based) with a pick per half (a half may be left unset)."""

    frame: int
    picks: dict[str, Pick] = field(default_factory=dict)


def uniform_keyframes(frame_count: int, fps: float, per_second: float = 1.0) -> np.ndarray:
    """Frames ``(K,)`` about ``1 / per_second`` s apart, first and last frame included."""
    if frame_count < 1:
        raise KeyframeError("the take has no frames")
    if fps <= 0 or per_second <= 0:
        raise KeyframeError("fps and keyframes per second must be positive")
    step = max(1, round(fps / per_second))
    frames = list(range(0, frame_count, step))
    if frames[-1] != frame_count - 1:
        if frame_count - 1 - frames[-1] < step / 2 and len(frames) > 1:
            frames[-1] = frame_count - 1
        else:
            frames.append(frame_count - 1)
    return np.array(frames, dtype=int)


def farthest_point_keyframes(
    codes: np.ndarray,
    count: int | None = None,
    fps: float = 24.0,
    tolerance: float = 0.0,
    reference: np.ndarray | None = None,
) -> np.ndarray:
    """Greedy farthest-point keyframes in latent space, sorted by frame.

    Only *still* frames are candidates (latent speed at most the take's median speed):
    the farthest frame in latent space is otherwise often a mid-transition blend or a
    one-frame glitch (a tracking jump), which matches no library pose. Without a
    ``reference`` the first still frame starts the set (a take starts at rest); with one
    (the neutral code, which the solve then uses as an anchor) distances start from it.
    Then the still frame farthest from every chosen code is added until ``count`` frames
    are chosen (default: one per two seconds, at least 2) or the largest remaining
    distance is at most ``tolerance``.

    Args:
        codes: ``(T, c)`` per-frame codes (e.g. upper and lower codes concatenated).
        reference: ``(c,)`` code of the rest face, or None.
    """
    codes = np.asarray(codes, np.float64)
    t = len(codes)
    if t < 1:
        raise KeyframeError("the take has no frames")
    if count is None:
        count = max(2, math.ceil(t / fps / 2.0))
    speed = latent_speed(codes)
    candidates = np.flatnonzero(speed <= np.median(speed))
    if len(candidates) < min(count, t):
        candidates = np.arange(t)
    pool = codes[candidates]
    count = min(count, len(candidates))
    # codes closer than this are the same pose (exact repeats differ by rounding only)
    floor = 1e-6 * float(np.abs(pool).max(initial=0.0)) * np.sqrt(codes.shape[1])
    if reference is None:
        chosen = [0]
        nearest = pairwise_distances(pool, pool[:1])[:, 0]
        nearest[0] = -1.0
    else:
        chosen = []
        nearest = pairwise_distances(pool, np.asarray(reference, np.float64)[None])[:, 0]
    while len(chosen) < count:
        j = int(nearest.argmax())
        if nearest[j] <= max(tolerance, floor):
            break
        chosen.append(j)
        nearest = np.minimum(nearest, pairwise_distances(pool, pool[j : j + 1])[:, 0])
        nearest[chosen] = -1.0  # rounding leaves a tiny self-distance; never pick twice
    if not chosen:
        chosen = [int(nearest.argmax())]
    return np.array(sorted(candidates[chosen]), dtype=int)


def latent_speed(codes: np.ndarray) -> np.ndarray:
    """Per-frame speed ``(T,)`` of codes ``(T, c)`` in code units per frame: the larger of
    the steps to the previous and to the next frame (a one-frame glitch is fast on both
    sides; a central difference would miss it). Zeros for a single frame."""
    codes = np.asarray(codes, np.float64)
    if len(codes) < 2:
        return np.zeros(len(codes))
    step = np.linalg.norm(np.diff(codes, axis=0), axis=1)
    return np.maximum(np.r_[step[:1], step], np.r_[step, step[-1:]])


def snap_keyframes(
    frames: np.ndarray,
    codes: np.ndarray,
    fps: float,
    radius_s: float = SNAP_RADIUS_S,
    reference: np.ndarray | None = None,
) -> np.ndarray:
    """Move each keyframe to the most informative frame within ``radius_s`` seconds.

    Keyframes placed blindly in time often land mid-transition, where the face matches
    no library pose and interpolation has nothing to hold on to. In each window the
    *still* frames (latent speed within 20 % of the window's speed range above its
    minimum) are candidates and the one farthest from ``reference`` (the neutral code;
    default the take's median code, which is close to neutral for a real take) wins: a
    held expression at its extreme (among near-ties, the frame nearest the original).
    Windows never reach past half the gap to a neighbouring keyframe, so keyframes keep
    their order and stay distinct.

    Args:
        frames: ``(K,)`` keyframe frames, sorted.
        codes: ``(T, c)`` per-frame codes (e.g. upper and lower concatenated).
        reference: ``(c,)`` code of the rest face, or None.
    Returns:
        ``(K,)`` sorted frames.
    """
    codes = np.asarray(codes, np.float64)
    frames = np.sort(np.asarray(frames, int))
    if len(frames) == 0 or len(codes) < 3:
        return frames
    speed = latent_speed(codes)
    ref = np.median(codes, axis=0) if reference is None else np.asarray(reference, np.float64)
    far = np.linalg.norm(codes - ref, axis=1)
    radius = max(0, int(round(radius_s * fps)))
    out = []
    for i, f in enumerate(frames):
        lo = f - radius if i == 0 else max(f - radius, (frames[i - 1] + f) // 2 + 1)
        hi = f + radius if i == len(frames) - 1 else min(f + radius, (f + frames[i + 1] - 1) // 2)
        lo, hi = max(lo, 0), min(hi, len(codes) - 1)
        if out:
            lo = max(lo, out[-1] + 1)
        if hi < lo:
            out.append(int(f))
            continue
        window = speed[lo : hi + 1]
        still = window <= window.min() + 0.2 * (window.max() - window.min())
        candidates = np.flatnonzero(still) + lo
        # near-ties (frames of one hold) go to the frame nearest the suggested one
        best = candidates[far[candidates] >= 0.95 * far[candidates].max()]
        out.append(int(best[np.abs(best - f).argmin()]))
    return np.array(out, dtype=int)


def suggest_keyframes(
    codes: dict[str, np.ndarray],
    fps: float,
    method: str = "uniform",
    per_second: float = 1.0,
    neutral: dict[str, np.ndarray] | None = None,
    snap: bool = True,
) -> np.ndarray:
    """Suggested keyframe frames ``(K,)`` for a take with codes ``half -> (T, c)``.

    ``"uniform"``: about ``per_second`` per second (:func:`uniform_keyframes`), each
    snapped to an informative frame within half a spacing (:func:`snap_keyframes`, when
    ``snap``); ``"spread"``: :func:`farthest_point_keyframes` (about one per two seconds).
    ``neutral``: half -> ``(c,)`` code of the neutral pose on the target rig, if known.
    """
    halves = [h for h in HALVES if h in codes]
    if not halves:
        raise KeyframeError("no upper/lower codes to place keyframes on")
    both = np.concatenate([np.asarray(codes[h], np.float64) for h in halves], 1)
    ref = None if neutral is None else np.concatenate([np.asarray(neutral[h]) for h in halves])
    if method == "spread":
        return farthest_point_keyframes(both, fps=fps, reference=ref)
    if method != "uniform":
        raise KeyframeError(f"unknown keyframe suggestion {method!r}; use 'uniform' or 'spread'")
    frames = uniform_keyframes(len(both), fps, per_second)
    if not snap:
        return frames
    step = fps / per_second
    return snap_keyframes(frames, both, fps, min(SNAP_RADIUS_S, 0.5 * step / fps), ref)


def auto_keyframes(
    frames: np.ndarray,
    codes: dict[str, np.ndarray],
    library_codes: dict[str, np.ndarray],
    library_weights: np.ndarray,
    library_names: list[str],
    halves_mask: dict[str, np.ndarray] | None = None,
) -> list[Keyframe]:
    """The automatic mode: each half of each keyframe gets its nearest library pose (eq. 6).

    Args:
        frames: ``(K,)`` keyframe frames.
        codes: half -> ``(T, c)`` codes of the take.
        library_codes: half -> ``(M, c)`` codes of the library poses on the target rig.
        library_weights: ``(M, m)``; ``library_names``: M names.
    """
    keyframes = []
    for f in np.asarray(frames, int):
        picks = {}
        for half in HALVES:
            if half not in codes:
                continue
            mask = None if halves_mask is None else halves_mask.get(half)
            best = propose(codes[half][f], library_codes[half], library_weights, 1, key_mask=mask)[
                0
            ]
            picks[half] = Pick(
                library_names[best], np.asarray(library_weights[best], np.float32), best
            )
        keyframes.append(Keyframe(int(f), picks))
    return keyframes


def take_auto_keyframes(inputs: SolveInputs, frames: np.ndarray | list[int]) -> list[Keyframe]:
    """:func:`auto_keyframes` at ``frames (K,)`` of a take's solve inputs (key halves masked)."""
    return auto_keyframes(
        frames,
        inputs.take_codes,
        inputs.library_codes,
        inputs.library_weights,
        inputs.library_names,
        inputs.half_masks(),
    )


def suggest_take_keyframes(
    inputs: SolveInputs, method: str = "uniform", per_second: float = 1.0
) -> list[Keyframe]:
    """:func:`suggest_keyframes` on a take's solve inputs (neutral-aware), each with its
    automatic picks (:func:`take_auto_keyframes`)."""
    frames = suggest_keyframes(
        inputs.take_codes, inputs.fps, method, per_second, inputs.neutral_codes()
    )
    return take_auto_keyframes(inputs, frames)


def proposals_for(
    frame: int,
    codes: dict[str, np.ndarray],
    library_codes: dict[str, np.ndarray],
    library_weights: np.ndarray,
    frames: list[float] | None = None,
    halves_mask: dict[str, np.ndarray] | None = None,
    count: int = 6,
    min_frame_gap: float = MIN_FRAME_GAP,
    min_weight_distance: float = MIN_WEIGHT_DISTANCE,
) -> dict[str, list[int]]:
    """Half -> up to ``count`` diverse library pose indices for take frame ``frame``."""
    return {
        half: propose(
            codes[half][frame],
            library_codes[half],
            library_weights,
            count,
            frames,
            min_frame_gap,
            min_weight_distance,
            None if halves_mask is None else halves_mask.get(half),
        )
        for half in codes
        if half in HALVES
    }


def take_proposals(inputs: SolveInputs, frame: int, count: int = 6) -> dict[str, list[int]]:
    """:func:`proposals_for` take frame ``frame`` of a take's solve inputs (key halves
    masked, library frames spread)."""
    return proposals_for(
        frame,
        inputs.take_codes,
        inputs.library_codes,
        inputs.library_weights,
        inputs.library_frames,
        inputs.half_masks(),
        count,
    )


def save_keyframes(path: str | Path, key_names: list[str], keyframes: list[Keyframe]) -> Path:
    """Write keyframes as versioned JSON, atomically."""
    entries = []
    for kf in sorted(keyframes, key=lambda k: k.frame):
        entry: dict = {"frame": int(kf.frame)}
        for half, pick in kf.picks.items():
            entry[half] = {
                "pose": pick.pose,
                "index": int(pick.index),
                "weights": {
                    k: round(float(w), 5)
                    for k, w in zip(key_names, pick.weights, strict=True)
                    if w != 0
                },
            }
        entries.append(entry)
    return write_json(
        path,
        {
            "format": KEYFRAMES_FORMAT,
            "version": KEYFRAMES_VERSION,
            "key_names": list(key_names),
            "keyframes": entries,
        },
    )


def load_keyframes(path: str | Path, key_names: list[str]) -> list[Keyframe]:
    """Read keyframes for a rig with ``key_names``; unknown keys are an error naming them."""
    data = read_json(path, KEYFRAMES_FORMAT, KEYFRAMES_VERSION, KEYFRAMES_FIX, hand_written=True)
    col = {k: i for i, k in enumerate(key_names)}
    out = []
    try:
        for entry in data.get("keyframes", []):
            picks = {}
            for half in HALVES:
                if half not in entry:
                    continue
                weights = np.zeros(len(key_names), np.float32)
                for key, value in entry[half].get("weights", {}).items():
                    if key not in col:
                        raise KeyframeError(
                            f"{path}: keyframe at frame {entry['frame']} sets {key!r}, which "
                            "the target rig does not have; use keyframes made for this rig"
                        )
                    weights[col[key]] = float(value)
                if not np.isfinite(weights).all():
                    raise ValueError("weights that are not finite")
                picks[half] = Pick(
                    str(entry[half].get("pose", "")), weights, int(entry[half].get("index", -1))
                )
            out.append(Keyframe(int(entry["frame"]), picks))
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        if isinstance(exc, KeyframeError):
            raise
        reason = f"a keyframe entry with {type(exc).__name__}: {exc}"
        raise damaged(path, reason, KEYFRAMES_FIX) from exc
    return out
