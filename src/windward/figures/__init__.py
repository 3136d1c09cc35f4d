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

__all__ = ["new_figure", "save", "subplots"]
