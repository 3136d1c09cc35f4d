"""The per-cell Kalman-filter belief (issue 2, section 5; paper Sect. 2.2).

Oracles: the information-form batch posterior of N direct observations,
sequential single-measurement updates, the random-walk covariance growth
trace(Sigma_w) dt, the centre region of paper-center3x (3x Sigma_w), and Monte
Carlo moments of belief samples with standard-error tolerances.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose, assert_array_equal

from windward.belief import DisturbanceBelief
from windward.geometry import Grid, world_grid
from windward.scenario import load_scenario
from windward.sim.build import build_belief
from windward.world import DisturbanceField

SETTINGS = settings(max_examples=30, deadline=None)

GRID = Grid((0.0, 0.0), (3, 4), 1.0)


def spd(rng: np.random.Generator, scale: float = 1.0, size=()) -> np.ndarray:
    """Random symmetric positive definite 2 x 2 matrices (..., 2, 2), well conditioned."""
    a = rng.normal(size=(*size, 2, 2))
    return scale * (a @ np.swapaxes(a, -1, -2) + 0.2 * np.eye(2))


def random_belief(seed: int, grid: Grid = GRID) -> DisturbanceBelief:
    rng = np.random.default_rng(seed)
    return DisturbanceBelief(
        grid,
        prior_mean=rng.normal(size=(*grid.shape, 2)),
        prior_cov=spd(rng, 1.0, grid.shape),
        process_noise=spd(rng, 0.05, grid.shape),
        measurement_noise=spd(rng, 0.3),
    )


def cell_point(grid: Grid, iy: int, iz: int, rng=None) -> np.ndarray:
    """A point inside cell (iy, iz), anywhere in it when rng is given."""
    frac = rng.uniform(0.01, 0.99, size=2) if rng is not None else np.array([0.5, 0.5])
    return np.asarray(grid.origin) + (np.array([iy, iz]) + frac) * grid.cell_size


# --------------------------------------------------------------------------- update


@SETTINGS
@given(st.integers(0, 2**32 - 1), st.integers(1, 25))
def test_n_measurements_of_one_cell_equal_the_batch_posterior(seed, n):
    """Information form: P^-1 = P0^-1 + N R^-1, m = P (P0^-1 m0 + R^-1 sum z_i)."""
    b = random_belief(seed)
    rng = np.random.default_rng(seed + 1)
    iy, iz = rng.integers(0, 3), rng.integers(0, 4)
    m0, p0, r = b.mean[iy, iz].copy(), b.cov[iy, iz].copy(), b.measurement_noise.copy()
    z = rng.normal(m0, 2.0, size=(n, 2))
    pts = np.array([cell_point(GRID, iy, iz, rng) for _ in range(n)])  # anywhere in the cell

    sequential = b.copy()
    for p, zi in zip(pts, z, strict=True):
        sequential.update(p[None], zi[None])
    before = b.copy()
    b.update(pts, z)

    info = np.linalg.inv(p0) + n * np.linalg.inv(r)
    p_batch = np.linalg.inv(info)
    m_batch = p_batch @ (np.linalg.solve(p0, m0) + np.linalg.solve(r, z.sum(axis=0)))
    assert_allclose(b.cov[iy, iz], p_batch, rtol=1e-9, atol=1e-12)
    assert_allclose(b.mean[iy, iz], m_batch, rtol=1e-9, atol=1e-9)
    assert_allclose(b.cov, sequential.cov, rtol=1e-10, atol=1e-13)
    assert_allclose(b.mean, sequential.mean, rtol=1e-10, atol=1e-10)
    # no other cell moved
    other = np.ones(GRID.shape, bool)
    other[iy, iz] = False
    assert_array_equal(b.mean[other], before.mean[other])
    assert_array_equal(b.cov[other], before.cov[other])


@SETTINGS
@given(st.integers(0, 2**32 - 1), st.integers(1, 40))
def test_interleaved_cells_in_one_call_equal_sequential_updates(seed, m):
    b = random_belief(seed)
    rng = np.random.default_rng(seed + 7)
    cells = rng.integers(0, [3, 4], size=(m, 2))
    cells[: m // 2] = cells[0]  # make repeated cells likely
    rng.shuffle(cells)
    pts = np.array([cell_point(GRID, iy, iz, rng) for iy, iz in cells])
    z = rng.normal(0.0, 1.5, size=(m, 2))
    sequential = b.copy()
    for p, zi in zip(pts, z, strict=True):
        sequential.update(p, zi)
    b.update(pts, z)
    assert_allclose(b.mean, sequential.mean, rtol=1e-10, atol=1e-10)
    assert_allclose(b.cov, sequential.cov, rtol=1e-10, atol=1e-13)
    # with H = I and one R, the posterior is symmetric in the measurements: shuffling the
    # call changes nothing but round-off (order would matter only with predict in between)
    shuffled = random_belief(seed)
    perm = rng.permutation(m)
    shuffled.update(pts[perm], z[perm])
    assert_allclose(shuffled.mean, b.mean, rtol=1e-9, atol=1e-9)
    assert_allclose(shuffled.cov, b.cov, rtol=1e-9, atol=1e-12)


def test_order_matters_when_the_filter_says_so():
    """predict between two measurements of a cell: the later one weighs more."""
    grid = Grid((0.0, 0.0), (1, 1), 1.0)
    first, second = ([[1.0, 0.0]], [[-1.0, 0.0]]), ([[-1.0, 0.0]], [[1.0, 0.0]])
    results = []
    for za, zb in (first, second):
        b = DisturbanceBelief(grid, [0.0, 0.0], 1.0, 1.0, 1.0)
        b.update([[0.5, 0.5]], za)
        b.predict(1.0)
        b.update([[0.5, 0.5]], zb)
        results.append(b.mean[0, 0, 0])
    # scalar closed form: P0 = 1, R = 1 -> m1 = z1 / 2, P1 = 1/2; +Q -> 3/2; K = 3/5
    assert_allclose(results, [0.5 + 0.6 * (-1 - 0.5), -0.5 + 0.6 * (1 + 0.5)], rtol=1e-14)


def test_scalar_closed_form_and_docstring_example():
    b = DisturbanceBelief(Grid((0, 0), (2, 2), 1.0), [0, 0], 1.0, 0.1, 0.5)
    b.update([[0.5, 0.5]], [[1.0, 0.0]])
    # K = P / (P + R) = 1 / 1.5; P+ = P R / (P + R) = 1/3
    assert_allclose(b.mean[0, 0], [2 / 3, 0.0], rtol=1e-14)
    assert_allclose(b.cov[0, 0], np.eye(2) / 3, rtol=1e-14)


@SETTINGS
@given(
    st.integers(0, 2**32 - 1),
    st.lists(
        st.one_of(
            st.tuples(st.just("predict"), st.floats(0.0, 50.0)),
            st.tuples(st.just("update"), st.integers(1, 30)),
        ),
        min_size=1,
        max_size=25,
    ),
    st.sampled_from([1e-6, 1e-2, 1.0, 1e3]),
)
def test_covariance_stays_symmetric_positive_definite(seed, ops, r_scale):
    rng = np.random.default_rng(seed)
    b = DisturbanceBelief(
        GRID,
        prior_mean=np.zeros(2),
        prior_cov=spd(rng, 1e2, GRID.shape),
        process_noise=spd(rng, 1e-3, GRID.shape),
        measurement_noise=spd(rng, r_scale),
    )
    for op, arg in ops:
        if op == "predict":
            b.predict(arg)
        else:
            cells = rng.integers(0, [3, 4], size=(arg, 2))
            pts = np.array([cell_point(GRID, iy, iz, rng) for iy, iz in cells])
            b.update(pts, rng.normal(0, 3, size=(arg, 2)))
        assert_array_equal(b.cov, np.swapaxes(b.cov, -1, -2))
        assert np.all(np.linalg.eigvalsh(b.cov) > 0)
        assert np.all(np.isfinite(b.mean))


def test_update_never_increases_uncertainty():
    b = random_belief(11)
    prior = b.cov.copy()
    rng = np.random.default_rng(12)
    cells = rng.integers(0, [3, 4], size=(60, 2))
    b.update([cell_point(GRID, iy, iz, rng) for iy, iz in cells], rng.normal(size=(60, 2)))
    # prior - posterior is positive semi-definite in every cell (Loewner order)
    assert np.all(np.linalg.eigvalsh(prior - b.cov) >= -1e-12)


def test_update_rejects_bad_input_and_changes_nothing():
    b = random_belief(3)
    before = b.copy()
    bad = [
        ([[0.5, 0.5], [3.5, 0.5]], [[0, 0], [0, 0]]),  # second point outside the grid (y <= 3)
        ([[0.5, -0.01]], [[0, 0]]),
        ([[np.nan, 0.5]], [[0, 0]]),
        ([[0.5, 0.5]], [[np.nan, 0]]),
        ([[0.5, 0.5]], [[np.inf, 0]]),
        ([[0.5, 0.5], [1.5, 1.5]], [[0, 0]]),  # shapes disagree
        (np.ones((2, 3)), np.ones((2, 3))),  # transposed (2, M): last axis is not 2
    ]
    for pts, z in bad:
        with pytest.raises(ValueError):
            b.update(pts, z)
        assert_array_equal(b.mean, before.mean)
        assert_array_equal(b.cov, before.cov)
    b.update(np.empty((0, 2)), np.empty((0, 2)))  # nothing to do is fine
    assert_array_equal(b.mean, before.mean)


def test_points_on_the_upper_edge_belong_to_the_last_cell():
    b = DisturbanceBelief(GRID, [0, 0], 1.0, 0.0, 1.0)
    b.update([[3.0, 4.0]], [[2.0, 2.0]])
    assert_allclose(b.mean[2, 3], [1.0, 1.0])
    assert np.count_nonzero(b.mean) == 2


# --------------------------------------------------------------------------- predict


def test_predict_adds_trace_sigma_w_dt():
    b = random_belief(5)
    before = b.copy()
    dt = 0.37
    b.predict(dt)
    trace_w = np.trace(b.process_noise, axis1=-2, axis2=-1)
    assert_allclose(b.uncertainty_map() - before.uncertainty_map(), trace_w * dt, rtol=1e-12)
    assert_allclose(b.cov - before.cov, b.process_noise * dt, rtol=1e-12, atol=1e-15)
    assert_array_equal(b.mean, before.mean)
    b.predict(0.0)
    assert_allclose(b.cov - before.cov, b.process_noise * dt, rtol=1e-12, atol=1e-15)
    for dt_bad in (-1e-3, np.nan, np.inf):
        with pytest.raises(ValueError, match="dt"):
            b.predict(dt_bad)


def test_predict_in_many_small_steps_equals_one_step():
    a, b = random_belief(8), random_belief(8)
    for _ in range(100):
        a.predict(0.01)
    b.predict(1.0)
    assert_allclose(a.cov, b.cov, rtol=1e-12)


def test_centre_region_grows_three_times_faster():
    """paper-center3x (Sect. 4): Sigma_w is 3x larger in the centre region."""
    s = load_scenario("paper-center3x")
    b = build_belief(s)
    grid = world_grid(s.world)
    (region,) = s.belief.process_noise_regions
    c = grid.centers()
    r = region.rect
    centre = (c[..., 0] >= r.y_min) & (c[..., 0] <= r.y_max)
    centre &= (c[..., 1] >= r.z_min) & (c[..., 1] <= r.z_max)
    assert 0 < centre.sum() < grid.n_cells
    before = b.uncertainty_map()
    dt = 2.5
    b.predict(dt)
    growth = b.uncertainty_map() - before
    base = 2 * s.belief.process_noise_N2_per_s * dt  # trace(Sigma_w) = 2 sigma^2 per axis
    assert_allclose(growth[~centre], base, rtol=1e-12)
    assert_allclose(growth[centre], 3 * base, rtol=1e-12)
    # the paper's centre target sits in the region
    centre_target = next(t for t in s.targets if t.name == "centre")
    u0 = b.uncertainty([centre_target.position])
    b.predict(1.0)
    assert_allclose(b.uncertainty([centre_target.position]) - u0, 3 * base / dt, rtol=1e-12)
    # and plain paper grows the same everywhere
    p = build_belief(load_scenario("paper"))
    u = p.uncertainty_map()
    p.predict(dt)
    assert_allclose(p.uncertainty_map() - u, base, rtol=1e-12)


# --------------------------------------------------------------------------- read-outs


def test_cost_map_is_the_magnitude_of_the_mean():
    b = random_belief(9)
    b.update([[0.5, 0.5], [2.5, 3.5]], [[3.0, -4.0], [0.0, 0.0]])
    assert b.cost_map().shape == GRID.shape
    assert_allclose(b.cost_map(), np.hypot(b.mean[..., 0], b.mean[..., 1]), rtol=1e-14)
    z = DisturbanceBelief(GRID, [3.0, -4.0], 1.0, 0.0, 1.0)
    assert_allclose(z.cost_map(), np.full(GRID.shape, 5.0))


def test_cost_map_is_numpys_norm_bit_for_bit_and_follows_every_change_of_the_mean():
    # oracle: np.linalg.norm(mean, axis=-1), the code the map replaced, compared
    # exactly after each way the mean changes (update, fused steps, in place, assigned)
    rng = np.random.default_rng(3)
    b = random_belief(11)
    b.mean = rng.standard_normal(b.mean.shape) * 10.0 ** rng.integers(-300, 300, b.mean.shape)

    def same():
        with np.errstate(over="ignore", under="ignore"):  # squares out of range: inf or 0
            got, want = b.cost_map(), np.linalg.norm(b.mean, axis=-1)
        assert_array_equal(got, want, strict=True)
        return got

    first = same()
    first[:] = -1.0  # the caller's copy: writing into it leaves the belief's map alone
    same()
    b.update([[0.5, 0.5]], [[3.0, -4.0]])
    same()
    b.fuse_steps(0.01, 3, [0, 2], rng.uniform(0, 3, (2, 2, 2)), rng.standard_normal((2, 2, 2)))
    same()
    b.mean[1, 2] = [7.0, -24.0]
    assert same()[1, 2] == 25.0
    b.mean[0, 1] = [np.nan, 1.0]  # a NaN (a diverged update) is kept, then replaced
    assert np.isnan(same()[0, 1])
    b.mean[0, 1] = [3.0, 4.0]
    assert same()[0, 1] == 5.0
    b.mean = np.zeros_like(b.mean)
    assert not same().any()
    assert not b.copy().cost_map().any()

def test_applied_predictions_are_the_pending_sum_bit_for_bit_and_pickle():
    # oracle: the read-out cov + Sigma_w dt (the expression apply_predictions once ran)
    import pickle

    rng = np.random.default_rng(4)
    b = random_belief(12)
    for dt in (0.37, 1e-3, 12.5):
        b.predict(dt)
        b.predict(rng.uniform(0, 1))
        want = b.cov  # pending: a new array cov + Sigma_w * pending
        b.apply_predictions()
        assert b.pending_dt == 0.0
        assert_array_equal(b.cov, want, strict=True)
    b.cost_map()
    c = pickle.loads(pickle.dumps(b))
    b.predict(0.5)
    c.predict(0.5)
    b.apply_predictions()
    c.apply_predictions()
    assert_array_equal(c.cov, b.cov, strict=True)
    assert_array_equal(c.cost_map(), b.cost_map(), strict=True)


def test_point_queries_read_the_holding_cell():
    b = random_belief(10)
    rng = np.random.default_rng(0)
    pts = rng.uniform([0, 0], [3, 4], size=(5, 6, 2))
    iy = np.minimum(np.floor(pts[..., 0]).astype(int), 2)
    iz = np.minimum(np.floor(pts[..., 1]).astype(int), 3)
    assert_allclose(b.mean_at(pts), b.mean[iy, iz])
    assert_allclose(b.uncertainty(pts), b.cov[iy, iz, 0, 0] + b.cov[iy, iz, 1, 1])
    assert b.uncertainty(pts).shape == (5, 6)
    assert_allclose(b.uncertainty_map(), np.trace(b.cov, axis1=-2, axis2=-1))


@pytest.mark.parametrize("point", [(3.01, 1.0), (-0.01, 1.0), (1.0, 4.2), (np.nan, 1.0)])
def test_points_outside_the_grid_raise(point):
    b = random_belief(1)
    for query in (b.uncertainty, b.mean_at):
        with pytest.raises(ValueError, match="outside"):
            query([point])
    with pytest.raises(ValueError, match="outside"):
        b.sample([point], np.random.default_rng(0))
    with pytest.raises(ValueError, match="outside"):
        b.update([point], [[0.0, 0.0]])


def test_sample_moments_match_the_cell_belief(rng):
    grid = Grid((0.0, 0.0), (2, 1), 1.0)
    mean = np.array([[[1.0, -2.0]], [[0.0, 0.5]]])
    cov = np.array([[[[0.5, 0.3], [0.3, 0.4]]], [[[2.0, -1.0], [-1.0, 1.0]]]])
    b = DisturbanceBelief(grid, mean, cov, 0.0, 1.0)
    n = 40_000
    for iy in range(2):
        pts = np.broadcast_to(cell_point(grid, iy, 0), (n, 2))
        s = b.sample(pts, rng)
        m, c = mean[iy, 0], cov[iy, 0]
        # mean: standard error sqrt(C_ii / n), 5 of them
        assert np.all(np.abs(s.mean(axis=0) - m) <= 5 * np.sqrt(np.diag(c) / n))
        # covariance entries: standard error sqrt((C_ii C_jj + C_ij^2) / n) for a normal
        sc = np.cov(s.T)
        se = np.sqrt((np.outer(np.diag(c), np.diag(c)) + c**2) / n)
        assert np.all(np.abs(sc - c) <= 5 * se)
    # a draw per point, for any leading shape, from each point's own cell
    pts = np.stack([cell_point(grid, 0, 0), cell_point(grid, 1, 0)])
    many = b.sample(np.broadcast_to(pts, (n, 2, 2)), rng)
    assert many.shape == (n, 2, 2)
    assert_allclose(many.mean(axis=0), mean[:, 0], atol=5 * math.sqrt(2.0 / n))


def test_sample_with_a_nearly_singular_covariance_is_finite():
    cov = np.array([[1.0, 1.0 - 1e-12], [1.0 - 1e-12, 1.0]])
    b = DisturbanceBelief(Grid((0, 0), (1, 1), 1.0), [0, 0], cov, 0.0, 1.0)
    s = b.sample(np.full((1000, 2), 0.5), np.random.default_rng(0))
    assert np.all(np.isfinite(s))
    assert_allclose(s[:, 0], s[:, 1], atol=1e-4)  # perfectly correlated axes


def test_copy_is_independent():
    b = random_belief(4)
    c = b.copy()
    c.update([[0.5, 0.5]], [[5.0, 5.0]])
    c.predict(1.0)
    assert not np.allclose(c.mean, b.mean) and not np.allclose(c.cov, b.cov)
    assert_array_equal(b.mean, random_belief(4).mean)
    assert_array_equal(b.cov, random_belief(4).cov)


# --------------------------------------------------------------------------- construction


def test_constructor_broadcasts_one_value_or_one_per_cell():
    g = Grid((0, 0), (2, 3), 1.0)
    per_cell = np.arange(1.0, 7.0).reshape(2, 3)
    b = DisturbanceBelief(g, [1.0, 2.0], per_cell, 0.5, [[0.5, 0.1], [0.1, 0.4]])
    assert_array_equal(b.mean, np.broadcast_to([1.0, 2.0], (2, 3, 2)))
    assert_array_equal(b.cov, per_cell[..., None, None] * np.eye(2))
    assert_array_equal(b.process_noise, np.broadcast_to(0.5 * np.eye(2), (2, 3, 2, 2)))
    assert_array_equal(b.measurement_noise, [[0.5, 0.1], [0.1, 0.4]])
    full = np.array([[2.0, 0.5], [0.5, 1.0]])
    assert_array_equal(DisturbanceBelief(g, np.zeros((2, 3, 2)), full, full, 1.0).cov[1, 2], full)
    # on a 2 x 2 grid a (2, 2) array is one covariance matrix for all cells
    square = DisturbanceBelief(Grid((0, 0), (2, 2), 1.0), [0, 0], full, 0.0, 1.0)
    assert_array_equal(square.cov, np.broadcast_to(full, (2, 2, 2, 2)))
    # the belief owns its arrays: mutating the input afterwards changes nothing
    mean = np.zeros((2, 3, 2))
    b = DisturbanceBelief(g, mean, 1.0, 0.0, 1.0)
    mean[:] = 9.0
    assert not b.mean.any()


@pytest.mark.parametrize(
    "kwargs, word",
    [
        ({"prior_mean": [0.0, 0.0, 0.0]}, "prior_mean"),
        ({"prior_mean": np.zeros((3, 2, 2))}, "prior_mean"),
        ({"prior_mean": [np.nan, 0.0]}, "prior_mean"),
        ({"prior_cov": -1.0}, "prior_cov"),
        ({"prior_cov": 0.0}, "prior_cov"),
        ({"prior_cov": [[1.0, 2.0], [0.0, 1.0]]}, "prior_cov"),  # not symmetric
        ({"prior_cov": [[1.0, 2.0], [2.0, 1.0]]}, "prior_cov"),  # symmetric, indefinite
        ({"prior_cov": np.ones(5)}, "prior_cov"),
        ({"prior_cov": np.inf}, "prior_cov"),
        ({"process_noise": -0.1}, "process_noise"),
        ({"process_noise": np.full((2, 3), np.nan)}, "process_noise"),
        ({"measurement_noise": 0.0}, "measurement_noise"),
        ({"measurement_noise": -1.0}, "measurement_noise"),
        ({"measurement_noise": np.eye(3)}, "measurement_noise"),
        ({"measurement_noise": np.ones((2, 3))}, "measurement_noise"),
        ({"measurement_noise": [[1.0, 0.0], [0.5, 1.0]]}, "measurement_noise"),
    ],
)
def test_bad_constructor_arguments_raise(kwargs, word):
    args = {"prior_mean": [0.0, 0.0], "prior_cov": 1.0, "process_noise": 0.01,
            "measurement_noise": 0.09} | kwargs
    with pytest.raises(ValueError, match=word):
        DisturbanceBelief(Grid((0, 0), (2, 3), 1.0), **args)


def test_zero_process_noise_is_allowed():
    b = DisturbanceBelief(GRID, [0, 0], 1.0, 0.0, 1.0)
    before = b.cov.copy()
    b.predict(10.0)
    assert_array_equal(b.cov, before)


def test_build_belief_is_the_prior_of_the_file():
    s = load_scenario("paper")
    b = build_belief(s)
    grid = world_grid(s.world)
    assert b.grid == grid
    assert_allclose(b.mean, DisturbanceField(s.belief.prior.components).mean(grid.centers()))
    assert_allclose(b.cov, np.broadcast_to(s.belief.prior_std_N**2 * np.eye(2), b.cov.shape))
    assert_allclose(b.measurement_noise, s.belief.measurement_noise_std_N**2 * np.eye(2))
    assert_allclose(
        b.process_noise, np.broadcast_to(s.belief.process_noise_N2_per_s * np.eye(2), b.cov.shape)
    )


# --------------------------------------------------------------------------- mutation gaps
# Tests written from the surviving mutants of TESTING.md's first mutation record.


@pytest.mark.parametrize(
    "points, z, match",
    [
        # points transposed alone: reshaping (2, 3) to (3, 2) would pair wrong coordinates
        (np.ones((2, 3)), np.ones((3, 2)), r"shape \(\.\.\., 2\)"),
        (np.ones((3, 2)), np.ones((2, 3)), r"shape \(\.\.\., 2\)"),
        ([[0.5, 0.5], [1.5, 1.5]], [[0, 0]], "same shape"),
        ([[0.5, 0.5]], [[np.nan, 0]], "NaN"),
    ],
)
def test_update_errors_say_what_is_wrong_and_change_nothing(points, z, match):
    b = random_belief(4)
    before = b.copy()
    with pytest.raises(ValueError, match=match):
        b.update(points, z)
    assert_array_equal(b.mean, before.mean)
    assert_array_equal(b.cov, before.cov)


def test_definiteness_errors_name_the_required_kind():
    args = {"prior_mean": [0.0, 0.0], "prior_cov": 1.0, "process_noise": 0.01,
            "measurement_noise": 0.09}
    grid = Grid((0, 0), (2, 3), 1.0)
    # Sigma_w may be singular (zero growth), so its requirement is semi-definiteness
    with pytest.raises(ValueError, match="process_noise must be positive semi-definite"):
        DisturbanceBelief(grid, **(args | {"process_noise": -0.1}))
    for singular in (0.0, [[1.0, 1.0], [1.0, 1.0]], [[1.0, 2.0], [2.0, 1.0]]):
        with pytest.raises(ValueError, match="prior_cov must be positive definite"):
            DisturbanceBelief(grid, **(args | {"prior_cov": singular}))


def test_build_belief_squares_the_stds_of_a_non_unit_file():
    """crossing has prior_std_N = 0.5 (paper's 1.0 would hide the exponent)."""
    s = load_scenario("crossing")
    assert s.belief.prior_std_N != 1.0
    b = build_belief(s)
    assert_allclose(b.cov, np.broadcast_to(s.belief.prior_std_N**2 * np.eye(2), b.cov.shape))
    assert_allclose(b.measurement_noise, s.belief.measurement_noise_std_N**2 * np.eye(2))


def test_noise_region_is_a_closed_rectangle_of_cell_centres():
    """A cell belongs to a region when the closed rectangle holds its centre: the edges here
    pass through rows and columns of centres (0.5, 1.5, 2.5, 3.5 on a 1 m grid)."""
    from windward.belief import process_noise_map
    from windward.scenario import NoiseRegion, Rect

    base = load_scenario("paper").belief
    rect = Rect(y_min=0.5, y_max=2.5, z_min=1.5, z_max=3.5)
    cfg = base.model_copy(update={"process_noise_regions": [NoiseRegion(rect=rect,
                                                                        multiplier=3.0)]})
    grid = Grid((0.0, 0.0), (4, 5), 1.0)
    got = process_noise_map(cfg, grid)
    # brute force over the cells: centre (iy + 0.5, iz + 0.5)
    want = np.empty((4, 5, 2, 2))
    for iy in range(4):
        for iz in range(5):
            inside = 0.5 <= iy + 0.5 <= 2.5 and 1.5 <= iz + 0.5 <= 3.5
            want[iy, iz] = cfg.process_noise_N2_per_s * (3.0 if inside else 1.0) * np.eye(2)
    assert_allclose(got, want, rtol=1e-15)
    assert (got[..., 0, 0] > cfg.process_noise_N2_per_s).sum() == 3 * 3


def test_process_noise_map_of_a_whole_scenario_is_that_of_its_belief_section():
    from windward.belief import process_noise_map

    s = load_scenario("paper-center3x")
    grid = world_grid(s.world)
    want = process_noise_map(s.belief, grid)
    assert_array_equal(process_noise_map(s, grid), want)
    assert len(np.unique(want[..., 0, 0])) == 2  # the centre region is in it


def test_from_config_defaults_the_process_noise_to_the_region_map():
    from windward.belief import process_noise_map

    s = load_scenario("paper-center3x")
    grid = world_grid(s.world)
    b = DisturbanceBelief.from_config(s.belief, grid, prior_mean=[0.0, 0.0])
    assert_array_equal(b.process_noise, process_noise_map(s.belief, grid))
    # an explicit map is used as given
    c = DisturbanceBelief.from_config(s.belief, grid, [0.0, 0.0], process_noise=0.5)
    assert_allclose(c.process_noise, np.broadcast_to(0.5 * np.eye(2), c.cov.shape))


def test_apply_predictions_adds_sigma_w_times_the_pending_time():
    b = random_belief(5)
    prior = b.cov.copy()
    b.predict(2.5)
    b.predict(0.5)
    assert b.pending_dt == 3.0
    b.apply_predictions()
    assert b.pending_dt == 0.0
    assert_allclose(b.cov, prior + 3.0 * b.process_noise, rtol=1e-12)
    b.apply_predictions()  # nothing pending: nothing changes
    assert_allclose(b.cov, prior + 3.0 * b.process_noise, rtol=1e-12)


# --------------------------------------------------------------------------- fuse_steps


def _interval(seed: int, grid: Grid = GRID, n: int = 4, n_steps: int = 60):
    """Random observation instants of an interval: several vehicles, some outside the grid,
    some sharing a cell (a point on the upper edge too)."""
    rng = np.random.default_rng(seed)
    steps = np.sort(rng.choice(n_steps, size=rng.integers(1, 12), replace=False))
    y0, y1, z0, z1 = grid.extent
    points = rng.uniform([y0 - 0.5, z0 - 0.5], [y1 + 0.5, z1 + 0.5], (len(steps), n, 2))
    points[:, 0] = points[:, 1]  # two vehicles in one cell
    points[0, -1] = (y1, z1)
    z = rng.normal(0, 2.0, points.shape)
    return steps, points, z


@SETTINGS
@given(st.integers(0, 2**32 - 1), st.booleans())
def test_compiled_fuse_steps_equals_the_predict_update_loop_bit_for_bit(seed, pending):
    """The compiled interval (one call) against predict / update step by step (numpy)."""
    steps, points, z = _interval(seed)
    a, b = random_belief(seed), random_belief(seed)
    if pending:
        a.predict(0.37)
        b.predict(0.37)
    a.fuse_steps(0.01, 60, steps, points, z)
    b.fuse_steps(0.01, 60, steps, points, z, compiled=False)
    assert_array_equal(a.mean, b.mean)
    assert_array_equal(a.cov, b.cov)
    assert a.pending_dt == b.pending_dt


def test_fuse_steps_reference_is_predict_then_update():
    """The reference path itself: predictions of dt per step, then update() of the points
    inside the grid at each instant, in time order."""
    steps, points, z = _interval(7)
    a, b = random_belief(7), random_belief(7)
    a.fuse_steps(0.02, 60, steps, points, z, compiled=False)
    elapsed = 0
    for j, p, zz in zip(steps, points, z, strict=True):
        for _ in range(j - elapsed):
            b.predict(0.02)
        elapsed = j
        inside = GRID.contains(p)
        if inside.any():
            b.update(p[inside], zz[inside])
    for _ in range(60 - elapsed):
        b.predict(0.02)
    assert_array_equal(a.mean, b.mean)
    assert_array_equal(a.cov, b.cov)


def test_kernel_rounding_is_the_one_that_matches_numpy():
    """The 2 x 2 products are rounded as numpy's ``@`` rounds them here: the probe picks
    one rounding, and the other one does not reproduce numpy (so the probe decides)."""
    import windward.belief as belief_module

    fused = belief_module._kernel_rounding()
    if fused is None:  # a CPU / BLAS whose rounding the kernel cannot copy: see the next test
        pytest.skip("neither rounding reproduces numpy's @ here; the reference runs")
    steps, points, z = _interval(11)
    want = random_belief(11)
    want.fuse_steps(0.01, 60, steps, points, z, compiled=False)
    other = random_belief(11)
    other._fuse_compiled(0.01, 60, steps, points, z, not fused)
    assert not (np.array_equal(other.cov, want.cov) and np.array_equal(other.mean, want.mean))


def test_fuse_steps_runs_the_reference_where_no_rounding_matches(monkeypatch, caplog):
    """Where the probe finds no rounding equal to numpy's, fuse_steps warns once and runs
    the numpy reference: the same numbers as predict / update."""
    import windward.belief as belief_module

    monkeypatch.setattr(belief_module, "_ROUNDING", [])
    monkeypatch.setattr(belief_module, "_kernel_rounding", lambda: None)
    steps, points, z = _interval(5)
    got, want = random_belief(5), random_belief(5)
    with caplog.at_level("WARNING", logger="windward.belief"):
        got.fuse_steps(0.01, 60, steps, points, z, compiled=True)
        got2 = random_belief(5)
        got2.fuse_steps(0.01, 60, steps, points, z, compiled=True)
    want.fuse_steps(0.01, 60, steps, points, z, compiled=False)
    assert_array_equal(got.mean, want.mean)
    assert_array_equal(got.cov, want.cov)
    assert sum("matches numpy's rounding neither" in r.message for r in caplog.records) == 1


def test_fuse_steps_rejects_non_finite_measurements_as_update_does():
    steps, points, z = _interval(3)
    points[:] = 1.5  # all inside
    z[2, 1, 0] = np.nan
    a, b = random_belief(3), random_belief(3)
    for belief, compiled in ((a, True), (b, False)):
        with pytest.raises(ValueError, match="NaN or infinite"):
            belief.fuse_steps(0.01, 60, steps, points, z, compiled=compiled)
    # what came before the bad instant is applied, identically
    assert_array_equal(a.mean, b.mean)
    assert_array_equal(a.cov, b.cov)
    assert a.pending_dt == b.pending_dt
    with pytest.raises(ValueError, match="shape"):
        a.fuse_steps(0.01, 60, steps, points[:, :, :1], z)
