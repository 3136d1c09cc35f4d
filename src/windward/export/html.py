"""The mission as one self-contained HTML page (``replay.html`` in a run directory).

The page holds its data (JSON) and its code (plain JavaScript drawing on a
``<canvas>``, CSS) inline and fetches nothing, so it opens from disk in any
browser and can be mailed or served as one file. It plays the mission (play /
pause, speed, a time slider) with layer toggles: the true field's magnitude
(Fig. 6), the belief's cost map and uncertainty map at the latest snapshot
(start, middle, end: Fig. 7), the executed trails, the plans committed at the
end (Fig. 5), the routes of the latest routing event with the current goals
(Sect. 3.3), and the targets coloured by their current trace(Sigma_D) (Fig. 9);
the time and the mean uncertainty over targets are shown. Frames are the record
ticks, decimated to at most ``max_frames`` (the 600 s paper mission's 1201
ticks fit in well under 1 MB). The root ``<div id="windward-replay">`` carries
``data-ready="true"`` and ``data-frames="N"`` once the page has drawn its data.
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path

import numpy as np

from windward.export.common import (
    event_positions,
    final_plan_lines,
    frame_indices,
    json_list,
    snapshot_maps,
    target_color_scale,
)
from windward.figures.base import colormap, vehicle_colors
from windward.io import write_atomic

__all__ = ["write_replay_html", "replay_data", "REPLAY_ROOT_ID", "MAX_FRAMES", "TRAIL_S"]

REPLAY_ROOT_ID = "windward-replay"
MAX_FRAMES = 2400  # record ticks kept at most (evenly decimated beyond)
TRAIL_S = 10.0  # executed trail behind each vehicle, s
_PLACEHOLDER = "__WINDWARD_DATA__"
_TITLE = "__WINDWARD_TITLE__"


def _round(a, decimals: int) -> list:
    """A flat list of ``a`` rounded to ``decimals`` (non-finite -> None)."""
    return json_list(np.round(np.asarray(a, dtype=float), decimals))


def _lut(name: str) -> str:
    """A 256-entry RGB lookup table of a matplotlib colormap as a hex string."""
    rgb = (colormap(name)(np.linspace(0.0, 1.0, 256))[:, :3] * 255).round().astype(np.uint8)
    return rgb.tobytes().hex()


def _hex(rgba) -> str:
    r, g, b = (int(round(255 * float(v))) for v in rgba[:3])
    return f"#{r:02x}{g:02x}{b:02x}"


def _maps(result) -> dict:
    snaps = snapshot_maps(result)
    cost_max = max([float(np.max(result.truth_cost_map))]
                   + [float(np.max(c)) for _, c, _ in snaps]) or 1.0
    uncs = [u for _, _, u in snaps if u is not None]
    return {
        "truth": _round(result.truth_cost_map, 3),
        "cost_max": cost_max,
        "unc_max": max((float(np.max(u)) for u in uncs), default=1.0) or 1.0,
        "snapshots": [{"t": t, "cost": _round(c, 3),
                       "unc": None if u is None else _round(u, 4)} for t, c, u in snaps],
    }


def replay_data(result, max_frames: int | None = MAX_FRAMES) -> dict:
    """The page's data: what the replay draws, JSON-ready, positions in cm precision.

    Parameters
    ----------
    result : windward.sim.mission.MissionResult
        Duck-typed (scenario, grid, timeseries, events, snapshots, paths, ...).
    max_frames : int or None
        Record ticks kept at most (evenly spaced, first and last kept); None keeps all.
    """
    ts = result.timeseries
    scenario, grid = result.scenario, result.grid
    idx = frame_indices(len(ts["t"]), max_frames)
    n = ts["positions"].shape[1]
    y0, y1, z0, z1 = grid.extent
    plans = final_plan_lines(result)
    return {
        "meta": {
            "scenario": scenario.name, "strategy": result.strategy, "seed": int(result.seed),
            "n_vehicles": n, "n_targets": len(scenario.targets),
            "radius_m": scenario.vehicle.radius_m, "trail_s": TRAIL_S,
            "record_period_s": scenario.mission.record_period_s,
        },
        "extent": [y0, y1, z0, z1],
        "grid": {"shape": list(grid.shape), "cell": grid.cell_size},
        "obstacles": [[o.y_min, o.y_max, o.z_min, o.z_max] for o in scenario.world.obstacles],
        "targets": [list(map(float, tg.position)) for tg in scenario.targets],
        "target_names": [tg.name or str(j) for j, tg in enumerate(scenario.targets)],
        "frames": {
            "t": _round(ts["t"][idx], 3),
            "pos": _round(ts["positions"][idx], 2),
            "unc": _round(ts["target_uncertainty"][idx], 4),
            "goals": json_list(np.asarray(ts["goals"][idx], dtype=int)),
        },
        "unc_vmax": target_color_scale(result),
        "events": {
            "t": [float(e.t) for e in result.events],
            "routes": [[[int(v) for v in r] for r in e.routes] for e in result.events],
            "pos": _round(event_positions(result), 2),
        },
        "maps": _maps(result),
        "plans": {
            "t": float(ts["t"][-1]),
            "clrrt": [None if p is None else _round(p, 2) for p, _ in plans],
            "global": [None if g is None else _round(g, 2) for _, g in plans],
        },
        "colors": [_hex(c) for c in vehicle_colors(n)],
        "luts": {name: _lut(name) for name in ("magma", "viridis", "cool")},
    }


def render_replay_html(result, max_frames: int | None = MAX_FRAMES) -> str:
    """The replay page of ``result`` as one HTML string (data and code inline)."""
    data = json.dumps(replay_data(result, max_frames), separators=(",", ":"), allow_nan=False)
    data = data.replace("<", "\\u003c")  # nothing in the data can close the <script>
    template = resources.files("windward.export").joinpath("replay_template.html")
    page = template.read_text(encoding="utf-8")
    title = f"windward replay: {result.scenario.name} / {result.strategy}, seed {result.seed}"
    title = title.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    return page.replace(_TITLE, title).replace(_PLACEHOLDER, data)


def write_replay_html(result, path: str | Path, max_frames: int | None = MAX_FRAMES) -> Path:
    """Write the replay page of ``result`` to ``path`` (replaced atomically); returns it."""
    return write_atomic(path, render_replay_html(result, max_frames))
