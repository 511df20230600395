"""A direct fit of shape-key weights to a frame's landmark motion (numpy only).

Each key of the target rig moves the landmark features by a known offset (its delta at
weight 1, projected through the camera, relative to the neutral): the ``basis (m, D)``.
A take frame's features relative to the actor's rest face, ``offsets (T, D)``, are
explained as a bounded, ridge-regularised sum of those deltas::

    w_t = argmin_{0 <= w <= 1} |basis.T w - offsets_t|^2 + lam |w|^2 + 2 mu sum(w)

solved for all frames at once by accelerated projected gradient (FISTA). The dense solve
blends this with the paper's latent-space matching: the fit attributes each motion to the
keys that make it (a wide mouth to ``mouthSmile``), which a blend of neighbouring
examples in latent space tends to spread over several keys (:mod:`core.pipeline.solving`
has the measured effect).
"""

from __future__ import annotations

import math

import numpy as np

DEFAULT_RIDGE = 0.01  # lam, in squared motion units (inter-ocular distances)
DEFAULT_SPARSITY = 0.0003  # mu, the same units; both chosen in docs/benchmarks.md
ITERATIONS = 300
REST_CANDIDATES = 32  # frames tried as the actor's neutral by :func:`best_rest_frame`
REST_SAMPLE = 150  # frames the candidates are scored on
REST_ITERATIONS = 80
CHUNK_FRAMES = 4096  # frames fitted at once


class LandmarkFitError(ValueError):
    """Shapes that do not fit together, or NaN input."""


def _checked(offsets: np.ndarray, basis: np.ndarray, ridge: float, sparsity: float):
    y = np.asarray(offsets, np.float64)
    b = np.asarray(basis, np.float64)
    if y.ndim != 2 or b.ndim != 2 or y.shape[1] != b.shape[1]:
        raise LandmarkFitError(f"offsets {y.shape} and basis {b.shape} must be (T, D) and (m, D)")
    if not (np.isfinite(y).all() and np.isfinite(b).all()):
        raise LandmarkFitError("offsets or basis contain NaN; fill missing frames first")
    if not ridge >= 0:
        raise LandmarkFitError(f"ridge must be zero or positive, not {ridge}")
    if not sparsity >= 0:
        raise LandmarkFitError(f"sparsity must be zero or positive, not {sparsity}")
    return y, b


def fit_weights(
    offsets: np.ndarray,
    basis: np.ndarray,
    ridge: float = DEFAULT_RIDGE,
    iterations: int = ITERATIONS,
    sparsity: float = DEFAULT_SPARSITY,
    prior: np.ndarray | None = None,
) -> np.ndarray:
    """Weights ``(T, m)`` float32 in [0, 1] explaining ``offsets (T, D)`` by ``basis (m, D)``:
    ``argmin |basis.T w - y|^2 + ridge |w - prior|^2 + 2 sparsity sum(w)``.

    ``prior (T, m)`` (default 0): the weights the ridge pulls towards, e.g. the latent
    matching's; the landmarks then decide only what they see, the prior the rest.

    The sparsity term (an L1 cost, linear on ``w >= 0``) keeps keys that barely help at
    exactly 0 and settles antagonists (a brow raise is never explained as less
    ``browDown`` plus more raise). Keys whose basis row is zero (e.g. the other half's
    keys) get weight 0."""
    y, b = _checked(offsets, basis, ridge, sparsity)
    if prior is not None:
        p = np.asarray(prior, np.float64)
        if p.shape != (len(y), len(b)) or not np.isfinite(p).all():
            raise LandmarkFitError(f"prior must be finite and {(len(y), len(b))}, got {p.shape}")
    gram = b @ b.T + ridge * np.eye(len(b))
    step = 1.0 / max(float(np.linalg.eigvalsh(gram).max()), 1e-12)
    out = np.empty((len(y), len(b)), np.float32)
    # Frames are independent: a long take is fitted a block at a time, in bounded memory.
    for a in range(0, len(y), CHUNK_FRAMES):
        rhs = y[a : a + CHUNK_FRAMES] @ b.T - sparsity  # (frames, m)
        if prior is not None:
            rhs = rhs + ridge * p[a : a + CHUNK_FRAMES]
        out[a : a + CHUNK_FRAMES] = _fista(gram, rhs, step, int(iterations))
    out[:, ~np.any(b != 0, axis=1)] = 0.0
    return out


def _fista(gram: np.ndarray, rhs: np.ndarray, step: float, iterations: int) -> np.ndarray:
    """``w (frames, m)`` in [0, 1] minimising ``w gram w^T / 2 - rhs w^T`` row by row:
    accelerated projected gradient from 0, ``iterations`` steps of ``step``. In place in
    preallocated buffers: a live frame is one row, where numpy's per-call cost, not the
    arithmetic, is the time (the same operations in the same order as written out)."""
    w = np.zeros_like(rhs)
    z, w_next, scratch = w.copy(), np.empty_like(rhs), np.empty_like(rhs)
    t = 1.0
    for _ in range(iterations):
        # w_next = clip(z - step * (z @ gram - rhs), 0, 1)
        np.matmul(z, gram, out=scratch)
        np.subtract(scratch, rhs, out=scratch)
        np.multiply(scratch, step, out=scratch)
        np.subtract(z, scratch, out=w_next)
        np.maximum(w_next, 0.0, out=w_next)
        np.minimum(w_next, 1.0, out=w_next)
        t_next = (1.0 + math.sqrt(1.0 + 4.0 * t * t)) / 2.0
        # z = w_next + ((t - 1) / t_next) * (w_next - w)
        np.subtract(w_next, w, out=scratch)
        np.multiply(scratch, (t - 1.0) / t_next, out=scratch)
        np.add(w_next, scratch, out=z)
        w, w_next, t = w_next, w, t_next
    return w


def best_rest_frame(
    offsets: np.ndarray,
    basis: np.ndarray,
    ridge: float = DEFAULT_RIDGE,
    sparsity: float = DEFAULT_SPARSITY,
    candidates: int = REST_CANDIDATES,
) -> int:
    """The frame of ``offsets (T, D)`` whose face best serves as the actor's neutral.

    Weights are non-negative, so motion measured from a rest face that is not neutral (a
    closed mouth that is pressed, brows slightly raised) cannot be explained on the frames
    that have less of it, and the fit pays in false keys elsewhere. Candidates are the
    frames that move least from the current rest and frames spread over the take; each is
    scored by the fit's cost (residual + ridge + sparsity) over up to
    :data:`REST_SAMPLE` frames, and the cheapest wins. Returns a frame index."""
    y, b = _checked(offsets, basis, ridge, sparsity)
    frames = len(y)
    if frames == 0:
        raise LandmarkFitError("no frames to choose a rest frame from")
    sample = np.unique(np.linspace(0, frames - 1, min(frames, REST_SAMPLE)).round().astype(int))
    still = np.argsort(np.abs(y).sum(1), kind="stable")[: max(1, frames // 3)]
    half = candidates // 2
    picks = [still[np.unique(np.linspace(0, len(still) - 1, min(len(still), half)).astype(int))]]
    picks.append(np.linspace(0, frames - 1, min(frames, candidates - half)).round().astype(int))
    best, best_cost = 0, np.inf
    for s in np.unique(np.concatenate(picks)):
        ys = y[sample] - y[s]
        w = fit_weights(ys, b, ridge, REST_ITERATIONS, sparsity).astype(np.float64)
        cost = ((w @ b - ys) ** 2).sum() + ridge * (w**2).sum() + 2 * sparsity * w.sum()
        if cost < best_cost:
            best, best_cost = int(s), cost
    return best
