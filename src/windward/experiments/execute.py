"""Running one experiment task on a worker: the mission, its warnings, its failure.

:func:`execute_task` is what a Dask worker (or the client, with one worker)
calls. It never raises: a failure becomes a task record with ``error`` set (the
experiment goes on; a restarted one retries it), and the warnings a run logs
under ``windward`` are counted in the record (the first messages kept) instead
of filling the terminal. It returns the record and the run's time series; the
client writes both (:func:`~windward.experiments.records.write_record`).
:func:`run_one_mission` is the default runner: one real mission of the paper's
Sect. 3 loop (:func:`windward.sim.mission.run_mission`), with the series the
comparison figures draw (Fig. 9) and the edge cost errors of Fig. 8.
"""

from __future__ import annotations

import json
import logging
import shutil
import traceback
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

from windward.experiments.tasks import RECORD_FORMAT, SweepTask
from windward.io import to_jsonable

if TYPE_CHECKING:
    from windward.scenario import Scenario

__all__ = ["Runner", "RunOutput", "run_one_mission", "execute_task", "failed_record",
           "error_text"]

log = logging.getLogger(__name__)

MAX_KEPT_WARNINGS = 20


@dataclass
class RunOutput:
    """What a runner returns beyond the summary.

    Attributes
    ----------
    summary
        ``MissionResult.summary``.
    series
        Equal-length 1-D arrays by name (``t`` in s, ``target_uncertainty.<j>`` in N^2).
    per_iteration
        Lists by name, one value per routing iteration (``edge_cost_error``).
    """

    summary: Mapping[str, Any]
    series: dict[str, Any] = field(default_factory=dict)
    per_iteration: dict[str, list[float]] = field(default_factory=dict)


#: ``runner(scenario, strategy, seed, duration, run_dir) -> RunOutput or summary mapping``
Runner = Callable[..., "RunOutput | Mapping[str, Any]"]


def run_one_mission(
    scenario: Scenario,
    strategy: str,
    seed: int,
    duration: float | None,
    run_dir: Path | None = None,
) -> RunOutput:
    """The default runner: one real mission; its summary and the series the figures need.

    Parameters
    ----------
    scenario, strategy, seed, duration
        Passed to :func:`windward.sim.mission.run_mission` (duration in s).
    run_dir
        If given, the run directory is saved there (``MissionResult.save``).

    Returns
    -------
    RunOutput
        The summary; ``t`` and ``target_uncertainty.<j>`` per record tick; the edge
        cost error of every routing iteration.
    """
    import numpy as np

    from windward.sim.mission import run_mission

    result = run_mission(scenario, strategy=strategy, seed=seed, duration=duration)
    if run_dir is not None:
        result.save(run_dir)
    ts = result.timeseries
    unc = np.asarray(ts["target_uncertainty"], float)
    series = {"t": np.asarray(ts["t"], float)}
    series |= {f"target_uncertainty.{j}": unc[:, j] for j in range(unc.shape[1])}
    errors = [float(e.edge_cost_error) for e in result.events]
    return RunOutput(dict(result.summary), series, {"edge_cost_error": errors})


def _base_record(task: SweepTask) -> dict[str, Any]:
    return {"format": RECORD_FORMAT, "task_id": task.task_id, "group": task.group,
            "params": task.params, "strategy": task.strategy, "seed": task.seed,
            "summary": None, "per_iteration": {}, "error": None}


def failed_record(task: SweepTask, exc: BaseException) -> dict[str, Any]:
    """The record of a task that failed outside the runner (e.g. a killed worker)."""
    return _base_record(task) | {"error": error_text(exc)}


class _Collect(logging.Handler):
    """Keeps the warnings a run logs (they go into its record, not the worker's stderr)."""

    def __init__(self) -> None:
        super().__init__(logging.WARNING)
        self.count = 0
        self.messages: list[str] = []

    def emit(self, record: logging.LogRecord) -> None:
        self.count += 1
        if len(self.messages) < MAX_KEPT_WARNINGS:
            self.messages.append(f"{record.name}: {record.getMessage()}"[:500])


@contextmanager
def _collect_warnings() -> Iterator[_Collect]:
    # a sweep's terminal would otherwise fill with every run's warnings; one worker
    # thread per process (the default cluster) keeps the runs' messages apart
    logger = logging.getLogger("windward")
    handler, propagate = _Collect(), logger.propagate
    logger.addHandler(handler)
    logger.propagate = False
    try:
        yield handler
    finally:
        logger.removeHandler(handler)
        logger.propagate = propagate


def execute_task(
    task: SweepTask, runner: Runner, run_dir: str | None
) -> tuple[dict[str, Any], dict[str, Any]]:
    """Run one task; a failure becomes a record with ``error``.

    Warnings logged under ``windward`` during the run are counted in the record's
    ``warnings`` (the first few messages kept in ``warning_messages``).

    Returns
    -------
    record, series
        The task record (JSON-ready) and the run's time series (empty on failure
        or from a runner that returns only a summary).
    """
    with _collect_warnings() as collected:
        record, series = _execute_quietly(task, runner, run_dir)
    record["warnings"] = collected.count
    record["warning_messages"] = collected.messages
    return record, series


def _execute_quietly(
    task: SweepTask, runner: Runner, run_dir: str | None
) -> tuple[dict[str, Any], dict[str, Any]]:
    """The record of one run; any exception of the runner is caught into ``error``."""
    record = _base_record(task)
    series: dict[str, Any] = {}
    try:
        target = None
        if run_dir is not None:
            target = Path(run_dir)
            if target.exists():  # left by an earlier attempt whose record was lost
                shutil.rmtree(target)
        out = runner(task.scenario, task.strategy, task.seed, task.duration, target)
        if not isinstance(out, RunOutput):
            out = RunOutput(out)
        record["summary"] = to_jsonable(dict(out.summary), finite=False)
        record["per_iteration"] = to_jsonable(dict(out.per_iteration), finite=False)
        json.dumps(record, allow_nan=True)  # fail here, not in the client
        series = dict(out.series)
    except Exception as exc:  # noqa: BLE001 - any failure of one run is recorded
        log.info("task %s failed:\n%s", task.task_id, traceback.format_exc())
        record["summary"] = None
        record["per_iteration"] = {}
        record["error"] = error_text(exc)
    return record, series


def error_text(exc: BaseException) -> str:
    """``Type: message`` on one line, at most 2000 characters."""
    text = f"{type(exc).__name__}: {exc}".strip()
    return " ".join(text.split())[:2000]


