"""The routing figures render (Fig. 4, Fig. 6(c)(d)) into files and into given Axes."""

from __future__ import annotations

import numpy as np

from windward import load_scenario
from windward.figures import subplots
from windward.figures.routing import lattice_graph, navigation_graph_figure, routing_demo_figure


def test_figures_write_pngs(tmp_path):
    demo = routing_demo_figure(tmp_path / "demo.png")
    nav = navigation_graph_figure(tmp_path / "nav.png", load_scenario("paper"))
    for p in (demo, nav):
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["demo.png", "nav.png"]  # no temp left


def test_figures_draw_into_axes():
    _, axes = subplots(1, 6, figsize=(12, 2))
    assert routing_demo_figure(axes[:4]) is None
    assert navigation_graph_figure(axes[4:], load_scenario("crossing")) is None
    assert len(axes[5].images) == 1


def test_lattice_graph_is_a_4_neighbour_grid():
    pos, A = lattice_graph(3, 4)
    degree = (np.isfinite(A) & ~np.eye(12, dtype=bool)).sum(axis=1)
    assert sorted(degree.tolist()) == [2] * 4 + [3] * 6 + [4] * 2
