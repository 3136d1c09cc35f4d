"""Figures of the planning level: the paper's Fig. 5, one planning step.

:func:`draw_planning_step` draws the cost map, the route, the global
trajectory (A* + spline, Sect. 3.2), the CL-RRT tree, its chosen branch and
the executed path into given Axes. :func:`planning_step_figure` draws it for
one flight of :func:`windward.sim.mission.fly_route` (its output dict is
passed in: flying is the simulator's job, above the figures).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from windward.figures.base import subplots
from windward.geometry import Grid, world_grid
from windward.scenario import Scenario

if TYPE_CHECKING:
    from windward.planning import LocalPlan, Trajectory

__all__ = ["draw_planning_step", "planning_step_figure"]


def draw_planning_step(
    ax,
    grid: Grid,
    cost_map: np.ndarray,
    scenario: Scenario,
    global_trajectory: Trajectory | None,
    plan: LocalPlan | None,
    executed: np.ndarray | None = None,
    route: np.ndarray | None = None,
):
    """Draw Fig. 5 into ``ax``.

    Parameters
    ----------
    ax : matplotlib.axes.Axes
    grid : Grid
    cost_map : (ny, nz) ndarray, N
        Background (the belief's cost map).
    scenario : Scenario
        Obstacles and targets.
    global_trajectory : Trajectory or None
        Drawn red.
    plan : LocalPlan or None
        Its tree (orange) and chosen branch (blue).
    executed : (K, 2) ndarray, optional
        Executed path (magenta).
    route : (R, 2) ndarray, optional
        Route through the targets (dashed).

    Returns
    -------
    matplotlib.axes.Axes
    """
    from matplotlib.collections import LineCollection
    from matplotlib.patches import Rectangle

    y0, y1, z0, z1 = grid.extent
    im = ax.imshow(cost_map.T, origin="lower", extent=(y0, y1, z0, z1), cmap="Greys",
                   interpolation="nearest")
    ax.figure.colorbar(im, ax=ax, label="cost map |mean D| (N)", shrink=0.8)
    for ob in scenario.world.obstacles:
        ax.add_patch(Rectangle((ob.y_min, ob.z_min), ob.y_max - ob.y_min, ob.z_max - ob.z_min,
                               color="saddlebrown", alpha=0.8))
    targets = np.array([t.position for t in scenario.targets])
    ax.scatter(targets[:, 0], targets[:, 1], c="magenta", s=40, zorder=5, label="targets")
    if route is not None:
        ax.plot(route[:, 0], route[:, 1], "k--", lw=1, label="route")
    if global_trajectory is not None:
        t = np.linspace(0, global_trajectory.duration, 400)
        p = global_trajectory.position(t)
        ax.plot(p[:, 0], p[:, 1], "r-", lw=2, label="global trajectory")
        ax.scatter(*p[-1], c="lime", s=80, edgecolors="k", zorder=6, label="goal")
    if plan is not None:
        branches = [path[: k + 1, :2]
                    for path, k in zip(plan.tree_paths[1:], plan.tree_steps[1:], strict=True)]
        if branches:  # one collection: a tree has hundreds of branches
            ax.add_collection(LineCollection(branches, colors="orange", linewidths=0.6,
                                             alpha=0.8, label="CL-RRT tree"), autolim=False)
        px = plan.predicted_x
        ax.plot(px[:, 0], px[:, 1], "b-", lw=2.5, label="chosen branch")
        ax.plot(plan.reference.points[:, 0], plan.reference.points[:, 1], "b:", lw=1,
                label="its reference")
    if executed is not None and len(executed) > 1:
        ax.plot(executed[:, 0], executed[:, 1], "m-", lw=1.5, label="executed")
    ax.set_xlim(y0, y1)
    ax.set_ylim(z0, z1)
    ax.set_aspect("equal")
    ax.set_xlabel("y (m)")
    ax.set_ylabel("z (m)")
    ax.legend(loc="lower right", fontsize=7)
    return ax


def planning_step_figure(scenario: Scenario, flight: dict[str, Any], at_time_s: float = 8.0):
    """Fig. 5 for the plan committed at ``at_time_s`` of ``flight`` (the executed path up
    to then).

    Parameters
    ----------
    scenario : Scenario
        The scenario flown.
    flight : dict
        ``fly_route(scenario, seed=..., record=True)``: ``plans`` [(t, LocalPlan)],
        ``path`` (K, 2), ``belief``, ``global_trajectory``.
    at_time_s : float
        Time of the plan to draw (the nearest one).
    """
    s = scenario
    plans = flight["plans"]
    idx = int(np.argmin([abs(t - at_time_s) for t, _ in plans]))
    t_plan, plan = plans[idx]
    executed = flight["path"][: idx + 2]
    grid = world_grid(s.world)
    cost = flight["belief"].cost_map() if s.planning.disturbance_aware else np.zeros(grid.shape)
    fig, ax = subplots(figsize=(10, 5.5), constrained=False)
    route = np.array([s.team.starts[0], s.targets[0].position])
    draw_planning_step(ax, grid, cost, s, flight["global_trajectory"], plan,
                       executed=executed, route=route)
    ax.set_title(f"{s.name}: planning step at t = {t_plan:.1f} s "
                 f"(aware = {s.planning.disturbance_aware})")
    fig.tight_layout()
    return fig
