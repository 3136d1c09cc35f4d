"""The sweep driver: every missing task of a sweep on Dask, one resumable table.

:func:`run_sweep` fans the tasks out on a Dask cluster (a local one by default,
or an existing scheduler, e.g. one started on SLURM by dask-jobqueue) and
gathers one row per run. Output directory::

    OUT/
      sweep.yaml          the resolved sweep (for the record)
      tasks/<id>.json     one finished task (complete or absent: atomic writes)
      results.parquet     rebuilt from tasks/ periodically and at the end
      summary.md          mean and 95 % CI per point and strategy, paired differences
      figures/sweep.png   each metric against each swept parameter
      runs/<id>/          with keep_runs: each run's directory (MissionResult.save)

The table is the same with 1 or N workers and across resumes; only the
wall-clock metrics (``wall_time_s``, ``real_time_factor``, ``time_*``) differ.
"""

from __future__ import annotations

import logging
import os
import signal
import threading
import time
import uuid
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from windward.experiments.execute import Runner, execute_task, failed_record, run_one_mission
from windward.experiments.records import build_table, n_failed_of, read_records, write_record
from windward.experiments.spec import SweepSpec, load_sweep
from windward.experiments.sweep_report import plot_sweep, write_summary_md
from windward.experiments.tasks import SweepTask, expand_tasks
from windward.io import RunDirError, write_atomic, write_table

if TYPE_CHECKING:
    import pyarrow as pa

__all__ = ["SweepProgress", "SweepResult", "SchedulerError", "run_sweep"]

log = logging.getLogger(__name__)


class SchedulerError(ConnectionError):
    """The Dask scheduler given by address cannot be reached (message ``scheduler: ...``)."""


@dataclass(frozen=True)
class SweepProgress:
    """Passed to the ``progress`` callback of :func:`run_sweep` after every change.

    ``done`` counts finished tasks (from earlier attempts included), ``skipped``
    the ones found finished at start, ``failed`` the failures of this attempt;
    ``record`` is the task record just finished (None for the initial call).
    """

    done: int
    total: int
    skipped: int
    failed: int
    record: Mapping[str, Any] | None = None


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


def _available_cores() -> int:
    """Cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


@contextmanager
def _dask_client(workers: int | None, scheduler: str | None) -> Iterator[Any]:
    """A client of ``scheduler``, or of a local cluster of ``workers`` processes."""
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise SchedulerError(f"scheduler: cannot connect to {scheduler}: {exc}") from None
        with client:
            log.info("submitting to %s", scheduler)
            yield client
        return
    n = workers or _available_cores()
    # Ctrl-C in a terminal signals the whole process group. The worker processes
    # ignore SIGINT (inherited at spawn) so that only this process handles it: it
    # saves what has finished and closes the cluster, instead of every worker
    # dying with a traceback while tasks are in flight.
    in_main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if in_main else None
    try:
        # ":0": a free port for the scheduler's HTTP server (and the dashboard if bokeh
        # is installed), so concurrent sweeps on one machine do not fight over 8787
        cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                               dashboard_address=":0", silence_logs=logging.WARNING)
    finally:
        if in_main:
            signal.signal(signal.SIGINT, previous)
    with cluster, Client(cluster) as client:
        log.info("local Dask cluster with %d worker processes: %s", n, client.dashboard_link)
        yield client




def run_sweep(
    spec: SweepSpec | str | Path,
    out_dir: str | Path,
    workers: int | None = None,
    scheduler: str | None = None,
    keep_runs: bool = False,
    progress: Callable[[SweepProgress], None] | None = None,
    runner: Runner | None = None,
    *,
    rebuild_every_s: float = 30.0,
) -> SweepResult:
    """Run every missing task of a sweep on Dask; write the table, summary and figure.

    Parameters
    ----------
    spec
        A :class:`SweepSpec`, or a bundled sweep name / sweep file path.
    out_dir
        Output directory (created); rerunning with the same one resumes.
    workers
        Worker processes of the local cluster (one thread each); default: one
        per available core. Ignored with ``scheduler``.
    scheduler
        Address of an existing Dask scheduler (``tcp://host:8786``), e.g. one
        started by dask-jobqueue on SLURM. The workers must be able to import
        windward, and with ``keep_runs`` to write to ``out_dir``.
    keep_runs
        Also save each run's directory to ``out_dir/runs/<task_id>/``; a task
        counts as finished only when its run directory exists too.
    progress
        Called with a :class:`SweepProgress` at start and after every task.
    runner
        ``runner(scenario, strategy, seed, duration, run_dir) -> summary``;
        default :func:`~windward.experiments.execute.run_one_mission` (the real
        mission). Only for isolating unit tests of the bookkeeping.
    rebuild_every_s
        Rebuild ``results.parquet`` at most this often (s) while running.

    Returns
    -------
    SweepResult

    Raises
    ------
    ScenarioError
        A bad sweep or override, before any run starts.
    ValueError
        ``workers`` < 1.
    RunDirError
        The output directory cannot be written (message ``out: ...``).
    SchedulerError
        An unreachable scheduler.
    KeyboardInterrupt
        Re-raised after the finished tasks are saved and the table rebuilt.
    """
    import pyarrow.parquet  # noqa: F401 - fail early if the table cannot be written

    if not isinstance(spec, SweepSpec):
        spec = load_sweep(spec)
    if workers is not None and workers < 1:
        raise ValueError(f"workers: must be >= 1 (got {workers})")
    runner = run_one_mission if runner is None else runner
    tasks = expand_tasks(spec)
    out = Path(out_dir)
    _prepare_out(out, spec, keep_runs)
    records = read_records(out, tasks)

    def finished(task: SweepTask) -> bool:
        rec = records.get(task.task_id)
        if rec is None or rec.get("error") is not None:
            return False  # failed tasks are retried
        return not keep_runs or (out / "runs" / task.task_id).is_dir()

    pending = [t for t in tasks if not finished(t)]
    skipped = len(tasks) - len(pending)
    log.info("sweep %s: %d tasks, %d finished earlier, %d to run",
             spec.name, len(tasks), skipped, len(pending))
    if progress:
        progress(SweepProgress(skipped, len(tasks), skipped, 0))

    def rebuild() -> pa.Table:
        table = build_table(spec, tasks, records)
        write_table(table, out / "results.parquet")
        return table

    ran = 0
    try:
        if pending:
            ran = _run_pending(pending, records, out, runner, keep_runs, workers, scheduler,
                               rebuild, rebuild_every_s,
                               lambda ran, failed, rec: progress and progress(SweepProgress(
                                   skipped + ran, len(tasks), skipped, failed, rec)))
    finally:
        table = rebuild()  # also after Ctrl-C: the table holds every finished task
    missing = [m for m in spec.metrics or () if m not in table.column_names]
    if missing and table.num_rows > n_failed_of(table):
        log.warning("metrics named by the sweep but not in the results, left out of summary.md "
                    "and the figure: %s", ", ".join(missing))
    summary_path = out / "summary.md"
    write_summary_md(table, spec, summary_path)
    figure_path = plot_sweep(table, spec, out / "figures" / "sweep.png")
    return SweepResult(out, table, len(tasks), ran, skipped, n_failed_of(table),
                       out / "results.parquet", summary_path, figure_path)


def _prepare_out(out: Path, spec: SweepSpec, keep_runs: bool) -> None:
    """Create the output directory's folders and write ``sweep.yaml``."""
    try:
        (out / "tasks").mkdir(parents=True, exist_ok=True)
        if keep_runs:
            (out / "runs").mkdir(exist_ok=True)
        write_atomic(out / "sweep.yaml", spec.to_yaml())
    except OSError as exc:
        raise RunDirError(f"out: cannot write to {out}: {exc.strerror or exc}") from None


def _run_pending(
    pending: list[SweepTask],
    records: dict[str, Mapping[str, Any]],
    out: Path,
    runner: Runner,
    keep_runs: bool,
    workers: int | None,
    scheduler: str | None,
    rebuild: Callable[[], Any],
    rebuild_every_s: float,
    report: Callable[[int, int, Mapping[str, Any]], Any],
) -> int:
    """Submit ``pending`` to Dask; save each record as it arrives. Returns how many ran."""
    from distributed import as_completed

    ran = failed = 0
    nonce = uuid.uuid4().hex[:8]
    with _dask_client(workers, scheduler) as client:
        futures = [
            client.submit(execute_task, t, runner,
                          str(out / "runs" / t.task_id) if keep_runs else None,
                          key=f"windward-sweep-{t.task_id}-{nonce}", pure=False)
            for t in pending
        ]
        by_key = {f.key: t for f, t in zip(futures, pending, strict=True)}
        last_rebuild = time.monotonic()
        for future in as_completed(futures):
            task = by_key[future.key]
            try:
                rec = future.result()
            except Exception as exc:  # noqa: BLE001 - e.g. KilledWorker: record it
                rec = failed_record(task, exc)
            future.release()
            write_record(out, rec)
            records[task.task_id] = rec
            ran += 1
            failed += rec["error"] is not None
            report(ran, failed, rec)
            if time.monotonic() - last_rebuild >= rebuild_every_s:
                rebuild()
                last_rebuild = time.monotonic()
    return ran

