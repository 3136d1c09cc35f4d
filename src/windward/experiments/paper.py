"""The paper's Sect. 4 experiments, reproduced: our figures beside its claims.

``paper`` is a fixed list of comparisons run as one experiment on the engine
(:func:`paper_experiment`, :func:`run_paper`: one task list, one progress bar,
resumable). :func:`paper_report` takes the comparisons of ``paper`` (adaptive,
tour, random) and ``paper-center3x`` (adaptive, tour) and writes ``report.md`` and
``paper_results.json``: (a) adaptive vs the even tour vs random on the mean,
the steady mean, the worst target and the longest gap (Fig. 9), (b) the centre
vertex with 3x faster uncertainty growth (its reduction's interval against the
paper's 31 %), (c) the edge cost error falling over routing iterations (Fig. 8),
(d) vehicle separation (Fig. 10) with the CL-RRT's separation margin on and off
(:data:`PAPER_VARIANTS`), the speed, and the deviations from the paper
(:mod:`~windward.experiments.paper_deviations`); the claims are computed in
:mod:`~windward.experiments.paper_claims`. Intervals are Student-t 95 % over seeds.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from pathlib import Path

import numpy as np

from windward.experiments.compare import (
    Comparison,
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
from windward.experiments.paper_claims import (
    SEPARATION_OFF,
    claim_a,
    claim_b,
    claim_d,
    claims_markdown,
)
from windward.experiments.paper_deviations import deviations_markdown
from windward.experiments.records import build_table
from windward.experiments.stats import ci_dict, format_ci_dict, paired_by_seed
from windward.experiments.tasks import comparison_tasks
from windward.io import write_table
from windward.scenario import Scenario, ScenarioError

__all__ = ["centre_target", "paper_report", "paired_ratio", "paper_experiment", "run_paper",
           "PAPER_STRATEGIES", "PAPER_VARIANTS", "PAPER_OUTPUTS"]

PAPER_STRATEGIES = {"paper": ("adaptive", "tour", "random"), "paper-center3x": ("adaptive", "tour")}
#: Further comparisons of the report: label -> (scenario, overrides, strategies). Claim (d)
#: runs adaptive and tour on ``paper`` with the CL-RRT's separation margin off.
PAPER_VARIANTS = {"paper-separation0": ("paper", (SEPARATION_OFF,), ("adaptive", "tour"))}
#: Missions per seed of the paper's experiment (every comparison's strategies).
PAPER_RUNS_PER_SEED = (sum(map(len, PAPER_STRATEGIES.values()))
                       + sum(len(strategies) for _, _, strategies in PAPER_VARIANTS.values()))
PAPER_OUTPUTS = ("results.parquet", "report.md", "paper_results.json", "fig9_paper.png",
                 "fig9_center3x_centre_vertex.png", *PAPER_STRATEGIES, *PAPER_VARIANTS)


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
        The tasks (group = the comparison's label: a scenario name or a
        :data:`PAPER_VARIANTS` label) and the resolved scenarios by label.

    Raises
    ------
    ScenarioError
        Fewer than two seeds, bad seeds or overrides.
    """
    from windward.scenario import load_scenario

    overrides = list(overrides)
    runs = {name: (name, (), strategies) for name, strategies in PAPER_STRATEGIES.items()}
    runs |= PAPER_VARIANTS
    scenarios = {label: load_scenario(name, [*overrides, *extra])
                 for label, (name, extra, _) in runs.items()}
    tasks = []
    for label, (_, _, strategies) in runs.items():
        tasks += comparison_tasks(scenarios[label], strategies, seeds, duration, group=label,
                                  start=len(tasks))
    if len({t.seed for t in tasks}) < 2:
        raise ScenarioError("seeds", "need at least 2 seeds for confidence intervals")
    config = {"scenarios": {n: s.model_dump(mode="json") for n, s in scenarios.items()},
              "strategies": {n: list(v[2]) for n, v in runs.items()},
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
    """report.md and paper_results.json: the paper's Sect. 4 claims beside ours.

    ``comparisons`` holds ``paper`` and ``paper-center3x`` and, for claim (d), the
    :data:`PAPER_VARIANTS` (``paper-separation0``; without it (d) says so).
    """
    from windward.figures import save
    from windward.io import write_atomic, write_json

    base = comparisons["paper"]
    c3 = comparisons["paper-center3x"]
    res: dict = {}
    a = claim_a(base)
    res["a_uncertainty"] = {
        **a,
        "target": "adaptive / tour mean ratio in [0.9, 1.1] and adaptive better than random "
                  "on the worst target (paired CI below 0)",
        "met": bool(a["comparable_to_tour"]["met"]
                    and a["better_than_random_worst_target"]["met"]),
    }
    ci = centre_target(c3.scenario)
    res["b_centre_vertex"] = {"target_index": ci, "target_name": c3.scenario.targets[ci].name,
                              **claim_b(c3, ci)}
    res["c_edge_cost_error"] = _claim_c(base)
    off = {PAPER_VARIANTS[k][0]: comparisons[k] for k in PAPER_VARIANTS if k in comparisons}
    for comp in off.values():
        if comp.scenario.planning.clrrt.separation_m != 0:
            raise ValueError("paper-separation0: its scenario keeps planning.clrrt."
                             f"separation_m = {comp.scenario.planning.clrrt.separation_m}")
    res["d_separation"] = claim_d({"paper": base, "paper-center3x": c3}, off,
                                  base.scenario.vehicle.radius_m)
    res["d_separation"]["margin_off_runs"] = bool(off)
    res["d_separation"]["separation_m_default"] = base.scenario.planning.clrrt.separation_m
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


def _claim_c(base: Comparison) -> dict:
    """(c) the edge cost error of adaptive routing, last over first event, by seed."""
    first = base.by_seed("adaptive", "edge_cost_error_first")
    last = base.by_seed("adaptive", "edge_cost_error_last")
    ratio_err = ci_dict(paired_by_seed(last, first, "ratio"))
    return {
        "first": ci_dict(list(first.values())),
        "last": ci_dict(list(last.values())),
        "last_over_first": ratio_err,
        "target": "last <= 50 % of first",
        "met": bool(ratio_err["mean"] <= 0.5),
    }


def paired_ratio(comp: Comparison, a: str, b: str, metric: str) -> dict:
    """Mean and CI of the per-seed ratio a / b of a metric (paired by seed:
    :func:`~windward.experiments.stats.paired_by_seed`), as a ``ci_dict``."""
    return ci_dict(paired_by_seed(comp.by_seed(a, metric), comp.by_seed(b, metric), "ratio"))


def _verdict(ok: bool) -> str:
    return "**met**" if ok else "**not met**"


TOUR_RULE = (
    "The tour baseline spreads the vehicles evenly round the cycle (phase slots "
    "round(j m / n) vertices apart; the rotation and the assignment of slots to vehicles "
    "that minimise the total distance), then each vehicle advances its own pointer one "
    "vertex per arrival and never skips, so a vehicle that falls behind delays only itself "
    "(nothing corrects drift in time, so the spacing can still close over a long mission). "
    "It flies single-vertex routes without the router. A visit is a vehicle reaching the "
    "next target of its route from outside its visit radius (a vehicle re-routed while it "
    "sits on a target does not visit it again); the steady mean leaves out the first "
    "{warmup:g} s (the decay from the prior).")


def _report_markdown(res: dict, base: Comparison, c3: Comparison) -> str:
    a, b, c, d = (res[k] for k in ("a_uncertainty", "b_centre_vertex",
                                    "c_edge_cost_error", "d_separation"))
    parts = claims_markdown(a, b, d, f"target {b['target_index']} ({b['target_name']})")
    n = base.n_seeds()
    factor = max((r.multiplier for r in c3.scenario.belief.process_noise_regions), default=None)
    lines = [
        "# windward vs the paper (Desaraju, Liu, Michael, Sect. 4)",
        "",
        f"{n} seeds per strategy and scenario; mean [95 % CI] over seeds (Student t); "
        "ratios and differences are paired by seed. Units: ours (N^2 for uncertainty).",
        "",
        "## (a) Adaptive vs tour vs random (Fig. 9)",
        "",
        "Paper: adaptive comparable to the manual tour and far better than random goals "
        "(\"randomly selecting routing goals may leave certain targets unvisited longer\").",
        "",
        TOUR_RULE.format(warmup=base.scenario.metrics.warmup_s),
        "",
        *parts["a"],
        "",
        "![Fig. 9](fig9_paper.png)",
        "",
        "## (b) Centre region with 3x faster uncertainty growth",
        "",
        *parts["b"],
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
        "Paper: the interference-free routes keep the vehicles apart. Tested on the routes "
        f"alone: `paper` with `{SEPARATION_OFF}` (the CL-RRT no longer keeps a margin "
        "from the other vehicles' predictions) beside the default.",
        "",
        *(parts["d"] if d["margin_off_runs"] else
          [*parts["d"], "", "**The margin-off runs are missing: the claim is untested.**"]),
        "",
        *deviations_markdown(base.scenario, factor),
        "",
        "## All metrics",
        "",
        base.markdown(),
        c3.markdown(),
    ]
    return "\n".join(lines) + "\n"
