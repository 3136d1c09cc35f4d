"""Statistics of the comparisons against SciPy's own interval routines."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from windward import load_scenario
from windward.experiments import centre_target, mean_ci, paired_diff_ci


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


def test_paper_report_figures_agree_with_the_runs(tmp_path):
    import json

    from windward.experiments import compare, paper_report

    comps = {}
    for name, strategies in (("paper", ["adaptive", "tour", "random"]),
                             ("paper-center3x", ["adaptive", "tour"])):
        comps[name] = compare(load_scenario(name), strategies, [0, 1], duration=3.0, workers=1)
    res = paper_report(comps, tmp_path)
    saved = json.loads((tmp_path / "paper_results.json").read_text())
    report = (tmp_path / "report.md").read_text()
    for heading in ("## (a)", "## (b)", "## (c)", "## (d)"):
        assert heading in report
    assert (tmp_path / "fig9_paper.png").exists()
    # the centre figures are the means of the runs' per-target values (independent recomputation)
    c3 = comps["paper-center3x"]
    j = saved["b_centre_vertex"]["target_index"]
    tour = [r.summary["per_target_mean_uncertainty"][j] for r in c3.runs["tour"]]
    adaptive = [r.summary["per_target_mean_uncertainty"][j] for r in c3.runs["adaptive"]]
    assert saved["b_centre_vertex"]["tour"]["mean"] == pytest.approx(np.mean(tour))
    assert saved["b_centre_vertex"]["reduction"] == pytest.approx(
        (np.mean(tour) - np.mean(adaptive)) / np.mean(tour))
    ratio = np.array(comps["paper"].metric("adaptive", "mean_target_uncertainty")) / np.array(
        comps["paper"].metric("random", "mean_target_uncertainty"))
    assert saved["a_mean_target_uncertainty"]["adaptive_over_random"]["mean"] == pytest.approx(
        ratio.mean())
    assert res["d_separation"]["met"] == saved["d_separation"]["met"]
