"""Strategy comparisons over seeds and the paper's Sect. 4 experiments.

:func:`compare` runs every (strategy, seed) mission of one scenario in worker
processes and gathers what the comparison figure and tables need;
:func:`paper_report` runs ``paper`` and ``paper-center3x`` and sets our
figures beside the paper's claims (Figs. 8-10 and the centre-vertex result).
Confidence intervals are Student-t 95 % intervals over seeds; the centre
vertex's tour-vs-adaptive difference uses the paired seeds (same gusts).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from windward.scenario import Scenario

__all__ = ["RunDigest", "Comparison", "compare", "mean_ci", "paired_diff_ci", "paper_report"]


SUMMARY_METRICS = (
    "mean_target_uncertainty",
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
    from windward.mission import run_mission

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


def mean_ci(values: Sequence[float], level: float = 0.95) -> tuple[float, float, float]:
    """Mean and Student-t confidence interval (mean, low, high) of ``values``."""
    from scipy import stats

    x = np.asarray([v for v in values if v is not None and np.isfinite(v)], dtype=float)
    if len(x) == 0:
        return (math.nan, math.nan, math.nan)
    m = float(x.mean())
    if len(x) < 2 or np.all(x == x[0]):
        return (m, m, m)
    half = float(stats.t.ppf(0.5 + level / 2, len(x) - 1) * x.std(ddof=1) / math.sqrt(len(x)))
    return (m, m - half, m + half)


def paired_diff_ci(a: Sequence[float], b: Sequence[float], level: float = 0.95):
    """Mean and CI of the paired differences a - b (same seeds)."""
    return mean_ci(np.asarray(a, float) - np.asarray(b, float), level)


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
                cells.append(_fmt_ci(v["mean"], v["ci_low"], v["ci_high"]))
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


def _fmt_ci(m, lo, hi) -> str:
    if not np.isfinite(m):
        return "n/a"
    if lo == hi:
        return f"{m:.3g}"
    return f"{m:.3g} [{lo:.3g}, {hi:.3g}]"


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
    from scipy import stats

    from windward.plots import plt

    fig, ax = plt.subplots(figsize=(7, 3.6), constrained_layout=True)
    for s in comp.runs:
        t, series = comp.target_uncertainty_runs(s, target)
        m = series.mean(axis=0)
        k = len(series)
        if k > 1:
            half = stats.t.ppf(0.975, k - 1) * series.std(axis=0, ddof=1) / math.sqrt(k)
            ax.fill_between(t, m - half, m + half, alpha=0.25)
        ax.plot(t, m, lw=1.5, label=f"{s} (n={k})")
    ax.set_xlabel("time (s)")
    what = "mean over targets" if target is None else f"target {target}"
    ax.set_ylabel(rf"trace($\Sigma_D$), {what} (N$^2$)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title or f"{comp.scenario.name}: uncertainty per target, mean and 95 % band")
    return fig


def write_comparison(comp: Comparison, out_dir: Path) -> None:
    """comparison.png, comparison.md and comparison.json under ``out_dir``."""
    from windward import plots, rundir

    out_dir.mkdir(parents=True, exist_ok=True)
    plots.save(comparison_figure(comp), out_dir / "comparison.png")
    (out_dir / "comparison.md").write_text(comp.markdown(), encoding="utf-8")
    rundir.write_json(
        out_dir / "comparison.json",
        {
            "scenario": comp.scenario.name,
            "table": comp.table(),
            "runs": [r.summary for runs in comp.runs.values() for r in runs],
        },
    )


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
    from windward import plots, rundir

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
    tour_c = [_per_target(r, ci) for r in c3.runs["tour"]]
    adapt_c = [_per_target(r, ci) for r in c3.runs["adaptive"]]
    d, dlo, dhi = paired_diff_ci(tour_c, adapt_c)
    tm = mean_ci(tour_c)
    am = mean_ci(adapt_c)
    reduction = d / tm[0] if tm[0] else math.nan
    res["b_centre_vertex"] = {
        "target_index": ci,
        "target_name": c3.scenario.targets[ci].name,
        "tour": {"mean": tm[0], "ci_low": tm[1], "ci_high": tm[2]},
        "adaptive": {"mean": am[0], "ci_low": am[1], "ci_high": am[2]},
        "difference_tour_minus_adaptive": {"mean": d, "ci_low": dlo, "ci_high": dhi},
        "reduction": reduction,
        "paper": {"tour": 2.367, "adaptive": 1.635, "reduction": 0.31},
        "target": ">= 31 % reduction, 95 % CI of the difference excluding zero",
        "met": bool(reduction >= 0.31 and dlo > 0),
    }
    first = base.metric("adaptive", "edge_cost_error_first")
    last = base.metric("adaptive", "edge_cost_error_last")
    ratio_err = mean_ci(np.asarray(last, float) / np.asarray(first, float))
    res["c_edge_cost_error"] = {
        "first": dict(zip(("mean", "ci_low", "ci_high"), mean_ci(first), strict=True)),
        "last": dict(zip(("mean", "ci_low", "ci_high"), mean_ci(last), strict=True)),
        "last_over_first": dict(zip(("mean", "ci_low", "ci_high"), ratio_err, strict=True)),
        "target": "last <= 50 % of first",
        "met": bool(ratio_err[0] <= 0.5),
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
    res["speed"] = {"real_time_factor": dict(zip(("mean", "ci_low", "ci_high"), mean_ci(rtf),
                                                   strict=True)),
                    "target": ">= 50x real time (see BENCHMARKS.md for the one-core figure)"}
    out_dir.mkdir(parents=True, exist_ok=True)
    plots.save(comparison_figure(base, title="paper: Fig. 9, mean uncertainty per target"),
               out_dir / "fig9_paper.png")
    plots.save(comparison_figure(c3, target=ci, title=f"paper-center3x: target {ci} (centre)"),
               out_dir / "fig9_center3x_centre_vertex.png")
    rundir.write_json(out_dir / "paper_results.json", res)
    (out_dir / "report.md").write_text(_report_markdown(res, base, c3), encoding="utf-8")
    return res


def paired_ratio(comp: Comparison, a: str, b: str, metric: str) -> dict:
    """Mean and CI of the per-seed ratio a / b of a metric (seeds paired)."""
    x = np.asarray(comp.metric(a, metric), float)
    y = np.asarray(comp.metric(b, metric), float)
    m, lo, hi = mean_ci(x / y)
    return {"mean": m, "ci_low": lo, "ci_high": hi}


def _per_target(run: RunDigest, j: int) -> float:
    return float(run.summary["per_target_mean_uncertainty"][j])


def _triple(v: dict) -> tuple[float, float, float]:
    return (v["mean"], v["ci_low"], v["ci_high"])


def _verdict(ok: bool) -> str:
    return "**met**" if ok else "**not met**"


def _report_markdown(res: dict, base: Comparison, c3: Comparison) -> str:
    a, b, c, d = (res[k] for k in ("a_mean_target_uncertainty", "b_centre_vertex",
                                    "c_edge_cost_error", "d_separation"))
    n = len(next(iter(base.runs.values())))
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
        lines.append(f"| {s} | {_fmt_ci(v['mean'], v['ci_low'], v['ci_high'])} |")
    rt, rr = a["adaptive_over_tour"], a["adaptive_over_random"]
    lines += [
        "",
        f"adaptive / tour = {_fmt_ci(rt['mean'], rt['ci_low'], rt['ci_high'])}, "
        f"adaptive / random = {_fmt_ci(rr['mean'], rr['ci_low'], rr['ci_high'])}. "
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
        f"| tour | 2.367 | {_fmt_ci(*_triple(b['tour']))} |",
        f"| adaptive | 1.635 | {_fmt_ci(*_triple(b['adaptive']))} |",
        f"| reduction | 31 % | {100 * b['reduction']:.1f} % |",
        "",
        "Paired difference tour - adaptive: "
        + _fmt_ci(*(b["difference_tour_minus_adaptive"][k] for k in ("mean", "ci_low", "ci_high")))
        + f". Target ({b['target']}): {_verdict(b['met'])}.",
        "",
        "![centre vertex](fig9_center3x_centre_vertex.png)",
        "",
        "## (c) Edge cost error falls over routing iterations (Fig. 8)",
        "",
        f"adaptive on paper: first {c['first']['mean']:.3g}, last {c['last']['mean']:.3g}, "
        f"last / first = {_fmt_ci(*c['last_over_first'].values())}. "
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
