"""World grid, occupancy and the true disturbance field (issue 2, section 3).

Oracles: exact cell arithmetic on dyadic cell sizes, a brute-force occupancy
by dense sampling of every cell, the closed-form jet and vortex profiles,
SciPy's RegularGridInterpolator for gridded fields, and Monte Carlo moments
with standard-error tolerances for the gust noise.
"""

from __future__ import annotations

import math
import random
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose, assert_array_equal
from scipy.interpolate import RegularGridInterpolator

from windward.geometry import Grid, occupancy_grid, point_in_obstacle, world_grid
from windward.scenario import (
    GridComponent,
    JetComponent,
    Rect,
    UniformComponent,
    VortexComponent,
    load_scenario,
)
from windward.world import DisturbanceField, field_from_config

SETTINGS = settings(max_examples=30, deadline=None)

# 4 x 3 cells of 0.5 m from (1, -2): y in [1, 3], z in [-2, -0.5]; dyadic, so edges are exact
GRID = Grid((1.0, -2.0), (4, 3), 0.5)


# --------------------------------------------------------------------------- Grid


@pytest.mark.parametrize(
    "point, cell",
    [
        ((1.0, -2.0), (0, 0)),  # lower-left corner
        ((3.0, -0.5), (3, 2)),  # upper-right corner: the upper edge belongs to the last cell
        ((3.0, -2.0), (3, 0)),
        ((1.0, -0.5), (0, 2)),
        ((1.5, -1.5), (1, 1)),  # an interior corner belongs to the cell above and right
        ((1.5, -1.75), (1, 0)),  # an interior edge likewise
        ((1.49, -1.51), (0, 0)),
        ((2.999999, -0.500001), (3, 2)),
        ((2.2, -1.2), (2, 1)),
    ],
)
def test_cell_of_edges_and_corners(point, cell):
    assert GRID.cell_of(point).tolist() == list(cell)
    assert GRID.contains(np.array(point))


@pytest.mark.parametrize(
    "point",
    [
        (0.999, -1.0),
        (3.001, -1.0),
        (2.0, -2.001),
        (2.0, -0.499),
        (np.nan, -1.0),
        (2.0, np.inf),
        (-np.inf, -1.0),
    ],
)
def test_cell_of_outside_raises(point):
    with pytest.raises(ValueError, match="outside the grid"):
        GRID.cell_of(point)
    with pytest.raises(ValueError):  # one bad point among good ones
        GRID.cell_of([(2.0, -1.0), point, (1.0, -2.0)])
    assert not GRID.contains(np.array(point))


def test_cell_of_shape_errors_and_leading_shapes():
    with pytest.raises(ValueError, match=r"\(\.\.\., 2\)"):
        GRID.cell_of([1.0, -1.0, 0.0])
    pts = np.stack(np.meshgrid(np.linspace(1, 3, 5), np.linspace(-2, -0.5, 3), indexing="ij"), -1)
    assert GRID.cell_of(pts).shape == (5, 3, 2)
    assert GRID.cell_of(pts[None]).shape == (1, 5, 3, 2)
    assert GRID.cell_of(np.empty((0, 2))).shape == (0, 2)
    assert_array_equal(GRID.cell_of(pts).reshape(-1, 2), GRID.cell_of(pts.reshape(-1, 2)))


@SETTINGS
@given(
    st.lists(
        st.tuples(st.floats(1.0, 3.0), st.floats(-2.0, -0.5)), min_size=1, max_size=20
    )
)
def test_cell_of_returns_the_closed_cell_holding_the_point(points):
    p = np.array(points)
    idx = GRID.cell_of(p)
    assert idx.dtype.kind == "i"
    assert np.all((idx >= 0) & (idx < np.array(GRID.shape)))
    lo = np.array(GRID.origin) + idx * GRID.cell_size
    assert np.all((lo <= p) & (p <= lo + GRID.cell_size))
    # half-open cells [lo, lo + h) except on the upper boundary of the grid
    upper = np.array([GRID.extent[1], GRID.extent[3]])
    assert np.all((p < lo + GRID.cell_size) | (p == upper))


def test_centers_shape_and_values():
    c = GRID.centers()
    assert c.shape == (4, 3, 2)
    for iy in range(4):
        for iz in range(3):
            assert c[iy, iz].tolist() == [1.0 + 0.5 * iy + 0.25, -2.0 + 0.5 * iz + 0.25]
            assert GRID.cell_of(c[iy, iz]).tolist() == [iy, iz]
            assert_allclose(GRID.center_of((iy, iz)), c[iy, iz])
    cells = np.stack(np.meshgrid(np.arange(4), np.arange(3), indexing="ij"), -1)
    assert_array_equal(GRID.cell_of(c), cells)
    assert_array_equal(
        GRID.flat_index(cells), np.ravel_multi_index((cells[..., 0], cells[..., 1]), GRID.shape)
    )
    assert GRID.n_cells == 12 and GRID.extent == (1.0, 3.0, -2.0, -0.5)


@pytest.mark.parametrize(
    "args",
    [((0, 0), (0, 3), 1.0), ((0, 0), (3, -1), 1.0), ((0, 0), (3, 3), 0.0),
     ((0, 0), (3, 3), -1.0), ((0, 0), (3, 3), np.nan), ((0, 0), (3, 3), np.inf)],
)
def test_grid_rejects_bad_arguments(args):
    with pytest.raises(ValueError):
        Grid(*args)


def test_world_grid_covers_the_bounds():
    s = load_scenario("paper")
    g = world_grid(s.world)
    b = s.world.bounds
    assert g.shape == (40, 20) and g.cell_size == 0.5
    assert g.extent == (b.y_min, b.y_max, b.z_min, b.z_max)


# --------------------------------------------------------------------------- occupancy


def _rect_distance(points: np.ndarray, r: Rect) -> np.ndarray:
    """Euclidean distance from (..., 2) points to a closed rectangle (0 inside)."""
    dy = np.maximum.reduce([r.y_min - points[..., 0], np.zeros(points.shape[:-1]),
                            points[..., 0] - r.y_max])
    dz = np.maximum.reduce([r.z_min - points[..., 1], np.zeros(points.shape[:-1]),
                            points[..., 1] - r.z_max])
    return np.hypot(dy, dz)


def _sampled_clearance(grid: Grid, obstacles, n: int = 21) -> tuple[np.ndarray, float]:
    """Min distance from n x n samples (edges included) of every cell to any obstacle,
    and the sampling error bound: every cell point is within that of a sample, and the
    distance to a set is 1-Lipschitz."""
    t = np.linspace(0.0, grid.cell_size, n)
    lo = np.array(grid.origin) + np.stack(
        np.meshgrid(np.arange(grid.shape[0]), np.arange(grid.shape[1]), indexing="ij"), -1
    ) * grid.cell_size
    offsets = np.stack(np.meshgrid(t, t, indexing="ij"), -1).reshape(-1, 2)
    samples = lo[:, :, None, :] + offsets  # (ny, nz, n*n, 2)
    d = np.full(grid.shape, np.inf)
    for ob in obstacles:
        d = np.minimum(d, _rect_distance(samples, ob).min(axis=-1))
    return d, (t[1] - t[0]) * math.sqrt(2) / 2


rects = st.builds(
    lambda y, z, w, h: Rect(y_min=y, y_max=y + w, z_min=z, z_max=z + h),
    st.floats(-1.0, 5.0),
    st.floats(-1.0, 3.0),
    st.floats(0.05, 2.5),
    st.floats(0.05, 2.0),
)


@SETTINGS
@given(st.lists(rects, min_size=1, max_size=3), st.floats(0.02, 1.0))
def test_occupancy_against_dense_sampling(obstacles, inflate):
    """A cell is blocked iff some point of it lies within ``inflate`` of a rectangle."""
    grid = Grid((0.0, 0.0), (10, 6), 0.5)
    occ = occupancy_grid(grid, obstacles, inflate)
    assert occ.shape == grid.shape and occ.dtype == bool
    clearance, err = _sampled_clearance(grid, obstacles)
    must_block = clearance < inflate  # a sample (a cell point) is that close
    must_free = clearance - err > inflate  # every cell point is farther
    assert np.all(occ[must_block]), "cells with a sample within the radius must be blocked"
    assert not np.any(occ[must_free]), "cells entirely beyond the radius must be free"
    # the ambiguous band is thin: the test is not vacuous
    assert np.count_nonzero(~(must_block | must_free)) <= grid.n_cells // 3


def test_occupancy_without_inflation_is_the_overlapping_cells():
    grid = Grid((0.0, 0.0), (8, 6), 0.5)
    # aligned with cell edges: exactly cells iy 2..4, iz 1..2 (touching neighbours stay free)
    ob = Rect(y_min=1.0, y_max=2.5, z_min=0.5, z_max=1.5)
    expected = np.zeros(grid.shape, bool)
    expected[2:5, 1:3] = True
    assert_array_equal(occupancy_grid(grid, [ob], 0.0), expected)
    # a sliver inside one cell blocks that cell only
    sliver = Rect(y_min=3.1, y_max=3.2, z_min=2.6, z_max=2.7)
    only = np.zeros(grid.shape, bool)
    only[6, 5] = True
    assert_array_equal(occupancy_grid(grid, [sliver], 0.0), only)
    # inflated: blocked iff the Euclidean gap between cell and rectangle is < the radius;
    # gaps by hand: cells iy 0..7 lie 0.5, 0, -, -, -, 0, 0.5, 1.0 m from [1, 2.5] along y
    # ("-": overlap), cells iz 0..5 lie 0, -, -, 0, 0.5, 1.0 m from [0.5, 1.5] along z
    gap_y = np.array([0.5, 0, 0, 0, 0, 0, 0.5, 1.0])
    gap_z = np.array([0, 0, 0, 0, 0.5, 1.0])
    gap = np.hypot(gap_y[:, None], gap_z[None, :])
    for radius in (0.3, 0.6, 0.75, 1.2):
        assert_array_equal(occupancy_grid(grid, [ob], radius), gap < radius)
    assert not occupancy_grid(grid, [], 1.0).any()


def test_bundled_targets_and_starts_are_in_free_cells():
    for name in ("paper", "paper-center3x", "crossing"):
        s = load_scenario(name)
        grid = world_grid(s.world)
        free = ~occupancy_grid(grid, s.world.obstacles, s.vehicle.radius_m)
        pts = np.array([t.position for t in s.targets] + list(s.team.starts))
        cells = grid.cell_of(pts)
        assert free[cells[:, 0], cells[:, 1]].all()


@SETTINGS
@given(st.lists(rects, min_size=1, max_size=3), st.floats(0.0, 1.0))
def test_point_in_obstacle_is_the_distance_test(obstacles, inflate):
    rng = np.random.default_rng(3)
    pts = rng.uniform([-2, -2], [8, 6], size=(200, 2))
    d = np.min([_rect_distance(pts, ob) for ob in obstacles], axis=0)
    hit = point_in_obstacle(pts, obstacles, inflate)
    clear = np.abs(d - inflate) > 1e-9
    assert_array_equal(hit[clear], (d <= inflate)[clear])
    assert point_in_obstacle(pts.reshape(20, 10, 2), obstacles, inflate).shape == (20, 10)


# --------------------------------------------------------------------------- field components


def test_uniform_component_is_exact_everywhere():
    f = DisturbanceField([UniformComponent(type="uniform", force_N=(0.3, -1.25), gust_std_N=0.2)])
    pts = np.random.default_rng(0).uniform(-100, 100, size=(7, 5, 2))
    assert_array_equal(f.mean(pts), np.broadcast_to([0.3, -1.25], (7, 5, 2)))
    assert_allclose(f.gust_variance(pts), np.full((7, 5, 2), 0.04))
    assert_array_equal(DisturbanceField([]).mean(pts), np.zeros((7, 5, 2)))


def test_jet_peak_at_centre_and_gaussian_decay():
    c, d, s, w, length = np.array([2.0, 1.0]), np.array([3.0, 4.0]), 2.5, 0.7, 1.9
    jet = JetComponent(type="jet", center=tuple(c), direction=tuple(d), strength_N=s,
                       width_m=w, length_m=length, gust_std_N=0.3)
    f = DisturbanceField([jet])
    u = d / np.linalg.norm(d)  # (0.6, 0.8)
    n = np.array([-u[1], u[0]])
    assert_allclose(f.mean(c), s * u, rtol=1e-14)
    rng = np.random.default_rng(1)
    a, b = rng.normal(0, 2, size=(2, 500))  # across and along the axis
    pts = c + a[:, None] * n + b[:, None] * u
    expected = s * np.exp(-(a**2) / (2 * w**2) - b**2 / (2 * length**2))[:, None] * u
    assert_allclose(f.mean(pts), expected, rtol=1e-12, atol=1e-15)
    # one sigma across the axis: exp(-1/2) of the peak
    assert_allclose(np.linalg.norm(f.mean(c + w * n)), s * math.exp(-0.5), rtol=1e-12)
    assert np.all(np.linalg.norm(f.mean(pts), axis=-1) <= s * (1 + 1e-12))
    # gust variance follows the envelope (std^2 times the Gaussian profile)
    env = np.exp(-(a**2) / (2 * w**2) - b**2 / (2 * length**2))
    assert_allclose(f.gust_variance(pts), 0.09 * env[:, None] * np.ones(2), rtol=1e-12)


def test_jet_default_length_is_effectively_unbounded():
    jet = JetComponent(type="jet", center=(0.0, 0.0), direction=(1.0, 0.0), strength_N=1.0,
                       width_m=1.0)
    f = DisturbanceField([jet])
    assert_allclose(f.mean([[50.0, 0.0], [-300.0, 0.0]]), [[1.0, 0.0], [1.0, 0.0]], rtol=1e-9)


@pytest.mark.parametrize("strength", [0.6, -1.3])
def test_vortex_is_tangential_and_peaks_on_the_core_radius(strength):
    c, rc = np.array([16.5, 6.0]), 1.5
    f = DisturbanceField([VortexComponent(type="vortex", center=tuple(c), strength_N=strength,
                                          core_radius_m=rc)])
    angles = np.linspace(0, 2 * np.pi, 37)
    ring = c + rc * np.stack([np.cos(angles), np.sin(angles)], -1)
    force = f.mean(ring)
    assert_allclose(np.linalg.norm(force, axis=-1), abs(strength), rtol=1e-12)
    radial = ring - c
    assert_allclose(np.einsum("ij,ij->i", force, radial), 0.0, atol=1e-12)
    # counter-clockwise for strength > 0: z-component of radial x force has its sign
    cross = radial[:, 0] * force[:, 1] - radial[:, 1] * force[:, 0]
    assert np.all(np.sign(cross) == np.sign(strength))
    # |F| along a ray is largest at the core radius, vanishes at the centre and far away
    r = np.linspace(0, 20 * rc, 4001)
    mag = np.linalg.norm(f.mean(c + r[:, None] * np.array([0.0, 1.0])), axis=-1)
    assert abs(r[np.argmax(mag)] - rc) <= r[1] - r[0]
    assert mag.max() <= abs(strength) * (1 + 1e-12)
    peak = np.argmax(mag)
    assert mag[0] == 0.0
    assert np.all(np.diff(mag[: peak + 1]) >= 0) and np.all(np.diff(mag[peak:]) <= 0)
    assert mag[-1] < 0.2 * mag[peak]  # decays far from the core


def _grid_field(tmp_path, values, origin=(1.0, -0.5), spacing=0.5, gust=0.0):
    path = tmp_path / "field.npy"
    np.save(path, values)
    comp = GridComponent(type="grid", path=str(path), origin=origin, spacing_m=spacing,
                         gust_std_N=gust)
    return DisturbanceField([comp])


def test_grid_component_reproduces_samples_and_is_bilinear(tmp_path):
    rng = np.random.default_rng(2)
    values = rng.normal(size=(6, 4, 2))
    origin, h = np.array([1.0, -0.5]), 0.5
    f = _grid_field(tmp_path, values, tuple(origin), h)
    ys, zs = origin[0] + h * np.arange(6), origin[1] + h * np.arange(4)
    nodes = np.stack(np.meshgrid(ys, zs, indexing="ij"), -1)
    assert_allclose(f.mean(nodes), values, rtol=1e-13, atol=1e-13)
    oracle = RegularGridInterpolator((ys, zs), values, method="linear")
    pts = rng.uniform([ys[0], zs[0]], [ys[-1], zs[-1]], size=(400, 2))
    assert_allclose(f.mean(pts), oracle(pts), rtol=1e-12, atol=1e-12)
    # on the far edges (the last sample row and column) too
    edge = np.column_stack([np.full(5, ys[-1]), np.linspace(zs[0], zs[-1], 5)])
    assert_allclose(f.mean(edge), oracle(edge), rtol=1e-12, atol=1e-12)
    # outside the samples: clamped to the edge
    outside = rng.uniform([ys[0] - 3, zs[0] - 3], [ys[-1] + 3, zs[-1] + 3], size=(200, 2))
    clamped = np.clip(outside, [ys[0], zs[0]], [ys[-1], zs[-1]])
    assert_allclose(f.mean(outside), oracle(clamped), rtol=1e-12, atol=1e-12)


def test_grid_component_gust_envelope_is_relative_magnitude(tmp_path):
    values = np.zeros((3, 3, 2))
    values[1, 1] = [3.0, 4.0]  # peak |F| = 5
    values[0, 0] = [0.0, 1.0]
    f = _grid_field(tmp_path, values, (0.0, 0.0), 1.0, gust=(0.2, 0.4))
    pts = np.array([[1.0, 1.0], [0.0, 0.0], [2.0, 2.0]])
    env = np.array([1.0, 0.2, 0.0])
    assert_allclose(f.gust_variance(pts), env[:, None] * [0.04, 0.16], rtol=1e-12)


# --------------------------------------------------------------------------- sampling


def _paper_like_field():
    return DisturbanceField(
        [
            UniformComponent(type="uniform", force_N=(0.3, 0.0), gust_std_N=0.05),
            JetComponent(type="jet", center=(10.0, 5.0), direction=(1.0, -0.5), strength_N=2.5,
                         width_m=1.5, length_m=2.5, gust_std_N=(0.3, 0.15)),
            VortexComponent(type="vortex", center=(16.5, 6.0), strength_N=0.6,
                            core_radius_m=1.5, gust_std_N=0.1),
        ]
    )


def _documented_gust_variance(points):
    """Sum over components of gust_std^2 x envelope (uniform 1, jet Gaussian profile,
    vortex |F| / strength), written out from the component formulas."""
    p = np.asarray(points, float)
    u = np.array([1.0, -0.5]) / math.sqrt(1.25)
    n = np.array([-u[1], u[0]])
    d = p - [10.0, 5.0]
    jet_env = np.exp(-0.5 * ((d @ n) / 1.5) ** 2 - 0.5 * ((d @ u) / 2.5) ** 2)
    r = np.linalg.norm(p - [16.5, 6.0], axis=-1)
    vortex_env = 2 * r * 1.5 / (r**2 + 1.5**2)
    return (
        0.05**2 * np.ones(2)
        + jet_env[..., None] * np.array([0.3**2, 0.15**2])
        + vortex_env[..., None] * 0.1**2
    )


def test_sample_moments_match_mean_and_documented_gust_variance(rng):
    f = _paper_like_field()
    where = np.array([[10.0, 5.0], [11.0, 4.0], [16.5, 7.5], [2.0, 2.0], [13.0, 6.0]])
    n = 40_000
    draws = f.sample(np.broadcast_to(where, (n, *where.shape)), rng)  # (n, 5, 2)
    var = _documented_gust_variance(where)
    assert_allclose(f.gust_variance(where), var, rtol=1e-12)
    mean = f.mean(where)
    # sample mean: standard error sqrt(var / n); 5 standard errors (~6e-7 false alarm each)
    assert np.all(np.abs(draws.mean(axis=0) - mean) <= 5 * np.sqrt(var / n))
    # sample variance of a normal: standard error var * sqrt(2 / (n - 1))
    s2 = draws.var(axis=0, ddof=1)
    assert np.all(np.abs(s2 - var) <= 5 * var * math.sqrt(2 / (n - 1)))
    # axes independent: sample covariance has standard error sqrt(var_y var_z / n)
    cov_yz = np.mean((draws[..., 0] - mean[:, 0]) * (draws[..., 1] - mean[:, 1]), axis=0)
    assert np.all(np.abs(cov_yz) <= 5 * np.sqrt(var[:, 0] * var[:, 1] / n))


def _global_random_states() -> tuple:
    """The hidden random states a library could draw from: NumPy's legacy global
    RandomState and the standard library's ``random``."""
    # reading the legacy global state is the point here, not drawing from it
    kind, keys, pos, has_gauss, cached = np.random.get_state()  # noqa: NPY002
    return (kind, keys.copy(), pos, has_gauss, cached), random.getstate()


def test_sample_without_gusts_is_the_mean_and_uses_only_the_given_generator():
    f = DisturbanceField([UniformComponent(type="uniform", force_N=(1.0, 2.0))])
    pts = np.zeros((4, 2))
    assert_array_equal(f.sample(pts, np.random.default_rng(0)), f.mean(pts))
    g = _paper_like_field()
    paper = load_scenario("paper")
    (kind, keys, pos, has_gauss, cached), py_state = _global_random_states()
    gen = np.random.default_rng(5)
    before = gen.bit_generator.state
    a = g.sample(pts + 10, gen)
    assert gen.bit_generator.state != before, "the draws must come from the given generator"
    b = g.sample(pts + 10, np.random.default_rng(5))
    c = g.sample(pts + 10, np.random.default_rng(6))
    g.mean(pts + 10)
    g.gust_variance(pts + 10)
    field_from_config(paper.field).on_grid(world_grid(paper.world))
    assert_array_equal(a, b)
    assert np.all(a != c), "another seed, other gusts: no hidden fixed-seed generator"
    (kind2, keys2, pos2, has_gauss2, cached2), py_state2 = _global_random_states()
    assert (kind2, pos2, has_gauss2, cached2) == (kind, pos, has_gauss, cached)
    assert_array_equal(keys2, keys)
    assert py_state2 == py_state


@pytest.mark.parametrize("shape", [(), (1,), (7,), (3, 4), (2, 3, 4), (0,)])
def test_any_leading_shape(shape, rng):
    f = _paper_like_field()
    pts = rng.uniform([0, 0], [20, 10], size=(*shape, 2))
    flat = pts.reshape(-1, 2)
    for method in (f.mean, f.gust_variance):
        out = method(pts)
        assert out.shape == (*shape, 2)
        assert_allclose(out.reshape(-1, 2), method(flat), rtol=1e-14)
    s = f.sample(pts, rng)
    assert s.shape == (*shape, 2) and np.all(np.isfinite(s))


def test_on_grid_and_field_from_config():
    s = load_scenario("paper")
    grid = world_grid(s.world)
    f = field_from_config(s.field)
    on = f.on_grid(grid)
    assert on.shape == (*grid.shape, 2)
    assert_allclose(on, f.mean(grid.centers()))
    # the strongest cell of the truth is next to the jet centre, about the jet's strength
    mag = np.linalg.norm(on, axis=-1)
    jet = s.field.components[1]
    iy, iz = np.unravel_index(np.argmax(mag), mag.shape)
    assert np.linalg.norm(grid.center_of((iy, iz)) - jet.center) <= grid.cell_size
    assert abs(mag.max() - jet.strength_N) < 0.5


# --------------------------------------------------------------------------- mutation gaps
# Tests written from the surviving mutants of windward.geometry (TESTING.md record).


def test_grid_normalises_its_fields_to_float_and_int_tuples():
    g = Grid([2, -3], np.array([4.0, 1.0]), 1)
    assert g.origin == (2.0, -3.0) and all(type(v) is float for v in g.origin)
    assert g.shape == (4, 1) and all(type(v) is int for v in g.shape)
    assert g.cell_size == 1.0 and type(g.cell_size) is float
    assert g == Grid((2.0, -3.0), (4, 1), 1.0)
    assert hash(g) == hash(Grid((2.0, -3.0), (4, 1), 1.0))
    assert g.extent == (2.0, 6.0, -3.0, -2.0)


@pytest.mark.parametrize("shape", [(1, 1), (1, 3), (3, 1)])
def test_a_single_row_or_column_is_a_grid(shape):
    g = Grid((0.0, 0.0), shape, 0.5)
    assert g.n_cells == shape[0] * shape[1]
    assert g.cell_of([[0.25, 0.25]]).tolist() == [[0, 0]]


def test_grid_errors_name_the_field():
    with pytest.raises(ValueError, match=r"^Grid shape must be positive, got \(0, 3\)$"):
        Grid((0, 0), (0, 3), 1.0)
    with pytest.raises(ValueError, match=r"^Grid cell_size must be > 0, got -1.0$"):
        Grid((0, 0), (3, 3), -1.0)


def test_cell_of_error_names_the_first_outside_point():
    g = Grid((0.0, 0.0), (4, 4), 1.0)
    with pytest.raises(ValueError, match=r"^point \(5, 1\) lies outside the grid y \[0, 4\]"):
        g.cell_of([[1.0, 1.0], [5.0, 1.0], [2.0, 7.0]])


def test_world_grid_of_bounds_away_from_the_origin():
    world = SimpleNamespace(
        bounds=SimpleNamespace(y_min=-2.0, y_max=6.0, z_min=1.0, z_max=4.0), cell_size_m=0.5
    )
    g = world_grid(world)
    assert g == Grid((-2.0, 1.0), (16, 6), 0.5)


def test_obstacle_tests_default_to_no_inflation_and_include_the_boundary():
    rect = SimpleNamespace(y_min=1.0, y_max=2.0, z_min=1.0, z_max=2.0)
    g = Grid((0.0, 0.0), (4, 4), 1.0)
    np.testing.assert_array_equal(occupancy_grid(g, [rect]), occupancy_grid(g, [rect], 0.0))
    assert occupancy_grid(g, [rect]).sum() == 1  # only cell (1, 1): touching is no overlap
    pts = np.array([[1.0, 1.5], [2.0, 2.0], [0.5, 1.5], [2.6, 1.5]])
    np.testing.assert_array_equal(point_in_obstacle(pts, [rect]), [True, True, False, False])
    # a point exactly inflate_m away is inside (closed distance test)
    assert point_in_obstacle(np.array([[2.5, 1.5]]), [rect], 0.5).tolist() == [True]
