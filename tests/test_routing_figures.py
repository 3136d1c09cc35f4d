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


def test_draw_graph_draws_each_pair_once_two_way_solid_one_way_dashed():
    """Against a loop over the matrix: a pair joined both ways is one solid segment, a
    one-way edge one dashed segment, no edge is lost or doubled."""
    from matplotlib.collections import LineCollection

    from windward.figures.routing import draw_graph

    rng = np.random.default_rng(3)
    m = 12
    pts = rng.uniform(0, 10, (m, 2))
    A = np.where(rng.random((m, m)) < 0.35, rng.uniform(1, 5, (m, m)), np.inf)
    A[2, 7], A[7, 2] = 1.0, 2.0  # surely one two-way pair
    A[4, 9], A[9, 4] = 1.0, np.inf  # and one one-way edge
    np.fill_diagonal(A, 0.0)
    want = {"solid": set(), "dashed": set()}
    for i in range(m):
        for j in range(m):
            if i != j and np.isfinite(A[i, j]):
                kind = "solid" if np.isfinite(A[j, i]) else "dashed"
                want[kind].add(frozenset({i, j}) if kind == "solid" else (i, j))
    _, ax = subplots(figsize=(3, 3))
    draw_graph(ax, pts, A)
    got = {"solid": [], "dashed": []}
    for coll in ax.collections:
        assert isinstance(coll, LineCollection)
        offset, dashes = coll.get_linestyle()[0]
        kind = "solid" if dashes is None else "dashed"
        for seg in coll.get_segments():
            (i,), (j,) = (np.flatnonzero(np.all(np.isclose(pts, p), axis=1)) for p in seg)
            got[kind].append(frozenset({i, j}) if kind == "solid" else (i, j))
    assert sorted(map(sorted, got["solid"])) == sorted(map(sorted, want["solid"]))
    assert sorted(got["dashed"]) == sorted(want["dashed"])
