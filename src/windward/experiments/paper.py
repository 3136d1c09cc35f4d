"""The paper's Sect. 4 experiments, reproduced: our figures beside its claims.

:func:`paper_report` takes the comparisons of ``paper`` (adaptive, tour,
random) and ``paper-center3x`` (adaptive, tour) and writes ``report.md`` and
``paper_results.json``: (a) mean target uncertainty (Fig. 9), (b) the centre
vertex with 3x faster uncertainty growth (tour vs adaptive, paired by seed;
the paper's 31 % reduction), (c) the edge cost error falling over routing
iterations (Fig. 8), (d) vehicle separation (Fig. 10), and the speed.
Intervals are Student-t 95 % over seeds (:mod:`windward.experiments.stats`).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from windward.experiments.compare import Comparison, RunDigest, comparison_figure
from windward.experiments.stats import format_ci, mean_ci, paired_diff_ci
from windward.scenario import Scenario

__all__ = ["centre_target", "paper_report", "paired_ratio", "PAPER_STRATEGIES"]

PAPER_STRATEGIES = {"paper": ("adaptive", "tour", "random"), "paper-center3x": ("adaptive", "tour")}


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
    save(comparison_figure(base, title="paper: Fig. 9, mean uncertainty per target"),
               out_dir / "fig9_paper.png")
    save(comparison_figure(c3, target=ci, title=f"paper-center3x: target {ci} (centre)"),
               out_dir / "fig9_center3x_centre_vertex.png")
    write_json(out_dir / "paper_results.json", res)
    write_atomic(out_dir / "report.md", _report_markdown(res, base, c3))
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
        lines.append(f"| {s} | {format_ci(v['mean'], v['ci_low'], v['ci_high'])} |")
    rt, rr = a["adaptive_over_tour"], a["adaptive_over_random"]
    lines += [
        "",
        f"adaptive / tour = {format_ci(rt['mean'], rt['ci_low'], rt['ci_high'])}, "
        f"adaptive / random = {format_ci(rr['mean'], rr['ci_low'], rr['ci_high'])}. "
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
        f"| tour | 2.367 | {format_ci(*_triple(b['tour']))} |",
        f"| adaptive | 1.635 | {format_ci(*_triple(b['adaptive']))} |",
        f"| reduction | 31 % | {100 * b['reduction']:.1f} % |",
        "",
        "Paired difference tour - adaptive: "
        + format_ci(*_triple(b["difference_tour_minus_adaptive"]))
        + f". Target ({b['target']}): {_verdict(b['met'])}.",
        "",
        "![centre vertex](fig9_center3x_centre_vertex.png)",
        "",
        "## (c) Edge cost error falls over routing iterations (Fig. 8)",
        "",
        f"adaptive on paper: first {c['first']['mean']:.3g}, last {c['last']['mean']:.3g}, "
        f"last / first = {format_ci(*c['last_over_first'].values())}. "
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
