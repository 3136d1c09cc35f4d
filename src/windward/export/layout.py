"""The Foxglove layout that opens a windward ``log.mcap`` (``docs/foxglove-layout.json``).

Built with the Foxglove SDK's layout types (``foxglove.layouts``): a 3D panel in
2-D (top-down) view of the ``world`` frame showing the vehicles, trails, targets,
goals, routes, final plans, obstacles and the belief's cost map (the true cost map
and the uncertainty map are there, hidden: tick them in the panel's topic list),
beside plots of the per-tick metrics (mean target uncertainty, vehicle separation,
tracking error, edge cost error of the latest routing event; Figs. 8-10) and the
raw routing events. Regenerate the file with ``python -m windward.export.layout``.
"""

from __future__ import annotations

import foxglove.layouts as fl

from windward.export.mcap import TOPICS

__all__ = ["foxglove_layout"]

COST_MAX_N = 2.5  # colour scale of the cost maps, N (the paper scenario's jet strength)
UNCERTAINTY_MAX_N2 = 2.0  # colour scale of the uncertainty map, N^2 (prior trace)


def _grid(visible: bool, field: str, vmax: float) -> fl.BaseRendererGridTopicSettings:
    return fl.BaseRendererGridTopicSettings(
        visible=visible, color_mode="colormap", color_map="turbo", color_field=field,
        min_value=0.0, max_value=vmax, draw_behind=True, explicit_alpha=0.9,
    )


def _plot(title: str, series: list[tuple[str, str]]) -> fl.PlotPanel:
    return fl.PlotPanel(title=title, config=fl.PlotConfig(
        paths=[fl.PlotSeries(value=f"{TOPICS['metrics']}.{field}", label=label, enabled=True,
                             timestamp_method="receiveTime") for field, label in series],
        show_legend=True, legend_display="top", is_synced=True, x_axis_val="timestamp",
    ))


def foxglove_layout() -> str:
    """The layout as JSON text (Foxglove's layout file format, version 1)."""
    scene = ("vehicles", "trails", "targets", "goals", "routes", "plans", "obstacles")
    topics = {TOPICS[k]: fl.BaseRendererSceneUpdateTopicSettings(visible=True) for k in scene}
    topics[TOPICS["cost_map"]] = _grid(True, "cost_N", COST_MAX_N)
    topics[TOPICS["truth_cost_map"]] = _grid(False, "cost_N", COST_MAX_N)
    topics[TOPICS["uncertainty_map"]] = _grid(False, "trace_sigma_d_N2", UNCERTAINTY_MAX_N2)
    three_d = fl.ThreeDeePanel(title="windward: y-z plane", config=fl.ThreeDeeConfig(
        follow_tf="world", topics=topics,
        camera_state=fl.ThreeDeeCameraState(perspective=False, distance=26.0,
                                            target=(10.0, 5.0, 0.0), phi=0.0),
    ))
    plots = fl.SplitContainer(direction="column", items=[
        fl.SplitItem(content=_plot("target uncertainty (N^2)", [
            ("mean_target_uncertainty", "mean trace(Sigma_D)")])),
        fl.SplitItem(content=_plot("separation and tracking (m)", [
            ("min_separation", "min vehicle separation"),
            ("tracking_error[:]", "tracking error")])),
        fl.SplitItem(content=_plot("edge cost error (latest routing event)", [
            ("edge_cost_error", "edge cost error")])),
        fl.SplitItem(content=fl.RawMessagesPanel(
            title="routing events",
            config=fl.RawMessagesConfig(topic_path=TOPICS["routing_events"]))),
    ])
    layout = fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=2, content=three_d), fl.SplitItem(proportion=1, content=plots),
    ]))
    return layout.to_json()


if __name__ == "__main__":  # regenerate docs/foxglove-layout.json
    import json
    import sys

    sys.stdout.write(json.dumps(json.loads(foxglove_layout()), indent=2) + "\n")
