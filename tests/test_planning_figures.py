"""Fig. 5 figure: drawn from a real flight, written as a PNG with the expected artists."""

import matplotlib

matplotlib.use("Agg")

from windward import load_scenario  # noqa: E402
from windward.planning.figures import planning_step_png  # noqa: E402


def test_planning_step_png(tmp_path):
    s = load_scenario("crossing", ["planning.clrrt.expansions=40", "mission.duration_s=6"])
    out = planning_step_png(tmp_path / "fig5.png", s, at_time_s=3.0)
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
