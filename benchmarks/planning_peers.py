"""The local planner against OMPL's control planners on local-planning problems from missions.

Usage::

    pip install 'windward[peers]'    # ompl
    python benchmarks/planning_peers.py [--problems 50] [--time-limit 1.0] [--goal-radius 0.5]

Captures ``--problems`` CL-RRT requests (half from ``crossing``, half from ``paper``: root
state, committed reference point, local goal, the other vehicles' predicted positions,
the belief's mean and covariance at that replan) from real missions (seed 0), then
solves each with windward's CL-RRT (the mission's settings) and with OMPL's control
planners given the same closed loop and the same validity rules:

* the state is (y, z, pitch, vy, vz, pitch rate, reference y, reference z, t); a control
  is a heading, flown as a straight reference at the nominal speed (CL-RRT's segments);
  the StatePropagator is windward's closed loop (RK4 at ``rollout_dt_s``, the gust drawn
  from the belief at every step: :func:`windward.planning.rollout_kernel.rollout_soa`, the
  kernel CL-RRT's own rollouts run);
* the StateValidityChecker is CL-RRT's floors: out of the inflated obstacles, pitch
  limit, clearance >= min(clearance_m, root clearance - eps), separation >= its floor
  from every other vehicle's predicted position at the same instant;
* the goal: position within ``--goal-radius`` of the local goal.

Per planner: success rate (a valid plan ending within the goal radius), time to the first
valid plan (CL-RRT: its whole deterministic budget; OMPL: until the first exact solution,
at most ``--time-limit``), propagation steps used, plan duration, and the tracking error
when the plan's reference is flown by the true closed loop in the TRUE field (dt_s RK4,
true gusts). OMPL runs its callbacks in Python (the only way to hand it windward's closed
loop), so its times include that call overhead; the step counts do not.
"""

from __future__ import annotations

import argparse
import copy
import math
import os
import time

import numba
import numpy as np

from compare_commits import pin_to_one_core
from windward.planning import kernels
from windward.planning.rollout_kernel import rollout_soa
from windward.planning.tree_kernels import rng_handle

os.environ.setdefault("OMP_NUM_THREADS", "1")

PLANNERS = ("RRT", "SST", "KPIECE1")


def capture(name: str, count: int, duration: float) -> list[dict]:
    """``count`` single-vehicle CL-RRT problems spread over a ``duration`` s mission."""
    from windward import load_scenario
    from windward.sim.mission import Mission

    scenario = load_scenario(name)
    mission = Mission(scenario, "adaptive", 0)
    planner = mission.fleet.planner
    original = planner.plan
    seen = []

    def recording(requests, rng, disturbance=None):
        belief = planner.propagator.disturbance.__self__
        for r in requests:
            seen.append({"scenario": scenario, "request": r, "mean": belief.mean.copy(),
                         "cov": belief.cov.copy()})
        return original(requests, rng, disturbance)

    planner.plan = recording
    mission.run(duration)
    pick = np.linspace(0, len(seen) - 1, count).round().astype(int)
    return [seen[i] for i in pick]


class Problem:
    """One captured problem rebuilt: its belief, CL-RRT, checker floors and truth."""

    def __init__(self, p: dict):
        from windward.geometry import world_grid
        from windward.sim.build import build_belief, build_local_planner
        from windward.world import field_from_config

        s = self.scenario = p["scenario"]
        self.request = p["request"]
        grid = world_grid(s.world)
        self.belief = build_belief(s, grid)
        self.belief.mean = p["mean"]
        self.belief.cov = p["cov"]
        self.planner = build_local_planner(s, grid)
        self.planner.use_disturbance(self.belief.sample)
        self.truth = field_from_config(s.field)
        self.checker = self.planner.checker
        self.prop = self.planner.propagator
        root = np.asarray(self.request.root_state, dtype=float)
        eps = 1e-3
        self.clear_floor = min(self.checker.clearance_m,
                               float(self.checker.clearance(root[None, :2])[0]) - eps)
        o = self.request.others
        self.others = np.zeros((0, 1, 2)) if o is None else np.asarray(o, dtype=float)
        d0 = np.linalg.norm(self.others[:, 0] - root[:2], axis=1)
        self.sep_floor = np.minimum(self.checker.separation_m, d0 - eps)

    def valid(self, x, t: float) -> bool:
        """CL-RRT's per-state test (:meth:`CLRRT._feasible` without the saturation run)."""
        c = self.checker
        bounds, obstacles = c.packed
        return _state_valid(float(x[0]), float(x[1]), float(x[2]), float(t), bounds, obstacles,
                            float(c.radius_m), float(c.max_pitch_rad), self.clear_floor,
                            self.others, self.sep_floor, float(self.prop.dt))


@numba.njit(cache=True)
def _state_valid(y, z, pitch, t, bounds, obstacles, radius, max_pitch, clear_floor, others,
                 sep_floor, dt):
    """Compiled :meth:`Problem.valid` (the public validity kernels of CL-RRT)."""
    if abs(pitch) > max_pitch or kernels.collides_point(bounds, obstacles, radius, y, z):
        return False
    if kernels.clearance(bounds, obstacles, radius, np.array([[y, z]]))[0] < clear_floor:
        return False
    if others.shape[0]:
        k = min(int(round(t / dt)), others.shape[1] - 1)
        for q in range(others.shape[0]):
            dy = y - others[q, k, 0]
            dz = z - others[q, k, 1]
            if math.sqrt(dy * dy + dz * dz) < sep_floor[q]:
                return False
    return True


def fly_true(problem: Problem, ref_t, ref_p, pred_t, pred_p, rng) -> float:
    """Mean |true - predicted| position (m) flying the piecewise-linear reference (knots
    ``ref_t``, ``ref_p``) by the true closed loop in the TRUE field for the plan's span."""
    from windward.planning.clrrt import PiecewiseLinearReference
    from windward.quadrotor import QuadrotorParams, rk4_step

    s = problem.scenario
    params = QuadrotorParams.from_config(s.vehicle)
    dt = s.mission.dt_s
    ref = PiecewiseLinearReference(np.asarray(ref_t, float), np.asarray(ref_p, float))
    x = np.asarray(problem.request.root_state, dtype=float)[None].copy()
    t_end = float(pred_t[-1])
    errs = []
    for k in range(int(t_end / dt)):
        rows = ref.reference(np.array([k * dt, (k + 0.5) * dt, (k + 1) * dt]))
        d = problem.truth.sample(x[:, :2], rng)
        x, _ = rk4_step(params, x, rows[0:1], rows[1:2], rows[2:3], d, dt)
        want = np.array([np.interp((k + 1) * dt, pred_t, pred_p[:, j]) for j in (0, 1)])
        errs.append(float(np.hypot(*(x[0, :2] - want))))
    return float(np.mean(errs)) if errs else 0.0


def solve_clrrt(problem: Problem, seed: int, goal_radius: float,
                expansions: int | None = None) -> dict:
    """CL-RRT with the mission's settings (or ``expansions`` samples) on ``problem``."""
    from dataclasses import replace

    planner = problem.planner
    if expansions is not None:
        planner = copy.copy(planner)
        planner.expansions = expansions
    counter = {"steps": 0}
    inner = planner.propagator.rollout

    def counting(x0, ref_start, ref_vel, n_steps, rng):
        counter["steps"] += int(np.sum(n_steps))
        return inner(x0, ref_start, ref_vel, n_steps, rng)

    planner.propagator = replace(planner.propagator)
    object.__setattr__(planner.propagator, "rollout", counting)
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    plan = planner.plan([problem.request], rng)[0]
    wall = time.perf_counter() - t0
    planner.propagator = problem.prop
    goal = np.asarray(problem.request.goal, float)
    end = plan.predicted_x[-1, :2]
    ok = (not plan.fallback) and float(np.hypot(*(end - goal))) <= goal_radius
    steps = counter["steps"]
    out = {"success": ok, "feasible": not plan.fallback, "time_s": wall, "steps": steps,
           "duration_s": float(plan.predicted_t[-1])}
    if ok:
        out["tracking_m"] = fly_true(problem, plan.reference.times, plan.reference.points,
                                     plan.predicted_t, plan.predicted_x[:, :2],
                                     np.random.default_rng(seed + 1))
    return out


def solve_ompl(problem: Problem, planner_name: str, seed: int, goal_radius: float,
               time_limit: float) -> dict | None:
    """One OMPL control planner on ``problem``; None when the wheel cannot build it."""
    from ompl import base as ob
    from ompl import control as oc
    from ompl import util as ou


    ou.setLogLevel(ou.LOG_NONE) if hasattr(ou, "setLogLevel") else None
    ou.RNG.setSeed(seed) if hasattr(ou, "RNG") else None
    s = problem.scenario
    prop = problem.prop
    b = s.world.bounds
    lo = [b.y_min, b.z_min, -math.pi, -10.0, -10.0, -100.0, b.y_min - 2, b.z_min - 2, 0.0]
    hi = [b.y_max, b.z_max, math.pi, 10.0, 10.0, 100.0, b.y_max + 2, b.z_max + 2, 30.0]
    space = ob.RealVectorStateSpace(9)
    bounds = ob.RealVectorBounds(9)
    for i in range(9):
        bounds.setLow(i, lo[i])
        bounds.setHigh(i, hi[i])
    space.setBounds(bounds)
    cspace = oc.RealVectorControlSpace(space, 1)
    cb = ob.RealVectorBounds(1)
    cb.setLow(-math.pi)
    cb.setHigh(math.pi)
    cspace.setBounds(cb)
    ss = oc.SimpleSetup(cspace)
    v = s.planning.nominal_speed_mps
    dt = prop.dt
    params = prop.params_array
    blo = np.array([prop.bounds[0], prop.bounds[2]])
    bhi = np.array([prop.bounds[1], prop.bounds[3]])
    mean = np.ascontiguousarray(problem.belief.mean)
    cov = np.ascontiguousarray(problem.belief.cov)
    origin = np.asarray(problem.belief.grid.origin, float)
    cell = float(problem.belief.grid.cell_size)
    rngs = rng_handle(np.random.default_rng(seed))
    counter = {"steps": 0}

    def propagate(start, control, duration, result):
        n = max(1, int(round(duration / dt)))
        x0 = np.array([[start[i] for i in range(6)]])
        heading = control[0]
        vel = np.array([[v * math.cos(heading), v * math.sin(heading)]])
        ref0 = np.array([[start[6], start[7]]])
        xs, _ = rollout_soa(params, x0, ref0, vel, np.array([n]), dt, blo, bhi, rngs, mean,
                            cov, origin, cell, True)
        counter["steps"] += n
        for i in range(6):
            result[i] = float(xs[n, 0, i])
        result[6] = start[6] + vel[0, 0] * n * dt
        result[7] = start[7] + vel[0, 1] * n * dt
        result[8] = start[8] + n * dt

    def valid(state):
        x = [state[i] for i in range(6)]
        if not all(math.isfinite(c) for c in x):
            return False
        return problem.valid(x, state[8])

    ss.setStatePropagator(propagate)
    ss.setStateValidityChecker(valid)
    si = ss.getSpaceInformation()
    si.setPropagationStepSize(dt)
    si.setMinMaxControlDuration(1, problem.planner.max_edge_steps)
    start = space.allocState()
    root = np.asarray(problem.request.root_state, float)
    for i in range(6):
        start[i] = float(root[i])
    start[6], start[7] = (float(c) for c in problem.request.root_ref)
    start[8] = 0.0
    goal = np.asarray(problem.request.goal, float)

    class PositionGoal(ob.GoalRegion):
        def __init__(self, si_):
            super().__init__(si_)
            self.setThreshold(goal_radius)

        def distanceGoal(self, state):
            return math.hypot(state[0] - goal[0], state[1] - goal[1])

    ss.setStartState(start)
    ss.setGoal(PositionGoal(si))
    try:
        planner = getattr(oc, planner_name)(si)
    except TypeError:  # bound without a constructor in this wheel
        return None
    ss.setPlanner(planner)
    pdef = ss.getProblemDefinition()
    ptc = ob.plannerOrTerminationCondition(ob.timedPlannerTerminationCondition(time_limit),
                                           ob.exactSolnPlannerTerminationCondition(pdef))
    t0 = time.perf_counter()
    ss.solve(ptc)
    wall = time.perf_counter() - t0
    ok = bool(ss.haveExactSolutionPath())
    out = {"success": ok, "feasible": ok, "time_s": wall, "steps": counter["steps"]}
    if ok:
        path = ss.getSolutionPath()
        knots = [path.getState(k) for k in range(path.getStateCount())]
        ref_t = np.array([st[8] for st in knots])
        ref_p = np.array([[st[6], st[7]] for st in knots])
        path.interpolate()  # the states at every propagation step (fresh gust draws)
        states = [path.getState(k) for k in range(path.getStateCount())]
        pred_t = np.array([st[8] for st in states])
        pred_p = np.array([[st[0], st[1]] for st in states])
        out["duration_s"] = float(ref_t[-1])
        out["tracking_m"] = fly_true(problem, ref_t, ref_p, pred_t, pred_p,
                                     np.random.default_rng(seed + 1))
    return out


def summarize(name: str, rows: list[dict]) -> str:
    n = len(rows)
    ok = [r for r in rows if r["success"]]

    def med(key, rr):
        return float(np.median([r[key] for r in rr])) if rr else float("nan")

    return (f"{name:<8} success {len(ok):>2}/{n} ({100 * len(ok) / n:5.1f} %)  "
            f"time to valid plan median {1e3 * med('time_s', ok):8.2f} ms "
            f"(all tries {1e3 * med('time_s', rows):8.2f} ms)  steps {med('steps', ok):8.0f}  "
            f"plan {med('duration_s', ok):5.2f} s  tracking {med('tracking_m', ok):.3f} m")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--problems", type=int, default=50)
    ap.add_argument("--time-limit", type=float, default=1.0, help="per OMPL solve (s)")
    ap.add_argument("--goal-radius", type=float, default=0.5, help="m")
    ap.add_argument("--capture-duration", type=float, default=60.0, help="mission s")
    args = ap.parse_args()
    pin_to_one_core()
    try:
        import ompl  # noqa: F401
    except ImportError:
        raise SystemExit("OMPL is not installed: pip install 'windward[peers]'") from None
    half = args.problems // 2
    captured = (capture("crossing", args.problems - half, args.capture_duration)
                + capture("paper", half, args.capture_duration))
    problems = [Problem(p) for p in captured]
    solve_clrrt(problems[0], 0, args.goal_radius)  # warm up the kernels
    results = {"CL-RRT": [solve_clrrt(p, i, args.goal_radius) for i, p in enumerate(problems)]}
    one_round = problems[0].planner.batch_size
    results[f"CL-RRT/{one_round}"] = [solve_clrrt(p, i, args.goal_radius, one_round)
                                      for i, p in enumerate(problems)]
    for name in PLANNERS:
        rows = []
        for i, p in enumerate(problems):
            r = solve_ompl(p, name, i, args.goal_radius, args.time_limit)
            if r is None:
                break
            rows.append(r)
        if rows:
            results[name] = rows
        else:
            print(f"{name:<8} unavailable: the ompl wheel binds control.{name} without a "
                  "constructor")
    print(f"{len(problems)} problems ({args.problems - half} crossing, {half} paper), goal "
          f"radius {args.goal_radius} m, OMPL limit {args.time_limit} s:")
    for name, rows in results.items():
        print(summarize(name, rows))
    base = results["CL-RRT"]
    for name, rows in results.items():
        if name.startswith("CL-RRT"):
            continue
        both = [(a["time_s"], b["time_s"]) for a, b in zip(base, rows, strict=True)
                if a["success"] and b["success"]]
        if both:
            ratio = np.median([b / a for a, b in both])
            print(f"  {name}: median time ratio {name} / CL-RRT on the {len(both)} problems "
                  f"both solve: {ratio:.1f}x (target >= 10x)")


if __name__ == "__main__":
    main()
