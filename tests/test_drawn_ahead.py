"""Figures built and drawn once before the mission ends, filled after it, are the figures
drawn after it, byte for byte (Fig. 7's SnapshotsCanvas, the GIF's ReplayCanvas).

The oracle is the figure drawn in one go from the result (the way every figure was drawn
before canvases were drawn ahead); the check that the comparison can fail is a canvas
whose layout is not undone before its final draw (constrained layout run again from its
own result lands a pixel off). A canvas drawn with the titles and colour scale the result
has keeps the rehearsal's layout (no layout after the mission): the same bytes; one drawn
with another scale or other titles is laid out again: the same bytes; a rehearsal that
kept its layout without comparing the colour bar's room is seen (planted).
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from windward.figures import base, replay
from windward.figures.base import new_figure, rehearse, target_color_scale
from windward.figures.mission import FRAMES, PlotFrame, SnapshotsCanvas, write_mission_figure
from windward.figures.replay import DPI, ReplayCanvas, replay_gif

FIG7 = "fig7_snapshots.png"


@pytest.fixture(scope="module")
def sparse():
    """The paper mission (3 vehicles, 10 targets: the adjacency images drawn)."""
    from windward import load_scenario
    from windward.sim.mission import run_mission

    return run_mission(load_scenario("paper", ["mission.record_period_s=0.5",
                                               "mission.duration_s=6"]), "adaptive", seed=0)


@pytest.fixture(scope="module")
def dense():
    """More than MATRIX_TARGETS targets: the snapshots stacked, no adjacency images."""
    from windward.figures.mission import MATRIX_TARGETS
    from windward.generate import generate_scenario
    from windward.scenario import apply_overrides
    from windward.sim.mission import run_mission

    scenario = generate_scenario(3, MATRIX_TARGETS + 10, seed=1)
    return run_mission(apply_overrides(scenario, ["mission.duration_s=2"]), "adaptive", seed=0)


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
    canvas.rehearsal = None  # planted: the final draw starts from the rehearsal's layout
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


def _early(result, **changed):
    """What the mission knew before it ran (``changed``: another guess)."""
    parts = dict(strategy=result.strategy, seed=result.seed,
                 truth_cost_map=result.truth_cost_map,
                 truth_target_edges=result.truth_target_edges)
    return SimpleNamespace(**{**parts, **changed})


def _fig7_ahead(result, path, expected):
    canvas = SnapshotsCanvas(result.scenario, result.grid, rehearsed=True, expected=expected)
    return write_mission_figure(result, FIG7, path, canvas).read_bytes(), canvas.replayed


@pytest.mark.parametrize("which", ["sparse", "dense"])
def test_fig7_keeps_the_rehearsed_layout_when_it_is_the_layout(which, request, tmp_path):
    """Guessed right (the titles, and the colour scale: here the result's own), Fig. 7 is
    not laid out after the mission: the same bytes."""
    result = request.getfixturevalue(which)
    after = write_mission_figure(result, FIG7, tmp_path / "after").read_bytes()
    snaps = result.snapshots
    vmax = max(result.truth_cost_map.max(), *(s.cost_map.max() for s in snaps))
    amax = max(s.target_edges[np.isfinite(s.target_edges)].max() for s in snaps)
    right = _early(result, truth_cost_map=np.array([vmax]), truth_target_edges=np.array([amax]))
    ahead, replayed = _fig7_ahead(result, tmp_path / "ahead", right)
    assert replayed
    assert ahead == after


@pytest.mark.parametrize("guess", [{"seed": 99}, {"strategy": "tour"}, "scale x 100"])
def test_fig7_is_laid_out_again_when_the_guess_is_wrong(sparse, guess, tmp_path):
    """Other titles or a colour scale whose tick labels take other room: laid out again,
    the same bytes (and with a planted rehearsal that keeps its layout regardless, not)."""
    if guess == "scale x 100":
        guess = {"truth_target_edges": sparse.truth_target_edges * 100}
    after = write_mission_figure(sparse, FIG7, tmp_path / "after").read_bytes()
    ahead, replayed = _fig7_ahead(sparse, tmp_path / "ahead", _early(sparse, **guess))
    assert not replayed
    assert ahead == after


def test_the_comparison_sees_a_layout_kept_for_another_scale(sparse, tmp_path, monkeypatch):
    """Planted: a rehearsal that keeps its layout without comparing the colour bar's room
    (as if every tick label took the same): the PNG differs, the test above can fail."""
    after = write_mission_figure(sparse, FIG7, tmp_path / "after").read_bytes()
    monkeypatch.setattr(base, "_edges_at", lambda ax, across, o, a, r: None)
    monkeypatch.setattr(base, "_edges", lambda bbox, across: None)
    wrong = _early(sparse, truth_target_edges=sparse.truth_target_edges * 100)
    ahead, replayed = _fig7_ahead(sparse, tmp_path / "ahead", wrong)
    assert replayed and ahead != after


@pytest.mark.parametrize("scale", ["the result's", 100.0])
def test_the_gif_keeps_the_rehearsed_layout_when_it_is_the_layout(sparse, scale, tmp_path,
                                                                  monkeypatch):
    after = replay_gif(sparse, tmp_path / "after.gif", max_frames=6).read_bytes()
    guess = target_color_scale(sparse) if scale == "the result's" else scale
    monkeypatch.setattr(replay, "expected_color_scale", lambda scenario: guess)
    canvas = ReplayCanvas(sparse.scenario, sparse.grid, sparse.truth_cost_map, DPI,
                          rehearsed=True)
    ahead = replay_gif(sparse, tmp_path / "ahead.gif", max_frames=6, canvas=canvas)
    assert canvas.replayed == (scale == "the result's")
    assert ahead.read_bytes() == after


def _bar_figure(vmax, title="t = 0 s"):
    fig = new_figure((4, 3))
    ax = fig.subplots()
    im = ax.imshow(np.linspace(0, 1, 12).reshape(3, 4), vmin=0.0, vmax=vmax)
    bar = fig.colorbar(im, ax=ax, label="scale", shrink=0.8)
    ax.set_title(title)
    return fig, im, bar


def _pixels(fig):
    fig.set_dpi(base.DPI)
    fig.canvas.draw()
    return np.asarray(fig.canvas.buffer_rgba()).copy()


def test_a_rehearsal_kept_or_undone_draws_the_fresh_figure():
    """A colour bar rehearsed at one scale, filled with others: the pixels of a figure
    drawn fresh at that scale, whether the layout was kept (the same room) or not."""
    kept = {}
    for final in (0.3, 1.0, 1.3, 1.9, 2.0, 2.1, 3.0, 10.0, 99.0, 1000.0):
        fresh, _, _ = _bar_figure(final)
        fig, im, bar = _bar_figure(2.0)
        rehearsal = rehearse(fig, base.DPI, watch=[bar])
        im.set_clim(0.0, final)
        kept[final] = rehearsal.restore()
        assert np.array_equal(_pixels(fig), _pixels(fresh)), final
    assert kept[2.0] and not kept[1000.0], kept


def test_a_rehearsal_with_another_title_is_laid_out_again():
    fresh, _, _ = _bar_figure(2.0, "t = 300 s")
    fig, _, bar = _bar_figure(2.0)
    rehearsal = rehearse(fig, base.DPI, watch=[bar])
    fig.axes[0].set_title("t = 300 s")
    assert not rehearsal.restore()
    assert np.array_equal(_pixels(fig), _pixels(fresh))


@pytest.mark.parametrize("name", list(FRAMES))
@pytest.mark.parametrize("which", ["sparse", "dense"])
def test_a_time_series_drawn_in_its_frame_ahead_is_the_figure_drawn_after(name, which,
                                                                          request, tmp_path):
    result = request.getfixturevalue(which)
    after = write_mission_figure(result, name, tmp_path / "after").read_bytes()
    frame = PlotFrame(name, rehearsed=True)
    assert write_mission_figure(result, name, tmp_path / "ahead", frame).read_bytes() == after
    assert not frame.fits(result)  # used once: a second figure gets a frame of its own
    with pytest.raises(ValueError, match="filled already"):
        frame.take()
    assert write_mission_figure(result, name, tmp_path / "again", frame).read_bytes() == after


def test_the_comparison_sees_a_frame_drawn_ahead_that_changes_the_figure(sparse, tmp_path):
    """Planted: a frame whose empty draw fixed its limits (autoscaling off, as a draw
    ahead must not leave it): the PNG differs, the test above can fail."""
    name = "fig9_uncertainty.png"
    after = write_mission_figure(sparse, name, tmp_path / "after").read_bytes()
    frame = PlotFrame(name, rehearsed=True)
    frame.ax.set_autoscale_on(False)
    assert write_mission_figure(sparse, name, tmp_path / "kept", frame).read_bytes() != after
