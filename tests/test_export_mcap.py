"""log.mcap read back with the ``mcap`` package's reader (not the SDK that wrote it).

Schemas, channels and message counts are derived from the mission result (one
message per record tick, per routing event, per snapshot); timestamps are
simulated time and the file is in time order. The protobuf payloads are decoded
with google.protobuf from the schemas stored in the file (an independent
decoder): the vehicle spheres sit at the recorded positions with the vehicle's
diameter, the grids hold the snapshot maps (the first uncertainty map is the
prior's trace(Sigma_D) = 2 prior_std^2 everywhere), the JSON metrics equal the
time series.
"""

from __future__ import annotations

import json
from collections import Counter, defaultdict
from pathlib import Path

import numpy as np
import pytest
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from mcap.reader import make_reader

from windward import load_scenario
from windward.export import TOPICS, write_mcap
from windward.export.layout import foxglove_layout
from windward.sim.mission import run_mission

DURATION_S = 12.0
DOCS = Path(__file__).resolve().parents[1] / "docs"


@pytest.fixture(scope="module")
def result():
    return run_mission(load_scenario("paper"), "adaptive", seed=0, duration=DURATION_S)


@pytest.fixture(scope="module")
def log(result, tmp_path_factory):
    """(summary, [(topic, schema, log_time ns, payload bytes)] in file order)."""
    path = write_mcap(result, tmp_path_factory.mktemp("mcap") / "log.mcap")
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        summary = reader.get_summary()
        messages = [(ch.topic, sc, msg.log_time, msg.data)
                    for sc, ch, msg in reader.iter_messages(log_time_order=False)]
    return summary, messages


def decoder(schema):
    """A protobuf message class built from the FileDescriptorSet stored in the MCAP."""
    fds = descriptor_pb2.FileDescriptorSet.FromString(schema.data)
    pool = descriptor_pool.DescriptorPool()
    for fd in fds.file:
        pool.Add(fd)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(schema.name))


def by_topic(messages, key):
    return [(t, s, d) for topic, s, t, d in messages if topic == TOPICS[key]]


def decode_all(messages, key):
    rows = by_topic(messages, key)
    cls = decoder(rows[0][1])
    return [(t, cls.FromString(d)) for t, _, d in rows]


def test_channels_schemas_and_counts_follow_the_result(result, log):
    summary, messages = log
    ticks, events, snaps = len(result.timeseries["t"]), len(result.events), len(result.snapshots)
    assert ticks == round(DURATION_S / result.scenario.mission.record_period_s) + 1
    expected = {
        "vehicles": ticks, "trails": ticks, "targets": ticks, "goals": ticks, "metrics": ticks,
        "routes": events, "routing_events": events, "cost_map": snaps, "uncertainty_map": snaps,
        "truth_cost_map": 1, "obstacles": 1, "plans": 1, "summary": 1,
    }
    counted = Counter(topic for topic, *_ in messages)
    assert counted == {TOPICS[k]: v for k, v in expected.items()}
    stats = summary.statistics.channel_message_counts
    assert {c.topic: stats[i] for i, c in summary.channels.items()} == dict(counted)
    schema = {c.topic: (summary.schemas[c.schema_id].name, summary.schemas[c.schema_id].encoding,
                        c.message_encoding) for c in summary.channels.values()}
    for key in ("vehicles", "trails", "targets", "goals", "routes", "plans", "obstacles"):
        assert schema[TOPICS[key]] == ("foxglove.SceneUpdate", "protobuf", "protobuf")
    for key in ("truth_cost_map", "cost_map", "uncertainty_map"):
        assert schema[TOPICS[key]] == ("foxglove.Grid", "protobuf", "protobuf")
    schema_data = {c.topic: summary.schemas[c.schema_id].data for c in summary.channels.values()}
    for key in ("metrics", "routing_events", "summary"):
        assert schema[TOPICS[key]][1:] == ("jsonschema", "json")
        assert json.loads(schema_data[TOPICS[key]])["type"] == "object"


def test_timestamps_are_simulated_time_in_file_order(result, log):
    _, messages = log
    times = np.array([t for _, _, t, _ in messages])
    assert np.all(np.diff(times) >= 0), "messages out of time order"
    assert times[0] == 0 and times[-1] == round(DURATION_S * 1e9)
    ns = lambda ts: [round(float(t) * 1e9) for t in ts]  # noqa: E731
    for key in ("vehicles", "targets", "metrics"):
        assert [t for t, *_ in by_topic(messages, key)] == ns(result.timeseries["t"])
    assert [t for t, *_ in by_topic(messages, "routing_events")] == ns(e.t for e in result.events)
    assert [t for t, *_ in by_topic(messages, "cost_map")] == ns(s.t for s in result.snapshots)


def test_vehicles_are_spheres_of_the_vehicle_radius_at_the_recorded_positions(result, log):
    _, messages = log
    pos = result.timeseries["positions"]
    d = 2 * result.scenario.vehicle.radius_m
    for k, (t, update) in enumerate(decode_all(messages, "vehicles")):
        assert [e.id for e in update.entities] == [f"vehicle-{i}" for i in range(pos.shape[1])]
        for i, entity in enumerate(update.entities):
            (sphere,) = entity.spheres
            assert (sphere.pose.position.x, sphere.pose.position.y) == pytest.approx(pos[k, i])
            assert (sphere.size.x, sphere.size.y, sphere.size.z) == pytest.approx((d, d, d))
            assert entity.texts[0].text == f"v{i}"
            assert entity.timestamp.seconds * 10**9 + entity.timestamp.nanos == t


def test_trails_end_at_the_vehicle(result, log):
    _, messages = log
    pos = result.timeseries["positions"]
    for k, (_, update) in enumerate(decode_all(messages, "trails")):
        for i, entity in enumerate(update.entities):
            last = entity.lines[0].points[-1]
            assert (last.x, last.y) == pytest.approx(pos[k, i], abs=1e-9)


def test_grids_hold_the_snapshot_maps(result, log):
    _, messages = log
    ny, nz = result.grid.shape
    prior_var = 2 * result.scenario.belief.prior_std_N ** 2
    for key, maps in (("cost_map", [s.cost_map for s in result.snapshots]),
                      ("uncertainty_map", [s.uncertainty_map for s in result.snapshots]),
                      ("truth_cost_map", [result.truth_cost_map])):
        grids = decode_all(messages, key)
        for (_, g), want in zip(grids, maps, strict=True):
            assert g.column_count == ny and g.cell_stride == 4 and g.row_stride == 4 * ny
            assert (g.pose.position.x, g.pose.position.y) == result.grid.origin
            got = np.frombuffer(g.data, dtype="<f4").reshape(nz, ny).T
            np.testing.assert_allclose(got, want, rtol=1e-6, atol=1e-7, err_msg=key)
    first_unc = np.frombuffer(decode_all(messages, "uncertainty_map")[0][1].data, "<f4")
    np.testing.assert_allclose(first_unc, prior_var, rtol=1e-6)


def test_targets_coloured_by_current_uncertainty(result, log):
    """matplotlib's 'cool' colormap has red = x: red grows with trace(Sigma_D)/vmax."""
    _, messages = log
    unc = result.timeseries["target_uncertainty"]
    vmax = float(np.percentile(unc, 99)) or 1.0
    for k, (_, update) in enumerate(decode_all(messages, "targets")):
        red = np.array([e.cubes[0].color.r for e in update.entities])
        np.testing.assert_allclose(red, np.clip(unc[k] / vmax, 0, 1), atol=1 / 255 + 1e-6)
        meta = [float(e.metadata[0].value) for e in update.entities]
        np.testing.assert_allclose(meta, unc[k], atol=1e-4)


def test_goals_routes_and_json_channels(result, log):
    _, messages = log
    targets = np.array([t.position for t in result.scenario.targets])
    ts = result.timeseries
    for k, (_, update) in enumerate(decode_all(messages, "goals")):
        got = sorted((c.cylinders[0].pose.position.x, c.cylinders[0].pose.position.y)
                     for c in update.entities)
        want = sorted(tuple(targets[g]) for g in ts["goals"][k] if g >= 0)
        np.testing.assert_allclose(np.reshape(got, (-1, 2)), np.reshape(want, (-1, 2)))
    for (_, update), event in zip(decode_all(messages, "routes"), result.events, strict=True):
        routes = {e.id: [(p.x, p.y) for p in e.lines[0].points][1:] for e in update.entities}
        for i, route in enumerate(event.routes):
            np.testing.assert_allclose(np.reshape(routes[f"route-{i}"], (-1, 2)),
                                       targets[route].reshape(-1, 2))
    metrics = [json.loads(d) for _, _, d in by_topic(messages, "metrics")]
    np.testing.assert_allclose([m["target_uncertainty"] for m in metrics],
                               ts["target_uncertainty"])
    np.testing.assert_allclose([m["mean_target_uncertainty"] for m in metrics],
                               ts["target_uncertainty"].mean(axis=1))
    np.testing.assert_allclose([m["min_separation"] for m in metrics],
                               ts["pair_distance"].min(axis=1))
    assert [m["goals"] for m in metrics] == ts["goals"].tolist()
    assert metrics[-1]["routing_iterations"] == len(result.events)
    assert metrics[-1]["edge_cost_error"] == result.events[-1].edge_cost_error
    events = [json.loads(d) for _, _, d in by_topic(messages, "routing_events")]
    assert [(e["t"], e["goals"], e["routes"]) for e in events] == [
        (e.t, e.goals, e.routes) for e in result.events]
    (summary,) = [json.loads(d) for _, _, d in by_topic(messages, "summary")]
    assert summary["visits"] == result.summary["visits"]


def test_final_plans_are_logged_at_the_end(result, log):
    _, messages = log
    ((t, update),) = decode_all(messages, "plans")
    assert t == round(DURATION_S * 1e9)
    lines = defaultdict(list)
    for e in update.entities:
        lines[e.id] = [(p.x, p.y) for p in e.lines[0].points]
    for i, plan in enumerate(result.final_plans):
        if plan is not None:
            np.testing.assert_allclose(lines[f"clrrt-{i}"], plan.predicted_x[:, :2])
    for i, traj in enumerate(result.global_trajectories):
        if traj is not None:
            np.testing.assert_allclose(lines[f"global-{i}"][0], traj.position(0.0))
            np.testing.assert_allclose(lines[f"global-{i}"][-1], traj.position(traj.duration))


def test_save_writes_the_log_and_the_replay_unless_told_not_to(result, tmp_path):
    on = result.save(tmp_path / "on", figures=False, replay=False)
    off = result.save(tmp_path / "off", figures=False, replay=False, log=False)
    assert (on / "log.mcap").read_bytes()[:8] == b"\x89MCAP0\r\n"
    assert (on / "replay.html").read_text(encoding="utf-8").startswith("<!DOCTYPE html>")
    assert not (off / "log.mcap").exists() and not (off / "replay.html").exists()


def test_the_foxglove_layout_in_docs_is_current_and_names_logged_topics(log):
    """docs/foxglove-layout.json is what foxglove_layout() builds, and every topic its
    panels read is a channel of the log (the metrics fields too)."""
    summary, messages = log
    layout = json.loads((DOCS / "foxglove-layout.json").read_text(encoding="utf-8"))
    assert layout == json.loads(foxglove_layout())
    channels = {c.topic for c in summary.channels.values()}
    panels, stack = [], [layout["content"]]
    while stack:
        node = stack.pop()
        if node["type"] == "panel":
            panels.append(node)
        stack.extend(item["content"] for item in node.get("items", []))
    (three_d,) = [p for p in panels if p["panelType"] == "ThreeDee"]
    assert set(three_d["config"]["topics"]) == channels - {
        TOPICS[k] for k in ("metrics", "routing_events", "summary")}
    metrics = json.loads(by_topic(messages, "metrics")[-1][2])
    for p in panels:
        if p["panelType"] == "Plot":
            for series in p["config"]["paths"]:
                topic, field = series["value"].split(".", 1)
                assert topic in channels and field.split("[")[0] in metrics, series["value"]
        elif p["panelType"] == "RawMessages":
            assert p["config"]["topicPath"] in channels
