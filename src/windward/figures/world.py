"""Figures of the world level: the disturbance field, cost maps, obstacles, targets.

The paper's Fig. 6(a)(b) for a scenario (:func:`scenario_figure`) and the
``draw_*`` building blocks every other figure draws with: the force field as a
quiver over its magnitude, a cost map (|mean force| per cell, N), obstacles
(with their inflation by the vehicle radius) and targets with their indices.
``draw_*`` functions draw into a given matplotlib Axes; ``*_figure`` functions
return a new Figure (:mod:`windward.figures.base`), which
:func:`windward.figures.save` writes.
"""

from __future__ import annotations

import numpy as np
from matplotlib.patches import Rectangle

from windward.figures.base import subplots
from windward.geometry import Grid

__all__ = ["draw_obstacles", "draw_field", "draw_cost_map", "draw_targets", "axes_labels",
           "scenario_figure", "marker_area", "LABELLED_TARGETS"]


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
    im = ax.imshow(mag.T, origin="lower", extent=grid.extent, cmap="viridis", aspect="equal")
    c = grid.centers()[::every, ::every]
    f = force[::every, ::every]
    ax.quiver(c[..., 0], c[..., 1], f[..., 0], f[..., 1], color="w", scale_units="xy",
              angles="xy", scale=max(float(mag.max()), 1e-9) / (grid.cell_size * every * 1.6),
              width=0.003)
    if title:
        ax.set_title(title)
    axes_labels(ax)
    return im


def draw_cost_map(ax, grid: Grid, cost: np.ndarray, title: str | None = None, vmax=None):
    """Cost map (ny, nz) as an image (the paper's Fig. 6(b))."""
    im = ax.imshow(cost.T, origin="lower", extent=grid.extent, cmap="magma", aspect="equal",
                   vmin=0.0, vmax=vmax)
    if title:
        ax.set_title(title)
    axes_labels(ax)
    return im


LABELLED_TARGETS = 40  # beyond this many targets, indices are not drawn (unreadable)


def marker_area(count: int, base: float, readable: int = LABELLED_TARGETS) -> float:
    """Scatter marker area (pt^2): ``base`` up to ``readable`` markers, then shrinking with
    sqrt(count) so that markers do not merge (20 vehicles / 200 targets stay apart)."""
    return base if count <= readable else max(base / 6, base * np.sqrt(readable / count))


def draw_targets(ax, targets, starts=None, labels: bool = True) -> None:
    """Targets as magenta squares with their indices (up to :data:`LABELLED_TARGETS`
    targets); starts as cyan triangles."""
    pts = np.array([t.position for t in targets])
    ax.scatter(pts[:, 0], pts[:, 1], marker="s", s=marker_area(len(pts), 36), c="m",
               edgecolors="k", linewidths=0.5 if len(pts) > LABELLED_TARGETS else 1.0,
               zorder=5, label="targets")
    if labels and len(pts) <= LABELLED_TARGETS:
        for i, (y, z) in enumerate(pts):
            ax.annotate(str(i), (y, z), textcoords="offset points", xytext=(4, 4), fontsize=8,
                        color="w", zorder=6)
    if starts is not None and len(starts):
        s = np.asarray(starts, dtype=float)
        ax.scatter(s[:, 0], s[:, 1], marker="^", s=marker_area(len(s), 50, 10), c="c",
                   edgecolors="k", zorder=5, label="starts")


def axes_labels(ax) -> None:
    """Label the axes in metres (y horizontal, z vertical)."""
    ax.set_xlabel("y (m)")
    ax.set_ylabel("z (m)")


def scenario_figure(scenario):
    """The paper's Fig. 6(a)(b) for a scenario: the true field (quiver over magnitude),
    the cost map of the truth, obstacles, targets and starts."""
    from windward.geometry import world_grid
    from windward.world import field_from_config

    grid = world_grid(scenario.world)
    force = field_from_config(scenario.field).on_grid(grid)
    y0, y1, z0, z1 = grid.extent
    wide = (y1 - y0) > 40  # a large floor: the panels stacked, each the full width
    fig, axes = subplots(2 if wide else 1, 1 if wide else 2,
                         figsize=(12, 11) if wide else (13, 3.8))
    every = max(1, int(round(max(grid.shape) / (50 if wide else 30))))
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
    if wide:  # outside the floor: inside it would hide targets
        axes[1].legend(loc="upper right", bbox_to_anchor=(1.0, -0.1), ncol=2, fontsize=8)
    else:
        axes[1].legend(loc="upper right", fontsize=7, framealpha=0.7)
    fig.suptitle(f"scenario {scenario.name}: {scenario.description}", fontsize=10)
    return fig
