"""Traversal cost on the cost map: the one definition shared by routing and the global planner.

DESIGN.md, "Traversal cost": an 8-connected grid of cell centres. A step between
adjacent free cells a -> b costs

    |c_a - c_b| * (1 + beta * (m_a + m_b) / 2),

with c the cell centre (m) and m the cost map value (Sect. 2.2: the magnitude of
the believed disturbance force, N). Obstacle cells are impassable, and a
diagonal step is allowed only when both cells it cuts past are free (no corner
cutting). The paper runs A* between the navigation graph's vertices (Sect. 2.2);
we run one multi-source Dijkstra in compiled code (``scipy.sparse.csgraph``),
which gives the same optimal costs for every pair at once.

The step cost is symmetric (a -> b costs what b -> a costs), so the graph is
undirected; :func:`grid_path_costs` uses that to search from the smaller side.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import dijkstra

__all__ = [
    "traversal_graph",
    "grid_path_costs",
    "grid_edges",
    "grid_structure",
    "weighted_graph",
    "check_maps",
    "shortest_costs",
]

# (dy, dz) of the 8 neighbours; the four "forward" ones suffice to enumerate each
# undirected step once, the graph stores both directions.
_FORWARD_STEPS = ((1, 0), (0, 1), (1, 1), (1, -1))


def check_maps(cost_map, free, cell_size, beta) -> tuple[np.ndarray, np.ndarray]:
    """Validate a cost map and its free mask; returns them as (float, bool) arrays.

    Raises
    ------
    ValueError
        On shape mismatch, a non-boolean mask, negative or non-finite costs, or a
        bad ``cell_size`` / ``beta``.
    """
    m = np.asarray(cost_map, dtype=float)
    f = np.asarray(free)
    if m.ndim != 2:
        raise ValueError(f"cost_map must be a 2-D (ny, nz) array, got shape {m.shape}")
    if f.shape != m.shape:
        raise ValueError(f"free mask shape {f.shape} must equal cost_map shape {m.shape}")
    if f.dtype != bool:
        raise ValueError(f"free must be a boolean mask (True = passable), got dtype {f.dtype}")
    if not np.all(np.isfinite(m)):
        raise ValueError("cost_map holds NaN or infinite values")
    if np.any(m < 0):
        raise ValueError(f"cost_map must be >= 0 (a force magnitude), min is {m.min():g}")
    if not (np.isfinite(cell_size) and cell_size > 0):
        raise ValueError(f"cell_size must be finite and > 0, got {cell_size}")
    if not (np.isfinite(beta) and beta >= 0):
        raise ValueError(f"beta must be finite and >= 0, got {beta}")
    return m, f


def grid_edges(free: np.ndarray, cell_size: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The undirected steps of the 8-connected grid of free cells, each listed once.

    Parameters
    ----------
    free : (ny, nz) bool
        True where a cell is passable.
    cell_size : float
        Cell edge (m).

    Returns
    -------
    a, b : (E,) int
        Flat indices ``iy * nz + iz`` of the two end cells of every step.
    length : (E,) float
        Distance between the two cell centres (m): ``cell_size`` or ``sqrt(2) cell_size``.

    Notes
    -----
    A diagonal step is listed only when both cells it cuts past are free.
    The structure depends on the obstacles only, so callers that re-weight the
    same grid for a new cost map (the navigation graph, once per routing event)
    compute it once.
    """
    f = np.asarray(free, dtype=bool)
    ny, nz = f.shape
    flat = np.arange(ny * nz).reshape(ny, nz)
    a_parts, b_parts, len_parts = [], [], []
    for dy, dz in _FORWARD_STEPS:
        # slices of the source cells whose neighbour (iy + dy, iz + dz) is inside the grid
        ys = slice(0, ny - dy)
        yd = slice(dy, ny)
        zs = slice(max(0, -dz), nz - max(0, dz))
        zd = slice(max(0, dz), nz - max(0, -dz))
        ok = f[ys, zs] & f[yd, zd]
        if dy and dz:  # diagonal: the two cells it cuts past must be free too
            ok &= f[yd, zs] & f[ys, zd]
        a_parts.append(flat[ys, zs][ok])
        b_parts.append(flat[yd, zd][ok])
        step = cell_size * (np.sqrt(2.0) if (dy and dz) else 1.0)
        len_parts.append(np.full(int(ok.sum()), step))
    return np.concatenate(a_parts), np.concatenate(b_parts), np.concatenate(len_parts)


def weighted_graph(
    cost_flat: np.ndarray, edges: tuple[np.ndarray, np.ndarray, np.ndarray], beta: float, n: int
) -> sp.csr_matrix:
    """The symmetric traversal graph over ``n`` cells from precomputed :func:`grid_edges`
    and a flat (validated) cost map: step a <-> b costs ``length (1 + beta (m_a + m_b) / 2)``.
    """
    a, b, length = edges
    w = length * (1.0 + beta * 0.5 * (cost_flat[a] + cost_flat[b]))
    rows = np.concatenate([a, b])
    cols = np.concatenate([b, a])
    return sp.csr_matrix((np.concatenate([w, w]), (rows, cols)), shape=(n, n))


_STRUCTURES: dict[tuple, tuple] = {}  # grid structure per (free mask, cell size), a few kept
_STRUCTURES_KEPT = 8


def grid_structure(f: np.ndarray, cell_size: float) -> tuple:
    """:func:`grid_edges` of a free mask and the canonical CSR layout of its symmetric
    graph (row pointers, sorted column indices, and the position in the concatenated
    ``[w, w]`` data of each stored entry), computed once per mask.

    Shared by :func:`traversal_graph` and the edge-cost searches
    (:class:`windward.routing.incremental.EdgeCostCache`); the arrays are kept, so callers
    must not write into them."""
    key = (f.shape, float(cell_size), f.tobytes())
    hit = _STRUCTURES.get(key)
    if hit is not None:
        return hit
    edges = grid_edges(f, cell_size)
    a, b, _ = edges
    rows = np.concatenate([a, b])
    cols = np.concatenate([b, a])
    order = np.lexsort((cols, rows))
    indptr = np.zeros(f.size + 1, dtype=np.int32)
    np.cumsum(np.bincount(rows, minlength=f.size), out=indptr[1:])
    hit = (edges, indptr, cols[order].astype(np.int32), order)
    if len(_STRUCTURES) >= _STRUCTURES_KEPT:
        _STRUCTURES.pop(next(iter(_STRUCTURES)))
    _STRUCTURES[key] = hit
    return hit


def traversal_graph(cost_map, free, cell_size: float, beta: float) -> sp.csr_matrix:
    """Sparse graph of the traversal cost (DESIGN.md) over the grid cells.

    Parameters
    ----------
    cost_map : (ny, nz) array_like, N
        Cost map m (Sect. 2.2), >= 0.
    free : (ny, nz) bool
        True where a cell is passable (obstacle cells, inflated by the vehicle
        radius, are False).
    cell_size : float
        Cell edge (m).
    beta : float
        Weight of the cost map, 1/N; ``beta = 0`` gives plain path length.

    Returns
    -------
    scipy.sparse.csr_matrix, shape (ny * nz, ny * nz)
        Entry (a, b) is the cost of the step a -> b, ``|c_a - c_b| (1 + beta (m_a + m_b) / 2)``;
        cells are numbered ``iy * nz + iz``. Symmetric; every weight is > 0;
        blocked cells have no edges.

    Raises
    ------
    ValueError
        On shape mismatch, a non-boolean mask, negative or non-finite costs, or a
        bad ``cell_size`` / ``beta``.

    Examples
    --------
    >>> import numpy as np
    >>> g = traversal_graph(np.zeros((2, 2)), np.ones((2, 2), bool), 1.0, 1.0)
    >>> g.shape, g.nnz
    ((4, 4), 12)
    """
    m, f = check_maps(cost_map, free, cell_size, beta)
    # the matrix weighted_graph builds, laid out directly (the structure depends on the
    # obstacles only, the weights are weighted_graph's arithmetic)
    (a, b, length), indptr, indices, order = grid_structure(f, float(cell_size))
    flat = m.ravel()
    w = length * (1.0 + float(beta) * 0.5 * (flat[a] + flat[b]))
    data = np.concatenate([w, w])[order]
    # copies: the kept structure must not be shared with a matrix the caller may alter
    return sp.csr_matrix((data, indices.copy(), indptr.copy()), shape=(m.size, m.size))


def _as_cells(cells, shape: tuple[int, int], name: str) -> np.ndarray:
    c = np.asarray(cells)
    if c.size == 0:
        c = c.reshape(0, 2)
    if c.ndim != 2 or c.shape[1] != 2:
        raise ValueError(f"{name} must be an (k, 2) array of (iy, iz) cell indices, got {c.shape}")
    if c.size and not np.issubdtype(c.dtype, np.integer):
        if not np.all(np.isfinite(c)) or np.any(c != np.round(c)):
            raise ValueError(f"{name} must hold integer cell indices")
    c = c.astype(np.intp)
    bad = (c[:, 0] < 0) | (c[:, 0] >= shape[0]) | (c[:, 1] < 0) | (c[:, 1] >= shape[1])
    if np.any(bad):
        raise ValueError(f"{name} cell {c[bad][0].tolist()} is outside the grid of shape {shape}")
    return c


def shortest_costs(
    graph: sp.csr_matrix, src_flat: np.ndarray, dst_flat: np.ndarray, from_smaller: bool = True
) -> np.ndarray:
    """(len(src), len(dst)) optimal costs on the undirected ``graph`` by one multi-source Dijkstra.

    Searches from whichever side has fewer distinct cells (the graph is symmetric),
    or always from the sources when ``from_smaller`` is False.
    """
    src_u, src_inv = np.unique(src_flat, return_inverse=True)
    dst_u, dst_inv = np.unique(dst_flat, return_inverse=True)
    if len(src_u) == 0 or len(dst_u) == 0:
        return np.zeros((len(src_flat), len(dst_flat)))
    if len(src_u) <= len(dst_u) or not from_smaller:
        d = dijkstra(graph, directed=True, indices=src_u)[:, dst_u]
    else:
        d = dijkstra(graph, directed=True, indices=dst_u)[:, src_u].T
    return d[np.ix_(src_inv.ravel(), dst_inv.ravel())]


def grid_path_costs(cost_map, free, cell_size: float, beta: float, sources, targets) -> np.ndarray:
    """Optimal traversal cost from every source cell to every target cell (DESIGN.md).

    Parameters
    ----------
    cost_map : (ny, nz) array_like, N
        Cost map m (Sect. 2.2), >= 0.
    free : (ny, nz) bool
        True where a cell is passable.
    cell_size : float
        Cell edge (m).
    beta : float
        Weight of the cost map, 1/N.
    sources : (k, 2) int
        (iy, iz) cell indices.
    targets : (l, 2) int
        (iy, iz) cell indices.

    Returns
    -------
    (k, l) ndarray
        Minimum over 8-connected paths of the summed step costs
        ``|c_a - c_b| (1 + beta (m_a + m_b) / 2)``; 0 from a cell to itself;
        ``inf`` where no path exists (a blocked source or target cell is
        reachable only from itself).

    Raises
    ------
    ValueError
        On bad maps (see :func:`traversal_graph`) or cells outside the grid.

    Notes
    -----
    One call of ``scipy.sparse.csgraph.dijkstra`` from the distinct cells of the
    smaller side; the step cost is symmetric, so both directions agree.

    Examples
    --------
    >>> import numpy as np
    >>> free = np.ones((3, 3), bool)
    >>> float(grid_path_costs(np.zeros((3, 3)), free, 0.5, 1.0, [[0, 0]], [[2, 2]])[0, 0])
    1.4142135623730951
    """
    m, f = check_maps(cost_map, free, cell_size, beta)
    src = _as_cells(sources, m.shape, "sources")
    dst = _as_cells(targets, m.shape, "targets")
    graph = weighted_graph(m.ravel(), grid_edges(f, float(cell_size)), float(beta), m.size)
    nz = m.shape[1]
    return shortest_costs(graph, src[:, 0] * nz + src[:, 1], dst[:, 0] * nz + dst[:, 1])
