"""Global trajectory planner (Sect. 3.2): optimal grid path on the cost map, shortcut, C2 spline.

1. The cheapest 8-connected cell path under DESIGN.md's traversal cost, searched on
   the very graph the routing level uses (:func:`windward.routing.costs.traversal_graph`),
   with SciPy's compiled Dijkstra (the paper's A* finds the same optimum). Its cost
   therefore equals ``grid_path_costs`` between the same cells.
2. The cell path is shortened greedily: from each kept waypoint, jump to the farthest
   later cell whose straight segment touches only free cells and costs (exact line
   integral) no more than the grid path it replaces (so shortcuts never cut through a
   high-cost region).
3. A C2 spline through the waypoints, time-parameterized at the nominal speed within
   the acceleration limit (:meth:`Trajectory.through_waypoints`).

With ``planning.disturbance_aware = false`` the caller passes a zero cost map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from windward.geometry import Grid
from windward.planning.trajectory import Trajectory
from windward.routing.costs import check_maps

__all__ = ["GlobalPlan", "GlobalPlanner", "NoPathError", "plan_global", "grid_path", "shortcut"]


class NoPathError(ValueError):
    """No free grid path joins the start and the goal."""


@dataclass(frozen=True)
class GlobalPlan:
    """Result of :func:`plan_global`.

    Attributes
    ----------
    cells : (K, 2) int
        The optimal cell path (iy, iz), start cell first.
    cost : float
        Its traversal cost (DESIGN.md), equal to ``grid_path_costs`` between its end cells.
    waypoints : (W, 2) float
        The shortened polyline (m), from the start point to the goal point.
    trajectory : Trajectory
        The C2 trajectory along the waypoints.
    """

    cells: np.ndarray
    cost: float
    waypoints: np.ndarray
    trajectory: Trajectory


def _nearest_free_cell(grid: Grid, free: np.ndarray, point: np.ndarray) -> np.ndarray:
    lo = [grid.extent[0], grid.extent[2]]
    cell = grid.cell_of(np.clip(point, lo, [grid.extent[1], grid.extent[3]]))
    if free[cell[0], cell[1]]:
        return cell
    idx = np.argwhere(free)
    if len(idx) == 0:
        raise NoPathError("the grid has no free cell")
    d = np.linalg.norm(grid.center_of(idx) - point, axis=1)
    return idx[int(np.argmin(d))]


# Kernels: float64 / bool C-contiguous arrays, one signature each, cached on disk, fastmath
# off. Each is checked against the reference it transcribes (tests/test_planning_global.py).
_jit = numba.njit(cache=True, fastmath=False, nogil=True)


@_jit
def _heap_push(hd, hv, size, d, v):
    """Push (d, v) on the binary heap (hd, hv)[:size]; returns the new size. The top is the
    least d, and of equal d the greatest v: the order of SciPy's queue of (-d, v) pairs."""
    i = size
    while i > 0:
        parent = (i - 1) // 2
        if hd[parent] < d or (hd[parent] == d and hv[parent] > v):
            break
        hd[i] = hd[parent]
        hv[i] = hv[parent]
        i = parent
    hd[i] = d
    hv[i] = v
    return size + 1


@_jit
def _heap_pop(hd, hv, size):
    """Remove the top of the heap (hd, hv)[:size]; returns the new size."""
    size -= 1
    d = hd[size]
    v = hv[size]
    i = 0
    while True:
        child = 2 * i + 1
        if child >= size:
            break
        other = child + 1
        if other < size and (hd[other] < hd[child]
                             or (hd[other] == hd[child] and hv[other] > hv[child])):
            child = other
        if d < hd[child] or (d == hd[child] and v > hv[child]):
            break
        hd[i] = hd[child]
        hv[i] = hv[child]
        i = child
    hd[i] = d
    hv[i] = v
    return size


@_jit
def _grid_search(m, free, cell_size, beta, s, g):
    """Dijkstra on the traversal graph from flat cell ``s``, stopped when ``g`` is settled.

    A transcription of ``scipy.sparse.csgraph.dijkstra`` (its priority queue of (-d, v)
    pairs, strict improvement) on :func:`windward.routing.costs.traversal_graph`, whose
    edges and weights are generated on the fly: the same pops in the same order, so the
    same predecessors and distances. Returns the path's flat cells (K,) from s to g and
    their distances (K,); empty arrays if g is unreachable.
    """
    ny, nz = free.shape
    n = ny * nz
    dist = np.full(n, np.inf)
    pred = np.full(n, -1, np.int64)
    hd = np.empty(8 * n + 1)  # each directed edge pushes at most once
    hv = np.empty(8 * n + 1, np.int64)
    dist[s] = 0.0
    size = _heap_push(hd, hv, 0, 0.0, s)
    diagonal = cell_size * math.sqrt(2.0)
    half_beta = beta * 0.5
    found = False
    while size > 0:
        d_v = hd[0]
        v = hv[0]
        size = _heap_pop(hd, hv, size)
        if dist[v] < d_v:
            continue  # a stale entry
        if v == g:
            found = True
            break
        iy = v // nz
        iz = v - iy * nz
        if not free[iy, iz]:
            continue  # a blocked cell has no edges
        m_v = m[iy, iz]
        for y in range(max(iy - 1, 0), min(iy + 2, ny)):
            for z in range(max(iz - 1, 0), min(iz + 2, nz)):
                if (y == iy and z == iz) or not free[y, z]:
                    continue
                if y != iy and z != iz:
                    if not (free[y, iz] and free[iy, z]):
                        continue  # no corner cutting
                    length = diagonal
                else:
                    length = cell_size
                nd = d_v + length * (1.0 + half_beta * (m_v + m[y, z]))
                j = y * nz + z
                if dist[j] > nd:
                    dist[j] = nd
                    pred[j] = v
                    size = _heap_push(hd, hv, size, nd, j)
    if not found:
        return np.empty(0, np.int64), np.empty(0)
    k = 1
    v = g
    while v != s:
        v = pred[v]
        k += 1
    path = np.empty(k, np.int64)
    v = g
    for i in range(k - 1, -1, -1):
        path[i] = v
        v = pred[v]
    return path, dist[path]


def grid_path(cost_map, free, cell_size: float, beta: float, start_cell, goal_cell):
    """The optimal cell path between two cells under the traversal cost.

    Parameters
    ----------
    cost_map : (ny, nz) array_like, N
        Cost map m (Sect. 2.2).
    free : (ny, nz) bool
        Passable cells.
    cell_size : float
        Cell edge (m).
    beta : float
        Weight of the cost map (1/N).
    start_cell, goal_cell : (2,) int
        (iy, iz).

    Returns
    -------
    cells : (K, 2) int ndarray
        The path, both end cells included.
    cumulative_cost : (K,) ndarray
        Cost from the start cell to each cell of the path.

    Raises
    ------
    NoPathError
        If the goal is unreachable.
    """
    m, f = check_maps(cost_map, free, cell_size, beta)
    nz = m.shape[1]
    s = int(start_cell[0]) * nz + int(start_cell[1])
    g = int(goal_cell[0]) * nz + int(goal_cell[1])
    flat, cum = _grid_search(np.ascontiguousarray(m), np.ascontiguousarray(f),
                             float(cell_size), float(beta), s, g)
    if len(flat) == 0:
        raise NoPathError(f"no free path from cell {tuple(start_cell)} to cell {tuple(goal_cell)}")
    return np.stack([flat // nz, flat % nz], axis=1), cum


_TOUCH = 1e-9  # cell widths: a segment this close to a cell touches it (see _segment_costs)
_SIDES = (-_TOUCH, _TOUCH)


def _segment_costs(grid: Grid, free, cost_map, beta, a: np.ndarray, b: np.ndarray):
    """(valid, cost) of the straight segments a[j] -> b[j], by exact grid traversal.

    Each segment is cut at every grid line it crosses (Amanatides-Woo, all segments at
    once on padded arrays), so it is known cell by cell, not by samples.

    * valid: every cell the closed segment touches is free -- touching a blocked cell's
      edge or corner counts as entering it (a supercover). This is the conservative side,
      and the rule the grid path's diagonal steps already obey (no step cuts a blocked
      corner), so a grid step between cell centres, which passes exactly through a
      corner, is valid exactly when the grid search allows it. Touching is decided to
      ``_TOUCH`` cell widths, so a corner hit in exact arithmetic is not lost to rounding.
    * cost: the exact line integral of (1 + beta m) ds, m piecewise constant per cell
      (the continuous traversal cost); a stretch running along a grid line takes the
      dearer of the two cells beside it.

    Parameters
    ----------
    a, b : (S, 2) float
        Segment end points (m), inside the grid.

    Returns
    -------
    valid : (S,) bool
    cost : (S,) float, N m
    """
    o = np.asarray(grid.origin, dtype=float)
    ua, ub = (a - o) / grid.cell_size, (b - o) / grid.cell_size  # grid units
    d = ub - ua
    lo, hi = np.minimum(ua, ub), np.maximum(ua, ub)
    first = np.floor(lo) + 1.0  # the first grid line strictly above lo, per axis
    count = np.maximum(np.ceil(hi) - first, 0.0)  # lines strictly between lo and hi
    cuts = [np.zeros((len(a), 0))]
    for ax in range(2):
        k = first[:, ax, None] + np.arange(int(count[:, ax].max(initial=0)))
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (k - ua[:, ax, None]) / d[:, ax, None]
        cuts.append(np.where(k < hi[:, ax, None], t, 1.0))  # padding repeats the end
    t = np.sort(np.concatenate([np.zeros((len(a), 1)), np.ones((len(a), 1)), *cuts], 1), 1)
    mid = 0.5 * (t[:, 1:] + t[:, :-1])
    # the cells around each point, to _TOUCH: one cell inside, up to 2 x 2 on a corner
    pts = ua[:, None, :] + np.concatenate([t, mid], 1)[..., None] * d[:, None, :]
    ny, nz = free.shape
    cy = [np.clip(np.floor(pts[..., 0] + s), 0, ny - 1).astype(np.intp) for s in _SIDES]
    cz = [np.clip(np.floor(pts[..., 1] + s), 0, nz - 1).astype(np.intp) for s in _SIDES]
    ok = np.ones(len(a), bool)
    m_mid = np.full(mid.shape, -np.inf)
    n_t = t.shape[1]
    for iy in cy:
        for iz in cz:
            ok &= free[iy, iz].all(axis=1)
            m_mid = np.maximum(m_mid, cost_map[iy[:, n_t:], iz[:, n_t:]])
    length = np.linalg.norm(b - a, axis=1)
    cost = length * np.sum(np.diff(t, axis=1) * (1.0 + beta * m_mid), axis=1)
    return ok, cost


def shortcut(grid: Grid, free, cost_map, beta: float, points, cumulative_cost,
             lookahead: int = 48) -> np.ndarray:
    """Indices of the kept points of a path after greedy shortcutting.

    From each kept point, the farthest later point is taken whose straight segment touches
    only free cells (a blocked cell's corner or edge counts) and costs (the exact line
    integral of the traversal cost) no more than the path it replaces.

    Parameters
    ----------
    grid : Grid
    free : (ny, nz) bool
    cost_map : (ny, nz) N
    beta : float
    points : (K, 2) float
        Path points (m).
    cumulative_cost : (K,) float
        Path cost from the first point to each.
    lookahead : int
        Candidates considered from each kept point (bounds the work on long paths; the
        greedy jumps repeat, so an open stretch longer than this is still straightened).

    Returns
    -------
    (W,) int ndarray
        Increasing indices into ``points``, first and last included.
    """
    p = np.asarray(points, dtype=float)
    c = np.asarray(cumulative_cost, dtype=float)
    m = np.asarray(cost_map, dtype=float)
    keep = [0]
    i = 0
    last = len(p) - 1
    while i < last:
        j = np.arange(i + 1, min(last, i + lookahead) + 1)
        ok, seg = _segment_costs(grid, free, m, beta, np.repeat(p[i : i + 1], len(j), 0), p[j])
        ok &= seg <= (c[j] - c[i]) * (1 + 1e-9) + 1e-9
        ok[0] = True  # the next grid step is always allowed
        i = int(j[np.flatnonzero(ok)[-1]])
        keep.append(i)
    return np.asarray(keep)


def plan_global(
    grid: Grid,
    free,
    cost_map,
    beta: float,
    start,
    goal,
    speed: float,
    max_accel: float,
) -> GlobalPlan:
    """Global trajectory from ``start`` to ``goal`` over the cost map (Sect. 3.2, Fig. 5).

    Parameters
    ----------
    grid : Grid
        The planning grid (the belief's grid).
    free : (ny, nz) bool
        Passable cells (obstacles inflated by the vehicle radius are False).
    cost_map : (ny, nz) array_like, N
        ``belief.cost_map()``, or zeros for the disturbance-unaware ablation.
    beta : float
        Weight of the cost map in the traversal cost (``routing.beta``), 1/N.
    start, goal : (2,) array_like, m
        A start in a blocked cell (a vehicle pushed near an obstacle) starts the grid
        search from the nearest free cell.
    speed, max_accel : float
        Nominal speed (m/s) and acceleration limit (m/s^2).

    Returns
    -------
    GlobalPlan

    Raises
    ------
    NoPathError
        If no free path exists.

    Examples
    --------
    >>> import numpy as np
    >>> g = Grid((0, 0), (10, 4), 0.5)
    >>> plan = plan_global(g, np.ones((10, 4), bool), np.zeros((10, 4)), 1.0,
    ...                    [0.25, 0.25], [4.75, 0.25], 1.0, 1.0)
    >>> round(plan.cost, 3), len(plan.waypoints)
    (4.5, 2)
    """
    free = np.asarray(free, dtype=bool)
    m = np.asarray(cost_map, dtype=float)
    start = np.asarray(start, dtype=float)
    goal = np.asarray(goal, dtype=float)
    s_cell = _nearest_free_cell(grid, free, start)
    g_cell = _nearest_free_cell(grid, free, goal)
    cells, cum = grid_path(m, free, grid.cell_size, beta, s_cell, g_cell)
    pts = grid.center_of(cells)
    lo = [grid.extent[0], grid.extent[2]]
    hi = [grid.extent[1], grid.extent[3]]
    start_cell_free = bool(free[tuple(grid.cell_of(np.clip(start, lo, hi)))])
    # the exact end points replace the end cell centres
    if start_cell_free:
        pts[0] = start
    pts[-1] = goal
    keep = shortcut(grid, free, m, beta, pts, cum)
    waypoints = pts[keep]
    if not start_cell_free:
        waypoints = np.vstack([start, waypoints])
    traj = Trajectory.through_waypoints(waypoints, speed, max_accel)
    return GlobalPlan(cells, float(cum[-1]), waypoints, traj)


@dataclass(frozen=True)
class GlobalPlanner:
    """:func:`plan_global` with the parts fixed for a mission bound once (OMPL: the problem
    is composed, not rebuilt); what changes, the cost map and the end points, per call.

    Parameters
    ----------
    grid : Grid
    free : (ny, nz) bool ndarray
    beta : float
        ``routing.beta``, 1/N.
    speed, max_accel : float
        ``planning.nominal_speed_mps`` and ``planning.max_accel_mps2``.
    """

    grid: Grid
    free: np.ndarray
    beta: float
    speed: float
    max_accel: float

    def plan(self, cost_map, start, goal) -> GlobalPlan:
        """The global trajectory from ``start`` to ``goal`` over ``cost_map`` (see
        :func:`plan_global`; raises :class:`NoPathError`)."""
        return plan_global(self.grid, self.free, cost_map, self.beta, start, goal, self.speed,
                           self.max_accel)
