"""The paper's Sect. 4 experiments, reproduced: our figures beside its claims.

``paper`` is a fixed list of comparisons run as one experiment on the engine
(:func:`paper_experiment`, :func:`run_paper`: one task list, one progress bar,
resumable). :func:`paper_report` takes the comparisons of ``paper`` (adaptive,
tour, random) and ``paper-center3x`` (adaptive, tour) and writes ``report.md`` and
``paper_results.json``: (a) mean target uncertainty (Fig. 9), (b) the centre
vertex with 3x faster uncertainty growth (tour vs adaptive, paired by seed;
the paper's 31 % reduction), (c) the edge cost error falling over routing
iterations (Fig. 8), (d) vehicle separation (Fig. 10), and the speed.
Intervals are Student-t 95 % over seeds (:mod:`windward.experiments.stats`).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import numpy as np

from windward.experiments.compare import (
    Comparison,
    RunDigest,
    comparison_figure,
    comparison_from_records,
    write_comparison,
)
from windward.experiments.engine import (
    CONNECT_TIMEOUT_S,
    EngineProgress,
    Experiment,
    check_scheduler_address,
    open_experiment,
)
from windward.experiments.execute import Runner
from windward.experiments.records import build_table
from windward.experiments.stats import ci_dict, format_ci_dict, mean_ci, paired_by_seed
from windward.experiments.tasks import comparison_tasks
from windward.io import write_table
from windward.scenario import Scenario, ScenarioError

__all__ = ["centre_target", "paper_report", "paired_ratio", "paper_experiment", "run_paper",
           "PAPER_STRATEGIES", "PAPER_OUTPUTS"]

PAPER_STRATEGIES = {"paper": ("adaptive", "tour", "random"), "paper-center3x": ("adaptive", "tour")}
PAPER_OUTPUTS = ("results.parquet", "report.md", "paper_results.json", "fig9_paper.png",
                 "fig9_center3x_centre_vertex.png", *PAPER_STRATEGIES)


def paper_experiment(
    seeds: int | str | Sequence[int],
    duration: float | None = None,
    overrides: Iterable[str] = (),
) -> tuple[Experiment, dict[str, Scenario]]:
    """The paper's comparisons (:data:`PAPER_STRATEGIES`) as one experiment.

    Parameters
    ----------
    seeds
        At least two (the intervals need them); repeats refused.
    duration
        Simulated seconds per run (s); None: the scenarios' 600 s.
    overrides
        ``key=value`` applied to both scenarios (``--set``).

    Returns
    -------
    experiment, scenarios
        The tasks (group = scenario name) and the resolved scenarios by name.

    Raises
    ------
    ScenarioError
        Fewer than two seeds, bad seeds or overrides.
    """
    from windward.scenario import load_scenario

    overrides = list(overrides)
    scenarios = {name: load_scenario(name, overrides) for name in PAPER_STRATEGIES}
    tasks = []
    for name, strategies in PAPER_STRATEGIES.items():
        tasks += comparison_tasks(scenarios[name], strategies, seeds, duration, group=name,
                                  start=len(tasks))
    if len({t.seed for t in tasks}) < 2:
        raise ScenarioError("seeds", "need at least 2 seeds for confidence intervals")
    config = {"scenarios": {n: s.model_dump(mode="json") for n, s in scenarios.items()},
              "strategies": {n: list(v) for n, v in PAPER_STRATEGIES.items()},
              "seeds": sorted({t.seed for t in tasks}), "duration": duration}
    return Experiment("paper", "paper", tasks, config, PAPER_OUTPUTS), scenarios


def run_paper(
    seeds: int | str | Sequence[int],
    out_dir: str | Path,
    duration: float | None = None,
    overrides: Iterable[str] = (),
    workers: int | None = None,
    scheduler: str | None = None,
    progress: Callable[[EngineProgress], None] | None = None,
    *,
    force: bool = False,
    runner: Runner | None = None,
    connect_timeout_s: float = CONNECT_TIMEOUT_S,
) -> tuple[dict[str, Comparison], dict | None]:
    """Run (or resume) the paper's experiments in ``out_dir`` and write its report.

    Writes ``tasks/``, ``results.parquet`` (a ``group`` column names the
    scenario), ``<scenario>/comparison.*`` and, when every run succeeded,
    :func:`paper_report`'s ``report.md`` and ``paper_results.json``. Arguments
    as in :func:`paper_experiment` and :func:`~windward.experiments.compare.compare`.

    Returns
    -------
    comparisons, results
        The comparisons by scenario; the report's results, None if a run failed
        (the failed records are in ``comparisons[name].failed``; a rerun retries).
    """
    if workers is not None and workers < 1:
        raise ValueError(f"workers: must be >= 1 (got {workers})")
    if scheduler is not None:
        scheduler = check_scheduler_address(scheduler)
    experiment, scenarios = paper_experiment(seeds, duration, overrides)
    with open_experiment(out_dir, experiment, force) as exp_dir:
        out = exp_dir.out

        def rebuild(records) -> None:
            write_table(build_table([], experiment.tasks, records), out / "results.parquet")

        records = exp_dir.run(workers, scheduler, False, progress, runner, rebuild,
                              connect_timeout_s=connect_timeout_s)
        comps = {}
        for name, scenario in scenarios.items():
            tasks = [t for t in experiment.tasks if t.group == name]
            comps[name] = comparison_from_records(scenario, tasks, records, out)
            write_comparison(comps[name], out / name)
        if any(c.failed for c in comps.values()):
            return comps, None
        return comps, paper_report(comps, out)


def centre_target(scenario: Scenario) -> int:
    """Index of the target inside the first process-noise region (else the most central)."""
    pts = np.array([t.position for t in scenario.targets])
    regions = scenario.belief.process_noise_regions
    if regions:
        r = regions[0].rect
        inside = [i for i, (y, z) in enumerate(pts) if r.contains(y, z)]
        if inside:
            c = np.array([(r.y_min + r.y_max) / 2, (r.z_min + r.z_max) / 2])
            return min(inside, key=lambda i: np.hypot(*(pts[i] - c)))
    b = scenario.world.bounds
    c = np.array([(b.y_min + b.y_max) / 2, (b.z_min + b.z_max) / 2])
    return int(np.argmin(np.hypot(*(pts - c).T)))


def paper_report(
    comparisons: dict[str, Comparison], out_dir: Path
) -> dict:
    """report.md and paper_results.json: the paper's Sect. 4 claims beside ours."""
    from windward.figures import save
    from windward.io import write_atomic, write_json

    base = comparisons["paper"]
    c3 = comparisons["paper-center3x"]
    res: dict = {}
    tab = base.table()
    mu = {s: tab[s]["mean_target_uncertainty"] for s in tab}
    ratio_tour = paired_ratio(base, "adaptive", "tour", "mean_target_uncertainty")
    ratio_random = paired_ratio(base, "adaptive", "random", "mean_target_uncertainty")
    res["a_mean_target_uncertainty"] = {
        "per_strategy": mu,
        "adaptive_over_tour": ratio_tour,
        "adaptive_over_random": ratio_random,
        "target": "adaptive <= 1.10 x tour and <= 0.70 x random",
        "met": bool(ratio_tour["mean"] <= 1.10 and ratio_random["mean"] <= 0.70),
    }
    ci = centre_target(c3.scenario)
    tour_c = {r.seed: _per_target(r, ci) for r in c3.runs["tour"]}
    adapt_c = {r.seed: _per_target(r, ci) for r in c3.runs["adaptive"]}
    d, dlo, dhi = mean_ci(paired_by_seed(tour_c, adapt_c))
    tm = mean_ci(list(tour_c.values()))
    am = mean_ci(list(adapt_c.values()))
    reduction = (tm[0] - am[0]) / tm[0] if tm[0] else math.nan
    res["b_centre_vertex"] = {
        "target_index": ci,
        "target_name": c3.scenario.targets[ci].name,
        "tour": ci_dict(list(tour_c.values())),
        "adaptive": ci_dict(list(adapt_c.values())),
        "difference_tour_minus_adaptive": ci_dict(paired_by_seed(tour_c, adapt_c)),
        "reduction": reduction,
        "paper": {"tour": 2.367, "adaptive": 1.635, "reduction": 0.31},
        "target": ">= 31 % reduction, 95 % CI of the difference excluding zero",
        "met": bool(reduction >= 0.31 and dlo > 0),
    }
    first = base.by_seed("adaptive", "edge_cost_error_first")
    last = base.by_seed("adaptive", "edge_cost_error_last")
    ratio_err = ci_dict(paired_by_seed(last, first, "ratio"))
    res["c_edge_cost_error"] = {
        "first": ci_dict(list(first.values())),
        "last": ci_dict(list(last.values())),
        "last_over_first": ratio_err,
        "target": "last <= 50 % of first",
        "met": bool(ratio_err["mean"] <= 0.5),
    }
    radius = base.scenario.vehicle.radius_m
    per_strategy = {}
    for comp in (base, c3):
        for s in comp.runs:
            seps = comp.metric(s, "min_vehicle_separation")
            cols = comp.metric(s, "collisions")
            per_strategy[f"{comp.scenario.name}/{s}"] = {
                "min_vehicle_separation": float(np.min(seps)),
                "collisions_total": int(np.sum(cols)),
                "fallbacks_total": int(np.sum(comp.metric(s, "fallbacks"))),
            }
    method = [v for k, v in per_strategy.items() if k.endswith("/adaptive")]
    sep_min = min(v["min_vehicle_separation"] for v in method)
    col_total = sum(v["collisions_total"] for v in method)
    res["d_separation"] = {
        "min_vehicle_separation_adaptive": sep_min,
        "collisions_adaptive": col_total,
        "two_radii": 2 * radius,
        "per_strategy": per_strategy,
        "target": "adaptive (the method): min separation >= 2 radii, zero collisions",
        "met": bool(sep_min >= 2 * radius and col_total == 0),
    }
    rtf = [v for s in base.runs for v in base.metric(s, "real_time_factor")]
    res["speed"] = {"real_time_factor": ci_dict(rtf),
                    "target": ">= 50x real time (see BENCHMARKS.md for the one-core figure)"}
    out_dir.mkdir(parents=True, exist_ok=True)
    save(comparison_figure(base, title="paper: Fig. 9, mean uncertainty per target"),
               out_dir / "fig9_paper.png")
    save(comparison_figure(c3, target=ci, title=f"paper-center3x: target {ci} (centre)"),
               out_dir / "fig9_center3x_centre_vertex.png")
    write_json(out_dir / "paper_results.json", res)
    write_atomic(out_dir / "report.md", _report_markdown(res, base, c3))
    return res


def paired_ratio(comp: Comparison, a: str, b: str, metric: str) -> dict:
    """Mean and CI of the per-seed ratio a / b of a metric (paired by seed:
    :func:`~windward.experiments.stats.paired_by_seed`), as a ``ci_dict``."""
    return ci_dict(paired_by_seed(comp.by_seed(a, metric), comp.by_seed(b, metric), "ratio"))


def _per_target(run: RunDigest, j: int) -> float:
    return float(run.summary["per_target_mean_uncertainty"][j])


def _verdict(ok: bool) -> str:
    return "**met**" if ok else "**not met**"


def _report_markdown(res: dict, base: Comparison, c3: Comparison) -> str:
    a, b, c, d = (res[k] for k in ("a_mean_target_uncertainty", "b_centre_vertex",
                                    "c_edge_cost_error", "d_separation"))
    n = base.n_seeds()
    lines = [
        "# windward vs the paper (Desaraju, Liu, Michael, Sect. 4)",
        "",
        f"{n} seeds per strategy and scenario; mean [95 % CI] over seeds (Student t); "
        "ratios and differences are paired by seed. Units: ours (N^2 for uncertainty).",
        "",
        "## (a) Mean target uncertainty (Fig. 9)",
        "",
        "Paper: adaptive comparable to the manual tour and far better than random goals.",
        "",
        "| strategy | mean trace(Sigma_D) per target |",
        "|---|---|",
    ]
    for s, v in a["per_strategy"].items():
        lines.append(f"| {s} | {format_ci_dict(v, n)} |")
    rt, rr = a["adaptive_over_tour"], a["adaptive_over_random"]
    lines += [
        "",
        f"adaptive / tour = {format_ci_dict(rt, n)}, "
        f"adaptive / random = {format_ci_dict(rr, n)}. "
        f"Target ({a['target']}): {_verdict(a['met'])}.",
        "",
        "![Fig. 9](fig9_paper.png)",
        "",
        "## (b) Centre region with 3x faster uncertainty growth",
        "",
        f"Centre vertex: target {b['target_index']} ({b['target_name']}).",
        "",
        "| | paper | ours |",
        "|---|---|---|",
        f"| tour | 2.367 | {format_ci_dict(b['tour'], n)} |",
        f"| adaptive | 1.635 | {format_ci_dict(b['adaptive'], n)} |",
        f"| reduction | 31 % | {100 * b['reduction']:.1f} % |",
        "",
        "Paired difference tour - adaptive: "
        + format_ci_dict(b["difference_tour_minus_adaptive"], n)
        + f". Target ({b['target']}): {_verdict(b['met'])}.",
        "",
        "![centre vertex](fig9_center3x_centre_vertex.png)",
        "",
        "## (c) Edge cost error falls over routing iterations (Fig. 8)",
        "",
        f"adaptive on paper: first {c['first']['mean']:.3g}, last {c['last']['mean']:.3g}, "
        f"last / first = {format_ci_dict(c['last_over_first'], n)}. "
        f"Target ({c['target']}): {_verdict(c['met'])}.",
        "",
        "## (d) Vehicles stay apart (Fig. 10)",
        "",
        f"Adaptive routing, all runs of both scenarios: smallest separation "
        f"{d['min_vehicle_separation_adaptive']:.3g} m (2 radii = {d['two_radii']:.3g} m), "
        f"{d['collisions_adaptive']} obstacle collisions. Target ({d['target']}): "
        f"{_verdict(d['met'])}.",
        "",
        "| scenario / strategy | min separation (m) | collisions | fallbacks |",
        "|---|---|---|---|",
        *[f"| {k} | {v['min_vehicle_separation']:.3g} | {v['collisions_total']} | "
          f"{v['fallbacks_total']} |" for k, v in d["per_strategy"].items()],
        "",
        "## All metrics",
        "",
        base.markdown(),
        c3.markdown(),
    ]
    return "\n".join(lines) + "\n"
