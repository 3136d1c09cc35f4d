"""Compiled kernels against their numpy references (the oracle), on random batches.

Every kernel in :mod:`windward.planning.kernels` and :mod:`windward.sim.kernels`
transcribes a numpy reference kept in the
package; here both run on the same random inputs (and the same generator state where
draws are involved) and must agree to ~1e-12, including saturating and edge cases.
"""

import numpy as np
import pytest

from windward import load_scenario
from windward.belief import DisturbanceBelief
from windward.geometry import Grid, occupancy_grid, world_grid
from windward.planning import kernels as planning_kernels
from windward.planning import rollout_kernel as planning_rollout
from windward.planning.clrrt import (
    CLRRT,
    ClosedLoopPropagator,
    PlanRequest,
    ValidityChecker,
    zero_disturbance,
)
from windward.quadrotor import QuadrotorParams, hover_state, rk4_step
from windward.scenario import (
    GridComponent,
    JetComponent,
    Rect,
    UniformComponent,
    VortexComponent,
)
from windward.sim import kernels as sim_kernels
from windward.sim.build import build_belief, build_fleet
from windward.sim.seeds import mission_rngs
from windward.world import DisturbanceField, field_from_config

PARAMS = QuadrotorParams(0.5, 0.0025, 4.0, 3.0, 0.5, 0.06, 9.0, 0.5)
ATOL = 1e-12


def _random_states(rng, n, spread=1.0):
    x = np.empty((n, 6))
    x[:, :2] = rng.uniform([0.5, 0.5], [19.5, 9.5], (n, 2))
    x[:, 2] = rng.normal(0, 0.4 * spread, n)
    x[:, 3:5] = rng.normal(0, 1.5 * spread, (n, 2))
    x[:, 5] = rng.normal(0, 2.0 * spread, n)
    return x


def _random_spd_belief(rng, grid):
    a = rng.normal(0, 0.7, (*grid.shape, 2, 2))
    cov = a @ np.swapaxes(a, -1, -2) + 0.05 * np.eye(2)
    return DisturbanceBelief(grid, rng.normal(0, 1.0, (*grid.shape, 2)), cov, 0.01, 0.09)


# --------------------------------------------------------------------------- eq. (1), RK4


def test_rk4_batch_equals_rk4_step_including_saturation():
    rng = np.random.default_rng(0)
    n = 4000
    x = _random_states(rng, n, spread=3.0)
    refs = [np.stack([x[:, :2] + rng.normal(0, s, (n, 2)), rng.normal(0, s, (n, 2)),
                      rng.normal(0, s, (n, 2))], axis=1) for s in (0.5, 2.0, 4.0)]
    # large reference errors push thrust above F_max and below 0 and the moment to its limit
    d = rng.normal(0, 3.0, (n, 2))
    want, want_sat = rk4_step(PARAMS, x, *refs, d, 0.02)
    got, got_sat = planning_kernels.rk4_batch(PARAMS.as_array(), x, *refs, d, 0.02)
    np.testing.assert_allclose(got, want, rtol=0, atol=ATOL)
    np.testing.assert_array_equal(got_sat, want_sat)
    assert 0.05 < want_sat.mean() < 0.95  # both clipped and free thrust were exercised


# --------------------------------------------------------------------------- rollouts


@pytest.mark.parametrize("aware", [True, False])
def test_rollout_kernel_equals_numpy_rollout(aware):
    rng = np.random.default_rng(1)
    grid = Grid((0.0, 0.0), (40, 20), 0.5)
    belief = _random_spd_belief(rng, grid)
    sampler = belief.sample if aware else zero_disturbance
    n = 300
    x0 = _random_states(rng, n)
    start = x0[:, :2] + rng.normal(0, 0.2, (n, 2))
    vel = rng.normal(0, 1.5, (n, 2))  # some branches leave the grid: draws use clipped points
    steps = rng.integers(1, 25, n)
    props = [ClosedLoopPropagator(PARAMS, sampler, 0.05, grid.extent, backend)
             for backend in ("numba", "numpy")]
    rngs = [np.random.default_rng(9), np.random.default_rng(9)]
    (xs_k, sat_k), (xs_n, sat_n) = (p.rollout(x0, start, vel, steps, r)
                                    for p, r in zip(props, rngs, strict=True))
    assert xs_k.shape == xs_n.shape == (steps.max() + 1, n, 6)
    np.testing.assert_allclose(xs_k, xs_n, rtol=0, atol=ATOL)
    np.testing.assert_array_equal(sat_k, sat_n)
    # both consumed the same draws from the generator
    assert rngs[0].standard_normal() == rngs[1].standard_normal()
    left = ~grid.contains(xs_n[-1, :, :2])
    assert not aware or left.any()
    assert sat_n.any() and not sat_n.all()


def test_rollout_of_a_diverging_state_raises_in_both_backends():
    grid = Grid((0.0, 0.0), (40, 20), 0.5)
    belief = _random_spd_belief(np.random.default_rng(2), grid)
    x0 = hover_state(np.array([[3.0, 3.0], [4.0, 4.0]]))
    x0[1, 3] = np.nan
    for backend in ("numba", "numpy"):
        prop = ClosedLoopPropagator(PARAMS, belief.sample, 0.05, grid.extent, backend)
        with pytest.raises(ValueError):
            prop.rollout(x0, x0[:, :2], np.zeros((2, 2)), np.array([3, 3]),
                         np.random.default_rng(0))


def test_other_samplers_use_the_numpy_rollout():
    """A sampler the kernel cannot transcribe runs the reference: same result, no error."""
    grid = Grid((0.0, 0.0), (40, 20), 0.5)

    def constant(points, rng):
        return np.broadcast_to([0.7, -0.2], np.shape(points)).copy()

    x0 = hover_state(np.array([[3.0, 3.0]]))
    out = [ClosedLoopPropagator(PARAMS, constant, 0.05, grid.extent, b).rollout(
        x0, x0[:, :2], np.array([[1.0, 0.0]]), np.array([10]), np.random.default_rng(0))[0]
        for b in ("numba", "numpy")]
    np.testing.assert_array_equal(out[0], out[1])


def test_nearest_nodes_equals_argmin_with_ties_and_counts():
    rng = np.random.default_rng(3)
    ref = rng.integers(0, 4, (3, 60, 2)).astype(float)  # integer points: many exact ties
    count = np.array([1, 17, 60])
    samples = rng.integers(0, 4, (3, 80, 2)).astype(float) + rng.choice([0, 0.5], (3, 80, 2))
    d2 = np.sum((ref[:, None] - samples[:, :, None]) ** 2, axis=-1)
    d2 = np.where((np.arange(60) < count[:, None])[:, None, :], d2, np.inf)
    np.testing.assert_array_equal(planning_kernels.nearest_nodes(ref, count, samples),
                                  np.argmin(d2, axis=2))


def test_steer_kernel_equals_numpy_steering():
    """Including samples on a node (zero-length segment: one step at rest) and samples far
    beyond the longest segment (clipped to segment_s at nominal speed)."""
    rng = np.random.default_rng(11)
    ref = rng.uniform(0, 10, (2, 30, 2))
    count = np.array([5, 30])
    samples = rng.uniform(-5, 15, (2, 40, 2))
    samples[0, :3] = ref[0, :3]
    out = []
    for b in ("numba", "numpy"):
        planner = _planner(b, [], zero_disturbance)
        max_len, step_len, max_steps = planner._steering
        out.append(planner.ops.steer(ref, count, samples, max_len, step_len,
                                     planner.propagator.dt, max_steps))
    for got, want in zip(*out, strict=True):
        np.testing.assert_allclose(got, want, rtol=0, atol=ATOL)
    par, _, vel, n_steps = out[1]
    assert (n_steps[0, :3] == 1).all() and (vel[0, :3] == 0).all()
    assert (n_steps == 20).any() and (n_steps < 20).any() and (par[0] < 5).all()


def _planner(backend, obstacles, sampler, max_saturation_s=0.5, clearance_m=0.0,
             separation_m=0.0):
    b = Rect(y_min=0.0, y_max=20.0, z_min=0.0, z_max=10.0)
    checker = ValidityChecker(b, tuple(obstacles), 0.2, 0.6, clearance_m, separation_m)
    prop = ClosedLoopPropagator(PARAMS, sampler, 0.05, (0.0, 20.0, 0.0, 10.0), backend)
    return CLRRT(prop, checker, 1.0, expansions=150, batch_size=50,
                 max_saturation_s=max_saturation_s)


def test_branch_feasibility_equals_the_numpy_test():
    """Margin, escape floors, separation from time-aligned others (different counts and
    lengths per request, held after their ends), saturation and the violation."""
    rng = np.random.default_rng(4)
    obstacles = [Rect(y_min=5.0, y_max=6.0, z_min=0.0, z_max=3.5),
                 Rect(y_min=9.0, y_max=9.5, z_min=4.0, z_max=7.0)]
    n_req, per = 4, 150
    n = n_req * per
    x0 = _random_states(rng, n, spread=1.0)
    # roots near the obstacles, three inside the margin (escape floors)
    roots = [np.array([5.5, 3.8]), np.array([8.7, 5.0]), np.array([9.25, 3.75]),
             np.array([3.0, 6.0])]
    for p, r in enumerate(roots):
        x0[p * per : (p + 1) * per, :2] = r + rng.normal(0, 0.3, (per, 2))
        x0[p * per, :2] = r
    vel = rng.normal(0, 1.5, (n, 2))
    steps = rng.integers(1, 21, n)
    prop = ClosedLoopPropagator(PARAMS, zero_disturbance, 0.05, (0.0, 20.0, 0.0, 10.0))
    xs, sat = prop.rollout(x0, x0[:, :2] + rng.normal(0, 1.0, (n, 2)), vel, steps, rng)
    run0 = rng.choice([0.0, 0.1, 0.3], n)
    shapes = [(2, 30), (1, 5), (0, 1), (2, 12)]
    requests = []
    for p, (q, t) in enumerate(shapes):
        others = roots[p] + rng.normal(0, 0.8, (q, 1, 2)) + np.cumsum(
            rng.normal(0, 0.05, (q, t, 2)), axis=1)
        requests.append(PlanRequest(x0[p * per], roots[p], roots[p], roots[p][None], others))
    owner = np.repeat(np.arange(n_req), per)
    t0 = rng.integers(0, 25, n)
    results = []
    for backend in ("numba", "numpy"):
        planner = _planner(backend, obstacles, zero_disturbance, max_saturation_s=0.2,
                           clearance_m=0.25, separation_m=0.8)
        limits = planner._limits(requests)
        results.append(planner._feasible(xs, sat, steps, run0, owner, t0, limits))
    (valid_k, run_k, viol_k), (valid_n, run_n, viol_n) = results
    np.testing.assert_array_equal(valid_k, valid_n)
    np.testing.assert_allclose(run_k, run_n, rtol=0, atol=ATOL)
    np.testing.assert_allclose(viol_k, viol_n, rtol=0, atol=ATOL)
    assert 0.05 < valid_n.mean() < 0.9 and (run_n > 0).any()
    assert (viol_n == 0).any() and ((viol_n > 0) & (viol_n < 1.0)).any()
    assert (viol_n > 1e3).any()  # real collisions closer than the floor are penalized
    active = np.arange(2)[None, :] < limits.n_others[:, None]
    assert (limits.clear_floor < 0.25).any() and (limits.sep_floor[active] < 0.8).any()


def test_feasibility_in_a_crowd_equals_the_all_pairs_test():
    """The kernels skip the others whose paths' boxes stay beyond the floor of a branch's
    (or a held point's) box: in a crowd of 15 others at 0-12 m, passing by and far, the
    verdicts, violations and shortfalls equal the numpy all-pairs reference, and the crowd
    holds pairs of both kinds (skipped and kept by the broad phase)."""
    rng = np.random.default_rng(21)
    n_req, per, q = 2, 300, 15
    n = n_req * per
    roots = [np.array([6.0, 5.0]), np.array([13.0, 4.0])]
    x0 = _random_states(rng, n, spread=1.0)
    for p, r in enumerate(roots):
        x0[p * per : (p + 1) * per, :2] = r + rng.normal(0, 0.5, (per, 2))
    steps = rng.integers(1, 21, n)
    prop = ClosedLoopPropagator(PARAMS, zero_disturbance, 0.05, (0.0, 20.0, 0.0, 10.0))
    xs, sat = prop.rollout(x0, x0[:, :2], rng.normal(0, 1.0, (n, 2)), steps, rng)
    requests = []
    for r in roots:
        start = r + np.concatenate([rng.normal(0, 1.0, (3, 1, 2)),
                                    rng.uniform(-12, 12, (q - 3, 1, 2))])
        others = start + np.linspace(0, 1, 40)[None, :, None] * rng.normal(0, 3.0, (q, 1, 2))
        requests.append(PlanRequest(np.r_[r, 0.0, 0.0, 0.0, 0.0], r, r, r[None], others))
    owner = np.repeat(np.arange(n_req), per)
    t0 = rng.integers(0, 30, n)
    out = []
    for backend in ("numba", "numpy"):
        planner = _planner(backend, [], zero_disturbance, clearance_m=0.0, separation_m=0.8)
        limits = planner._limits(requests)
        out.append((*planner._feasible(xs, sat, steps, np.zeros(n), owner, t0, limits),
                    planner._tail_shortfall(xs[-1, :, :2], t0 + steps, owner, limits,
                                            limits.sep_floor)))
    for got, want in zip(*out, strict=True):
        np.testing.assert_allclose(got, want, rtol=0, atol=ATOL)
    valid, tail = out[1][0], out[1][3]
    assert 0.1 < valid.mean() < 0.95 and (tail > 0).any() and (tail == 0).any()
    # the broad phase both skips and keeps (branch, other) pairs here: the gap between
    # each branch's box (steps 1..n) and each other's box, against the separation floor
    k = np.arange(xs.shape[0])[:, None]
    inside = (k >= 1) & (k <= steps[None, :])
    y, z = xs[..., 0], xs[..., 1]
    box = [np.where(inside, v, fill).min(0) if f == "min" else np.where(inside, v, fill).max(0)
           for v, f, fill in ((y, "min", np.inf), (y, "max", -np.inf), (z, "min", np.inf),
                              (z, "max", -np.inf))]
    o = np.stack([r.others for r in requests])[owner]  # (B, Q, T, 2)
    gy = np.maximum.reduce([o[..., 0].min(-1) - box[1][:, None],
                            box[0][:, None] - o[..., 0].max(-1), np.zeros((n, q))])
    gz = np.maximum.reduce([o[..., 1].min(-1) - box[3][:, None],
                            box[2][:, None] - o[..., 1].max(-1), np.zeros((n, q))])
    skipped = np.hypot(gy, gz) >= 0.8
    assert skipped.any() and (~skipped).any()
    # and so does the request-level phase before it: the union of a request's branch
    # boxes against each other's whole path (the earliest window is 0 here)
    union = [np.array([box[0][owner == p].min(), box[1][owner == p].max(),
                       box[2][owner == p].min(), box[3][owner == p].max()])
             for p in range(n_req)]
    whole = [np.array([r.others[..., 0].min(1), r.others[..., 0].max(1),
                       r.others[..., 1].min(1), r.others[..., 1].max(1)]) for r in requests]
    far = np.array([np.hypot(np.maximum.reduce([w[0] - u[1], u[0] - w[1], np.zeros(q)]),
                             np.maximum.reduce([w[2] - u[3], u[2] - w[3], np.zeros(q)]))
                    >= 0.8 for u, w in zip(union, whole, strict=True)])
    assert all(t0[owner == p].min() + 1 < planning_kernels.BOX_STEPS for p in range(n_req))
    assert far.any() and (~far).any()


def test_request_phase_keeps_every_other_some_branch_comes_near():
    """The feasibility kernel's first broad phase (per request: the union of its branches'
    boxes against each other's box from the earliest window on) drops no other that a
    branch comes near: still others beyond each extreme point of a request's branches
    (the union's edges) at 0.45, 0.75 and 1 m, and others that cross the branches in the
    first steps only, then leave; the verdicts and violations equal the numpy all-pairs
    test, and the near others of both kinds do fall short of the 0.8 m floor."""
    rng = np.random.default_rng(8)
    n_req, per, sep = 3, 80, 0.8
    n = n_req * per
    centres = np.array([[4.0, 5.0], [10.0, 3.0], [16.0, 6.0]])
    owner = np.repeat(np.arange(n_req), per)
    x0 = _random_states(rng, n, spread=0.3)
    x0[:, :2] = centres[owner] + rng.normal(0, 0.3, (n, 2))
    steps = rng.integers(1, 21, n)
    prop = ClosedLoopPropagator(PARAMS, zero_disturbance, 0.05, (0.0, 20.0, 0.0, 10.0))
    xs, sat = prop.rollout(x0, x0[:, :2], rng.normal(0, 0.5, (n, 2)), steps, rng)
    t_len, n_cross = 40, 6
    k = np.arange(t_len)[None, :, None]
    inside = (np.arange(xs.shape[0])[:, None] >= 1) & (np.arange(xs.shape[0])[:, None]
                                                        <= steps[None, :])
    outward = np.array([[-1.0, 0.0], [1.0, 0.0], [0.0, -1.0], [0.0, 1.0]])
    requests = []
    for p, c in enumerate(centres):
        points = xs[:, owner == p, :2][inside[:, owner == p]]  # every step 1..n_steps
        extreme = points[[points[:, 0].argmin(), points[:, 0].argmax(), points[:, 1].argmin(),
                          points[:, 1].argmax()]]
        still = np.stack([e + r * u for e, u in zip(extreme, outward, strict=True)
                          for r in (0.45, 0.75, 1.0)])[:, None, :] + 0 * k
        angle = rng.uniform(0, 2 * np.pi, (n_cross, 1))
        heading = np.concatenate([np.cos(angle), np.sin(angle)], axis=1)[:, None, :]
        cross = c + (k - 3.0) * heading  # through the branches at steps 0-6, then away
        requests.append(PlanRequest(np.r_[c, 0.0, 0.0, 0.0, 0.0], c, c, c[None],
                                    np.concatenate([still, cross])))
    t0 = np.zeros(n, dtype=np.int64)  # the earliest window: 0, whose box holds the crossing
    out = []
    for backend in ("numba", "numpy"):
        planner = _planner(backend, [], zero_disturbance, clearance_m=0.0, separation_m=sep)
        limits = planner._limits(requests)
        out.append(planner._feasible(xs, sat, steps, np.zeros(n), owner, t0, limits))
    for got, want in zip(*out, strict=True):
        np.testing.assert_allclose(got, want, rtol=0, atol=ATOL)
    # which others fall short of the floor at some step of some branch (all pairs)
    j = np.minimum(np.arange(1, xs.shape[0]), t_len - 1)
    for p, r in enumerate(requests):
        mine = owner == p
        aligned = np.swapaxes(r.others[:, j], 0, 1)[:, None]  # (S, 1, Q, 2)
        d = np.linalg.norm(xs[1:, mine][:, :, None, :2] - aligned, axis=-1)  # (S, B_p, Q)
        short = ((d < sep) & inside[1:, mine][..., None]).any(axis=(0, 1))  # (Q,)
        np.testing.assert_array_equal(short[:12], np.tile([True, True, False], 4))
        assert short[12:].any()


def test_near_obstacles_keeps_every_obstacle_that_decides_a_point():
    """The broad phase of the feasibility kernel: over each of 400 random boxes among 30
    random rectangles (a warehouse's shelves), the clearance and the collision verdict of
    points of the box (corners, edges, inside) computed from the kept obstacles alone equal
    those from all of them, to the bit; the phase drops obstacles (else it would prune
    nothing) but never one a box overlaps."""
    rng = np.random.default_rng(31)
    bounds = np.array([0.0, 80.0, 0.0, 40.0])
    lo = rng.uniform([0, 0], [78, 38], (30, 2))
    obstacles = np.column_stack([lo[:, 0], lo[:, 0] + rng.uniform(0.2, 6, 30),
                                 lo[:, 1], lo[:, 1] + rng.uniform(0.2, 3, 30)])
    kept = np.empty(30, dtype=np.int64)
    dropped, several = 0, 0
    for size in rng.choice([0.05, 0.5, 2.0, 8.0], 400):
        y0, z0 = rng.uniform([0, 0], [80 - size, 40 - size])
        y1, z1 = y0 + size * rng.uniform(0.1, 1), z0 + size * rng.uniform(0.1, 1)
        n = planning_kernels.near_obstacles(bounds, obstacles, 0.2, y0, y1, z0, z1, kept)
        sub = np.ascontiguousarray(obstacles[kept[:n]]).reshape(-1, 4)
        u = rng.uniform(0, 1, (40, 2))
        u[:4] = [[0, 0], [0, 1], [1, 0], [1, 1]]
        u[4:8, 0] = 0  # on an edge
        pts = np.column_stack([y0 + u[:, 0] * (y1 - y0), z0 + u[:, 1] * (z1 - z0)])
        np.testing.assert_array_equal(planning_kernels.clearance(bounds, sub, 0.2, pts),
                                      planning_kernels.clearance(bounds, obstacles, 0.2, pts))
        np.testing.assert_array_equal(planning_kernels.collides(bounds, sub, 0.2, pts),
                                      planning_kernels.collides(bounds, obstacles, 0.2, pts))
        overlap = ((obstacles[:, 0] <= y1) & (obstacles[:, 1] >= y0)
                   & (obstacles[:, 2] <= z1) & (obstacles[:, 3] >= z0))
        assert set(np.flatnonzero(overlap)) <= set(kept[:n].tolist())
        dropped += 30 - n
        several += n > 1
    assert dropped > 0 and several > 0  # both the pruned and the kept side are exercised


def test_clearance_kernel_equals_numpy_clearance():
    rng = np.random.default_rng(12)
    obstacles = (Rect(y_min=5.0, y_max=6.0, z_min=0.0, z_max=3.5),
                 Rect(y_min=14.0, y_max=15.0, z_min=6.5, z_max=10.0))
    checker = ValidityChecker(Rect(y_min=0.0, y_max=20.0, z_min=0.0, z_max=10.0), obstacles,
                              0.2, 0.6, 0.25, 0.7)
    points = np.vstack([rng.uniform([-1, -1], [21, 11], (5000, 2)), [[5.5, 1.0], [6.0, 3.5]]])
    bounds, obs = checker.packed
    np.testing.assert_allclose(planning_kernels.clearance(bounds, obs, 0.2, points),
                               checker.clearance(points), rtol=0, atol=ATOL)


@pytest.mark.parametrize("safety", [False, True])
def test_clrrt_trees_equal_across_backends(safety):
    """The whole planner: same generator state, same trees and plans from both backends;
    with ``safety`` the margin, the separation from other vehicles' plans (one of them
    coming head-on), the safe stops and a fallback (a root boxed in by another vehicle
    and the pillar) are exercised too."""
    s = load_scenario("paper")
    belief = build_belief(s)
    reqs = []
    tau = 0.05 * np.arange(60)[:, None]
    cases = [(np.array([1.0, 5.0]), np.array([4.0, 5.5]),
              np.array([4.0, 5.3]) + tau * np.array([-1.0, 0.0])),  # head-on
             (np.array([4.5, 1.5]), np.array([7.0, 1.2]),  # past the pillar
              np.array([4.6, 4.0]) + 0 * tau),
             (np.array([4.6, 1.0]), np.array([4.6, 3.0]),  # between the pillar and a vehicle
              np.array([4.0, 1.0]) + 0 * tau)]
    for a, g, other in cases:
        guide = a + np.linspace(0, 1, 12)[:, None] * (g - a)
        others = other[None] if safety else None
        root = hover_state(a)
        if len(reqs) == 2:
            root[3] = 1.0  # flying at the pillar: every branch gets closer first
        reqs.append(PlanRequest(root, a, g, guide, others))
    margins = dict(clearance_m=0.25, separation_m=0.7) if safety else {}
    plans = [_planner(b, s.world.obstacles, belief.sample, **margins).plan(
        reqs, np.random.default_rng(5)) for b in ("numba", "numpy")]
    for pk, pn in zip(*plans, strict=True):
        np.testing.assert_array_equal(pk.tree_parent, pn.tree_parent)
        np.testing.assert_array_equal(pk.chosen, pn.chosen)
        np.testing.assert_allclose(pk.predicted_x, pn.predicted_x, rtol=0, atol=ATOL)
        np.testing.assert_allclose(pk.reference.points, pn.reference.points, rtol=0, atol=ATOL)
        assert pk.score == pytest.approx(pn.score, abs=ATOL)
        assert pk.fallback == pn.fallback and pk.violation == pytest.approx(pn.violation,
                                                                             abs=ATOL)
    if safety:
        assert [p.fallback for p in plans[1]] == [False, False, True]


def test_tail_shortfall_kernel_equals_numpy():
    rng = np.random.default_rng(13)
    others = rng.uniform(0, 5, (3, 2, 40, 2))
    n_others = np.array([2, 1, 0])
    sep_floor = rng.uniform(0.3, 1.5, (3, 2))
    pos = rng.uniform(0, 5, (500, 2))
    step = rng.integers(-2, 50, 500)  # before the start and past the end too
    owner = rng.integers(0, 3, 500)
    from windward.planning.clrrt import _Limits

    limits = _Limits(np.zeros(3), others, n_others, sep_floor)
    got, want = (_planner(b, [], zero_disturbance)._tail_shortfall(pos, step, owner, limits,
                                                                   sep_floor)
                 for b in ("numba", "numpy"))
    np.testing.assert_allclose(got, want, rtol=0, atol=ATOL)
    assert (want[owner == 2] == 0).all() and (want > 0).any() and (want == 0).any()


# --------------------------------------------------------------------------- the true field


def _every_component_field(tmp_path):
    rng = np.random.default_rng(6)
    values = rng.normal(0, 1.0, (9, 6, 2))
    path = tmp_path / "field.npy"
    np.save(path, values)
    return DisturbanceField([
        UniformComponent(type="uniform", force_N=(0.3, -0.1), gust_std_N=0.05),
        JetComponent(type="jet", center=(10.0, 5.0), direction=(1.0, -0.5), strength_N=2.5,
                     width_m=1.5, length_m=2.5, gust_std_N=(0.3, 0.1)),
        VortexComponent(type="vortex", center=(16.5, 6.0), strength_N=-0.6, core_radius_m=1.5,
                        gust_std_N=0.1),
        GridComponent(type="grid", path=str(path), origin=(2.0, 1.0), spacing_m=1.5,
                      gust_std_N=0.2),
    ])


def test_field_sample_equals_disturbance_field_sample(tmp_path):
    field = _every_component_field(tmp_path)
    rng = np.random.default_rng(7)
    # inside and well outside the gridded component (its clamped edges), the vortex centre
    points = np.vstack([rng.uniform([-5, -5], [25, 15], (3000, 2)), [[16.5, 6.0]]])
    table, values = sim_kernels.pack_field(field)
    want = field.sample(points, np.random.default_rng(8))
    got = sim_kernels.field_sample(table, values, points,
                                np.random.default_rng(8).standard_normal(points.shape))
    np.testing.assert_allclose(got, want, rtol=0, atol=ATOL)
    np.testing.assert_allclose(
        sim_kernels.field_sample(table, values, points, np.zeros_like(points)),
        field.mean(points), rtol=0, atol=ATOL)


def test_collides_equals_validity_checker(tmp_path):
    rng = np.random.default_rng(10)
    obstacles = (Rect(y_min=5.0, y_max=6.0, z_min=0.0, z_max=3.5),
                 Rect(y_min=14.0, y_max=15.0, z_min=6.5, z_max=10.0))
    checker = ValidityChecker(Rect(y_min=0.0, y_max=20.0, z_min=0.0, z_max=10.0), obstacles,
                              0.2, 0.6)
    corner = np.array([6.0, 3.5]) + 0.2 * np.array([np.cos(0.7), np.sin(0.7)])
    points = np.vstack([rng.uniform([-1, -1], [21, 11], (5000, 2)), corner, [[20.0, 10.0]]])
    bounds, obs = checker.packed
    np.testing.assert_array_equal(planning_kernels.collides(bounds, obs, 0.2, points),
                                  checker.collides(points))


# --------------------------------------------------------------------------- the executor


def _fleet_with_goals(backend, overrides=()):
    """The paper fleet (small CL-RRT budget) with goals for all but its last vehicle (which
    keeps hovering, no plan): fleet, state, belief and the truth and plan generators."""
    s = load_scenario("paper", ["planning.clrrt.expansions=40", "planning.clrrt.batch_size=20",
                                *overrides])
    g = world_grid(s.world)
    fleet = build_fleet(s, field_from_config(s.field), g,
                        ~occupancy_grid(g, s.world.obstacles, s.vehicle.radius_m), backend)
    belief = build_belief(s)
    rt, rp = (mission_rngs(3)[k] for k in ("truth", "plan"))
    fs = fleet.init_state(np.asarray(s.team.starts))
    for i in range(fs.n - 1):
        fleet.set_goal(fs, i, s.targets[i + 3].position, belief)
    return fleet, fs, belief, rt, rp


def _flight(backend, overrides, n_steps, stepwise=False):
    fleet, fs, belief, rt, rp = _fleet_with_goals(backend, overrides)
    if stepwise:
        for _ in range(n_steps):
            fleet.step(fs, belief, rt, rp)
    else:
        fleet.advance(fs, belief, rt, rp, n_steps)
    return fs, belief, rt


@pytest.mark.parametrize("overrides", [
    [],
    # a downdraught beyond the thrust limit (m g + 5 N > 9 N) pushes the vehicles into the
    # floor whatever they plan: collision counting on both paths
    ["field.components=[{type: uniform, force_N: [-7.0, -5.0], gust_std_N: 0.5}]"],
])
def test_fleet_flight_equals_across_backends(overrides):
    (fk, bk, rk), (fn, bn, rn) = (_flight(b, overrides, 150) for b in ("numba", "numpy"))
    np.testing.assert_allclose(fk.x, fn.x, rtol=0, atol=1e-10)
    np.testing.assert_allclose(bk.mean, bn.mean, rtol=0, atol=1e-10)
    np.testing.assert_allclose(bk.cov, bn.cov, rtol=0, atol=1e-12)
    np.testing.assert_allclose(fk.tracking_error_sum, fn.tracking_error_sum, rtol=1e-10)
    np.testing.assert_array_equal(fk.tracking_steps, fn.tracking_steps)
    np.testing.assert_array_equal(fk.collisions, fn.collisions)
    np.testing.assert_array_equal(fk.in_collision, fn.in_collision)
    assert rk.standard_normal() == rn.standard_normal()  # same draws consumed
    if overrides:
        assert fn.collisions.sum() > 0


def test_compiled_step_equals_compiled_advance():
    (a, ba, _), (b, bb, _) = (_flight("numba", [], 120, stepwise=w) for w in (False, True))
    np.testing.assert_array_equal(a.x, b.x)
    # the belief's prediction is applied in other splits of the same time: rounding only
    np.testing.assert_allclose(ba.cov, bb.cov, rtol=1e-12)
    np.testing.assert_allclose(ba.mean, bb.mean, rtol=1e-12)


@pytest.mark.filterwarnings("ignore:invalid value:RuntimeWarning")
def test_diverging_flight_raises(tmp_path):
    """A non-finite state is reported (NonFiniteStateError naming the vehicle), never indexed
    into the gridded field."""
    from windward.sim.health import NonFiniteStateError

    field = _every_component_field(tmp_path)
    table, values = sim_kernels.pack_field(field)
    got = sim_kernels.field_sample(table, values, np.array([[np.nan, 1.0]]), np.zeros((1, 2)))
    assert np.isnan(got).all()
    s = load_scenario("paper")
    g = world_grid(s.world)
    # (world._bilinear itself raises IndexError on NaN points: the numpy loop flies the
    # scenario's analytic field)
    for backend, truth in (("numba", field), ("numba", field_from_config(s.field)),
                           ("numpy", field_from_config(s.field))):
        fleet = build_fleet(s, truth, g,
                            ~occupancy_grid(g, s.world.obstacles, s.vehicle.radius_m), backend)
        fs = fleet.init_state(np.asarray(s.team.starts))
        fs.x[1, 4] = np.inf
        with pytest.raises(NonFiniteStateError, match="vehicle state of vehicle 1"):
            fleet.advance(fs, build_belief(s), np.random.default_rng(0),
                          np.random.default_rng(1), 5)


# --------------------------------------------------------------------------- references


def _random_plan(rng, k, m):
    """A LocalPlan with k reference knots (repeated times too) and m predicted states."""
    from windward.planning.clrrt import LocalPlan, PiecewiseLinearReference

    kt = np.cumsum(np.r_[0.0, rng.choice([0.0, 0.05, 0.3, 0.7], size=k - 1)])
    ref = PiecewiseLinearReference(kt, rng.uniform(0, 10, (k, 2)))
    pt = np.cumsum(np.r_[0.0, rng.uniform(0.01, 0.2, m - 1)])
    return LocalPlan(ref, pt, rng.normal(0, 3, (m, 6)), False, 0.0, np.zeros(1, int),
                     np.zeros((1, 1, 2)), np.zeros(1, int), np.zeros(1, int), 0)


def test_interp_equals_numpy_interp_bit_for_bit():
    rng = np.random.default_rng(0)
    for trial in range(200):
        n = int(rng.integers(1, 9))
        xp = np.sort(rng.choice(np.round(rng.uniform(-2, 2, 6), 1), size=n))  # repeats
        fp = rng.normal(0, 1, (n, 2))
        fp[rng.random(n) < 0.1] = np.inf
        x = np.r_[rng.uniform(-3, 3, 30), xp, np.nan, -np.inf, np.inf]
        for col in (0, 1):
            want = np.interp(x, xp, fp[:, col])
            got = np.array([sim_kernels.interp(v, xp, fp, col) for v in x])
            np.testing.assert_array_equal(got, want, err_msg=f"trial {trial}")


@pytest.mark.filterwarnings("ignore:divide by zero:RuntimeWarning")  # repeated knots
@pytest.mark.parametrize("k", [1, 2, 5])
def test_plan_rows_and_predicted_rows_equal_the_plan_methods(k):
    rng = np.random.default_rng(k)
    plan = _random_plan(rng, k, 17)
    t0 = 3.25
    times = t0 + np.r_[-0.2, np.linspace(0, 3.0, 61), plan.reference.times]
    ref = np.full((len(times), 3, 3, 2), np.nan)
    pred = np.full((len(times), 3, 2), np.nan)
    r = plan.reference
    sim_kernels.plan_rows(times, t0, r.times, r.points, plan.predicted_t, plan.predicted_x, 1,
                          ref, pred)
    np.testing.assert_array_equal(ref[:, 1], r.reference(times - t0))
    np.testing.assert_array_equal(pred[:, 1], plan.predicted_position(times - t0))
    assert np.isnan(ref[:, [0, 2]]).all()  # the other vehicles' rows untouched
    tau = 0.05 * np.arange(40)
    out = np.zeros((2, 40, 2))
    sim_kernels.predicted_rows(0.4, tau, plan.predicted_t, plan.predicted_x, 1, out)
    np.testing.assert_array_equal(out[1], plan.predicted_position(0.4 + tau))


def test_min_pair_d2_equals_all_pairs():
    rng = np.random.default_rng(4)
    for trial in range(300):
        n = int(rng.integers(1, 25))
        x = rng.uniform(0, rng.choice([0.5, 5.0, 50.0]), (n, 6))
        if n > 3 and trial % 3 == 0:
            x[1, :2] = x[0, :2]  # a tie at distance 0
            x[2, 0] = x[3, 0]  # equal y
        best = np.inf if trial % 2 else float(rng.uniform(0, 1))
        order = rng.permutation(n)  # any starting order
        d2 = [(x[a, 0] - x[b, 0]) ** 2 + (x[a, 1] - x[b, 1]) ** 2
              for a in range(n) for b in range(a + 1, n)]
        assert sim_kernels.min_pair_d2(x, order, best) == min([best, *d2])
        np.testing.assert_array_equal(np.sort(order), np.arange(n))  # still a permutation
        assert (np.diff(x[order, 0]) >= 0).all()  # sorted by y


def test_boxes_far_apart_means_every_pair_of_points_is_farther():
    """The broad phase of the replan's priority check: far-apart boxes never hold two
    points closer than the distance; boxes it keeps can (a point of each near enough)."""
    from windward.sim.fleet import _boxes_far_apart

    rng = np.random.default_rng(9)
    for _ in range(500):
        a, b = (rng.uniform(0, 1, (8, 2)) + rng.uniform(0, 2.5, 2) for _ in range(2))
        box = lambda p: np.r_[p.min(axis=0), p.max(axis=0)]  # noqa: E731
        far = _boxes_far_apart(box(a), box(b)[None], 0.5)[0]
        closest = np.min(np.linalg.norm(a[:, None] - b[None], axis=-1))
        if far:
            assert closest > 0.5
        corner_gap = np.maximum(np.maximum(box(a)[:2] - box(b)[2:], box(b)[:2] - box(a)[2:]),
                                0)
        assert far == (np.hypot(*corner_gap) > 0.5)


def test_fleet_trace_holds_the_positions_of_every_step():
    """advance's trace equals the positions after each single step, on both backends."""
    for backend in ("numba", "numpy"):
        fleet, fs, belief, rt, rp = _fleet_with_goals(backend)
        trace = np.full((60, fs.n, 2), np.nan)
        fleet.advance(fs, belief, rt, rp, 60, trace=trace)
        for j in (0, 17, 49, 59):
            stepped, _, _ = _flight(backend, [], j + 1, stepwise=True)
            np.testing.assert_array_equal(trace[j], stepped.x[:, :2])


def test_draw_order_is_decreasing_steps_with_ties_by_index():
    n_steps = np.random.default_rng(4).integers(1, 9, 200)
    perm, n_active = planning_rollout.draw_order(n_steps)
    want = sorted(range(len(n_steps)), key=lambda b: (-n_steps[b], b))  # brute force
    np.testing.assert_array_equal(perm, want)
    np.testing.assert_array_equal(n_active, [(n_steps > k).sum() for k in range(8)])


@pytest.mark.parametrize("low, high, size", [(1, 9, 200), (0, 3, 50), (0, 1, 7), (5, 6, 1),
                                             (1, 2000, 40), (-3, 5, 30)])
def test_compiled_draw_order_is_the_stable_argsort(low, high, size):
    """The kernel's counting sort (and its mergesort fallback for negative or widely spread
    counts) against numpy's stable argsort: ties, zeros, one branch."""
    n_steps = np.random.default_rng(high).integers(low, high, size)
    perm, n_active = planning_rollout._draw_order(n_steps)
    want = np.argsort(-n_steps, kind="stable")
    np.testing.assert_array_equal(perm, want)
    np.testing.assert_array_equal(n_active, [(n_steps > k).sum() for k in range(n_steps.max())])


@pytest.mark.parametrize("backend", ["numba", "numpy"])
def test_rollout_draws_one_pair_per_simulated_step_in_the_draw_order(backend):
    """The reference calls the sampler once per step with the running branches' points in
    the draw order; both backends consume sum(n_steps) pairs of normals, no padding."""
    rng = np.random.default_rng(5)
    grid = Grid((0.0, 0.0), (40, 20), 0.5)
    belief = _random_spd_belief(rng, grid)
    n = 40
    x0 = _random_states(rng, n)
    steps = rng.integers(1, 12, n)
    seen = []

    def recording(points, r):
        seen.append(points.copy())
        return belief.sample(points, r)

    sampler = belief.sample if backend == "numba" else recording
    prop = ClosedLoopPropagator(PARAMS, sampler, 0.05, grid.extent, backend)
    r = np.random.default_rng(6)
    xs, _ = prop.rollout(x0, x0[:, :2], rng.normal(0, 1.0, (n, 2)), steps, r)
    after = np.random.default_rng(6)
    after.standard_normal((int(steps.sum()), 2))
    assert r.standard_normal() == after.standard_normal()
    if backend == "numpy":
        perm, n_active = planning_rollout.draw_order(steps)
        assert [len(p) for p in seen] == list(n_active)
        for k, p in enumerate(seen):
            np.testing.assert_array_equal(p, np.clip(xs[k, perm[: n_active[k]], :2],
                                                     *np.reshape(grid.extent, (2, 2)).T))


@pytest.mark.parametrize("n", [1, 3, 7, 8, 11, 13, 21])
def test_compiled_rollout_branches_are_independent_lanes(n):
    """Each branch of a compiled rollout (no disturbance) has the very bits of its rollout
    alone: the step's 8-lane vectors, their padding lanes past the running branches and
    the scalar tail compute each lane by itself (all tails 0-7 are met as branches end)."""
    rng = np.random.default_rng(n)
    x0 = _random_states(rng, n)
    steps = rng.permutation(np.arange(1, n + 1)) + 2
    start, vel = x0[:, :2], rng.normal(0, 1.0, (n, 2))
    prop = ClosedLoopPropagator(PARAMS, zero_disturbance, 0.05, (0.0, 20.0, 0.0, 10.0),
                                "numba")
    xs, sat = prop.rollout(x0, start, vel, steps, rng)
    for b in range(n):
        one, one_sat = prop.rollout(x0[b:b + 1], start[b:b + 1], vel[b:b + 1], steps[b:b + 1],
                                    rng)
        np.testing.assert_array_equal(xs[: steps[b] + 1, b], one[:, 0])
        np.testing.assert_array_equal(xs[steps[b]:, b], np.broadcast_to(one[-1, 0],
                                                                        xs[steps[b]:, b].shape))
        np.testing.assert_array_equal(sat[: steps[b], b], one_sat[:, 0])
        assert not sat[steps[b]:, b].any()


@pytest.mark.parametrize("backend", ["numba", "numpy"])
@pytest.mark.parametrize("n_x, n_s", [(0, 0), (3, 2)])
def test_rollout_of_no_branches_or_mismatched_ones_raises(backend, n_x, n_s):
    """No branch (the numpy reference's max of an empty array) or fewer step counts than
    states: a ValueError, not a read past the arrays (the compiled loops check no bounds)."""
    grid = Grid((0.0, 0.0), (40, 20), 0.5)
    belief = _random_spd_belief(np.random.default_rng(2), grid)
    x0 = hover_state(np.full((n_x, 2), 3.0))
    prop = ClosedLoopPropagator(PARAMS, belief.sample, 0.05, grid.extent, backend)
    with pytest.raises(ValueError):
        prop.rollout(x0, x0[:, :2], np.zeros((n_x, 2)), np.full(n_s, 3),
                     np.random.default_rng(0))
