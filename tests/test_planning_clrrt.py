"""CL-RRT: branches equal direct simulations, feasibility, fallback, determinism."""

import numpy as np
import pytest

from windward import load_scenario
from windward.belief import belief_from_scenario
from windward.planning.clrrt import (
    CLRRT,
    ClosedLoopPropagator,
    PlanRequest,
    ValidityChecker,
    zero_disturbance,
)
from windward.quadrotor import QuadrotorParams, hover_state, simulate
from windward.scenario import Rect


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("crossing")


def _planner(scenario, sampler=zero_disturbance, obstacles=None, expansions=120):
    v = scenario.vehicle
    checker = ValidityChecker(
        scenario.world.bounds,
        tuple(scenario.world.obstacles if obstacles is None else obstacles),
        v.radius_m, v.max_pitch_rad,
    )
    b = scenario.world.bounds
    prop = ClosedLoopPropagator(QuadrotorParams.from_config(v), sampler, 0.05,
                                (b.y_min, b.y_max, b.z_min, b.z_max))
    return CLRRT(prop, checker, 1.0, expansions=expansions, batch_size=40)


def _request(start, goal):
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    guide = start + np.linspace(0, 1, 12)[:, None] * (goal - start)
    return PlanRequest(hover_state(start), start, goal, guide)


def test_zero_disturbance_branch_equals_direct_simulation(scenario):
    planner = _planner(scenario)
    plan = planner.plan([_request([2.0, 5.0], [5.0, 6.0])], np.random.default_rng(1))[0]
    assert not plan.fallback and len(plan.chosen) >= 3
    params = planner.propagator.params
    ref = plan.reference
    x = plan.predicted_x[0]
    want = [x[None]]
    for k in range(len(ref.times) - 1):
        n = int(round((ref.times[k + 1] - ref.times[k]) / 0.05))
        vel = (ref.points[k + 1] - ref.points[k]) / (n * 0.05)
        p0 = ref.points[k]

        def segment(t, p0=p0, vel=vel):
            out = np.zeros((len(t), 3, 2))
            out[:, 0] = p0 + vel * t[:, None]
            out[:, 1] = vel
            return out

        sim = simulate(params, x, segment, n, 0.05)
        want.append(sim.x[1:])
        x = sim.x[-1]
    want = np.concatenate(want)
    np.testing.assert_allclose(plan.predicted_x, want, rtol=0, atol=1e-10)
    np.testing.assert_allclose(plan.predicted_t, 0.05 * np.arange(len(want)), atol=1e-12)



def test_chosen_branch_is_feasible_and_heads_for_the_goal(scenario):
    planner = _planner(scenario)
    goal = np.array([5.0, 6.5])
    plan = planner.plan([_request([2.0, 5.0], goal)], np.random.default_rng(2))[0]
    assert planner.checker.valid_states(plan.predicted_x[1:]).all()
    end = plan.predicted_x[-1, :2]
    assert np.linalg.norm(end - goal) < np.linalg.norm(np.array([2.0, 5.0]) - goal)
    # every tree edge is collision-free along its simulated steps
    for path, k in zip(plan.tree_paths[1:], plan.tree_steps[1:], strict=True):
        assert not planner.checker.collides(path[1 : k + 1]).any()


def test_fallback_for_a_start_boxed_in_by_obstacles(scenario):
    """Walls 0.15 m around the start, inflated by the 0.2 m radius, cover every point the
    vehicle could reach: no branch is feasible, the plan brakes and hovers (no exception)."""
    c = np.array([10.0, 2.0])
    w = 0.15
    box = [
        Rect(y_min=c[0] - w - 0.1, y_max=c[0] - w, z_min=c[1] - 0.5, z_max=c[1] + 0.5),
        Rect(y_min=c[0] + w, y_max=c[0] + w + 0.1, z_min=c[1] - 0.5, z_max=c[1] + 0.5),
        Rect(y_min=c[0] - 0.5, y_max=c[0] + 0.5, z_min=c[1] - w - 0.1, z_max=c[1] - w),
        Rect(y_min=c[0] - 0.5, y_max=c[0] + 0.5, z_min=c[1] + w, z_max=c[1] + w + 0.1),
    ]
    planner = _planner(scenario, obstacles=box, expansions=80)
    plan = planner.plan([_request(c, [15.0, 5.0])], np.random.default_rng(0))[0]
    assert plan.fallback
    np.testing.assert_allclose(plan.reference.position(np.array([0.0, 5.0])), [c, c])
    assert np.all(np.isfinite(plan.predicted_x))
    at_rest = np.broadcast_to(c, (len(plan.predicted_x), 2))  # no disturbance: stays put
    np.testing.assert_allclose(plan.predicted_x[:, :2], at_rest, atol=1e-9)


def test_same_seed_same_plan_and_batch_of_requests(scenario):
    belief = belief_from_scenario(scenario)
    planner = _planner(scenario, sampler=belief.sample)
    reqs = [_request([2.0, 5.0], [5.0, 6.0]), _request([9.0, 3.0], [12.0, 5.0])]
    a = planner.plan(reqs, np.random.default_rng(7))
    b = planner.plan(reqs, np.random.default_rng(7))
    c = planner.plan(reqs, np.random.default_rng(8))
    assert len(a) == 2
    for pa, pb in zip(a, b, strict=True):
        np.testing.assert_array_equal(pa.predicted_x, pb.predicted_x)
        np.testing.assert_array_equal(pa.reference.points, pb.reference.points)
    assert not np.array_equal(a[0].reference.points, c[0].reference.points)


def test_disturbance_sampler_moves_the_prediction(scenario):
    """With a belief of constant D the predicted branch is displaced, relative to the
    zero-disturbance rollout of the same reference, toward D/kp (the closed loop's offset)."""
    d = np.array([1.2, 0.0])
    planner = _planner(scenario, sampler=lambda p, rng: np.broadcast_to(d, p.shape).copy())
    plan = planner.plan([_request([2.0, 5.0], [2.0, 8.0])], np.random.default_rng(3))[0]
    ref_pos = plan.reference.position(plan.predicted_t)
    offset = plan.predicted_x[-1, :2] - ref_pos[-1]
    assert offset[0] > 0.5 * d[0] / scenario.vehicle.kp
