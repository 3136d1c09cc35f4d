"""CL-RRT's limits as properties of its plans, checked by implementations in this file.

The planner claims (``clrrt.py`` steps 3-5, ``planning.clrrt`` of the scenario) that
a returned plan's predicted trajectory

* is the closed loop of eq. (1) with thrust clipped to [0, F_max] and |M| <= M_max
  (every step, braking tail and fallbacks included): re-simulated here one step at a
  time by an RK4 of this file, with the disturbance the belief's mean (a belief of
  covariance ~0 makes the sampler's draw its mean);
* on the reference part of a non-fallback plan, stays within the pitch limit and holds
  thrust at a limit (recomputed here from state and reference) for no longer than
  ``max_saturation_s`` in a row;
* keeps clearance >= min(clearance_m, root clearance - ESCAPE_EPS_M) at every step, stays
  out of collision, and keeps >= min(separation_m, root distance - ESCAPE_EPS_M) from
  every other vehicle's prediction at the same instant, its own last state held after
  its end (the safe stop); so does every edge of the tree;
* a fallback reports a violation no smaller than its real shortfall below those floors.

None of the planner's own checkers is used: clearance, collision, controller,
integrator, reference and belief lookup are written again below.
"""

from __future__ import annotations

from functools import cache

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from windward import load_scenario
from windward.planning.clrrt import (
    CLRRT,
    ESCAPE_EPS_M,
    ClosedLoopPropagator,
    PlanRequest,
    ValidityChecker,
)
from windward.quadrotor import QuadrotorParams
from windward.scenario import GRAVITY_MPS2
from windward.sim.build import build_belief

#: crossing's prior (a 2 N jet at (10, 5) on a 0.3 N draught), certain: draws = the mean.
EXACT = ["belief.prior_std_N=1e-9"]
#: the bundled prior std (0.5 N): random draws, the dynamics are not re-simulated.
NOISY: list[str] = []
EXPANSIONS = 120


@cache
def _setup(overrides: tuple[str, ...] = tuple(EXACT), backend: str = "numba"):
    """(scenario, belief, planner) built from crossing's ``planning`` config as the Fleet
    builds it (fewer expansions, for speed)."""
    s = load_scenario("crossing", list(overrides))
    belief = build_belief(s)
    v, c = s.vehicle, s.planning.clrrt
    checker = ValidityChecker(s.world.bounds, tuple(s.world.obstacles), v.radius_m,
                              v.max_pitch_rad, c.clearance_m, c.separation_m)
    prop = ClosedLoopPropagator(QuadrotorParams.from_config(v), belief.sample, c.rollout_dt_s,
                                belief.grid.extent, backend)
    planner = CLRRT(prop, checker, s.planning.nominal_speed_mps, expansions=EXPANSIONS,
                    batch_size=40, sample_std_m=c.sample_std_m, segment_s=c.segment_s,
                    max_saturation_s=c.max_saturation_s,
                    fallback_horizon_s=max(s.mission.replan_period_s, c.rollout_dt_s),
                    accel_mps2=s.planning.max_accel_mps2)
    return s, belief, planner


# --------------------------------------------------------------------------- the oracles


def _clearance(s, points) -> np.ndarray:
    """Signed gap (...,) m between the body (radius r) and the nearest obstacle or wall.

    Outside a rectangle: the distance to its nearest point (the point clipped into it);
    inside: minus the distance to its nearest edge. Walls: distance to the bounds' sides.
    """
    p = np.asarray(points, dtype=float)
    b = s.world.bounds
    out = np.min(np.stack([p[..., 0] - b.y_min, b.y_max - p[..., 0],
                           p[..., 1] - b.z_min, b.z_max - p[..., 1]]), axis=0)
    for o in s.world.obstacles:
        lo, hi = np.array([o.y_min, o.z_min]), np.array([o.y_max, o.z_max])
        outside = np.linalg.norm(p - np.clip(p, lo, hi), axis=-1)
        depth = np.min(np.concatenate([p - lo, hi - p], axis=-1), axis=-1)
        out = np.minimum(out, np.where(depth > 0, -depth, outside))
    return out - s.vehicle.radius_m


def _collides(s, points) -> np.ndarray:
    """Bool (...,): centre outside the bounds or within the radius of a rectangle."""
    p = np.asarray(points, dtype=float)
    b = s.world.bounds
    out = (p[..., 0] < b.y_min) | (p[..., 0] > b.y_max) | (p[..., 1] < b.z_min) | (
        p[..., 1] > b.z_max)
    for o in s.world.obstacles:
        lo, hi = np.array([o.y_min, o.z_min]), np.array([o.y_max, o.z_max])
        out |= np.linalg.norm(p - np.clip(p, lo, hi), axis=-1) <= s.vehicle.radius_m
    return out


def _raw_controls(v, x, pd, vd):
    """Unclipped eq. (1) (DESIGN.md, z up, a_d = 0, dth_d = 0): thrust F and moment M."""
    f = (-v.kp * (x[..., 0:2] - pd) - v.kv * (x[..., 3:5] - vd)
         + np.array([0.0, v.mass_kg * GRAVITY_MPS2]))
    th = x[..., 2]
    thrust = -np.sin(th) * f[..., 0] + np.cos(th) * f[..., 1]
    theta_d = np.arctan2(-f[..., 0], f[..., 1])
    moment = -v.kR * (th - theta_d) - v.kOmega * x[..., 5]
    return thrust, moment


def _xdot(v, x, pd, vd, d):
    """Eq. (1) with its actuator limits: m p'' = F (-sin, cos) - m g e2 + D, J th'' = M."""
    thrust, moment = _raw_controls(v, x, pd, vd)
    thrust = np.minimum(np.maximum(thrust, 0.0), v.max_thrust_N)
    moment = np.minimum(np.maximum(moment, -v.max_moment_Nm), v.max_moment_Nm)
    th = x[..., 2]
    acc = (thrust[..., None] * np.stack([-np.sin(th), np.cos(th)], axis=-1) + d) / v.mass_kg
    acc[..., 1] -= GRAVITY_MPS2
    return np.concatenate([x[..., 3:6], acc, (moment / v.inertia_kgm2)[..., None]], axis=-1)


def _reference(plan, n_states: int, dt: float):
    """Reference (p_d, v_d) at the start, middle and end of each of the ``n_states - 1``
    steps: the straight segments between the plan's knots (v_d = the segment's slope over
    its whole closed interval), then its last point held (v_d = 0).

    Returns pd (K, 3, 2), vd (K, 3, 2) and the number of steps on the segments.
    """
    kt, kp = plan.reference.times, plan.reference.points
    pd, vd = [], []
    for j in range(len(kt) - 1):
        n = int(round((kt[j + 1] - kt[j]) / dt))
        vel = (kp[j + 1] - kp[j]) / (n * dt)
        tau = dt * (np.arange(n)[:, None] + np.array([0.0, 0.5, 1.0])[None, :])
        pd.append(kp[j] + tau[..., None] * vel)
        vd.append(np.broadcast_to(vel, (n, 3, 2)))
    n_ref = sum(len(p) for p in pd)
    rest = n_states - 1 - n_ref
    pd.append(np.broadcast_to(kp[-1], (rest, 3, 2)))
    vd.append(np.zeros((rest, 3, 2)))
    return np.concatenate(pd), np.concatenate(vd), n_ref


def _mean_force(belief, points) -> np.ndarray:
    """The belief's mean (..., 2) N in the cells of the points clipped into its grid."""
    g = belief.grid
    y0, y1, z0, z1 = g.extent
    q = np.clip(points, [y0, z0], [y1, z1])
    idx = np.floor((q - np.asarray(g.origin)) / g.cell_size).astype(int)
    idx = np.minimum(idx, np.array(g.shape) - 1)
    return belief.mean[idx[..., 0], idx[..., 1]]


def _one_step_error(s, belief, plan, dt) -> float:
    """Largest |x_{k+1} - RK4(x_k)| over the prediction (D: the mean at x_k, held)."""
    x = plan.predicted_x
    pd, vd, _ = _reference(plan, len(x), dt)
    v = s.vehicle
    x0 = x[:-1]
    d = _mean_force(belief, x0[:, :2])
    k1 = _xdot(v, x0, pd[:, 0], vd[:, 0], d)
    k2 = _xdot(v, x0 + 0.5 * dt * k1, pd[:, 1], vd[:, 1], d)
    k3 = _xdot(v, x0 + 0.5 * dt * k2, pd[:, 1], vd[:, 1], d)
    k4 = _xdot(v, x0 + dt * k3, pd[:, 2], vd[:, 2], d)
    want = x0 + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return float(np.abs(x[1:] - want).max())


def _longest_run(flags) -> int:
    """Length of the longest run of True in a 1-D bool sequence."""
    best = run = 0
    for f in flags:
        run = run + 1 if f else 0
        best = max(best, run)
    return best


def _floors(s, req):
    """Clearance floor and separation floors (Q,) the planner promises for ``req``."""
    c = s.planning.clrrt
    root = np.asarray(req.root_state[:2], dtype=float)
    clear = min(c.clearance_m, float(_clearance(s, root)) - ESCAPE_EPS_M)
    others = np.zeros((0, 1, 2)) if req.others is None else np.asarray(req.others)
    sep = np.minimum(c.separation_m, np.linalg.norm(others[:, 0] - root, axis=1) - ESCAPE_EPS_M)
    return clear, others, sep


def _shortfall(s, req, pos, t0_steps) -> float:
    """Largest shortfall (m, >= 0) below the floors of positions ``pos`` (K, 2) at rollout
    steps ``t0_steps`` (K,), the last one held to the end of the others' predictions."""
    clear, others, sep = _floors(s, req)
    worst = max(0.0, float(np.max(clear - _clearance(s, pos))))
    if len(others):
        t_len = others.shape[1]
        last = int(t0_steps[-1])
        steps = np.r_[t0_steps, np.arange(last + 1, max(last + 1, t_len))]
        held = np.vstack([pos, np.repeat(pos[-1:], len(steps) - len(pos), axis=0)])
        o = others[:, np.minimum(steps, t_len - 1)]  # (Q, K', 2)
        dist = np.linalg.norm(held[None] - o, axis=-1)
        worst = max(worst, float(np.max(sep[:, None] - dist)))
    return worst


def check_plan(s, belief, planner, req, plan, exact: bool) -> dict:
    """Assert every limit the planner claims for ``plan``; returns what was exercised."""
    dt = planner.propagator.dt
    v, c = s.vehicle, s.planning.clrrt
    x = plan.predicted_x
    assert x.shape[1] == 6 and np.all(np.isfinite(x))
    np.testing.assert_array_equal(x[0], req.root_state)
    np.testing.assert_allclose(plan.predicted_t, dt * np.arange(len(x)), atol=1e-9)
    pd, vd, n_ref = _reference(plan, len(x), dt)
    # the safe stop is in the prediction (a hovering fallback: one held step before it)
    hover = plan.fallback and len(plan.reference.times) == 1
    assert len(x) - 1 - n_ref == planner.brake_steps + hover
    # actuator limits: the prediction is eq. (1) with clipped thrust and moment
    if exact:
        assert _one_step_error(s, belief, plan, dt) < 1e-7
    thrust, moment = _raw_controls(v, x[:-1], pd[:, 0], vd[:, 0])
    sat = (thrust < 0) | (thrust > v.max_thrust_N)
    steps = np.arange(1, len(x))
    if plan.fallback:
        # step 5: an emergency manoeuvre, ranked by violation, which it must not understate
        assert _shortfall(s, req, x[1:, :2], steps) <= plan.violation + 1e-9
    else:
        assert plan.violation == 0.0
        assert np.all(np.abs(x[1 : n_ref + 1, 2]) <= v.max_pitch_rad)
        assert _longest_run(sat[:n_ref]) * dt <= c.max_saturation_s + 1e-9
        assert not _collides(s, x[1:, :2]).any()
        assert _shortfall(s, req, x[1:, :2], steps) <= 1e-9
    # every edge of the tree keeps the floors and stays out of collision
    parent, paths, n_edge = plan.tree_parent, plan.tree_paths, plan.tree_steps
    node_step = np.zeros(len(parent), dtype=int)
    clear, others, sep = _floors(s, req)
    tree_clearance = np.inf
    for n in range(1, len(parent)):
        node_step[n] = node_step[parent[n]] + n_edge[n]
        pos = paths[n, 1 : n_edge[n] + 1]
        assert not _collides(s, pos).any()
        gap = _clearance(s, pos)
        assert np.all(gap >= clear - 1e-9)
        tree_clearance = min(tree_clearance, float(gap.min()))
        if len(others):
            k = np.minimum(node_step[parent[n]] + np.arange(1, n_edge[n] + 1),
                           others.shape[1] - 1)
            dist = np.linalg.norm(pos[None] - others[:, k], axis=-1)
            assert np.all(dist >= sep[:, None] - 1e-9)
    return {
        "fallback": plan.fallback,
        "thrust_saturated": bool(sat[:n_ref].any()) and not plan.fallback,
        "moment_saturated": bool((np.abs(moment) > v.max_moment_Nm).any()),
        # the tree explored within 0.1 m of the margin (where a missing floor would show)
        "near_obstacle": tree_clearance < c.clearance_m + 0.1,
    }


# --------------------------------------------------------------------------- requests


def _request(s, root, vel, pitch, rate, offset, heading, others=None):
    """A request: vehicle at ``root`` (velocity, pitch, pitch rate), committed reference
    point ``root + offset``, goal 3 m along ``heading`` (the horizon at 1 m/s), guide
    points on the straight line to it (clipped into the workspace)."""
    b = s.world.bounds
    lo, hi = np.array([b.y_min + 0.5, b.z_min + 0.5]), np.array([b.y_max - 0.5, b.z_max - 0.5])
    root = np.asarray(root, dtype=float)
    ref = np.clip(root + np.asarray(offset, dtype=float), lo, hi)
    goal = np.clip(ref + 3.0 * np.array([np.cos(heading), np.sin(heading)]), lo, hi)
    guide = ref + np.linspace(0, 1, 12)[:, None] * (goal - ref)
    x = np.r_[root, pitch, vel, rate]
    return PlanRequest(x, ref, goal, guide, others)


def _line(start, vel, n=60, dt=0.05):
    """A straight predicted trajectory (n, 2) at ``vel`` m/s from ``start``."""
    return np.asarray(start, float) + dt * np.arange(n)[:, None] * np.asarray(vel, float)


FREE = st.tuples(st.floats(0.6, 19.4), st.floats(0.6, 9.4))


@st.composite
def request_batches(draw):
    """1-3 requests from the free space of crossing, with tracking errors, attitude errors
    and other vehicles (straight predictions) around them."""
    s = _setup()[0]
    reqs = []
    for _ in range(draw(st.integers(1, 3))):
        root = np.array(draw(FREE.filter(lambda p: _clearance(s, np.array(p)) > 0.05)))
        vel = draw(st.tuples(st.floats(-1.5, 1.5), st.floats(-1.5, 1.5)))
        offset = draw(st.tuples(st.floats(-1.2, 1.2), st.floats(-1.2, 1.2)))
        pitch, rate = draw(st.floats(-0.5, 0.5)), draw(st.floats(-6.0, 6.0))
        heading = draw(st.floats(-np.pi, np.pi))
        q = draw(st.integers(0, 2))
        n = draw(st.sampled_from([40, 70]))  # shorter or longer than the plan
        others = None
        if q:
            others = np.stack([
                _line(root + np.array(draw(st.tuples(st.floats(-3, 3), st.floats(-3, 3)))),
                      draw(st.tuples(st.floats(-1, 1), st.floats(-1, 1))), n=n)
                for _ in range(q)])
        reqs.append(_request(s, root, vel, pitch, rate, offset, heading, others))
    return reqs, draw(st.integers(0, 2**32 - 1))


@settings(max_examples=25, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(request_batches(), st.sampled_from([tuple(EXACT), tuple(NOISY)]))
def test_every_plan_respects_the_planners_limits(batch, overrides):
    reqs, seed = batch
    s, belief, planner = _setup(overrides)
    plans = planner.plan(reqs, np.random.default_rng(seed))
    assert len(plans) == len(reqs)
    for req, plan in zip(reqs, plans, strict=True):
        check_plan(s, belief, planner, req, plan, exact=overrides == tuple(EXACT))


def _stress_requests(s):
    """Requests chosen to push each limit (the property test's random ones may miss some):
    thrust driven to F_max and to 0 by a reference far below / above a moving vehicle,
    the moment limit by a fast pitch rate, the pitch limit by a large lateral error, the
    clearance margin by paths skimming the pillar's top, the floor and the duct, the
    separation by a vehicle coming head-on."""
    head_on = _line([9.0, 5.0], [-1.0, 0.0], n=80)[None]
    arrives = _line([8.0, 3.0], [0.0, 1.0], n=101)[None]  # holds (8, 8) from t = 5 s
    return [
        _request(s, [3.0, 6.0], (0.0, -1.2), 0.0, 0.0, (0.0, 1.2), 0.0),      # F -> F_max
        _request(s, [12.0, 4.0], (0.0, 1.2), 0.0, 0.0, (0.0, -1.2), 0.0),     # F -> 0
        _request(s, [8.0, 8.0], (0.5, 0.0), 0.4, 6.0, (0.0, 0.0), -0.5),      # M at its limit
        _request(s, [11.0, 2.0], (-1.0, 0.0), 0.0, 0.0, (1.2, 0.0), 0.0),     # pitch
        _request(s, [3.5, 4.0], (1.0, 0.0), 0.0, 0.0, (0.0, 0.0), -0.05),     # over the pillar
        _request(s, [2.0, 0.6], (1.0, 0.0), 0.0, 0.0, (0.0, 0.0), 0.0),       # floor, pillar
        _request(s, [3.5, 3.9], (1.0, 0.0), 0.0, 0.0, (0.0, 0.0), 0.0),       # pillar: 0.2 m
        _request(s, [12.0, 6.2], (1.0, 0.0), 0.0, 0.0, (0.0, 0.0), 0.1),      # the duct
        _request(s, [5.0, 5.0], (1.0, 0.0), 0.0, 0.0, (0.0, 0.0), 0.0, head_on),
        _request(s, [16.0, 2.0], (0.0, -1.0), 0.0, 0.0, (0.0, 1.5), np.pi / 2),  # long F_max
        _request(s, [16.0, 2.0], (0.0, -1.5), 0.0, 0.0, (0.0, 2.5), np.pi / 2),  # too long
        _request(s, [5.2, 3.6], (0.0, 0.0), 0.0, 0.0, (0.0, 0.0), 0.0),       # in the pillar
        _request(s, [5.0, 8.0], (0.0, 0.0), 0.0, 0.0, (0.0, 0.0), 0.0, arrives),
    ]


@pytest.mark.parametrize("backend", ["numba", "numpy"])
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_stress_requests_reach_the_limits_and_keep_them(backend, seed):
    """Every stress plan passes :func:`check_plan`, and together they reach the limits
    (so the checks bite): thrust saturated within a feasible reference, the moment clipped,
    a tree near the clearance margin, a feasible plan beside another vehicle."""
    s, belief, planner = _setup(tuple(EXACT), backend)
    reqs = _stress_requests(s)
    plans = planner.plan(reqs, np.random.default_rng(seed))
    seen = [check_plan(s, belief, planner, r, p, exact=True)
            for r, p in zip(reqs, plans, strict=True)]
    assert any(e["thrust_saturated"] for e in seen)
    assert any(e["moment_saturated"] for e in seen)
    assert any(e["near_obstacle"] for e in seen)
    assert not seen[8]["fallback"]  # the head-on one planned around the other vehicle
