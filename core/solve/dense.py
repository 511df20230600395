"""Dense solve: shape-key weights for every frame from the rendered examples (numpy only).

Instead of a few keyframes and a Gaussian process in between, every frame's latent code
(per half) is regressed directly onto the example set ``(codes (N, d), weights (N, m))``
by a distance-weighted k-nearest-neighbour average (:func:`knn_regress`). The weights
are normalised (Nadaraya-Watson), so a query far from every example returns a blend of
its nearest examples, never the neutral pose: take codes often sit 1-4 latent units from
the nearest example while one pose on two identities is 0.2-0.3 apart, and a GP with a
small kernel width falls back to its zero prior mean there.

Then:

* :func:`filter_weights`: a One-Euro filter per key (speed-adaptive low pass), which
  removes frame-to-frame jitter but lets blinks of 2-4 frames and fast jaw closures
  through; optionally forward-backward (zero phase, no lag).
* :func:`apply_keyframes`: the user's keyframes override the automatic result; their
  residuals are interpolated in time with a compactly supported RBF and fade to exactly
  zero ``radius_frames`` away from every keyframe.

The rest frames per half and the per-frame alignment live in
:mod:`core.take.landmark_geometry`.

Units: codes in latent units, weights in shape-key units (usually [0, 1]), time in
frames, frequencies in Hz with the take's ``fps``. All arrays are float; results are
float32 unless stated.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

__all__ = [
    "HALVES",
    "DenseSolveError",
    "apply_keyframes",
    "dense_solve",
    "estimate_lag",
    "filter_weights",
    "knn_regress",
    "OneEuro",
    "one_euro",
]

from ..common.regions import HALVES

KERNELS = ("gaussian", "inverse")
# k and kernel measured on the demo's held-out performance (weight MAE, 1000 augmented
# examples): k 1 / 2 / 4 / 8 / 16 / 32 gave 0.0191 / 0.0178 / 0.0182 / 0.0176 / 0.0230 /
# 0.0258 with inverse-distance weights, and 0.0178 / 0.0256 at k 8 / 16 with the Gaussian.
DEFAULT_K = 8
DEFAULT_KERNEL = "inverse"
DEFAULT_MIN_CUTOFF = 1.0  # Hz: cutoff of the One-Euro filter at rest
DEFAULT_BETA = 4.0  # Hz per (weight unit / s): how fast the cutoff opens with speed
DEFAULT_D_CUTOFF = 2.0  # Hz: low pass of the speed estimate
# float64 elements per working array in knn_regress (8 MiB; the distances take about four
# at once, so a long take's solve needs about 32 MiB more than a short one's; 1,138
# examples: 16,000 queries in 0.34 s against 0.42 s with 32 MiB blocks, docs/benchmarks.md)
_MAX_ELEMENTS = 1 << 20
_HIT_TOL = 1e-9  # exact hit: nearest distance below this times the examples' spread


class DenseSolveError(ValueError):
    """Input that the dense solve cannot use (bad shape, NaN, bad parameter)."""


# ----------------------------------------------------------------------------- checks


def _array(name: str, value: object, ndim: int, dtype: type | None = np.float64) -> np.ndarray:
    arr = np.asarray(value, dtype)
    if arr.ndim != ndim:
        raise DenseSolveError(f"{name} must be {ndim}-D, got shape {arr.shape}")
    return arr


def _finite(name: str, arr: np.ndarray) -> None:
    if not np.all(np.isfinite(arr)):
        bad = int((~np.isfinite(arr)).sum())
        raise DenseSolveError(f"{name} has {bad} NaN/inf value(s); fill or drop them first")


def _halves_of(half_of_key: Sequence[str], m: int) -> np.ndarray:
    halves = np.asarray(list(half_of_key), dtype=object)
    if halves.shape != (m,):
        raise DenseSolveError(f"half_of_key must name a half for each of the {m} keys")
    bad = sorted({str(h) for h in halves if h not in HALVES})
    if bad:
        raise DenseSolveError(f"half_of_key: unknown half(s) {bad}; use 'upper' or 'lower'")
    return halves


# ------------------------------------------------------------------------- regression


def knn_regress(
    query: np.ndarray,
    codes: np.ndarray,
    weights: np.ndarray,
    k: int = DEFAULT_K,
    chunk: int = 4096,
    kernel: str = DEFAULT_KERNEL,
) -> np.ndarray:
    """Distance-weighted k-nearest-neighbour regression (Nadaraya-Watson), ``(T, m)`` float32.

    For a query ``q`` with nearest examples at distances ``d_1 <= ... <= d_k``:

    * ``kernel="gaussian"``: ``w_i = exp(-d_i^2 / (2 h^2))`` with the per-query bandwidth
      ``h = d_k`` (the k-th neighbour gets at least ``exp(-1/2) = 0.61`` of the nearest's
      weight: a soft k-average whose kernel widens with the distance to the data);
    * ``kernel="inverse"``: ``w_i = 1 / d_i``.

    The result is ``sum_i w_i W_i / sum_i w_i``: a convex blend of the k nearest examples'
    weights however far the query is. A query within ``1e-9`` x (examples' RMS spread) of
    an example is an exact hit and returns that example's weights (the mean of the
    coinciding examples when several coincide). ``k > N`` uses all N examples.

    Args:
        query: ``(T, d)`` latent codes to solve.
        codes: ``(N, d)`` example codes.
        weights: ``(N, m)`` example weights.
        k: neighbours per query, >= 1.
        chunk: queries per block; peak extra memory is about
            ``8 * min(chunk, 2^20 / max(N, k d)) * max(N, k d)`` bytes (at most 8 MiB
            per working array).
        kernel: ``"gaussian"`` or ``"inverse"``.
    """
    q = _array("query", query, 2, dtype=None)  # float64 a block at a time, below
    c = _array("codes", codes, 2)
    w = _array("weights", weights, 2)
    if isinstance(k, bool) or not isinstance(k, int | np.integer) or k < 1:
        raise DenseSolveError(f"k must be an integer >= 1, got {k!r}")
    if isinstance(chunk, bool) or not isinstance(chunk, int | np.integer) or chunk < 1:
        raise DenseSolveError(f"chunk must be an integer >= 1, got {chunk!r}")
    if kernel not in KERNELS:
        raise DenseSolveError(f"kernel must be one of {KERNELS}, got {kernel!r}")
    if len(c) == 0:
        raise DenseSolveError("codes is empty: the dense solve needs at least one example")
    if q.shape[1] != c.shape[1]:
        raise DenseSolveError(
            f"query codes have {q.shape[1]} dimensions but example codes have {c.shape[1]}"
        )
    if len(w) != len(c):
        raise DenseSolveError(f"{len(c)} example codes but {len(w)} example weight rows")
    for name, arr in (("query", q), ("codes", c), ("weights", w)):
        _finite(name, arr)
    n, dim = c.shape
    k = int(min(k, n))
    out = np.empty((len(q), w.shape[1]), np.float32)
    if len(q) == 0:
        return out
    # Centre on the examples: smaller norms, less cancellation in |q|^2 + |c|^2 - 2 q.c.
    mean = c.mean(0)
    c = c - mean
    spread = float(np.sqrt((c**2).sum(1).mean()))
    tol = _HIT_TOL * (spread if spread > 0 else 1.0)
    cc = (c**2).sum(1)
    rows = int(max(1, min(chunk, _MAX_ELEMENTS // max(n, k * dim, 1))))
    for start in range(0, len(q), rows):
        qb = np.asarray(q[start : start + rows], np.float64) - mean
        if k < n:
            d2 = (qb**2).sum(1)[:, None] + cc[None, :] - 2.0 * (qb @ c.T)
            idx = np.argpartition(d2, k - 1, axis=1)[:, :k]
        else:
            idx = np.broadcast_to(np.arange(n), (len(qb), n))
        # Exact distances of the k candidates, nearest first.
        dist = np.sqrt(((c[idx] - qb[:, None, :]) ** 2).sum(-1))
        order = np.argsort(dist, axis=1, kind="stable")
        dist = np.take_along_axis(dist, order, 1)
        idx = np.take_along_axis(idx, order, 1)
        hit = dist[:, 0] <= tol
        with np.errstate(divide="ignore", invalid="ignore"):
            if kernel == "gaussian":
                h = dist[:, -1:]
                kw = np.exp(-0.5 * (dist / h) ** 2)
            else:
                kw = 1.0 / dist
        kw[hit] = (dist[hit] <= tol).astype(np.float64)
        kw /= kw.sum(1, keepdims=True)
        out[start : start + rows] = np.einsum("tk,tkm->tm", kw, w[idx])
    return out


def dense_solve(
    take_codes: Mapping[str, np.ndarray],
    example_codes: Mapping[str, np.ndarray],
    example_weights: np.ndarray,
    half_of_key: Sequence[str],
    k: int = DEFAULT_K,
    kernel: str = DEFAULT_KERNEL,
) -> np.ndarray:
    """Weights ``(T, m)`` float32 for every take frame; each half's keys from its own codes.

    Args:
        take_codes: half -> ``(T, d_half)`` codes of the take's frames.
        example_codes: half -> ``(N, d_half)`` codes of the examples (same N and order
            for both halves).
        example_weights: ``(N, m)`` the examples' shape-key weights.
        half_of_key: ``'upper'`` or ``'lower'`` for each of the m keys.
        k, kernel: as in :func:`knn_regress`.
    """
    ew = _array("example_weights", example_weights, 2)
    halves = _halves_of(half_of_key, ew.shape[1])
    needed = [h for h in HALVES if (halves == h).any()]
    for h in needed:
        if h not in take_codes or h not in example_codes:
            raise DenseSolveError(f"keys of the {h} half need take and example codes for it")
    lengths = sorted({len(np.atleast_1d(take_codes[h])) for h in needed})
    if len(lengths) > 1:
        raise DenseSolveError(
            f"upper and lower take codes must cover the same frames, got {lengths}"
        )
    t = lengths[0] if lengths else 0
    out = np.zeros((t, ew.shape[1]), np.float32)
    for h in needed:
        mask = halves == h
        try:
            out[:, mask] = knn_regress(
                take_codes[h], example_codes[h], ew[:, mask], k=k, kernel=kernel
            )
        except DenseSolveError as err:
            raise DenseSolveError(f"{h} half: {err}") from None
    return out


# -------------------------------------------------------------------------- filtering


def _alpha(cutoff: np.ndarray | float, fps: float) -> np.ndarray:
    """Smoothing factor of a first-order low pass at ``cutoff`` Hz sampled at ``fps``."""
    tau = 1.0 / (2.0 * np.pi * np.asarray(cutoff, np.float64))
    return 1.0 / (1.0 + tau * fps)


class OneEuro:
    """The One-Euro filter as a stream: :meth:`step` takes one frame ``(m,)`` and returns its
    filtered value, each key alone (see :func:`one_euro` for the equations). A live solve
    filters frame by frame with it; :func:`one_euro` runs it over a whole take."""

    def __init__(
        self,
        fps: float,
        min_cutoff: float | np.ndarray = DEFAULT_MIN_CUTOFF,
        beta: float | np.ndarray = DEFAULT_BETA,
        d_cutoff: float | np.ndarray = DEFAULT_D_CUTOFF,
    ) -> None:
        self.fps = float(fps)
        # a number for every key, or ``(m,)``: each key its own setting
        self.min_cutoff = np.asarray(min_cutoff, np.float64)
        self.beta = np.asarray(beta, np.float64)
        self._a_d = _alpha(d_cutoff, fps)
        self._prev: np.ndarray | None = None
        self._speed: np.ndarray | None = None

    def reset(self, value: np.ndarray | None = None) -> None:
        """Forget the past: the next frame passes through unfiltered, or, with ``value``
        ``(m,)``, is filtered from it at rest (what was shown while the input was away)."""
        self._prev = self._speed = None
        if value is not None:
            self._prev = np.array(value, np.float64)
            self._speed = np.zeros_like(self._prev)

    def step(self, x: np.ndarray) -> np.ndarray:
        """The filtered value ``(m,)`` float64 of frame ``x (m,)``."""
        x = np.asarray(x, np.float64)
        if self._prev is None:
            self._prev, self._speed = x.copy(), np.zeros_like(x)
            return self._prev.copy()
        self._speed = self._a_d * (x - self._prev) * self.fps + (1.0 - self._a_d) * self._speed
        a = _alpha(self.min_cutoff + self.beta * np.abs(self._speed), self.fps)
        self._prev = a * x + (1.0 - a) * self._prev
        return self._prev.copy()


def one_euro(
    x: np.ndarray,
    fps: float,
    min_cutoff: float | np.ndarray = DEFAULT_MIN_CUTOFF,
    beta: float | np.ndarray = DEFAULT_BETA,
    d_cutoff: float | np.ndarray = DEFAULT_D_CUTOFF,
) -> np.ndarray:
    """One causal One-Euro pass along axis 0 of ``x (T, m)`` (float64), each column alone
    (the settings are numbers, or ``(m,)`` arrays: one per column).

    Per frame ``i`` (``Te = 1 / fps`` s; ``a(f) = 1 / (1 + 1 / (2 pi f Te))``):
    speed ``dx_i = (x_i - y_{i-1}) / Te``; smoothed speed
    ``s_i = a(d_cutoff) dx_i + (1 - a(d_cutoff)) s_{i-1}``; cutoff
    ``f_i = min_cutoff + beta |s_i|``; output ``y_i = a(f_i) x_i + (1 - a(f_i)) y_{i-1}``;
    ``y_0 = x_0``, ``s_0 = 0``. Still signal -> low cutoff (less jitter); fast motion ->
    high cutoff (little lag). The same filter as :class:`OneEuro`, frame by frame.
    """
    x = np.asarray(x, np.float64)
    y = np.empty_like(x)
    stream = OneEuro(fps, min_cutoff, beta, d_cutoff)
    for i in range(len(x)):
        y[i] = stream.step(x[i])
    return y


def filter_weights(
    weights: np.ndarray,
    fps: float,
    min_cutoff: float | np.ndarray = DEFAULT_MIN_CUTOFF,
    beta: float | np.ndarray = DEFAULT_BETA,
    d_cutoff: float | np.ndarray = DEFAULT_D_CUTOFF,
    zero_phase: bool = True,
) -> np.ndarray:
    """One-Euro filter of each key's weight curve, ``(T, m)`` -> ``(T, m)`` float32.

    Args:
        weights: ``(T, m)`` per-frame weights.
        fps: frames per second of the take.
        min_cutoff: cutoff in Hz when the weight is still (lower: less jitter).
        beta: cutoff increase in Hz per weight-unit/s of speed (higher: less lag on fast
            moves such as blinks and plosives).
        d_cutoff: cutoff in Hz of the speed estimate (higher: a short event, such as a
            lip closure, opens the cutoff before it is over).
        zero_phase: run the filter forward, then backward over its output (no lag; a
            bit more smoothing); False: one causal pass (lags by a few frames).

    ``min_cutoff``, ``beta`` and ``d_cutoff`` are numbers, or ``(m,)`` arrays: each key
    its own setting.
    """
    w = _array("weights", weights, 2)
    _finite("weights", w)
    settings = {"min_cutoff": min_cutoff, "beta": beta, "d_cutoff": d_cutoff}
    for name, v in settings.items():
        a = np.asarray(v, np.float64)
        if a.ndim > 1 or (a.ndim == 1 and a.shape != (w.shape[1],)):
            raise DenseSolveError(f"{name} must be a number or one per key ({w.shape[1]},)")
    for name, v in (("fps", fps), ("min_cutoff", min_cutoff), ("d_cutoff", d_cutoff)):
        if not np.all(np.isfinite(v)) or np.any(np.asarray(v) <= 0):
            raise DenseSolveError(f"{name} must be positive, got {v}")
    if not np.all(np.isfinite(beta)) or np.any(np.asarray(beta) < 0):
        raise DenseSolveError(f"beta must be >= 0, got {beta}")
    y = one_euro(w, fps, min_cutoff, beta, d_cutoff)
    if zero_phase:
        y = one_euro(y[::-1], fps, min_cutoff, beta, d_cutoff)[::-1]
    return y.astype(np.float32)


def estimate_lag(reference: np.ndarray, signal: np.ndarray, max_lag: int = 15) -> int:
    """Frames by which ``signal (T,)`` trails ``reference (T,)`` (negative: it leads).

    The shift in ``[-max_lag, max_lag]`` that maximises the correlation of the
    mean-removed curves over their overlap.
    """
    r = _array("reference", reference, 1)
    s = _array("signal", signal, 1)
    if len(r) != len(s) or len(r) <= 2 * max_lag:
        raise DenseSolveError("reference and signal need the same length > 2 * max_lag")
    r = r - r.mean()
    s = s - s.mean()
    best, best_c = 0, -np.inf
    for lag in range(-max_lag, max_lag + 1):
        a = r[: len(r) - lag] if lag >= 0 else r[-lag:]
        b = s[lag:] if lag >= 0 else s[: len(s) + lag]
        denom = np.sqrt((a**2).sum() * (b**2).sum())
        cval = float((a * b).sum() / denom) if denom > 0 else -np.inf
        if cval > best_c:
            best, best_c = lag, cval
    return best


# ---------------------------------------------------------------------- keyframes


def _wendland(r: np.ndarray) -> np.ndarray:
    """Wendland C2 kernel ``(1 - r)^4 (4 r + 1)`` for ``r < 1``, 0 beyond (r >= 0)."""
    r = np.minimum(np.abs(r), 1.0)
    return (1.0 - r) ** 4 * (4.0 * r + 1.0)


def apply_keyframes(
    dense: np.ndarray,
    keyframes: Sequence[tuple[int, str, np.ndarray]],
    half_of_key: Sequence[str],
    radius_frames: float,
    clip: bool = True,
) -> np.ndarray:
    """The dense result ``(T, m)`` with the user's keyframes imposed, float32.

    Per half, each keyframe ``(frame, half, weights (m,))`` has a residual
    ``r_j = weights[half keys] - dense[frame, half keys]``. The correction
    ``c(t) = sum_j a_j phi(|t - f_j| / radius_frames)`` interpolates the residuals
    (``c(f_j) = r_j``; RBF / GP-mean interpolation in time with the compactly supported,
    positive-definite Wendland C2 kernel ``phi``), so between nearby keyframes the
    residuals blend smoothly and ``radius_frames`` or more from every keyframe of the
    half the correction is exactly 0. Keys of the other half are untouched. With
    ``clip`` the result is clipped to [0, 1] (picked weights in [0, 1] stay exact).
    """
    d = _array("dense", dense, 2)
    _finite("dense", d)
    t, m = d.shape
    halves = _halves_of(half_of_key, m)
    if not np.isfinite(radius_frames) or radius_frames <= 0:
        raise DenseSolveError(f"radius_frames must be positive, got {radius_frames}")
    out = d.copy()
    per_half: dict[str, list[tuple[int, np.ndarray]]] = {h: [] for h in HALVES}
    for frame, half, picked in keyframes:
        if half not in HALVES:
            raise DenseSolveError(f"keyframe at frame {frame}: unknown half {half!r}")
        if int(frame) != frame or not 0 <= int(frame) < t:
            raise DenseSolveError(f"keyframe frame {frame} is outside the take (0..{t - 1})")
        p = np.asarray(picked, np.float64)
        if p.shape != (m,):
            raise DenseSolveError(f"keyframe at frame {frame}: weights must be ({m},)")
        _finite(f"keyframe weights at frame {frame}", p)
        if any(f == int(frame) for f, _ in per_half[half]):
            raise DenseSolveError(f"two {half} keyframes on frame {frame}; keep one")
        per_half[half].append((int(frame), p))
    time = np.arange(t, dtype=np.float64)
    for half, keys in per_half.items():
        cols = np.flatnonzero(halves == half)
        if not keys or not len(cols):
            continue
        frames = np.array([f for f, _ in keys])
        picked = np.stack([p[cols] for _, p in keys])
        gram = _wendland((frames[:, None] - frames[None, :]) / radius_frames)
        coef = np.linalg.solve(gram, picked - d[frames][:, cols])
        basis = _wendland((time[:, None] - frames[None, :]) / radius_frames)
        corrected = d[:, cols] + basis @ coef
        if clip:  # only where a keyframe reaches: elsewhere the dense result is kept as is
            near = basis.any(1)
            corrected[near] = np.clip(corrected[near], 0.0, 1.0)
        corrected[frames] = picked
        out[:, cols] = corrected
    return out.astype(np.float32)
