"""A ground-truth performance for bench_groundtruth.py: per-frame shape-key weights and
head rotation, built from real captures (pure numpy).

A :class:`Performance` is a timeline of segments at :data:`FPS`, each labelled:

- ``replay:<clip>``: the weights (and the head rotation) ``fpc capture`` read from a real
  recording, resampled to :data:`FPS`, the busiest window of each clip; a small dead zone
  (:data:`DEAD_ZONE`) puts keys at rest at exactly 0;
- ``head:<axis>``: the head turns 0 -> +A -> 0 -> -A -> 0 (yaw 30, pitch 20, roll 15
  degrees, and all three at once) while the face replays another window of a clip;
- ``gaze:<direction>``: the eyes look left, right, up, down, ... (eyeLook keys) and back;
- ``blinks``: 3-frame blinks on a still face;
- ``sweep:<key>``: one key 0 -> 1 -> 0, alone.

Head angles are (yaw, pitch, roll) degrees in the camera frame of
:mod:`core.take.head_pose` (``fpc_addon/render/turned_head.py: camera_rotation``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

FPS = 25.0
DEAD_ZONE = 0.02
HEAD_LIMITS = (30.0, 20.0, 15.0)  # yaw, pitch, roll degrees
BLINK = (1.0, 1.0, 1.0)  # a 3-frame blink
GAZE_PEAK = 0.8
# Directions: (horizontal, vertical) in [-1, 1]; + towards the subject's left, + up.
GAZE_DIRECTIONS: dict[str, tuple[float, float]] = {
    "left": (1.0, 0.0),
    "right": (-1.0, 0.0),
    "up": (0.0, 1.0),
    "down": (0.0, -1.0),
    "up-right": (-0.7, 0.7),
    "down-left": (0.7, -0.7),
}


@dataclass
class Source:
    """A real capture: weights ``(T, m)`` in ``key_names`` order at ``fps``, and the head
    rotation ``(T, 3)`` degrees relative to the take's median head (or None)."""

    name: str
    key_names: list[str]
    weights: np.ndarray
    fps: float
    head_euler: np.ndarray | None = None


@dataclass
class Plan:
    """Frame counts of a performance (at :data:`FPS`)."""

    replay_frames: int = 48  # per source clip
    head_axes: tuple[str, ...] = ("yaw", "pitch", "roll", "all")
    head_frames: int = 30  # per head segment
    gaze_directions: tuple[str, ...] = tuple(GAZE_DIRECTIONS)
    gaze_frames: int = 8  # per direction
    blinks: int = 3
    sweep_frames: int = 9  # per key: 0 -> 1 -> 0 (odd: the peak is 1)
    sweep_every: int = 1  # sweep every n-th key only


QUICK_PLAN = Plan(
    replay_frames=32,
    head_axes=("yaw", "all"),
    head_frames=24,
    gaze_directions=("left", "up", "down-left"),
    gaze_frames=8,
    blinks=2,
    sweep_frames=7,
    sweep_every=6,
)


@dataclass
class Performance:
    """Truth weights ``(T, m)`` (``key_names`` order), head rotation ``(T, 3)`` degrees and
    the segments ``(label, start, stop)``."""

    key_names: list[str]
    weights: np.ndarray
    euler: np.ndarray
    segments: list[tuple[str, int, int]] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.weights)

    def labels(self) -> np.ndarray:
        """``(T,)`` the segment kind of each frame (``replay``, ``head``, ...)."""
        out = np.full(len(self), "", dtype=object)
        for label, a, b in self.segments:
            out[a:b] = label.split(":")[0]
        return out

    def save(self, path: str | Path) -> None:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        np.savez(
            path,
            key_names=np.array(self.key_names),
            weights=self.weights.astype(np.float32),
            euler=self.euler.astype(np.float32),
            segment_labels=np.array([s[0] for s in self.segments]),
            segment_bounds=np.array([s[1:] for s in self.segments], np.int64).reshape(-1, 2),
        )

    @classmethod
    def load(cls, path: str | Path) -> Performance:
        with np.load(path, allow_pickle=False) as d:
            segments = [
                (str(lab), int(a), int(b))
                for lab, (a, b) in zip(d["segment_labels"], d["segment_bounds"], strict=True)
            ]
            return cls([str(k) for k in d["key_names"]], d["weights"].astype(np.float32),
                       d["euler"].astype(np.float64), segments)  # fmt: skip

    def same_as(self, other: Performance) -> bool:
        """Whether both hold the same animation (to float32 precision)."""
        return (
            self.key_names == other.key_names
            and self.weights.shape == other.weights.shape
            and np.allclose(self.weights, other.weights, atol=1e-6)
            and np.allclose(self.euler, other.euler, atol=1e-4)
        )


def resample(values: np.ndarray, fps_from: float, fps_to: float = FPS) -> np.ndarray:
    """``values (T, ...)`` at ``fps_from`` linearly interpolated to ``fps_to``."""
    values = np.asarray(values, np.float64)
    if len(values) < 2 or abs(fps_from - fps_to) < 1e-6:
        return values.copy()
    t_from = np.arange(len(values)) / fps_from
    t_to = np.arange(int(np.floor(t_from[-1] * fps_to)) + 1) / fps_to
    flat = values.reshape(len(values), -1)
    out = np.stack([np.interp(t_to, t_from, flat[:, j]) for j in range(flat.shape[1])], 1)
    return out.reshape((len(t_to), *values.shape[1:]))


def dead_zone(weights: np.ndarray, zone: float = DEAD_ZONE) -> np.ndarray:
    """``(w - zone) / (1 - zone)`` clipped to [0, 1]: rest keys at exactly 0, 1 stays 1."""
    return np.clip((np.asarray(weights, np.float64) - zone) / (1.0 - zone), 0.0, 1.0)


def busiest_window(weights: np.ndarray, length: int, skip: int = 0, step: int = 4) -> int:
    """Start of the ``length``-frame window (from ``skip`` on) whose keys vary the most
    (the sum over keys of their standard deviation in the window)."""
    w = np.asarray(weights, np.float64)
    last = len(w) - length
    if last <= skip:
        return max(min(skip, last), 0)
    starts = range(skip, last + 1, step)
    activity = [w[s : s + length].std(0).sum() for s in starts]
    return int(list(starts)[int(np.argmax(activity))])


def triangle(length: int) -> np.ndarray:
    """``(length,)`` 0 -> 1 -> 0, peak 1 in the middle, both ends 0."""
    if length < 3:
        return np.ones(length)
    return 1.0 - np.abs(np.linspace(-1.0, 1.0, length))


def plateau(length: int, ramp: int = 3) -> np.ndarray:
    """``(length,)`` 0 -> 1 over ``ramp`` frames, held, back to 0 (ends at 0)."""
    x = np.ones(length)
    r = np.linspace(0.0, 1.0, ramp + 1)[:-1]
    x[:ramp] = r[: min(ramp, length)]
    x[-ramp:] = r[::-1][-min(ramp, length) :]
    return x


def gaze_key_weights(h: float, v: float) -> dict[str, float]:
    """ARKit eyeLook keys for gaze ``h`` (+ towards the subject's left), ``v`` (+ up), in
    [-1, 1]; also the gaze set of ``bench_head_pose.py``."""
    w: dict[str, float] = {}
    if h > 0:
        w.update({"eyeLookOut_L": h, "eyeLookIn_R": h})
    elif h < 0:
        w.update({"eyeLookIn_L": -h, "eyeLookOut_R": -h})
    if v > 0:
        w.update({"eyeLookUp_L": v, "eyeLookUp_R": v})
    elif v < 0:
        w.update({"eyeLookDown_L": -v, "eyeLookDown_R": -v})
    return w


def head_curve(axis: str, length: int) -> np.ndarray:
    """``(length, 3)`` degrees: 0 -> +A -> 0 -> -A -> 0 (one sine period) on ``axis``
    (``yaw``, ``pitch``, ``roll``, or ``all``: all three at 0.7 of their limits)."""
    s = np.sin(np.linspace(0.0, 2.0 * np.pi, length))
    out = np.zeros((length, 3))
    if axis == "all":
        out[:] = s[:, None] * 0.7 * np.array(HEAD_LIMITS) * np.array([1.0, -1.0, 1.0])
    else:
        j = ("yaw", "pitch", "roll").index(axis)
        out[:, j] = s * HEAD_LIMITS[j]
    return out


def sweep_keys(key_names: list[str]) -> list[str]:
    """The keys that get a sweep of their own: all but the eyeLook keys (the gaze
    segments move those)."""
    return [k for k in key_names if not k.lower().startswith("eyelook")]


def _source_weights(src: Source, key_names: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """The source's weights in ``key_names`` order at :data:`FPS` (dead zone applied) and
    its head rotation (clipped to the limits; zeros without one)."""
    cols = [src.key_names.index(k) if k in src.key_names else -1 for k in key_names]
    w = np.asarray(src.weights, np.float64)
    w = np.stack([w[:, c] if c >= 0 else np.zeros(len(w)) for c in cols], 1)
    w = dead_zone(resample(w, src.fps))
    if src.head_euler is None:
        head = np.zeros((len(w), 3))
    else:
        head = resample(np.asarray(src.head_euler, np.float64), src.fps)[: len(w)]
        head = np.clip(head - np.median(head, 0), -np.array(HEAD_LIMITS), HEAD_LIMITS)
    return w, head


def build_performance(
    key_names: list[str],
    sources: list[Source],
    plan: Plan | None = None,
    swept: list[str] | None = None,
    seed: int = 0,
) -> Performance:
    """The timeline of the module doc: replay of every source, head segments (over other
    windows of the sources), gaze, blinks and a sweep of each key in ``swept`` (default
    :func:`sweep_keys`). Keys missing from a source stay 0 in its replay."""
    plan = plan or Plan()
    rng = np.random.default_rng(seed)
    m = len(key_names)
    index = {k: j for j, k in enumerate(key_names)}
    pieces: list[tuple[str, np.ndarray, np.ndarray]] = []
    converted = [(s.name, *_source_weights(s, key_names)) for s in sources]
    used: dict[str, int] = {}
    for name, w, head in converted:
        n = min(plan.replay_frames, len(w))
        a = busiest_window(w, n, skip=min(5, max(len(w) - n, 0)))
        used[name] = a + n
        pieces.append((f"replay:{name}", w[a : a + n], head[a : a + n]))
    for i, axis in enumerate(plan.head_axes):
        if converted:
            name, w, _ = converted[i % len(converted)]
            n = plan.head_frames
            a = used[name] if used[name] + n <= len(w) else busiest_window(w, min(n, len(w)))
            face = w[a : a + n]
            if len(face) < n:  # a short clip: hold its last frame
                face = np.concatenate([face, np.repeat(face[-1:], n - len(face), 0)])
        else:
            face = np.zeros((plan.head_frames, m))
        pieces.append((f"head:{axis}", face, head_curve(axis, plan.head_frames)))
    for direction in plan.gaze_directions:
        h, v = GAZE_DIRECTIONS[direction]
        w = np.zeros((plan.gaze_frames, m))
        curve = plateau(plan.gaze_frames)
        for key, value in gaze_key_weights(h * GAZE_PEAK, v * GAZE_PEAK).items():
            if key in index:
                w[:, index[key]] = value * curve
        pieces.append((f"gaze:{direction}", w, np.zeros((plan.gaze_frames, 3))))
    if plan.blinks:
        gap = 6
        n = plan.blinks * (len(BLINK) + gap) + gap
        w = np.zeros((n, m))
        for b in range(plan.blinks):
            start = gap + b * (len(BLINK) + gap) + int(rng.integers(0, 2))
            for key in ("eyeBlink_L", "eyeBlink_R"):
                if key in index:
                    w[start : start + len(BLINK), index[key]] = BLINK
        pieces.append(("blinks", w, np.zeros((n, 3))))
    for key in (sweep_keys(key_names) if swept is None else swept)[:: plan.sweep_every]:
        w = np.zeros((plan.sweep_frames, m))
        w[:, index[key]] = triangle(plan.sweep_frames)
        pieces.append((f"sweep:{key}", w, np.zeros((plan.sweep_frames, 3))))
    segments, start = [], 0
    for label, w, _ in pieces:
        segments.append((label, start, start + len(w)))
        start += len(w)
    weights = np.concatenate([p[1] for p in pieces]) if pieces else np.zeros((0, m))
    euler = np.concatenate([p[2] for p in pieces]) if pieces else np.zeros((0, 3))
    return Performance(list(key_names), weights.astype(np.float32), euler, segments)


def split_sweeps(keys: list[str], parts: int, part: int) -> list[str]:
    """Every ``parts``-th key from ``part`` on: the sweeps of one of ``parts`` renders,
    so that the renders together sweep every key once."""
    return keys[part::parts]
