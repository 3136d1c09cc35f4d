"""Deprecated: sweeps moved to :mod:`windward.experiments`.

``windward.sweep.X`` keeps working for one release with a DeprecationWarning
(e.g. ``windward.sweep.run_sweep`` is ``windward.experiments.run_sweep``).
"""

from windward._deprecated import moved

_NAMES = (
    "SweepSpec", "SweepTask", "SweepProgress", "SweepResult", "load_sweep", "bundled_sweeps",
    "parse_seeds", "narrow_sweep", "expand_tasks", "run_sweep", "run_one_mission",
    "flatten_summary", "is_wall_clock_metric", "read_records", "build_table", "aggregate",
    "write_summary_md", "plot_sweep", "task_id_of", "n_failed_of", "Cell",
)

__getattr__ = moved(__name__, "windward.experiments", _NAMES)
