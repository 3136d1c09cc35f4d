"""Trajectory: spline derivatives vs finite differences, C2 continuity, limits, clamping; the
compiled splines against SciPy's CubicSpline and PPoly, bit for bit."""

import numpy as np
import pytest
from scipy.interpolate import CubicSpline, PPoly

from windward.planning.trajectory import Trajectory, cubic_spline_coefficients, evaluate_piecewise


@pytest.fixture(scope="module")
def traj():
    w = np.array([[1.0, 1.0], [4.0, 1.5], [6.0, 5.0], [9.0, 5.0], [9.5, 8.0]])
    return Trajectory.through_waypoints(w, speed=1.0, max_accel=1.0)


def test_derivatives_match_finite_differences(traj):
    rng = np.random.default_rng(0)
    t = rng.uniform(0.1, traj.duration - 0.1, 200)
    h = 1e-5
    fd_v = (traj.position(t + h) - traj.position(t - h)) / (2 * h)
    fd_a = (traj.velocity(t + h) - traj.velocity(t - h)) / (2 * h)
    np.testing.assert_allclose(traj.velocity(t), fd_v, atol=1e-6)
    np.testing.assert_allclose(traj.acceleration(t), fd_a, atol=1e-5)


def test_is_c2_across_knots(traj):
    knots = traj.knot_times[1:-1]
    eps = 1e-7
    for f in (traj.position, traj.velocity, traj.acceleration):
        np.testing.assert_allclose(f(knots - eps), f(knots + eps), atol=1e-5)


def test_rest_to_rest_within_speed_and_accel_limits(traj):
    t = np.linspace(0, traj.duration, 20000)
    speed = np.linalg.norm(traj.velocity(t), axis=-1)
    accel = np.linalg.norm(traj.acceleration(t), axis=-1)
    assert speed.max() <= 1.05 * 1.0
    assert accel.max() <= 1.0 + 1e-9
    assert speed.max() > 0.9  # it does cruise near the nominal speed
    np.testing.assert_allclose(traj.position(0.0), [1.0, 1.0])
    np.testing.assert_allclose(traj.position(traj.duration), [9.5, 8.0])
    np.testing.assert_allclose(traj.velocity([0.0, traj.duration]), 0.0, atol=1e-12)


def test_clamped_beyond_the_ends(traj):
    t = np.array([-3.0, traj.duration + 5.0])
    np.testing.assert_allclose(traj.position(t), [[1.0, 1.0], [9.5, 8.0]])
    np.testing.assert_array_equal(traj.velocity(t), 0.0)
    np.testing.assert_array_equal(traj.acceleration(t), 0.0)
    assert traj.reference(np.zeros((4, 3))).shape == (4, 3, 3, 2)


def test_straight_line_duration_matches_trapezoid_oracle():
    """A straight 16 m line at v = 1, ramps at a/2 = 0.5: the trapezoidal profile takes
    L / v + v / (a/2) = 18 s (the time spline follows it)."""
    tr = Trajectory.through_waypoints([[2.0, 5.0], [18.0, 5.0]], 1.0, 1.0)
    assert tr.duration == pytest.approx(18.0, rel=2e-3)
    t = np.linspace(0, tr.duration, 500)
    np.testing.assert_allclose(tr.position(t)[:, 1], 5.0, atol=1e-12)


def test_degenerate_and_bad_input():
    st = Trajectory.through_waypoints([[1.0, 2.0], [1.0, 2.0]], 1.0, 1.0)
    assert st.duration == 0.0
    np.testing.assert_allclose(st.position([0.0, 3.0]), [[1.0, 2.0], [1.0, 2.0]])
    with pytest.raises(ValueError, match="waypoints"):
        Trajectory.through_waypoints([[np.nan, 0.0]], 1.0, 1.0)
    with pytest.raises(ValueError, match="increasing"):
        Trajectory([0.0, 1.0, 1.0], np.zeros((3, 2)))


# --------------------------------------------------------------------------- vs SciPy
# The kernels transcribe scipy.interpolate.CubicSpline / PPoly: the oracle is SciPy itself,
# to the bit (times > 1 s apart make LAPACK's dgtsv swap rows at the clamped first row).


def _reference_through_waypoints(w, speed, max_accel, spacing=0.1):
    """``Trajectory.through_waypoints`` as it was written on SciPy's CubicSpline (eae5ad0):
    returns (times, points) of the time spline."""
    w = np.asarray(w, float)
    w = w[np.r_[True, np.linalg.norm(np.diff(w, axis=0), axis=1) > 1e-9]]
    if len(w) == 1:
        return np.zeros(1), w
    chord = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(w, axis=0), axis=1))]
    space = CubicSpline(chord, w, axis=0, bc_type="natural")
    n = max(int(np.ceil(chord[-1] / spacing)), 2) + 1
    u = np.linspace(0.0, chord[-1], n)
    pts, d1, d2 = space(u), space(u, 1), space(u, 2)
    ds = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    s = np.r_[0.0, np.cumsum(ds)]
    speed_d1 = np.linalg.norm(d1, axis=1)
    curvature = np.abs(d1[:, 0] * d2[:, 1] - d1[:, 1] * d2[:, 0]) / np.maximum(
        speed_d1**3, 1e-12)
    a_half = 0.5 * max_accel
    v = np.minimum(speed, np.sqrt(a_half / np.maximum(curvature, 1e-12)))
    v = np.minimum(v, np.sqrt(2 * a_half * s))
    v = np.minimum(v, np.sqrt(2 * a_half * (s[-1] - s)))
    for i in range(1, n):
        v[i] = min(v[i], np.sqrt(v[i - 1] ** 2 + 2 * a_half * ds[i - 1]))
    for i in range(n - 2, -1, -1):
        v[i] = min(v[i], np.sqrt(v[i + 1] ** 2 + 2 * a_half * ds[i]))
    times = np.r_[0.0, np.cumsum(2 * ds / np.maximum(v[:-1] + v[1:], 1e-12))]
    sp = CubicSpline(times, pts, axis=0, bc_type="clamped")
    check = np.linspace(0.0, times[-1], 20 * n)
    a_peak = float(np.max(np.linalg.norm(sp.derivative(2)(check), axis=-1)))
    v_peak = float(np.max(np.linalg.norm(sp.derivative(1)(check), axis=-1)))
    stretch = max(1.0, np.sqrt(a_peak / max_accel), v_peak / (1.05 * speed))
    return (times * stretch if stretch > 1.0 else times), pts


@pytest.mark.parametrize("bc", ["clamped", "natural"])
def test_spline_coefficients_are_scipys_to_the_bit(bc):
    rng = np.random.default_rng(1)
    for n in (2, 3, 4, 7, 60):
        for scale in (0.01, 1.0, 30.0):
            x = np.cumsum(rng.uniform(0.05, 2.0, n)) * scale
            x -= x[0]
            y = rng.normal(0, 3, (n, 2))
            ours = cubic_spline_coefficients(x, y, 1 if bc == "clamped" else 2)
            np.testing.assert_array_equal(ours, CubicSpline(x, y, axis=0, bc_type=bc).c)


def test_piecewise_evaluation_is_scipys_to_the_bit():
    rng = np.random.default_rng(2)
    x = np.cumsum(rng.uniform(0.1, 3.0, 12))
    c = rng.normal(0, 1, (4, 11, 2))
    xp = np.r_[rng.uniform(x[0] - 2, x[-1] + 2, 300), x, np.nan]  # outside, on knots, NaN
    for nu in range(5):
        np.testing.assert_array_equal(evaluate_piecewise(c, x, xp, nu), PPoly(c, x)(xp, nu))


def test_trajectory_evaluates_as_scipys_clamped_spline():
    rng = np.random.default_rng(3)
    times = np.r_[0.0, np.cumsum(rng.uniform(0.2, 2.5, 30))]
    pts = rng.normal(0, 2, (31, 2))
    tr = Trajectory(times, pts)
    sp = CubicSpline(times, pts, axis=0, bc_type="clamped")
    t = rng.uniform(0, times[-1], (7, 9))
    np.testing.assert_array_equal(tr.position(t), sp(t))
    np.testing.assert_array_equal(tr.velocity(t), sp.derivative(1)(t))
    np.testing.assert_array_equal(tr.acceleration(t), sp.derivative(2)(t))
    np.testing.assert_array_equal(tr.position(times[-1] + 1.0), sp(times[-1]))  # held


@pytest.mark.parametrize("seed", range(4))
def test_through_waypoints_is_the_scipy_reference_to_the_bit(seed):
    """Random polylines (duplicates, sharp turns, slow and fast limits, some stretched):
    the same knot times and points as the SciPy implementation it replaces."""
    rng = np.random.default_rng(seed)
    for _ in range(10):
        w = np.cumsum(rng.normal(0, 2, (int(rng.integers(2, 9)), 2)), axis=0)
        w[rng.integers(len(w))] = w[0]  # a repeated point
        if rng.random() < 0.3:
            w = np.insert(w, 1, w[0], axis=0)  # a consecutive duplicate
        speed, accel = rng.uniform(0.3, 3.0), rng.uniform(0.2, 4.0)
        spacing = float(rng.choice([0.1, 0.4, 0.8]))  # coarse samples: time is stretched
        try:
            times, pts = _reference_through_waypoints(w, speed, accel, spacing)
        except ValueError:  # an out-and-back polyline sampled coarsely: repeated times
            with pytest.raises(ValueError, match="increasing"):
                Trajectory.through_waypoints(w, speed, accel, spacing)
            continue
        tr = Trajectory.through_waypoints(w, speed, accel, spacing)
        np.testing.assert_array_equal(tr.knot_times, times)
        np.testing.assert_array_equal(tr.knot_points, pts)


def test_compiled_arange_and_clip_are_numpys_to_the_bit():
    # oracles: np.arange and np.clip themselves (the kernels transcribe them for the fleet)
    from windward.planning.trajectory import _arange, _clip

    rng = np.random.default_rng(7)
    for _ in range(300):
        start = rng.uniform(-5, 50) * rng.choice([1.0, 1e-3, 1e3])
        stop = start + rng.uniform(-1.0, 8.0)
        step = rng.choice([0.05, 0.1, 1 / 3, rng.uniform(1e-3, 2.0)])
        np.testing.assert_array_equal(_arange(start, stop, step), np.arange(start, stop, step),
                                      strict=True)
    t = np.array([-1.0, -0.0, 0.0, 0.3, 2.0, 2.5, np.nan, np.inf, -np.inf, 1e-300])
    for duration in (0.0, 2.0, 1e-9):
        np.testing.assert_array_equal(_clip(t, duration), np.clip(t, 0.0, duration),
                                      strict=True)
        assert np.array_equal(np.signbit(_clip(t, duration)), np.signbit(np.clip(t, 0.0,
                                                                                duration)))


@pytest.mark.parametrize("seed", range(4))
def test_nearest_time_is_the_window_and_its_argmin(seed):
    # oracle: the numpy code it replaced in the fleet (np.arange, argmin of the norm)
    rng = np.random.default_rng(seed)
    w = np.cumsum(rng.normal(0, 2.0, (int(rng.integers(2, 9)), 2)), axis=0)
    for traj in (Trajectory.through_waypoints(w, 1.0, 1.0), Trajectory.stationary(w[0])):
        d = traj.duration
        for _ in range(30):
            start = rng.uniform(-0.5, d + 0.5)
            stop = min(start + rng.uniform(-0.2, 4.0), d) + 1e-9
            p = traj.position(rng.uniform(0, d)) + rng.normal(0, 0.5, 2)
            times = np.arange(start, stop, 0.05)
            want = (None if len(times) == 0 else
                    float(times[np.argmin(np.linalg.norm(traj.position(times) - p, axis=-1))]))
            assert traj.nearest_time(start, stop, 0.05, p) == want
    with pytest.raises(ValueError, match="arange"):
        traj.nearest_time(np.nan, 1.0, 0.05, [0.0, 0.0])
    moving = Trajectory.through_waypoints(w, 1.0, 1.0)
    for start, stop, step in [(-1e308, 1e308, 1.0), (0.0, 1e300, 1e-300), (0.0, 1.0, 0.0)]:
        with pytest.raises(ValueError, match="arange"):  # as np.arange: no finite length
            moving.nearest_time(start, stop, step, [0.0, 0.0])
