"""The mission loop end to end: run directories, determinism, routing events."""

from __future__ import annotations

import json
from dataclasses import asdict

import numpy as np
import pyarrow.parquet as pq
import pytest

from windward import load_scenario
from windward.sim.mission import Mission, run_mission

SHORT = ["mission.duration_s=6", "mission.record_period_s=0.5"]


@pytest.fixture(scope="module")
def paper():
    return load_scenario("paper", SHORT)


def test_saved_run_dir_holds_the_results_values(paper, tmp_path):
    """The run directory round-trips the result: the scenario, every time-series column,
    every routing event and every summary value read back equal what the run computed
    (the values themselves are recomputed from these files in test_mission_oracles.py),
    and the figures and replay are real PNG / GIF files."""
    result = run_mission(paper, "adaptive", seed=1)
    out = result.save(tmp_path / "run")
    assert load_scenario(out / "scenario.yaml") == paper
    table = pq.read_table(out / "timeseries.parquet")
    columns = result.timeseries_columns()
    assert table.column_names == list(columns)
    for name, values in columns.items():
        np.testing.assert_array_equal(table.column(name).to_numpy(), values, err_msg=name)
    assert len(table) == round(6.0 / 0.5) + 1  # t = 0 and every 0.5 s of the 6 s mission
    events = json.loads((out / "events.json").read_text())
    assert events == [asdict(e) for e in result.events]
    assert json.loads((out / "summary.json").read_text()) == result.summary
    figs = out / "figures"
    for name in ("fig6_environment.png", "fig7_snapshots.png", "fig8_edge_cost_error.png",
                 "fig9_uncertainty.png", "fig10_separation.png"):
        assert (figs / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    assert (out / "replay.gif").read_bytes()[:6] in (b"GIF89a", b"GIF87a")


def test_same_seed_same_summary(paper):
    a = run_mission(paper, "adaptive", seed=3, duration=3.0).summary
    b = run_mission(paper, "adaptive", seed=3, duration=3.0).summary
    c = run_mission(paper, "adaptive", seed=4, duration=3.0).summary
    drop = {k for k in a if k.startswith("time_") or k in ("wall_time_s", "real_time_factor")}
    strip = lambda s: {k: v for k, v in s.items() if k not in drop}  # noqa: E731
    assert strip(a) == strip(b)
    assert strip(a) != strip(c)


def test_uncertainty_grows_by_process_noise_where_nobody_looks(paper):
    """A target no vehicle comes near gains exactly trace(Sigma_w) * t (Sect. 2.2)."""
    mission = Mission(paper, "adaptive", seed=0)
    state = mission.initial_state()
    u0 = mission.target_uncertainty(state)
    for _ in range(100):
        mission.step(state)
    u1 = mission.target_uncertainty(state)
    pos = state.fleet.x[:, :2]
    far = [j for j, p in enumerate(mission.targets)
           if np.min(np.hypot(*(np.asarray(state.paths)[:, :, :] - p).reshape(-1, 2).T)) > 1.5]
    assert far, "some target should be far from every vehicle after 1 s"
    rate = 2 * paper.belief.process_noise_N2_per_s
    np.testing.assert_allclose(u1[far] - u0[far], rate * state.t, rtol=1e-9)
    assert pos.shape == (paper.n_vehicles, 2)


def test_routing_event_keeps_unvisited_goals(paper):
    mission = Mission(paper, "adaptive", seed=0)
    state = mission.initial_state()
    old = list(state.goals)
    # vehicle 0 reached its goal: the goal's cell has just been observed many times
    goal_point = mission.targets[old[0]]
    state.belief.update(np.repeat(goal_point[None], 20, axis=0), np.zeros((20, 2)))
    arrived = np.zeros(paper.n_vehicles, dtype=bool)
    arrived[0] = True
    mission._route(state, arrived)
    assert set(old[1:]) <= set(state.goals)
    assert len(set(state.goals)) == paper.n_vehicles
    assert state.goals != old  # vehicle 0 got a new goal
    for route, goal in zip(state.routes, state.goals, strict=True):
        assert route[-1] == goal
    assert len(state.events) == 2


def test_interrupted_save_keeps_the_records_and_says_it_is_incomplete(paper, tmp_path,
                                                                      monkeypatch):
    """Ctrl-C while the outputs are drawn: the records stay (the finished result is never
    lost), and the directory does not look complete: OUTPUTS_INCOMPLETE.txt names the
    interrupt and every output that is missing; a save that completes leaves no such file."""
    import json

    from windward.export.run_dir import INCOMPLETE, output_names
    from windward.figures import mission as mission_figures
    from windward.io import to_jsonable

    result = run_mission(paper, "tour", seed=0, duration=1.0)
    result.save(tmp_path / "whole")
    assert not (tmp_path / "whole" / INCOMPLETE).exists()

    def boom(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(mission_figures, "replay_gif", boom)
    out = tmp_path / "run"
    with pytest.raises(KeyboardInterrupt):
        result.save(out)
    assert json.loads((out / "summary.json").read_text()) == to_jsonable(result.summary)
    note = (out / INCOMPLETE).read_text()
    assert "KeyboardInterrupt" in note
    missing = [n for n in output_names()[4:] if not (out / n).exists()]
    assert "replay.gif" in missing
    assert all(f"  {n}\n" in note for n in missing)


def test_rerouting_a_vehicle_inside_a_radius_adds_no_visit(paper):
    """Issue 13: a visit is reaching a route target from outside its visit radius. Vehicle 0
    is routed to target j and put on it (one entry: one visit), then routed to j three more
    times while it sits there: each time its route is consumed at once (the vehicle is
    inside), it arrives and is routed again, yet the visit count stays 1."""
    from dataclasses import replace

    mission = Mission(paper, "tour", seed=0)
    state = mission.initial_state()
    assert state.visits == 0 and not state.inside.any()  # the starts are off every target
    tour = list(paper.tour)
    j = tour[5]

    def route_vehicle_0_to_j():
        # vehicle 0's pointer one before j: at its next arrival the tour sends it to j
        pointer = list(state.strategy_state.position)
        pointer[0] = 4
        state.strategy_state = replace(state.strategy_state, position=tuple(pointer))
        mission._route(state, np.array([True, False, False]))
        assert state.routes[0] == [j]

    route_vehicle_0_to_j()
    state.fleet.x[0, :2] = mission.targets[j]
    state.fleet.x[0, 2:] = 0.0
    mission.step(state)
    assert state.visits == 1 and state.visit_times[j] == [state.t]
    assert state.routes[0] == [tour[6]]  # arrived at j, sent on
    for _ in range(3):
        events = len(state.events)
        route_vehicle_0_to_j()
        mission.step(state)  # inside: the route is consumed, vehicle 0 arrives, re-routed
        assert len(state.events) == events + 2
        assert state.routes[0] == [tour[6]]
        assert np.linalg.norm(state.fleet.x[0, :2] - mission.targets[j]) <= 0.05
    assert state.visits == 1 and [len(v) for v in state.visit_times] == [
        int(i == j) for i in range(len(tour))]
    result = mission.run(0.5)  # a fresh run: the summary's visits equal its per-target sum
    assert result.summary["visits"] == sum(result.summary["per_target_visits"])


def test_summary_keys_keep_their_order():
    """MissionResult.summary: the keys before issue 13 in their order, then the new ones."""
    from test_metrics import NEW_KEYS, OLD_KEYS

    result = run_mission(load_scenario("crossing"), "tour", seed=0, duration=0.5)
    assert list(result.summary) == OLD_KEYS + NEW_KEYS


@pytest.mark.parametrize("strategy", ["adaptive", "tour"])
def test_run_equals_the_mission_flown_in_path_tick_intervals(strategy):
    """run() flies from record tick to record tick (stopping at visits); flown instead in
    0.1 s intervals (each path tick a call, as the loop once did) the mission is the same:
    paths, visits, records and routing events."""
    mission = Mission(load_scenario("paper"), strategy, seed=2)
    duration = 15.0
    result = mission.run(duration)
    state = mission.initial_state()
    n_ticks = int(round(duration / mission.dt))
    every = mission.path_every
    while state.tick < n_ticks:
        k = state.tick
        mission.advance(state, min(n_ticks, (k // every + 1) * every) - k)
    assert state.visits == result.summary["visits"] > 0
    np.testing.assert_array_equal(np.asarray(state.paths), result.paths)
    assert len(result.paths) == n_ticks // every + 1
    for key in ("t", "positions", "target_uncertainty", "tracking_error", "pair_distance"):
        np.testing.assert_array_equal(np.asarray(state.records[key]), result.timeseries[key])
    assert [(e.t, e.routes) for e in state.events] == [(e.t, e.routes) for e in result.events]


def test_a_visit_is_decided_against_the_last_check_inside_a_long_interval(paper, monkeypatch):
    """Who was inside which radius is looked up at the last 0.1 s check before a visit,
    even when run() flies a longer interval: vehicle 0 (route a, b, c) sits in b's radius
    at the check of tick 20, leaves, and at tick 25 is within both a's and b's: a is a
    visit, b is not (it was inside at the previous check), exactly as when flown in
    0.1 s calls. The fleet is a fake that places vehicle 0 (the others hover)."""
    def run(calls):
        mission = Mission(paper, "tour", seed=0)
        mission.targets = mission.targets.copy()
        mission.targets[1] = mission.targets[0] + [0.3, 0.0]  # a and b 0.3 m apart
        a = mission.targets[0]
        at = {20: a + [0.45, 0.0], 25: a + [0.15, 0.0]}  # in b's radius only; in both
        state = mission.initial_state()
        far = state.fleet.x[0, :2].copy()
        state.routes[0] = [0, 1, 2]
        state.inside[:] = False

        def fake_advance(fs, belief, rt, rp, n_steps, watch=None, watch_radius_m=0.0,
                         trace=None):
            for j in range(n_steps):
                fs.k += 1
                fs.t = fs.k * mission.dt
                fs.x[0, :2] = at.get(fs.k, far)
                trace[j] = fs.x[:, :2]
                d = fs.x[:, :2] - watch
                if (d[:, 0] ** 2 + d[:, 1] ** 2 <= watch_radius_m**2).any():
                    break
            return fs

        monkeypatch.setattr(mission.fleet, "advance", fake_advance)
        for n in calls:
            mission.advance(state, n)
        return state

    for calls in ([30], [10, 10, 10]):
        state = run(calls)
        assert state.tick == 25
        assert state.visits == 1 and state.visit_times[0] == [0.25] and state.visit_times[1] == []
        assert state.routes[0] == [2]
