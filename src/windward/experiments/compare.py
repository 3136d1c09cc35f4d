"""Strategy comparisons over seeds: every (strategy, seed) mission of one scenario.

A comparison is an experiment with no swept keys (:func:`comparison_experiment`):
:func:`compare` runs its tasks on the engine (:mod:`~windward.experiments.engine`:
resumable, one record per task under ``OUT/tasks/``) and rebuilds a
:class:`Comparison` from the records (:func:`comparison_from_records`: the
summaries and the time series the figure needs, :class:`RunDigest`).
:class:`Comparison` tabulates the summary metrics with Student-t 95 % intervals
over seeds (:mod:`windward.experiments.stats`) and :func:`write_comparison`
writes ``comparison.png`` (the paper's Fig. 9 with bands), ``comparison.md`` and
``comparison.json``. Results do not depend on the number of workers or on
resumes: each mission draws only from its own seed.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable, Mapping, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from windward.experiments.engine import (
    CONNECT_TIMEOUT_S,
    EngineProgress,
    Experiment,
    check_scheduler_address,
    open_experiment,
)
from windward.experiments.execute import Runner
from windward.experiments.records import build_table, read_series
from windward.experiments.stats import ci_dict, format_ci_dict, markdown_table, t_half_width
from windward.experiments.tasks import SweepTask, comparison_tasks
from windward.io import write_table
from windward.scenario import Scenario

__all__ = ["RunDigest", "Comparison", "compare", "comparison_experiment",
           "comparison_from_records", "comparison_figure", "write_comparison",
           "SUMMARY_METRICS", "COMPARISON_OUTPUTS"]

COMPARISON_OUTPUTS = ("comparison.png", "comparison.md", "comparison.json")


SUMMARY_METRICS = (
    "mean_target_uncertainty",
    "steady_mean_target_uncertainty",
    "worst_target_mean_uncertainty",
    "edge_cost_error_first",
    "edge_cost_error_last",
    "min_vehicle_separation",
    "mean_tracking_error",
    "collisions",
    "fallbacks",
    "routing_iterations",
    "visits",
    "real_time_factor",
)


@dataclass
class RunDigest:
    """What a comparison keeps of one mission."""

    strategy: str
    seed: int
    summary: dict
    t: np.ndarray
    target_uncertainty: np.ndarray  # (T, m)
    edge_cost_errors: np.ndarray  # (iterations,)


@dataclass
class Comparison:
    """All runs of one scenario, by strategy (successful runs; ``failed``: the records of
    the others)."""

    scenario: Scenario
    runs: dict[str, list[RunDigest]] = field(default_factory=dict)
    failed: list[dict[str, Any]] = field(default_factory=list)

    def metric(self, strategy: str, name: str) -> list[float]:
        """One value per run of ``strategy`` (None where the summary lacks it)."""
        return [r.summary.get(name) for r in self.runs[strategy]]

    def by_seed(self, strategy: str, name: str) -> dict[int, float]:
        """Seed -> value of ``name`` for the runs of ``strategy`` (for paired statistics)."""
        return {r.seed: r.summary.get(name) for r in self.runs[strategy]}

    def n_seeds(self) -> int:
        """The number of seeds the comparison was run with (the most runs of a strategy)."""
        return max((len(r) for r in self.runs.values()), default=0)

    def table(self) -> dict:
        """{strategy: {metric: {mean, ci_low, ci_high, n}}} (:func:`~.stats.ci_dict`)."""
        return {s: {name: ci_dict(self.metric(s, name)) for name in SUMMARY_METRICS}
                for s in self.runs}

    def markdown(self) -> str:
        """The table in markdown: one row per metric, a column per strategy."""
        tab = self.table()
        strategies = list(tab)
        n = self.n_seeds()
        rows = [[name, *(format_ci_dict(tab[s][name], n) for s in strategies)]
                for name in SUMMARY_METRICS]
        lines = [
            f"Scenario `{self.scenario.name}`, {n} seeds; mean [95 % CI] over seeds"
            + (f"; {len(self.failed)} failed runs left out, (n=k) where fewer runs count."
               if self.failed else "."),
            "",
            *markdown_table(["metric", *strategies], rows),
        ]
        return "\n".join(lines) + "\n"

    def target_uncertainty_runs(self, strategy: str, target: int | None = None):
        """Common time grid and (seeds, T) series of the mean (or one target's) uncertainty."""
        runs = [r for r in self.runs[strategy] if len(r.t)]  # records with a series
        if not runs:
            return np.zeros(0), np.zeros((0, 0))
        t = runs[0].t
        series = []
        for r in runs:
            u = r.target_uncertainty
            u = u.mean(axis=1) if target is None else u[:, target]
            series.append(np.interp(t, r.t, u))
        return t, np.array(series)


def comparison_experiment(
    scenario: Scenario,
    strategies: Sequence[str],
    seeds: int | str | Sequence[int],
    duration: float | None = None,
) -> Experiment:
    """The comparison as an engine experiment: strategies x seeds, no swept keys."""
    tasks = comparison_tasks(scenario, strategies, seeds, duration)
    config = {"scenario": scenario.model_dump(mode="json"), "strategies": list(strategies),
              "seeds": sorted({t.seed for t in tasks}), "duration": duration}
    return Experiment("compare", scenario.name, tasks, config,
                      ("results.parquet", *COMPARISON_OUTPUTS))


def comparison_from_records(
    scenario: Scenario,
    tasks: Sequence[SweepTask],
    records: Mapping[str, Mapping[str, Any]],
    out_dir: str | Path,
) -> Comparison:
    """The :class:`Comparison` of ``tasks`` rebuilt from their records under ``out_dir``
    (task order; a failed run goes to ``failed``, a missing one is left out)."""
    comp = Comparison(scenario)
    for task in tasks:
        rec = records.get(task.task_id)
        if rec is None:
            continue
        if rec.get("error") is not None or rec.get("summary") is None:
            comp.failed.append(dict(rec))
            continue
        series = read_series(out_dir, rec)
        m = sum(1 for k in series if k.startswith("target_uncertainty."))
        unc = np.column_stack([series[f"target_uncertainty.{j}"] for j in range(m)]) if m \
            else np.zeros((len(series.get("t", ())), 0))
        errors = np.asarray((rec.get("per_iteration") or {}).get("edge_cost_error", []), float)
        comp.runs.setdefault(task.strategy, []).append(RunDigest(
            task.strategy, task.seed, dict(rec["summary"]),
            np.asarray(series.get("t", np.zeros(0)), float), unc, errors))
    return comp


def compare(
    scenario: Scenario,
    strategies: Sequence[str],
    seeds: int | str | Sequence[int],
    duration: float | None = None,
    workers: int | None = None,
    out_dir: str | Path | None = None,
    progress: Callable[[EngineProgress], None] | None = None,
    *,
    scheduler: str | None = None,
    force: bool = False,
    keep_runs: bool = False,
    runner: Runner | None = None,
    connect_timeout_s: float = CONNECT_TIMEOUT_S,
) -> Comparison:
    """Run every (strategy, seed) mission of ``scenario`` on the engine; their comparison.

    Parameters
    ----------
    scenario
        The resolved scenario.
    strategies
        Routing strategies (distinct).
    seeds
        Seeds in any form :func:`~windward.experiments.spec.parse_seeds` takes
        (``"0-9"``, ``[0, 3]``); repeats are refused.
    duration
        Simulated seconds per run (s); None: the scenario's.
    workers
        Local worker processes (default one per core); 1 runs in this process.
    out_dir
        Where the task records (``tasks/``), ``results.parquet`` and the reports
        (:func:`write_comparison`) go; rerunning with the same arguments resumes.
        None: a temporary directory (nothing kept, no reports written).
    progress
        Called with an :class:`~windward.experiments.engine.EngineProgress` per task.
    scheduler
        Address of an existing Dask scheduler (``tcp://host:8786``).
    force
        Start over if ``out_dir`` holds a comparison with other arguments.
    keep_runs
        Also save each run's directory under ``out_dir/runs/<task_id>/``.
    runner
        Replaces the mission (unit tests of the bookkeeping only).
    connect_timeout_s
        How long to try reaching ``scheduler`` (s).

    Returns
    -------
    Comparison
        Built from the records; results do not depend on ``workers`` or resumes.

    Raises
    ------
    ScenarioError
        Bad or repeated seeds, repeated strategies.
    OutDirError, SchedulerError
        See :func:`~windward.experiments.engine.open_experiment` and
        :meth:`~windward.experiments.engine.ExperimentDir.run`.
    """
    if workers is not None and workers < 1:
        raise ValueError(f"workers: must be >= 1 (got {workers})")
    if scheduler is not None:
        scheduler = check_scheduler_address(scheduler)
    experiment = comparison_experiment(scenario, strategies, seeds, duration)
    with ExitStack() as stack:
        out = Path(out_dir) if out_dir is not None else Path(
            stack.enter_context(tempfile.TemporaryDirectory(prefix="windward-compare-")))
        exp_dir = stack.enter_context(open_experiment(out, experiment, force))

        def rebuild(records) -> None:
            write_table(build_table([], experiment.tasks, records), out / "results.parquet")

        records = exp_dir.run(workers, scheduler, keep_runs, progress, runner, rebuild,
                              connect_timeout_s=connect_timeout_s)
        comp = comparison_from_records(scenario, experiment.tasks, records, out)
        if out_dir is not None:
            write_comparison(comp, out)
        return comp


def comparison_figure(comp: Comparison, target: int | None = None, title: str | None = None):
    """Mean target uncertainty over time per strategy, with a 95 % band over seeds (Fig. 9)."""
    from windward.figures.experiments import bands_figure

    bands = {}
    for s in comp.runs:
        t, series = comp.target_uncertainty_runs(s, target)
        k = len(series)
        if k == 0:
            continue
        half = t_half_width(series, 0.95, axis=0) if k > 1 else None
        bands[f"{s} (n={k})"] = (t, series.mean(axis=0), half)
    what = "mean over targets" if target is None else f"target {target}"
    return bands_figure(
        bands, ylabel=rf"trace($\Sigma_D$), {what} (N$^2$)",
        title=title or f"{comp.scenario.name}: uncertainty per target, mean and 95 % band")


def write_comparison(comp: Comparison, out_dir: Path) -> None:
    """comparison.png, comparison.md and comparison.json under ``out_dir``."""
    from windward.figures import save
    from windward.io import write_atomic, write_json

    out_dir.mkdir(parents=True, exist_ok=True)
    save(comparison_figure(comp), out_dir / "comparison.png")
    write_atomic(out_dir / "comparison.md", comp.markdown())
    write_json(
        out_dir / "comparison.json",
        {
            "scenario": comp.scenario.name,
            "table": comp.table(),
            "runs": [r.summary for runs in comp.runs.values() for r in runs],
            "failed": [{k: r.get(k) for k in ("task_id", "strategy", "seed", "error")}
                       for r in comp.failed],
        },
    )
