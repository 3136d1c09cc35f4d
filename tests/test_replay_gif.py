"""The replay GIF rendered from one canvas: every frame present, each showing that
frame's state (the blitted artists move), the static background kept."""

from __future__ import annotations

import numpy as np
from PIL import Image

from windward import load_scenario
from windward.figures.mission import replay_gif
from windward.sim.mission import run_mission


def _frames(path):
    im = Image.open(path)
    out = []
    for k in range(im.n_frames):
        im.seek(k)
        out.append(np.asarray(im.convert("RGB")).astype(int))
    return out


def test_replay_frames_follow_the_mission(tmp_path):
    s = load_scenario("paper", ["mission.record_period_s=0.5"])
    result = run_mission(s, "adaptive", seed=0, duration=8.0)
    frames = _frames(replay_gif(result, tmp_path / "r.gif", max_frames=6))
    assert len(frames) == 6
    assert len({f.shape for f in frames}) == 1
    first, last = frames[0], frames[-1]
    changed = np.abs(first - last).sum(axis=-1) > 0
    # the vehicles flew, so some pixels change; the cost map, axes and colour bar stay
    assert changed.mean() > 0.002
    assert changed.mean() < 0.2
    # each frame's title is its own (the title strip differs between consecutive frames)
    top = slice(0, int(0.15 * first.shape[0]))  # the title strip, above the axes
    for a, b in zip(frames, frames[1:], strict=False):
        assert (np.abs(a[top] - b[top]).sum(axis=-1) > 0).any()


def _ink(rgb, background):
    """Bounding box (row0, row1, col0, col1) of the pixels that differ from background."""
    rows, cols = np.nonzero(np.abs(rgb.astype(int) - background.astype(int)).sum(axis=-1) > 60)
    return rows.min(), rows.max(), cols.min(), cols.max()


def test_stamped_title_sits_where_matplotlib_draws_it():
    """The title Pillow stamps on a frame covers the pixels matplotlib's own title of the
    same text covers (same font and size, same anchor), within 2 px on each side."""
    from windward.figures.base import subplots
    from windward.figures.replay import TitleStamp

    text = "paper / adaptive: t = 303.5 s, mean uncertainty 0.23"
    boxes = []
    for stamp in (False, True):
        fig, ax = subplots(figsize=(7, 3.9))
        fig.set_dpi(70)
        ax.imshow(np.zeros((4, 4)), extent=(0, 20, 0, 10))
        title = ax.set_title(" ")
        fig.canvas.draw()
        blank = np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()
        if stamp:
            rgb = TitleStamp(title).stamp(blank, text)
        else:
            fig.set_layout_engine("none")  # the same place: no new layout for the text
            title.set_text(text)
            fig.canvas.draw()
            rgb = np.asarray(fig.canvas.buffer_rgba())[..., :3]
        top = slice(0, int(0.15 * rgb.shape[0]))
        boxes.append(_ink(rgb[top], blank[top]))
    np.testing.assert_allclose(boxes[1], boxes[0], atol=2)
