"""CL-RRT's compiled glue and broad phases against their oracles, bit for bit.

The kernels of :mod:`windward.planning.tree_kernels` against the numpy references of
:class:`windward.planning.backend.NumpyBackend` (``np.testing.assert_array_equal``: the
missions' results must not move by one ulp); the broad phases of the feasibility and
tail kernels (obstacles per grid cell, the others' boxes per window of steps) against the
same kernels with no broad phase at all (every obstacle in every cell, boxes that
contain the plane).
"""

from __future__ import annotations

import numpy as np
import pytest

from windward.planning import kernels, tree_kernels
from windward.planning.backend import BACKENDS, MAX_CELLS, obstacle_index
from windward.planning.clrrt import PiecewiseLinearReference
from windward.planning.validity import ValidityChecker
from windward.scenario import Rect

REF = BACKENDS["numpy"]
FAST = BACKENDS["numba"]


def _assert_same(got, want):
    assert len(got) == len(want)
    for g, w in zip(got, want, strict=True):
        g, w = np.asarray(g), np.asarray(w)
        assert g.shape == w.shape
        np.testing.assert_array_equal(g, w)


def _trees(rng, n_req=5, cap=40, steps=6):
    """Random padded trees with valid parent links (parent index < node) and ties."""
    count = rng.integers(1, cap + 1, n_req)
    count[0] = cap
    count[1] = 1  # a root alone
    parent = np.full((n_req, cap), -1, dtype=np.int64)
    for p in range(n_req):
        for n in range(1, cap):
            parent[p, n] = rng.integers(0, n)
    n_steps = rng.integers(1, steps + 1, (n_req, cap))
    n_steps[:, 0] = 0
    node_t = np.zeros((n_req, cap))
    for n in range(1, cap):
        node_t[:, n] = node_t[np.arange(n_req), parent[:, n]] + 0.05 * n_steps[:, n]
    state = rng.normal(0, 3, (n_req, cap, 6))
    ref = rng.normal(0, 3, (n_req, cap, 2))
    ref[:, 5:9] = ref[:, 4:5]  # equal points: tied scores
    node_t[:, 5:9] = node_t[:, 4:5]
    paths = rng.normal(0, 3, (n_req, cap, steps + 1, 6))
    return dict(count=count, parent=parent, steps=n_steps, node_t=node_t, state=state,
                ref=ref, paths=paths, sat_run=rng.uniform(0, 0.4, (n_req, cap)))


def _others(rng, n_req, q, t):
    others = rng.uniform(-4, 4, (n_req, q, 1, 2)) + np.cumsum(
        rng.normal(0, 0.2, (n_req, q, t, 2)), axis=2)
    n_others = rng.integers(0, q + 1, n_req).astype(np.int64)
    sep = rng.uniform(0.3, 2.5, (n_req, q))
    return np.ascontiguousarray(others), n_others, sep


def test_place_samples_equals_the_numpy_placement():
    rng = np.random.default_rng(0)
    guides = rng.normal(0, 5, (4, 7, 2))
    pick = rng.integers(0, 7, (4, 33))
    noise = rng.standard_normal((4, 33, 2))
    u = rng.random((4, 33))
    goals = rng.normal(0, 5, (4, 2))
    u[0, :3] = 0.1  # exactly the bias: not on the goal
    want = REF.place_samples(guides, pick, noise, 0.7, u, 0.1, goals)
    _assert_same([FAST.place_samples(guides, pick, noise, 0.7, u, 0.1, goals)], [want])
    on_goal = (want == goals[:, None, :]).all(-1)
    assert on_goal.any() and (~on_goal).any()


def test_branch_roots_equals_the_numpy_gather():
    rng = np.random.default_rng(1)
    t = _trees(rng)
    t["node_t"][0, :10] = 0.05 * (np.arange(10) + 0.5)  # halves: rint to even
    par = np.stack([rng.integers(0, c, 17) for c in t["count"]])
    par[0, :10] = np.arange(10)
    args = (t["state"], t["node_t"], t["sat_run"], par, 0.05)
    _assert_same(FAST.branch_roots(*args), REF.branch_roots(*args))


@pytest.mark.parametrize("q", [0, 3])
@pytest.mark.parametrize("accel", [None, 1.5])
def test_stop_candidates_equal_the_numpy_scores_and_stable_sort(q, accel):
    rng = np.random.default_rng(2 + q)
    t = _trees(rng, n_req=6, cap=50)
    n_req, cap = t["node_t"].shape
    others, n_others, sep = _others(rng, n_req, q, 25)
    if q:
        t["state"][:, :, :2] = rng.uniform(-4, 4, (n_req, cap, 2))  # some held too close
    rest = t["ref"] + 0.1
    bias = rng.normal(0, 0.1, (n_req, 2))
    goals = rng.normal(0, 3, (n_req, 2))
    goals[2] = rest[2, 3] + bias[2]  # a node resting on its goal: d = 0
    args = [rest, bias, goals, t["node_t"], t["count"], t["state"], t["ref"], 0.05, 1.2,
            0.0 if accel is None else accel, accel is not None, 8, others,
            n_others, sep]
    want = REF.stop_candidates(*args, None)
    _assert_same(FAST.stop_candidates(*args, FAST.others_index(others, n_others)), want)
    score, req = want[0], want[1]
    assert np.isfinite(score).sum() > 8 and len(req) > 8
    if q:
        assert (np.isinf(score[:, 1:]) & (np.arange(1, cap) < t["count"][:, None])).any()


def test_plan_chains_equal_the_numpy_chains():
    rng = np.random.default_rng(3)
    t = _trees(rng, n_req=5, cap=30)
    best = np.array([29, -1, 7, 1, -1])
    best[3] = min(1, t["count"][3] - 1) if t["count"][3] > 1 else -1
    stops = rng.normal(0, 1, (5, 9, 6))
    args = (t["parent"], t["node_t"], t["steps"], t["paths"], t["state"], best, stops, 0.05)
    got, want = FAST.plan_chains(*args), REF.plan_chains(*args)
    _assert_same(got, want)
    chains, off = want[0], want[1]
    assert chains[off[0]] == 0 and chains[off[1] - 1] == 29 and off[2] == off[1]


def _random_obstacles(rng, k):
    """``k`` random rectangles in a 20 x 10 m room (margin 0.2 m, pitch limit 0.6 rad):
    them, the packed bounds and obstacles and their per-cell index."""
    rects = tuple(Rect(y_min=y, y_max=y + w, z_min=z, z_max=z + h) for y, z, w, h in
                  rng.uniform([0, 0, 0.2, 0.2], [18, 9, 3, 1.5], (k, 4)))
    checker = ValidityChecker(Rect(y_min=0, y_max=20, z_min=0, z_max=10), rects, 0.2, 0.6)
    return (rects, *checker.packed, *obstacle_index(checker))


def test_obstacle_index_keeps_the_deciding_obstacles_bit_for_bit():
    """Feasibility with the per-cell obstacle lists equals it with every obstacle in every
    cell (no broad phase): points on cell borders, near corners, outside the bounds."""
    rng = np.random.default_rng(4)
    rects, bounds, obstacles, cells, counts, cell = _random_obstacles(rng, 25)
    assert counts.size <= MAX_CELLS + 200 and counts.max() < len(rects)
    n, s = 3000, 12
    xs = np.zeros((s + 1, n, 6))
    xs[..., :2] = rng.uniform([-0.5, -0.5], [20.5, 10.5], (n, 2)) + np.cumsum(
        rng.normal(0, 0.1, (s + 1, n, 2)), axis=0)
    xs[1:4, :200, :2] = np.round(xs[1:4, :200, :2] / cell) * cell  # on cell borders
    xs[..., 2] = rng.normal(0, 0.4, (s + 1, n))
    sat = np.zeros((s, n), dtype=bool)
    n_steps = rng.integers(1, s + 1, n).astype(np.int64)
    others, n_others, sep = np.zeros((1, 0, 1, 2)), np.zeros(1, dtype=np.int64), np.zeros((1, 0))
    boxes = kernels.others_boxes(others, n_others, kernels.BOX_STEPS)
    every = np.broadcast_to(np.arange(len(rects)), counts.shape + (len(rects),)).copy()
    floor = rng.choice([0.0, 0.25, -0.1], n)
    out = [kernels.branch_feasibility(
        xs, sat, n_steps, np.zeros(n), 0.05, bounds, obstacles, 0.2, 0.6, 0.5, floor,
        np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64), others, n_others, sep, 1e3,
        boxes, c, k, cell) for c, k in ((cells, counts), (every, np.full_like(counts, len(rects))))]
    _assert_same(out[0], out[1])
    valid, _, violation = out[1]
    assert 0.05 < valid.mean() < 0.95 and (violation > 1e3).any()


def _boxes_and_plane(others, n_others):
    """The others' boxes of :func:`kernels.others_boxes` and boxes containing the plane
    (no broad phase)."""
    boxes = kernels.others_boxes(others, n_others, kernels.BOX_STEPS)
    plane = np.empty_like(boxes)
    plane[..., 0::2], plane[..., 1::2] = -np.inf, np.inf
    return boxes, plane


def _with_and_without_boxes(xs, sat, n_steps, t0, owner, others, n_others, sep):
    """``branch_feasibility`` in open space (no obstacles) with the others' boxes and with
    boxes containing the plane, asserted equal; returns both."""
    bounds = np.array([-50.0, 50.0, -50.0, 50.0])
    obstacles = np.zeros((0, 4))
    cells, counts = kernels.obstacle_cells(bounds, obstacles, 0.2, 10.0)
    n = len(n_steps)
    got, want = (kernels.branch_feasibility(
        xs, sat, n_steps, np.zeros(n), 0.05, bounds, obstacles, 0.2, 0.6, 0.3,
        np.full(n, -1.0), t0, owner, others, n_others, sep, 1e3, b, cells, counts, 10.0)
        for b in _boxes_and_plane(others, n_others))
    _assert_same(got, want)
    return got, want


def test_others_boxes_skip_only_the_far_ones_bit_for_bit():
    """Feasibility and the held tails with the others' boxes per window of steps equal
    them with boxes containing the plane (every other vehicle tested at every step)."""
    rng = np.random.default_rng(5)
    n_req, q, t_len, s, per = 3, 12, 45, 20, 400
    others, n_others, sep = _others(rng, n_req, q, t_len)
    n_others[0] = q
    n = n_req * per
    xs = np.zeros((s + 1, n, 6))
    xs[..., :2] = rng.uniform(-5, 5, (n, 2)) + np.cumsum(rng.normal(0, 0.1, (s + 1, n, 2)), 0)
    sat = rng.random((s, n)) < 0.1
    n_steps = rng.integers(1, s + 1, n).astype(np.int64)
    owner = np.repeat(np.arange(n_req, dtype=np.int64), per)
    t0 = rng.integers(0, t_len + 10, n).astype(np.int64)  # some past the others' ends
    got, want = _with_and_without_boxes(xs, sat, n_steps, t0, owner, others, n_others, sep)
    assert 0.05 < want[0].mean() < 0.95
    pos = np.ascontiguousarray(xs[-1, :, :2])
    got, want = (kernels.tail_shortfall(pos, t0, owner, others, n_others, sep, b)
                 for b in _boxes_and_plane(others, n_others))
    _assert_same([got], [want])
    assert (want > 0).any() and (want == 0).any()


@pytest.mark.filterwarnings("ignore:divide by zero:RuntimeWarning",
                            "ignore:invalid value:RuntimeWarning")  # repeated knots
def test_reference_position_at_one_instant_equals_the_array_evaluation():
    """The scalar path of ``PiecewiseLinearReference.position`` (the fleet's replans)
    equals ``reference(t)[..., 0, :]`` (np.interp) bit for bit: knots, repeated knot times,
    before, after, NaN."""
    rng = np.random.default_rng(6)
    for trial in range(300):
        k = int(rng.integers(1, 7))
        times = np.sort(rng.choice(np.round(rng.uniform(0, 3, 5), 1), size=k))  # repeats
        ref = PiecewiseLinearReference(times, rng.normal(0, 4, (k, 2)))
        ts = np.r_[rng.uniform(-1, 4, 20), times, times + 1e-12, np.nan]
        want = ref.reference(ts)[:, 0, :]
        got = np.stack([ref.position(t) for t in ts])
        np.testing.assert_array_equal(got, want, err_msg=f"trial {trial}")
        assert ref.position(np.float64(ts[0])).shape == (2,)


def test_clearance_kernel_equals_the_checker_bit_for_bit():
    """The roots' clearance of ``CLRRT._limits`` through either backend: the same numbers."""
    rng = np.random.default_rng(7)
    rects = tuple(Rect(y_min=y, y_max=y + w, z_min=z, z_max=z + h) for y, z, w, h in
                  rng.uniform([0, 0, 0.2, 0.2], [18, 9, 3, 1.5], (25, 4)))
    checker = ValidityChecker(Rect(y_min=0, y_max=20, z_min=0, z_max=10), rects, 0.2, 0.6)
    points = rng.uniform([-1, -1], [21, 11], (4000, 2))
    _assert_same([FAST.clearance(checker, points)], [REF.clearance(checker, points)])


def test_others_boxes_windows_hold_every_step_of_the_branch_and_of_the_tail():
    """One other vehicle far away but at one step j* on the branch: the branch is
    infeasible exactly when one of its steps j = min(t0 + k, T - 1), k = 1..n, is j*, and
    a point held from step ``first`` falls short exactly when j* >= first (oracle: that
    count, and the kernels with boxes containing the plane). A window one step short at
    either end, or a held box starting a window late, misses j*."""
    t_len, s = 29, 11
    t0 = np.repeat(np.arange(t_len + 3, dtype=np.int64), s)
    n_steps = np.tile(np.arange(1, s + 1, dtype=np.int64), t_len + 3)
    n = len(t0)
    xs = np.zeros((s + 1, n, 6))
    sat = np.zeros((s, n), dtype=bool)
    owner = np.zeros(n, dtype=np.int64)
    n_others, sep = np.ones(1, dtype=np.int64), np.full((1, 1), 0.5)
    k = np.arange(1, s + 1)
    for j_star in range(t_len):
        others = np.full((1, 1, t_len, 2), 40.0)
        others[0, 0, j_star] = 0.0
        got, _ = _with_and_without_boxes(xs, sat, n_steps, t0, owner, others, n_others, sep)
        hits = ((np.minimum(t0[:, None] + k, t_len - 1) == j_star)
                & (k <= n_steps[:, None])).any(axis=1)
        np.testing.assert_array_equal(got[0], ~hits)
        pos = np.zeros((n, 2))
        got, want = (kernels.tail_shortfall(pos, t0, owner, others, n_others, sep, b)
                     for b in _boxes_and_plane(others, n_others))
        _assert_same([got], [want])
        np.testing.assert_array_equal(got > 0, j_star >= np.minimum(t0, t_len - 1))


@pytest.mark.parametrize("n_guides", [1, 3, 300])
def test_draw_samples_draws_the_numpy_numbers_from_the_generator(n_guides):
    """The kernel's integers / standard_normal / random from the generator itself equal the
    numpy calls bit for bit (picks in [0, G)), and leave the generator in the same state."""
    rng = np.random.default_rng(8)
    guides = rng.normal(0, 5, (4, n_guides, 2))
    goals = rng.normal(0, 5, (4, 2))
    r_ref, r_fast = np.random.default_rng(21), np.random.default_rng(21)
    for n_b in (1, 8, 33):
        want = REF.draw_samples(guides, r_ref, n_b, 0.7, 0.2, goals)
        got = FAST.draw_samples(guides, r_fast, n_b, 0.7, 0.2, goals)
        _assert_same([got], [want])
        assert r_fast.random() == r_ref.random()  # the handle shares the generator's state
    assert tree_kernels.rng_handle(r_fast) is tree_kernels.rng_handle(r_fast)  # built once
    assert r_fast.integers(0, 2**40) == r_ref.integers(0, 2**40)


def _settle_props(bounds):
    from windward.belief import DisturbanceBelief
    from windward.geometry import Grid
    from windward.planning.propagator import ClosedLoopPropagator
    from windward.quadrotor import QuadrotorParams

    rng = np.random.default_rng(5)
    grid = Grid((0.0, 0.0), (40, 20), 0.5)
    belief = DisturbanceBelief(grid, rng.normal(0, 3.0, (*grid.shape, 2)),
                               np.tile(0.1 * np.eye(2), (*grid.shape, 1, 1)), 0.01, 0.09)
    params = QuadrotorParams(0.5, 0.0025, 3.7, 3.0, 0.5, 0.06, 9.0, 0.5)  # 1 / kp inexact
    return [ClosedLoopPropagator(params, belief.sample, 0.05, bounds, b)
            for b in ("numpy", "numba")]


@pytest.mark.parametrize("bounds", [(0.0, 20.0, 0.0, 10.0), (2.3, 17.1, 1.6, 8.2)])
def test_settled_and_steady_reference_kernels_equal_the_numpy_fixed_point(bounds):
    """tree_kernels.settle / steady (the numba propagator) against the numpy iteration of
    mean_force, bit for bit, for points inside, on the edge of and beyond the bounds."""
    ref, fast = _settle_props(bounds)
    assert ref._compiled_mean is None and fast._compiled_mean is not None
    rng = np.random.default_rng(6)
    pts = rng.uniform(-2.0, 22.0, (300, 2))
    pts[:10] = [[bounds[0], bounds[2]], [bounds[1], bounds[3]], [0.5, 0.5], [19.5, 9.5],
                [10.0, 5.0], [bounds[1], 0.0], [-0.0, 3.0], [7.25, 4.75], [0.0, 0.0],
                [20.0, 10.0]]
    for shape in [(300, 2), (3, 100, 2), (0, 2)]:
        p = pts[: int(np.prod(shape[:-1]))].reshape(shape)
        for it in (1, 2, 3):
            np.testing.assert_array_equal(fast.settled(p, it), ref.settled(p, it))
            np.testing.assert_array_equal(fast.steady_reference(p, it),
                                          ref.steady_reference(p, it))
    np.testing.assert_array_equal(fast.settled(pts[3]), ref.settled(pts[3]))  # one point
    moved = fast.settled(pts) - pts
    assert (np.abs(moved) > 0.5).any()  # the offsets cross cells: the iteration matters
    # the belief's mean is read at every call (it changes as the belief learns)
    fast.disturbance.__self__.mean[...] *= -1.0
    np.testing.assert_array_equal(fast.settled(pts), ref.settled(pts))
    np.testing.assert_array_equal(fast.steady_reference(pts), ref.steady_reference(pts))


def test_append_writes_whole_paths_over_unwritten_trees():
    """append (the kernel and the numpy reference) writes an appended node's whole path,
    its rollout's S + 1 states then 0, so the trees' paths need not start zeroed (CLRRT
    allocates them unwritten): trees of garbage and zeroed ones end equal in the grown rows."""
    rng = np.random.default_rng(11)
    n_req, b, cap, s_max, dt = 3, 5, 12, 6, 0.05
    valid = rng.random((n_req, b)) < 0.6
    run = rng.random((n_req, b))
    par = rng.integers(0, 2, (n_req, b))
    start, vel = rng.normal(size=(n_req, b, 2)), rng.normal(size=(n_req, b, 2))
    n_steps = rng.integers(1, 4, (n_req, b))
    xs = rng.normal(size=(4, n_req * b, 6))  # S + 1 = 4 < s_max + 1 path states
    out = []
    for ops in (FAST, REF):
        for fill in (np.zeros, lambda shape: np.full(shape, np.nan)):
            trees = [np.zeros((n_req, cap, 2)), np.zeros((n_req, cap, 6)), np.zeros((n_req, cap)),
                     np.full((n_req, cap), -1, dtype=np.int64), np.zeros((n_req, cap)),
                     fill((n_req, cap, s_max + 1, 6)), np.zeros((n_req, cap), dtype=np.int64),
                     np.ones(n_req, dtype=np.int64)]
            ops.append(valid, run, par, start, vel, n_steps, xs, dt, trees)
            grown = np.arange(cap)[None, :] < trees[-1][:, None]
            grown[:, 0] = False
            out.append(trees[5][grown])
    assert len(out[0]) == valid.sum() and np.isfinite(out[0]).all()
    for got in out[1:]:
        np.testing.assert_array_equal(got, out[0])
    assert (out[0][:, 4:] == 0).all() and (out[0][:, :4] != 0).any()


def test_first_stops_keep_the_first_safe_candidate_of_each_request():
    rng = np.random.default_rng(9)
    for _ in range(20):
        n_req, k = 5, 4
        req = np.sort(rng.integers(0, n_req, 17)).astype(np.int64)
        node = rng.integers(1, 40, 17).astype(np.int64)
        ok = rng.random(17) < 0.4
        xs = rng.normal(0, 1, (k + 1, 17, 6))
        out = []
        for backend in (REF, FAST):
            best = np.full(n_req, -1, dtype=np.int64)
            best[4] = 7  # already chosen: kept
            stops = np.zeros((n_req, k, 6))
            backend.first_stops(req, node, ok, xs, best, stops)
            out.append((best, stops))
        _assert_same(out[1], out[0])
        assert out[0][0][4] == 7


class _Stepwise(type(FAST)):
    """The compiled steps one call each, composed by the numpy reference's loops: the
    oracle of the fused kernels ``tree_kernels.grow``, ``choose`` and ``brake``."""

    grow = type(REF).grow
    choose = type(REF).choose
    brake = type(REF).brake


def _planners_and_requests():
    """Compiled planners on the paper's belief and obstacles, with margins, and requests
    near the pillar and other vehicles: one boxed in (a fallback), one inside the margin
    (its own lower floor), one whose goal is next to a vehicle holding its place (braking
    carries some candidates too close)."""
    from windward import load_scenario
    from windward.planning.clrrt import CLRRT, PlanRequest
    from windward.planning.propagator import ClosedLoopPropagator
    from windward.quadrotor import QuadrotorParams, hover_state
    from windward.sim.build import build_belief

    s = load_scenario("paper")
    belief = build_belief(s)
    checker = ValidityChecker(Rect(y_min=0.0, y_max=20.0, z_min=0.0, z_max=10.0),
                              tuple(s.world.obstacles), 0.2, 0.6, 0.25, 0.7)
    prop = ClosedLoopPropagator(QuadrotorParams.from_config(s.vehicle), belief.sample, 0.05,
                                (0.0, 20.0, 0.0, 10.0), "numba")
    tau = 0.05 * np.arange(60)[:, None]
    cases = [((1.0, 5.0), (4.0, 5.5), np.array([4.0, 5.3]) + tau * [-1.0, 0.0]),  # head-on
             ((4.5, 1.5), (7.0, 1.2), np.array([4.6, 4.0]) + 0 * tau),  # past the pillar
             ((4.6, 1.0), (4.6, 3.0), np.array([4.0, 1.0]) + 0 * tau),  # boxed in
             ((4.7, 2.0), (2.5, 2.0), np.array([9.0, 9.0]) + 0 * tau),  # inside the margin
             ((10.0, 5.0), (12.0, 5.0), np.array([12.6, 5.0]) + 0 * tau)]  # stops short
    reqs = []
    for a, g, other in cases:
        a, g = np.array(a), np.array(g)
        root = hover_state(a)
        if len(reqs) == 2:
            root[3] = 1.0  # flying at the pillar
        guide = a + np.linspace(0, 1, 12)[:, None] * (g - a)
        reqs.append(PlanRequest(root, a, g, guide, other[None]))
    return [CLRRT(prop, checker, 1.0, expansions=170, batch_size=40, accel_mps2=a)
            for a in (None, 1.5)], reqs


def test_fused_grow_choose_and_brake_equal_the_stepwise_kernels_bit_for_bit():
    """Every expansion round, the choice and the fallback's brakes in one kernel call each
    give the trees, plans and generator state of the compiled steps one call at a time
    (rounds of 40 and a last of 10; a fallback among the plans)."""
    planners, reqs = _planners_and_requests()
    for planner in planners:
        out = []
        for ops in (FAST, _Stepwise()):
            planner.ops = ops
            rng = np.random.default_rng(11)
            out.append((planner.plan(reqs, rng), rng.random()))
        (fused, u_fused), (stepwise, u_step) = out
        assert u_fused == u_step  # the same draws, in the same order
        for a, b in zip(fused, stepwise, strict=True):
            _assert_same([a.tree_parent, a.tree_paths, a.tree_steps, a.chosen, a.predicted_t,
                          a.predicted_x, a.reference.times, a.reference.points],
                         [b.tree_parent, b.tree_paths, b.tree_steps, b.chosen, b.predicted_t,
                          b.predicted_x, b.reference.times, b.reference.points])
            assert (a.score, a.fallback, a.violation, a.expansions) == (
                b.score, b.fallback, b.violation, b.expansions)
        assert [p.fallback for p in fused] == [False, False, True, False, False]
        assert fused[0].expansions == 170 and len(fused[0].tree_parent) > 20


def test_a_wall_clock_budget_stops_after_the_round_that_exceeds_it():
    """The deadline is checked after each round (the reference loop): a budget of 0 s
    tries one round of ``batch_size`` samples per request."""
    planners, reqs = _planners_and_requests()
    planner = planners[0]
    planner.wall_clock_budget_s = 0.0
    plans = planner.plan(reqs, np.random.default_rng(3))
    assert [p.expansions for p in plans] == [40] * len(reqs)


def test_fused_brake_equals_the_stepwise_kernels_bit_for_bit():
    """``tree_kernels.brake`` against the compiled rollout, feasibility and tail kernels
    composed by ``NumpyBackend.brake``: random ends near moving other vehicles (held-end
    shortfalls > 0 where the brake itself keeps apart), floors <= 0 (the collision check)
    and the obstacles; the same rollout, flags, violations, shortfalls and draws."""
    from windward.planning.clrrt import _Limits

    planners, _ = _planners_and_requests()
    planner = planners[0]
    rng = np.random.default_rng(12)
    n_req, n = 4, 300
    others, n_others, sep = _others(rng, n_req, 3, 50)
    others += 10.0
    n_others[0] = 3
    clear_floor = rng.choice([0.25, 0.0, -0.05], n_req)
    limits = _Limits(clear_floor, others, n_others, sep, FAST.others_index(others, n_others))
    owner = rng.integers(0, n_req, n).astype(np.int64)
    x_end = np.zeros((n, 6))
    x_end[:, :2] = rng.uniform(5.0, 15.0, (n, 2))
    x_end[:, 3:5] = rng.normal(0.0, 1.0, (n, 2))
    ref_end = x_end[:, :2] + rng.normal(0.0, 0.3, (n, 2))
    clear_floor[1] = -0.05  # hovering 0.03 m inside the pillar's inflated edge
    owner[:20] = 1
    x_end[:20] = 0.0
    x_end[:20, 0], x_end[:20, 1] = 4.83, rng.uniform(0.5, 3.0, 20)
    ref_end[:20] = x_end[:20, :2]
    # leaving the pillar's inflated edge fast: in collision at the first step alone
    owner[20:40] = 1
    x_end[20:40] = 0.0
    x_end[20:40, 0] = rng.uniform(4.82, 4.845, 20)
    x_end[20:40, 1] = rng.uniform(0.5, 3.0, 20)
    x_end[20:40, 3] = rng.uniform(-0.9, -0.4, 20)
    ref_end[20:40] = x_end[20:40, :2] - [0.8, 0.0]
    t0 = rng.integers(0, 25, n).astype(np.int64)  # the others move on after the brake
    out = []
    for ops in (FAST, _Stepwise()):
        r = np.random.default_rng(13)
        out.append((*ops.brake(planner.propagator, planner.checker, x_end, ref_end, t0, owner,
                               limits, r, 20, 0.5, 1e3), r.random()))
    _assert_same(out[0], out[1])
    _, safe, violation, tail = out[1][:4]
    assert ((tail > 0) & (violation <= 0)).any() and safe.any() and (violation > 1e3).any()
    assert (~safe & (violation <= 0) & (tail <= 0)).any()  # in collision above its floor
    hit = planner.checker.collides(out[1][0][1:, :, :2])  # (S, B)
    first_only = hit[0] & ~hit[1:].any(axis=0)
    assert (first_only & ~safe & (violation <= 0) & (tail <= 0)).any()


@pytest.mark.parametrize("bad", ["empty", "one coordinate", "flat"])
@pytest.mark.parametrize("every", [True, False])
def test_a_guide_without_points_or_of_another_shape_raises(bad, every):
    """The compiled sampling reads the guide points unchecked (an empty guide crashed the
    process): the planner refuses them first, in both backends, for every request (one
    stacked array) or for one (a ragged list)."""
    from dataclasses import replace

    planners, reqs = _planners_and_requests()
    planner = planners[0]
    make = {"empty": lambda g: g[:0], "one coordinate": lambda g: g[:, :1],
            "flat": lambda g: g[:, 0]}[bad]
    reqs = [replace(r, guide=make(r.guide)) if every or i == 1 else r
            for i, r in enumerate(reqs)]
    for ops in (FAST, REF):
        planner.ops = ops
        with pytest.raises(ValueError, match="guide must have shape"):
            planner.plan(reqs, np.random.default_rng(0))


def test_the_fused_rounds_refuse_trees_too_small_for_them():
    """``tree_kernels.grow`` writes into the padded trees unchecked: trees without room for
    every expansion, paths shorter than the longest edge, or rounds of no samples (no
    end) raise before a round; trees of just the size the rounds need grow."""
    planners, reqs = _planners_and_requests()
    planner = planners[0]
    limits = planner._limits(reqs)
    n, steps = len(reqs), planner.max_edge_steps
    guides = np.stack([r.guide for r in reqs])
    goals = np.stack([r.goal for r in reqs])

    def trees(cap, width):
        out = (np.zeros((n, cap, 2)), np.zeros((n, cap, 6)), np.zeros((n, cap)),
               np.full((n, cap), -1, dtype=np.int64), np.zeros((n, cap)),
               np.zeros((n, cap, width, 6)), np.zeros((n, cap), dtype=np.int64),
               np.ones(n, dtype=np.int64))
        out[0][:, 0] = [r.root_ref for r in reqs]
        out[1][:, 0] = [r.root_state for r in reqs]
        return out

    def grow(cap, width, batch):
        return FAST.grow(planner.propagator, planner.checker, trees(cap, width), guides,
                         goals, limits, np.random.default_rng(0), 60, batch, 0.5, 0.1,
                         *planner._steering, 0.5)

    for cap, width, batch in ((60, steps + 1, 40), (61, steps, 40), (61, steps + 1, 0)):
        with pytest.raises(ValueError, match="grow: "):
            grow(cap, width, batch)
    assert grow(61, steps + 1, 40) == 60


def test_compiled_sampling_refuses_guides_of_no_points():
    rngs = tree_kernels.rng_handle(np.random.default_rng(0))
    for guides in (np.zeros((2, 0, 2)), np.zeros((2, 3, 1))):
        with pytest.raises(ValueError, match="draw_samples: "):
            tree_kernels.draw_samples(guides, rngs, 4, 0.5, 0.1, np.zeros((2, 2)))


def test_rollout_checked_equals_the_rollout_and_feasibility_it_fuses():
    """``rollout_checked`` (a branch simulated up to its first violation of its own limits)
    against ``rollout_soa`` then ``branch_feasibility``: among obstacles and near moving
    others, with saturating thrust, saturation runs carried in, floors above and below
    zero and branches of no steps, the same verdicts, end runs and feasible branches'
    states, bit for bit, and the same draws (the generator's state after them)."""
    from windward.planning.rollout_kernel import rollout_checked, rollout_soa
    from windward.quadrotor import QuadrotorParams

    rng = np.random.default_rng(31)
    _, bounds, obstacles, cells, counts, cell = _random_obstacles(rng, 12)
    params = QuadrotorParams(0.5, 0.0025, 4.0, 3.0, 0.5, 0.06, 7.0, 0.5).as_array()
    a = rng.normal(0, 0.7, (20, 10, 2, 2))
    cov = np.ascontiguousarray(a @ np.swapaxes(a, -1, -2) + 0.05 * np.eye(2))
    mean = rng.normal(0, 1.0, (20, 10, 2))
    lo, hi, origin = np.array([0.0, 0.0]), np.array([20.0, 10.0]), np.zeros(2)
    n_req, per = 4, 250
    n = n_req * per
    x0 = np.zeros((n, 6))
    x0[:, :2] = rng.uniform([1.0, 1.0], [19.0, 9.0], (n, 2))
    x0[:, 3:5] = rng.normal(0, 1.0, (n, 2))
    x0[:, 2] = rng.normal(0, 0.2, n)
    start = np.ascontiguousarray(x0[:, :2] + rng.normal(0, 0.5, (n, 2)))
    vel = rng.normal(0, 2.0, (n, 2))
    n_steps = rng.integers(1, 21, n).astype(np.int64)
    n_steps[:7] = 0
    run0 = rng.choice([0.0, 0.1, 0.3, 0.6], n)
    floor = rng.choice([0.25, 0.0, -0.1], n)
    owner = np.repeat(np.arange(n_req, dtype=np.int64), per)
    t0 = rng.integers(0, 40, n).astype(np.int64)
    others, n_others, sep = _others(rng, n_req, 6, 50)
    others = np.ascontiguousarray(others + [10.0, 5.0])
    boxes = kernels.others_boxes(others, n_others, kernels.BOX_STEPS)
    out = []
    for fused in (True, False):
        r = np.random.default_rng(32)
        handle = tree_kernels.rng_handle(r)
        args = (params, x0, start, vel, n_steps)
        tail = (0.05, lo, hi, handle, mean, cov, origin, 1.0, True)
        check = (bounds, obstacles, 0.2, 0.6, 0.5, floor, t0, owner, others, n_others, sep)
        index = (boxes, cells, counts, cell)
        if fused:
            xs, valid, run = rollout_checked(*args, run0, *tail, *check, *index)
        else:
            xs, sat = rollout_soa(*args, *tail)
            valid, run, _ = kernels.branch_feasibility(xs, sat, n_steps, run0, 0.05,
                                                       *check[:-3], others, n_others, sep,
                                                       0.0, *index)
        out.append((xs[:, valid], valid, run[valid], r.random()))
    _assert_same(out[0], out[1])
    valid = out[1][1]
    assert 0.1 < valid.mean() < 0.9 and valid[:7].any() and not valid[:7].all()
    # every kind of violation stops some branch: collision or clearance, pitch, saturation
    xs, sat = rollout_soa(params, x0, start, vel, n_steps, 0.05, lo, hi,
                          tree_kernels.rng_handle(np.random.default_rng(32)), mean, cov,
                          origin, 1.0, True)
    steps = np.arange(1, xs.shape[0])[:, None] <= n_steps[None, :]
    pitch = (np.abs(xs[1:, :, 2]) > 0.6) & steps
    assert (pitch.any(axis=0) & ~valid).any() and (sat & steps).any()
    assert (run0[~valid] > 0.5).any() and (n_others > 0).all()
