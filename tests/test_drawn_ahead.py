"""Figures built and drawn once before the mission ends, filled after it, are the figures
drawn after it, byte for byte (Fig. 7's SnapshotsCanvas, the GIF's ReplayCanvas).

The oracle is the figure drawn in one go from the result (the way every figure was drawn
before canvases were drawn ahead); the check that the comparison can fail is a canvas
whose layout is not undone before its final draw (constrained layout run again from its
own result lands a pixel off).
"""

from __future__ import annotations

import pytest

from windward.figures.mission import SnapshotsCanvas, write_mission_figure
from windward.figures.replay import DPI, ReplayCanvas, replay_gif

FIG7 = "fig7_snapshots.png"


@pytest.fixture(scope="module")
def sparse():
    """The paper mission (3 vehicles, 10 targets: the adjacency images drawn)."""
    from windward import load_scenario
    from windward.sim.mission import run_mission

    return run_mission(load_scenario("paper", ["mission.record_period_s=0.5"]), "adaptive",
                       seed=0, duration=6.0)


@pytest.fixture(scope="module")
def dense():
    """More than MATRIX_TARGETS targets: the snapshots stacked, no adjacency images."""
    from windward.figures.mission import MATRIX_TARGETS
    from windward.generate import generate_scenario
    from windward.sim.mission import run_mission

    scenario = generate_scenario(3, MATRIX_TARGETS + 10, seed=1)
    return run_mission(scenario, "adaptive", seed=0, duration=2.0)


@pytest.mark.parametrize("which", ["sparse", "dense"])
def test_fig7_drawn_ahead_is_fig7_drawn_after(which, request, tmp_path):
    result = request.getfixturevalue(which)
    after = write_mission_figure(result, FIG7, tmp_path / "after").read_bytes()
    canvas = SnapshotsCanvas(result.scenario, result.grid, rehearsed=True)
    assert canvas.fits(result)
    ahead = write_mission_figure(result, FIG7, tmp_path / "ahead", canvas).read_bytes()
    assert ahead == after


def test_the_comparison_sees_a_layout_left_in_place(sparse, tmp_path):
    """Without undoing the rehearsal's layout the PNG differs: the test above can fail."""
    after = write_mission_figure(sparse, FIG7, tmp_path / "after").read_bytes()
    canvas = SnapshotsCanvas(sparse.scenario, sparse.grid, rehearsed=True)
    canvas.undo_layout = None  # planted: the final draw starts from the rehearsal's layout
    assert write_mission_figure(sparse, FIG7, tmp_path / "kept", canvas).read_bytes() != after


@pytest.mark.parametrize("which", ["sparse", "dense"])
def test_the_gif_drawn_ahead_is_the_gif_drawn_after(which, request, tmp_path):
    result = request.getfixturevalue(which)
    after = replay_gif(result, tmp_path / "after.gif", max_frames=6).read_bytes()
    canvas = ReplayCanvas(result.scenario, result.grid, result.truth_cost_map, DPI,
                          rehearsed=True)
    ahead = replay_gif(result, tmp_path / "ahead.gif", max_frames=6, canvas=canvas)
    assert ahead.read_bytes() == after
    assert not canvas.fits(result)  # laid out once: a second GIF gets a canvas of its own
    again = replay_gif(result, tmp_path / "again.gif", max_frames=6, canvas=canvas)
    assert again.read_bytes() == after


def test_a_canvas_of_another_mission_is_not_filled(sparse, dense, tmp_path):
    """A canvas drawn ahead for another scenario is refused by figure() and passed over by
    the writers (which draw the figure anew, the same file)."""
    canvas = SnapshotsCanvas(dense.scenario, dense.grid, rehearsed=True)
    assert not canvas.fits(sparse)
    with pytest.raises(ValueError, match="not of this canvas"):
        canvas.figure(sparse)
    after = write_mission_figure(sparse, FIG7, tmp_path / "after").read_bytes()
    assert write_mission_figure(sparse, FIG7, tmp_path / "other", canvas).read_bytes() == after
    gif = ReplayCanvas(dense.scenario, dense.grid, dense.truth_cost_map, DPI)
    assert not gif.fits(sparse)
    assert (replay_gif(sparse, tmp_path / "other.gif", max_frames=4, canvas=gif).read_bytes()
            == replay_gif(sparse, tmp_path / "after.gif", max_frames=4).read_bytes())


def test_a_canvas_of_other_panels_is_not_filled(sparse, tmp_path):
    """The same scenario with another number of snapshots (a mission shorter than one step
    records two): the canvas is passed over, the figure drawn anew."""
    canvas = SnapshotsCanvas(sparse.scenario, sparse.grid, len(sparse.snapshots) - 1)
    assert not canvas.fits(sparse)
    after = write_mission_figure(sparse, FIG7, tmp_path / "after").read_bytes()
    assert write_mission_figure(sparse, FIG7, tmp_path / "other", canvas).read_bytes() == after
