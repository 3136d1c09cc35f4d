"""Figures of one mission: the paper's Figs. 5-10 and the replay animation.

:func:`mission_figures` writes them all into a run directory's ``figures/``:
Fig. 5 (:func:`final_plan_figure`, the last planning step of a vehicle),
Fig. 6 (the environment with the true edge costs), Fig. 7 (snapshots of
trajectories, goals and routes over the belief), Fig. 8 (edge cost error per
routing iteration), Fig. 9 (uncertainty per target over time), Fig. 10
(vehicle separation). :func:`replay_gif` (:mod:`windward.figures.replay`)
animates the mission.
A *result* is duck-typed (``windward.sim.mission.MissionResult``: scenario, grid,
timeseries, events, snapshots, paths, ...): figures sit below the mission and
never import it.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.collections import LineCollection

from windward.figures import MISSION_FIGURE_FILES
from windward.figures.base import (
    colormap,
    figure_bytes,
    rehearse,
    save,
    subplots,
    vehicle_colors,
)
from windward.figures.planning import draw_planning_step
from windward.figures.replay import replay_gif
from windward.figures.routing import adjacency_image, draw_edge_costs, environment_figure
from windward.figures.world import (
    LABELLED_TARGETS,
    draw_cost_map,
    draw_obstacles,
    draw_targets,
    marker_area,
)

if TYPE_CHECKING:
    from windward.sim.mission import MissionResult  # noqa: F401 - for readers only

__all__ = [
    "edge_cost_error_figure",
    "uncertainty_figure",
    "separation_figure",
    "snapshots_figure",
    "SnapshotsCanvas",
    "PlotFrame",
    "FRAMES",
    "final_plan_figure",
    "mission_figures",
    "write_mission_figure",
    "mission_figure_bytes",
    "MISSION_FIGURES",
    "replay_gif",
]


class PlotFrame:
    """A one-Axes time-series figure before its data (Figs. 8-10): the figure, its axis
    labels and grid, built and drawn once (:func:`~windward.figures.base.rehearse`: the
    ticks, the fonts, the text metrics) while the mission still runs, then filled by its
    figure function after it and laid out from scratch (the same pixels as a figure drawn
    in one go, which builds its frame the same way). Used once.

    Parameters
    ----------
    name : str
        The figure's file (:data:`FRAMES`).
    rehearsed : bool
        Draw it once now.
    """

    def __init__(self, name: str, rehearsed: bool = False):
        self.name = name
        figsize, xlabel, ylabel = FRAMES[name]
        self.fig, self.ax = subplots(figsize=figsize)
        self.ax.set_xlabel(xlabel)
        self.ax.set_ylabel(ylabel)
        self.ax.grid(alpha=0.3)
        self.rehearsal = rehearse(self.fig) if rehearsed else None
        self.used = False

    def fits(self, result) -> bool:  # noqa: ARG002 - any result: the frame holds no data
        """Whether the frame can still be filled (once)."""
        return not self.used

    def take(self):
        """``(fig, ax)`` to be filled, laid out from where a new figure starts."""
        if self.used:
            raise ValueError(f"the frame of {self.name} is filled already")
        self.used = True
        if self.rehearsal is not None:
            self.rehearsal.undo_layout()
        return self.fig, self.ax

    def figure(self, result):
        """The frame filled with ``result`` by its figure function."""
        return dict(MISSION_FIGURES)[self.name](result, frame=self)


#: The frame of each time-series figure: (figsize in, x label, y label).
FRAMES = {
    "fig8_edge_cost_error.png": ((6, 3.2), "routing iteration", "mean edge cost error"),
    "fig9_uncertainty.png": ((7, 3.6), "time (s)", r"trace($\Sigma_D$) at target (N$^2$)"),
    "fig10_separation.png": ((7, 3.2), "time (s)", "distance (m)"),
}


def _frame(name: str, frame: PlotFrame | None):
    return (frame or PlotFrame(name)).take()


def edge_cost_error_figure(result, frame: PlotFrame | None = None):
    """The paper's Fig. 8: mean edge cost error at each run of the routing algorithm
    (``frame``: its :class:`PlotFrame`, drawn ahead)."""
    err = [e.edge_cost_error for e in result.events]
    fig, ax = _frame("fig8_edge_cost_error.png", frame)
    ax.plot(np.arange(1, len(err) + 1), err, "o-", ms=3)
    ax.set_ylim(bottom=0)
    ax.set_title(f"Fig. 8: edge cost error ({result.strategy}, seed {result.seed})")
    return fig


def uncertainty_figure(result, frame: PlotFrame | None = None):
    """The paper's Fig. 9 for one run: trace(Sigma_D) at each target over time, and the mean
    (``frame``: its :class:`PlotFrame`, drawn ahead).

    Up to :data:`LABELLED_TARGETS` targets each line has a legend entry; beyond, the
    targets are thin grey lines under the 10-90 % band and the mean (a legend of
    hundreds of entries is unreadable)."""
    ts = result.timeseries
    t, unc = ts["t"], ts["target_uncertainty"]
    names = [tg.name or str(j) for j, tg in enumerate(result.scenario.targets)]
    fig, ax = _frame("fig9_uncertainty.png", frame)
    m = unc.shape[1]
    if m <= LABELLED_TARGETS:
        cmap = colormap("tab20")
        for j in range(m):
            ax.plot(t, unc[:, j], lw=0.8, color=cmap(j % 20), label=f"{j} {names[j]}")
    else:
        lines = np.stack([np.broadcast_to(t[:, None], unc.shape), unc], axis=-1)
        ax.add_collection(LineCollection(list(lines.transpose(1, 0, 2)), linewidths=0.3,
                                         colors="0.6", alpha=0.35))
        ax.plot([], [], lw=0.6, color="0.6", label=f"each of the {m} targets")
        lo, hi = np.percentile(unc, [10, 90], axis=1)
        ax.fill_between(t, lo, hi, color="tab:blue", alpha=0.3, label="10-90 % of targets")
    ax.plot(t, unc.mean(axis=1), "k", lw=2, label="mean")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=6 if m <= LABELLED_TARGETS else 7, ncol=2, loc="upper right")
    ax.set_title(f"Fig. 9: uncertainty per target ({result.strategy}, seed {result.seed})")
    return fig


PAIRS_DRAWN = 15  # up to 6 vehicles every pair is a line; beyond, nearest neighbours


def separation_figure(result, frame: PlotFrame | None = None):
    """The paper's Fig. 10: distance between each pair of vehicles over time (``frame``:
    its :class:`PlotFrame`, drawn ahead).

    Beyond :data:`PAIRS_DRAWN` pairs (7 or more vehicles): each vehicle's distance to its
    nearest other vehicle (one thin line per vehicle) and the minimum over all pairs."""
    ts = result.timeseries
    n = ts["positions"].shape[1]
    fig, ax = _frame("fig10_separation.png", frame)
    ii, jj = np.triu_indices(n, k=1)
    d = ts["pair_distance"]
    if len(ii) <= PAIRS_DRAWN:
        for k, (a, b) in enumerate(zip(ii, jj, strict=True)):
            ax.plot(ts["t"], d[:, k], lw=1, label=f"vehicles {a}-{b}")
    else:
        full = np.full((len(d), n, n), np.inf)
        full[:, ii, jj] = d
        full[:, jj, ii] = d
        nearest = full.min(axis=2)
        for i, c in enumerate(vehicle_colors(n)):
            ax.plot(ts["t"], nearest[:, i], lw=0.6, color=c, alpha=0.7,
                    label="nearest other vehicle, per vehicle" if i == 0 else None)
        ax.plot(ts["t"], d.min(axis=1), "k", lw=1.5, label="minimum over all pairs")
    r = result.scenario.vehicle.radius_m
    ax.axhline(2 * r, color="r", ls="--", lw=1, label="2 radii (contact)")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=7)  # "best": placed off the lines (Line2D, which it sees)
    ax.set_title(f"Fig. 10: vehicle separation ({result.strategy}, seed {result.seed})")
    return fig


MATRIX_TARGETS = 60  # beyond this many targets the adjacency images show no structure


class SnapshotsCanvas:
    """The paper's Fig. 7 before its data: built from the scenario and the grid alone.

    Every artist :meth:`figure` fills is made here, empty (the belief's cost maps, the
    executed paths, the vehicles, the goals, the routes, the adjacency images), beside
    what never changes (obstacles, targets, axes, the colour bar), so that the figure can
    be built and drawn once (:func:`~windward.figures.base.rehearse`: the fonts, ticks
    and text metrics) while the mission still runs, and only filled and drawn after it.
    Drawn with the titles and the colour scale the result will likely have (``expected``),
    its layout is kept for the final draw when the result's titles are those and its colour
    bar takes the same room (:class:`~windward.figures.base.Rehearsal`; else laid out
    again). :func:`snapshots_figure` is this canvas filled at once; the pixels are the same.

    Parameters
    ----------
    scenario, grid
        The mission's scenario and grid.
    panels : int
        Snapshots shown (a mission records 3: start, middle, end).
    rehearsed : bool
        Draw it once now (see above).
    expected : object, optional
        What the mission knows before it runs: ``strategy``, ``seed``, ``truth_cost_map``
        and ``truth_target_edges`` (its snapshots are guessed at the start, middle and end
        of ``scenario.mission.duration_s``, its colour scale is guessed as the truth's).
    """

    def __init__(self, scenario, grid, panels: int = 3, rehearsed: bool = False,
                 expected=None):
        self.scenario, self.panels = scenario, panels
        m, n = len(scenario.targets), scenario.n_vehicles
        self.dense = m > MATRIX_TARGETS
        if self.dense:
            fig, col = subplots(panels, 1, figsize=(12, 5.6 * panels), squeeze=False)
            map_axes, matrix_axes = col[:, 0], None
        else:
            fig, axes = subplots(2, panels, figsize=(5.2 * panels, 6.4), squeeze=False,
                                 gridspec_kw={"height_ratios": [1, 1.1]})
            map_axes, matrix_axes = axes[0], axes[1]
        colors = vehicle_colors(n)
        self.fig, self.panel = fig, []
        for k in range(panels):
            ax = map_axes[k]
            art = {"ax": ax, "map": draw_cost_map(ax, grid, np.zeros(grid.shape), vmax=1.0)}
            draw_obstacles(ax, scenario.world.obstacles)
            draw_targets(ax, scenario.targets, labels=False)
            # the executed paths (one line collection) and each vehicle's last position
            art["paths"] = ax.add_collection(LineCollection([], colors=colors, linewidths=1.0,
                                                            alpha=0.9), autolim=False)
            art["last"] = ax.scatter(np.zeros(n), np.zeros(n), s=36, color=colors,
                                     edgecolors="k", zorder=7)
            art["goals"] = ax.scatter([], [], s=marker_area(m, 160), facecolors="none",
                                      edgecolors="c", lw=2, zorder=6)
            art["routes"] = ax.add_collection(LineCollection([], linestyles=":",
                                                             linewidths=1.5), autolim=False)
            y0, y1, z0, z1 = grid.extent
            ax.set_xlim(y0, y1)
            ax.set_ylim(z0, z1)
            if matrix_axes is not None:
                art["matrix"] = draw_edge_costs(matrix_axes[k], np.full((m, m), np.inf),
                                                vmax=1.0)
            self.panel.append(art)
        if matrix_axes is not None:
            self.scaled = [a["matrix"] for a in self.panel]
            bar = fig.colorbar(self.scaled[-1], ax=matrix_axes.tolist(),
                               label="edge cost on the belief", shrink=0.8)
        else:
            self.scaled = [a["map"] for a in self.panel]
            bar = fig.colorbar(self.scaled[-1], ax=map_axes.tolist(),
                               label="cost map of the belief (N)", shrink=0.6)
        if expected is not None:
            d = scenario.mission.duration_s
            self._label(expected.strategy, expected.seed, np.linspace(0.0, d, panels))
            edges = expected.truth_target_edges
            finite = edges[np.isfinite(edges)]
            self._scale(float(expected.truth_cost_map.max()),
                        float(finite.max()) if finite.size else 1.0)
        self.rehearsal = rehearse(fig, watch=[bar]) if rehearsed else None
        self.replayed = None  # after figure(): whether the rehearsal's layout was kept

    def fits(self, result) -> bool:
        """Whether ``result`` is a mission of this canvas (its scenario, its panels)."""
        return len(result.snapshots) == self.panels and (
            result.scenario is self.scenario or result.scenario == self.scenario)

    def figure(self, result):
        """The canvas filled with ``result`` (start, middle and end), ready to be saved."""
        if not self.fits(result):
            raise ValueError("the result is not of this canvas's scenario and panels")
        snaps, scenario = result.snapshots, self.scenario
        vmax = float(max(result.truth_cost_map.max(), max(s.cost_map.max() for s in snaps)))
        finite = np.concatenate([s.target_edges[np.isfinite(s.target_edges)] for s in snaps])
        pts = np.array([t.position for t in scenario.targets])
        path_t = np.arange(len(result.paths)) * result.path_period_s
        colors = vehicle_colors(scenario.n_vehicles)
        for art, snap in zip(self.panel, snaps, strict=True):
            art["map"].set_data(snap.cost_map.T)
            upto = max(int(np.searchsorted(path_t, snap.t, side="right")), 1)
            p = result.paths[:upto]
            art["paths"].set_segments(list(p.transpose(1, 0, 2)))
            art["last"].set_offsets(p[-1])
            goals = [g for g in snap.goals if g >= 0]
            art["goals"].set_offsets(pts[goals] if goals else np.empty((0, 2)))
            routes = [(np.vstack([snap.positions[i][None], pts[r]]), colors[i])
                      for i, r in enumerate(snap.routes) if r]
            art["routes"].set_segments([q for q, _ in routes])
            if routes:
                art["routes"].set_color([c for _, c in routes])
            if "matrix" in art:
                art["matrix"].set_data(adjacency_image(snap.target_edges, diagonal=False))
        self._scale(vmax, float(finite.max()) if finite.size else None)
        self._label(result.strategy, result.seed, [s.t for s in snaps])
        if self.rehearsal is not None:
            self.replayed = self.rehearsal.restore()
        return self.fig

    def _scale(self, vmax: float, amax: float | None) -> None:
        """The cost maps from 0 to ``vmax``, the adjacency images to ``amax`` (None: each
        image's maximum, as imshow)."""
        for art in self.panel:
            art["map"].set_clim(0.0, vmax)
            if "matrix" in art:
                _set_scale(art["matrix"], amax)

    def _label(self, strategy: str, seed: int, times) -> None:
        """The panels' titles (their times, s) and the suptitle."""
        for art, t in zip(self.panel, times, strict=True):
            art["ax"].set_title(f"t = {t:.0f} s")
        self.fig.suptitle(f"Fig. 7: {self.scenario.name} / {strategy}, seed {seed} "
                          "(cyan rings: current goals; dotted: routes)", fontsize=10)


def _set_scale(im, vmax) -> None:
    """``im`` from 0 to ``vmax`` (None: its data's maximum, as imshow)."""
    if vmax is not None:
        im.set_clim(0.0, vmax)
    else:
        im.norm.vmax = None
        im.autoscale_None()


def snapshots_figure(result):
    """The paper's Fig. 7: executed trajectories, current goals and routes over the belief's
    cost map (top) and the adjacency on the belief (bottom), at the start, middle and end.

    With more than :data:`MATRIX_TARGETS` targets the snapshots are stacked full width
    and the adjacency images left out (a k-NN matrix of hundreds of targets is noise).
    :class:`SnapshotsCanvas` filled with ``result``."""
    return SnapshotsCanvas(result.scenario, result.grid, len(result.snapshots)).figure(result)


def final_plan_figure(result, vehicle: int = 0):
    """The paper's Fig. 5 at the end of a mission for one vehicle: the belief's cost map,
    its route, global trajectory, CL-RRT tree, chosen branch and executed path."""
    fig, ax = subplots(figsize=(10, 5.2))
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
    _zoom_on_vehicle(ax, result, vehicle, route_pts)
    ax.set_title(f"Fig. 5: vehicle {vehicle} at t = {result.snapshots[-1].t:.0f} s "
                 f"({result.scenario.name} / {result.strategy}); last 20 s executed")
    return fig


ZOOM_ABOVE_M = 40.0  # Fig. 5 shows the whole floor up to this width, else the vehicle's area


def _zoom_on_vehicle(ax, result, vehicle: int, route_pts) -> None:
    """On a floor wider than :data:`ZOOM_ABOVE_M`, frame the vehicle's last 20 s, its
    plan and the next target of its route (2:1, at least 20 x 10 m, 3 m margin)."""
    y0, y1, z0, z1 = result.grid.extent
    if y1 - y0 <= ZOOM_ABOVE_M:
        return
    parts = [result.paths[-min(len(result.paths), 200):, vehicle]]
    plan = result.final_plans[vehicle] if result.final_plans else None
    if plan is not None:
        parts.append(np.asarray(plan.predicted_x)[:, :2])
    if route_pts is not None:
        parts.append(route_pts[:2])
    p = np.vstack(parts)
    (ly, lz), (hy, hz) = p.min(axis=0) - 3.0, p.max(axis=0) + 3.0
    w = max(hy - ly, 2 * (hz - lz), 20.0)
    cy, cz = (ly + hy) / 2, (lz + hz) / 2
    cy = min(max(cy, y0 + w / 2), y1 - w / 2)
    cz = min(max(cz, z0 + w / 4), z1 - w / 4)
    ax.set_xlim(cy - w / 2, cy + w / 2)
    ax.set_ylim(cz - w / 4, cz + w / 4)
    ax.legend(loc="upper left", bbox_to_anchor=(1.2, 1.0), fontsize=7)  # off the vehicle


def _environment(result):
    """Fig. 6 of a run: the truth, its cost map, the navigation graph, the true edge costs."""
    return environment_figure(result.scenario, result.grid, result.truth_cost_map,
                              result.truth_target_edges)


MISSION_FIGURES = tuple(zip(MISSION_FIGURE_FILES, (
    final_plan_figure, _environment, snapshots_figure, edge_cost_error_figure,
    uncertainty_figure, separation_figure), strict=True))
# (file name in figures/, the function drawing it from a result)


def write_mission_figure(result, name: str, directory, canvas=None) -> Path:
    """Draw the figure ``name`` of :data:`MISSION_FIGURES` and write it into ``directory``.

    ``canvas``: that figure built (and drawn once) ahead, such as a :class:`SnapshotsCanvas`,
    filled with ``result`` if it fits it (the same pixels), else the figure is drawn anew.
    The figures are laid out by constrained layout, which already trims the margins, so
    each is drawn once, on its own canvas (:func:`windward.figures.base.save` without
    ``bbox_inches="tight"`` nor savefig's layout pass, each of which draws it again)."""
    fig = _mission_figure(result, name, canvas)
    return save(fig, Path(directory) / name, tight=fig.get_layout_engine() is None)


def mission_figure_bytes(result, name: str) -> bytes:
    """The file :func:`write_mission_figure` writes of the figure ``name``, as bytes (drawn in
    memory: no file, no temporary directory)."""
    fig = _mission_figure(result, name)
    return figure_bytes(fig, Path(name).suffix.lstrip(".") or "png",
                        tight=fig.get_layout_engine() is None)


def _mission_figure(result, name: str, canvas=None):
    """The figure ``name`` of ``result``: ``canvas`` filled where it fits it, else drawn."""
    if canvas is not None and canvas.fits(result):
        return canvas.figure(result)
    return dict(MISSION_FIGURES)[name](result)


def mission_figures(result, directory) -> list[Path]:
    """Write the paper's Figs. 5-10 for one mission into ``directory``."""
    return [write_mission_figure(result, name, directory) for name, _ in MISSION_FIGURES]
