"""Figures: one function per figure of the paper, drawing into matplotlib Axes.

Plots read scenarios and results; they never drive the simulation. Every
``*_figure`` function returns a :class:`matplotlib.figure.Figure`; ``save``
writes it as PNG and closes it.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from windward.world import Grid  # noqa: E402

__all__ = [
    "draw_obstacles",
    "draw_field",
    "draw_cost_map",
    "draw_targets",
    "scenario_figure",
    "save",
]


def save(fig, path: str | Path, dpi: int = 120) -> Path:
    """Write ``fig`` as PNG to ``path`` (parents created) and close it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return path


def _extent(grid: Grid):
    y0, y1, z0, z1 = grid.extent
    return (y0, y1, z0, z1)


def draw_obstacles(ax, obstacles, radius_m: float = 0.0) -> None:
    """Obstacles as grey rectangles (inflation by the vehicle radius dashed)."""
    for ob in obstacles:
        ax.add_patch(
            Rectangle(
                (ob.y_min, ob.z_min), ob.y_max - ob.y_min, ob.z_max - ob.z_min,
                facecolor="0.35", edgecolor="k", zorder=3,
            )
        )
        if radius_m > 0:
            ax.add_patch(
                Rectangle(
                    (ob.y_min - radius_m, ob.z_min - radius_m),
                    ob.y_max - ob.y_min + 2 * radius_m, ob.z_max - ob.z_min + 2 * radius_m,
                    fill=False, edgecolor="0.35", linestyle="--", linewidth=0.8, zorder=3,
                )
            )


def draw_field(ax, grid: Grid, force: np.ndarray, every: int = 1, title: str | None = None):
    """Quiver of a force field (ny, nz, 2) over its magnitude (the paper's Fig. 6(a))."""
    mag = np.linalg.norm(force, axis=-1)
    im = ax.imshow(mag.T, origin="lower", extent=_extent(grid), cmap="viridis", aspect="equal")
    c = grid.centers()[::every, ::every]
    f = force[::every, ::every]
    ax.quiver(c[..., 0], c[..., 1], f[..., 0], f[..., 1], color="w", scale_units="xy",
              angles="xy", scale=max(float(mag.max()), 1e-9) / (grid.cell_size * every * 1.6),
              width=0.003)
    if title:
        ax.set_title(title)
    _axes_labels(ax)
    return im


def draw_cost_map(ax, grid: Grid, cost: np.ndarray, title: str | None = None, vmax=None):
    """Cost map (ny, nz) as an image (the paper's Fig. 6(b))."""
    im = ax.imshow(cost.T, origin="lower", extent=_extent(grid), cmap="magma", aspect="equal",
                   vmin=0.0, vmax=vmax)
    if title:
        ax.set_title(title)
    _axes_labels(ax)
    return im


def draw_targets(ax, targets, starts=None, labels: bool = True) -> None:
    """Targets as magenta squares with their indices; starts as cyan triangles."""
    pts = np.array([t.position for t in targets])
    ax.scatter(pts[:, 0], pts[:, 1], marker="s", s=36, c="m", edgecolors="k", zorder=5,
               label="targets")
    if labels:
        for i, (y, z) in enumerate(pts):
            ax.annotate(str(i), (y, z), textcoords="offset points", xytext=(4, 4), fontsize=8,
                        color="w", zorder=6)
    if starts is not None and len(starts):
        s = np.asarray(starts, dtype=float)
        ax.scatter(s[:, 0], s[:, 1], marker="^", s=50, c="c", edgecolors="k", zorder=5,
                   label="starts")


def _axes_labels(ax) -> None:
    ax.set_xlabel("y (m)")
    ax.set_ylabel("z (m)")


def scenario_figure(scenario):
    """The paper's Fig. 6(a)(b) for a scenario: the true field (quiver over magnitude),
    the cost map of the truth, obstacles, targets and starts."""
    from windward.world import field_from_config, world_grid

    grid = world_grid(scenario.world)
    force = field_from_config(scenario.field).on_grid(grid)
    fig, axes = plt.subplots(1, 2, figsize=(13, 3.8), constrained_layout=True)
    every = max(1, int(round(max(grid.shape) / 30)))
    im0 = draw_field(axes[0], grid, force, every=every, title="(a) true disturbance force")
    fig.colorbar(im0, ax=axes[0], label="|D| (N)", shrink=0.85)
    im1 = draw_cost_map(axes[1], grid, np.linalg.norm(force, axis=-1),
                        title="(b) cost map of the truth")
    fig.colorbar(im1, ax=axes[1], label="cost (N)", shrink=0.85)
    for ax in axes:
        draw_obstacles(ax, scenario.world.obstacles, scenario.vehicle.radius_m)
        draw_targets(ax, scenario.targets, scenario.team.starts)
        y0, y1, z0, z1 = grid.extent
        ax.set_xlim(y0, y1)
        ax.set_ylim(z0, z1)
    axes[1].legend(loc="upper right", fontsize=7, framealpha=0.7)
    fig.suptitle(f"scenario {scenario.name}: {scenario.description}", fontsize=10)
    return fig


# --------------------------------------------------------------------------- mission figures


def _vehicle_colors(n: int):
    cmap = plt.get_cmap("tab10")
    return [cmap(i % 10) for i in range(n)]


def edge_cost_error_figure(result):
    """The paper's Fig. 8: mean edge cost error at each run of the routing algorithm."""
    err = [e.edge_cost_error for e in result.events]
    fig, ax = plt.subplots(figsize=(6, 3.2), constrained_layout=True)
    ax.plot(np.arange(1, len(err) + 1), err, "o-", ms=3)
    ax.set_xlabel("routing iteration")
    ax.set_ylabel("mean edge cost error")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.set_title(f"Fig. 8: edge cost error ({result.strategy}, seed {result.seed})")
    return fig


def uncertainty_figure(result):
    """The paper's Fig. 9 for one run: trace(Sigma_D) at each target over time, and the mean."""
    ts = result.timeseries
    t, unc = ts["t"], ts["target_uncertainty"]
    names = [tg.name or str(j) for j, tg in enumerate(result.scenario.targets)]
    fig, ax = plt.subplots(figsize=(7, 3.6), constrained_layout=True)
    cmap = plt.get_cmap("tab20")
    for j in range(unc.shape[1]):
        ax.plot(t, unc[:, j], lw=0.8, color=cmap(j % 20), label=f"{j} {names[j]}")
    ax.plot(t, unc.mean(axis=1), "k", lw=2, label="mean")
    ax.set_xlabel("time (s)")
    ax.set_ylabel(r"trace($\Sigma_D$) at target (N$^2$)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=6, ncol=2, loc="upper right")
    ax.set_title(f"Fig. 9: uncertainty per target ({result.strategy}, seed {result.seed})")
    return fig


def separation_figure(result):
    """The paper's Fig. 10: distance between each pair of vehicles over time."""
    ts = result.timeseries
    n = ts["positions"].shape[1]
    fig, ax = plt.subplots(figsize=(7, 3.2), constrained_layout=True)
    ii, jj = np.triu_indices(n, k=1)
    for k, (a, b) in enumerate(zip(ii, jj, strict=True)):
        ax.plot(ts["t"], ts["pair_distance"][:, k], lw=1, label=f"vehicles {a}-{b}")
    r = result.scenario.vehicle.radius_m
    ax.axhline(2 * r, color="r", ls="--", lw=1, label="2 radii (contact)")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("distance (m)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    ax.set_title(f"Fig. 10: vehicle separation ({result.strategy}, seed {result.seed})")
    return fig


def _draw_paths(ax, paths: np.ndarray, upto: int | None = None, lw: float = 1.0) -> None:
    colors = _vehicle_colors(paths.shape[1])
    p = paths[: upto if upto is not None else len(paths)]
    for i in range(p.shape[1]):
        ax.plot(p[:, i, 0], p[:, i, 1], color=colors[i], lw=lw, alpha=0.9)
        ax.plot(p[-1, i, 0], p[-1, i, 1], "o", color=colors[i], mec="k", ms=6, zorder=7)


def _draw_goals(ax, scenario, goals) -> None:
    pts = np.array([scenario.targets[g].position for g in goals if g >= 0])
    if len(pts):
        ax.scatter(pts[:, 0], pts[:, 1], s=160, facecolors="none", edgecolors="c", lw=2,
                   zorder=6)


def replay_gif(result, path, max_frames: int = 80, fps: int = 8) -> Path:
    """An animation of the mission: vehicles with 10 s trails over the truth cost map,
    targets coloured by their current uncertainty trace(Sigma_D), current goals circled."""
    from matplotlib.animation import FuncAnimation, PillowWriter

    ts = result.timeseries
    t, pos, unc, goals = ts["t"], ts["positions"], ts["target_uncertainty"], ts["goals"]
    scenario = result.scenario
    grid = result.grid
    frames = np.unique(np.linspace(0, len(t) - 1, min(max_frames, len(t))).astype(int))
    trail = max(1, int(round(10.0 / max(scenario.mission.record_period_s, 1e-9))))
    fig, ax = plt.subplots(figsize=(7, 3.9), constrained_layout=True)
    draw_cost_map(ax, grid, result.truth_cost_map)
    draw_obstacles(ax, scenario.world.obstacles)
    tp = np.array([tg.position for tg in scenario.targets])
    vmax = float(np.percentile(unc, 99)) or 1.0
    sc = ax.scatter(tp[:, 0], tp[:, 1], c=unc[0], cmap="cool", vmin=0, vmax=vmax, marker="s",
                    s=50, edgecolors="k", zorder=5)
    fig.colorbar(sc, ax=ax, label=r"trace($\Sigma_D$) (N$^2$)", shrink=0.8)
    colors = _vehicle_colors(pos.shape[1])
    lines = [ax.plot([], [], color=c, lw=1.5)[0] for c in colors]
    dots = [ax.plot([], [], "o", color=c, mec="k", ms=7, zorder=7)[0] for c in colors]
    rings = ax.scatter([], [], s=180, facecolors="none", edgecolors="c", lw=2, zorder=6)
    title = ax.set_title("")
    y0, y1, z0, z1 = grid.extent
    ax.set_xlim(y0, y1)
    ax.set_ylim(z0, z1)

    def draw(k):
        lo = max(0, k - trail)
        for i in range(pos.shape[1]):
            lines[i].set_data(pos[lo : k + 1, i, 0], pos[lo : k + 1, i, 1])
            dots[i].set_data([pos[k, i, 0]], [pos[k, i, 1]])
        sc.set_array(unc[k])
        g = [int(v) for v in goals[k] if v >= 0]
        rings.set_offsets(tp[g] if g else np.empty((0, 2)))
        title.set_text(f"{scenario.name} / {result.strategy}: t = {t[k]:5.1f} s, "
                       f"mean uncertainty {unc[k].mean():.2f}")
        return [*lines, *dots, sc, rings, title]

    anim = FuncAnimation(fig, draw, frames=frames, blit=False)
    path = Path(path)
    anim.save(path, writer=PillowWriter(fps=fps), dpi=70)
    plt.close(fig)
    return path


def draw_graph(ax, points: np.ndarray, A: np.ndarray, color="w", lw: float = 0.8) -> None:
    """Directed edges of the navigation graph (finite off-diagonal entries of A (m, m))
    between the (m, 2) vertex positions; a pair joined both ways is drawn once, solid,
    a one-way edge dashed (Fig. 6(c))."""
    m = len(points)
    finite = np.isfinite(A[:m, :m]) & ~np.eye(m, dtype=bool)
    for i, j in zip(*np.nonzero(finite), strict=True):
        both = finite[j, i]
        if both and j < i:
            continue
        ax.plot(*zip(points[i], points[j], strict=True), color=color, lw=lw, alpha=0.8,
                ls="-" if both else "--", zorder=4)


def draw_adjacency(ax, A: np.ndarray, title: str | None = None, vmax=None):
    """Adjacency matrix as an image, black where there is no edge (Fig. 6(d))."""
    from windward.routing.figures import draw_adjacency as draw

    return draw(ax, A, title=title or "", vmax=vmax, diagonal=False)


def environment_figure(scenario, grid: Grid, truth_cost_map: np.ndarray, A_truth: np.ndarray):
    """The paper's Fig. 6: (a) true field, (b) its cost map, (c) the navigation graph,
    (d) the adjacency matrix with the true edge costs."""
    from windward.world import field_from_config

    force = field_from_config(scenario.field).on_grid(grid)
    fig, axes = plt.subplots(2, 2, figsize=(12, 6.6), constrained_layout=True,
                             gridspec_kw={"width_ratios": [1.6, 1]})
    every = max(1, int(round(max(grid.shape) / 30)))
    im = draw_field(axes[0, 0], grid, force, every=every, title="(a) true disturbance force")
    fig.colorbar(im, ax=axes[0, 0], label="|D| (N)", shrink=0.8)
    im = draw_cost_map(axes[1, 0], grid, truth_cost_map, title="(b, c) cost map of the truth "
                       "and navigation graph")
    fig.colorbar(im, ax=axes[1, 0], label="cost (N)", shrink=0.8)
    pts = np.array([t.position for t in scenario.targets])
    draw_graph(axes[1, 0], pts, A_truth)
    for ax in (axes[0, 0], axes[1, 0]):
        draw_obstacles(ax, scenario.world.obstacles, scenario.vehicle.radius_m)
        draw_targets(ax, scenario.targets, scenario.team.starts)
        y0, y1, z0, z1 = grid.extent
        ax.set_xlim(y0, y1)
        ax.set_ylim(z0, z1)
    im = draw_adjacency(axes[1, 1], A_truth, title="(d) adjacency, true edge costs")
    fig.colorbar(im, ax=axes[1, 1], label="edge cost", shrink=0.8)
    axes[0, 1].axis("off")
    axes[0, 1].text(0.0, 0.9, f"scenario {scenario.name}\n{scenario.description}\n\n"
                    f"{scenario.n_vehicles} vehicles, {len(scenario.targets)} targets, "
                    f"k = {scenario.routing.k_nearest}\nbeta = {scenario.routing.beta:g}, "
                    f"delta = {scenario.routing.delta:g}", va="top", fontsize=9,
                    transform=axes[0, 1].transAxes)
    return fig


def snapshots_figure(result):
    """The paper's Fig. 7: executed trajectories, current goals and routes over the belief's
    cost map (top) and the adjacency on the belief (bottom), at the start, middle and end."""
    snaps = result.snapshots
    scenario, grid = result.scenario, result.grid
    fig, axes = plt.subplots(2, len(snaps), figsize=(5.2 * len(snaps), 6.4),
                             constrained_layout=True, squeeze=False,
                             gridspec_kw={"height_ratios": [1, 1.1]})
    vmax = float(max(result.truth_cost_map.max(), max(s.cost_map.max() for s in snaps)))
    finite = np.concatenate([s.target_edges[np.isfinite(s.target_edges)] for s in snaps])
    amax = float(finite.max()) if finite.size else None
    pts = np.array([t.position for t in scenario.targets])
    path_t = np.arange(len(result.paths)) * result.path_period_s
    colors = _vehicle_colors(scenario.n_vehicles)
    for k, snap in enumerate(snaps):
        ax = axes[0, k]
        draw_cost_map(ax, grid, snap.cost_map, vmax=vmax, title=f"t = {snap.t:.0f} s")
        draw_obstacles(ax, scenario.world.obstacles)
        draw_targets(ax, scenario.targets, labels=False)
        upto = int(np.searchsorted(path_t, snap.t, side="right"))
        _draw_paths(ax, result.paths, upto=max(upto, 1))
        _draw_goals(ax, scenario, snap.goals)
        for i, route in enumerate(snap.routes):
            seq = np.vstack([snap.positions[i][None], pts[route]]) if route else None
            if seq is not None:
                ax.plot(seq[:, 0], seq[:, 1], ls=":", color=colors[i], lw=1.5)
        y0, y1, z0, z1 = grid.extent
        ax.set_xlim(y0, y1)
        ax.set_ylim(z0, z1)
        im = draw_adjacency(axes[1, k], snap.target_edges, vmax=amax)
    fig.colorbar(im, ax=axes[1, :].tolist(), label="edge cost on the belief", shrink=0.8)
    fig.suptitle(f"Fig. 7: {scenario.name} / {result.strategy}, seed {result.seed} "
                 "(cyan rings: current goals; dotted: routes)", fontsize=10)
    return fig


def environment_figure_for(scenario):
    """Fig. 6 for a scenario without a mission: truth, cost map, graph, true adjacency."""
    from windward.routing import NavigationGraph
    from windward.world import field_from_config, world_grid

    grid = world_grid(scenario.world)
    cost = np.linalg.norm(field_from_config(scenario.field).on_grid(grid), axis=-1)
    graph = NavigationGraph.from_scenario(scenario)
    return environment_figure(scenario, grid, cost, graph.target_adjacency(cost))


def final_plan_figure(result, vehicle: int = 0):
    """The paper's Fig. 5 at the end of a mission for one vehicle: the belief's cost map,
    its route, global trajectory, CL-RRT tree, chosen branch and executed path."""
    from windward.planning.figures import draw_planning_step

    fig, ax = plt.subplots(figsize=(10, 5.2), constrained_layout=True)
    last = max(1, int(round(20.0 / result.path_period_s)))  # the last 20 s executed
    pts = np.array([t.position for t in result.scenario.targets])
    route = result.final_routes[vehicle] if result.final_routes else []
    start = result.paths[-1, vehicle]
    route_pts = np.vstack([start[None], pts[route]]) if route else None
    draw_planning_step(
        ax, result.grid, result.snapshots[-1].cost_map, result.scenario,
        result.global_trajectories[vehicle] if result.global_trajectories else None,
        result.final_plans[vehicle] if result.final_plans else None,
        executed=result.paths[-min(len(result.paths), last):, vehicle], route=route_pts,
    )
    ax.set_title(f"Fig. 5: vehicle {vehicle} at t = {result.snapshots[-1].t:.0f} s "
                 f"({result.scenario.name} / {result.strategy}); last 20 s executed")
    return fig


def mission_figures(result, directory) -> list[Path]:
    """Write the paper's Figs. 5-10 for one mission into ``directory``."""
    d = Path(directory)
    return [
        save(final_plan_figure(result), d / "fig5_planning_step.png"),
        save(environment_figure(result.scenario, result.grid, result.truth_cost_map,
                                result.truth_target_edges), d / "fig6_environment.png"),
        save(snapshots_figure(result), d / "fig7_snapshots.png"),
        save(edge_cost_error_figure(result), d / "fig8_edge_cost_error.png"),
        save(uncertainty_figure(result), d / "fig9_uncertainty.png"),
        save(separation_figure(result), d / "fig10_separation.png"),
    ]
