"""Statistics of the comparisons against SciPy's own interval routines."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from windward import load_scenario
from windward.experiments import (
    Comparison,
    RunDigest,
    centre_target,
    mean_ci,
    paired_diff_ci,
)


def test_mean_ci_matches_scipy_t_interval():
    x = np.random.default_rng(0).normal(3.0, 2.0, size=12)
    m, lo, hi = mean_ci(x)
    ref = stats.t.interval(0.95, len(x) - 1, loc=x.mean(), scale=stats.sem(x))
    assert m == pytest.approx(x.mean())
    assert (lo, hi) == pytest.approx(ref)


def test_paired_ci_is_one_sample_interval_of_differences():
    rng = np.random.default_rng(1)
    a = rng.normal(2.0, 1.0, 10)
    b = a - 0.5 + rng.normal(0, 0.1, 10)
    res = stats.ttest_rel(a, b).confidence_interval(0.95)
    _, lo, hi = paired_diff_ci(a, b)
    assert (lo, hi) == pytest.approx((res.low, res.high))


def test_mean_ci_degenerate_inputs():
    assert mean_ci([2.0, 2.0, 2.0]) == (2.0, 2.0, 2.0)
    assert np.isnan(mean_ci([])[0])
    assert mean_ci([1.0, None, 3.0])[0] == pytest.approx(2.0)


def test_centre_target_is_the_target_in_the_fast_region():
    s = load_scenario("paper-center3x")
    j = centre_target(s)
    assert s.targets[j].name == "centre"
    r = s.belief.process_noise_regions[0].rect
    assert r.contains(*s.targets[j].position)


def _ci(values) -> tuple[float, float, float]:
    """Oracle of a reported interval: mean and 95 % Student-t interval from SciPy; all-equal
    values (no spread) give the documented degenerate (m, m, m)."""
    x = np.asarray(values, float)
    if np.all(x == x[0]):
        return (float(x[0]),) * 3
    lo, hi = stats.t.interval(0.95, len(x) - 1, loc=x.mean(), scale=stats.sem(x))
    return float(x.mean()), float(lo), float(hi)


def _triple(d: dict) -> tuple[float, float, float]:
    return (d["mean"], d["ci_low"], d["ci_high"])


def _by_seed(comp, strategy: str, key: str) -> dict[int, float]:
    """One summary value per seed, keyed by the seed the run reports (not by list order)."""
    return {r.summary["seed"]: r.summary[key] for r in comp.runs[strategy]}


SEEDS = [0, 1, 2, 3]


# Cases of drawn results: (adaptive level, random level, adaptive's centre reduction per
# seed, adaptive separation with the margin off ok, adaptive edge error shrinks < 40 %) and
# the verdicts they are built to give: (a) comparable to the tour, (a) better than random
# on the worst target, (b) consistent with 31 %, (c), (d). Each verdict flips in some case,
# so a condition read the wrong way round (or dropped) shows.
CASES = {
    "all met": (1.0, 1.6, [0.28, 0.33, 0.30, 0.32], True, True,
                (True, True, True, True, True)),
    "adaptive far, random better, small reduction, contact": (
        1.3, 0.7, [0.05, 0.07, 0.06, 0.04], False, False, (False, False, False, False, False)),
    "random close, large reduction": (
        0.95, 0.6, [0.60, 0.65, 0.62, 0.66], True, True, (True, False, False, True, True)),
    "comparable, no shrink, contact": (1.05, 2.0, [0.25, 0.35, 0.31, 0.29], False, False,
                                       (True, True, True, False, False)),
}


def _summary(s, seed, level, rng, scenario, sep_ok, shrinks):
    """A drawn summary of one run (strategy ``s``) at uncertainty level ``level``."""
    m, radius = len(scenario.targets), scenario.vehicle.radius_m
    method = s == "adaptive"
    per_target = level * rng.uniform(0.8, 1.25, m)
    first = rng.uniform(2.0, 4.0)
    visits = rng.integers(20, 40, m)
    return {
        "strategy": s, "seed": seed,
        "mean_target_uncertainty": float(per_target.mean()),
        "per_target_mean_uncertainty": per_target.tolist(),
        "steady_mean_target_uncertainty": float(per_target.mean() * rng.uniform(0.6, 0.9)),
        "worst_target_mean_uncertainty": float(per_target.max()),
        "per_target_visits": visits.tolist(),
        "per_target_longest_gap_s": rng.uniform(15.0, 60.0, m).tolist(),
        "sim_time_s": 600.0,
        "edge_cost_error_first": first,
        "edge_cost_error_last": first * (rng.uniform(0.1, 0.4) if method and shrinks
                                         else rng.uniform(0.6, 0.9)),
        "min_vehicle_separation": rng.uniform(2 * radius, 3.0) if sep_ok
        else rng.uniform(0.05, 2 * radius),
        "mean_tracking_error": rng.uniform(0.01, 0.1),
        "collisions": int(rng.integers(0, 3)),
        "fallbacks": int(rng.integers(0, 5)),
        "routing_iterations": int(rng.integers(5, 15)),
        "visits": int(visits.sum()),
        "real_time_factor": rng.uniform(40.0, 80.0),
    }


def _synthetic_comparison(name: str, strategies, case: tuple, rng, margin_off=False):
    """A Comparison of ``name`` whose runs carry drawn summaries (no missions are flown).

    The uncertainties of a strategy are its level (tour 1, the others from ``case``) times
    uniform noise; every other number is drawn per run, so seeds differ and no pairing or
    ratio is degenerate. On ``paper-center3x`` adaptive's centre value is the tour's times
    1 - the case's reduction. Separation is drawn ok except for adaptive runs with the
    margin off in a case that says otherwise.
    """
    adaptive_level, random_level, reduction, sep_off_ok, shrinks, _ = case
    level = {"adaptive": adaptive_level, "tour": 1.0, "random": random_level}
    scenario = load_scenario(name, ["planning.clrrt.separation_m=0"] if margin_off else [])
    j = [t.name for t in scenario.targets].index("centre")
    comp = Comparison(scenario)
    t = np.linspace(0.0, 20.0, 21)
    for seed in SEEDS:
        for s in strategies:
            sep_ok = sep_off_ok or not (margin_off and s == "adaptive")
            summary = _summary(s, seed, level[s], rng, scenario, sep_ok, shrinks)
            if name == "paper-center3x" and s == "adaptive":
                tour_c = comp.runs["tour"][-1].summary["per_target_mean_uncertainty"][j]
                summary["per_target_mean_uncertainty"][j] = tour_c * (1 - reduction[seed])
            series = level[s] * rng.uniform(0.5, 3.0, (len(t), len(scenario.targets)))
            comp.runs.setdefault(s, []).append(
                RunDigest(s, seed, summary, t, series, rng.uniform(0, 3, 5)))
    return comp


@pytest.mark.parametrize("case", list(CASES))
def test_paper_report_numbers_recomputed_from_the_run_summaries(case, tmp_path):
    import json

    from windward.experiments import paper_report

    rng = np.random.default_rng(7)
    c3 = _synthetic_comparison("paper-center3x", ["tour", "adaptive"], CASES[case], rng)
    base = _synthetic_comparison("paper", ["adaptive", "tour", "random"], CASES[case], rng)
    off = _synthetic_comparison("paper", ["adaptive", "tour"], CASES[case], rng, True)
    comps = {"paper": base, "paper-center3x": c3, "paper-separation0": off}
    res = paper_report(comps, tmp_path)
    assert json.loads((tmp_path / "paper_results.json").read_text()) == json.loads(
        json.dumps(res))  # the file holds what was returned
    seeds = SEEDS
    want = CASES[case][-1]

    # (a) four metrics: per-strategy intervals, paired ratios and differences
    a = res["a_uncertainty"]
    for key in ("mean_target_uncertainty", "steady_mean_target_uncertainty",
                "worst_target_mean_uncertainty", "longest_gap_s"):
        if key == "longest_gap_s":
            val = {s: {r.seed: max(r.summary["per_target_longest_gap_s"]) for r in base.runs[s]}
                   for s in base.runs}
        else:
            val = {s: _by_seed(base, s, key) for s in base.runs}
        e = a["metrics"][key]
        for s in base.runs:
            assert _triple(e["per_strategy"][s]) == pytest.approx(_ci(list(val[s].values())))
        for b in ("tour", "random"):
            ratio = [val["adaptive"][k] / val[b][k] for k in seeds]
            diff = [val["adaptive"][k] - val[b][k] for k in seeds]
            assert _triple(e[f"adaptive_vs_{b}"]["ratio"]) == pytest.approx(_ci(ratio))
            assert _triple(e[f"adaptive_vs_{b}"]["difference"]) == pytest.approx(_ci(diff))
    mu = {s: _by_seed(base, s, "mean_target_uncertainty") for s in base.runs}
    ratio = np.mean([mu["adaptive"][k] / mu["tour"][k] for k in seeds])
    assert a["comparable_to_tour"]["met"] == (0.9 <= ratio <= 1.1) == want[0]
    worst = {s: _by_seed(base, s, "worst_target_mean_uncertainty") for s in base.runs}
    high = _ci([worst["adaptive"][k] - worst["random"][k] for k in seeds])[2]
    assert a["better_than_random_worst_target"]["met"] == (high < 0) == want[1]
    assert a["met"] == (want[0] and want[1])
    # the tour's evenness: visits' largest relative deviation, longest gap / mean interval
    dev, gap = [], []
    for r in base.runs["tour"]:
        v = np.array(r.summary["per_target_visits"], float)
        dev.append(np.max(np.abs(v - v.mean())) / v.mean())
        gap.append(max(r.summary["per_target_longest_gap_s"]) / (600.0 * len(v) / v.sum()))
    ev = a["tour_evenness"]
    assert _triple(ev["visits_max_deviation"]) == pytest.approx(_ci(dev))
    assert _triple(ev["gap_over_mean_interval"]) == pytest.approx(_ci(gap))

    # (b) the centre target of paper-center3x: per-seed reduction 1 - adaptive / tour
    b = res["b_centre_vertex"]
    names = [t.name for t in c3.scenario.targets]
    j = names.index("centre")
    assert (b["target_index"], b["target_name"]) == (j, "centre")
    tour = {k: v[j] for k, v in _by_seed(c3, "tour", "per_target_mean_uncertainty").items()}
    adapt = {k: v[j] for k, v in _by_seed(c3, "adaptive", "per_target_mean_uncertainty").items()}
    assert _triple(b["tour"]) == pytest.approx(_ci(list(tour.values())))
    assert _triple(b["adaptive"]) == pytest.approx(_ci(list(adapt.values())))
    assert _triple(b["difference_tour_minus_adaptive"]) == pytest.approx(
        _ci([tour[k] - adapt[k] for k in seeds]))
    red = _ci([1 - adapt[k] / tour[k] for k in seeds])
    assert _triple(b["reduction"]) == pytest.approx(red)
    assert b["consistent_with_paper"] == (red[1] <= 0.31 <= red[2]) == want[2]
    assert b["wording"].startswith("consistent" if want[2] else "not consistent")

    # (c) edge cost error of adaptive on paper, last over first per seed
    c = res["c_edge_cost_error"]
    first = _by_seed(base, "adaptive", "edge_cost_error_first")
    last = _by_seed(base, "adaptive", "edge_cost_error_last")
    shrink = [last[k] / first[k] for k in seeds]
    assert _triple(c["first"]) == pytest.approx(_ci(list(first.values())))
    assert _triple(c["last"]) == pytest.approx(_ci(list(last.values())))
    assert _triple(c["last_over_first"]) == pytest.approx(_ci(shrink))
    assert c["met"] == (np.mean(shrink) <= 0.5) == want[3]

    # (d) separation with the margin on (both scenarios) and off (paper: adaptive, tour)
    d = res["d_separation"]
    radius = base.scenario.vehicle.radius_m
    assert d["two_radii"] == pytest.approx(2 * radius)
    expected_rows = {f"{n}/{s} (default)": comps[n].runs[s] for n in ("paper", "paper-center3x")
                     for s in comps[n].runs}
    expected_rows |= {f"paper/{s} (separation_m=0)": off.runs[s] for s in off.runs}
    assert set(d["rows"]) == set(expected_rows)
    for key, runs in expected_rows.items():
        seps = [r.summary["min_vehicle_separation"] for r in runs]
        row = d["rows"][key]
        assert row["min_vehicle_separation"] == pytest.approx(min(seps))
        assert row["runs_in_contact"] == sum(x < 2 * radius for x in seps)
        assert row["collisions_total"] == sum(r.summary["collisions"] for r in runs)
    off_min = min(r.summary["min_vehicle_separation"] for r in off.runs["adaptive"])
    assert d["min_separation_adaptive_margin_off"] == pytest.approx(off_min)
    assert d["met"] == (off_min >= 2 * radius) == want[4]
    assert d["mechanism"].startswith("With the CL-RRT margin off the adaptive vehicles "
                                     + ("still never" if want[4] else "came within"))
    # a margin-off comparison that kept the margin is refused
    comps["paper-separation0"] = _synthetic_comparison("paper", ["adaptive"], CASES[case], rng)
    with pytest.raises(ValueError, match="separation_m"):
        paper_report(comps, tmp_path / "refused")
    report = (tmp_path / "report.md").read_text()
    assert "## Deviations from the paper" in report and "nu_k ~ N(0, Sigma_D)" in report


def test_paper_report_says_when_the_margin_off_runs_are_missing(tmp_path):
    from windward.experiments import paper_report

    rng = np.random.default_rng(3)
    case = CASES["all met"]
    comps = {"paper-center3x": _synthetic_comparison("paper-center3x", ["tour", "adaptive"],
                                                     case, rng),
             "paper": _synthetic_comparison("paper", ["adaptive", "tour", "random"], case, rng)}
    res = paper_report(comps, tmp_path)
    assert res["d_separation"]["margin_off_runs"] is False and not res["d_separation"]["met"]
    assert "margin-off runs are missing" in (tmp_path / "report.md").read_text()


def test_worst_target_verdict_needs_the_whole_interval_below_zero():
    """Hand-made worst-target values: adaptive - random = -0.1, 0.2, -0.3, 0.05 by seed, a
    negative mean (-0.0375) whose 95 % interval spans 0, so "better than random" is not met;
    shifting adaptive down by 0.4 puts the whole interval below 0."""
    from windward.experiments.paper_claims import claim_a

    def comparison(adaptive):
        comp = Comparison(load_scenario("paper"))
        values = {"adaptive": adaptive, "tour": [1.0] * 4, "random": [1.1, 1.0, 1.2, 1.25]}
        for s, vals in values.items():
            for seed, v in enumerate(vals):
                summary = {"seed": seed, "mean_target_uncertainty": 1.0 + 0.01 * seed,
                           "worst_target_mean_uncertainty": v}
                comp.runs.setdefault(s, []).append(RunDigest(s, seed, summary, None, None, None))
        return comp

    adaptive = [1.0, 1.2, 0.9, 1.3]
    verdict = claim_a(comparison(adaptive))["better_than_random_worst_target"]
    assert verdict["difference"]["mean"] == pytest.approx(-0.0375)
    assert verdict["difference"]["ci_low"] < 0 < verdict["difference"]["ci_high"]
    assert not verdict["met"]
    assert claim_a(comparison([v - 0.4 for v in adaptive]))["better_than_random_worst_target"][
        "met"]
