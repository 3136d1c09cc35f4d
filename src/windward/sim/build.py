"""Builds a mission's parts from a scenario: the one place besides the mission loop that
reads the whole :class:`~windward.scenario.Scenario`.

Each part receives its own configuration section or plain values (STYLE.md): the belief
its section and the grid (:func:`build_belief`), the CL-RRT the vehicle, planning and
mission values (:func:`build_local_planner`), the global planner the grid, the free mask
and three numbers (:func:`build_global_planner`), the simulator its planners and a few
periods and rates (:func:`build_fleet`). The planners are built once per mission and
handed to the simulator (OMPL: the problem is composed, not rebuilt).
"""

from __future__ import annotations

import numpy as np

from windward.belief import DisturbanceBelief, process_noise_map
from windward.geometry import Grid, world_grid
from windward.planning.clrrt import CLRRT, ClosedLoopPropagator, ValidityChecker
from windward.planning.global_planner import GlobalPlanner
from windward.planning.propagator import zero_disturbance
from windward.quadrotor import QuadrotorParams
from windward.scenario import Scenario
from windward.sim.fleet import Fleet
from windward.world import DisturbanceField

__all__ = ["build_belief", "belief_from_scenario", "build_local_planner", "build_global_planner",
           "build_fleet"]


def build_belief(scenario: Scenario, grid: Grid | None = None) -> DisturbanceBelief:
    """The prior belief a scenario describes, on the world grid (Sect. 2.2).

    The prior mean field is evaluated here (``belief.prior.components`` on the grid) and
    handed to :meth:`DisturbanceBelief.from_config` with the belief section, so the belief
    itself knows nothing of the world.
    """
    grid = world_grid(scenario.world) if grid is None else grid
    cfg = scenario.belief
    prior_mean = DisturbanceField(cfg.prior.components).on_grid(grid)
    return DisturbanceBelief.from_config(cfg, grid, prior_mean, process_noise_map(cfg, grid))


#: Deprecated alias of :func:`build_belief` (its old home was ``windward.belief``).
belief_from_scenario = build_belief


def build_local_planner(scenario: Scenario, grid: Grid, backend: str = "numba") -> CLRRT:
    """The CL-RRT of a mission (Sect. 3.2): the vehicle's closed loop, the world's
    validity checker and the ``planning.clrrt`` settings. Its disturbance sampler starts as
    :func:`zero_disturbance`; the simulator passes the belief's at every replan."""
    v = scenario.vehicle
    cfg = scenario.planning
    c = cfg.clrrt
    checker = ValidityChecker(scenario.world.bounds, tuple(scenario.world.obstacles),
                              v.radius_m, v.max_pitch_rad, c.clearance_m, c.separation_m)
    propagator = ClosedLoopPropagator(QuadrotorParams.from_config(v), zero_disturbance,
                                      c.rollout_dt_s, grid.extent, backend)
    return CLRRT(
        propagator, checker, cfg.nominal_speed_mps, expansions=c.expansions,
        batch_size=c.batch_size, sample_std_m=c.sample_std_m, segment_s=c.segment_s,
        max_saturation_s=c.max_saturation_s,
        fallback_horizon_s=max(scenario.mission.replan_period_s, c.rollout_dt_s),
        wall_clock_budget_s=c.wall_clock_budget_s, accel_mps2=cfg.max_accel_mps2,
    )


def build_global_planner(scenario: Scenario, grid: Grid, free) -> GlobalPlanner:
    """The global planner of a mission (Sect. 3.2) on ``grid`` with the passable ``free``
    cells, ``routing.beta`` and the nominal speed and acceleration."""
    p = scenario.planning
    return GlobalPlanner(grid, np.asarray(free, dtype=bool), scenario.routing.beta,
                         p.nominal_speed_mps, p.max_accel_mps2)


def build_fleet(scenario: Scenario, truth_field, grid: Grid, free,
                backend: str = "numba") -> Fleet:
    """The simulator of a scenario: its planners built once, its periods and rates.

    Parameters
    ----------
    scenario : Scenario
    truth_field : DisturbanceField
        The TRUE disturbance the vehicles fly in.
    grid : Grid
        The planning / belief grid.
    free : (ny, nz) bool
        Passable cells (obstacles inflated by the vehicle radius are False).
    backend : {"numba", "numpy"}
        Of both the flying loop and the CL-RRT (see :class:`Fleet`).
    """
    m = scenario.mission
    return Fleet(
        truth_field, build_local_planner(scenario, grid, backend),
        build_global_planner(scenario, grid, free), dt_s=m.dt_s,
        replan_period_s=m.replan_period_s,
        measurement_rate_hz=scenario.belief.measurement_rate_hz,
        sensor_noise_std_N=scenario.vehicle.sensor_noise_std_N,
        horizon_s=scenario.planning.clrrt.horizon_s,
        disturbance_aware=scenario.planning.disturbance_aware, backend=backend,
    )
