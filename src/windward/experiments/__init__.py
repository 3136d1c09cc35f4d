"""Experiments: many missions, statistics over seeds, the paper's Sect. 4.

Rooms (top to bottom):

- :mod:`~windward.experiments.paper` the paper's claims beside ours (report.md)
- :mod:`~windward.experiments.compare` every (strategy, seed) of one scenario
- :mod:`~windward.experiments.driver` sweeps (:func:`run_sweep`)
- :mod:`~windward.experiments.sweep_report` summary.md and the sweep figure
- :mod:`~windward.experiments.engine` the one engine: task lists, resumable, on Dask
- :mod:`~windward.experiments.lock` one writer per output directory
- :mod:`~windward.experiments.execute` one task on a worker
- :mod:`~windward.experiments.records` task records and results.parquet
- :mod:`~windward.experiments.tasks` tasks and their content-addressed ids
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
    comparison_experiment,
    comparison_figure,
    comparison_from_records,
    write_comparison,
)
from windward.experiments.driver import SweepProgress, SweepResult, run_sweep
from windward.experiments.engine import (
    EngineProgress,
    Experiment,
    ExperimentDir,
    SchedulerError,
    open_experiment,
)
from windward.experiments.execute import RunOutput, run_one_mission
from windward.experiments.lock import OutDirBusy, OutDirError
from windward.experiments.paper import (
    PAPER_STRATEGIES,
    PAPER_VARIANTS,
    centre_target,
    paired_ratio,
    paper_experiment,
    paper_report,
    run_paper,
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
from windward.experiments.stats import (
    Cell,
    ci_dict,
    format_ci,
    mean_ci,
    paired_by_seed,
    paired_diff_ci,
)
from windward.experiments.sweep_report import aggregate, plot_sweep, write_summary_md
from windward.experiments.tasks import (
    SweepTask,
    comparison_tasks,
    expand_tasks,
    referenced_files,
    task_id_of,
)

__all__ = [
    "SUMMARY_METRICS", "Comparison", "RunDigest", "compare", "comparison_experiment",
    "comparison_figure", "comparison_from_records", "write_comparison",
    "PAPER_STRATEGIES", "PAPER_VARIANTS", "centre_target", "paired_ratio", "paper_experiment",
    "paper_report",
    "run_paper", "EngineProgress", "Experiment", "ExperimentDir", "open_experiment",
    "OutDirBusy", "OutDirError", "RunOutput",
    "SchedulerError", "SweepProgress", "SweepResult", "run_sweep", "run_one_mission",
    "build_table", "flatten_summary", "is_wall_clock_metric", "n_failed_of", "read_records",
    "SweepSpec", "bundled_sweeps", "load_sweep", "narrow_sweep", "parse_seeds",
    "Cell", "ci_dict", "format_ci", "mean_ci", "paired_by_seed", "paired_diff_ci",
    "aggregate", "plot_sweep", "write_summary_md",
    "SweepTask", "comparison_tasks", "expand_tasks", "referenced_files", "task_id_of",
]
