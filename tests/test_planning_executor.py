"""Fleet executor: short flights, determinism, step == advance, hover, the issue-4 ablation."""

import numpy as np
import pytest

from windward import load_scenario
from windward.geometry import occupancy_grid, world_grid
from windward.sim.build import build_belief, build_fleet
from windward.sim.fleet import future_positions
from windward.sim.mission import fly_route
from windward.sim.seeds import mission_rngs
from windward.world import field_from_config

FAST = ["planning.clrrt.expansions=60", "planning.clrrt.batch_size=30"]


def _fleet(overrides=()):
    s = load_scenario("paper", [*FAST, *overrides])
    g = world_grid(s.world)
    free = ~occupancy_grid(g, s.world.obstacles, s.vehicle.radius_m)
    return s, build_fleet(s, field_from_config(s.field), g, free)


def _run(s, fleet, n_steps, seed=0, stepwise=False):
    belief = build_belief(s)
    rt, rp = (mission_rngs(seed)[k] for k in ("truth", "plan"))
    fs = fleet.init_state(np.asarray(s.team.starts))
    for i in range(fs.n):
        fleet.set_goal(fs, i, s.targets[i + 3].position, belief)
    if stepwise:
        for _ in range(n_steps):
            fleet.step(fs, belief, rt, rp)
    else:
        fleet.advance(fs, belief, rt, rp, n_steps)
    return fs, belief


def test_team_flight_is_finite_deterministic_and_collision_free():
    s, fleet = _fleet()
    a, ba = _run(s, fleet, 300)
    b, bb = _run(s, fleet, 300)
    assert a.t == pytest.approx(3.0)
    assert np.all(np.isfinite(a.x))
    np.testing.assert_array_equal(a.x, b.x)
    np.testing.assert_array_equal(ba.mean, bb.mean)
    assert (a.collisions == 0).all()
    assert np.all(a.tracking_steps == 300) and np.all(np.isfinite(a.mean_tracking_error))
    assert a.replans == 6  # every 0.5 s, all vehicles in one batched call
    moved = np.linalg.norm(a.x[:, :2] - np.asarray(s.team.starts), axis=1)
    assert (moved > 0.5).all()  # they fly toward their goals
    assert len(a.plans[0].tree_parent) > 1 and a.global_trajectories[0] is not None


def test_step_equals_advance():
    s, fleet = _fleet()
    a, ba = _run(s, fleet, 120)
    b, bb = _run(s, fleet, 120, stepwise=True)
    np.testing.assert_array_equal(a.x, b.x)  # one prediction per step: the same floats
    np.testing.assert_array_equal(ba.cov, bb.cov)
    np.testing.assert_array_equal(ba.mean, bb.mean)


def test_observations_update_the_belief_along_the_flight():
    s, fleet = _fleet()
    fs, belief = _run(s, fleet, 200)
    prior = build_belief(s)
    # belief.predict for 2 s everywhere; visited cells got 10 Hz observations, so less
    grown = prior.uncertainty_map() + 2.0 * 2 * s.belief.process_noise_N2_per_s
    np.testing.assert_allclose(belief.uncertainty_map().max(), grown.max(), rtol=1e-9)
    assert belief.uncertainty(fs.x[:, :2]).max() < grown.min()


def test_observations_pull_the_mean_toward_the_measured_force():
    """A steady uniform true force D, no gusts, a noiseless sensor: every observation is
    exactly D. For a Kalman filter of direct observations z = D without process noise
    the information form gives, per cell and whatever the number and order of updates,
    ``mean - D = P P0^-1 (m0 - D)`` (P0, m0: the prior; P: the posterior covariance):
    the mean moves toward the measured D by exactly the share of variance removed.
    Process noise 1e-12 N^2/s is the schema's smallest (> 0): off by ~1e-12 over 2 s."""
    d = np.array([0.8, -0.5])
    s, fleet = _fleet([f"field.components=[{{type: uniform, force_N: [{d[0]}, {d[1]}]}}]",
                       "vehicle.sensor_noise_std_N=0.0",
                       "belief.process_noise_N2_per_s=1e-12"])
    fs, belief = _run(s, fleet, 200)
    prior = build_belief(s)
    p0_inv = np.linalg.inv(prior.cov)
    want = d + np.einsum("...ij,...jk,...k->...i", belief.cov, p0_inv, prior.mean - d)
    np.testing.assert_allclose(belief.mean, want, rtol=0, atol=1e-9)
    # the identity is not vacuous: visited cells lost most of their variance and their
    # prior mean was far from D, so their mean moved by a large part of the gap
    shrunk = np.trace(belief.cov, axis1=-2, axis2=-1) < 0.5 * np.trace(prior.cov, axis1=-2,
                                                                         axis2=-1)
    gap0 = np.linalg.norm(prior.mean - d, axis=-1)
    moved = np.linalg.norm(belief.mean - prior.mean, axis=-1)
    assert shrunk.sum() >= fs.n and (gap0[shrunk] > 0.5).any()
    assert np.all(moved[shrunk] > 0.5 * gap0[shrunk])
    far = ~shrunk & (np.trace(belief.cov, axis1=-2, axis2=-1) > 0.99 * np.trace(
        prior.cov, axis1=-2, axis2=-1))
    assert far.any()
    np.testing.assert_array_equal(belief.mean[far], prior.mean[far])  # never observed


def test_vehicle_without_goal_hovers_in_still_air():
    s, fleet = _fleet(["field.components=[]"])
    belief = build_belief(s)
    rt, rp = np.random.default_rng(0), np.random.default_rng(1)
    fs = fleet.init_state(np.asarray(s.team.starts))
    fleet.advance(fs, belief, rt, rp, 100)
    np.testing.assert_allclose(fs.x[:, :2], np.asarray(s.team.starts), atol=1e-12)
    assert fs.replans == 0 and (fs.tracking_error == 0).all()


def test_aware_tracks_better_than_unaware_on_crossing():
    """Issue 4's target, on two seeds (the 10-seed figure is in BENCHMARKS.md)."""
    aware, unaware = [], []
    for seed in (0, 1):
        for flag, out in (("true", aware), ("false", unaware)):
            s = load_scenario("crossing", [f"planning.disturbance_aware={flag}",
                                           "planning.clrrt.expansions=100"])
            out.append(fly_route(s, seed=seed, max_time_s=25.0))
    assert all(r["collisions"] == 0 for r in aware)
    ratio = np.mean([r["mean_tracking_error"] for r in aware]) / np.mean(
        [r["mean_tracking_error"] for r in unaware])
    assert ratio <= 0.70


# --------------------------------------------------------------------------- safety

STILL = ["field.components=[]", "planning.disturbance_aware=false"]  # predictions exact


def _fleet_at(starts, goals, overrides=(), seed=0):
    s, fleet = _fleet(overrides)
    belief = build_belief(s)
    fs = fleet.init_state(np.asarray(starts, dtype=float))
    for i, g in enumerate(goals):
        fleet.set_goal(fs, i, g, belief)
    rt, rp = (mission_rngs(seed)[k] for k in ("truth", "plan"))
    return s, fleet, fs, belief, rt, rp


@pytest.mark.parametrize("z0", [3.8, 3.6])
def test_vehicle_started_inside_the_margin_escapes(z0):
    """Over the pillar's top (z_max 3.5, radius 0.2) at clearance 0.1 m (inside the 0.25 m
    margin) or -0.1 m (in the inflated obstacle), heading for (7.75, 5.75) in still air.

    No fallback loop: inside the margin no fallback at all (the escape floor lets branches
    move away), inside the obstacle one fallback (its escape), then none; clearance never
    drops below where it started; and the vehicle is out of the margin within
    T = 2 (D / sin(theta) + e_lag) / v (+ one replan period for the fallback): the margin
    deficit D = 0.25 - c0 is gained at v sin(theta) along the straight line to the goal
    (theta = its angle to the pillar's top), e_lag = v / (e omega_n) is the most a
    critically damped closed loop (omega_n = sqrt(kp / m)) lags a ramp started from rest,
    and the factor 2 allows for the tree's detours.
    """
    s, fleet, fs, belief, rt, rp = _fleet_at([[5.5, z0]], [[7.75, 5.75]], STILL)
    c = [fleet.checker.clearance(fs.x[0, :2])]
    for _ in range(300):
        fleet.step(fs, belief, rt, rp)
        c.append(fleet.checker.clearance(fs.x[0, :2]))
    c = np.array(c)
    v = s.planning.nominal_speed_mps
    margin = s.planning.clrrt.clearance_m
    theta = np.arctan2(5.75 - z0, 7.75 - 5.5)
    e_lag = v / (np.e * np.sqrt(s.vehicle.kp / s.vehicle.mass_kg))
    bound = 2 * ((margin - c[0]) / np.sin(theta) + e_lag) / v
    if c[0] < 0:
        bound += s.mission.replan_period_s
    assert fs.fallbacks[0] == (1 if c[0] < 0 else 0)
    assert fs.collisions[0] == 0
    assert c.min() >= c[0] - 2e-3  # escape floor (1 mm) + still-air prediction error
    t_out = np.flatnonzero(c >= margin)[0] * s.mission.dt_s
    assert t_out <= bound
    assert (c[int(round(t_out / s.mission.dt_s)):] >= margin - 2e-3).all()


def test_boxed_in_fallback_holds_its_point_against_the_wind(caplog):
    """Walls 0.15 m around (12, 5) (every branch collides) and a steady 0.4 N side wind:
    every replan falls back to hovering at the SAME point, so the vehicle settles at the
    closed loop's steady offset D / kp from it instead of creeping downwind; fallbacks
    are logged at INFO, and one WARNING once the run exceeds LONG_FALLBACK_S."""
    import logging

    from windward.sim.fleet import LONG_FALLBACK_S

    p, w = np.array([12.0, 5.0]), 0.15
    box = (f"world.obstacles=["
           f"{{y_min: {p[0] - w - 0.1}, y_max: {p[0] - w}, z_min: 4.5, z_max: 5.5}}, "
           f"{{y_min: {p[0] + w}, y_max: {p[0] + w + 0.1}, z_min: 4.5, z_max: 5.5}}, "
           f"{{y_min: 11.5, y_max: 12.5, z_min: {p[1] - w - 0.1}, z_max: {p[1] - w}}}, "
           f"{{y_min: 11.5, y_max: 12.5, z_min: {p[1] + w}, z_max: {p[1] + w + 0.1}}}]")
    wind = np.array([0.4, 0.0])
    s, fleet, fs, belief, rt, rp = _fleet_at(
        [p], [[13.75, 5.25]],
        [box, "planning.disturbance_aware=false",
         f"field.components=[{{type: uniform, force_N: [{wind[0]}, {wind[1]}]}}]"])
    holds = []
    with caplog.at_level(logging.INFO, logger="windward.sim.fleet"):
        for _ in range(10):  # 5 s, one replan each
            replan_t = fs.t  # the replan runs at the start of the advance
            fleet.advance(fs, belief, rt, rp, fleet.replan_steps)
            assert fs.plans[0].fallback
            holds.append(fs.plans[0].reference.points.copy())
            # the WARNING comes at the first replan more than LONG_FALLBACK_S after the
            # fallbacks began (t = 0), not before
            warned = [r for r in caplog.records if r.levelno == logging.WARNING]
            assert len(warned) == (1 if replan_t > LONG_FALLBACK_S else 0), replan_t
    np.testing.assert_array_equal(np.vstack(holds), np.tile(p, (10, 1)))
    np.testing.assert_allclose(fs.x[0, :2], p + wind / s.vehicle.kp, atol=2e-3)
    info = [r for r in caplog.records if r.levelno == logging.INFO and "fallback" in r.message]
    warn = [r for r in caplog.records if r.levelno == logging.WARNING]
    assert len(info) == fs.fallbacks[0] == 10
    assert len(warn) == 1 and "fallback since t = 0.00" in warn[0].message


def _head_on(overrides, seed, duration_s=20.0):
    s, fleet, fs, belief, rt, rp = _fleet_at([[3.0, 5.0], [17.0, 5.0]],
                                             [[17.0, 5.0], [3.0, 5.0]],
                                             ["world.obstacles=[]", *overrides], seed)
    rdt = s.planning.clrrt.rollout_dt_s
    planned, flown = np.inf, np.inf
    for _ in range(int(round(duration_s / s.mission.replan_period_s))):
        fleet.step(fs, belief, rt, rp)  # the replan instant
        f = future_positions(fs.plans, fs.plan_t0, fs.hold, fs.plan_t0.max(), rdt)
        planned = min(planned, np.linalg.norm(f[0] - f[1], axis=1).min())
        for _ in range(fleet.replan_steps - 1):
            flown = min(flown, np.linalg.norm(fs.x[0, :2] - fs.x[1, :2]))
            fleet.step(fs, belief, rt, rp)
    return s, fs, planned, flown


@pytest.mark.parametrize("seed", [0, 1])
def test_head_on_vehicles_keep_separation_in_plans_and_flight(seed):
    """Two vehicles swap ends along the same line z = 5 in still air (exact predictions):
    at every replan the committed predicted trajectories, time-aligned (brute force over
    the rollout steps, each held after its end), stay >= separation_m apart (the 1 mm
    escape floor and still-air integration error aside), the flown ones >= 2 radii, and
    both arrive within the visit radius in 20 s (they pass each other, no deadlock)."""
    s, fs, planned, flown = _head_on(STILL, seed)
    again = _head_on(STILL, seed)[1]  # determinism, repairs and fallbacks included
    np.testing.assert_array_equal(fs.x, again.x)
    np.testing.assert_array_equal(fs.fallbacks, again.fallbacks)
    assert planned >= s.planning.clrrt.separation_m - 2e-3
    assert flown >= 2 * s.vehicle.radius_m
    arrived = np.linalg.norm(fs.x[:, :2] - [[17.0, 5.0], [3.0, 5.0]], axis=1)
    assert (arrived <= s.routing.visit_radius_m).all()


def test_head_on_through_the_draught_keeps_two_radii():
    """The same crossing through the paper's true field (the jet at (10, 5), gusts), the
    planner sampling the belief: the executed distance stays >= 2 radii."""
    s, fs, planned, flown = _head_on([], 0, duration_s=16.0)
    assert flown >= 2 * s.vehicle.radius_m
    assert (fs.collisions == 0).all()


# ------------------------------------------------------------------ steady offset (no integral)


@pytest.mark.parametrize("d", [(1.6, 0.0), (1.2, -1.2)])
def test_goal_in_a_steady_wind_is_reached_only_by_the_aware_planner(d):
    # a uniform constant field D, belief = truth with tiny covariance, no gusts: the
    # controller (no integral action) rests at p_d + D/kp (eq. (1) at hover). The aware
    # planner offsets its reference upwind and ends on the goal; the unaware one puts the
    # reference on the goal and rests |D|/kp (> the visit radius) downwind of it.
    field = f"[{{type: uniform, force_N: [{d[0]}, {d[1]}]}}]"
    base = ["world.obstacles=[]", f"field.components={field}",
            f"belief.prior.components={field}", "belief.prior_std_N=0.001",
            "belief.process_noise_N2_per_s=1e-6", "planning.clrrt.expansions=100",
            "team.starts=[[6.0, 5.0]]"]
    goal = np.array([10.0, 5.0])
    out = {}
    for flag in ("true", "false"):
        s = load_scenario("paper", [*base, f"planning.disturbance_aware={flag}"])
        out[flag] = fly_route(s, waypoints=[goal], seed=0, max_time_s=15.0, record=True)
    radius = s.routing.visit_radius_m
    offset = np.asarray(d) / s.vehicle.kp
    assert np.linalg.norm(offset) > radius
    aware, unaware = out["true"], out["false"]
    assert aware["reached"] and aware["collisions"] == 0 and aware["fallbacks"] == 0
    assert np.linalg.norm(aware["path"][-1] - goal) <= radius
    assert not unaware["reached"]
    np.testing.assert_allclose(unaware["path"][-1], goal + offset, atol=0.05)


def test_rest_error_corrects_a_belief_that_never_learns_the_wind():
    # the belief's mean is zero and (std 1 mN) never moves: the model predicts the vehicle
    # rests on its reference, the truth pushes it D/kp downwind. Only the planner's observed
    # rest error (CLRRT.rest_bias, aware only) brings it onto the goal. Oracle: the unaware
    # vehicle rests at goal + D/kp (0.42 m off, outside the visit radius); the aware one must
    # come within the visit radius on every seed (how soon it is also slow enough to count as
    # a visit depends on the tree's samples, so "reached" is not asserted per seed).
    d = (1.2, -1.2)
    field = f"[{{type: uniform, force_N: [{d[0]}, {d[1]}]}}]"
    base = ["world.obstacles=[]", f"field.components={field}", "belief.prior.components=[]",
            "belief.prior_std_N=0.001", "belief.process_noise_N2_per_s=1e-6",
            "planning.clrrt.expansions=100",
            "team.starts=[[6.0, 5.0]]"]
    goal = np.array([10.0, 5.0])
    aware = load_scenario("paper", [*base, "planning.disturbance_aware=true"])
    unaware = load_scenario("paper", [*base, "planning.disturbance_aware=false"])
    radius = aware.routing.visit_radius_m
    off = fly_route(unaware, waypoints=[goal], seed=0, max_time_s=15.0, record=True)
    assert not off["reached"]
    np.testing.assert_allclose(off["path"][-1], goal + np.asarray(d) / aware.vehicle.kp,
                               atol=0.05)
    assert np.linalg.norm(off["path"] - goal, axis=1).min() > radius
    for seed in range(4):
        out = fly_route(aware, waypoints=[goal], seed=seed, max_time_s=15.0, record=True)
        assert np.abs(out["belief"].mean_at(goal)).max() < 0.01  # it learned nothing
        assert out["collisions"] == 0
        assert np.linalg.norm(out["path"] - goal, axis=1).min() < radius, seed
    again = fly_route(aware, waypoints=[goal], seed=3, max_time_s=15.0, record=True)
    np.testing.assert_array_equal(again["path"], out["path"])  # deterministic


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_advance_with_watch_stops_where_stepping_would(backend):
    """Oracle: single steps, testing the watch after each one (the mission's visit test).
    advance(watch=...) stops at the same step with the same state, belief, generator
    positions and smallest pair distance."""
    s, fleet = _fleet()
    if backend == "numpy":
        from windward.sim.build import build_fleet as _bf
        g = world_grid(s.world)
        fleet = _bf(s, field_from_config(s.field), g,
                    ~occupancy_grid(g, s.world.obstacles, s.vehicle.radius_m), backend="numpy")
    probe, _ = _run(s, fleet, 137, stepwise=True)  # a point vehicle 1 passes mid-chunk
    watch = np.full((3, 2), np.nan)
    watch[1] = probe.x[1, :2]
    radius = 0.02

    def fresh():
        belief = build_belief(s)
        rt, rp = (mission_rngs(0)[k] for k in ("truth", "plan"))
        fs = fleet.init_state(np.asarray(s.team.starts))
        for i in range(fs.n):
            fleet.set_goal(fs, i, s.targets[i + 3].position, belief)
        return fs, belief, rt, rp

    a, ba, rta, rpa = fresh()
    d2 = []
    for _ in range(300):
        fleet.step(a, ba, rta, rpa)
        p = a.x[:, :2]
        d2 += [((p[i] - p[j]) ** 2).sum() for i in range(3) for j in range(i + 1, 3)]
        if np.hypot(*(a.x[1, :2] - watch[1])) <= radius:
            break
    assert 100 < a.k < 300  # stopped, and not at the start
    b, bb, rtb, rpb = fresh()
    fleet.advance(b, bb, rtb, rpb, 300, watch=watch, watch_radius_m=radius)
    assert b.k == a.k
    np.testing.assert_array_equal(b.x, a.x)
    np.testing.assert_array_equal(bb.cov, ba.cov)
    np.testing.assert_array_equal(bb.mean, ba.mean)
    assert b.min_pair_d2 == pytest.approx(min(d2), rel=1e-15)
    assert rtb.standard_normal() == rta.standard_normal()  # same generator position
    assert rpb.standard_normal() == rpa.standard_normal()
