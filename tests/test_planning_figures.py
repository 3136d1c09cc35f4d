"""Fig. 5 figure: drawn from a real flight, written as a PNG with the expected artists."""

from windward import load_scenario
from windward.figures import save
from windward.figures.planning import planning_step_figure
from windward.sim.mission import fly_route


def test_planning_step_png(tmp_path):
    s = load_scenario("crossing", ["planning.clrrt.expansions=40", "mission.duration_s=6"])
    flight = fly_route(s, seed=0, record=True)
    fig = planning_step_figure(s, flight, at_time_s=3.0)
    ax = fig.axes[0]
    labels = {line.get_label() for line in ax.get_lines()}
    assert {"global trajectory", "chosen branch", "executed", "route"} <= labels
    out = save(fig, tmp_path / "fig5.png", dpi=110, tight=False)
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
