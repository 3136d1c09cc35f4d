"""replay.html in a real browser: Playwright driving Debian's chromium (never a download).

The page of a short mission is loaded from disk; it must fetch nothing but itself,
set ``data-ready`` / ``data-frames`` on its root, advance the time when played,
show the recorded time and mean uncertainty of the frame the slider selects, and
redraw the canvas when any layer is toggled, with no console error. Skipped only
where /usr/bin/chromium is absent outside CI; in CI (``CI`` set) it must run.
The page's data is also checked in Python (decimation, nothing external).
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

import numpy as np
import pytest

from windward import load_scenario
from windward.export import REPLAY_ROOT_ID, write_replay_html
from windward.export.html import replay_data
from windward.sim.mission import run_mission

CHROMIUM = Path("/usr/bin/chromium")
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
        "--disable-background-networking", "--disable-component-update", "--disable-sync"]
LAYERS = ("truth", "cost", "uncertainty", "trails", "plans", "routes", "targets")


@pytest.fixture(scope="module")
def result():
    return run_mission(load_scenario("paper"), "adaptive", seed=0, duration=20.0)


@pytest.fixture(scope="module")
def page_file(result, tmp_path_factory):
    return write_replay_html(result, tmp_path_factory.mktemp("replay") / "replay.html")


@pytest.fixture(scope="module")
def browser():
    if not CHROMIUM.exists():
        if os.environ.get("CI"):
            pytest.fail("/usr/bin/chromium is missing in CI (.ci/run installs it with apt-get)")
        pytest.skip("/usr/bin/chromium is absent (apt-get install chromium); CI runs this")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
        yield b
        b.close()


@pytest.fixture
def page(browser, page_file):
    """The replay loaded from file://, with every request and console error recorded."""
    pg = browser.new_page(viewport={"width": 1000, "height": 820})
    pg.requests, pg.errors = [], []
    pg.on("request", lambda r: pg.requests.append(r.url))
    pg.on("console", lambda m: pg.errors.append(m.text) if m.type == "error" else None)
    pg.on("pageerror", lambda e: pg.errors.append(str(e)))
    pg.goto(page_file.as_uri())
    pg.wait_for_selector(f"#{REPLAY_ROOT_ID}[data-ready=true]", timeout=15_000)
    yield pg
    pg.close()


def keep_canvas(pg) -> None:
    """Keep a copy of the canvas pixels in the page (window.__kept)."""
    pg.evaluate("""() => { const c = document.getElementById('view');
        window.__kept = c.getContext('2d').getImageData(0, 0, c.width, c.height).data.slice(); }""")


def changed_fraction(pg) -> float:
    """The fraction of canvas pixels that differ from the kept copy."""
    return pg.evaluate("""() => { const c = document.getElementById('view');
        const now = c.getContext('2d').getImageData(0, 0, c.width, c.height).data;
        const was = window.__kept; let n = 0;
        for (let p = 0; p < now.length; p += 4) {
            if (now[p] !== was[p] || now[p + 1] !== was[p + 1] || now[p + 2] !== was[p + 2]
                || now[p + 3] !== was[p + 3]) n++;
        }
        return n / (now.length / 4); }""")


def set_frame(pg, k: int) -> None:
    pg.evaluate("(k) => { const s = document.getElementById('slider'); s.value = String(k);"
                " s.dispatchEvent(new Event('input')); }", k)


def test_page_loads_its_own_data_and_fetches_nothing_else(page, page_file, result):
    root = page.locator(f"#{REPLAY_ROOT_ID}")
    assert root.get_attribute("data-ready") == "true"
    assert int(root.get_attribute("data-frames")) == len(result.timeseries["t"])
    assert page.requests == [page_file.as_uri()]
    assert page.text_content("#time") == "0.0"
    assert page.errors == []


def test_play_advances_the_time_and_pause_stops_it(page):
    # 5x: the 20 s replay takes 4 s of wall time, so one late animation frame on a loaded
    # machine cannot carry it to its end (at 20x, 1 s: the pause click then found it
    # stopped at the last frame and restarted it, and the time ran on)
    page.select_option("#speed", "5")
    page.click("#play")
    page.wait_for_function("Number(document.getElementById('time').textContent) >= 2",
                           timeout=10_000)
    page.click("#play")  # pause
    t_paused = float(page.text_content("#time"))
    frame = int(page.eval_on_selector("#slider", "s => s.value"))
    page.wait_for_timeout(400)
    assert float(page.text_content("#time")) == t_paused > 0
    assert int(page.eval_on_selector("#slider", "s => s.value")) == frame > 0
    assert page.text_content("#play") == "Play"
    assert page.errors == []


def test_slider_shows_the_recorded_time_and_mean_uncertainty(page, result):
    ts = result.timeseries
    for k in (0, len(ts["t"]) // 3, len(ts["t"]) - 1):
        set_frame(page, k)
        assert float(page.text_content("#time")) == pytest.approx(ts["t"][k], abs=0.05)
        mean = float(page.text_content("#mean-unc"))
        assert mean == pytest.approx(ts["target_uncertainty"][k].mean(), abs=2e-3)
    assert page.errors == []


@pytest.mark.parametrize("layer", LAYERS)
def test_toggling_a_layer_changes_the_picture(page, result, layer):
    """On the last frame every layer has something to draw (plans exist only there)."""
    set_frame(page, len(result.timeseries["t"]) - 1)
    keep_canvas(page)
    page.click(f"#layer-{layer}")
    changed = changed_fraction(page)
    assert changed > 1e-3, f"toggling {layer} changed {changed:.3%} of the pixels"
    page.click(f"#layer-{layer}")  # and back: the same picture
    assert changed_fraction(page) == 0.0
    assert page.errors == []


def test_screenshot(page, tmp_path):
    set_frame(page, 20)
    out = tmp_path / "replay.png"
    page.screenshot(path=str(out), full_page=True)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert page.errors == []


# --------------------------------------------------------------------------- the data


def test_page_is_self_contained_and_its_data_is_the_result(page_file, result):
    html = page_file.read_text(encoding="utf-8")
    assert not re.search(r"""(src|href)\s*=|https?://|@import|fetch\(|XMLHttpRequest""", html)
    raw = re.search(r'<script type="application/json" id="windward-data">(.*?)</script>', html,
                    re.S).group(1)
    data = json.loads(raw)
    assert data == json.loads(json.dumps(replay_data(result)))
    ts = result.timeseries
    np.testing.assert_allclose(data["frames"]["t"], ts["t"])
    np.testing.assert_allclose(np.reshape(data["frames"]["pos"], ts["positions"].shape),
                               ts["positions"], atol=0.005)
    np.testing.assert_allclose(np.reshape(data["frames"]["unc"], ts["target_uncertainty"].shape),
                               ts["target_uncertainty"], atol=5e-5)


def test_decimation_keeps_first_and_last_frames(result):
    ts = result.timeseries
    data = replay_data(result, max_frames=7)
    t = np.array(data["frames"]["t"])
    assert len(t) == 7 and t[0] == ts["t"][0] and t[-1] == pytest.approx(ts["t"][-1])
    assert np.all(np.diff(t) > 0)
    assert len(data["frames"]["pos"]) == 7 * ts["positions"].shape[1] * 2
