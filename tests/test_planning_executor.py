"""Fleet executor: short flights, determinism, step == advance, hover, the issue-4 ablation."""

import numpy as np
import pytest

from windward import load_scenario
from windward.belief import belief_from_scenario
from windward.planning.executor import Fleet, fly_route
from windward.world import field_from_config, occupancy_grid, world_grid

FAST = ["planning.clrrt.expansions=60", "planning.clrrt.batch_size=30"]


def _fleet(overrides=()):
    s = load_scenario("paper", [*FAST, *overrides])
    g = world_grid(s.world)
    free = ~occupancy_grid(g, s.world.obstacles, s.vehicle.radius_m)
    return s, Fleet(s, field_from_config(s.field), g, free)


def _run(s, fleet, n_steps, seed=0, stepwise=False):
    belief = belief_from_scenario(s)
    rt, rp = (np.random.default_rng(q) for q in np.random.SeedSequence(seed).spawn(2))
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
    np.testing.assert_allclose(a.x, b.x, rtol=0, atol=1e-12)
    np.testing.assert_allclose(ba.cov, bb.cov, rtol=1e-12)
    np.testing.assert_allclose(ba.mean, bb.mean, rtol=1e-12)


def test_observations_update_the_belief_along_the_flight():
    s, fleet = _fleet()
    fs, belief = _run(s, fleet, 200)
    prior = belief_from_scenario(s)
    # belief.predict for 2 s everywhere; visited cells got 10 Hz observations, so less
    grown = prior.uncertainty_map() + 2.0 * 2 * s.belief.process_noise_N2_per_s
    np.testing.assert_allclose(belief.uncertainty_map().max(), grown.max(), rtol=1e-9)
    assert belief.uncertainty(fs.x[:, :2]).max() < grown.min()


def test_vehicle_without_goal_hovers_in_still_air():
    s, fleet = _fleet(["field.components=[]"])
    belief = belief_from_scenario(s)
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
