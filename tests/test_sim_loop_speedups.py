"""The mission loop's bookkeeping outside the planners, against the code each speed-up replaced.

Oracles: the numpy expressions the compiled / hoisted versions replaced (issue 14, part 4),
copied here verbatim and compared bit for bit: the nearest point of a global trajectory
(``argmin(norm(position(window) - p))``), a replan's requests (the root reference by
``PiecewiseLinearReference.position``, the guide by ``np.linspace``), the reference cache
and the others' predicted positions (the plans' numpy methods, ``np.interp``), the
broad phase of a replan's conflicts (numpy's min / max boxes, one box against the rest).
"""

import copy
from dataclasses import fields, replace

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from windward import load_scenario
from windward.geometry import occupancy_grid, world_grid
from windward.planning.clrrt import LocalPlan, PiecewiseLinearReference
from windward.planning.trajectory import Trajectory
from windward.sim import kernels
from windward.sim.build import build_belief, build_fleet
from windward.sim.fleet import (
    _GUIDE_POINTS,
    _PROGRESS_STEP_S,
    _boxes_far_apart,
    _far_apart_pairs,
    future_positions,
)
from windward.sim.seeds import mission_rngs
from windward.world import field_from_config

FAST = ["planning.clrrt.expansions=60", "planning.clrrt.batch_size=30"]


def _nearest_oracle(traj, times, p):
    """The numpy code ``Fleet._progress`` ran before ``Trajectory.nearest_index``."""
    return int(np.argmin(np.linalg.norm(traj.position(times) - p, axis=-1)))


@pytest.mark.parametrize("seed", range(6))
def test_nearest_index_is_numpys_argmin_of_the_norm(seed):
    rng = np.random.default_rng(seed)
    w = np.cumsum(rng.normal(0, 2.0, (int(rng.integers(2, 9)), 2)), axis=0)
    traj = Trajectory.through_waypoints(w, 1.0, 1.0)
    d = traj.duration
    for _ in range(40):
        a = rng.uniform(-1.0, d + 1.0)  # times outside [0, duration] are clipped
        times = np.arange(a, a + rng.uniform(0.0, 3.0) + 1e-9, _PROGRESS_STEP_S)
        p = traj.position(rng.uniform(0, d)) + rng.normal(0, 0.5, 2)
        assert traj.nearest_index(times, p) == _nearest_oracle(traj, times, p)
    # ties (times repeated, or all beyond the end) keep the first; NaN wins as in argmin
    times = np.array([d + 1.0, d + 2.0, d + 3.0])
    assert traj.nearest_index(times, [0.0, 0.0]) == _nearest_oracle(traj, times, [0, 0]) == 0
    times = np.array([0.5, 0.2, 0.2, np.nan, 0.1])
    assert traj.nearest_index(times, w[0]) == _nearest_oracle(traj, times, w[0]) == 3
    assert traj.nearest_index([0.3], [np.inf, 0.0]) == 0
    still = Trajectory.stationary([1.0, 2.0])
    assert still.nearest_index([0.0, 1.0, 2.0], [5.0, 5.0]) == 0


@pytest.mark.parametrize("seed", range(4))
def test_track_is_nearest_time_then_position(seed):
    # oracle: the two calls Fleet._progress made before Trajectory.track fused them
    rng = np.random.default_rng(seed)
    w = np.cumsum(rng.normal(0, 2.0, (int(rng.integers(2, 9)), 2)), axis=0)
    ahead = np.linspace(0.0, 3.0, _GUIDE_POINTS)
    for traj in (Trajectory.through_waypoints(w, 1.0, 1.0), Trajectory.stationary(w[0])):
        d = traj.duration
        for _ in range(30):
            start = rng.uniform(-1.0, d + 1.0)
            stop = start + rng.choice([-0.5, 0.0, rng.uniform(0.0, 6.0)])  # empty ranges too
            p = w[0] + rng.normal(0, 3.0, 2)
            t = traj.nearest_time(start, stop, _PROGRESS_STEP_S, p)
            want_t = float(min(start, d)) if t is None else t
            got_t, got = traj.track(start, stop, _PROGRESS_STEP_S, p, ahead)
            assert got_t == want_t
            assert_array_equal(got, traj.position(want_t + ahead), strict=True)
    with pytest.raises(ValueError):
        traj.track(0.0, np.inf, 0.05, [0.0, 0.0], ahead)


def _old_request(fleet, fs, i):
    """The request loop of ``Fleet._replan`` before ``Fleet._request``."""
    traj = fs.global_trajectories[i]
    horizon = fleet.horizon_s
    window = np.arange(fs.progress_s[i], min(fs.progress_s[i] + 2 * horizon, traj.duration)
                       + 1e-9, _PROGRESS_STEP_S)
    if len(window) == 0:
        progress = float(min(fs.progress_s[i], traj.duration))
    else:
        d = np.linalg.norm(traj.position(window) - fs.x[i, :2], axis=-1)
        progress = float(window[int(np.argmin(d))])
    guide = traj.position(progress + np.linspace(0.0, horizon, _GUIDE_POINTS))
    root_ref = (fs.plans[i].reference.position(fs.t - fs.plan_t0[i])
                if fs.plans[i] is not None else fs.x[i, :2].copy())
    return progress, root_ref, guide


def _flown(n_steps, scenario="paper"):
    s = load_scenario(scenario, FAST)
    g = world_grid(s.world)
    fleet = build_fleet(s, field_from_config(s.field), g,
                        ~occupancy_grid(g, s.world.obstacles, s.vehicle.radius_m))
    belief = build_belief(s)
    rt, rp = (mission_rngs(0)[k] for k in ("truth", "plan"))
    fs = fleet.init_state(np.asarray(s.team.starts))
    for i in range(fs.n):
        fleet.set_goal(fs, i, s.targets[(i + 3) % len(s.targets)].position, belief)
    fleet.advance(fs, belief, rt, rp, n_steps)
    return fleet, fs


@pytest.mark.parametrize("n_steps", [0, 37, 180])
def test_requests_equal_the_loop_they_replaced(n_steps):
    fleet, fs = _flown(n_steps)
    # mid-interval (37 steps: t is not a replan instant) the root reference is interpolated
    assert (n_steps == 0) == all(p is None for p in fs.plans)
    others = np.zeros((fs.n - 1, 3, 2))
    for i in range(fs.n):
        before = copy.deepcopy(fs)
        progress, root_ref, guide = _old_request(fleet, before, i)
        r = fleet._request(fs, i, others)
        assert fs.progress_s[i] == progress
        assert_array_equal(r.root_ref, root_ref, strict=True)
        assert_array_equal(r.guide, guide, strict=True)
        assert_array_equal(r.goal, guide[-1], strict=True)
        assert_array_equal(r.root_state, fs.x[i], strict=True)
        assert r.others is others


def _numpy_references(fs, times):
    """The reference cache by the plans' own numpy methods (``Fleet._references``' path for
    plans the kernels do not read): ``PiecewiseLinearReference.reference`` (np.interp, the
    slope of the piece) and ``LocalPlan.predicted_position`` (np.interp)."""
    ref = np.zeros((len(times), fs.n, 3, 2))
    pred = np.empty((len(times), fs.n, 2))
    for i, plan in enumerate(fs.plans):
        if plan is None:
            ref[:, i, 0, :] = fs.hold[i]
            pred[:, i] = fs.hold[i]
        else:
            rel = times - fs.plan_t0[i]
            ref[:, i] = plan.reference.reference(rel)
            pred[:, i] = plan.predicted_position(rel)
    return ref, pred


class _OtherPlan(LocalPlan):
    """A plan type the kernels do not read (the numpy path)."""


@pytest.mark.parametrize("scenario, mix", [("paper", "clrrt"), ("paper", "mixed"),
                                           ("crossing", "clrrt")])
def test_reference_cache_and_predictions_equal_the_numpy_plan_methods(scenario, mix):
    # increasing, shuffled and NaN times, on the knots and between them
    fleet, fs = _flown(130, scenario)
    if mix == "mixed":
        fs.plans[1] = None
        fs.hold[1] = [0.3, 0.7]
        p = fs.plans[2]
        fs.plans[2] = _OtherPlan(**{f.name: getattr(p, f.name) for f in fields(p)})
    fs.plan_t0[:] = fs.t - np.linspace(0.11, 0.3, fs.n)  # each committed at its own time
    end = max(p.predicted_t[-1] for p in fs.plans if p is not None) + 0.5
    grid = fs.t + np.linspace(-0.02, end, 500)  # before, inside and beyond the plans
    knots = np.concatenate([fs.plan_t0[i] + p.predicted_t for i, p in enumerate(fs.plans)
                            if p is not None])  # exactly on the knots too
    rng = np.random.default_rng(1)
    for times in (grid, rng.permutation(np.concatenate([grid, knots, [np.nan]]))):
        for got, want in zip(fleet._references(fs, times), _numpy_references(fs, times),
                             strict=True):
            assert_array_equal(got, want, strict=True)
    rdt = fleet.rollout_dt
    for t0 in (fs.plan_t0, fs.t - 0.2):
        got = future_positions(fs.plans, t0, fs.hold, fs.t, rdt)
        t0 = np.broadcast_to(t0, (fs.n,))
        for i, p in enumerate(fs.plans):
            want = fs.hold[i] if p is None else p.predicted_position(
                fs.t - t0[i] + rdt * np.arange(got.shape[1]))
            assert_array_equal(got[i], np.broadcast_to(want, got[i].shape))



def _long_plan(plan, k_knots, m_states):
    """``plan`` stretched to ``k_knots`` knots and ``m_states`` predicted states (more than a
    packed row holds at first: the rows widen)."""
    r = plan.reference
    times = np.linspace(0.0, 4.0, k_knots)
    points = r.points[0] + np.column_stack([np.sin(times), times / 3.0])
    pt = np.linspace(0.0, 5.0, m_states)
    px = np.zeros((m_states, 6))
    px[:, :2] = plan.predicted_x[0, :2] + np.column_stack([np.cos(pt), pt / 5.0])
    return replace(plan, reference=PiecewiseLinearReference(times, points), predicted_t=pt,
                   predicted_x=px)


def test_packed_plans_follow_every_change_of_the_plans():
    # oracle: the plans' numpy methods (np.interp) after each change of fs.plans, with the
    # fleet's packed rows synced, never rebuilt: a plan swapped for another vehicle's, a
    # longer one (the rows widen), one gone, one of a type the kernels do not read
    fleet, fs = _flown(130)
    times = fs.t + np.linspace(-0.02, 3.0, 200)
    rdt = fleet.rollout_dt
    changes = [lambda p: p[::-1], lambda p: [_long_plan(p[0], 40, 700), *p[1:]],
               lambda p: [None, *p[1:]],
               lambda p: [p[0], _OtherPlan(**{f.name: getattr(p[1], f.name)
                                              for f in fields(p[1])}), *p[2:]]]
    for change in changes:
        fleet._references(fs, times)  # packs the plans as they are
        fs.plans = list(change(fs.plans))
        for got, want in zip(fleet._references(fs, times), _numpy_references(fs, times),
                             strict=True):
            assert_array_equal(got, want, strict=True)
        got = future_positions(fs.plans, fs.plan_t0, fs.hold, fs.t, rdt, fs.packed_plans)
        for i, p in enumerate(fs.plans):
            want = fs.hold[i] if p is None else p.predicted_position(
                fs.t - fs.plan_t0[i] + rdt * np.arange(got.shape[1]))
            assert_array_equal(got[i], np.broadcast_to(want, got[i].shape))
        v = fs.packed_plans.vehicles
        roots = kernels.plans_reference_points(fs.t - fs.plan_t0[v], v,
                                               fs.packed_plans.knot_t, fs.packed_plans.knot_p,
                                               fs.packed_plans.knot_len)
        for a, i in enumerate(v):
            assert_array_equal(roots[a], fs.plans[i].reference.position(fs.t - fs.plan_t0[i]))
    assert fs.packed_plans.pred_t.shape[1] >= 700  # widened


def test_the_many_plan_kernels_refuse_a_vehicle_without_a_row():
    rows, lens = np.zeros((2, 3)), np.array([3, 1])
    points = np.zeros((2, 3, 2))
    for vehicles, lengths in (([2], lens), ([-1], lens), ([0], np.array([4, 1]))):
        with pytest.raises(ValueError):
            kernels.plans_reference_points(np.zeros(1), np.array(vehicles), rows, points,
                                           lengths)
    with pytest.raises(ValueError):  # one time per vehicle
        kernels.plans_reference_points(np.zeros(2), np.array([0]), rows, points, lens)


@pytest.mark.filterwarnings("ignore:divide by zero:RuntimeWarning",
                            "ignore:invalid value:RuntimeWarning")  # repeated knots
def test_reference_point_is_numpys_interp_of_the_reference():
    # oracle: PiecewiseLinearReference.reference at that instant (np.interp per coordinate;
    # position's one-instant path is reference_point itself)
    rng = np.random.default_rng(6)
    for _ in range(60):
        k = int(rng.integers(1, 7))
        times = np.cumsum(rng.uniform(0.0, 1.0, k))
        times[0] = 0.0
        if k > 2 and rng.random() < 0.3:
            times[2] = times[1]  # a repeated knot
        r = PiecewiseLinearReference(times, rng.normal(0, 3, (k, 2)))
        for t in [*rng.uniform(-0.5, times[-1] + 0.5, 10), *times, np.nan, np.inf, -0.0]:
            assert_array_equal(kernels.reference_point(float(t), r.times, r.points),
                               r.reference(np.array([t]))[0, 0], strict=True)


@pytest.mark.parametrize("times, points", [(np.empty(0), np.empty((0, 2))),
                                           (np.zeros(2), np.zeros((1, 2))),
                                           (np.zeros(1), np.zeros((1, 1)))])
def test_the_reference_kernels_refuse_empty_or_mismatched_knots(times, points):
    """What np.interp refuses raises ValueError in the kernels reading knots unchecked
    (no out-of-bounds read)."""
    with pytest.raises(ValueError):
        kernels.reference_point(0.5, times, points)
    with pytest.raises(ValueError):
        kernels.interp(0.5, times, points, 1)
    ref, pred = np.zeros((3, 2, 3, 2)), np.zeros((3, 2, 2))
    with pytest.raises(ValueError):
        kernels.plan_rows(np.zeros(3), 0.0, times, points, np.zeros(2), np.zeros((2, 6)), 1,
                          ref, pred)
    with pytest.raises(ValueError):
        kernels.plan_rows(np.zeros(3), 0.0, np.zeros(2), np.zeros((2, 2)), times, points, 1,
                          ref, pred)
    with pytest.raises(ValueError):
        kernels.predicted_rows(0.0, np.zeros(3), times, points, 1, pred.transpose(1, 0, 2))


def test_the_row_kernels_refuse_rows_too_small():
    knots, values = np.zeros(2), np.zeros((2, 6))
    with pytest.raises(ValueError):  # vehicle 2 of 2
        kernels.plan_rows(np.zeros(3), 0.0, knots, values, knots, values, 2,
                          np.zeros((3, 2, 3, 2)), np.zeros((3, 2, 2)))
    with pytest.raises(ValueError):  # 3 times, 2 rows
        kernels.plan_rows(np.zeros(3), 0.0, knots, values, knots, values, 1,
                          np.zeros((2, 2, 3, 2)), np.zeros((2, 2, 2)))
    with pytest.raises(ValueError):
        kernels.predicted_rows(0.0, np.zeros(3), knots, values, 1, np.zeros((2, 2, 2)))
    out = np.zeros((2, 3, 2))
    kernels.predicted_rows(0.0, np.zeros(3), knots, values, 1, out)  # the right size runs


def test_plan_boxes_and_all_pairs_far_apart_equal_the_per_plan_numpy_code():
    # oracles: the (4,) box by numpy's min / max over the predicted positions, and the
    # broad phase one box against the earlier ones (_boxes_far_apart, row by row)
    rng = np.random.default_rng(5)
    for trial in range(30):
        p = int(rng.integers(1, 12))
        paths = [np.cumsum(rng.normal(0, 0.3, (int(rng.integers(1, 40)), 6)), axis=0)
                 + rng.uniform(0, 8, 6) for _ in range(p)]
        if trial == 0:
            paths[0][3, 1] = np.nan
        boxes = np.empty((p, 4))
        for a, x in enumerate(paths):
            kernels.plan_box(x, boxes, a)
            want = np.concatenate([x[:, :2].min(axis=0), x[:, :2].max(axis=0)])
            assert_array_equal(boxes[a], want, strict=True)
        sep = rng.uniform(0.1, 2.0)
        far = _far_apart_pairs(boxes, sep)
        for a in range(p):
            assert_array_equal(far[a], _boxes_far_apart(boxes[a], boxes, sep), strict=True)


def test_the_box_of_a_plan_without_predictions_is_an_error_not_garbage():
    with pytest.raises(ValueError, match="no predicted positions"):
        kernels.plan_box(np.empty((0, 6)), np.empty((1, 4)), 0)


def _line_plan(a, b):
    """A LocalPlan flying straight from ``a`` to ``b`` (m) in 2 s (for a scripted planner)."""
    t = np.linspace(0.0, 2.0, 21)
    x = np.zeros((len(t), 6))
    x[:, :2] = np.asarray(a) + (t / 2.0)[:, None] * (np.subtract(b, a))
    return LocalPlan(PiecewiseLinearReference(np.array([0.0]), x[-1:, :2].copy()), t, x, False,
                     0.0, np.array([-1]), x[None, :1, :2], np.array([0]), np.array([0]), 1)


class _Scripted:
    """A planner returning scripted plans: the batch, then one plan per retry."""

    def __init__(self, batch, retries):
        self.batch, self.retries, self.calls = batch, list(retries), 0

    def use_disturbance(self, sampler):
        pass

    def plan(self, requests, rng):
        self.calls += 1
        return self.batch if self.calls == 1 else [self.retries.pop(0)]


def test_a_retried_plan_is_checked_by_the_later_vehicles_against_its_new_box():
    # vehicle 1 conflicts with 0 and is replanned onto vehicle 2's way: 2 must see the new
    # plan (its box recomputed) and be replanned too
    fleet, fs = _flown(0)
    scripted = _Scripted(
        [_line_plan([1, 4], [1, 1]), _line_plan([1, -2], [1, 1]), _line_plan([5, 8], [5, 5])],
        [_line_plan([5, 2], [5, 5]), _line_plan([9, 8], [9, 9])])
    fleet = copy.copy(fleet)
    fleet.planner = scripted
    fleet._replan(fs, build_belief(load_scenario("paper")), np.random.default_rng(0), False)
    assert scripted.calls == 3 and not scripted.retries
    assert_array_equal(fs.plans[2].predicted_x[-1, :2], [9, 9])
