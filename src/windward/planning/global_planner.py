"""Global trajectory planner (Sect. 3.2): optimal grid path on the cost map, shortcut, C2 spline.

1. The cheapest 8-connected cell path under DESIGN.md's traversal cost, on the graph the
   routing level uses (:func:`windward.routing.costs.traversal_graph`, its edges made on
   the fly): a compiled transcription of SciPy's Dijkstra, stopped when the goal is
   settled (the paper's A* finds the same optimum; this finds SciPy's very path, ties
   included). Its cost therefore equals ``grid_path_costs`` between the same cells.
2. The cell path is shortened greedily: from each kept waypoint, jump to the farthest
   later cell whose straight segment touches only free cells and costs (exact line
   integral) no more than the grid path it replaces (so shortcuts never cut through a
   high-cost region). :func:`segment_costs` is the vectorized statement of that test;
   the planner runs its compiled transcription, farthest candidate first.
3. A C2 spline through the waypoints, time-parameterized at the nominal speed within
   the acceleration limit (:meth:`Trajectory.through_waypoints`).

With ``planning.disturbance_aware = false`` the caller passes a zero cost map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from windward.geometry import Grid
from windward.jit import jit
from windward.planning.trajectory import Trajectory
from windward.routing.costs import check_maps

__all__ = [
    "GlobalPlan", "GlobalPlanner", "NoPathError", "plan_global", "grid_path", "shortcut",
    "segment_costs",
]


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


def _end_cell(grid: Grid, free: np.ndarray, point: np.ndarray) -> tuple[tuple[int, int], bool]:
    """The search's end cell for ``point`` (2,) m and whether the point's own cell is free.

    The point's cell, the point clipped into the grid (``grid.cell_of`` after ``np.clip``,
    in scalar arithmetic); if that cell is blocked, the free cell of nearest centre.
    """
    y0, y1, z0, z1 = grid.extent
    py, pz = float(point[0]), float(point[1])
    if not (math.isfinite(py) and math.isfinite(pz)):
        raise ValueError(f"end point ({py:g}, {pz:g}) is not finite")
    ny, nz = grid.shape
    iy = min(math.floor((min(max(py, y0), y1) - y0) / grid.cell_size), ny - 1)
    iz = min(math.floor((min(max(pz, z0), z1) - z0) / grid.cell_size), nz - 1)
    if free[iy, iz]:
        return (iy, iz), True
    idx = np.argwhere(free)
    if len(idx) == 0:
        raise NoPathError("the grid has no free cell")
    d = np.linalg.norm(grid.center_of(idx) - point, axis=1)
    near = idx[int(np.argmin(d))]
    return (int(near[0]), int(near[1])), False


# Kernels: float64 / bool C-contiguous arrays, one signature each, cached on disk, fastmath
# off. Each is checked against the reference it transcribes (tests/test_planning_global.py).
_jit = jit()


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
    same predecessors and distances. Returns the path's cells (K, 2) (iy, iz) from s to g
    and their distances (K,); empty arrays if g is unreachable.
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
        return np.empty((0, 2), np.int64), np.empty(0)
    k = 1
    v = g
    while v != s:
        v = pred[v]
        k += 1
    cells = np.empty((k, 2), np.int64)
    cum = np.empty(k)
    v = g
    for i in range(k - 1, -1, -1):
        cells[i, 0] = v // nz
        cells[i, 1] = v % nz
        cum[i] = dist[v]
        v = pred[v]
    return cells, cum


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
    return _search(np.ascontiguousarray(m), np.ascontiguousarray(f), float(cell_size),
                   float(beta), start_cell, goal_cell)


def _search(m, free, cell_size, beta, start_cell, goal_cell):
    """:func:`grid_path` on validated C-contiguous maps."""
    nz = m.shape[1]
    s = int(start_cell[0]) * nz + int(start_cell[1])
    g = int(goal_cell[0]) * nz + int(goal_cell[1])
    cells, cum = _grid_search(m, free, cell_size, beta, s, g)
    if len(cells) == 0:
        raise NoPathError(f"no free path from cell {tuple(start_cell)} to cell {tuple(goal_cell)}")
    return cells, cum


_TOUCH = 1e-9  # cell widths: a segment this close to a cell touches it (see segment_costs)
_SIDES = (-_TOUCH, _TOUCH)
_LOOKAHEAD = 48  # shortcut candidates per kept point


def segment_costs(grid: Grid, free, cost_map, beta, a: np.ndarray, b: np.ndarray):
    """(valid, cost) of the straight segments a[j] -> b[j], by exact grid traversal (numpy;
    :func:`shortcut` runs a compiled transcription of it, one segment at a time).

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
             lookahead: int = _LOOKAHEAD) -> np.ndarray:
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
    p = np.ascontiguousarray(points, dtype=float)
    c = np.ascontiguousarray(cumulative_cost, dtype=float)
    m = np.ascontiguousarray(cost_map, dtype=float)
    f = np.ascontiguousarray(free, dtype=bool)
    origin = np.asarray(grid.origin, dtype=float)
    return _shortcut(origin, grid.cell_size, f, m, float(beta), p, c, int(lookahead))


@_jit
def _segment(origin, cell_size, free, m, beta, a, b):
    """:func:`segment_costs` of one segment a -> b (2,): (valid, cost). The same cut
    points, cells and touching rule; the cost summed in order (the reference sums padded
    rows pairwise, so the two agree to rounding)."""
    ny, nz = free.shape
    ua = (a - origin) / cell_size  # grid units
    ub = (b - origin) / cell_size
    d = ub - ua
    counts = np.zeros(2, np.int64)
    firsts = np.zeros(2)
    for ax in range(2):
        lo = min(ua[ax], ub[ax])
        hi = max(ua[ax], ub[ax])
        firsts[ax] = math.floor(lo) + 1.0
        counts[ax] = int(max(math.ceil(hi) - firsts[ax], 0.0))
    t = np.empty(2 + counts[0] + counts[1])
    t[0] = 0.0
    t[1] = 1.0
    n_t = 2
    for ax in range(2):
        for q in range(counts[ax]):
            t[n_t] = (firsts[ax] + q - ua[ax]) / d[ax]
            n_t += 1
    t.sort()
    total = 0.0
    for i in range(2 * n_t - 1):  # the cut points, then the middles of the pieces
        if i < n_t:
            u = t[i]
        else:
            u = 0.5 * (t[i - n_t + 1] + t[i - n_t])
        py = ua[0] + u * d[0]
        pz = ua[1] + u * d[1]
        m_max = -np.inf
        for sy in (-_TOUCH, _TOUCH):  # the cells within _TOUCH: 1, or up to 2 x 2
            iy = int(min(max(math.floor(py + sy), 0.0), ny - 1.0))
            for sz in (-_TOUCH, _TOUCH):
                iz = int(min(max(math.floor(pz + sz), 0.0), nz - 1.0))
                if not free[iy, iz]:
                    return False, 0.0
                m_max = max(m_max, m[iy, iz])
        if i >= n_t:
            total += (t[i - n_t + 1] - t[i - n_t]) * (1.0 + beta * m_max)
    dy = b[0] - a[0]
    dz = b[1] - a[1]
    return True, math.sqrt(dy * dy + dz * dz) * total


@_jit
def _shortcut(origin, cell_size, free, m, beta, p, c, lookahead):
    """:func:`shortcut`'s greedy loop: from each kept point the candidates are tried from
    the farthest down, so the first one accepted is the farthest."""
    last = p.shape[0] - 1
    keep = np.empty(last + 1, np.int64)
    keep[0] = 0
    n_keep = 1
    i = 0
    while i < last:
        nxt = i + 1  # the next grid step is always allowed
        for j in range(min(last, i + lookahead), i + 1, -1):
            ok, seg = _segment(origin, cell_size, free, m, beta, p[i], p[j])
            if ok and seg <= (c[j] - c[i]) * (1 + 1e-9) + 1e-9:
                nxt = j
                break
        i = nxt
        keep[n_keep] = i
        n_keep += 1
    return keep[:n_keep]


@_jit
def _waypoints(origin, cell_size, free, m, beta, cells, cum, start, goal, start_free,
               lookahead):
    """:func:`plan_global`'s polyline (W, 2): the cell centres of the path, its end points
    replaced by the exact ones (the start prepended when its own cell is blocked),
    shortened by :func:`shortcut`."""
    k = cells.shape[0]
    pts = np.empty((k, 2))
    for i in range(k):
        for ax in range(2):
            pts[i, ax] = origin[ax] + (cells[i, ax] + 0.5) * cell_size  # Grid.center_of
    if start_free:
        pts[0] = start
    pts[k - 1] = goal
    keep = _shortcut(origin, cell_size, free, m, beta, pts, cum, lookahead)
    lead = 0 if start_free else 1
    out = np.empty((len(keep) + lead, 2))
    out[0] = start
    for i in range(len(keep)):
        out[i + lead] = pts[keep[i]]
    return out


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
    m, free = _checked(grid, free, cost_map, beta)
    return _plan(grid, free, m, float(beta), start, goal, speed, max_accel)


def _checked(grid: Grid, free, cost_map, beta) -> tuple[np.ndarray, np.ndarray]:
    """The validated C-contiguous (cost map, free mask) of :func:`plan_global`."""
    m, free = check_maps(cost_map, np.asarray(free, dtype=bool), grid.cell_size, beta)
    return np.ascontiguousarray(m), np.ascontiguousarray(free)


def _plan(grid: Grid, free, m, beta: float, start, goal, speed, max_accel) -> GlobalPlan:
    """:func:`plan_global` on maps validated by :func:`_checked`."""
    start = np.asarray(start, dtype=float)
    goal = np.asarray(goal, dtype=float)
    s_cell, start_cell_free = _end_cell(grid, free, start)
    g_cell, _ = _end_cell(grid, free, goal)
    cells, cum = _search(m, free, grid.cell_size, beta, s_cell, g_cell)
    waypoints = _waypoints(np.asarray(grid.origin), grid.cell_size, free, m, beta,
                           cells, cum, start, goal, start_cell_free, _LOOKAHEAD)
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

    def plan_many(self, cost_map, starts, goals) -> list[GlobalPlan | NoPathError]:
        """:meth:`plan` from each of ``starts`` (P, 2) m to the goal beside it in ``goals``
        (P, 2) m over one ``cost_map``, validated once; where no path exists the entry is
        the :class:`NoPathError` :meth:`plan` would raise (``asyncio.gather``'s
        ``return_exceptions``), so one unreachable goal does not stop the others."""
        m, free = _checked(self.grid, self.free, cost_map, self.beta)
        out: list[GlobalPlan | NoPathError] = []
        for start, goal in zip(starts, goals, strict=True):
            try:
                out.append(_plan(self.grid, free, m, float(self.beta), start, goal,
                                 self.speed, self.max_accel))
            except NoPathError as exc:
                out.append(exc)
        return out
