"""The mission as an MCAP log for Foxglove (``log.mcap`` in a run directory).

Written with the Foxglove SDK (``foxglove-sdk``): its MCAP writer and Foxglove's
own message schemas (``foxglove.SceneUpdate``, ``foxglove.Grid``, protobuf
encoded), plus JSON channels with a JSON Schema each. Every timestamp is
simulated time (ns from the mission's start, so the log begins at the Unix
epoch). The paper's y-z plane is Foxglove's x-y plane (frame ``world``, z = 0).

Topics (:data:`TOPICS`): the vehicles (a sphere of the vehicle radius and a
label each) and their executed trails (the last :data:`TRAIL_S` seconds), the
targets coloured by their current trace(Sigma_D) and the current goals, at
every record tick (``mission.record_period_s``); the routes planned at each
routing event (Sect. 3.3) from where each vehicle was; the CL-RRT prediction and
the global trajectory committed at the end of the mission (the only plans a
result keeps); the true cost map once and the belief's cost and uncertainty maps
(``foxglove.Grid``) at each snapshot (start, middle, end); the routing events,
per-tick metrics and the summary as JSON. ``docs/foxglove-layout.json`` opens it.
"""

from __future__ import annotations

from dataclasses import fields
from pathlib import Path

import foxglove
import numpy as np
from foxglove import channels as fc
from foxglove import messages as fm

from windward.export.common import (
    event_positions,
    final_plan_lines,
    json_list,
    path_index,
    snapshot_maps,
    target_color_scale,
)
from windward.figures.base import colormap, vehicle_colors
from windward.io import replacing, to_jsonable

__all__ = ["write_mcap", "TOPICS", "TRAIL_S"]

TRAIL_S = 10.0  # executed trail shown behind each vehicle, s
FRAME = "world"
TOPICS = {
    "vehicles": "/windward/vehicles",
    "trails": "/windward/trails",
    "targets": "/windward/targets",
    "goals": "/windward/goals",
    "routes": "/windward/routes",
    "plans": "/windward/plans",
    "obstacles": "/windward/obstacles",
    "truth_cost_map": "/windward/truth_cost_map",
    "cost_map": "/windward/cost_map",
    "uncertainty_map": "/windward/uncertainty_map",
    "routing_events": "/windward/routing_events",
    "metrics": "/windward/metrics",
    "summary": "/windward/summary",
}
_NUM = {"type": "number"}
_NUMS = {"type": "array", "items": {"type": ["number", "null"]}}
_INTS = {"type": "array", "items": {"type": "integer"}}
_METRICS_SCHEMA = {
    "type": "object",
    "title": "windward.Metrics",
    "properties": {
        "t": _NUM, "mean_target_uncertainty": _NUM, "target_uncertainty": _NUMS,
        "tracking_error": _NUMS, "pair_distance": _NUMS, "min_separation": _NUM,
        "goals": _INTS, "edge_cost_error": _NUM, "routing_iterations": {"type": "integer"},
    },
}
_EVENT_SCHEMA = {
    "type": "object",
    "title": "windward.RoutingEvent",
    "properties": {
        "t": _NUM, "arrived": _INTS, "goals": _INTS,
        "routes": {"type": "array", "items": _INTS}, "edge_cost_error": _NUM,
        "plan_cost": {"type": ["number", "null"]},
        "plan_lower_bound": {"type": ["number", "null"]}, "wall_time_s": _NUM,
    },
}
_SUMMARY_SCHEMA = {"type": "object", "title": "windward.Summary"}


def _ns(t: float) -> int:
    return int(round(float(t) * 1e9))


def _stamp(t: float) -> fm.Timestamp:
    ns = _ns(t)
    return fm.Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)


def _pose(x: float = 0.0, y: float = 0.0, z: float = 0.0) -> fm.Pose:
    return fm.Pose(position=fm.Vector3(x=float(x), y=float(y), z=float(z)),
                   orientation=fm.Quaternion(w=1.0))


def _color(rgba, alpha: float | None = None) -> fm.Color:
    r, g, b, a = (float(v) for v in rgba)
    return fm.Color(r=r, g=g, b=b, a=a if alpha is None else alpha)


def _points(xy) -> list[fm.Point3]:
    return [fm.Point3(x=x, y=y, z=0.0) for x, y in np.asarray(xy, dtype=float).tolist()]


def _line(xy, rgba, thickness: float = 0.05, alpha: float | None = None) -> fm.LinePrimitive:
    return fm.LinePrimitive(type=fm.LinePrimitiveLineType.LineStrip, pose=_pose(),
                            thickness=thickness, points=_points(xy), color=_color(rgba, alpha))


def _entity_at(stamp: fm.Timestamp, name: str, **primitives) -> fm.SceneEntity:
    return fm.SceneEntity(timestamp=stamp, frame_id=FRAME, id=name, **primitives)


def _entity(t: float, name: str, **primitives) -> fm.SceneEntity:
    return _entity_at(_stamp(t), name, **primitives)


def grid_message(t: float, grid, values: np.ndarray, field: str) -> fm.Grid:
    """A ``foxglove.Grid`` of a (ny, nz) map on ``grid``: one float32 field, rows along z."""
    data = np.ascontiguousarray(np.asarray(values, dtype=np.float32).T)  # (nz, ny) row-major
    ny = int(grid.shape[0])
    return fm.Grid(
        timestamp=_stamp(t), frame_id=FRAME, pose=_pose(*grid.origin),
        column_count=ny, cell_size=fm.Vector2(x=grid.cell_size, y=grid.cell_size),
        row_stride=4 * ny, cell_stride=4,
        fields=[fm.PackedElementField(name=field, offset=0,
                                      type=fm.PackedElementFieldNumericType.Float32)],
        data=data.tobytes(),
    )


# --------------------------------------------------------------------------- messages


class _Cache:
    """The message parts that do not change from tick to tick, built once per log.

    A trail is a slice of one list of ``Point3`` per vehicle (every executed sample), so
    the ~100 points of each trail are not rebuilt at every tick; colours, the targets'
    poses and sizes are built once."""

    def __init__(self, result):
        scenario = result.scenario
        n = result.paths.shape[1]
        self.colors = [_color(c) for c in vehicle_colors(n)]
        self.diameter = 2.0 * scenario.vehicle.radius_m
        d = self.diameter
        self.size = fm.Vector3(x=d, y=d, z=d)
        self.targets = np.array([tg.position for tg in scenario.targets], dtype=float)
        self.names = [tg.name or str(j) for j, tg in enumerate(scenario.targets)]
        self.target_poses = [_pose(*p) for p in self.targets]
        self.target_label_poses = [_pose(y, z - 0.45, 0.3) for y, z in self.targets]
        self.cube = fm.Vector3(x=0.35, y=0.35, z=0.1)
        self.ring = fm.Vector3(x=0.7, y=0.7, z=0.05)
        self.cyan = fm.Color(r=0, g=1, b=1, a=0.5)
        self.white = _color((1, 1, 1, 1))
        self.origin = _pose()
        self.trail_points = [_points(result.paths[:, i]) for i in range(n)]

    def label(self, pose: fm.Pose, text: str) -> fm.TextPrimitive:
        return fm.TextPrimitive(pose=pose, billboard=True, font_size=14.0,
                                scale_invariant=True, color=self.white, text=text)


def _vehicles(c: _Cache, stamp, pos) -> fm.SceneUpdate:
    return fm.SceneUpdate(entities=[
        _entity_at(stamp, f"vehicle-{i}",
                   spheres=[fm.SpherePrimitive(pose=_pose(y, z), size=c.size,
                                               color=c.colors[i])],
                   texts=[c.label(_pose(y, z + c.diameter, 0.3), f"v{i}")])
        for i, (y, z) in enumerate(pos)])


def _trails(c: _Cache, stamp, lo: int, end: int) -> fm.SceneUpdate:
    return fm.SceneUpdate(entities=[
        _entity_at(stamp, f"trail-{i}", lines=[fm.LinePrimitive(
            type=fm.LinePrimitiveLineType.LineStrip, pose=c.origin, thickness=0.05,
            points=points[lo:end + 1], color=c.colors[i])])
        for i, points in enumerate(c.trail_points)])


def _targets(c: _Cache, stamp, unc: list, rgba: list) -> fm.SceneUpdate:
    return fm.SceneUpdate(entities=[
        _entity_at(stamp, f"target-{j}",
                   cubes=[fm.CubePrimitive(pose=c.target_poses[j], size=c.cube,
                                           color=fm.Color(r=r, g=g, b=b, a=a))],
                   texts=[c.label(c.target_label_poses[j], f"{j} {c.names[j]}: {u:.2f}")],
                   metadata=[fm.KeyValuePair(key="trace_sigma_d_N2", value=f"{u:.4f}")])
        for j, (u, (r, g, b, a)) in enumerate(zip(unc, rgba, strict=True))])


def _goals(c: _Cache, stamp, goals: list[int]) -> fm.SceneUpdate:
    return fm.SceneUpdate(
        deletions=[fm.SceneEntityDeletion(timestamp=stamp, type=fm.SceneEntityDeletionType.All)],
        entities=[_entity_at(stamp, f"goal-{i}", cylinders=[fm.CylinderPrimitive(
            pose=c.target_poses[g], size=c.ring, bottom_scale=1.0, top_scale=1.0,
            color=c.cyan)]) for i, g in enumerate(goals) if g >= 0])


def _rows(a: np.ndarray) -> list:
    """Per row of ``a``: :func:`json_list` of it (one ``tolist`` when all are finite)."""
    return a.tolist() if np.isfinite(a).all() else [json_list(row) for row in a]


def _record_messages(result):
    """(t, topic key, message) of the vehicles, trails, targets, goals and metrics per tick.

    What is numeric is computed for all ticks at once (colours, means, minima, the routing
    events done) and turned into Python lists once; only the messages are built per tick."""
    ts = result.timeseries
    c = _Cache(result)
    vmax = target_color_scale(result)
    trail_k = max(1, int(round(TRAIL_S / result.path_period_s)))
    ends = path_index(result, ts["t"]).tolist()
    ev_t = np.array([e.t for e in result.events])
    ev_err = np.array([e.edge_cost_error for e in result.events]).tolist()
    unc = ts["target_uncertainty"]
    rgba = colormap("cool")(np.clip(unc / vmax, 0.0, 1.0)).tolist()
    mean_unc = unc.mean(axis=1).tolist()
    dist = ts["pair_distance"]
    min_sep = dist.min(axis=1).tolist() if dist.shape[1] else [None] * len(dist)
    done = np.searchsorted(ev_t, ts["t"], side="right").tolist()
    unc_rows, err_rows, dist_rows = _rows(unc), _rows(ts["tracking_error"]), _rows(dist)
    unc_list = unc.tolist()  # the labels print NaN as "nan"; the metrics hold None
    pos, goal_rows = ts["positions"].tolist(), np.asarray(ts["goals"]).astype(int).tolist()
    for k, t in enumerate(ts["t"].tolist()):
        stamp = _stamp(t)
        yield t, "vehicles", _vehicles(c, stamp, pos[k])
        yield t, "trails", _trails(c, stamp, max(0, ends[k] - trail_k), ends[k])
        yield t, "targets", _targets(c, stamp, unc_list[k], rgba[k])
        goals = goal_rows[k]
        yield t, "goals", _goals(c, stamp, goals)
        yield t, "metrics", {
            "t": t, "mean_target_uncertainty": mean_unc[k],
            "target_uncertainty": unc_rows[k], "tracking_error": err_rows[k],
            "pair_distance": dist_rows[k], "min_separation": min_sep[k],
            "goals": goals, "edge_cost_error": ev_err[done[k] - 1] if done[k] else None,
            "routing_iterations": done[k],
        }


def _event_messages(result):
    """(t, topic key, message) of the routes and the JSON record of each routing event."""
    targets = np.array([tg.position for tg in result.scenario.targets], dtype=float)
    colors = vehicle_colors(result.paths.shape[1])
    for e, pos in zip(result.events, event_positions(result), strict=True):
        lines = [_entity(e.t, f"route-{i}", lines=[_line(
            np.vstack([pos[i][None], targets[r]]), colors[i], thickness=0.03, alpha=0.6)])
            for i, r in enumerate(e.routes) if r]
        yield e.t, "routes", fm.SceneUpdate(
            deletions=[fm.SceneEntityDeletion(timestamp=_stamp(e.t),
                                              type=fm.SceneEntityDeletionType.All)],
            entities=lines)
        # its fields as they are (not asdict's deep copy: to_jsonable copies them anyway)
        yield e.t, "routing_events", {f.name: getattr(e, f.name) for f in fields(e)}


def _static_messages(result):
    """(t, topic key, message) of the obstacles, maps, final plans and summary."""
    grid = result.grid
    t_end = float(result.timeseries["t"][-1])
    yield 0.0, "obstacles", fm.SceneUpdate(entities=[
        _entity(0.0, f"obstacle-{k}", cubes=[fm.CubePrimitive(
            pose=_pose((o.y_min + o.y_max) / 2, (o.z_min + o.z_max) / 2),
            size=fm.Vector3(x=o.y_max - o.y_min, y=o.z_max - o.z_min, z=0.2),
            color=fm.Color(r=0.35, g=0.35, b=0.35, a=1.0))])
        for k, o in enumerate(result.scenario.world.obstacles)])
    yield 0.0, "truth_cost_map", grid_message(0.0, grid, result.truth_cost_map, "cost_N")
    for t, cost, unc in snapshot_maps(result):
        yield t, "cost_map", grid_message(t, grid, cost, "cost_N")
        if unc is not None:
            yield t, "uncertainty_map", grid_message(t, grid, unc, "trace_sigma_d_N2")
    colors = vehicle_colors(result.paths.shape[1])
    entities = []
    for i, (pred, glob) in enumerate(final_plan_lines(result)):
        if glob is not None:
            entities.append(_entity(t_end, f"global-{i}",
                                    lines=[_line(glob, colors[i], 0.03, alpha=0.5)]))
        if pred is not None:
            entities.append(_entity(t_end, f"clrrt-{i}", lines=[_line(pred, colors[i], 0.08)]))
    yield t_end, "plans", fm.SceneUpdate(entities=entities)
    yield t_end, "summary", result.summary


# --------------------------------------------------------------------------- writer


def _channels(context: foxglove.Context) -> dict:
    scene = ("vehicles", "trails", "targets", "goals", "routes", "plans", "obstacles")
    grids = ("truth_cost_map", "cost_map", "uncertainty_map")
    json_schemas = {"routing_events": _EVENT_SCHEMA, "metrics": _METRICS_SCHEMA,
                    "summary": _SUMMARY_SCHEMA}
    ch = {k: fc.SceneUpdateChannel(TOPICS[k], context=context) for k in scene}
    ch.update({k: fc.GridChannel(TOPICS[k], context=context) for k in grids})
    ch.update({k: foxglove.Channel(TOPICS[k], schema=s, context=context)
               for k, s in json_schemas.items()})
    return ch


def write_mcap(result, path: str | Path) -> Path:
    """Write the mission ``result`` as an MCAP log at ``path`` (replaced atomically).

    Parameters
    ----------
    result : windward.sim.mission.MissionResult
        Duck-typed: scenario, grid, timeseries, events, snapshots, paths,
        path_period_s, final_plans, global_trajectories, truth_cost_map, summary.
    path : str or Path
        The ``.mcap`` file to write.

    Returns
    -------
    Path
        ``path``. Messages are written in simulated-time order (ties in topic order).
    """
    path = Path(path)
    messages = [*_static_messages(result), *_record_messages(result), *_event_messages(result)]
    order = {k: j for j, k in enumerate(TOPICS)}
    messages.sort(key=lambda m: (_ns(m[0]), order[m[1]]))
    context = foxglove.Context()
    channels = _channels(context)
    options = foxglove.mcap.MCAPWriteOptions(profile="", compression_threads=0)
    with replacing(path) as tmp:
        writer = foxglove.open_mcap(tmp, context=context, writer_options=options)
        try:
            writer.write_metadata("windward", {
                "scenario": str(result.scenario.name), "strategy": str(result.strategy),
                "seed": str(result.seed), "frame": FRAME, "plane": "paper y -> x, z -> y",
            })
            writer.attach(log_time=0, create_time=0, name="scenario.yaml",
                          media_type="application/yaml",
                          data=result.scenario.to_yaml().encode("utf-8"))
            for t, key, msg in messages:
                if isinstance(msg, dict) and key != "metrics":  # metrics: built JSON-ready
                    msg = to_jsonable(msg)
                channels[key].log(msg, log_time=_ns(t))
        finally:
            writer.close()
            for c in channels.values():
                c.close()
    return path
