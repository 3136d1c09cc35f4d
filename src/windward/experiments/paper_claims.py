"""The paper's Sect. 4 claims (a), (b) and (d), measured fairly (issue 13).

(a) adaptive vs tour vs random on four summary metrics: the time mean of the
mean target uncertainty (Fig. 9), the steady mean after the warm-up, the worst
target's time mean, and the longest time any target went unvisited, each with a
Student-t 95 % interval over seeds and the paired (by seed) ratios adaptive /
tour and adaptive / random, and the paired difference adaptive - random. The
tour baseline's evenness (visits per target, longest gap over the mean revisit
interval) is reported beside it.

(b) the centre vertex of ``paper-center3x``: the per-seed reduction
1 - adaptive / tour with its interval, worded consistent or not consistent
with the paper's 31 %.

(d) the separation claim tested on the routes alone: the same missions with
the CL-RRT's vehicle separation margin off (``planning.clrrt.separation_m = 0``)
beside the default, the smallest separation and the collisions, and which
mechanism keeps the vehicles apart.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

import numpy as np

from windward.experiments.stats import ci_dict, format_ci, paired_by_seed

__all__ = ["A_METRICS", "run_metric", "paired", "claim_a", "claim_b", "claim_d",
           "tour_evenness", "claims_markdown", "SEPARATION_OFF"]

#: The (a) metrics: summary key (or derived name) -> label in the report.
A_METRICS = {
    "mean_target_uncertainty": "mean trace(Sigma_D) (N^2)",
    "steady_mean_target_uncertainty": "steady mean after the warm-up (N^2)",
    "worst_target_mean_uncertainty": "worst target's mean (N^2)",
    "longest_gap_s": "longest gap of any target (s)",
}
#: The override that turns the CL-RRT's vehicle separation margin off (claim (d)).
SEPARATION_OFF = "planning.clrrt.separation_m=0"
#: The paper's centre-vertex reduction (tour 2.367 -> adaptive 1.635).
PAPER_REDUCTION = 0.31


def run_metric(summary: Mapping, name: str) -> float | None:
    """One run's value of an (a) metric: a summary key, or ``longest_gap_s`` = the max of
    ``per_target_longest_gap_s``; None when the run has no value (a run no longer than
    the warm-up has no steady mean)."""
    if name == "longest_gap_s":
        gaps = summary.get("per_target_longest_gap_s")
        return None if not gaps else float(max(gaps))
    v = summary.get(name)
    return None if v is None else float(v)


def _by_seed(comp, strategy: str, fn: Callable[[Mapping], float | None]) -> dict[int, float]:
    out = {}
    for r in comp.runs.get(strategy, []):
        v = fn(r.summary)
        if v is not None and math.isfinite(v):
            out[int(r.seed)] = v
    return out


def paired(comp, a: str, b: str, fn: Callable[[Mapping], float | None]) -> dict:
    """Paired (by seed) ratio a / b and difference a - b of a per-run value, with CIs.

    Returns
    -------
    dict
        ``ratio`` and ``difference``: {mean, ci_low, ci_high, n} over the seeds both have.
    """
    x, y = _by_seed(comp, a, fn), _by_seed(comp, b, fn)
    # a zero denominator gives NaN, which ci_dict leaves out (n counts what is left)
    return {"ratio": ci_dict(paired_by_seed(x, y, "ratio")),
            "difference": ci_dict(paired_by_seed(x, y, "difference"))}


def tour_evenness(comp, strategy: str = "tour") -> dict:
    """Per run of ``strategy``: the largest relative deviation of a target's visits from the
    mean visits per target, and the longest gap over the mean revisit interval
    (duration x m / visits); the issue's targets are <= 25 % and <= 1.6."""
    dev, ratio = [], []
    for r in comp.runs.get(strategy, []):
        s = r.summary
        v = np.asarray(s.get("per_target_visits") or [], float)
        if len(v) == 0 or v.sum() == 0:
            continue
        dev.append(float(np.max(np.abs(v - v.mean())) / v.mean()))
        interval = s["sim_time_s"] * len(v) / v.sum()
        ratio.append(float(max(s["per_target_longest_gap_s"])) / interval)
    return {"visits_max_deviation": ci_dict(dev), "gap_over_mean_interval": ci_dict(ratio),
            "visits_max_deviation_worst": max(dev, default=math.nan),
            "gap_over_mean_interval_worst": max(ratio, default=math.nan),
            "target": "visits per target within +-25 %; longest gap <= 1.6 x the mean "
                      "revisit interval"}


def claim_a(comp) -> dict:
    """Claim (a) on the ``paper`` comparison (adaptive, tour, random)."""
    out: dict = {"metrics": {}}
    strategies = list(comp.runs)
    for name in A_METRICS:
        def fn(s, name=name):
            return run_metric(s, name)
        entry = {"per_strategy": {s: ci_dict(list(_by_seed(comp, s, fn).values()))
                                  for s in strategies}}
        for b in ("tour", "random"):
            if "adaptive" in comp.runs and b in comp.runs:
                entry[f"adaptive_vs_{b}"] = paired(comp, "adaptive", b, fn)
        out["metrics"][name] = entry
    mean_ratio = out["metrics"]["mean_target_uncertainty"].get("adaptive_vs_tour", {})
    worst = out["metrics"]["worst_target_mean_uncertainty"].get("adaptive_vs_random", {})
    r = mean_ratio.get("ratio", ci_dict([]))
    d = worst.get("difference", ci_dict([]))
    out["comparable_to_tour"] = {
        "target": "adaptive / tour mean ratio within [0.9, 1.1]",
        "ratio": r, "met": bool(0.9 <= r["mean"] <= 1.1),
    }
    out["better_than_random_worst_target"] = {
        "target": "worst target: 95 % CI of the paired difference adaptive - random below 0",
        "difference": d, "met": bool(d["ci_high"] < 0),
    }
    if "tour" in comp.runs:
        out["tour_evenness"] = tour_evenness(comp)
    return out


def claim_b(c3, centre: int) -> dict:
    """Claim (b): the centre vertex's time-mean uncertainty, tour vs adaptive, by seed."""
    def fn(s):
        return float(s["per_target_mean_uncertainty"][centre])
    tour, adapt = _by_seed(c3, "tour", fn), _by_seed(c3, "adaptive", fn)
    seeds = sorted(set(tour) & set(adapt))
    red = ci_dict([1 - adapt[k] / tour[k] for k in seeds])
    inside = bool(red["ci_low"] <= PAPER_REDUCTION <= red["ci_high"])
    return {
        "tour": ci_dict([tour[k] for k in seeds]), "adaptive": ci_dict([adapt[k] for k in seeds]),
        "difference_tour_minus_adaptive": ci_dict([tour[k] - adapt[k] for k in seeds]),
        "reduction": red, "paper_reduction": PAPER_REDUCTION,
        "consistent_with_paper": inside,
        "wording": ("consistent with" if inside else "not consistent with")
        + " the paper's 31 % (its 95 % CI "
        + ("contains" if inside else "excludes") + " 0.31)",
    }


def claim_d(default: Mapping, off: Mapping, radius_m: float) -> dict:
    """Claim (d): vehicle separation with the CL-RRT margin (``default``) and without
    (``off``: comparisons with ``planning.clrrt.separation_m = 0``), by strategy.

    Parameters
    ----------
    default, off : mapping of label -> Comparison
    radius_m : float
        Vehicle radius (m); two radii is contact.
    """
    rows = {}
    for setting, comps in (("default", default), ("separation_m=0", off)):
        for label, comp in comps.items():
            for s in comp.runs:
                seps = [v for v in comp.metric(s, "min_vehicle_separation") if v is not None]
                rows[f"{label}/{s} ({setting})"] = {
                    "setting": setting, "strategy": s,
                    "min_vehicle_separation": float(min(seps)) if seps else math.nan,
                    "mean_min_separation": ci_dict(seps),
                    "runs_in_contact": int(sum(v < 2 * radius_m for v in seps)),
                    "runs": len(seps),
                    "collisions_total": int(np.sum(comp.metric(s, "collisions"))),
                }
    def worst(setting, strategy):
        vals = [r["min_vehicle_separation"] for r in rows.values()
                if r["setting"] == setting and r["strategy"] == strategy]
        return min(vals, default=math.nan)
    off_adapt, off_tour = worst("separation_m=0", "adaptive"), worst("separation_m=0", "tour")
    routes_alone = bool(off_adapt >= 2 * radius_m)
    return {
        "rows": rows, "two_radii": 2 * radius_m,
        "min_separation_adaptive_margin_off": off_adapt,
        "min_separation_tour_margin_off": off_tour,
        "routes_keep_apart": routes_alone,
        "target": "adaptive routes alone (margin off): min separation >= 2 radii",
        "met": routes_alone,
        "mechanism": _mechanism(rows, radius_m, routes_alone, off_tour),
    }


def _mechanism(rows, radius_m, routes_alone, off_tour) -> str:
    with_margin = [r["min_vehicle_separation"] for r in rows.values()
                   if r["setting"] == "default"]
    margin_ok = bool(with_margin) and min(with_margin) >= 2 * radius_m
    if routes_alone:
        text = ("With the CL-RRT margin off the adaptive vehicles still never touched: their "
                "routes (vertex-disjoint, re-planned at every event) keep them apart")
        if off_tour >= 2 * radius_m:
            text += (", but so does the even tour, which uses no router, so the spacing in "
                     "time of any well-spread strategy suffices here")
        return text + "."
    text = ("With the CL-RRT margin off the adaptive vehicles came within two radii: the "
            "routes alone do not keep them apart")
    if margin_ok:
        text += "; the CL-RRT's separation margin (not in the paper) does"
    return text + "."


def _row(label: str, v: dict) -> str:
    return f"| {label} | {format_ci(v['mean'], v['ci_low'], v['ci_high'])} |"


def claims_markdown(a: dict, b: dict, d: dict, centre_name: str) -> dict[str, list[str]]:
    """The report's sections (a), (b) and (d) as markdown lines, by section key."""
    strategies = list(next(iter(a["metrics"].values()))["per_strategy"])
    la = ["| metric | " + " | ".join(strategies) + " | adaptive / tour | adaptive / random "
          "| adaptive - random |", "|---|" + "---|" * (len(strategies) + 3)]
    for name, label in A_METRICS.items():
        e = a["metrics"][name]
        cells = [format_ci(*_t(e["per_strategy"][s])) for s in strategies]
        for key in ("adaptive_vs_tour", "adaptive_vs_random"):
            cells.append(format_ci(*_t(e[key]["ratio"])) if key in e else "n/a")
        rnd = e.get("adaptive_vs_random")
        cells.append(format_ci(*_t(rnd["difference"])) if rnd else "n/a")
        la.append(f"| {label} | " + " | ".join(cells) + " |")
    ct, br = a["comparable_to_tour"], a["better_than_random_worst_target"]
    la += ["", f"Adaptive comparable to the even tour ({ct['target']}): "
           f"{_verdict(ct['met'])} (ratio {format_ci(*_t(ct['ratio']))}).",
           f"Adaptive better than random on the worst target ({br['target']}): "
           f"{_verdict(br['met'])} (difference {format_ci(*_t(br['difference']))} N^2)."]
    ev = a.get("tour_evenness")
    if ev:
        la += ["", "The tour baseline's evenness, per run ({}): largest deviation of a "
               "target's visits from the mean {} (worst run {:.1%}); longest gap / mean "
               "revisit interval {} (worst run {:.2f}).".format(
                   ev["target"], _percent(ev["visits_max_deviation"]),
                   ev["visits_max_deviation_worst"], format_ci(*_t(ev["gap_over_mean_interval"])),
                   ev["gap_over_mean_interval_worst"])]
    lb = [f"Centre vertex: {centre_name}.", "", "| | paper | ours |", "|---|---|---|",
          f"| tour | 2.367 | {format_ci(*_t(b['tour']))} |",
          f"| adaptive | 1.635 | {format_ci(*_t(b['adaptive']))} |",
          f"| reduction 1 - adaptive / tour | 31 % | {_percent(b['reduction'])} |",
          "", "Paired difference tour - adaptive: "
          f"{format_ci(*_t(b['difference_tour_minus_adaptive']))} N^2. The reduction is "
          f"**{b['wording']}**."]
    ld = ["| runs | min separation (m) | mean of the runs' minima (m) | runs within 2 radii "
          "| obstacle collisions |", "|---|---|---|---|---|"]
    for k, r in d["rows"].items():
        ld.append(f"| {k} | {r['min_vehicle_separation']:.3g} | "
                  f"{format_ci(*_t(r['mean_min_separation']))} | {r['runs_in_contact']} of "
                  f"{r['runs']} | {r['collisions_total']} |")
    ld += ["", f"Two radii = {d['two_radii']:.3g} m. Target ({d['target']}): "
           f"{_verdict(d['met'])}. {d['mechanism']}"]
    return {"a": la, "b": lb, "d": ld}


def _percent(v: dict) -> str:
    """A fraction's mean [CI] in per cent."""
    if not math.isfinite(v["mean"]):
        return "n/a"
    return f"{100 * v['mean']:.1f} % [{100 * v['ci_low']:.1f}, {100 * v['ci_high']:.1f}] %"


def _t(v: dict) -> tuple[float, float, float]:
    return (v["mean"], v["ci_low"], v["ci_high"])


def _verdict(ok: bool) -> str:
    return "**met**" if ok else "**not met**"
