"""The sweep driver: every missing task of a sweep on the engine, one resumable table.

:func:`run_sweep` expands a sweep file into tasks and hands them to the engine
(:mod:`~windward.experiments.engine`: a local Dask cluster by default, an
existing scheduler, e.g. one started on SLURM by dask-jobqueue, or this
process with one worker). Output directory::

    OUT/
      experiment.json     the arguments (a resume must give the same ones)
      .lock               pid, host and start of the process writing OUT
      sweep.yaml          the resolved sweep (for the record)
      tasks/<id>.json     one finished task, beside tasks/<id>.series.parquet
      results.parquet     rebuilt from tasks/ periodically and at the end
      summary.md/.json    mean and 95 % CI per point and strategy, paired differences
      figures/sweep.png   each metric against each swept parameter
      runs/<id>/          with keep_runs: each run's directory (MissionResult.save)

The table is the same with 1 or N workers and across resumes; only the
wall-clock metrics (``wall_time_s``, ``real_time_factor``, ``time_*``) differ.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from windward.experiments.engine import (
    CONNECT_TIMEOUT_S,
    EngineProgress,
    Experiment,
    SchedulerError,
    check_scheduler_address,
    open_experiment,
)
from windward.experiments.execute import Runner
from windward.experiments.records import build_table, n_failed_of
from windward.experiments.spec import SweepSpec, load_sweep
from windward.experiments.sweep_report import plot_sweep, write_summary_json, write_summary_md
from windward.experiments.tasks import expand_tasks
from windward.io import write_atomic, write_table

__all__ = ["SweepProgress", "SweepResult", "SchedulerError", "run_sweep", "sweep_experiment"]

log = logging.getLogger(__name__)

SweepProgress = EngineProgress  # the progress of a sweep is the engine's

SWEEP_OUTPUTS = ("sweep.yaml", "summary.md", "summary.json", "figures")


@dataclass(frozen=True)
class SweepResult:
    """What :func:`run_sweep` did and where it wrote it."""

    out_dir: Path
    table: Any  # pyarrow.Table
    n_tasks: int
    n_ran: int
    n_skipped: int
    n_failed: int  # failed rows in the final table
    results_path: Path
    summary_path: Path
    figure_path: Path


def sweep_experiment(spec: SweepSpec, keep_runs: bool = False) -> Experiment:
    """The sweep as an engine experiment (its tasks validated: :func:`expand_tasks`)."""
    return Experiment("sweep", spec.name, expand_tasks(spec),
                      {"sweep": spec.model_dump(mode="json", by_alias=True),
                       "keep_runs": keep_runs}, SWEEP_OUTPUTS)


def run_sweep(
    spec: SweepSpec | str | Path,
    out_dir: str | Path,
    workers: int | None = None,
    scheduler: str | None = None,
    keep_runs: bool = False,
    progress: Callable[[EngineProgress], None] | None = None,
    runner: Runner | None = None,
    *,
    force: bool = False,
    rebuild_every_s: float = 30.0,
    connect_timeout_s: float = CONNECT_TIMEOUT_S,
) -> SweepResult:
    """Run every missing task of a sweep; write the table, summary and figure.

    Parameters
    ----------
    spec
        A :class:`SweepSpec`, or a bundled sweep name / sweep file path.
    out_dir
        Output directory (created); rerunning with the same one and the same
        sweep resumes.
    workers
        Worker processes of the local cluster (one thread each); default: one
        per available core; 1 runs in this process. Ignored with ``scheduler``.
    scheduler
        Address of an existing Dask scheduler (``tcp://host:8786``), e.g. one
        started by dask-jobqueue on SLURM. The workers must be able to import
        windward, and with ``keep_runs`` to write to ``out_dir``.
    keep_runs
        Also save each run's directory to ``out_dir/runs/<task_id>/``.
    progress
        Called with a :class:`SweepProgress` at start and after every task.
    runner
        ``runner(scenario, strategy, seed, duration, run_dir)``; default
        :func:`~windward.experiments.execute.run_one_mission` (the real mission).
        Only for isolating unit tests of the bookkeeping.
    force
        ``out_dir`` holds this sweep with other arguments: start over instead of
        refusing.
    rebuild_every_s
        Rebuild ``results.parquet`` at most this often (s) while running.
    connect_timeout_s
        How long to try reaching ``scheduler`` (s).

    Returns
    -------
    SweepResult

    Raises
    ------
    ScenarioError
        A bad sweep or override, before anything is written.
    ValueError
        ``workers`` < 1.
    OutDirError
        ``out_dir`` is busy (another writer), holds other arguments, or cannot be
        written (message ``out: ...``).
    SchedulerError
        A malformed or unreachable scheduler.
    KeyboardInterrupt
        Re-raised after the finished tasks are saved and the table rebuilt.
    """
    import pyarrow.parquet  # noqa: F401 - fail early if the table cannot be written

    if not isinstance(spec, SweepSpec):
        spec = load_sweep(spec)
    if workers is not None and workers < 1:
        raise ValueError(f"workers: must be >= 1 (got {workers})")
    if scheduler is not None:
        scheduler = check_scheduler_address(scheduler)
    experiment = sweep_experiment(spec, keep_runs)
    tasks = experiment.tasks
    with open_experiment(out_dir, experiment, force) as exp_dir:
        out = exp_dir.out
        write_atomic(out / "sweep.yaml", spec.to_yaml())
        tables: list[Any] = []

        def rebuild(records) -> None:
            table = build_table(spec, tasks, records)
            write_table(table, out / "results.parquet")
            tables[:] = [table]

        exp_dir.run(workers, scheduler, keep_runs, progress, runner, rebuild, rebuild_every_s,
                    connect_timeout_s)
        table = tables[0]
        summary_path, figure_path = _write_reports(table, spec, out)
    return SweepResult(out, table, len(tasks), exp_dir.n_ran, exp_dir.n_skipped,
                       n_failed_of(table), out / "results.parquet", summary_path, figure_path)


def _write_reports(table: Any, spec: SweepSpec, out: Path) -> tuple[Path, Path]:
    """summary.md, summary.json and figures/sweep.png from the table."""
    missing = [m for m in spec.metrics or () if m not in table.column_names]
    if missing and table.num_rows > n_failed_of(table):
        log.warning("metrics named by the sweep but not in the results, left out of "
                    "summary.md and the figure: %s", ", ".join(missing))
    summary_path = out / "summary.md"
    write_summary_md(table, spec, summary_path)
    write_summary_json(table, spec, out / "summary.json")
    return summary_path, plot_sweep(table, spec, out / "figures" / "sweep.png")
