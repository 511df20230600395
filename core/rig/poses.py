"""Pose libraries and the paper's training-pose augmentation (Sec. 4.3).

A pose is a vector of shape-key weights in [0, 1] in a rig's key order; a library is
``(n, m)`` float32 weights with a name per pose.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from ..common.fileio import atomic_write_text
from .spec import RigSpec, split_side

POSES_FORMAT = "fpc-poses"
POSES_VERSION = 1


class PoseLibraryError(ValueError):
    """A pose library that cannot be read or does not fit the rig."""


@dataclass
class PoseLibrary:
    """Named poses: ``weights`` is ``(n, m)`` float32 in [0, 1] over ``key_names``.

    ``frames`` optionally gives each pose's frame in the source animation (Action),
    used to keep proposals from nearly the same time apart.
    """

    names: list[str]
    key_names: list[str]
    weights: np.ndarray
    source: str = ""
    frames: list[float] | None = None

    def __post_init__(self) -> None:
        self.weights = np.asarray(self.weights, dtype=np.float32)
        n, m = len(self.names), len(self.key_names)
        if self.weights.shape != (n, m):
            raise PoseLibraryError(
                f"pose library {self.source or ''}: weights have shape {self.weights.shape}, "
                f"expected ({n}, {m})"
            )

    def __len__(self) -> int:
        return len(self.names)

    def for_rig(self, rig_keys: list[str]) -> tuple[PoseLibrary, list[str]]:
        """Re-map columns to ``rig_keys``; returns the library and the unmatched keys.

        Library keys are matched to rig keys by :func:`match_key_names` (exact name,
        then naming style: ``eyeBlink_L`` drives ``eyeBlinkLeft``). Where several
        library keys drive one rig key (``browInnerUp_L`` and ``_R`` on a rig with one
        ``browInnerUp``) the larger weight wins. Rig keys the library never mentions
        get weight 0. The second return value lists library keys that match no rig
        key, so callers can report them.
        """
        rig_keys = list(rig_keys)
        mapping = match_key_names(self.key_names, rig_keys)
        unknown = [n for n in self.key_names if n not in mapping]
        rig_col = {k: i for i, k in enumerate(rig_keys)}
        out = np.zeros((len(self), len(rig_keys)), dtype=np.float32)
        for j, name in enumerate(self.key_names):
            for target in mapping.get(name, ()):
                i = rig_col[target]
                out[:, i] = np.maximum(out[:, i], self.weights[:, j])
        # Poses that only moved unknown keys become neutral; keep them (a neutral pose is
        # useful) but they are visible in the report through ``unknown``.
        frames = list(self.frames) if self.frames is not None else None
        return PoseLibrary(list(self.names), rig_keys, out, self.source, frames), unknown

    def moved_keys(self) -> list[str]:
        """The keys some pose sets above 0, in the library's key order."""
        moved = (self.weights > 0).any(axis=0)
        return [k for k, m in zip(self.key_names, moved, strict=True) if m]

    def only(self, keys: list[str]) -> PoseLibrary:
        """The same poses over ``keys`` only (a subset of :attr:`key_names`)."""
        col = {k: j for j, k in enumerate(self.key_names)}
        missing = [k for k in keys if k not in col]
        if missing:
            raise PoseLibraryError(f"pose library {self.source}: no keys {', '.join(missing)}")
        frames = list(self.frames) if self.frames is not None else None
        weights = self.weights[:, [col[k] for k in keys]]
        return PoseLibrary(list(self.names), list(keys), weights, self.source, frames)

    def to_json(self) -> str:
        """Serialise in the versioned JSON format (only non-zero weights are written)."""
        poses = []
        for i, name in enumerate(self.names):
            entry = {
                "name": name,
                "weights": {
                    k: round(float(w), 4)
                    for k, w in zip(self.key_names, self.weights[i], strict=True)
                    if w != 0
                },
            }
            if self.frames is not None:
                entry["frame"] = self.frames[i]
            poses.append(entry)
        return json.dumps(
            {
                "format": POSES_FORMAT,
                "version": POSES_VERSION,
                "key_names": self.key_names,
                "poses": poses,
            },
            indent=1,
        )

    def save(self, path: str | Path) -> None:
        """Write the library as JSON atomically."""
        atomic_write_text(path, self.to_json())


def match_key_names(library_keys: list[str], rig_keys: list[str]) -> dict[str, list[str]]:
    """Map each library key to the rig key(s) it drives, whatever the naming style.

    In order: the exact name; the same base and side in another style (``jawOpen`` ->
    ``jaw_open``, ``eyeBlink_L`` -> ``eyeBlinkLeft`` / ``eyeBlink.L`` / ``L_eyeBlink``,
    case-insensitive); a sided key onto the rig's centre key (``browInnerUp_L`` ->
    ``browInnerUp``); a centre key onto both sides (``cheekPuff`` -> ``cheekPuff_L``,
    ``cheekPuff_R``). Library keys that match nothing are left out of the result.
    """
    rig_keys = list(rig_keys)
    exact = set(rig_keys)
    by_form: dict[tuple[str, str | None], list[str]] = {}
    by_base: dict[str, list[str]] = {}
    for key in rig_keys:
        base, side = split_side(key)
        by_form.setdefault((base, side), []).append(key)
        by_base.setdefault(base, []).append(key)
    mapping: dict[str, list[str]] = {}
    for key in library_keys:
        if key in exact:
            mapping[key] = [key]
            continue
        base, side = split_side(key)
        same = by_form.get((base, side), [])
        if len(same) == 1:
            mapping[key] = same
        elif side is not None and len(by_base.get(base, [])) == 1 and (base, None) in by_form:
            # The rig has one unsided key of this base and no sided ones.
            mapping[key] = by_form[(base, None)]
        elif side is None:
            left, right = by_form.get((base, "L"), []), by_form.get((base, "R"), [])
            if len(left) == 1 and len(right) == 1:
                mapping[key] = [left[0], right[0]]
    return mapping


def library_from_dict(data: dict, source: str) -> PoseLibrary:
    """Build a library from the parsed JSON format; clear errors name ``source``."""
    if not isinstance(data, dict) or data.get("format") != POSES_FORMAT:
        raise PoseLibraryError(
            f'{source}: not an FPC pose library (expected "format": "{POSES_FORMAT}")'
        )
    version = data.get("version")
    if version != POSES_VERSION:
        raise PoseLibraryError(
            f"{source}: pose library version {version!r} is not supported "
            f"(this FPC reads version {POSES_VERSION}); re-export it with this FPC"
        )
    poses = data.get("poses")
    if not isinstance(poses, list) or not poses:
        raise PoseLibraryError(f"{source}: the library has no poses")
    key_names = list(data.get("key_names") or [])
    for i, pose in enumerate(poses):
        if not isinstance(pose, dict) or not isinstance(pose.get("weights", {}), dict):
            raise PoseLibraryError(
                f'{source}: pose {i} must be an object with a "weights" object '
                "mapping shape-key names to values"
            )
        for key in pose.get("weights", {}):
            if key not in key_names:
                key_names.append(key)
    weights = np.zeros((len(poses), len(key_names)), dtype=np.float32)
    col = {k: i for i, k in enumerate(key_names)}
    names = []
    frames = []
    for i, pose in enumerate(poses):
        names.append(str(pose.get("name", f"pose_{i:03d}")))
        frames.append(float(pose["frame"]) if "frame" in pose else float(i))
        for key, value in pose.get("weights", {}).items():
            try:
                value = float(value)
            except (TypeError, ValueError):
                raise PoseLibraryError(
                    f"{source}: pose {names[-1]!r} sets {key} to {value!r}; weights must be numbers"
                ) from None
            if not 0.0 <= value <= 1.0:
                raise PoseLibraryError(
                    f"{source}: pose {names[-1]!r} sets {key} to {value}; weights must be in [0, 1]"
                )
            weights[i, col[key]] = value
    has_frames = any("frame" in p for p in poses)
    return PoseLibrary(names, key_names, weights, source, frames if has_frames else None)


def load_library(path: str | Path) -> PoseLibrary:
    """Read a pose library JSON file."""
    path = Path(path)
    if not path.is_file():
        raise PoseLibraryError(
            f"{path}: pose library file not found; check the path or pick another library"
        )
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise PoseLibraryError(f"{path}: not valid JSON ({exc})") from exc
    return library_from_dict(data, str(path))


def builtin_library() -> PoseLibrary:
    """The library shipped with FPC: 100+ named expressions over ARKit shape-key names."""
    text = resources.files(__package__).joinpath("data/builtin_poses.json").read_text("utf-8")
    return library_from_dict(json.loads(text), "builtin pose library")


def single_key_poses(keys: int) -> np.ndarray:
    """``(1 + keys, keys)`` float32 weights: the neutral, then each key alone at 1 (the
    poses a key basis is measured from)."""
    return np.vstack([np.zeros((1, keys), np.float32), np.eye(keys, dtype=np.float32)])


def augment(
    library: np.ndarray,
    rig: RigSpec,
    count: int,
    seed: int = 0,
    noise: float = 0.15,
    mirror_probability: float = 0.5,
) -> tuple[np.ndarray, list[dict]]:
    """Sample ``count`` training poses as in Sec. 4.3 of the paper.

    Two library poses are picked uniformly (with replacement), each is mirrored with
    ``mirror_probability``, the upper half of the first and lower half of the second
    are combined, U(-noise, noise) is added to every non-zero weight and the result is
    clamped to [0, 1].

    Args:
        library: ``(n, m)`` weights in the rig's key order.
        rig: gives the halves and mirror pairs.
    Returns:
        ``(count, m)`` float32 weights and one recipe per sample:
        ``{"upper": i, "lower": j, "mirror_upper": bool, "mirror_lower": bool}``.
    """
    library = np.asarray(library, dtype=np.float32)
    if library.ndim != 2 or library.shape[1] != rig.size:
        raise PoseLibraryError(
            f"pose library has shape {library.shape}, expected (n, {rig.size}) for this rig"
        )
    if len(library) == 0:
        raise PoseLibraryError("pose library is empty")
    if not 0.0 <= mirror_probability <= 1.0:
        raise ValueError("mirror_probability must be in [0, 1]")
    if noise < 0:
        raise ValueError("noise must be >= 0")
    rng = np.random.default_rng(seed)
    upper = rig.half_mask("upper")
    picks = rng.integers(0, len(library), size=(count, 2))
    flips = rng.random((count, 2)) < mirror_probability
    a = library[picks[:, 0]]
    b = library[picks[:, 1]]
    a = np.where(flips[:, :1], a[:, rig.mirror], a)
    b = np.where(flips[:, 1:], b[:, rig.mirror], b)
    combined = np.where(upper[None, :], a, b)
    jitter = rng.uniform(-noise, noise, size=combined.shape).astype(np.float32)
    noisy = np.where(combined != 0, combined + jitter, 0.0)
    samples = np.clip(noisy, 0.0, 1.0).astype(np.float32)
    recipes = [
        {
            "upper": int(picks[k, 0]),
            "lower": int(picks[k, 1]),
            "mirror_upper": bool(flips[k, 0]),
            "mirror_lower": bool(flips[k, 1]),
        }
        for k in range(count)
    ]
    return samples, recipes


def solved_keys(spec: RigSpec, library: PoseLibrary) -> tuple[RigSpec, PoseLibrary, list[str]]:
    """The rig's keys that a solve animates: those ``library`` (over the keys of ``spec``
    or some of them) moves. Returns the spec and the library over those keys, and the
    rig's other keys, which the solve leaves as they are: a key that no pose moves is no
    expression FPC looks for (a body-shape morph, a viseme made of other keys, a tongue),
    and keying it would overwrite the value the user gave it."""
    unknown = [k for k in library.key_names if k not in spec.key_names]
    if unknown:
        raise PoseLibraryError(
            f"pose library {library.source}: keys the rig lacks: {', '.join(unknown[:6])}"
        )
    moved = set(library.moved_keys())
    keys = [k for k in spec.key_names if k in moved]
    if not keys:
        raise PoseLibraryError(
            f"pose library {library.source}: no pose moves any of the rig's keys; use a "
            "library whose poses set the rig's shape keys"
        )
    left = [k for k in spec.key_names if k not in moved]
    return spec.subset(keys), library.only(keys), left
