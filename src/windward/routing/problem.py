"""The routing problem of Sect. 3.1: its validation, its bipartite graph, its plan type.

A is an (N, N) adjacency matrix: A[i, j] the weight of edge i -> j (inf = no
edge) and A[i, i] the vertex weight of interior vertex i, the paper's
delta_i (eq. 5; delta * lambda_i in Sect. 3.3), paid when i is left unvisited. Given n distinct
starts and n distinct goals, find n vertex-disjoint paths, each from a start to
a goal, through some interior vertices, minimising

    cost = sum of the paths' edge weights + sum of the vertex weights of unvisited interior i.

The bipartite matrix (rows interior + starts, columns interior + goals, Fig. 3,
eqs. 2-6) and its optimal assignment (eq. 7, a lower bound on every plan) are
shared by the backends. :func:`plan_routes` picks a backend from
:data:`BACKENDS` (the paper's assignment, :mod:`~windward.routing.assignment`, or
OR-Tools, :mod:`~windward.routing.ortools`), loaded on first use.
"""

from __future__ import annotations

import importlib
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.optimize import linear_sum_assignment
from scipy.sparse.csgraph import maximum_bipartite_matching, min_weight_full_bipartite_matching

from windward.routing.lap import sparse_assignment

__all__ = [
    "RoutePlan",
    "NoRouteError",
    "BACKENDS",
    "plan_routes",
    "route_cost",
    "validate_problem",
    "bipartite_matrix",
    "solve_assignment",
    "route_matching",
    "cover_interior",
    "no_route_error",
]

_DENSE_MAX = 256  # up to this size the dense solver is faster than the sparse one

#: Routing backends: name -> (module, function, the plan_routes options it takes). The
#: function solves a validated problem ``(a, starts, goals, interior, **options)``; its
#: module is imported on first use (OR-Tools is an optional dependency).
BACKENDS: dict[str, tuple[str, str, tuple[str, ...]]] = {
    "assignment": ("windward.routing.assignment", "assignment_plan", ("improve",)),
    "ortools": ("windward.routing.ortools", "ortools_plan", ("time_limit_s",)),
}


class NoRouteError(ValueError):
    """No system of vertex-disjoint paths joins every start to a distinct goal.

    Attributes
    ----------
    unserved : list of int
        Starts left without a route in a system serving as many starts as possible.
    """

    def __init__(self, message: str, unserved: Sequence[int] = ()):
        super().__init__(message)
        self.unserved = list(unserved)


@dataclass(frozen=True)
class RoutePlan:
    """Routes of the team, one per start (Sect. 3.1).

    Attributes
    ----------
    routes : list of n lists of int
        ``routes[k]`` starts at ``starts[k]`` and ends at a goal; every goal ends
        exactly one route; routes share no vertex.
    cost : float
        Sum of the routes' edge weights plus the vertex weight A[i, i] of every unvisited
        interior vertex.
    lower_bound : float
        Optimal value of the assignment on the bipartite graph of Sect. 3.1 (eq. 7), <= cost.
    unvisited : list of int
        Interior vertices on no route, ascending.
    proven_optimal : bool
        True when the plan is known to be optimal (the assignment closed no
        subtour, or the branch and bound on subtours finished).
    """

    routes: list[list[int]]
    cost: float
    lower_bound: float
    unvisited: list[int]
    proven_optimal: bool = False

    @property
    def gap(self) -> float:
        """Relative optimality gap ``(cost - lower_bound) / max(cost, tiny)``, in [0, 1]."""
        return (self.cost - self.lower_bound) / max(abs(self.cost), 1e-300)


# --------------------------------------------------------------------------- validation


def validate_problem(A, starts, goals) -> tuple[np.ndarray, list[int], list[int], list[int]]:
    """Check a routing problem; returns (A as float array, starts, goals, interior vertices).

    Raises
    ------
    ValueError
        On a non-square A, NaN or negative weights, non-finite vertex weights of
        interior vertices, or repeated, overlapping or out-of-range starts / goals.
    """
    a = np.asarray(A, dtype=float)
    if a.ndim != 2 or a.shape[0] != a.shape[1]:
        raise ValueError(f"A must be a square (N, N) matrix, got shape {a.shape}")
    if not (a >= 0).all():  # NaN or negative: one pass where neither is
        if np.isnan(a).any():
            i, j = np.argwhere(np.isnan(a))[0]
            raise ValueError(f"A holds NaN (first at A[{i}, {j}])")
        i, j = np.argwhere(a < 0)[0]
        raise ValueError(f"A must be >= 0 (inf = no edge); A[{i}, {j}] = {a[i, j]:g}")
    N = len(a)

    def indices(x, name: str) -> list[int]:
        arr = np.asarray(x)
        if arr.ndim != 1 or len(arr) == 0:
            raise ValueError(f"{name} must be a non-empty 1-D sequence of vertex indices")
        if not np.issubdtype(arr.dtype, np.integer):
            if not np.issubdtype(arr.dtype, np.floating) or np.any(arr != np.round(arr)):
                raise ValueError(f"{name} must hold integer vertex indices, got {arr.tolist()}")
        out = [int(v) for v in arr]
        bad = [v for v in out if not 0 <= v < N]
        if bad:
            raise ValueError(f"{name} {bad} out of range for A with {N} vertices")
        if len(set(out)) != len(out):
            raise ValueError(f"{name} must be distinct, got {out}")
        return out

    s = indices(starts, "starts")
    g = indices(goals, "goals")
    if len(s) != len(g):
        raise ValueError(f"need as many goals as starts, got {len(s)} starts and {len(g)} goals")
    both = sorted(set(s) & set(g))
    if both:
        raise ValueError(f"starts and goals must be disjoint; both hold {both}")
    ends = set(s) | set(g)
    interior = [v for v in range(N) if v not in ends]
    if interior:
        d = a[interior, interior]
        if not np.all(np.isfinite(d)):
            bad = [interior[i] for i in np.flatnonzero(~np.isfinite(d))]
            raise ValueError(f"vertex weights A[i, i] of interior vertices {bad} must be finite")
    return a, s, g, interior


# --------------------------------------------------------------------------- assignment


def bipartite_matrix(a: np.ndarray, starts, goals, interior) -> tuple[np.ndarray, list, list]:
    """The bipartite cost matrix C of Fig. 3 (eqs. 2-6): rows interior + starts, columns
    interior + goals, C[i, i] = the vertex weight; returns (C, row vertices, column vertices)."""
    rows = interior + starts
    cols = interior + goals
    return a.take(rows, axis=0).take(cols, axis=1), rows, cols  # a[np.ix_(rows, cols)], faster


def solve_assignment(C: np.ndarray) -> np.ndarray | None:
    """Column of each row in a min-cost perfect matching of C (inf = forbidden); None if none.

    SciPy's dense solver up to 256 rows, the compiled sparse one
    (:func:`~windward.routing.lap.sparse_assignment`) above."""
    if len(C) <= _DENSE_MAX:
        try:
            r, c = linear_sum_assignment(C)
        except ValueError:
            return None
        return _columns(r, c, len(C))
    return sparse_assignment(C)


def scipy_sparse_assignment(C: np.ndarray) -> np.ndarray | None:
    """:func:`solve_assignment` by ``scipy.sparse.csgraph.min_weight_full_bipartite_matching``
    (the sparse solver before :mod:`~windward.routing.lap`; kept as its reference)."""
    finite = np.isfinite(C)
    ri, ci = np.nonzero(finite)
    # + 1: every weight strictly positive so no edge is read as an explicit zero; a perfect
    # matching has exactly len(C) edges, so the shift does not change the optimum
    biadj = sp.csr_matrix((C[ri, ci] + 1.0, (ri, ci)), shape=C.shape)
    try:
        r, c = min_weight_full_bipartite_matching(biadj)
    except ValueError:
        return None
    return _columns(r, c, len(C))


def _columns(rows: np.ndarray, cols: np.ndarray, n: int) -> np.ndarray:
    """The matched column of each of the ``n`` rows, from the solvers' (rows, cols) pairs."""
    col = np.empty(n, dtype=np.intp)
    col[rows] = cols
    return col


def route_matching(C: np.ndarray, n: int) -> np.ndarray:
    """Column of each row (-1: none) in a maximum matching of C's finite entries that
    matches every interior row (the first ``len(C) - n``; the last n are the starts).

    C has a perfect matching, so the assignment a solution, exactly when no row is left
    at -1 (Hopcroft-Karp on the pattern: a third of the time of the LSAP with dummy
    columns it replaces at 200 targets). The matched starts' successor chains are
    vertex-disjoint routes to goals, as many as exist: the unmatched starts are those a
    maximum route system leaves unserved.
    """
    finite = np.isfinite(C)
    # the pattern's CSR built directly (sp.csr_matrix(finite) goes through COO, slower)
    indptr = np.zeros(len(C) + 1, dtype=np.int32)
    np.cumsum(finite.sum(axis=1), out=indptr[1:])
    indices = (np.flatnonzero(finite) % C.shape[1]).astype(np.int32)
    pattern = sp.csr_matrix((np.ones(len(indices), bool), indices, indptr), shape=C.shape)
    col = maximum_bipartite_matching(pattern, perm_type="column")
    return cover_interior(col, len(C) - n)


def cover_interior(col: np.ndarray, interior: int) -> np.ndarray:
    """A maximum matching (``col``: column of each row, -1: none; the first ``interior``
    rows and columns are the interior vertices) turned into one of the same size that
    matches every interior row; ``col`` is changed in place and returned.

    An unmatched interior row takes its own column (its vertex weight is finite); the row
    displaced from it does the same, and so on: each row of the chain keeps its own
    column, so the chain ends, at a start that loses its column (the size stays) or at
    a free column (never, for a maximum matching).
    """
    row_of = np.full(len(col), -1, dtype=np.intp)
    row_of[col[col >= 0]] = np.flatnonzero(col >= 0)
    for i in np.flatnonzero(col[:interior] < 0):
        r = int(i)
        while r >= 0:
            displaced = int(row_of[r])
            col[r], row_of[r] = r, r
            if displaced >= 0:
                col[displaced] = -1
            r = displaced if 0 <= displaced < interior else -1
    return col


def unserved_starts(C: np.ndarray, n: int, starts: list[int]) -> list[int]:
    """Starts a maximum route system leaves unserved: the unmatched starts of
    :func:`route_matching`."""
    col = route_matching(C, n)
    size = len(C)
    return sorted(starts[r - (size - n)] for r in range(size - n, size) if col[r] < 0)


def no_route_error(C: np.ndarray, starts: list[int]) -> NoRouteError:
    """The :class:`NoRouteError` for a bipartite matrix C without a perfect matching,
    naming the starts a maximum route system leaves unserved."""
    unserved = unserved_starts(C, len(starts), starts)
    return NoRouteError(
        f"no vertex-disjoint routes join every start to a distinct goal: starts {unserved} "
        f"cannot be served (at most {len(starts) - len(unserved)} of {len(starts)} routes exist)",
        unserved,
    )


def route_cost(A, routes: Sequence[Sequence[int]], interior_unvisited: Sequence[int]) -> float:
    """Cost of a plan: edge weights along the routes + A[i, i] of the unvisited vertices."""
    a = np.asarray(A, dtype=float)
    total = 0.0
    for r in routes:
        for u, v in zip(r[:-1], r[1:], strict=True):
            total += a[u, v]
    return float(total + sum(a[i, i] for i in interior_unvisited))


def plan_routes(
    A,
    starts: Sequence[int],
    goals: Sequence[int],
    backend: str = "assignment",
    *,
    time_limit_s: float = 1.0,
    improve: bool = True,
) -> RoutePlan:
    """Interference-free routes from every start to a distinct goal (Sect. 3.1).

    Parameters
    ----------
    A : (N, N) array_like
        A[i, j] = weight of edge i -> j (>= 0, inf = no edge); A[i, i] = the vertex
        weight of interior vertex i (the paper's delta_i, eq. 5), the penalty for
        leaving it unvisited. Diagonal entries of starts and goals are ignored.
    starts, goals : sequences of n int
        Distinct vertex indices, starts disjoint from goals; every other vertex is interior.
    backend : {"assignment", "ortools"}
        "assignment": SciPy's optimal assignment on the bipartite graph of
        Sect. 3.1, subtour splicing, then local search. "ortools": the same
        prize-collecting problem solved by OR-Tools routing within ``time_limit_s``.
    time_limit_s : float
        Time limit of the OR-Tools backend (s).
    improve : bool
        Run the local search after the assignment (assignment backend only);
        False gives the spliced assignment alone.

    Returns
    -------
    RoutePlan
        ``routes[k][0] == starts[k]``; ``lower_bound`` = the assignment's optimum (eq. 7).

    Raises
    ------
    NoRouteError
        If no vertex-disjoint start-goal system exists; names the starts that cannot be served.
    ValueError
        On a non-square A, NaN or negative weights, a non-finite vertex weight of
        an interior vertex, repeated, overlapping or out-of-range starts / goals,
        or an unknown backend.

    Examples
    --------
    >>> import numpy as np
    >>> inf = np.inf
    >>> A = np.array([[0, 1, inf], [inf, 5.0, 1], [inf, inf, 0]])  # 0 -> 1 -> 2
    >>> plan_routes(A, [0], [2]).routes
    [[0, 1, 2]]
    >>> plan_routes(A, [0], [2]).cost
    2.0
    """
    a, s, g, interior = validate_problem(A, starts, goals)
    if backend not in BACKENDS:
        raise ValueError(f"backend must be 'assignment' or 'ortools', got {backend!r}")
    module, function, option_names = BACKENDS[backend]
    options = {"time_limit_s": time_limit_s, "improve": improve}
    solve = getattr(importlib.import_module(module), function)
    return solve(a, s, g, interior, **{k: options[k] for k in option_names})
