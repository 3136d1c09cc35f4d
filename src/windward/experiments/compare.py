"""Strategy comparisons over seeds: every (strategy, seed) mission of one scenario.

:func:`compare` runs the missions in worker processes and keeps what the
comparison figure and tables need (:class:`RunDigest`); :class:`Comparison`
tabulates the summary metrics with Student-t 95 % intervals over seeds
(:mod:`windward.experiments.stats`) and :func:`write_comparison` writes
``comparison.png`` (the paper's Fig. 9 with bands), ``comparison.md`` and
``comparison.json``. Results do not depend on the number of workers: each
mission draws only from its own seed.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from windward.experiments.stats import format_ci, mean_ci, t_half_width
from windward.scenario import Scenario

__all__ = ["RunDigest", "Comparison", "compare", "comparison_figure", "write_comparison",
           "SUMMARY_METRICS"]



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


def _run_one(payload: tuple[dict, str, int, float | None, str | None]) -> RunDigest:
    from windward.sim.mission import run_mission

    data, strategy, seed, duration, save_dir = payload
    scenario = Scenario.model_validate(data)
    result = run_mission(scenario, strategy, seed, duration)
    if save_dir:
        result.save(Path(save_dir) / f"{strategy}-s{seed}", replay=False)
    return RunDigest(
        strategy=strategy,
        seed=seed,
        summary=result.summary,
        t=result.timeseries["t"],
        target_uncertainty=result.timeseries["target_uncertainty"],
        edge_cost_errors=np.array([e.edge_cost_error for e in result.events]),
    )


@dataclass
class Comparison:
    """All runs of one scenario, by strategy."""

    scenario: Scenario
    runs: dict[str, list[RunDigest]] = field(default_factory=dict)

    def metric(self, strategy: str, name: str) -> list[float]:
        return [r.summary.get(name) for r in self.runs[strategy]]

    def table(self) -> dict:
        """{strategy: {metric: {mean, ci_low, ci_high, n}}}."""
        out = {}
        for s, runs in self.runs.items():
            out[s] = {}
            for name in SUMMARY_METRICS:
                m, lo, hi = mean_ci(self.metric(s, name))
                out[s][name] = {"mean": m, "ci_low": lo, "ci_high": hi, "n": len(runs)}
        return out

    def markdown(self) -> str:
        tab = self.table()
        strategies = list(tab)
        lines = [
            f"Scenario `{self.scenario.name}`, {len(next(iter(self.runs.values())))} seeds; "
            "mean [95 % CI] over seeds.",
            "",
            "| metric | " + " | ".join(strategies) + " |",
            "|---|" + "---|" * len(strategies),
        ]
        for name in SUMMARY_METRICS:
            cells = []
            for s in strategies:
                v = tab[s][name]
                cells.append(format_ci(v["mean"], v["ci_low"], v["ci_high"]))
            lines.append(f"| {name} | " + " | ".join(cells) + " |")
        return "\n".join(lines) + "\n"

    def target_uncertainty_runs(self, strategy: str, target: int | None = None):
        """Common time grid and (seeds, T) series of the mean (or one target's) uncertainty."""
        runs = self.runs[strategy]
        t = runs[0].t
        series = []
        for r in runs:
            u = r.target_uncertainty
            u = u.mean(axis=1) if target is None else u[:, target]
            series.append(np.interp(t, r.t, u))
        return t, np.array(series)


def compare(
    scenario: Scenario,
    strategies: Sequence[str],
    seeds: Sequence[int],
    duration: float | None = None,
    workers: int | None = None,
    save_runs_to: str | Path | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> Comparison:
    """Run every (strategy, seed) mission of ``scenario`` in ``workers`` processes.

    Results do not depend on ``workers``: each mission draws only from its own seed.
    """
    payloads = [
        (scenario.model_dump(mode="json"), s, int(seed), duration,
         str(save_runs_to) if save_runs_to else None)
        for s in strategies for seed in seeds
    ]
    workers = workers or min(len(payloads), os.cpu_count() or 1)
    digests: list[RunDigest] = []
    if workers <= 1:
        for k, p in enumerate(payloads):
            digests.append(_run_one(p))
            if progress:
                progress(k + 1, len(payloads))
    else:
        with ProcessPoolExecutor(max_workers=workers) as pool:
            for k, d in enumerate(pool.map(_run_one, payloads)):
                digests.append(d)
                if progress:
                    progress(k + 1, len(payloads))
    comp = Comparison(scenario)
    for d in digests:
        comp.runs.setdefault(d.strategy, []).append(d)
    return comp


def comparison_figure(comp: Comparison, target: int | None = None, title: str | None = None):
    """Mean target uncertainty over time per strategy, with a 95 % band over seeds (Fig. 9)."""
    from windward.figures.experiments import bands_figure

    bands = {}
    for s in comp.runs:
        t, series = comp.target_uncertainty_runs(s, target)
        k = len(series)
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
        },
    )
