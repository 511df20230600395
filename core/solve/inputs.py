"""A take's solve inputs: take codes, library codes and weights, thumbnails and the dense
solve's examples, cached in a folder beside the take (``solve_inputs.json`` + ``arrays.npz``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..common.fileio import check_arrays, load_npz, read_json, save_npz, write_json
from ..common.regions import HALVES
from .proposals import neutral_index

THUMBNAIL_SIZE = 96  # px, the library thumbnails the solve inputs carry
SOLVE_INPUTS_FORMAT = "fpc-solve-inputs"
SOLVE_INPUTS_ARRAYS_FORMAT = "fpc-solve-inputs-arrays"
SOLVE_INPUTS_VERSION = 2  # 2: checksums of the JSON and of arrays.npz
SOLVE_INPUTS_FIX = "make them again with `fpc solve-prepare` (or the Solve panel's Prepare)"


def key_columns(weights: dict[str, np.ndarray]) -> np.ndarray | None:
    """Rig key -> ``(T,)`` weights as ``(T, len(weights))`` float32 columns in the dict's
    order (:attr:`SolveInputs.direct_weights`, :attr:`SolveInputs.floor_weights`), or
    None for no keys."""
    return np.stack(list(weights.values()), 1).astype(np.float32) if weights else None


@dataclass
class SolveInputs:
    """Everything the keyframe UI and the GP need, cached in a folder next to the take.

    ``take_codes`` / ``library_codes``: half -> ``(T, c)`` / ``(M, c)``;
    ``library_weights`` ``(M, m)`` in ``key_names`` order; ``thumbnails[j]`` is the image
    of library pose j on the target rig, relative to the folder ("" if none).
    ``example_codes`` / ``example_weights``: half -> ``(N, c)`` / ``(N, m)``, the dense
    solve's examples (library poses and Sec. 4.3 augmented poses on the target; optional).
    ``fit_offsets`` / ``fit_basis``: half -> ``(T, D)`` the take's keypoint offsets from its
    rest face and ``(m, D)`` each key's offset on the target (:mod:`core.solve.landmark_fit`).
    ``direct_names`` / ``direct_weights`` ``(T, len(names))``: rig keys measured directly
    on the take (gaze from the irises), which replace the solve's values for those keys;
    ``floor_names`` / ``floor_weights`` ``(T, len(names))``: rig keys given a least value
    measured on the take (blinks from the lid gap, :mod:`core.solve.blinks`);
    ``held_names``: rig keys the take's landmarks do not see, which the dense solve holds
    at 0 (:data:`core.pipeline.solving.UNSEEN_KEYS`);
    ``head_euler`` ``(T, 3)`` degrees (yaw, pitch, roll) of the actor's head, or None;
    ``eye_euler`` ``(T, 2, 2)`` degrees: each eye's turn from the irises (right, left; yaw,
    pitch; :func:`core.solve.gaze.eye_euler`), for eyes turned by bones, or None;
    ``fit_rest``: half -> ``(D,)`` the fit's offsets of the actor's neutral when a
    calibration chose it (None: the solve chooses it over the take).
    Files: ``solve_inputs.json`` (format "fpc-solve-inputs", version 2) + ``arrays.npz``,
    each with a checksum; the JSON also records the checksum of the arrays.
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
    example_codes: dict[str, np.ndarray] | None = None
    example_weights: np.ndarray | None = None
    fit_offsets: dict[str, np.ndarray] | None = None
    fit_basis: dict[str, np.ndarray] | None = None
    direct_names: list[str] = field(default_factory=list)
    direct_weights: np.ndarray | None = None
    floor_names: list[str] = field(default_factory=list)
    floor_weights: np.ndarray | None = None
    held_names: list[str] = field(default_factory=list)
    head_euler: np.ndarray | None = None
    fit_rest: dict[str, np.ndarray] | None = None
    eye_euler: np.ndarray | None = None

    @property
    def frame_count(self) -> int:
        return len(next(iter(self.take_codes.values())))

    def neutral_codes(self) -> dict[str, np.ndarray] | None:
        """Half -> ``(c,)`` code of the library's neutral pose on the target, or None."""
        j = neutral_index(self.library_weights)
        return None if j is None else {h: c[j] for h, c in self.library_codes.items()}

    def half_masks(self) -> dict[str, np.ndarray]:
        """Half -> ``(m,)`` bool mask of its keys."""
        return {h: np.array([x == h for x in self.halves]) for h in HALVES}

    def save(self, folder: str | Path) -> Path:
        folder = Path(folder)
        arrays = {f"take_{h}": v for h, v in self.take_codes.items()}
        arrays |= {f"library_{h}": v for h, v in self.library_codes.items()}
        arrays["library_weights"] = self.library_weights
        if self.example_codes is not None and self.example_weights is not None:
            arrays |= {f"example_{h}": v for h, v in self.example_codes.items()}
            arrays["example_weights"] = self.example_weights
        if self.fit_offsets is not None and self.fit_basis is not None:
            arrays |= {f"fit_offsets_{h}": v for h, v in self.fit_offsets.items()}
            arrays |= {f"fit_basis_{h}": v for h, v in self.fit_basis.items()}
            if self.fit_rest is not None:
                arrays |= {f"fit_rest_{h}": v for h, v in self.fit_rest.items()}
        if self.direct_weights is not None:
            arrays["direct_weights"] = self.direct_weights
        if self.floor_weights is not None:
            arrays["floor_weights"] = self.floor_weights
        if self.head_euler is not None:
            arrays["head_euler"] = self.head_euler
        if self.eye_euler is not None:
            arrays["eye_euler"] = self.eye_euler
        checksum = save_npz(
            folder / "arrays.npz", arrays, SOLVE_INPUTS_ARRAYS_FORMAT, SOLVE_INPUTS_VERSION
        )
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
            "direct_names": self.direct_names,
            "floor_names": self.floor_names,
            "held_names": self.held_names,
            "arrays": checksum,
        }
        return write_json(folder / "solve_inputs.json", meta)

    @classmethod
    def load(cls, folder: str | Path) -> SolveInputs:
        folder = Path(folder)
        meta = read_json(
            folder / "solve_inputs.json",
            SOLVE_INPUTS_FORMAT,
            SOLVE_INPUTS_VERSION,
            SOLVE_INPUTS_FIX,
        )
        path = folder / "arrays.npz"
        arrays = load_npz(
            path,
            SOLVE_INPUTS_ARRAYS_FORMAT,
            SOLVE_INPUTS_VERSION,
            SOLVE_INPUTS_FIX,
            checksum=meta.get("arrays", ""),
        )
        halves = HALVES
        examples = "example_weights" in arrays
        fit = all(f"fit_basis_{h}" in arrays for h in halves)
        check_arrays(path, arrays, _array_spec(meta, examples, fit, arrays), SOLVE_INPUTS_FIX)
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
            example_codes={h: arrays[f"example_{h}"] for h in halves} if examples else None,
            example_weights=arrays["example_weights"] if examples else None,
            fit_offsets={h: arrays[f"fit_offsets_{h}"] for h in halves} if fit else None,
            fit_basis={h: arrays[f"fit_basis_{h}"] for h in halves} if fit else None,
            direct_names=list(meta.get("direct_names", [])),
            direct_weights=arrays.get("direct_weights"),
            floor_names=list(meta.get("floor_names", [])),
            floor_weights=arrays.get("floor_weights"),
            held_names=list(meta.get("held_names", [])),
            head_euler=arrays.get("head_euler"),
            eye_euler=arrays.get("eye_euler"),
            fit_rest={h: arrays[f"fit_rest_{h}"] for h in halves}
            if fit and all(f"fit_rest_{h}" in arrays for h in halves)
            else None,
        )

    def key_indices(self, names: list[str]) -> list[int]:
        """The columns of ``names`` (rig keys, e.g. :attr:`held_names`) in the weights."""
        return [self.key_names.index(name) for name in names]

    def with_floor(self, weights: np.ndarray) -> np.ndarray:
        """``weights (T, m)`` with the floor keys raised to their floor (a copy)."""
        return self._merged(weights, self.floor_names, self.floor_weights, np.maximum)

    def with_direct(self, weights: np.ndarray) -> np.ndarray:
        """``weights (T, m)`` with the directly measured keys put in (a copy)."""
        return self._merged(weights, self.direct_names, self.direct_weights, lambda _, m: m)

    def _merged(self, weights, names: list[str], columns: np.ndarray | None, combine):
        """A float32 copy of ``weights (T, m)`` whose key ``names[j]`` is ``combine(its
        weights, columns[:, j])``; unchanged where ``columns`` is None."""
        out = np.array(weights, np.float32)
        if columns is not None:
            for j, k in enumerate(self.key_indices(names)):
                out[:, k] = combine(out[:, k], columns[:, j])
        return out

    def examples(self) -> tuple[dict[str, np.ndarray], np.ndarray]:
        """The dense solve's examples: half -> codes ``(N, c)`` and weights ``(N, m)``; the
        library poses alone when no augmented examples were encoded."""
        if self.example_codes is not None and self.example_weights is not None:
            return self.example_codes, self.example_weights
        return self.library_codes, self.library_weights


def _array_spec(meta: dict, examples: bool, fit: bool, arrays: dict) -> dict:
    """What :meth:`SolveInputs.load` needs of ``arrays.npz``: names, kinds and shapes
    (T frames, M library poses, N examples, m keys, D offsets, c code size per half)."""
    keys = len(meta["key_names"])
    spec = {"library_weights": ("f", ("M", keys))}
    for h in HALVES:
        spec[f"take_{h}"] = ("f", ("T", f"c_{h}"))
        spec[f"library_{h}"] = ("f", ("M", f"c_{h}"))
        if examples:
            spec[f"example_{h}"] = ("f", ("N", f"c_{h}"))
        if fit:
            spec[f"fit_offsets_{h}"] = ("f", ("T", f"D_{h}"))
            spec[f"fit_basis_{h}"] = ("f", (keys, f"D_{h}"))
            if f"fit_rest_{h}" in arrays:
                spec[f"fit_rest_{h}"] = ("f", (f"D_{h}",))
    if examples:
        spec["example_weights"] = ("f", ("N", keys))
    if "direct_weights" in arrays:
        spec["direct_weights"] = ("f", ("T", len(meta.get("direct_names", []))))
    if "floor_weights" in arrays:
        spec["floor_weights"] = ("f", ("T", len(meta.get("floor_names", []))))
    if "head_euler" in arrays:
        spec["head_euler"] = ("f", ("T", 3))
    if "eye_euler" in arrays:
        spec["eye_euler"] = ("f", ("T", 2, 2))
    return spec
