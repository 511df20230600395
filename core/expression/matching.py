"""Expression matching in latent space (eq. 6) and its accuracy (eq. 11).

Eq. 6: a frame with code ``z`` matches the library pose ``j* = argmin_j ||z - z_j||``.
Eq. 11: for a query whose true match is known, the *normalised rank* of the true match
among M candidates is ``r / (M - 1)`` with ``r`` the number of candidates closer than it
(ties count half); 0 is perfect, 0.5 is chance. The accuracy is its mean over queries.
"""

from __future__ import annotations

import numpy as np


def pairwise_distances(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distances ``(N, M)`` between rows of ``a (N, c)`` and ``b (M, c)``."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64)
    sq = (a**2).sum(1)[:, None] + (b**2).sum(1)[None, :] - 2.0 * a @ b.T
    return np.sqrt(np.maximum(sq, 0.0))


def match(query: np.ndarray, library: np.ndarray) -> np.ndarray:
    """Eq. 6: index ``(N,)`` of the nearest library code for each query code."""
    return pairwise_distances(query, library).argmin(axis=1)


def normalised_ranks(distances: np.ndarray, true_index: np.ndarray) -> np.ndarray:
    """Normalised rank ``(N,)`` of each query's true candidate (eq. 11's summand).

    Args:
        distances: ``(N, M)`` query-to-candidate distances, ``M >= 2``.
        true_index: ``(N,)`` index of each query's true candidate.
    """
    distances = np.asarray(distances, np.float64)
    n, m = distances.shape
    if m < 2:
        raise ValueError("normalised rank needs at least 2 candidates")
    true_index = np.asarray(true_index, int)
    d_true = distances[np.arange(n), true_index][:, None]
    closer = (distances < d_true).sum(1)
    ties = (distances == d_true).sum(1) - 1  # the true candidate itself is not a tie
    return (closer + 0.5 * ties) / (m - 1)


def matching_accuracy(query: np.ndarray, candidates: np.ndarray) -> float:
    """Eq. 11 when query i's true match is candidate i (same expressions, two identities).

    ``query (N, c)`` and ``candidates (N, c)`` are codes (or raw features) of the same N
    expressions on two identities. Lower is better, 0.5 is chance.
    """
    query = np.asarray(query)
    if query.shape[0] != len(candidates):
        raise ValueError("query and candidates must hold the same expressions")
    d = pairwise_distances(
        query.reshape(len(query), -1), np.asarray(candidates).reshape(len(candidates), -1)
    )
    return float(normalised_ranks(d, np.arange(len(query))).mean())


def cross_identity_accuracy(
    codes: list[np.ndarray], queries: list[int], targets: list[int]
) -> float:
    """Mean eq. 11 over every (query identity, target identity) pair with q != t.

    ``codes[i]`` is ``(S, c)``: the same S expressions on identity i.
    """
    values = [matching_accuracy(codes[q], codes[t]) for q in queries for t in targets if q != t]
    if not values:
        raise ValueError("no (query, target) identity pairs to evaluate")
    return float(np.mean(values))


def neutral_normalised(points: np.ndarray, neutral: np.ndarray) -> np.ndarray:
    """Raw-landmark baseline features: centre on the identity's neutral landmarks' mean and
    divide by their RMS radius. ``points (N, k, 2)``, ``neutral (k, 2)`` -> ``(N, 2k)``."""
    neutral = np.asarray(neutral, np.float64)
    centre = neutral.mean(0)
    radius = np.sqrt(((neutral - centre) ** 2).sum(1).mean())
    out = (np.asarray(points, np.float64) - centre) / radius
    return out.reshape(len(out), -1)
