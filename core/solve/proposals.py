"""Library-pose proposals for a keyframe: the nearest latent codes, kept diverse.

Library poses often come from an animation, where neighbouring frames are nearly the
same pose; six near-copies would waste the proposal grid. Candidates are therefore taken
in order of latent distance and one is skipped when an already accepted proposal lies
within ``min_frame_gap`` frames of it in the library animation (``PoseLibrary.frames``)
or within ``min_weight_distance`` of it in weight space (Euclidean distance over the
half's keys).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..common.fileio import atomic_save_npz, atomic_write_json, read_json
from ..expression.matching import pairwise_distances

PROPOSALS = 6
MIN_FRAME_GAP = 6.0
MIN_WEIGHT_DISTANCE = 0.15


def propose(
    code: np.ndarray,
    library_codes: np.ndarray,
    library_weights: np.ndarray,
    count: int = PROPOSALS,
    frames: list[float] | np.ndarray | None = None,
    min_frame_gap: float = MIN_FRAME_GAP,
    min_weight_distance: float = MIN_WEIGHT_DISTANCE,
    key_mask: np.ndarray | None = None,
) -> list[int]:
    """Indices of up to ``count`` diverse library poses, nearest first.

    Args:
        code: ``(c,)`` latent code of the keyframe (one half).
        library_codes: ``(M, c)`` codes of the library poses on the target rig.
        library_weights: ``(M, m)`` library weights.
        frames: ``(M,)`` frame of each pose in its source animation, or None.
        key_mask: ``(m,)`` bool, the keys of this half (all keys when None).
    """
    dist = pairwise_distances(np.asarray(code)[None], library_codes)[0]
    weights = np.asarray(library_weights, np.float64)
    if key_mask is not None:
        weights = weights[:, np.asarray(key_mask, bool)]
    frames_arr = None if frames is None else np.asarray(frames, np.float64)
    chosen: list[int] = []
    for j in np.argsort(dist, kind="stable"):
        j = int(j)
        if any(
            _too_close(j, k, weights, frames_arr, min_frame_gap, min_weight_distance)
            for k in chosen
        ):
            continue
        chosen.append(j)
        if len(chosen) == count:
            break
    return chosen


def _too_close(j, k, weights, frames, min_frame_gap, min_weight_distance) -> bool:
    if frames is not None and abs(frames[j] - frames[k]) < min_frame_gap:
        return True
    return float(np.linalg.norm(weights[j] - weights[k])) < min_weight_distance


def neutral_index(library_weights: np.ndarray, tolerance: float = 1e-6) -> int | None:
    """Index of the first all-zero (neutral) pose of ``library_weights (M, m)``, or None."""
    weights = np.asarray(library_weights)
    rest = np.flatnonzero(np.abs(weights).max(axis=1) <= tolerance) if len(weights) else []
    return int(rest[0]) if len(rest) else None


SOLVE_INPUTS_FORMAT = "fpc-solve-inputs"
SOLVE_INPUTS_VERSION = 1


@dataclass
class SolveInputs:
    """Everything the keyframe UI and the GP need, cached in a folder next to the take.

    ``take_codes`` / ``library_codes``: half -> ``(T, c)`` / ``(M, c)``;
    ``library_weights`` ``(M, m)`` in ``key_names`` order; ``thumbnails[j]`` is the image
    of library pose j on the target rig, relative to the folder ("" if none).
    Files: ``solve_inputs.json`` (format "fpc-solve-inputs", version 1) + ``arrays.npz``.
    """

    key_names: list[str]
    halves: list[str]
    take_codes: dict[str, np.ndarray]
    library_codes: dict[str, np.ndarray]
    library_weights: np.ndarray
    library_names: list[str]
    library_frames: list[float] | None = None
    fps: float = 24.0
    frame_start: int = 1
    take_name: str = "take"
    thumbnails: list[str] = field(default_factory=list)

    @property
    def frame_count(self) -> int:
        return len(next(iter(self.take_codes.values())))

    def neutral_codes(self) -> dict[str, np.ndarray] | None:
        """Half -> ``(c,)`` code of the library's neutral pose on the target, or None."""
        j = neutral_index(self.library_weights)
        return None if j is None else {h: c[j] for h, c in self.library_codes.items()}

    def half_masks(self) -> dict[str, np.ndarray]:
        """Half -> ``(m,)`` bool mask of its keys."""
        return {h: np.array([x == h for x in self.halves]) for h in ("upper", "lower")}

    def save(self, folder: str | Path) -> Path:
        folder = Path(folder)
        arrays = {f"take_{h}": v for h, v in self.take_codes.items()}
        arrays |= {f"library_{h}": v for h, v in self.library_codes.items()}
        arrays["library_weights"] = self.library_weights
        atomic_save_npz(folder / "arrays.npz", **arrays)
        meta = {
            "format": SOLVE_INPUTS_FORMAT,
            "version": SOLVE_INPUTS_VERSION,
            "key_names": self.key_names,
            "halves": self.halves,
            "library_names": self.library_names,
            "library_frames": self.library_frames,
            "fps": self.fps,
            "frame_start": self.frame_start,
            "take_name": self.take_name,
            "thumbnails": self.thumbnails,
        }
        return atomic_write_json(folder / "solve_inputs.json", meta)

    @classmethod
    def load(cls, folder: str | Path) -> SolveInputs:
        folder = Path(folder)
        meta = read_json(folder / "solve_inputs.json", SOLVE_INPUTS_FORMAT, SOLVE_INPUTS_VERSION)
        with np.load(folder / "arrays.npz", allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
        halves = ("upper", "lower")
        return cls(
            key_names=list(meta["key_names"]),
            halves=list(meta["halves"]),
            take_codes={h: arrays[f"take_{h}"] for h in halves},
            library_codes={h: arrays[f"library_{h}"] for h in halves},
            library_weights=arrays["library_weights"],
            library_names=list(meta["library_names"]),
            library_frames=meta.get("library_frames"),
            fps=float(meta["fps"]),
            frame_start=int(meta["frame_start"]),
            take_name=str(meta["take_name"]),
            thumbnails=list(meta.get("thumbnails", [])),
        )
