"""Figures of the routing level: the paper's Fig. 4 (routing demo) and Fig. 6.

Fig. 4 (:func:`routing_demo_figure`): routes from an adjacency matrix with
non-zero diagonal entries (vertex weights) on a grid-like graph. Fig. 6(c)(d)
(:func:`navigation_graph_figure`): the navigation graph over a cost map and its
adjacency matrix; :func:`environment_figure` sets them beside the true field
and its cost map (the full Fig. 6, as in a run directory). Functions named
``draw_*`` draw into given Axes; the ``*_figure`` functions also accept a path
(saved with :func:`windward.figures.save`) or Axes to draw into.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from windward.figures.base import colormap, save, subplots
from windward.figures.world import draw_cost_map, draw_field, draw_obstacles, draw_targets
from windward.geometry import Grid
from windward.routing import NavigationGraph, plan_routes

__all__ = [
    "lattice_graph",
    "draw_routes",
    "routing_demo_figure",
    "draw_navigation_graph",
    "draw_adjacency",
    "adjacency_image",
    "draw_edge_costs",
    "navigation_graph_figure",
    "draw_graph",
    "environment_figure",
    "environment_figure_for",
]


def lattice_graph(rows: int = 8, cols: int = 8, jitter: float = 0.12, seed: int = 0):
    """A grid-like graph: lattice vertices (slightly jittered), 4-neighbour edges both ways.

    Returns
    -------
    positions : (rows * cols, 2) ndarray
        Vertex v = r * cols + c sits near (c, r).
    A : (N, N) ndarray
        Euclidean edge lengths, inf = no edge, zero diagonal.
    """
    rng = np.random.default_rng(seed)
    rr, cc = np.meshgrid(np.arange(rows), np.arange(cols), indexing="ij")
    pos = np.stack([cc.ravel(), rr.ravel()], axis=1).astype(float)
    pos += rng.uniform(-jitter, jitter, pos.shape)
    N = rows * cols
    A = np.full((N, N), np.inf)
    for r in range(rows):
        for c in range(cols):
            v = r * cols + c
            for dr, dc in ((0, 1), (1, 0), (0, -1), (-1, 0)):
                if 0 <= r + dr < rows and 0 <= c + dc < cols:
                    u = (r + dr) * cols + c + dc
                    A[v, u] = np.linalg.norm(pos[v] - pos[u])
    np.fill_diagonal(A, 0.0)
    return pos, A


def draw_routes(ax, positions, A, routes, *, color="tab:red", lw=2.0, starts=(), goals=(),
                weighted=None, title=None):
    """Draw a graph's edges (light), its routes and start / goal markers into ``ax``."""
    ii, jj = np.nonzero(np.isfinite(A) & ~np.eye(len(A), dtype=bool))
    for i, j in zip(ii, jj, strict=True):
        if i < j or not np.isfinite(A[j, i]):
            ax.plot(*positions[[i, j]].T, color="0.85", lw=0.6, zorder=1)
    face = "white" if weighted is None else np.where(weighted, "0.35", "white")
    ax.scatter(*positions.T, s=14, c=face, edgecolors="0.4", linewidths=0.6, zorder=2)
    for r in routes:
        ax.plot(*positions[r].T, color=color, lw=lw, zorder=3, solid_capstyle="round")
    if len(starts):
        ax.scatter(*positions[list(starts)].T, s=50, marker="s", c="tab:green", zorder=4)
    if len(goals):
        ax.scatter(*positions[list(goals)].T, s=60, marker="*", c="tab:cyan",
                   edgecolors="k", linewidths=0.5, zorder=4)
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    if title:
        ax.set_title(title, fontsize=9)


def _demo_panels(axes, delta: float = 1.6, seed: int = 0) -> None:
    rows = cols = 8
    pos, A = lattice_graph(rows, cols, seed=seed)
    N = len(pos)
    s, g = [0], [N - 1]

    def with_diag(d):
        B = A.copy()
        np.fill_diagonal(B, d)
        return B

    everywhere = np.full(N, delta)
    bottom = np.where(np.arange(N) // cols < rows // 2, delta, 0.0)
    panels = [
        (everywhere, s, g, "(a) weighted diagonal (red) vs zero diagonal (blue)"),
        (bottom, s, g, "(b) only the bottom half weighted"),
        (np.zeros(N), None, None, "(c) five interference-free paths"),
        (everywhere, None, None, "(d) five paths, weighted diagonal"),
    ]
    five_s = [r * cols for r in (0, 2, 4, 5, 7)]
    five_g = [r * cols + cols - 1 for r in (0, 1, 3, 5, 7)]
    for ax, (diag, st, gl, title) in zip(axes, panels, strict=True):
        st = five_s if st is None else st
        gl = five_g if gl is None else gl
        plan = plan_routes(with_diag(diag), st, gl)
        base = plan_routes(A, st, gl)
        draw_routes(ax, pos, A, [], weighted=diag > 0)
        for r in base.routes if len(st) == 1 else []:
            ax.plot(*pos[r].T, color="tab:blue", lw=4, alpha=0.6, zorder=3)
        draw_routes(ax, pos, np.full_like(A, np.inf), plan.routes, starts=st, goals=gl,
                    weighted=diag > 0, title=title)
        ax.text(0.0, -0.07, f"cost {plan.cost:.1f}, bound {plan.lower_bound:.1f}, "
                f"{N - 2 * len(st) - len(plan.unvisited)} interior visited",
                transform=ax.transAxes, fontsize=7, va="top")


def routing_demo_figure(path_or_axes, *, delta: float = 1.6, seed: int = 0):
    """The paper's Fig. 4: routes from an adjacency matrix with non-zero diagonal entries.

    On a grid-like graph (8 x 8 lattice, Euclidean edge weights): (a) one path
    with every vertex weight delta_i = ``delta`` (red) beside the zero-diagonal
    shortest path (blue); (b) only the bottom half weighted; (c) five
    interference-free paths from five starts (zero diagonal); (d) the same five
    with the weighted diagonal, covering more vertices. Filled vertices carry a
    non-zero weight.

    Parameters
    ----------
    path_or_axes : str or Path, or a sequence of 4 Axes
        Where to save the PNG, or the four Axes to draw into.
    delta : float
        The vertex weight of the weighted panels (edge lengths are about 1).
    seed : int
        Seed of the lattice jitter.

    Returns
    -------
    Path or None
        The saved file when a path was given.
    """
    if isinstance(path_or_axes, (str, Path)):
        fig, axes = subplots(1, 4, figsize=(14, 4.2), constrained=False)
        _demo_panels(axes.ravel(), delta, seed)
        fig.tight_layout()
        return save(fig, path_or_axes, dpi=120, tight=False)
    _demo_panels(list(path_or_axes), delta, seed)
    return None


def draw_navigation_graph(ax, graph: NavigationGraph, cost_map, A=None, *, vehicle_positions=None,
                          routes=None, names=None, title="navigation graph over the cost map"):
    """Fig. 6(c): the cost map, obstacles, targets and the k-NN edges (arrows) in ``ax``.

    Parameters
    ----------
    graph : NavigationGraph
    cost_map : (ny, nz), N
    A : (m [+ n], m [+ n]), optional
        Adjacency whose finite entries are drawn as edges; default: the target edges.
    vehicle_positions : (n, 2), optional
        Drawn as start vertices (their edges come from ``A`` when it includes them).
    routes : list of vertex lists, optional
        Drawn over the graph (vertex m + k = vehicle k).
    names : list of str, optional
        Target labels (default: indices).
    """
    y0, y1, z0, z1 = graph.grid.extent
    cm = np.asarray(cost_map, dtype=float)
    im = ax.imshow(cm.T, origin="lower", extent=(y0, y1, z0, z1), cmap="viridis")
    blocked = np.ma.masked_where(graph.free.T, np.ones_like(cm.T))
    ax.imshow(blocked, origin="lower", extent=(y0, y1, z0, z1), cmap="gray", vmin=0, vmax=2)
    pts = graph.targets
    if vehicle_positions is not None:
        pts = np.concatenate([pts, np.asarray(vehicle_positions, float)])
    if A is None:
        A = np.where(graph.edge_mask, 1.0, np.inf)
    ii, jj = np.nonzero(np.isfinite(A) & ~np.eye(len(A), dtype=bool))
    for i, j in zip(ii, jj, strict=True):
        ax.annotate("", xy=pts[j], xytext=pts[i],
                    arrowprops=dict(arrowstyle="-|>", color="w", lw=0.8, alpha=0.8,
                                    shrinkA=4, shrinkB=4))
    for r in routes or []:
        ax.plot(*pts[r].T, color="tab:red", lw=2.2)
    ax.scatter(*graph.targets.T, s=40, c="tab:orange", edgecolors="k", zorder=5)
    for i, p in enumerate(graph.targets):
        label = names[i] if names is not None else str(i)
        ax.annotate(label, p, xytext=(4, 4), textcoords="offset points", color="w", fontsize=7)
    if vehicle_positions is not None:
        ax.scatter(*np.asarray(vehicle_positions, float).T, s=45, marker="s", c="tab:green",
                   edgecolors="k", zorder=5)
    ax.set_xlim(y0, y1)
    ax.set_ylim(z0, z1)
    ax.set_xlabel("y (m)")
    ax.set_ylabel("z (m)")
    ax.set_title(title, fontsize=9)
    return im


def adjacency_image(A, diagonal: bool = True) -> np.ma.MaskedArray:
    """The image :func:`draw_adjacency` shows of ``A``: missing edges (inf) masked and,
    with ``diagonal=False``, the diagonal too (vertex weights are not edges)."""
    a = np.asarray(A, dtype=float)
    if not diagonal:
        a = np.where(np.eye(len(a), dtype=bool), np.nan, a)
    return np.ma.masked_invalid(np.where(np.isfinite(a), a, np.nan))


def draw_adjacency(ax, A, *, title="adjacency matrix (black: no edge)", vmax=None,
                   diagonal: bool = True):
    """Fig. 6(d): the adjacency matrix as an image; missing edges (inf) in black.

    ``vmax`` fixes the colour scale (to compare matrices); ``diagonal=False`` blacks out
    the diagonal (vertex weights are not edges)."""
    a = adjacency_image(A, diagonal)
    cmap = colormap("viridis").with_extremes(bad="black")
    im = ax.imshow(a, cmap=cmap, interpolation="nearest", vmin=0, vmax=vmax)
    if len(a) <= 20:
        ax.set_xticks(range(len(a)))
        ax.set_yticks(range(len(a)))
        ax.tick_params(labelsize=6)
    ax.set_xlabel("to vertex j")
    ax.set_ylabel("from vertex i")
    ax.set_title(title, fontsize=9)
    return im


def draw_edge_costs(ax, A: np.ndarray, title: str | None = None, vmax=None):
    """Adjacency matrix as an image, black where there is no edge and on the diagonal
    (vertex weights are not edges) (Fig. 6(d), as in a run directory)."""
    return draw_adjacency(ax, A, title=title or "", vmax=vmax, diagonal=False)


def navigation_graph_figure(path_or_axes, scenario=None, *, graph=None, cost_map=None):
    """The paper's Fig. 6(c)(d): the navigation graph over a cost map and its adjacency matrix.

    Parameters
    ----------
    path_or_axes : str or Path, or a pair of Axes
        Where to save the PNG, or the (graph, matrix) Axes to draw into.
    scenario : Scenario, optional
        Supplies the graph and, by default, the cost map of the TRUE field
        (Fig. 6 uses perfect information).
    graph : NavigationGraph, optional
        Instead of the scenario's.
    cost_map : (ny, nz), optional
        Instead of the true cost map.

    Returns
    -------
    Path or None
        The saved file when a path was given.
    """
    names = None
    if graph is None:
        if scenario is None:
            raise ValueError("navigation_graph_figure needs a scenario or a graph")
        graph = NavigationGraph.from_scenario(scenario)
    if scenario is not None:
        names = [t.name or str(i) for i, t in enumerate(scenario.targets)]
    if cost_map is None:
        if scenario is None:
            raise ValueError("navigation_graph_figure needs a cost_map or a scenario")
        from windward.world import field_from_config

        cost_map = np.linalg.norm(field_from_config(scenario.field).on_grid(graph.grid), axis=-1)
    T = graph.target_adjacency(cost_map)
    if isinstance(path_or_axes, (str, Path)):
        fig, (ax1, ax2) = subplots(1, 2, figsize=(13, 4.5), constrained=False,
                                   gridspec_kw={"width_ratios": [1.7, 1]})
        im1 = draw_navigation_graph(ax1, graph, cost_map, names=names)
        fig.colorbar(im1, ax=ax1, label="cost map |mean force| (N)", shrink=0.8)
        im2 = draw_adjacency(ax2, T)
        fig.colorbar(im2, ax=ax2, label="edge cost", shrink=0.8)
        fig.tight_layout()
        return save(fig, path_or_axes, dpi=120, tight=False)
    ax1, ax2 = path_or_axes
    draw_navigation_graph(ax1, graph, cost_map, names=names)
    draw_adjacency(ax2, T)
    return None


def draw_graph(ax, points: np.ndarray, A: np.ndarray, color="w", lw: float = 0.8) -> None:
    """Directed edges of the navigation graph (finite off-diagonal entries of A (m, m))
    between the (m, 2) vertex positions; a pair joined both ways is drawn once, solid,
    a one-way edge dashed (Fig. 6(c)). Each kind is one line collection (a warehouse
    graph has about a thousand edges)."""
    from matplotlib.collections import LineCollection

    m = len(points)
    finite = np.isfinite(A[:m, :m]) & ~np.eye(m, dtype=bool)
    ii, jj = np.nonzero(finite)
    both = finite[jj, ii]
    keep = ~both | (jj > ii)
    pts = np.asarray(points, dtype=float)
    for two_way, style in ((True, "-"), (False, "--")):
        sel = keep & (both == two_way)
        if sel.any():
            segments = np.stack([pts[ii[sel]], pts[jj[sel]]], axis=1)
            ax.add_collection(LineCollection(segments, colors=color, linewidths=lw, alpha=0.8,
                                             linestyles=style, zorder=4), autolim=False)


def environment_figure(scenario, grid: Grid, truth_cost_map: np.ndarray, A_truth: np.ndarray):
    """The paper's Fig. 6: (a) true field, (b) its cost map, (c) the navigation graph,
    (d) the adjacency matrix with the true edge costs (on a floor wider than 40 m: the
    panels stacked full width and (d) a histogram of the edge costs: a matrix of more
    than 40 targets shows no structure at print size)."""
    from windward.world import field_from_config

    force = field_from_config(scenario.field).on_grid(grid)
    y0, y1, z0, z1 = grid.extent
    wide = (y1 - y0) > 40
    if wide:
        fig, axes = subplots(3, 2, figsize=(12, 15),
                             gridspec_kw={"height_ratios": [1, 1, 0.6], "width_ratios": [1, 1]})
        for ax in axes[0, :].tolist() + axes[1, :].tolist():
            ax.remove()
        gs = axes[2, 0].get_gridspec()
        field_ax, graph_ax = fig.add_subplot(gs[0, :]), fig.add_subplot(gs[1, :])
        matrix_ax, text_ax = axes[2, 0], axes[2, 1]
    else:
        fig, axes = subplots(2, 2, figsize=(12, 6.6), gridspec_kw={"width_ratios": [1.6, 1]})
        field_ax, graph_ax, matrix_ax, text_ax = axes[0, 0], axes[1, 0], axes[1, 1], axes[0, 1]
    every = max(1, int(round(max(grid.shape) / (50 if wide else 30))))
    im = draw_field(field_ax, grid, force, every=every, title="(a) true disturbance force")
    fig.colorbar(im, ax=field_ax, label="|D| (N)", shrink=0.8)
    im = draw_cost_map(graph_ax, grid, truth_cost_map, title="(b, c) cost map of the truth "
                       "and navigation graph")
    fig.colorbar(im, ax=graph_ax, label="cost (N)", shrink=0.8)
    pts = np.array([t.position for t in scenario.targets])
    draw_graph(graph_ax, pts, A_truth, lw=0.5 if wide else 0.8)
    for ax in (field_ax, graph_ax):
        draw_obstacles(ax, scenario.world.obstacles, scenario.vehicle.radius_m)
        draw_targets(ax, scenario.targets, scenario.team.starts)
        ax.set_xlim(y0, y1)
        ax.set_ylim(z0, z1)
    if wide:
        m = len(pts)
        finite = A_truth[:m, :m][np.isfinite(A_truth[:m, :m]) & ~np.eye(m, dtype=bool)]
        matrix_ax.hist(finite, bins=40, color="tab:blue")
        matrix_ax.set_xlabel("true edge cost")
        matrix_ax.set_ylabel("edges")
        matrix_ax.set_title(f"(d) true edge costs of the {finite.size} edges", fontsize=9)
    else:
        im = draw_edge_costs(matrix_ax, A_truth, title="(d) adjacency, true edge costs")
        fig.colorbar(im, ax=matrix_ax, label="edge cost", shrink=0.8)
    text_ax.axis("off")
    text_ax.text(0.0, 0.9, f"scenario {scenario.name}\n{scenario.description}\n\n"
                 f"{scenario.n_vehicles} vehicles, {len(scenario.targets)} targets, "
                 f"k = {scenario.routing.k_nearest}\nbeta = {scenario.routing.beta:g}, "
                 f"delta = {scenario.routing.delta:g}", va="top", fontsize=9, wrap=True,
                 transform=text_ax.transAxes)
    return fig


def environment_figure_for(scenario):
    """Fig. 6 for a scenario without a mission: truth, cost map, graph, true adjacency."""
    from windward.geometry import world_grid
    from windward.world import field_from_config

    grid = world_grid(scenario.world)
    cost = np.linalg.norm(field_from_config(scenario.field).on_grid(grid), axis=-1)
    graph = NavigationGraph.from_scenario(scenario)
    return environment_figure(scenario, grid, cost, graph.target_adjacency(cost))
