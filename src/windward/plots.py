"""Deprecated: figures moved to the :mod:`windward.figures` package.

``mission_figures`` and ``replay_gif`` stay plain attributes (no warning; they are
:func:`windward.figures.mission.mission_figures` and
:func:`windward.figures.mission.replay_gif`). Every other old name keeps working for
one release with a DeprecationWarning.
"""

from __future__ import annotations

import warnings

from windward.figures.mission import mission_figures, replay_gif

__all__ = ["mission_figures", "replay_gif"]

_MOVED = {
    "save": "base", "draw_obstacles": "world", "draw_field": "world", "draw_cost_map": "world",
    "draw_targets": "world", "scenario_figure": "world", "draw_graph": "routing",
    "environment_figure": "routing", "environment_figure_for": "routing",
    "draw_adjacency": "routing", "edge_cost_error_figure": "mission",
    "uncertainty_figure": "mission", "separation_figure": "mission",
    "snapshots_figure": "mission", "final_plan_figure": "mission",
}


def __getattr__(name: str):
    if name in _MOVED:
        import importlib

        module = f"windward.figures.{_MOVED[name]}"
        warnings.warn(f"windward.plots.{name} moved to {module}.{name}", DeprecationWarning,
                      stacklevel=2)
        if name == "draw_adjacency":  # the old plots.draw_adjacency blacked out the diagonal
            name = "draw_edge_costs"
        return getattr(importlib.import_module(module), name)
    raise AttributeError(f"module 'windward.plots' has no attribute {name!r}")
