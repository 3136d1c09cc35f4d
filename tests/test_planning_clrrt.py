"""CL-RRT: branches equal direct simulations, feasibility, fallback, determinism."""

import numpy as np
import pytest

from windward import load_scenario
from windward.planning.clrrt import (
    CLRRT,
    ClosedLoopPropagator,
    PlanRequest,
    ValidityChecker,
    zero_disturbance,
)
from windward.quadrotor import QuadrotorParams, hover_state, simulate
from windward.scenario import Rect
from windward.sim.build import build_belief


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
    # the braking tail: hover at the last reference point (the safe stop)
    end = ref.points[-1]

    def hold(t, end=end):
        out = np.zeros((len(t), 3, 2))
        out[:, 0] = end
        return out

    want.append(simulate(params, x, hold, planner.brake_steps, 0.05).x[1:])
    want = np.concatenate(want)
    np.testing.assert_allclose(plan.predicted_x, want, rtol=0, atol=1e-10)
    np.testing.assert_allclose(plan.predicted_t, 0.05 * np.arange(len(want)), atol=1e-12)



def _hits(scenario, points) -> np.ndarray:
    """Bool (...,), written here: centre out of bounds or within the radius of an obstacle
    rectangle (distance to the rectangle's nearest point, the point clipped into it)."""
    p = np.asarray(points, dtype=float)
    b = scenario.world.bounds
    out = (p[..., 0] < b.y_min) | (p[..., 0] > b.y_max) | (p[..., 1] < b.z_min) | (
        p[..., 1] > b.z_max)
    for o in scenario.world.obstacles:
        near = np.clip(p, [o.y_min, o.z_min], [o.y_max, o.z_max])
        out |= np.linalg.norm(p - near, axis=-1) <= scenario.vehicle.radius_m
    return out


@pytest.mark.parametrize("aware", [False, True])
@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_chosen_branch_is_feasible_and_heads_for_the_goal(scenario, seed, aware):
    """Past the pillar's top (z_max 3.5), with and without the belief's draught (mean
    0.3 N, a 2 N jet at (10, 5)): the plan is not a fallback, its reference part stays
    within the pitch limit, no predicted state or tree edge is in collision (checked by
    :func:`_hits`, not the planner's checker), and it ends nearer the goal."""
    sampler = build_belief(scenario).sample if aware else zero_disturbance
    planner = _planner(scenario, sampler=sampler)
    start, goal = np.array([3.5, 4.2]), np.array([6.5, 4.4])
    plan = planner.plan([_request(start, goal)], np.random.default_rng(seed))[0]
    assert not plan.fallback
    n_ref = int(round(plan.reference.times[-1] / 0.05))
    assert np.all(np.abs(plan.predicted_x[1 : n_ref + 1, 2]) <= scenario.vehicle.max_pitch_rad)
    assert not _hits(scenario, plan.predicted_x[:, :2]).any()
    end = plan.predicted_x[-1, :2]
    assert np.linalg.norm(end - goal) < 0.5 * np.linalg.norm(start - goal)
    for path, k in zip(plan.tree_paths[1:], plan.tree_steps[1:], strict=True):
        assert not _hits(scenario, path[1 : k + 1]).any()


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
    belief = build_belief(scenario)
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



def test_tree_paths_are_written_where_the_trees_start_unwritten(scenario, monkeypatch):
    """The trees' paths are allocated unwritten (np.empty): with every np.empty of the
    plan filled with NaN, each plan's tree paths are all finite, the root's row is its
    state then zeros, and the plans are those of trees that started zeroed."""
    belief = build_belief(scenario)
    planner = _planner(scenario, sampler=belief.sample)
    reqs = [_request([2.0, 5.0], [5.0, 6.0]), _request([9.0, 3.0], [12.0, 5.0])]
    clean = planner.plan(reqs, np.random.default_rng(3))
    empty = np.empty
    monkeypatch.setattr(np, "empty", lambda *a, **k: np.full_like(empty(*a, **k), np.nan))
    dirty = planner.plan(reqs, np.random.default_rng(3))
    monkeypatch.undo()
    for a, b in zip(clean, dirty, strict=True):
        assert np.isfinite(b.tree_paths).all()
        np.testing.assert_array_equal(b.tree_paths[0, 0], b.predicted_x[0, :2])
        assert (b.tree_paths[0, 1:] == 0).all()
        np.testing.assert_array_equal(a.tree_paths, b.tree_paths)
        np.testing.assert_array_equal(a.predicted_x, b.predicted_x)

def test_disturbance_sampler_moves_the_prediction(scenario):
    """With a belief of constant D the predicted branch is displaced, relative to the
    zero-disturbance rollout of the same reference, toward D/kp (the closed loop's offset)."""
    d = np.array([1.2, 0.0])
    planner = _planner(scenario, sampler=lambda p, rng: np.broadcast_to(d, p.shape).copy())
    plan = planner.plan([_request([2.0, 5.0], [2.0, 8.0])], np.random.default_rng(3))[0]
    ref_pos = plan.reference.position(plan.predicted_t)
    offset = plan.predicted_x[-1, :2] - ref_pos[-1]
    assert offset[0] > 0.5 * d[0] / scenario.vehicle.kp


# --------------------------------------------------------------------------- safety margin

PILLAR = Rect(y_min=5.0, y_max=6.0, z_min=0.0, z_max=3.5)
BOUNDS = Rect(y_min=0.0, y_max=20.0, z_min=0.0, z_max=10.0)


def _margin_planner(backend, clearance_m=0.25, separation_m=0.7, obstacles=(PILLAR,)):
    checker = ValidityChecker(BOUNDS, tuple(obstacles), 0.2, 0.6, clearance_m, separation_m)
    prop = ClosedLoopPropagator(QuadrotorParams.from_config(load_scenario("paper").vehicle),
                                zero_disturbance, 0.05, (0.0, 20.0, 0.0, 10.0), backend)
    return CLRRT(prop, checker, 1.0, expansions=120, batch_size=40)


def test_clearance_is_the_gap_to_the_nearest_surface():
    """Oracle: distance to densely sampled rectangle edges and walls, minus the radius,
    negative inside (point_in_obstacle / outside the bounds)."""
    from windward.geometry import point_in_obstacle

    checker = ValidityChecker(BOUNDS, (PILLAR,), 0.2, 0.6)
    rng = np.random.default_rng(0)
    points = np.vstack([rng.uniform([3.0, 0.5], [8.0, 6.0], (400, 2)),
                        [[5.5, 1.0], [6.3, 3.9], [0.1, 9.95]]])
    s = np.linspace(0.0, 1.0, 4001)[:, None]

    def edges(y0, y1, z0, z1):
        corners = np.array([[y0, z0], [y1, z0], [y1, z1], [y0, z1], [y0, z0]])
        return np.vstack([a + s * (b - a) for a, b in zip(corners[:-1], corners[1:],
                                                          strict=True)])

    surface = np.vstack([edges(5.0, 6.0, 0.0, 3.5), edges(0.0, 20.0, 0.0, 10.0)])
    dist = np.min(np.linalg.norm(points[:, None] - surface[None], axis=-1), axis=1)
    inside = point_in_obstacle(points, [PILLAR], 0.0)
    want = np.where(inside, -dist, dist) - 0.2
    np.testing.assert_allclose(checker.clearance(points), want, atol=3e-3)  # edge sampling


def _line_states(z, y0=4.0, y1=7.0, n=40):
    """Hover-like states along a horizontal line at height z, as a (n + 1, 1, 6) rollout."""
    x = hover_state(np.column_stack([np.linspace(y0, y1, n + 1), np.full(n + 1, z)]))
    x[:, 3] = (y1 - y0) / (n * 0.05)
    return x[:, None, :]


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_branch_grazing_the_pillar_within_the_margin_is_rejected(backend):
    """Hand-made branches over the pillar's top (z_max 3.5, radius 0.2): at clearance 0.1 m
    (within the 0.25 m margin) rejected, at 0.35 m accepted; with no margin both pass.
    The root (y = 4, clearance > 1 m) is outside the margin, so its floor is the margin."""
    results = {}
    for margin in (0.25, 0.0):
        planner = _margin_planner(backend, clearance_m=margin)
        for gap in (0.1, 0.35):
            xs = _line_states(3.5 + 0.2 + gap)
            req = _request(xs[0, 0, :2], [7.0, xs[0, 0, 1]])
            limits = planner._limits([req])
            valid, _, violation = planner._feasible(
                xs, np.zeros((len(xs) - 1, 1), bool), np.array([len(xs) - 1]), np.zeros(1),
                np.zeros(1, np.int64), np.zeros(1, np.int64), limits)
            results[margin, gap] = (bool(valid[0]), float(violation[0]))
    assert results[0.25, 0.1][0] is False and results[0.25, 0.35][0] is True
    assert results[0.25, 0.1][1] == pytest.approx(0.25 - 0.1, abs=1e-9)  # the shortfall
    assert results[0.0, 0.1][0] is True and results[0.0, 0.35][0] is True


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_root_inside_the_margin_may_not_get_closer(backend):
    """Root at clearance 0.05 m over the pillar: a branch keeping 0.05 m (or more) is
    feasible, one dipping to 0.03 m is not (floor = root clearance - ESCAPE_EPS_M)."""
    planner = _margin_planner(backend)
    root = hover_state(np.array([5.3, 3.5 + 0.2 + 0.05]))
    out = []
    for dip in (0.0, -0.02, 0.2):
        xs = _line_states(3.75, y0=5.3, y1=5.9, n=12)
        xs[1:, 0, 1] += dip * np.sin(np.linspace(0, np.pi, len(xs) - 1))  # dip mid-way
        xs[0, 0] = root
        limits = planner._limits([PlanRequest(root, root[:2], np.array([7.0, 4.0]),
                                              np.array([[7.0, 4.0]]))])
        valid, _, _ = planner._feasible(xs, np.zeros((len(xs) - 1, 1), bool),
                                        np.array([len(xs) - 1]), np.zeros(1),
                                        np.zeros(1, np.int64), np.zeros(1, np.int64), limits)
        out.append(bool(valid[0]))
    assert limits.clear_floor[0] == pytest.approx(0.05 - 1e-3)
    assert out == [True, False, True]


def test_fallback_holds_the_committed_point_not_the_drifted_position(scenario):
    """Boxed in (every branch collides), the vehicle pushed 3 cm off its committed point:
    the fallback brakes back to the committed point (no creep with the wind)."""
    c = np.array([10.0, 2.0])
    w = 0.15
    box = [
        Rect(y_min=c[0] - w - 0.1, y_max=c[0] - w, z_min=c[1] - 0.5, z_max=c[1] + 0.5),
        Rect(y_min=c[0] + w, y_max=c[0] + w + 0.1, z_min=c[1] - 0.5, z_max=c[1] + 0.5),
        Rect(y_min=c[0] - 0.5, y_max=c[0] + 0.5, z_min=c[1] - w - 0.1, z_max=c[1] - w),
        Rect(y_min=c[0] - 0.5, y_max=c[0] + 0.5, z_min=c[1] + w, z_max=c[1] + w + 0.1),
    ]
    for backend in ("numba", "numpy"):
        planner = _margin_planner(backend, obstacles=box)
        drifted = hover_state(c + np.array([0.03, 0.0]))
        req = PlanRequest(drifted, c, np.array([15.0, 5.0]), np.array([[15.0, 5.0]]))
        plan = planner.plan([req], np.random.default_rng(0))[0]
        assert plan.fallback and len(plan.reference.times) == 1  # the hover won
        np.testing.assert_allclose(plan.reference.position(np.array([0.0, 9.0])), [c, c])
        # still air: the closed loop brings the vehicle back toward the hold point
        assert np.linalg.norm(plan.predicted_x[-1, :2] - c) < 0.03


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_fallback_prefers_an_escape_out_of_a_collision(backend):
    """A vehicle pushed into the pillar's inflated top (clearance -0.1 m): every branch
    fails its first steps, and the fallback flies an escape that never gets closer than
    the root and ends out of the margin, not a hover inside the obstacle."""
    planner = _margin_planner(backend)
    root = hover_state(np.array([5.5, 3.5 + 0.1]))
    req = PlanRequest(root, root[:2], np.array([7.75, 5.75]), np.array([[7.75, 5.75]]))
    plan = planner.plan([req], np.random.default_rng(1))[0]
    assert plan.fallback and len(plan.reference.times) == 2 and plan.violation == 0.0
    assert np.diff(plan.reference.points, axis=0)[0, 1] > 0  # upward, out of the pillar
    c = planner.checker.clearance(plan.predicted_x[:, :2])
    assert c.min() >= c[0] - 1e-3 and c[-1] >= 0.25


# --------------------------------------------------------------------------- separation


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_branches_keep_separation_from_another_vehicles_plan(backend):
    """Another vehicle's committed plan comes head-on along the same line: every branch of
    the tree keeps separation_m from it at the same instants (brute force over the tree)."""
    planner = _margin_planner(backend, obstacles=())
    t = 0.05 * np.arange(80)
    other = np.column_stack([8.0 - 1.0 * t, np.full_like(t, 5.0)])[None]  # (1, T, 2)
    start, goal = np.array([2.0, 5.0]), np.array([8.0, 5.0])
    req = PlanRequest(hover_state(start), start, goal,
                      start + np.linspace(0, 1, 12)[:, None] * (goal - start), other)
    plan = planner.plan([req], np.random.default_rng(2))[0]
    assert not plan.fallback and len(plan.tree_parent) > 20
    node_step = np.zeros(len(plan.tree_parent), int)
    for n in range(1, len(plan.tree_parent)):  # parents come before children
        node_step[n] = node_step[plan.tree_parent[n]] + plan.tree_steps[n]
    for n in range(1, len(plan.tree_parent)):
        k = plan.tree_steps[n]
        idx = np.minimum(node_step[plan.tree_parent[n]] + np.arange(1, k + 1), 79)
        d = np.linalg.norm(plan.tree_paths[n, 1 : k + 1] - other[0, idx], axis=1)
        assert d.min() >= 0.7 - 1e-12
    idx = np.minimum(np.rint(plan.predicted_t / 0.05).astype(int), 79)
    assert np.linalg.norm(plan.predicted_x[:, :2] - other[0, idx], axis=1).min() >= 0.7 - 1e-12


# ------------------------------------------------------------------ steady offset (no integral)

def _uniform_belief(force, std=1e-3):
    s = load_scenario("crossing", [
        f"belief.prior.components=[{{type: uniform, force_N: [{force[0]}, {force[1]}]}}]",
        f"belief.prior_std_N={std}"])
    return s, build_belief(s)


def test_settled_point_is_the_analytic_offset_and_steady_reference_inverts_it():
    d = np.array([1.2, -0.8])
    s, belief = _uniform_belief(d)
    params = QuadrotorParams.from_config(s.vehicle)
    prop = ClosedLoopPropagator(params, belief.sample, 0.05, belief.grid.extent)
    p = np.array([[4.0, 5.0], [7.3, 2.2]])
    np.testing.assert_allclose(prop.settled(p), p + d / params.kp, atol=1e-12)
    np.testing.assert_allclose(prop.steady_reference(p), p - d / params.kp, atol=1e-12)
    # a varying mean (the paper's prior draught): settled(steady_reference(g)) returns to g
    bp = build_belief(load_scenario("paper"))
    prop = ClosedLoopPropagator(params, bp.sample, 0.05, bp.grid.extent)
    g = np.array([[8.75, 6.25], [7.75, 5.75], [9.9, 6.1]])
    assert np.abs(prop.mean_force(g)).max() > 0.5  # inside the prior's jet
    y0, y1, z0, z1 = bp.grid.extent
    pts = np.random.default_rng(0).uniform([y0, z0], [y1, z1], (500, 2))
    pts = np.vstack([pts, [[y0, z0], [y1, z1], [y1, z0], [10.0, 5.0]]])  # edges, a corner
    np.testing.assert_array_equal(prop.mean_force(pts), bp.mean_at(pts))
    back = prop.settled(prop.steady_reference(g, iterations=6), iterations=6)
    assert np.abs(back - g).max() < 1e-6
    # zero sampler: the reference is where the vehicle rests
    zero = ClosedLoopPropagator(params, zero_disturbance, 0.05, belief.grid.extent)
    np.testing.assert_array_equal(zero.settled(p), p)
    np.testing.assert_array_equal(zero.steady_reference(p), p)



def test_rest_bias_is_the_observed_rest_error_near_the_goal_only():
    d = np.array([0.8, 0.4])
    s, belief = _uniform_belief(d)
    params = QuadrotorParams.from_config(s.vehicle)
    v = s.vehicle
    checker = ValidityChecker(s.world.bounds, (), v.radius_m, v.max_pitch_rad)
    goal = np.array([10.0, 5.0])
    ref = goal - d / params.kp  # the model says the vehicle rests on the goal
    err = np.array([0.3, -0.2])  # but it rests here (a model error)

    def request(pos, vel=(0.0, 0.0)):
        x = hover_state(np.asarray(pos, float))
        x[3:5] = vel
        return PlanRequest(x, ref, goal, np.repeat(goal[None], 12, axis=0))

    aware = CLRRT(ClosedLoopPropagator(params, belief.sample, 0.05, belief.grid.extent),
                  checker, 1.0, expansions=160, batch_size=40, accel_mps2=1.0)
    reqs = [request(goal + err), request(goal + err, (0.5, 0.0)), request(goal + [1.5, 0.0])]
    bias = aware.rest_bias(reqs)
    np.testing.assert_allclose(bias[0], err, atol=1e-12)  # at rest near the goal
    np.testing.assert_array_equal(bias[1:], 0.0)  # moving; far from the goal
    unaware = CLRRT(ClosedLoopPropagator(params, zero_disturbance, 0.05, belief.grid.extent),
                    checker, 1.0)
    np.testing.assert_array_equal(unaware.rest_bias(reqs), 0.0)
    # the plan moves its reference by the rest error: its predicted rest is on the goal
    plan = aware.plan(reqs[:1], np.random.default_rng(0))[0]
    end = plan.reference.points[-1]
    corrected = aware.propagator.settled(end) + err
    assert np.linalg.norm(corrected - goal) <= s.routing.visit_radius_m
    assert np.linalg.norm(aware.propagator.settled(end) - goal) > s.routing.visit_radius_m
