"""The solve as one call: keyframes from a spec ("auto", "spread" or a file), then the
Gaussian-process solve of Sec. 5.2, on prepared :class:`core.solve.proposals.SolveInputs`."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..common.regions import HALVES
from ..solve import dense, gp, landmark_fit
from ..solve import keyframes as kf
from ..solve.gaze import split_side
from ..solve.inputs import SolveInputs
from .errors import PipelineError

KEYFRAME_SPECS = ("auto", "spread")


def choose_keyframes(
    inputs: SolveInputs, spec: str, per_second: float = 1.0, label: str = "--keyframes"
) -> list[kf.Keyframe]:
    """Keyframes from ``spec``: "auto" (about ``per_second`` a second, with automatic
    picks), "spread" (latent farthest-point) or the path of a keyframes JSON file."""
    if not per_second > 0:
        raise PipelineError(f"--per-second must be positive, not {per_second}")
    if spec in KEYFRAME_SPECS:
        method = "uniform" if spec == "auto" else "spread"
        return kf.suggest_take_keyframes(inputs, method, per_second)
    if not Path(spec).is_file():
        raise PipelineError(f"{spec}: keyframes file not found ({label} auto|spread|FILE)")
    try:
        return kf.load_keyframes(spec, inputs.key_names)
    except (ValueError, FileNotFoundError) as exc:
        raise PipelineError(str(exc)) from exc


def solve(
    inputs: SolveInputs,
    keyframes: list[kf.Keyframe],
    sigma_upper: float = 0.0,
    sigma_lower: float = 0.0,
    smoothing: float = 0.0,
) -> gp.SolveResult:
    """Weights of every frame from ``keyframes`` (sigma 0: the heuristic; ``smoothing``:
    temporal sigma in frames). The one solve behind the CLI, the Solve panel and the demo."""
    for name, value in (
        ("--sigma-upper", sigma_upper),
        ("--sigma-lower", sigma_lower),
        ("--smoothing", smoothing),
    ):
        if not value >= 0:
            raise PipelineError(f"{name} must be zero or positive, not {value}")
    try:
        result = gp.solve_take(inputs, keyframes, sigma_upper, sigma_lower, smoothing)
    except kf.KeyframeError as exc:
        raise PipelineError(str(exc)) from exc
    result.weights = inputs.with_direct(inputs.with_floor(result.weights))
    return result


METHODS = ("dense", "gp")


# Share of the landmark fit in the dense solve (the rest is latent-space matching),
# measured in docs/benchmarks.md ("The dense solve's landmark fit, before and after"):
# the fit alone was best on exact landmarks of unseen identities but lost the jaw on real
# recordings (r 0.73 against 0.93 with FPC's own lip gap); half and half served both.
FIT_SHARE = 0.5
# Keys (ARKit base names) whose fit share differs, measured key by key in
# docs/benchmarks.md ("Each key's share of the fit"):
# - jawOpen: on real faces the fit spreads a lip opening over mouthUpperUp, mouthLowerDown
#   and mouthClose, which the matching, trained on many identities, reads as the jaw
#   (16 shared clips, jawOpen against the lip gap: ICT 0.90 -> 0.93, sample head 0.90 ->
#   0.92; the renders with known weights unchanged);
# - the squints, the sneer and the upper lip's shrug: the matching guesses them from
#   neighbours that have them (cheekSquint 0.08 on average on the sample head, 0.13 error
#   on renders), where the fit, which sees them hardly at all, keeps them near 0. Chosen
#   on both rigs and in every leave-one-actor-out split of the renders; the keys the
#   real-recording judge measures (brows, blinks, smile, pucker, press) keep FIT_SHARE,
#   which serves them best.
KEY_FIT_SHARES: dict[str, float] = {
    "jawOpen": 0.25,
    "eyeSquint": 1.0,
    "cheekSquint": 1.0,
    "noseSneer": 1.0,
    "mouthShrugUpper": 1.0,
}


# Keys (ARKit base names) the face mesh does not see, held at 0 by the dense solve of
# landmark takes (SolveInputs.held_names): their rows leave the landmark fit, so the motion
# goes to keys that make it, and the matching's weight for them is dropped. cheekPuff is
# a bulge in depth: a full 0 -> 1 -> 0 sweep of it alone read 0.00-0.02 on the ICT rig
# (four renders) and at most 0.17 on the sample head, while the solve gave it 0.02-0.07
# on average where the truth held it at 0. Holding it lowered the ground-truth weight
# error from 1.051 to 1.029 (ICT) and 1.059 to 1.039 (sample head) of all-neutral and
# false activation from 0.0222 to 0.0209 / 0.0213 to 0.0201; the 16 shared clips'
# signals moved by 0.004 at most (docs/benchmarks.md, "Keys the face mesh does not
# see"). Keyframe picks still set them.
UNSEEN_KEYS: tuple[str, ...] = ("cheekPuff",)


def unseen_names(key_names: list[str]) -> list[str]:
    """The names among ``key_names`` of the keys in :data:`UNSEEN_KEYS` (by base name,
    whatever the case, separators or side suffix): a landmark take's ``held_names``."""
    table = dict.fromkeys(UNSEEN_KEYS, True)
    return [
        n for n, held in zip(key_names, by_base_name(key_names, table, False), strict=True) if held
    ]


# Keys (ARKit base names) with their own One-Euro settings (min_cutoff Hz, beta, d_cutoff
# Hz), offline and live; the others use core.solve.dense's defaults. jawOpen: a faster
# speed estimate lets short lip closures through (on the renders' replayed speech their
# depth went from 0.34 to 0.49 of the truth's, jawOpen r unchanged, its jitter still below
# the truth's; real clips' jaw r 0.929 -> 0.935), where the same setting on every key
# costs the brows and blinks on real faces (docs/benchmarks.md, "Lip closures kept").
KEY_FILTERS: dict[str, tuple[float, float, float]] = {"jawOpen": (1.0, 8.0, 8.0)}


def filter_settings(key_names: list[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(min_cutoff, beta, d_cutoff)``, each ``(m,)``: the temporal filter's settings
    of each key (:data:`KEY_FILTERS` by base name, else the One-Euro defaults), for
    :func:`core.solve.dense.filter_weights` and :class:`core.solve.dense.OneEuro`."""
    default = (dense.DEFAULT_MIN_CUTOFF, dense.DEFAULT_BETA, dense.DEFAULT_D_CUTOFF)
    rows = np.array(by_base_name(key_names, KEY_FILTERS, default), np.float64)
    rows = rows.reshape(len(key_names), 3)
    return rows[:, 0], rows[:, 1], rows[:, 2]


def by_base_name(key_names: list[str], table: dict, default) -> list:
    """Each of ``key_names``' value in ``table`` (keyed by ARKit names), matched by base
    name whatever the case, separators or side suffix (``jaw_open``, ``eyeSquintLeft``),
    else ``default``."""
    bases = {split_side(name)[0]: value for name, value in table.items()}
    return [bases.get(split_side(n)[0], default) for n in key_names]


_ALL = slice(None)


def _half_fit(
    inputs: SolveInputs, half: str, frames: slice = _ALL
) -> tuple[np.ndarray, np.ndarray]:
    """``(offsets (T, D), basis (m, D))`` of one half (its ``frames``) with the directly
    measured keys' motion (the lids follow the eyes) taken out of the offsets and their
    rows zeroed, and the rows of the keys held at 0 (:attr:`SolveInputs.held_names`)
    zeroed."""
    basis = np.array(inputs.fit_basis[half], np.float64)
    offsets = np.array(inputs.fit_offsets[half][frames], np.float64)
    basis[inputs.key_indices(inputs.held_names)] = 0.0
    direct = inputs.key_indices(inputs.direct_names)
    if direct and inputs.direct_weights is not None:
        offsets -= inputs.direct_weights[frames].astype(np.float64) @ basis[direct]
        basis[direct] = 0.0
    return offsets, basis


def fit_rest_offsets(
    inputs: SolveInputs,
    ridge: float = landmark_fit.DEFAULT_RIDGE,
    sparsity: float = landmark_fit.DEFAULT_SPARSITY,
    frames: int | None = None,
) -> dict[str, np.ndarray]:
    """Half -> ``(D,)``: the offsets of the frame that serves best as the actor's neutral
    (:func:`core.solve.landmark_fit.best_rest_frame`), which the fit measures from, chosen
    over the take or its first ``frames`` (live: the calibration's second)."""
    out = {}
    for half in HALVES:
        offsets, basis = _half_fit(inputs, half, slice(0, frames))
        best = landmark_fit.best_rest_frame(offsets, basis, ridge, sparsity)
        out[half] = offsets[best].copy()  # a row, not a view that keeps the take's offsets
    return out


def fit_landmark_motion(
    inputs: SolveInputs,
    ridge: float = landmark_fit.DEFAULT_RIDGE,
    sparsity: float = landmark_fit.DEFAULT_SPARSITY,
    choose_rest: bool = True,
    prior: np.ndarray | None = None,
    rest_offsets: dict[str, np.ndarray] | None = None,
) -> np.ndarray:
    """Weights ``(T, m)`` of the direct landmark fit (:mod:`core.solve.landmark_fit`) of
    each half. The keys measured directly on the take (gaze) are held at their values:
    their motion (the lids follow the eyes) is taken out before the other keys are fitted.
    ``choose_rest``: each half's motion is measured from the frame that serves best as
    the actor's neutral (:func:`fit_rest_offsets`); ``rest_offsets`` (default the inputs'
    ``fit_rest``): from these offsets (half -> ``(D,)``, a calibration's) instead."""
    shape = (inputs.frame_count, len(inputs.key_names))
    out = np.zeros(shape, np.float32) if prior is None else np.array(prior, np.float32)
    if rest_offsets is None:
        rest_offsets = inputs.fit_rest
    if rest_offsets is None and choose_rest and inputs.frame_count:
        rest_offsets = fit_rest_offsets(inputs, ridge, sparsity)
    # Frames are fitted alone, so a long take goes a block at a time (its float64 offsets
    # are 0.9 kB a frame).
    for a in range(0, inputs.frame_count, landmark_fit.CHUNK_FRAMES):
        frames = slice(a, a + landmark_fit.CHUNK_FRAMES)
        for half in HALVES:
            offsets, basis = _half_fit(inputs, half, frames)
            if rest_offsets is not None:
                offsets -= np.asarray(rest_offsets[half], np.float64)
            keys = np.any(basis != 0, axis=1)
            pulled = None if prior is None else np.where(keys, prior[frames], 0.0)
            fitted = landmark_fit.fit_weights(
                offsets, basis, ridge, sparsity=sparsity, prior=pulled
            )
            out[frames, keys] = fitted[:, keys]
    return out


def fit_shares(key_names: list[str], fit_share: float | None = None) -> np.ndarray:
    """``(m,)`` the landmark fit's share of each key in the dense solve: ``fit_share`` for
    every key, or with None :data:`FIT_SHARE`, and :data:`KEY_FIT_SHARES` for the keys
    named there (by base name, whatever the case, separators or side suffix)."""
    if fit_share is not None:
        if not 0.0 <= fit_share <= 1.0:
            raise PipelineError(f"the fit's share must be in [0, 1], not {fit_share}")
        return np.full(len(key_names), float(fit_share))
    return np.array(by_base_name(key_names, KEY_FIT_SHARES, FIT_SHARE), np.float64)


def blend_weights(
    inputs: SolveInputs,
    k: int = dense.DEFAULT_K,
    fit_share: float | None = None,
    ridge: float = landmark_fit.DEFAULT_RIDGE,
    sparsity: float = landmark_fit.DEFAULT_SPARSITY,
    rest_offsets: dict[str, np.ndarray] | None = None,
) -> np.ndarray:
    """Raw weights ``(T, m)`` of every frame, before any filter: the nearest examples in
    latent space (:func:`core.solve.dense.dense_solve`, ``k`` neighbours per half), blended
    with the direct landmark fit (:func:`fit_landmark_motion`, each key's share from
    :func:`fit_shares`) where the inputs have it, the held keys at 0
    (:attr:`SolveInputs.held_names`), and the floor keys raised to their floor (blinks,
    :meth:`SolveInputs.with_floor`). The one solve of a frame, offline
    (:func:`solve_dense`) and live (:mod:`core.pipeline.live`)."""
    codes, weights = inputs.examples()
    shares = fit_shares(inputs.key_names, fit_share).astype(np.float32)
    try:
        out = dense.dense_solve(inputs.take_codes, codes, weights, inputs.halves, k=k)
        if inputs.fit_basis is not None and inputs.fit_offsets is not None and shares.any():
            fit = fit_landmark_motion(inputs, ridge, sparsity, rest_offsets=rest_offsets)
            out = (1.0 - shares) * out + shares * fit
    except (dense.DenseSolveError, landmark_fit.LandmarkFitError) as exc:
        raise PipelineError(f"dense solve: {exc}") from exc
    out[:, inputs.key_indices(inputs.held_names)] = 0.0
    return inputs.with_floor(out)


def solve_dense(
    inputs: SolveInputs,
    keyframes: list[kf.Keyframe] | None = None,
    k: int = dense.DEFAULT_K,
    temporal_filter: bool = True,
    radius_s: float = 0.5,
    fit_share: float | None = None,
    ridge: float = landmark_fit.DEFAULT_RIDGE,
    sparsity: float = landmark_fit.DEFAULT_SPARSITY,
) -> gp.SolveResult:
    """Weights of every frame (:func:`blend_weights`), One-Euro filtered forward and back
    at the take's fps (blinks and plosives kept; :func:`filter_settings`), then
    ``keyframes`` (the user's picks) override the result within ``radius_s`` seconds of
    each. Keys measured directly on the take (gaze) replace the result for those keys.
    ``fit_share``: the landmark fit's share of every key (0: matching alone, 1: the fit
    alone; None: :func:`fit_shares`)."""
    out = blend_weights(inputs, k, fit_share, ridge, sparsity)
    try:
        if temporal_filter and inputs.frame_count > 2:
            out = dense.filter_weights(out, inputs.fps, *filter_settings(inputs.key_names))
        if keyframes:
            picks = [
                (key.frame, half, np.asarray(pick.weights, np.float32))
                for key in keyframes
                for half, pick in key.picks.items()
            ]
            radius = max(2.0, radius_s * inputs.fps)
            out = dense.apply_keyframes(out, picks, inputs.halves, radius)
    except dense.DenseSolveError as exc:
        raise PipelineError(f"dense solve: {exc}") from exc
    per_half = {h: sum(h in key.picks for key in keyframes or []) for h in HALVES}
    weights = inputs.with_direct(np.clip(out, 0.0, 1.0))
    return gp.SolveResult(weights, {}, per_half)
