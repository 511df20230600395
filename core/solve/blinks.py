"""Blinks kept: fast lid closures read from the lid gap, as a floor under eyeBlink.

The dense solve explains a closing lid by several keys at once (eyeBlink, eyeLookDown,
the brows) and its temporal filter rounds off what lasts 3 frames, so a full blink came
out at 0.3 on renders with known truth (docs/benchmarks.md, "Blinks kept"). A blink is
fast, though: the lid gap drops far below what it was a moment before. So each eye's
closure (1 - gap / rest gap) is compared with its median over the previous
:data:`WINDOW_S` seconds; the rise above it, mapped from :data:`FLOOR` (nothing) to
:data:`DEPTH` (weight 1), is the least eyeBlink of the frame's solve (before the
temporal filter, which keeps most of a 3-frame peak). Slow changes (a
squint, a look down, the head turning) move the median with them and add nothing.
The window looks back only, so the live solve reads the same values frame by frame.
"""

from __future__ import annotations

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view

# Chosen on the ground-truth renders and the 16 shared clips together, on both rigs
# (docs/benchmarks.md, "Blinks kept"). The face mesh reads a shut eye as 0.7-0.95
# closed, so a blink gives 0.4-0.75 before the filter; a shallower DEPTH (0.9) followed
# the renders' blinks better but the real clips' lid closure less.
WINDOW_S = 0.4  # the baseline: median closure over this many seconds before the frame
FLOOR = 0.2  # a rise in closure up to this adds nothing (lid noise, speech)
DEPTH = 1.2  # a rise this large would be weight 1

# ARKit names, in the order of the eyes in core.solve.gaze (subject's right, left).
BLINK_KEYS = ("eyeBlinkRight", "eyeBlinkLeft")


def lid_closure(openness: np.ndarray, rest_openness: np.ndarray) -> np.ndarray:
    """``(T, 2)`` closure of each eye: 0 at the rest gap, 1 shut, negative wider; from
    lid gaps ``openness (T, 2)`` and the rest face's ``rest_openness (2,)`` (eye widths,
    :func:`core.solve.gaze.eye_openness`). Frames without a face read 0."""
    gap = np.asarray(openness, np.float64)
    rest = np.asarray(rest_openness, np.float64).reshape(1, 2)
    with np.errstate(invalid="ignore", divide="ignore"):
        closure = 1.0 - gap / rest
    return np.nan_to_num(closure, nan=0.0, posinf=0.0, neginf=0.0)


def window_frames(fps: float, window_s: float = WINDOW_S) -> int:
    """Frames in the baseline window at ``fps`` (at least 2)."""
    return max(2, int(round(window_s * fps)))


def blink_floor(
    closure: np.ndarray,
    fps: float,
    history: np.ndarray | None = None,
    window_s: float = WINDOW_S,
    floor: float = FLOOR,
    depth: float = DEPTH,
) -> np.ndarray:
    """``(T, 2)`` least eyeBlink weight in [0, 1] of each frame of ``closure (T, 2)``
    (:func:`lid_closure`): its rise above the median of the frames before it, mapped
    from ``floor`` to ``depth``. ``history`` ``(n, 2)``: the closures just before the
    first frame (a live stream's past); without it the first frame stands in for them."""
    c = np.asarray(closure, np.float64).reshape(-1, 2)
    if not len(c):
        return np.zeros((0, 2), np.float32)
    n = window_frames(fps, window_s)
    before = np.zeros((0, 2)) if history is None else np.asarray(history, np.float64)
    past = np.vstack([before.reshape(-1, 2)[-n:], c])
    if len(past) < n + len(c):  # a short history: its first frame stands in for the rest
        past = np.vstack([np.repeat(past[:1], n + len(c) - len(past), axis=0), past])
    windows = sliding_window_view(past[:-1], n, axis=0)  # (T, 2, n): the n frames before
    baseline = np.median(windows, axis=-1)
    rise = c - baseline
    return np.clip((rise - floor) / (depth - floor), 0.0, 1.0).astype(np.float32)


def blink_weights(
    openness: np.ndarray, rest_openness: np.ndarray | None, fps: float
) -> dict[str, np.ndarray] | None:
    """ARKit eyeBlink name -> ``(T,)`` floor weights of a whole take (:func:`blink_floor`
    of :func:`lid_closure`), or None without a rest gap (no irises at the rest face)."""
    if rest_openness is None or not np.all(np.isfinite(rest_openness)):
        return None
    return named(blink_floor(lid_closure(openness, rest_openness), fps))


def named(floor: np.ndarray) -> dict[str, np.ndarray]:
    """``floor (T, 2)`` (:func:`blink_floor`) as ARKit eyeBlink name -> ``(T,)``."""
    return {name: floor[:, eye] for eye, name in enumerate(BLINK_KEYS)}
