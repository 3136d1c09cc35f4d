"""Trajectory: spline derivatives vs finite differences, C2 continuity, limits, clamping."""

import numpy as np
import pytest

from windward.planning.trajectory import Trajectory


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
