"""The navigation graph of Sect. 2.2 and its adjacency matrix A (Sect. 3.1).

Vertices 0..m-1 are the targets; each has directed edges to its k nearest
targets (Euclidean). At a routing event the vehicles' current positions join as
start vertices m..m+n-1, each with edges to its k nearest targets. Edge weights
are optimal traversal costs on the current cost map (:mod:`windward.routing.costs`),
computed by one multi-source Dijkstra from the target cells per routing event
(the step cost is symmetric, so the same search also gives vehicle -> target
costs). The k-NN structure and the grid's step list depend only on the target
positions and the obstacles, so they are computed once.
"""

from __future__ import annotations

import logging

import numpy as np
from scipy.spatial import cKDTree

from windward.geometry import Grid
from windward.routing.costs import check_maps, grid_edges, shortest_costs, weighted_graph
from windward.routing.incremental import EdgeCostCache

__all__ = ["NavigationGraph"]

log = logging.getLogger(__name__)


class NavigationGraph:
    """Targets joined to their k nearest targets; vehicles joined as start vertices.

    Parameters
    ----------
    grid : Grid
        The world grid the cost map lives on.
    free : (ny, nz) bool
        True where a cell is passable (``~occupancy_grid(...)``).
    targets : (m, 2) array_like
        Target positions (m), vertices 0..m-1; snapped to the centres of their cells.
    k : int
        Edges from each vertex to its k nearest targets (Sect. 2.2); capped at
        m - 1 for targets and m for vehicles.
    beta : float
        Weight of the cost map in the traversal cost, 1/N.

    Attributes
    ----------
    m : int
        Number of targets.
    targets : (m, 2) float ndarray
        The targets at their cell centres: the points the vehicles fly to.
    neighbors : (m, k') int
        ``neighbors[i]`` = the k' = min(k, m - 1) nearest other targets of target i.
    edge_mask : (m, m) bool
        ``edge_mask[i, j]`` = target i has an edge to target j.

    Raises
    ------
    ValueError
        If a target lies outside the grid or in a blocked cell, or k < 1.

    Examples
    --------
    >>> import numpy as np
    >>> from windward.geometry import Grid
    >>> g = Grid((0, 0), (8, 4), 0.5)
    >>> nav = NavigationGraph(g, np.ones(g.shape, bool), [[0.2, 0.2], [3.8, 0.2], [2, 1.8]], 1, 0)
    >>> A = nav.adjacency(np.zeros(g.shape), [[0.2, 1.8]], [1.0, 1.0, 1.0])
    >>> A.shape
    (4, 4)
    """

    def __init__(self, grid: Grid, free, targets, k: int, beta: float):
        self.grid = grid
        self.free = np.asarray(free)
        if self.free.shape != grid.shape or self.free.dtype != bool:
            raise ValueError(
                f"free must be a bool array of the grid's shape {grid.shape}, "
                f"got {self.free.dtype} {self.free.shape}"
            )
        t = np.asarray(targets, dtype=float)
        if t.ndim != 2 or t.shape[1] != 2 or len(t) < 1:
            raise ValueError(f"targets must be an (m >= 1, 2) array, got shape {t.shape}")
        if int(k) != k or k < 1:
            raise ValueError(f"k must be an integer >= 1, got {k}")
        if not (np.isfinite(beta) and beta >= 0):
            raise ValueError(f"beta must be finite and >= 0, got {beta}")
        self.m = len(t)
        self.k = int(k)
        self.beta = float(beta)
        self.target_cells = grid.cell_of(t)
        # The belief resolves a target only as its grid cell (trace(Sigma_D(v_i)), Sect. 2.2),
        # so the graph's targets (and the points vehicles fly to) are the centres of their
        # cells: with visit_radius_m <= cell/2 (checked by the scenario) a visit always
        # observes the cell whose uncertainty it is meant to reduce. A target on a cell
        # corner would otherwise be "visited" from a neighbouring cell and stay uncertain
        # for ever. Snapping here means figures and missions share one graph.
        self.targets = grid.center_of(self.target_cells)
        moved = np.hypot(*(self.targets - t).T) > 1e-9
        if moved.any():
            log.info("targets %s moved to their cell centres", np.flatnonzero(moved).tolist())
        t = self.targets
        blocked = ~self.free[self.target_cells[:, 0], self.target_cells[:, 1]]
        if np.any(blocked):
            raise ValueError(f"targets {np.flatnonzero(blocked).tolist()} lie in blocked cells")
        self._target_flat = grid.flat_index(self.target_cells)
        self._edges = grid_edges(self.free, grid.cell_size)
        self._tree = cKDTree(t)
        self._last_neighbors: tuple = (None, None)  # (positions key, vehicle_neighbors)
        kt = min(self.k, self.m - 1)
        if kt > 0:
            # query k + 1: the nearest target of a target is itself
            _, idx = self._tree.query(t, k=kt + 1)
            idx = np.asarray(idx).reshape(self.m, kt + 1)
            self.neighbors = np.array(
                [[j for j in row if j != i][:kt] for i, row in enumerate(idx)], dtype=np.intp
            ).reshape(self.m, kt)
        else:
            self.neighbors = np.zeros((self.m, 0), dtype=np.intp)
        self.edge_mask = np.zeros((self.m, self.m), dtype=bool)
        # the k-NN edges' rows and columns, in the order edge_costs lists them
        self._edge_rows = np.repeat(np.arange(self.m), self.neighbors.shape[1])
        self._edge_cols = self.neighbors.ravel()
        self.edge_mask[self._edge_rows, self._edge_cols] = True
        self._free_centres = grid.centers()[self.free]
        self._free_flat = np.flatnonzero(self.free.ravel())
        # the targets are the queries of the k-NN edges' searches
        self._cache = EdgeCostCache(self.free, grid.cell_size, self.beta,
                                    anchors=self._target_flat)

    @classmethod
    def from_scenario(cls, scenario) -> NavigationGraph:
        """The navigation graph of a scenario: its targets, k_nearest and beta,
        free cells = grid cells not blocked by the obstacles inflated by the vehicle radius."""
        from windward.geometry import occupancy_grid, world_grid

        grid = world_grid(scenario.world)
        free = ~occupancy_grid(grid, scenario.world.obstacles, scenario.vehicle.radius_m)
        targets = [t.position for t in scenario.targets]
        return cls(grid, free, targets, scenario.routing.k_nearest, scenario.routing.beta)

    # ------------------------------------------------------------------ structure

    def vehicle_neighbors(self, vehicle_positions) -> np.ndarray:
        """(n, min(k, m)) indices of the nearest targets of each vehicle (Euclidean)."""
        p = self._positions(vehicle_positions)
        key = (p.shape, p.tobytes())  # a routing event asks for the same positions again
        if self._last_neighbors[0] != key:
            kv = min(self.k, self.m)
            _, idx = self._tree.query(p, k=kv)
            self._last_neighbors = (key, np.asarray(idx, dtype=np.intp).reshape(len(p), kv))
        return self._last_neighbors[1].copy()

    def _positions(self, vehicle_positions) -> np.ndarray:
        p = np.asarray(vehicle_positions, dtype=float)
        if p.ndim != 2 or p.shape[1] != 2:
            raise ValueError(f"vehicle_positions must be an (n, 2) array, got shape {p.shape}")
        if not np.all(np.isfinite(p)):
            raise ValueError("vehicle_positions hold NaN or infinite values")
        return p

    def vehicle_cells(self, vehicle_positions) -> np.ndarray:
        """Flat cell index of each vehicle; a vehicle in a blocked cell (pushed into an
        obstacle's inflation margin) is placed in the nearest free cell."""
        p = self._positions(vehicle_positions)
        flat = self.grid.flat_index(self.grid.cell_of(p))
        blocked = ~self.free.ravel()[flat]
        if np.any(blocked):
            if len(self._free_flat) == 0:
                raise ValueError("the grid has no free cell")
            d = np.linalg.norm(self._free_centres[None] - p[blocked][:, None], axis=-1)
            flat = flat.copy()
            flat[blocked] = self._free_flat[np.argmin(d, axis=1)]
            log.debug("vehicles %s in blocked cells moved to the nearest free cell",
                      np.flatnonzero(blocked).tolist())
        return flat

    # ------------------------------------------------------------------ weights

    def _checked_map(self, cost_map) -> np.ndarray:
        mp, _ = check_maps(cost_map, self.free, self.grid.cell_size, self.beta)
        if mp.shape != self.grid.shape:
            raise ValueError(f"cost_map shape {mp.shape} must equal the grid's {self.grid.shape}")
        return mp

    def vertex_costs(self, cost_map, vehicle_positions) -> np.ndarray:
        """Traversal cost from every vertex to every target, (m + n, m).

        Row i < m is target i, row m + v is vehicle v. One multi-source Dijkstra
        from the m target cells over the whole grid (symmetric step cost). ``inf`` =
        unreachable. The routing events need only the edges' entries: :meth:`edge_costs`
        gives those, the same bits, searching far less.
        """
        mp = self._checked_map(cost_map)
        veh = self.vehicle_cells(vehicle_positions) if len(vehicle_positions) else np.zeros(0, int)
        graph = weighted_graph(mp.ravel(), self._edges, self.beta, mp.size)
        # always search from the target cells (so every caller sees the same round-off);
        # the step cost is symmetric: cost(cell -> target j) = dist_j(cell)
        src = np.concatenate([self._target_flat, veh])
        return shortest_costs(graph, self._target_flat, src, from_smaller=False).T

    def edge_costs(self, cost_map, vehicle_positions, extra_edges=(),
                   direct_edges=()) -> np.ndarray:
        """:meth:`vertex_costs` on the entries the adjacency reads, NaN elsewhere, (m + n, m).

        The entries: target i -> its k nearest targets, vehicle v -> its k nearest targets
        (:meth:`vehicle_neighbors`) and the ``extra_edges`` (i, j) (vertex i -> target j).
        Each is the cost from target j's cell by a search that stops once its entries are
        settled, redone only where the cost map changed since the last call
        (:class:`~windward.routing.incremental.EdgeCostCache`): the very bits of
        :meth:`vertex_costs`. The ``direct_edges`` (i, j) are searched the other way, from
        vertex i's cell (one field for a vertex with many: few starts to every goal); the
        same costs up to float rounding (the step cost is symmetric, the sums run in the
        other order). A pair in both lists gets the ``direct_edges`` value. The routing
        fallback adds its edges by :meth:`added_edge_costs`.
        """
        p = self._positions(vehicle_positions) if len(vehicle_positions) else np.zeros((0, 2))
        n, m = len(p), self.m
        rows, cols = [self._edge_rows], [self._edge_cols]
        if n:
            vn = self.vehicle_neighbors(p)
            rows.append(np.repeat(np.arange(m, m + n), vn.shape[1]))
            cols.append(vn.ravel())
        extra = self._edge_array(extra_edges, m + n)
        direct = self._edge_array(direct_edges, m + n)
        rows.append(extra[:, 0])
        cols.append(extra[:, 1])
        r, c = np.concatenate(rows), np.concatenate(cols)
        found = self._searched_costs(cost_map, p, r, c, direct, keep=False)
        costs = np.full((m + n, m), np.nan)
        costs[r, c] = found[: len(r)]
        costs[direct[:, 0], direct[:, 1]] = found[len(r):]
        return costs

    def added_edge_costs(self, cost_map, vehicle_positions, extra_edges=(),
                         direct_edges=()) -> np.ndarray:
        """The costs of further edges besides the k-NN ones, for a caller that holds
        :meth:`edge_costs` on the same cost map and positions (the routing fallback).

        Parameters
        ----------
        cost_map : (ny, nz) array_like
            The cost map, as for :meth:`edge_costs`.
        vehicle_positions : (n, 2) array_like
            Vehicle positions (m), as for :meth:`edge_costs`.
        extra_edges, direct_edges : (P, 2) array_like of int
            Edges i -> j (vertex indices, j < m), searched as :meth:`edge_costs` searches
            its ``extra_edges`` and ``direct_edges``; no pair in both lists.

        Returns
        -------
        (P_extra + P_direct,) ndarray
            The entries :meth:`edge_costs` gives for them, ``extra_edges`` first, each list
            in its order (inf: unreachable): the same bits. Only a speed-up depends on the
            previous call: the pairs it searched stay stored (:class:`EdgeCostCache`
            ``keep``), so none is searched again.
        """
        p = self._positions(vehicle_positions) if len(vehicle_positions) else np.zeros((0, 2))
        extra = self._edge_array(extra_edges, self.m + len(p))
        direct = self._edge_array(direct_edges, self.m + len(p))
        return self._searched_costs(cost_map, p, extra[:, 0], extra[:, 1], direct, keep=True)

    def _searched_costs(self, cost_map, positions, rows, cols, direct, *,
                        keep) -> np.ndarray:
        """Costs of the edges ``rows[k] -> cols[k]``, searched from target ``cols[k]``'s
        cell, then of the ``direct`` edges, from their vertex's cell (the cache's ``keep``
        passed on)."""
        mp = self._checked_map(cost_map)
        veh = self.vehicle_cells(positions) if len(positions) else np.zeros(0, np.intp)
        cells = np.concatenate([self._target_flat, veh])
        src = np.concatenate([self._target_flat[cols], cells[direct[:, 0]]])
        dst = np.concatenate([cells[rows], self._target_flat[direct[:, 1]]])
        return self._cache.costs(mp.ravel(), src, dst, keep=keep)

    def _edge_array(self, edges, n_vertices: int) -> np.ndarray:
        """(P, 2) int array of edges (vertex i -> target j), checked."""
        e = np.asarray(edges, dtype=np.intp).reshape(-1, 2)
        if len(e) and (np.any(e < 0) or np.any(e[:, 0] >= n_vertices)
                       or np.any(e[:, 1] >= self.m)):
            raise ValueError("extra edges must go from a vertex to a target")
        return e

    def target_adjacency(self, cost_map) -> np.ndarray:
        """Target-only edge weights (m, m): traversal cost on the k-NN edges, inf elsewhere
        (including the diagonal). The cheap input of the edge cost error (Fig. 8,
        :func:`windward.sim.metrics.edge_cost_error`)."""
        costs = self.edge_costs(cost_map, np.zeros((0, 2)))
        return np.where(self.edge_mask, costs[: self.m], np.inf)

    def adjacency_from_costs(
        self, costs, vehicle_positions, vertex_weights, extra_edges=()
    ) -> np.ndarray:
        """Adjacency A (m + n, m + n) from :meth:`vertex_costs` output.

        Parameters
        ----------
        costs : (m + n, m)
            Output of :meth:`edge_costs` (or :meth:`vertex_costs`) for the same vehicle
            positions (and extra edges).
        vehicle_positions : (n, 2)
            Vehicle positions (m), for their k nearest targets.
        vertex_weights : (m,)
            delta_i, the diagonal of A for the targets (Sect. 3.1, eq. 5).
        extra_edges : (P, 2) array_like of int
            Further edges i -> j (vertex indices, j < m) weighted by ``costs[i, j]``, such
            as direct start -> goal edges when the k-NN graph has no vertex-disjoint route
            system (the routing fallback writes those into its k-NN adjacency itself, the
            same entries: ``tests/test_routing_strategies.py``).

        Returns
        -------
        (m + n, m + n) ndarray
            A[i, j] = edge weight, inf = no edge; A[i, i] = vertex_weights[i] for
            targets, 0 for vehicles (unused by the router). No edge enters a vehicle.
        """
        p = self._positions(vehicle_positions)
        n, m = len(p), self.m
        c = np.asarray(costs, dtype=float)
        if c.shape != (m + n, m):
            raise ValueError(f"costs must have shape {(m + n, m)}, got {c.shape}")
        w = np.asarray(vertex_weights, dtype=float)
        if w.shape != (m,):
            raise ValueError(f"vertex_weights must have shape ({m},), got {w.shape}")
        if not np.all(np.isfinite(w)) or np.any(w < 0):
            raise ValueError("vertex_weights must be finite and >= 0")
        A = np.full((m + n, m + n), np.inf)
        A[self._edge_rows, self._edge_cols] = c[self._edge_rows, self._edge_cols]
        if n:
            vn = self.vehicle_neighbors(p)
            rows = np.repeat(np.arange(m, m + n), vn.shape[1])
            A[rows, vn.ravel()] = c[rows, vn.ravel()]
        extra = np.asarray(extra_edges, dtype=np.intp).reshape(-1, 2)
        i, j = extra[:, 0], extra[:, 1]
        bad = ~((0 <= j) & (j < m) & (0 <= i) & (i < m + n) & (i != j))
        if bad.any():
            i0, j0 = extra[np.argmax(bad)]
            raise ValueError(f"extra edge ({i0}, {j0}) must go from a vertex to another target")
        A[i, j] = c[i, j]
        A[np.arange(m), np.arange(m)] = w
        A[np.arange(m, m + n), np.arange(m, m + n)] = 0.0
        return A

    def adjacency(self, cost_map, vehicle_positions, vertex_weights) -> np.ndarray:
        """Adjacency matrix A (m + n, m + n) on the given cost map (Sect. 3.1).

        Parameters
        ----------
        cost_map : (ny, nz), N
            The (belief) cost map.
        vehicle_positions : (n, 2), m
            Current vehicle positions: start vertices m..m+n-1.
        vertex_weights : (m,)
            delta_i per target, the diagonal A[i, i] (e.g. delta * lambda_i, Sect. 3.3).

        Returns
        -------
        (m + n, m + n) ndarray
            inf = no edge (see :meth:`adjacency_from_costs`).
        """
        costs = self.edge_costs(cost_map, vehicle_positions)
        return self.adjacency_from_costs(costs, vehicle_positions, vertex_weights)
