"""Experiments: many missions, statistics over seeds, the paper's Sect. 4.

Rooms (top to bottom):

- :mod:`~windward.experiments.compare` every (strategy, seed) of one scenario
- :mod:`~windward.experiments.paper` the paper's claims beside ours (report.md)
- :mod:`~windward.experiments.driver` sweeps on Dask (:func:`run_sweep`)
- :mod:`~windward.experiments.sweep_report` summary.md and the sweep figure
- :mod:`~windward.experiments.execute` one sweep task on a worker
- :mod:`~windward.experiments.records` task records and results.parquet
- :mod:`~windward.experiments.tasks` sweep tasks and their stable ids
- :mod:`~windward.experiments.spec` sweep files and the one seeds syntax
- :mod:`~windward.experiments.stats` means, Student-t 95 % CIs, paired differences

Experiments sit above the mission (they run it) and the figures (they draw
with them); nothing below imports them.
"""

from windward.experiments.compare import (
    SUMMARY_METRICS,
    Comparison,
    RunDigest,
    compare,
    comparison_figure,
    write_comparison,
)
from windward.experiments.driver import SchedulerError, SweepProgress, SweepResult, run_sweep
from windward.experiments.execute import run_one_mission
from windward.experiments.paper import (
    PAPER_STRATEGIES,
    PAPER_VARIANTS,
    centre_target,
    paired_ratio,
    paper_report,
)
from windward.experiments.records import (
    build_table,
    flatten_summary,
    is_wall_clock_metric,
    n_failed_of,
    read_records,
)
from windward.experiments.spec import (
    SweepSpec,
    bundled_sweeps,
    load_sweep,
    narrow_sweep,
    parse_seeds,
)
from windward.experiments.stats import Cell, format_ci, mean_ci, paired_diff_ci
from windward.experiments.sweep_report import aggregate, plot_sweep, write_summary_md
from windward.experiments.tasks import SweepTask, expand_tasks, task_id_of

__all__ = [
    "SUMMARY_METRICS", "Comparison", "RunDigest", "compare", "comparison_figure",
    "write_comparison", "PAPER_STRATEGIES", "PAPER_VARIANTS", "centre_target", "paired_ratio",
    "paper_report",
    "SchedulerError", "SweepProgress", "SweepResult", "run_sweep", "run_one_mission",
    "build_table", "flatten_summary", "is_wall_clock_metric", "n_failed_of", "read_records",
    "SweepSpec", "bundled_sweeps", "load_sweep", "narrow_sweep", "parse_seeds",
    "Cell", "format_ci", "mean_ci", "paired_diff_ci",
    "aggregate", "plot_sweep", "write_summary_md",
    "SweepTask", "expand_tasks", "task_id_of",
]
