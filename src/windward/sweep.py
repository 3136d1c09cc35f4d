"""Deprecated: sweeps moved to :mod:`windward.experiments`.

``windward.sweep.X`` keeps working for one release with a DeprecationWarning
(e.g. ``windward.sweep.run_sweep`` is ``windward.experiments.run_sweep``).
"""

from __future__ import annotations

import warnings

_NAMES = (
    "SweepSpec", "SweepTask", "SweepProgress", "SweepResult", "load_sweep", "bundled_sweeps",
    "parse_seeds", "narrow_sweep", "expand_tasks", "run_sweep", "run_one_mission",
    "flatten_summary", "is_wall_clock_metric", "read_records", "build_table", "aggregate",
    "write_summary_md", "plot_sweep", "task_id_of", "n_failed_of", "Cell",
)
__all__ = list(_NAMES)


def __getattr__(name: str):
    if name in _NAMES:
        import windward.experiments as experiments

        warnings.warn(f"windward.sweep.{name} moved to windward.experiments.{name}",
                      DeprecationWarning, stacklevel=2)
        return getattr(experiments, name)
    raise AttributeError(f"module 'windward.sweep' has no attribute {name!r}")
