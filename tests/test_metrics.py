"""Summary metrics against hand-computed examples (issue 13): tiny synthetic time series and
visit logs whose answers are worked out by hand in each test."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from windward.sim.metrics import (
    MissionSummary,
    inside_radius,
    longest_gaps,
    mission_summary,
    time_mean_after,
)

#: summary.json's keys before issue 13, in their order (the new ones follow them)
OLD_KEYS = [
    "scenario", "strategy", "seed", "n_vehicles", "n_targets", "mean_target_uncertainty",
    "per_target_mean_uncertainty", "final_mean_target_uncertainty", "edge_cost_error_first",
    "edge_cost_error_last", "min_vehicle_separation", "mean_tracking_error", "collisions",
    "fallbacks", "routing_iterations", "visits", "sim_time_s", "wall_time_s",
    "real_time_factor", "time_routing_s", "time_global_planner_s", "time_local_planner_s",
    "time_dynamics_and_belief_s",
]
NEW_KEYS = ["per_target_visits", "per_target_longest_gap_s", "worst_target_mean_uncertainty",
            "steady_mean_target_uncertainty", "warmup_s"]


def test_time_mean_after_interpolates_the_warmup_point():
    # samples 4, 2, 2, 0 at 0, 10, 20, 30 s; from 5 s: the line is 3 at 5 s, so
    # (3 + 2) / 2 * 5 + (2 + 2) / 2 * 10 + (2 + 0) / 2 * 10 = 12.5 + 20 + 10 = 42.5 over 25 s
    t = np.array([0.0, 10.0, 20.0, 30.0])
    v = np.array([4.0, 2.0, 2.0, 0.0])
    assert float(time_mean_after(t, v, 5.0)) == pytest.approx(1.7, abs=1e-12)
    # on a sample: (2 + 2) / 2 * 10 + 10 = 30 over 20 s
    assert float(time_mean_after(t, v, 10.0)) == pytest.approx(1.5, abs=1e-12)
    # no warm-up: the whole run, (30 + 20 + 10) / 30
    assert float(time_mean_after(t, v, 0.0)) == pytest.approx(2.0, abs=1e-12)
    # columns are independent: column 2 is column 1 doubled
    both = time_mean_after(t, np.stack([v, 2 * v], axis=1), 5.0)
    np.testing.assert_allclose(both, [1.7, 3.4], atol=1e-12)
    # a run no longer than the warm-up has no steady window
    assert time_mean_after(t, v, 30.0) is None and time_mean_after(t, v, 60.0) is None


def test_longest_gaps_include_start_and_end():
    # target 0: visits at 5 and 12 in a 30 s run: gaps 5, 7, 18 -> 18
    # target 1: never visited -> the whole run, 30
    # target 2: one visit at the very end: gaps 30, 0 -> 30
    # target 3: visits given out of order (two vehicles): 20, 4 -> gaps 4, 16, 10 -> 16
    got = longest_gaps([[5.0, 12.0], [], [30.0], [20.0, 4.0]], 30.0)
    np.testing.assert_array_equal(got, [18.0, 30.0, 30.0, 16.0])
    np.testing.assert_array_equal(longest_gaps([[15.0]], 30.0, t_start=10.0), [15.0])


def test_inside_radius_includes_the_boundary():
    targets = np.array([[0.0, 0.0], [5.0, 0.0]])
    # vehicle 0 inside target 0, vehicle 1 exactly on target 1's radius, vehicle 2 just out
    pos = np.array([[0.1, 0.0], [4.75, 0.0], [5.0, 0.26]])
    np.testing.assert_array_equal(inside_radius(pos, targets, 0.25),
                                  [[True, False], [False, True], [False, False]])


def small_summary(warmup_s: float) -> MissionSummary:
    """Two targets sampled every 30 s for 90 s, three visits."""
    t = np.array([0.0, 30.0, 60.0, 90.0])
    unc = np.array([[2.0, 2.0], [1.0, 3.0], [1.0, 1.0], [0.0, 2.0]])
    return mission_summary(
        names=("tiny", "tour", 3), t=t, target_uncertainty=unc,
        visit_times=[[10.0, 50.0], [80.0]], edge_cost_errors=[2.0, 1.5, 0.5],
        min_separation=1.25, mean_tracking_error=0.05,
        counts={"n_vehicles": 2, "collisions": 1, "fallbacks": 4},
        sim_time_s=90.0, wall_time_s=45.0,
        timers={"routing_s": 1.0, "global_planner_s": 2.0, "local_planner_s": 3.0,
                "dynamics_and_belief_s": 4.0},
        warmup_s=warmup_s,
    )


def test_mission_summary_by_hand():
    s = small_summary(60.0)
    # target 0: ((2+1)/2 + (1+1)/2 + (1+0)/2) * 30 / 90 = 1; target 1: (2.5 + 2 + 1.5) / 3 = 2
    assert s.per_target_mean_uncertainty == pytest.approx((1.0, 2.0), abs=1e-12)
    assert s.mean_target_uncertainty == pytest.approx(1.5, abs=1e-12)
    assert s.worst_target_mean_uncertainty == pytest.approx(2.0, abs=1e-12)
    assert s.final_mean_target_uncertainty == pytest.approx(1.0, abs=1e-12)
    # after 60 s the target mean is 1 at 60 s and 1 at 90 s
    assert s.steady_mean_target_uncertainty == pytest.approx(1.0, abs=1e-12)
    # from 45 s: the mean is 2 at 30 s and 1 at 60 s, so 1.5 at 45 s;
    # ((1.5 + 1) / 2 * 15 + 1 * 30) / 45 = 48.75 / 45
    assert small_summary(45.0).steady_mean_target_uncertainty == pytest.approx(48.75 / 45)
    assert small_summary(90.0).steady_mean_target_uncertainty is None
    assert s.per_target_visits == (2, 1) and s.visits == 3
    # target 0: 10, 40, 40 -> 40; target 1: 80, 10 -> 80
    assert s.per_target_longest_gap_s == pytest.approx((40.0, 80.0))
    assert (s.edge_cost_error_first, s.edge_cost_error_last, s.routing_iterations) == (2.0, 0.5, 3)
    assert s.real_time_factor == 2.0 and s.n_targets == 2 and s.n_vehicles == 2
    assert (s.time_routing_s, s.time_dynamics_and_belief_s) == (1.0, 4.0)


def test_summary_is_frozen_and_its_dict_keeps_the_key_order():
    s = small_summary(60.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.visits = 7
    d = s.as_dict()
    assert list(d) == OLD_KEYS + NEW_KEYS
    assert d["per_target_visits"] == [2, 1] and isinstance(d["per_target_mean_uncertainty"], list)
    assert json.loads(json.dumps(d)) == d
