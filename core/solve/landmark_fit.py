"""A direct fit of shape-key weights to a frame's landmark motion (numpy only).

Each key of the target rig moves the landmark features by a known offset (its delta at
weight 1, projected through the camera, relative to the neutral): the ``basis (m, D)``.
A take frame's features relative to the actor's rest face, ``offsets (T, D)``, are
explained as a bounded, ridge-regularised sum of those deltas::

    w_t = argmin_{0 <= w <= 1} |basis.T w - offsets_t|^2 + lam |w|^2

solved for all frames at once by accelerated projected gradient (FISTA). The dense solve
blends this with the paper's latent-space matching: the fit attributes each motion to the
keys that make it (a wide mouth to ``mouthSmile``), which a blend of neighbouring
examples in latent space tends to spread over several keys (:mod:`core.pipeline.solving`
has the measured effect).
"""

from __future__ import annotations

import numpy as np

DEFAULT_RIDGE = 0.1  # lam, in squared feature units: measured in docs/solve.md
ITERATIONS = 300


class LandmarkFitError(ValueError):
    """Shapes that do not fit together, or NaN input."""


def fit_weights(
    offsets: np.ndarray,
    basis: np.ndarray,
    ridge: float = DEFAULT_RIDGE,
    iterations: int = ITERATIONS,
) -> np.ndarray:
    """Weights ``(T, m)`` float32 in [0, 1] explaining ``offsets (T, D)`` by ``basis (m, D)``.

    Keys whose basis row is zero (e.g. the other half's keys) get weight 0."""
    y = np.asarray(offsets, np.float64)
    b = np.asarray(basis, np.float64)
    if y.ndim != 2 or b.ndim != 2 or y.shape[1] != b.shape[1]:
        raise LandmarkFitError(f"offsets {y.shape} and basis {b.shape} must be (T, D) and (m, D)")
    if not (np.isfinite(y).all() and np.isfinite(b).all()):
        raise LandmarkFitError("offsets or basis contain NaN; fill missing frames first")
    if not ridge >= 0:
        raise LandmarkFitError(f"ridge must be zero or positive, not {ridge}")
    gram = b @ b.T + ridge * np.eye(len(b))
    rhs = y @ b.T  # (T, m)
    step = 1.0 / max(float(np.linalg.eigvalsh(gram).max()), 1e-12)
    w = np.zeros((len(y), len(b)))
    z, t = w.copy(), 1.0
    for _ in range(int(iterations)):
        w_next = np.clip(z - step * (z @ gram - rhs), 0.0, 1.0)
        t_next = (1.0 + np.sqrt(1.0 + 4.0 * t * t)) / 2.0
        z = w_next + ((t - 1.0) / t_next) * (w_next - w)
        w, t = w_next, t_next
    w[:, ~np.any(b != 0, axis=1)] = 0.0
    return w.astype(np.float32)
