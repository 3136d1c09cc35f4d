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


def _decoded(path):
    """Every frame of the GIF at ``path`` as RGB, and each frame's duration."""
    im = Image.open(path)
    frames, durations = [], []
    for k in range(im.n_frames):
        im.seek(k)
        frames.append(np.asarray(im.convert("RGB")))
        durations.append(im.info.get("duration"))
    return np.stack(frames), durations


def _synthetic_frames(rng, count=7, shape=(30, 40)):
    """P frames of one 255-colour palette: a background, a moving block (two frames the
    same, a frame with only index 0 changed), as the replay's are."""
    from windward.figures.replay import UNCHANGED

    palette = rng.integers(0, 256, size=(UNCHANGED, 3), dtype=np.uint8)
    base = rng.integers(0, UNCHANGED, size=shape).astype(np.uint8)
    frames = []
    for k in range(count):
        idx = base.copy()
        j = min(k, 3)  # frames 3.. the same block place: identical frames
        idx[5 + j: 12 + j, 4 * j: 4 * j + 9] = (17 * k) % UNCHANGED if k < 4 else 0
        im = Image.fromarray(idx, "P")
        im.putpalette(palette.ravel().tolist())
        frames.append(im)
    return frames


def test_the_gif_writer_decodes_as_pillows_optimized_gif(tmp_path):
    """The oracle: Pillow's own GIF writer with its frame optimisation; the same frames
    decoded (pixels and durations; identical frames merged into one longer frame)."""
    from windward.figures.replay import _write_gif

    frames = _synthetic_frames(np.random.default_rng(4))
    frames[0].save(tmp_path / "pillow.gif", format="GIF", save_all=True,
                   append_images=frames[1:], duration=125, loop=0)
    _write_gif(frames, tmp_path / "ours.gif", 125)
    ours, pillow = _decoded(tmp_path / "ours.gif"), _decoded(tmp_path / "pillow.gif")
    assert ours[1] == pillow[1] and len(ours[1]) < len(frames)
    assert np.array_equal(ours[0], pillow[0])
    # and what they decode to: the frames themselves
    shown = [np.asarray(f.convert("RGB")) for f in frames]
    assert np.array_equal(ours[0][-1], shown[-1]) and np.array_equal(ours[0][1], shown[1])


def test_the_gif_writer_comparison_sees_a_wrong_delta(tmp_path, monkeypatch):
    """Planted: changed pixels marked unchanged too (the frame before shows through where
    the frame is new): the decoded frames differ, the test above can fail."""
    from windward.figures import replay

    frames = _synthetic_frames(np.random.default_rng(4))
    frames[0].save(tmp_path / "pillow.gif", format="GIF", save_all=True,
                   append_images=frames[1:], duration=125, loop=0)
    real_where = np.where
    monkeypatch.setattr(replay.np, "where",
                        lambda c, a, b: real_where(np.ones_like(c), a, b))
    replay._write_gif(frames, tmp_path / "wrong.gif", 125)
    monkeypatch.undo()
    assert not np.array_equal(_decoded(tmp_path / "wrong.gif")[0],
                              _decoded(tmp_path / "pillow.gif")[0])


def test_a_gif_of_identical_frames_lasts_as_long_as_pillows(tmp_path):
    """Every frame the same (a replay where nothing moves): one frame, as long as all of
    them together, as Pillow's own writer merges them (not one frame's duration)."""
    from windward.figures.replay import _write_gif

    frames = _synthetic_frames(np.random.default_rng(4), count=1) * 3
    frames[0].save(tmp_path / "pillow.gif", format="GIF", save_all=True,
                   append_images=frames[1:], duration=125, loop=0)
    _write_gif(frames, tmp_path / "ours.gif", 125)
    ours, pillow = _decoded(tmp_path / "ours.gif"), _decoded(tmp_path / "pillow.gif")
    assert ours[1] == pillow[1] and len(ours[1]) == 1
    assert np.array_equal(ours[0], pillow[0])
