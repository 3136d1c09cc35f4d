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


# Cases of drawn results (name, adaptive level, random level, adaptive's centre values or
# None, adaptive separation ok, adaptive collision-free, adaptive edge error shrinks < 40 %)
# and the verdicts (a, b, c, d) they are built to give: each claim's two conditions are
# met and failed one at a time, so an `and` read as `or` (or a condition dropped) shows.
CASES = {
    "all met": (0.5, 1.6, None, True, True, True, (True, True, True, True)),
    "random too close, noisy centre, collisions": (
        1.05, 1.2, [0.1, 1.2, 0.1, 1.1], True, False, False, (False, False, False, False)),
    "tour too far, too close": (1.3, 2.5, None, False, True, True, (False, False, True, False)),
    "all missed": (2.0, 1.6, None, False, False, False, (False, False, False, False)),
}


def _synthetic_comparison(name: str, strategies, case: tuple, rng) -> Comparison:
    """A Comparison of ``name`` whose runs carry drawn summaries (no missions are flown).

    The uncertainties of a strategy are its level (tour 1, the others from ``case``) times
    uniform noise; every other number is drawn per run, so seeds differ and no pairing or
    ratio is degenerate. ``case`` is a value of CASES.
    """
    adaptive_level, random_level, centre, sep_ok, no_collisions, shrinks, _ = case
    level = {"adaptive": adaptive_level, "tour": 1.0, "random": random_level}
    scenario = load_scenario(name)
    radius = scenario.vehicle.radius_m
    j = [t.name for t in scenario.targets].index("centre")
    m = len(scenario.targets)
    comp = Comparison(scenario)
    t = np.linspace(0.0, 20.0, 21)
    for s in strategies:
        method = s == "adaptive"
        for seed in SEEDS:
            per_target = level[s] * rng.uniform(0.8, 1.25, m)
            if method and centre is not None:
                per_target[j] = centre[seed]
            first = rng.uniform(2.0, 4.0)
            summary = {
                "strategy": s, "seed": seed,
                "mean_target_uncertainty": float(per_target.mean()),
                "per_target_mean_uncertainty": per_target.tolist(),
                "edge_cost_error_first": first,
                "edge_cost_error_last": first * (rng.uniform(0.1, 0.4) if method and shrinks
                                                 else rng.uniform(0.6, 0.9)),
                "min_vehicle_separation": rng.uniform(2 * radius, 3.0) if method and sep_ok
                else rng.uniform(0.05, 2 * radius),
                "mean_tracking_error": rng.uniform(0.01, 0.1),
                "collisions": 0 if method and no_collisions else int(rng.integers(1, 3)),
                "fallbacks": int(rng.integers(0, 5)),
                "routing_iterations": int(rng.integers(5, 15)),
                "visits": int(rng.integers(5, 30)),
                "real_time_factor": rng.uniform(40.0, 80.0),
            }
            series = level[s] * rng.uniform(0.5, 3.0, (len(t), m))
            comp.runs.setdefault(s, []).append(
                RunDigest(s, seed, summary, t, series, rng.uniform(0, 3, 5)))
    return comp


@pytest.mark.parametrize("case", list(CASES))
def test_paper_report_numbers_recomputed_from_the_run_summaries(case, tmp_path):
    import json

    from windward.experiments import paper_report

    rng = np.random.default_rng(7)
    base = _synthetic_comparison("paper", ["adaptive", "tour", "random"], CASES[case], rng)
    c3 = _synthetic_comparison("paper-center3x", ["adaptive", "tour"], CASES[case], rng)
    comps = {"paper": base, "paper-center3x": c3}
    res = paper_report(comps, tmp_path)
    assert json.loads((tmp_path / "paper_results.json").read_text()) == json.loads(
        json.dumps(res))  # the file holds what was returned
    seeds = SEEDS
    res = paper_report(comps, tmp_path)
    assert json.loads((tmp_path / "paper_results.json").read_text()) == json.loads(
        json.dumps(res))  # the file holds what was returned

    # (a) per-strategy means and the per-seed ratios adaptive / baseline
    a = res["a_mean_target_uncertainty"]
    mu = {s: _by_seed(base, s, "mean_target_uncertainty") for s in base.runs}
    for s in base.runs:
        assert _triple(a["per_strategy"][s]) == pytest.approx(_ci(list(mu[s].values())))
    ratios = {b: [mu["adaptive"][k] / mu[b][k] for k in seeds] for b in ("tour", "random")}
    assert _triple(a["adaptive_over_tour"]) == pytest.approx(_ci(ratios["tour"]))
    assert _triple(a["adaptive_over_random"]) == pytest.approx(_ci(ratios["random"]))
    assert a["met"] == (np.mean(ratios["tour"]) <= 1.10 and np.mean(ratios["random"]) <= 0.70)

    # (b) the centre target of paper-center3x: tour vs adaptive, paired by seed
    b = res["b_centre_vertex"]
    names = [t.name for t in c3.scenario.targets]
    j = names.index("centre")
    assert (b["target_index"], b["target_name"]) == (j, "centre")
    tour = {k: v[j] for k, v in _by_seed(c3, "tour", "per_target_mean_uncertainty").items()}
    adapt = {k: v[j] for k, v in _by_seed(c3, "adaptive", "per_target_mean_uncertainty").items()}
    diff = [tour[k] - adapt[k] for k in seeds]
    assert _triple(b["tour"]) == pytest.approx(_ci(list(tour.values())))
    assert _triple(b["adaptive"]) == pytest.approx(_ci(list(adapt.values())))
    assert _triple(b["difference_tour_minus_adaptive"]) == pytest.approx(_ci(diff))
    reduction = (np.mean(list(tour.values())) - np.mean(list(adapt.values()))) / np.mean(
        list(tour.values()))
    assert b["reduction"] == pytest.approx(reduction)
    assert b["met"] == (reduction >= 0.31 and _ci(diff)[1] > 0)

    # (c) edge cost error of adaptive on paper, last over first per seed
    c = res["c_edge_cost_error"]
    first = _by_seed(base, "adaptive", "edge_cost_error_first")
    last = _by_seed(base, "adaptive", "edge_cost_error_last")
    shrink = [last[k] / first[k] for k in seeds]
    assert _triple(c["first"]) == pytest.approx(_ci(list(first.values())))
    assert _triple(c["last"]) == pytest.approx(_ci(list(last.values())))
    assert _triple(c["last_over_first"]) == pytest.approx(_ci(shrink))
    assert c["met"] == (np.mean(shrink) <= 0.5)

    # (d) separation and collisions of adaptive routing over both scenarios
    d = res["d_separation"]
    adaptive_runs = [r.summary for comp in (base, c3) for r in comp.runs["adaptive"]]
    sep = min(r["min_vehicle_separation"] for r in adaptive_runs)
    collisions = sum(r["collisions"] for r in adaptive_runs)
    radius = base.scenario.vehicle.radius_m
    assert d["min_vehicle_separation_adaptive"] == pytest.approx(sep)
    assert d["collisions_adaptive"] == collisions
    assert d["two_radii"] == pytest.approx(2 * radius)
    assert d["met"] == (sep >= 2 * radius and collisions == 0)
    assert set(d["per_strategy"]) == {"paper/adaptive", "paper/tour", "paper/random",
                                      "paper-center3x/adaptive", "paper-center3x/tour"}
    for key, v in d["per_strategy"].items():
        name, s = key.split("/")
        runs = [r.summary for r in comps[name].runs[s]]
        assert v["min_vehicle_separation"] == pytest.approx(
            min(r["min_vehicle_separation"] for r in runs))
        assert v["collisions_total"] == sum(r["collisions"] for r in runs)
        assert v["fallbacks_total"] == sum(r["fallbacks"] for r in runs)

    # the drawn data put the claims where the case intends (else the verdicts checked above
    # would not exercise both conditions of each claim)
    verdicts = tuple(res[k]["met"] for k in ("a_mean_target_uncertainty", "b_centre_vertex",
                                             "c_edge_cost_error", "d_separation"))
    assert verdicts == CASES[case][-1]

    # the report prints these numbers and verdicts
    report = (tmp_path / "report.md").read_text()
    for heading in ("## (a)", "## (b)", "## (c)", "## (d)"):
        assert heading in report
    assert f"| reduction | 31 % | {100 * reduction:.1f} % |" in report
    m, lo, hi = _ci(ratios["random"])
    assert f"adaptive / random = {m:.3g} [{lo:.3g}, {hi:.3g}]" in report
    assert f"{collisions} obstacle collisions" in report
    for fig in ("fig9_paper.png", "fig9_center3x_centre_vertex.png"):
        assert (tmp_path / fig).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
