"""Scores of a solved animation against its ground truth (pure numpy; bench_groundtruth.py).

Inputs are weights ``(T, m)`` in one key order (truth and solved), optionally head
rotations ``(T, 3)`` degrees (yaw, pitch, roll) and the indices where one rendered take
ends and the next begins (``breaks``: the time differences of the jitter never cross
them). Every figure is a plain float (NaN where it is undefined), so a report is JSON.

- A key **moves** when its truth's standard deviation exceeds :data:`MOVING_STD`. Per
  moving key: Pearson r (0 where the solve holds the key constant) and weight MAE. Per group (:data:`GROUPS`): the median of its
  moving keys' r and MAE.
- **Weight error**: MAE over all keys and frames, and its ratio to the all-neutral
  baseline's (the mean of the truth).
- **False activation**: the mean solved weight over the (frame, key) entries where the
  truth is 0 (at most :data:`ZERO`).
- **Head pose**: mean absolute error per axis after removing the median offset of the
  solved angles from the truth (a capture's angles are relative to its median head).
- **Jitter**: RMS of the second time difference of the weights, solved and truth.
- **Fast events kept** (:func:`fast_events`): the peak of each short blink and the
  depth of each short lip closure in the truth, against the solve's at the same frames.
- **Landmark ceiling** (:func:`linear_read`): what the take's landmarks carry at all. A
  ridge regression from each frame's landmark motion to the true weights, trained on the
  other actors' renders (leave one actor out), is scored like a solve. No solve that
  reads only these landmarks linearly should be expected to do better.
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Sequence

import numpy as np

MOVING_STD = 0.02
ZERO = 1e-6
AXES = ("yaw", "pitch", "roll")

# Group name -> what a key's name starts with (ARKit base names, either side style).
GROUPS: dict[str, tuple[str, ...]] = {
    "brows": ("brow",),
    "lids": ("eyeblink", "eyesquint", "eyewide"),
    "gaze": ("eyelook",),
    "cheeks/nose": ("cheek", "nosesneer"),
    "jaw": ("jaw",),
    "lips": ("mouth",),
}

# The bars of issue 18: (label, report field, comparison, threshold).
BARS: tuple[tuple[str, str, str, float], ...] = (
    ("median per-key r", "median_r", ">=", 0.85),
    ("every group's median r", "min_group_r", ">=", 0.70),
    ("weight error / all-neutral", "mae_ratio", "<=", 1 / 3),
    ("false activation", "false_activation", "<=", 0.02),
    ("head pose mean error, yaw (deg)", "head_mae_yaw", "<=", 2.0),
    ("head pose mean error, pitch (deg)", "head_mae_pitch", "<=", 2.0),
    ("head pose mean error, roll (deg)", "head_mae_roll", "<=", 2.0),
)

# Ridge of the landmark ceiling's regression, per frame and unit of feature variance: the
# best of 1e-7..0.3 on the four default renders (median r 0.53..0.63, docs/benchmarks.md).
LINEAR_READ_RIDGE = 0.03

# ARKit keys whose Left/Right is a direction, not a side of the face.
DIRECTION_KEYS = ("mouthleft", "mouthright", "jawleft", "jawright")


def split_side(name: str) -> tuple[str, str | None]:
    """``(base, side)`` as :func:`core.solve.gaze.split_side` (base lower-cased without
    separators, side "L", "R" or None), except that ``mouthLeft`` / ``jawRight`` name a
    direction: ``("mouthleft", None)``, where gaze's reads ``("mouth", "L")``."""
    from fpc.core.solve.gaze import split_side as gaze_split_side

    plain = re.sub(r"[_.\- ]", "", name).lower()
    if plain in DIRECTION_KEYS:
        return plain, None
    return gaze_split_side(name)


def match_names(names: Iterable[str], target_names: Iterable[str]) -> dict[str, str]:
    """Each of ``names`` -> the target key with the same base and side (absent if none)."""
    table: dict[tuple[str, str | None], str] = {}
    for name in target_names:
        table.setdefault(split_side(name), name)
    return {n: table[split_side(n)] for n in names if split_side(n) in table}


def group_of(name: str) -> str | None:
    """The :data:`GROUPS` name of a key, None for keys in no group."""
    base = split_side(name)[0]
    for group, prefixes in GROUPS.items():
        if base.startswith(prefixes):
            return group
    return None


def pearson(a: np.ndarray, b: np.ndarray) -> float:
    """Pearson r of two series; NaN when either is constant (or there are < 2 values)."""
    a, b = np.asarray(a, np.float64).ravel(), np.asarray(b, np.float64).ravel()
    if len(a) < 2 or a.std() < 1e-12 or b.std() < 1e-12:
        return float("nan")
    return float(np.corrcoef(a, b)[0, 1])


def _moving_r(truth: np.ndarray, solved: np.ndarray) -> float:
    """r of a key that moves in the truth: 0 where the solve holds it constant (it does
    not follow at all), so it is counted, not left out of the medians."""
    r = pearson(truth, solved)
    return r if np.isfinite(r) else 0.0


def _median(values: Sequence[float]) -> float:
    v = np.asarray([x for x in values if np.isfinite(x)], np.float64)
    return float(np.median(v)) if len(v) else float("nan")


def jitter(weights: np.ndarray, breaks: Sequence[int] = ()) -> float:
    """RMS of the second time difference of ``weights (T, m)``, within each piece between
    ``breaks`` (frame indices where a new take starts)."""
    w = np.asarray(weights, np.float64)
    edges = [0, *sorted(int(b) for b in breaks if 0 < b < len(w)), len(w)]
    diffs = [
        np.diff(w[a:b], n=2, axis=0)
        for a, b in zip(edges[:-1], edges[1:], strict=True)
        if b - a > 2
    ]
    if not diffs:
        return float("nan")
    d = np.concatenate(diffs)
    return float(np.sqrt(np.mean(d**2)))


# A fast event lasts at most this many frames either side of its extreme frame (3-frame
# blinks, plosive lip closures at 25 fps), and stands out of its surroundings on both
# sides by at least its depth in the truth: a blink by 0.3, a lip closure in speech by 0.1
# (the replayed captures open the jaw to 0.1-0.4 between closures).
EVENT_HALF_WIDTH = 4
EVENT_DEPTHS = {"blinks": 0.3, "closures": 0.1}


def _pieces(n: int, breaks: Sequence[int]) -> list[tuple[int, int]]:
    edges = [0, *sorted(int(b) for b in breaks if 0 < b < n), n]
    return list(zip(edges[:-1], edges[1:], strict=True))


def _event_depths(
    t: np.ndarray, s: np.ndarray, sign: float, depth: float, breaks: Sequence[int]
) -> list[tuple[float, float]]:
    """Fast events of one key: frames where ``sign * t`` is a peak (the highest within 2
    frames) that rises above the lowest of the :data:`EVENT_HALF_WIDTH` frames before
    and of those after by ``depth`` or more. Returns each event's ``(truth depth, solved
    depth)``: its peak over its surroundings, in the truth and in the solve."""
    out = []
    h = EVENT_HALF_WIDTH
    for a, b in _pieces(len(t), breaks):
        x, y = sign * t[a:b], sign * s[a:b]
        last = -h
        for i in range(h, len(x) - h):
            if x[i] < x[i - 2 : i + 3].max() or i - last <= 2:  # a plateau counts once
                continue
            around_t = max(x[i - h : i].min(), x[i + 1 : i + h + 1].min())
            if x[i] - around_t < depth:
                continue
            around_s = max(y[i - h : i].min(), y[i + 1 : i + h + 1].min())
            out.append((x[i] - around_t, y[i] - around_s))
            last = i
    return out


def fast_events(
    truth: np.ndarray, solved: np.ndarray, names: Sequence[str], breaks: Sequence[int] = ()
) -> dict[str, dict]:
    """Short blinks (peaks of each eyeBlink key) and short lip closures (dips of jawOpen)
    of the truth, and how deep the solve makes them at the same frames: ``{"blinks":
    {count, truth_depth, solved_depth, kept}, "closures": {...}}``, the depths averaged
    over the events (NaN without any); ``kept`` is the solve's mean depth over the
    truth's (1: every event as deep as the truth)."""
    t = np.asarray(truth, np.float64)
    s = np.asarray(solved, np.float64)
    base = [split_side(n)[0].lower() for n in names]
    out = {}
    for label, key, sign in (("blinks", "eyeblink", 1.0), ("closures", "jawopen", -1.0)):
        depths = [
            pair
            for j, b in enumerate(base)
            if b == key
            for pair in _event_depths(t[:, j], s[:, j], sign, EVENT_DEPTHS[label], breaks)
        ]
        dt, ds = np.mean(depths, 0) if depths else (float("nan"), float("nan"))
        out[label] = {
            "count": len(depths),
            "truth_depth": float(dt),
            "solved_depth": float(ds),
            "kept": float(ds / dt) if depths else float("nan"),
        }
    return out


def head_pose_errors(truth: np.ndarray, solved: np.ndarray) -> dict[str, float]:
    """Mean absolute error per axis (degrees) after removing the median of ``solved -
    truth`` per axis; also that offset and the error before removing it."""
    t, s = np.asarray(truth, np.float64), np.asarray(solved, np.float64)
    ok = np.isfinite(t).all(1) & np.isfinite(s).all(1)
    out: dict[str, float] = {}
    for j, axis in enumerate(AXES):
        if not ok.any():
            out[f"head_mae_{axis}"] = out[f"head_offset_{axis}"] = float("nan")
            continue
        diff = s[ok, j] - t[ok, j]
        offset = float(np.median(diff))
        out[f"head_mae_{axis}"] = float(np.mean(np.abs(diff - offset)))
        out[f"head_offset_{axis}"] = offset
        out[f"head_r_{axis}"] = pearson(t[ok, j], s[ok, j])
    return out


def score(
    truth: np.ndarray,
    solved: np.ndarray,
    names: Sequence[str],
    truth_euler: np.ndarray | None = None,
    solved_euler: np.ndarray | None = None,
    breaks: Sequence[int] = (),
) -> dict:
    """Every figure of the module doc for ``solved`` against ``truth`` (both ``(T, m)`` in
    the order of ``names``); head pose when both eulers are given."""
    t = np.asarray(truth, np.float64)
    s = np.asarray(solved, np.float64)
    if t.shape != s.shape or t.ndim != 2 or t.shape[1] != len(names):
        raise ValueError(f"truth {t.shape} and solved {s.shape} do not match {len(names)} keys")
    per_key: dict[str, dict] = {}
    for j, name in enumerate(names):
        std = float(t[:, j].std())
        per_key[name] = {
            "group": group_of(name),
            "moves": std > MOVING_STD,
            "truth_std": std,
            "r": _moving_r(t[:, j], s[:, j]) if std > MOVING_STD else float("nan"),
            "mae": float(np.mean(np.abs(s[:, j] - t[:, j]))),
            "truth_mean": float(t[:, j].mean()),
            "solved_mean": float(s[:, j].mean()),
        }
    groups: dict[str, dict] = {}
    for group in GROUPS:
        moving = [k for k, v in per_key.items() if v["group"] == group and v["moves"]]
        groups[group] = {
            "keys": len(moving),
            "median_r": _median([per_key[k]["r"] for k in moving]),
            "median_mae": _median([per_key[k]["mae"] for k in moving]),
        }
    zero = t <= ZERO
    mae = float(np.mean(np.abs(s - t)))
    neutral = float(np.mean(np.abs(t)))
    report = {
        "frames": int(len(t)),
        "keys": len(names),
        "moving_keys": int(sum(v["moves"] for v in per_key.values())),
        "median_r": _median([v["r"] for v in per_key.values()]),
        "min_group_r": min(
            (g["median_r"] for g in groups.values() if np.isfinite(g["median_r"])),
            default=float("nan"),
        ),
        "mae": mae,
        "neutral_mae": neutral,
        "mae_ratio": mae / neutral if neutral > 0 else float("nan"),
        "false_activation": float(s[zero].mean()) if zero.any() else float("nan"),
        "zero_entries": float(zero.mean()),
        "jitter": jitter(s, breaks),
        "truth_jitter": jitter(t, breaks),
        "groups": groups,
        "per_key": per_key,
    }
    report["fast_events"] = fast_events(t, s, names, breaks)
    report["jitter_ratio"] = (
        report["jitter"] / report["truth_jitter"] if report["truth_jitter"] > 0 else float("nan")
    )
    if truth_euler is not None and solved_euler is not None:
        report.update(head_pose_errors(truth_euler, solved_euler))
    return report


def bars(report: dict) -> list[dict]:
    """The issue's bars against ``report`` (from :func:`score`): label, value, threshold and
    whether it passes (a NaN or absent value fails)."""
    out = []
    for label, field, op, threshold in BARS:
        value = float(report.get(field, float("nan")))
        ok = bool(np.isfinite(value) and (value >= threshold if op == ">=" else value <= threshold))
        out.append({"bar": label, "field": field, "value": value, "op": op,
                    "threshold": threshold, "pass": ok})  # fmt: skip
    return out


def linear_read(
    features: np.ndarray,
    truth: np.ndarray,
    groups: Sequence[object],
    ridge: float = LINEAR_READ_RIDGE,
) -> np.ndarray:
    """Weights ``(T, m)`` in [0, 1] predicted for each frame of ``features (T, F)`` by a
    ridge regression (with intercept) to ``truth (T, m)`` fitted on the frames of the
    other ``groups`` (one label per frame, e.g. the actor): leave one group out. The
    ridge is ``ridge * frames * mean feature variance``, so it does not depend on the
    features' units. A single group has nothing to train on: ValueError."""
    x = np.asarray(features, np.float64)
    y = np.asarray(truth, np.float64)
    g = np.asarray(groups)
    if x.ndim != 2 or y.ndim != 2 or len(x) != len(y) or len(g) != len(x):
        raise ValueError(f"features {x.shape}, truth {y.shape} and {len(g)} groups disagree")
    labels = list(dict.fromkeys(g.tolist()))
    if len(labels) < 2:
        raise ValueError("a leave-one-group-out read needs at least two groups")
    out = np.zeros_like(y)
    for label in labels:
        test = g == label
        xt, yt = x[~test], y[~test]
        mu, ym = xt.mean(0), yt.mean(0)
        xc = xt - mu
        lam = ridge * len(xt) * max(float(xc.var(0).mean()), 1e-12)
        coef = np.linalg.solve(xc.T @ xc + lam * np.eye(x.shape[1]), xc.T @ (yt - ym))
        out[test] = (x[test] - mu) @ coef + ym
    return np.clip(out, 0.0, 1.0)
