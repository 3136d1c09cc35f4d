"""The mission metrics of windward.sim.metrics (paper Sect. 4, Figs. 8-9) as units.

Oracles written in the test from the definitions: the trapezoid rule as an explicit
sum over intervals, pairwise distances by ``math.dist`` over ``itertools.combinations``,
and the edge cost error as a loop over the off-diagonal entries. These are the light
selection of ``scripts/mutation.py`` for the metrics module (whole missions, in
tests/test_mission_oracles.py, are too slow to run once per mutant).
"""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from windward.sim.metrics import edge_cost_error, min_pair_distance, pair_distances, time_mean


def trapezoid_mean(t, values):
    """Time mean by an explicit sum of trapezoids over the intervals of ``t``."""
    total = sum(0.5 * (values[k] + values[k + 1]) * (t[k + 1] - t[k]) for k in range(len(t) - 1))
    return total / (t[-1] - t[0])


@pytest.mark.parametrize("seed", range(4))
def test_time_mean_is_the_trapezoid_rule_over_uneven_samples(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(2, 30))
    t = 3.0 + np.cumsum(rng.uniform(0.01, 2.0, n))  # uneven steps, not starting at 0
    values = rng.normal(size=(n, 3))
    np.testing.assert_allclose(time_mean(t, values), trapezoid_mean(t, values), rtol=1e-12)


def test_time_mean_of_a_linear_signal_is_its_midpoint_value():
    t = np.array([2.0, 2.5, 4.0, 7.0])
    values = 1.0 + 0.5 * t  # exact under the trapezoid rule: the value at (2 + 7) / 2
    assert time_mean(t, values) == pytest.approx(1.0 + 0.5 * 4.5, rel=1e-14)


def test_time_mean_of_two_samples_is_their_average():
    got = time_mean(np.array([1.0, 4.0]), np.array([[2.0, -1.0], [6.0, 3.0]]))
    np.testing.assert_array_equal(got, [4.0, 1.0])


def test_time_mean_of_one_sample_is_that_sample_as_float():
    got = time_mean(np.array([5.0]), np.array([[1, 2, 3]]))
    assert got.dtype == float
    np.testing.assert_array_equal(got, [1.0, 2.0, 3.0])


@pytest.mark.parametrize("n", [2, 3, 8, 9, 12])
def test_pair_distances_and_their_minimum_against_brute_force(n):
    # n = 8 and 9: both sides of the plain-Python / numpy switch of min_pair_distance
    rng = np.random.default_rng(n)
    pos = rng.uniform(-20, 20, size=(n, 2))
    pairs = list(itertools.combinations(range(n), 2))
    want = [math.dist(pos[i], pos[j]) for i, j in pairs]
    np.testing.assert_allclose(pair_distances(pos), want, rtol=1e-13)  # (i < j) row-major
    assert min_pair_distance(pos) == pytest.approx(min(want), rel=1e-13)
    assert isinstance(min_pair_distance(pos), float)


def test_min_pair_distance_uses_both_coordinates_and_every_pair():
    # the closest pair is the last one and differs in z only, then in y only
    assert min_pair_distance(np.array([[0.0, 0.0], [10.0, 0.0], [10.0, 3.0]])) == 3.0
    assert min_pair_distance(np.array([[0.0, 0.0], [0.0, 10.0], [4.0, 10.0]])) == 4.0
    pos = np.column_stack([np.arange(10) * 10.0, np.zeros(10)])
    pos[9] = [80.0, 0.5]  # the last two vehicles of ten: the numpy branch
    assert min_pair_distance(pos) == 0.5


def reference_edge_error(a, b):
    """Mean |a - b| over the off-diagonal entries finite in both, by a double loop."""
    diffs = [abs(a[i][j] - b[i][j]) for i in range(len(a)) for j in range(len(a))
             if i != j and math.isfinite(a[i][j]) and math.isfinite(b[i][j])]
    return sum(diffs) / len(diffs)


@pytest.mark.parametrize("seed", range(3))
def test_edge_cost_error_against_a_loop_over_the_edges(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(3, 8))
    a = rng.uniform(0, 10, (n, n))
    a[rng.random((n, n)) < 0.3] = np.inf  # missing edges (and some infinite diagonals)
    b = np.where(np.isinf(a), np.inf, rng.uniform(0, 10, (n, n)))
    np.fill_diagonal(b, rng.uniform(0, 100, n))  # the diagonal (vertex weights) is ignored
    a[0, 1], b[0, 1] = 1.0, 4.0  # at least one edge
    assert edge_cost_error(a, b) == pytest.approx(reference_edge_error(a, b), rel=1e-13)
    assert edge_cost_error(b.tolist(), a.tolist()) == pytest.approx(reference_edge_error(a, b))


@pytest.mark.parametrize(
    "a, b, match",
    [
        (np.zeros((3, 3)), np.zeros((2, 2)), r"A \(3, 3\) and A_truth \(2, 2\) must be equal"),
        (np.zeros((2, 3)), np.zeros((2, 3)), "square"),
        (np.zeros(4), np.zeros(4), "square"),
        ([[0, np.nan], [1, 0]], [[0, 1], [1, 0]], "^adjacency matrices hold NaN$"),
        ([[0, 1], [1, 0]], [[0, 1], [np.nan, 0]], "^adjacency matrices hold NaN$"),
        ([[0, 1], [1, 0]], [[0, 1], [np.inf, 0]], "^A and A_truth disagree on which edges exist$"),
        ([[0, np.inf], [1, 0]], [[0, 1], [1, 0]], "^A and A_truth disagree on which edges exist$"),
        ([[0, np.inf], [np.inf, 0]], [[5, np.inf], [np.inf, 0]], "^the graph has no edge$"),
        ([[3.0]], [[1.0]], "^the graph has no edge$"),
    ],
)
def test_edge_cost_error_rejects(a, b, match):
    with pytest.raises(ValueError, match=match):
        edge_cost_error(a, b)
