"""Mission metrics (paper Sect. 4, Figs. 8-9): time means, separation, edge cost error.

The summary of a run is built from these: the time-averaged target uncertainty
trace(Sigma_D(v_i)) (Fig. 9), the edge cost error between the believed and the
true target adjacency (Fig. 8), the smallest vehicle separation, and the mean
tracking error (kept by the fleet). :func:`min_pair_distance` runs every tick,
so it is plain Python for a few vehicles.
"""

from __future__ import annotations

import functools

import numpy as np

__all__ = ["time_mean", "min_pair_distance", "pair_distances", "edge_cost_error"]


def time_mean(t: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Time average over axis 0 of samples at times ``t`` (trapezoid rule)."""
    if len(t) < 2:
        return values[0].astype(float)
    return np.trapezoid(values, t, axis=0) / (t[-1] - t[0])


def min_pair_distance(pos: np.ndarray) -> float:
    """Smallest distance between two vehicles (called every tick: plain Python for a few
    vehicles is several times faster than numpy's fancy indexing)."""
    if len(pos) > 8:
        return float(pair_distances(pos).min())
    p = pos.tolist()
    best = min(
        (a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2
        for k, a in enumerate(p) for b in p[k + 1:]
    )
    return best**0.5


@functools.cache
def _pairs(n: int) -> tuple[np.ndarray, np.ndarray]:
    return np.triu_indices(n, k=1)


def pair_distances(pos: np.ndarray) -> np.ndarray:
    """Distances of all vehicle pairs (i < j), (n (n - 1) / 2,)."""
    i, j = _pairs(len(pos))
    d = pos[i] - pos[j]
    return np.sqrt(d[:, 0] ** 2 + d[:, 1] ** 2)


def edge_cost_error(A, A_truth) -> float:
    """Mean absolute edge-cost error over the graph's edges (the paper's Fig. 8 metric).

    Parameters
    ----------
    A, A_truth : (N, N) array_like
        Adjacency matrices of the same graph (inf = no edge), e.g. from the
        belief and from the true cost map. The diagonal (vertex weights) is ignored.

    Returns
    -------
    float
        mean over off-diagonal entries finite in both of ``|A - A_truth|``.

    Raises
    ------
    ValueError
        If the shapes differ, an entry is NaN, the two disagree on which edges
        exist, or there is no edge.

    Examples
    --------
    >>> import numpy as np
    >>> inf = np.inf
    >>> edge_cost_error([[0, 1.0], [inf, 0]], [[0, 1.5], [inf, 0]])
    0.5
    """
    a = np.asarray(A, dtype=float)
    b = np.asarray(A_truth, dtype=float)
    if a.shape != b.shape or a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise ValueError(f"A {a.shape} and A_truth {b.shape} must be equal square matrices")
    if np.isnan(a).any() or np.isnan(b).any():
        raise ValueError("adjacency matrices hold NaN")
    off = ~np.eye(len(a), dtype=bool)
    fa, fb = np.isfinite(a) & off, np.isfinite(b) & off
    if np.any(fa != fb):
        raise ValueError("A and A_truth disagree on which edges exist")
    if not fa.any():
        raise ValueError("the graph has no edge")
    return float(np.mean(np.abs(a[fa] - b[fa])))
