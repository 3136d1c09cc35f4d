"""Figures: one module per level of the paper, one :func:`save`.

- :mod:`~windward.figures.world` field, cost maps, obstacles, targets (Fig. 6(a)(b))
- :mod:`~windward.figures.routing` routing demo (Fig. 4), navigation graph (Fig. 6)
- :mod:`~windward.figures.planning` one planning step (Fig. 5)
- :mod:`~windward.figures.mission` Figs. 5-10 of one run and the replay GIF
- :mod:`~windward.figures.experiments` strategies over seeds, sweeps
- :mod:`~windward.figures.base` Agg-canvas figures and the atomic :func:`save`

Figures read scenarios and results; they never drive the simulation. They sit
below the mission (results are duck-typed) and above planning, routing and
the world. Adding a figure: a ``*_figure`` function returning a Figure in the
module of its level, drawn with the ``draw_*`` helpers, written with
:func:`save`.
"""

from windward.figures.base import new_figure, save, subplots

__all__ = ["new_figure", "save", "subplots", "MISSION_FIGURE_FILES"]

#: The files of the paper's Figs. 5-10 in a run directory's ``figures/``, in the order of
#: :data:`windward.figures.mission.MISSION_FIGURES` (here, so that a run directory can name
#: them without importing matplotlib).
MISSION_FIGURE_FILES = (
    "fig5_planning_step.png",
    "fig6_environment.png",
    "fig7_snapshots.png",
    "fig8_edge_cost_error.png",
    "fig9_uncertainty.png",
    "fig10_separation.png",
)
