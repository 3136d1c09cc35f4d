"""Closed-loop quadrotor (eq. 1): analytic oracles for equilibrium, offset, tracking, limits."""

import numpy as np
import pytest

from windward import load_scenario
from windward.quadrotor import (
    QuadrotorParams,
    closed_loop_derivative,
    control,
    hover_state,
    rk4_step,
    simulate,
)


@pytest.fixture(scope="module")
def params():
    return QuadrotorParams.from_config(load_scenario("paper").vehicle)


def hold(point):
    point = np.asarray(point, float)

    def ref(t):
        out = np.zeros((len(t), *point.shape[:-1], 3, 2))
        out[..., 0, :] = point
        return out

    return ref


def test_from_config_copies_the_vehicle_section():
    v = load_scenario("paper").vehicle
    p = QuadrotorParams.from_config(v)
    assert (p.mass, p.inertia, p.kp, p.kv, p.kR, p.kOmega, p.max_thrust, p.max_moment) == (
        v.mass_kg, v.inertia_kgm2, v.kp, v.kv, v.kR, v.kOmega, v.max_thrust_N, v.max_moment_Nm
    )
    with pytest.raises(ValueError, match="mass"):
        QuadrotorParams(-1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0)


def test_hover_is_an_equilibrium(params):
    x = hover_state([[3.0, 4.0], [10.0, 1.0]])
    p = x[:, :2]
    xdot, sat = closed_loop_derivative(params, x, p, np.zeros(2), np.zeros(2), np.zeros((2, 2)))
    np.testing.assert_allclose(xdot, 0.0, atol=1e-12)
    assert not sat.any()
    u = control(params, x, p, [0, 0], [0, 0])
    np.testing.assert_allclose(u.thrust, params.mass * params.gravity)
    r = simulate(params, x[0], hold(p[0]), 500, 0.01)
    np.testing.assert_allclose(r.x[-1], x[0], atol=1e-12)


@pytest.mark.parametrize("force", [(0.4, -0.3), (-1.0, 0.5), (1.5, 0.0)])
def test_constant_disturbance_leaves_offset_D_over_kp(params, force):
    """No integral action: the equilibrium of eq. (1) under constant D is e = D / kp
    (force balance F b(theta) = m g e2 - D with theta = theta_d gives -kp e + D = 0)."""
    d = np.asarray(force)
    target = np.array([10.0, 5.0])
    r = simulate(params, hover_state(target), hold(target), 3000, 0.01, lambda x, k: d)
    np.testing.assert_allclose(r.x[-1, :2] - target, d / params.kp, atol=1e-6)
    np.testing.assert_allclose(r.x[-1, 3:], 0.0, atol=1e-6)


def _l1_norm_second_order(mass, damping, stiffness):
    """||h||_1 of the impulse response of 1 / (mass s^2 + damping s + stiffness)."""
    t = np.linspace(0.0, 40.0 * mass / damping + 40.0 * np.sqrt(mass / stiffness), 400_001)
    disc = damping**2 - 4 * mass * stiffness
    if disc < 0:
        sigma = damping / (2 * mass)
        wd = np.sqrt(-disc) / (2 * mass)
        h = np.exp(-sigma * t) * np.sin(wd * t) / (mass * wd)
    else:
        r1 = (-damping + np.sqrt(disc)) / (2 * mass)
        r2 = (-damping - np.sqrt(disc)) / (2 * mass)
        h = (np.exp(r1 * t) - np.exp(r2 * t)) / (mass * (r1 - r2))
    return float(np.sum(np.abs(h)) * (t[1] - t[0]))


def test_circle_at_nominal_speed_is_tracked_within_derived_bound(params):
    """Tracking bound for a circle of radius r at speed v (omega = v / r), no disturbance.

    Derivation (first order in the errors). With theta = theta_d and no saturation
    the thrust vector equals f exactly, so the position error e = p - p_d obeys
    ``m e'' + kv e' + kp e = w`` with ``|w| = |f| |sin(theta - theta_d)| <= |f| |Delta|``.
    With dtheta_d = 0 in the controller the attitude error Delta = theta - theta_d obeys
    ``J Delta'' + kOmega Delta' + kR Delta = -(kOmega theta_d' + J theta_d'')``. Starting on
    the reference (theta = theta_ref, dtheta = theta_ref') both start at rest, so by the
    L1 bound of a stable LTI system ``|Delta| <= ||g||_1 max|u|`` and
    ``|e| <= ||h||_1 f_max |Delta|``, f_max = m (g + r omega^2). theta_d differs from
    theta_ref = atan2(-a_y, g + a_z) by delta ~ (kp |e| + kv omega |e|) / (m g), which feeds
    back through ``kOmega delta'`` (frequency omega); the small-gain factor
    gamma = kOmega omega (kp + kv omega) / (m g) ||g||_1 ||h||_1 f_max inflates the bound by
    1 / (1 - gamma). RK4 error at dt = 0.01 is orders below.
    """
    r_m, v = 2.0, load_scenario("paper").planning.nominal_speed_mps
    w = v / r_m
    center = np.array([10.0, 5.0])

    def circle(t):
        t = np.asarray(t, float)
        c, s = np.cos(w * t), np.sin(w * t)
        out = np.empty((len(t), 3, 2))
        out[:, 0] = center + r_m * np.stack([c, s], -1)
        out[:, 1] = r_m * w * np.stack([-s, c], -1)
        out[:, 2] = -r_m * w * w * np.stack([c, s], -1)
        return out

    g = params.gravity
    tt = np.linspace(0, 4 * np.pi / w, 20001)
    ref = circle(tt)
    theta_ref = np.arctan2(-ref[:, 2, 0], g + ref[:, 2, 1])
    d1 = np.gradient(theta_ref, tt)
    d2 = np.gradient(d1, tt)
    u_max = np.max(np.abs(params.kOmega * d1 + params.inertia * d2))
    g1 = _l1_norm_second_order(params.inertia, params.kOmega, params.kR)
    h1 = _l1_norm_second_order(params.mass, params.kv, params.kp)
    f_max = params.mass * (g + r_m * w * w)
    first_order = h1 * f_max * g1 * u_max
    gamma = (
        params.kOmega * w * (params.kp + params.kv * w) / (params.mass * g) * g1 * h1 * f_max
    )
    assert gamma < 1
    bound = first_order / (1 - gamma)

    x0 = np.zeros(6)
    x0[:2] = ref[0, 0]
    x0[3:5] = ref[0, 1]
    x0[2] = theta_ref[0]
    x0[5] = d1[0]
    n = int(round(4 * np.pi / w / 0.01))
    sim = simulate(params, x0, circle, n, 0.01)
    err = np.linalg.norm(sim.x[:, :2] - circle(sim.t)[:, 0], axis=-1)
    assert not sim.saturated.any()
    assert err.max() <= bound
    # the bound is not vacuous: the error is of its order, not zero
    assert err.max() > 0.1 * bound


def test_limits_hold_on_every_step(params):
    """A far step and a strong gust push both limits; the applied F, M stay inside."""
    rng = np.random.default_rng(3)
    x0 = hover_state(np.array([[1.0, 1.0], [5.0, 5.0], [2.0, 8.0]]))
    target = np.array([[15.0, 9.0], [0.0, 0.0], [12.0, 1.0]])
    r = simulate(
        params, x0, hold(target), 800, 0.01, lambda x, k: rng.normal(0.0, 3.0, (3, 2))
    )
    assert np.all(r.thrust >= 0) and np.all(r.thrust <= params.max_thrust)
    assert np.all(np.abs(r.moment) <= params.max_moment)
    # both limits are actually reached, so the assertion above is not vacuous
    assert np.isclose(r.thrust, params.max_thrust).any()
    assert np.isclose(np.abs(r.moment), params.max_moment).any()
    assert r.saturated.any()
    # and for arbitrary states and references at every RK4 stage input
    x = rng.normal(0, 3, (1000, 6))
    u = control(params, x, rng.normal(0, 5, (1000, 2)), rng.normal(0, 3, (1000, 2)),
                rng.normal(0, 5, (1000, 2)))
    assert np.all((u.thrust >= 0) & (u.thrust <= params.max_thrust))
    assert np.all(np.abs(u.moment) <= params.max_moment)


def test_batched_equals_looped(params):
    rng = np.random.default_rng(0)
    x0 = hover_state(rng.uniform(2, 8, (2, 3, 2)))
    x0[..., 3:5] = rng.normal(0, 0.5, (2, 3, 2))
    targets = rng.uniform(2, 8, (2, 3, 2))
    forces = rng.normal(0, 0.8, (2, 3, 2))
    batched = simulate(params, x0, hold(targets), 200, 0.01, lambda x, k: forces * np.cos(0.01 * k))
    for i in range(2):
        for j in range(3):
            single = simulate(
                params, x0[i, j], hold(targets[i, j]), 200, 0.01,
                lambda x, k, i=i, j=j: forces[i, j] * np.cos(0.01 * k),
            )
            np.testing.assert_allclose(batched.x[:, i, j], single.x, rtol=0, atol=1e-12)


def test_rk4_step_is_fourth_order(params):
    """Halving dt cuts the one-step-pair error about 16x (global order 4)."""
    x0 = hover_state([0.0, 0.0])
    x0[3] = 1.0
    target = np.array([2.0, 1.0])
    ref = hold(target)

    def run(dt, n):
        return simulate(params, x0, ref, n, dt).x[-1]

    exact = run(0.0005, 2000)
    e1 = np.abs(run(0.02, 50) - exact).max()
    e2 = np.abs(run(0.01, 100) - exact).max()
    assert 10 < e1 / e2 < 24


def test_rk4_step_shapes_and_errors(params):
    x = hover_state(np.zeros((4, 2)))
    ref = np.zeros((4, 3, 2))
    nxt, sat = rk4_step(params, x, ref, ref, ref, np.zeros((4, 2)), 0.01)
    assert nxt.shape == (4, 6) and sat.shape == (4,)
    with pytest.raises(ValueError, match="dt"):
        simulate(params, x, hold([0, 0]), 5, 0.0)
    with pytest.raises(ValueError, match="x0"):
        simulate(params, np.zeros(5), hold([0, 0]), 5, 0.01)
