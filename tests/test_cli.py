"""The ``windward`` command: exit codes, one-line errors, no tracebacks."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from scipy import stats

from windward.cli import main

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


def run_cli(*args: str, cwd=None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "windward.cli", *args],
        capture_output=True, text=True, cwd=cwd, timeout=300,
    )


def assert_one_line_error(proc: subprocess.CompletedProcess, *fragments: str) -> None:
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    for f in fragments:
        assert f in lines[0], lines[0]


def test_validate_bundled_ok(capsys):
    for name in ("paper", "paper-center3x", "crossing"):
        assert main(["validate", name]) == 0
        out = capsys.readouterr().out.strip()
        assert out.startswith("ok:") and name in out and len(out.splitlines()) == 1


BAD_SETS = [
    (["--set", "vehicle.mass_kg=-1"], "vehicle.mass_kg"),
    (["--set", "vehicle.inertia_kgm2=0"], "vehicle.inertia_kgm2"),
    (["--set", "mission.duration_s=-5"], "mission.duration_s"),
    (["--set", "mission.duration_s=.nan"], "mission.duration_s"),
    (["--set", "vehicle.kp=.inf"], "vehicle.kp"),
    (["--set", "vehicle.kR=0.01"], "vehicle.kR"),
    (["--set", "world.colour=red"], "world.colour"),
    (["--set", "field.components.1.bogus=1"], "field.components.1.bogus"),
    (["--set", "vehicle.mass_kg=heavy"], "vehicle.mass_kg"),
    (["--set", "targets.0.position=[50, 2]"], "targets.0.position"),
    (["--set", "targets.0.position=[5.5, 1]"], "targets.0.position"),
    (["--set", "team.starts.1=[5.5, 1]"], "team.starts.1"),
    (["--set", "routing.k_nearest=10"], "routing.k_nearest"),
    (["--set", "team.starts=[[1,1],[2,2],[3,3],[4,4],[1,9],[2,9],[3,9],[4,9],[6,9],[7,9],[8,9]]"],
     "team.starts"),
    (["--set", "tour=[0, 0, 1]"], "tour"),
    (["--set", "no_equals_sign"], "--set"),
    (["--set", "mission.seed=true"], "mission.seed"),
    (["--set", "planning.clrrt.expansions=2.5"], "planning.clrrt.expansions"),
    (["--set", "team.starts.7=[1, 1]"], "team.starts.7"),
]


@pytest.mark.parametrize(("extra", "field"), BAD_SETS)
def test_validate_bad_overrides_exit_2_one_line(extra, field, capsys):
    assert main(["validate", "paper", *extra]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1
    assert field in err[0]


def test_validate_bad_files(tmp_path, capsys):
    cases = {
        "empty.yaml": "",
        "list.yaml": "- 1\n- 2\n",
        "scalar.yaml": "42\n",
        "broken.yaml": "world: [\n",
    }
    for name, text in cases.items():
        p = tmp_path / name
        p.write_text(text)
        assert main(["validate", str(p)]) == 2, name
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1, (name, err)
    assert main(["validate", str(tmp_path / "missing.yaml")]) == 2
    assert main(["validate", str(tmp_path)]) == 2
    bomb = "a: &a [x, x, x, x, x, x, x, x, x]\n"
    for k in "bcdefghij":
        prev = chr(ord(k) - 1)
        bomb += f"{k}: &{k} [*{prev}, *{prev}, *{prev}, *{prev}, *{prev}, *{prev}, *{prev}]\n"
    (tmp_path / "bomb.yaml").write_text(bomb)
    assert main(["validate", str(tmp_path / "bomb.yaml")]) == 2
    assert "alias" in capsys.readouterr().err


def test_validate_in_subprocess_has_no_traceback(tmp_path):
    proc = run_cli("validate", "paper", "--set", "vehicle.mass_kg=0")
    assert_one_line_error(proc, "vehicle.mass_kg")


def test_schema_is_json_schema(capsys):
    assert main(["schema"]) == 0
    schema = json.loads(capsys.readouterr().out)
    assert schema["type"] == "object"
    assert {"world", "field", "belief", "vehicle", "team", "targets"} <= set(schema["properties"])


def test_help_for_every_command(capsys):
    # one through ``python -m windward.cli`` (the exit status of the process), the rest
    # in this process: argparse's --help is the same SystemExit(0) and stdout here
    proc = run_cli("run", "--help")
    assert proc.returncode == 0
    assert "usage: windward" in proc.stdout
    for cmd in ("compare", "paper", "validate", "schema", "show"):
        with pytest.raises(SystemExit) as exit_:
            main([cmd, "--help"])
        assert exit_.value.code == 0
        assert "usage: windward" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("args", "fragment"),
    [
        (["run", "paper", "--strategy", "greedy"], "--strategy"),
        (["run", "paper", "--set", "mission.dt_s=zero"], "mission.dt_s"),
        (["run", "paper", "--duration", "-3"], "--duration"),
        (["compare", "paper", "--strategies", "adaptive,bogus"], "--strategies"),
        (["compare", "paper", "--seeds", "9-1"], "--seeds"),
        (["compare", "paper", "--seeds", "0-1", "--workers", "0"], "--workers"),
    ],
)
def test_run_and_compare_bad_input(args, fragment, capsys):
    assert main(args) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and fragment in err[0]


def test_run_refuses_non_empty_out(tmp_path, capsys):
    (tmp_path / "keep.txt").write_text("precious")
    assert main(["run", "crossing", "--duration", "1", "--out", str(tmp_path)]) == 2
    assert "--out" in capsys.readouterr().err
    assert (tmp_path / "keep.txt").read_text() == "precious"


def test_run_unwritable_out(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert main(["run", "crossing", "--duration", "1", "--out", str(blocker / "run")]) == 2
    assert "--out" in capsys.readouterr().err


def test_run_crossing_writes_run_dir(tmp_path, capsys):
    out = tmp_path / "crossing-run"
    assert main(["run", "crossing", "--seed", "2", "--duration", "3", "--no-figures",
                 "--out", str(out)]) == 0
    assert "wrote" in capsys.readouterr().out
    summary = json.loads((out / "summary.json").read_text())
    for key in ("mean_tracking_error", "collisions", "fallbacks", "sim_time_s", "wall_time_s"):
        assert key in summary
    assert summary["seed"] == 2 and summary["sim_time_s"] == pytest.approx(3.0)
    assert not list(tmp_path.glob(".*partial*"))


# --------------------------------------------------------------------------- figures


def png_pixels(path) -> np.ndarray:
    """Decode the PNG at ``path`` with Pillow (not matplotlib, which wrote it) as (H, W, 3).

    Fails if the file is not a complete, valid PNG.
    """
    data = path.read_bytes()
    assert data[:8] == PNG_MAGIC, path
    with Image.open(path) as im:
        im.verify()  # checksums of every chunk: a truncated file fails here
    with Image.open(path) as im:
        assert im.format == "PNG"
        return np.asarray(im.convert("RGB"))


def assert_drawn(path) -> np.ndarray:
    """``path`` is a valid PNG of a real figure: a few hundred pixels across, and not a blank
    or near-blank canvas (an empty matplotlib axes inks ~2 % of the pixels in 2 colours)."""
    px = png_pixels(path)
    h, w, _ = px.shape
    assert h >= 300 and w >= 300, px.shape
    inked = np.any(px < 235, axis=-1).mean()  # not white or the palest grey
    colours = len(np.unique(px.reshape(-1, 3), axis=0))
    assert inked >= 0.05, f"{path.name}: only {inked:.1%} of the pixels are drawn"
    assert colours >= 100, f"{path.name}: only {colours} colours"
    return px


def assert_has_a_curve(path) -> None:
    """A comparison figure draws its curves: some strategy's line colour (matplotlib's first
    three cycle colours) covers a line's length of pixels, not just a legend handle (~30 px).
    Which colour is not checked: on a 2-3 s mission the strategies' curves coincide and the
    last one drawn hides the others."""
    px = png_pixels(path).astype(int)
    counts = [
        int(np.count_nonzero(np.abs(px - rgb).max(axis=-1) <= 8))
        for rgb in ([0x1F, 0x77, 0xB4], [0xFF, 0x7F, 0x0E], [0x2C, 0xA0, 0x2C])
    ]
    assert max(counts) >= 300, f"{path.name}: no curve drawn (pixels per colour {counts})"


@pytest.mark.parametrize("what", ["scenario", "graph", "plan"])
def test_show_every_what_writes_a_figure(what, tmp_path, monkeypatch, capsys):
    # no --out: the default name is NAME-WHAT.png in the working directory
    monkeypatch.chdir(tmp_path)
    assert main(["show", "crossing", "--what", what]) == 0
    out = tmp_path / f"crossing-{what}.png"
    assert capsys.readouterr().out.strip() == f"wrote {out.name}"
    assert_drawn(out)


def test_show_figures_differ_by_what(tmp_path):
    # each --what draws its own figure, not the same one under three names
    pix = {}
    for what in ("scenario", "graph"):
        out = tmp_path / f"{what}.png"
        assert main(["show", "crossing", "--what", what, "--out", str(out)]) == 0
        pix[what] = png_pixels(out)
    assert pix["scenario"].shape != pix["graph"].shape or np.any(
        pix["scenario"] != pix["graph"])


def test_show_routing_demo(tmp_path, capsys):
    out = tmp_path / "sub" / "demo.png"
    out.parent.mkdir()
    assert main(["show", "routing-demo", "--out", str(out)]) == 0
    assert capsys.readouterr().out.strip() == f"wrote {out}"
    assert_drawn(out)


def test_show_out_is_a_directory(tmp_path, capsys):
    assert main(["show", "crossing", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--out" in err[0] and "directory" in err[0]


# --------------------------------------------------------------------------- compare, paper


def _runs(comparison_json) -> dict[tuple[str, int], dict]:
    """The per-run summaries of a comparison.json by (strategy, seed)."""
    runs = json.loads(comparison_json.read_text())["runs"]
    by_key = {(r["strategy"], r["seed"]): r for r in runs}
    assert len(by_key) == len(runs), "a (strategy, seed) ran twice"
    return by_key


def _t_interval(values) -> tuple[float, float, float]:
    """Mean and 95 % Student-t interval, from SciPy (the oracle of the CLI's tables)."""
    x = np.asarray(values, float)
    lo, hi = stats.t.interval(0.95, len(x) - 1, loc=x.mean(), scale=stats.sem(x))
    return float(x.mean()), float(lo), float(hi)


def test_compare_two_strategies_two_seeds(tmp_path):
    out = tmp_path / "cmp"
    proc = run_cli("compare", "crossing", "--strategies", "adaptive,random", "--seeds", "0-1",
                   "--duration", "3", "--workers", "1", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    runs = _runs(out / "comparison.json")
    assert set(runs) == {(s, k) for s in ("adaptive", "random") for k in (0, 1)}
    for r in runs.values():
        assert r["scenario"] == "crossing" and r["sim_time_s"] == pytest.approx(3.0)
    table = json.loads((out / "comparison.json").read_text())["table"]
    assert set(table) == {"adaptive", "random"}
    lines = proc.stdout.splitlines()
    assert "Scenario `crossing`, 2 seeds" in lines[0]
    assert "| metric | adaptive | random |" in lines
    assert lines[-1] == f"wrote {out}/comparison.png, comparison.md, comparison.json"
    # the table's numbers are the seeds' means and t intervals of the per-run summaries
    for s in ("adaptive", "random"):
        for metric, v in table[s].items():
            # n counts the finite values the interval is taken over: both runs, or none
            # (one vehicle has no separation: inf in both runs, mean n/a)
            finite = [runs[(s, k)][metric] is not None for k in (0, 1)]
            assert v["n"] == (2 if all(finite) else 0), (s, metric)
            assert (v["mean"] is None) == (v["n"] == 0), (s, metric)
        x = [runs[(s, k)]["mean_tracking_error"] for k in (0, 1)]
        assert x[0] != x[1], "the seeds must differ for the interval to be checked"
        m, lo, hi = _t_interval(x)
        v = table[s]["mean_tracking_error"]
        assert (v["mean"], v["ci_low"], v["ci_high"]) == pytest.approx((m, lo, hi))
        col = ["adaptive", "random"].index(s)
        row = next(ln for ln in lines if ln.startswith("| mean_tracking_error |"))
        assert row.split(" | ")[1 + col].strip(" |") == f"{m:.3g} [{lo:.3g}, {hi:.3g}]"
    assert (out / "comparison.md").read_text() in proc.stdout
    assert_drawn(out / "comparison.png")
    assert_has_a_curve(out / "comparison.png")
    # a second run into the same directory refuses before running anything
    again = run_cli("compare", "crossing", "--strategies", "adaptive", "--seeds", "0-1",
                    "--duration", "3", "--out", str(out))
    assert_one_line_error(again, "--out")


def test_paper_tiny(tmp_path):
    out = tmp_path / "paper"
    proc = run_cli("paper", "--seeds", "0-1", "--duration", "2", "--workers", "1",
                   "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    res = json.loads((out / "paper_results.json").read_text())
    # one verdict line per claim, the same verdict as the results file; (b) is worded
    # consistent / not consistent with the paper's 31 %
    verdicts = {}
    for line in proc.stdout.splitlines()[:-1]:
        key, rest = line.split(": ", 1)
        verdicts[key] = rest
    assert {k: v.startswith("met ") for k, v in verdicts.items() if k != "b_centre_vertex"} == {
        k: res[k]["met"] for k in ("a_uncertainty", "c_edge_cost_error", "d_separation")}
    assert verdicts["b_centre_vertex"] == res["b_centre_vertex"]["wording"]
    assert proc.stdout.splitlines()[-1] == f"wrote {out}/report.md and paper_results.json"
    # every (strategy, seed) of both scenarios ran for the requested 2 s
    paper = _runs(out / "paper" / "comparison.json")
    c3 = _runs(out / "paper-center3x" / "comparison.json")
    off = _runs(out / "paper-separation0" / "comparison.json")
    assert set(paper) == {(s, k) for s in ("adaptive", "tour", "random") for k in (0, 1)}
    assert set(c3) == set(off) == {(s, k) for s in ("adaptive", "tour") for k in (0, 1)}
    for r in [*paper.values(), *c3.values(), *off.values()]:
        assert r["sim_time_s"] == pytest.approx(2.0)
    # a figure of the report recomputed from the runs' summaries
    ratio = [paper[("adaptive", k)]["mean_target_uncertainty"]
             / paper[("random", k)]["mean_target_uncertainty"] for k in (0, 1)]
    a = res["a_uncertainty"]["metrics"]["mean_target_uncertainty"]
    assert a["adaptive_vs_random"]["ratio"]["mean"] == pytest.approx(np.mean(ratio))
    # the margin-off runs are the ones (d) reads
    low = min(off[("adaptive", k)]["min_vehicle_separation"] for k in (0, 1))
    assert res["d_separation"]["min_separation_adaptive_margin_off"] == pytest.approx(low)
    assert "2 seeds per strategy and scenario" in (out / "report.md").read_text()
    for fig in ("fig9_paper.png", "fig9_center3x_centre_vertex.png",
                "paper/comparison.png", "paper-center3x/comparison.png"):
        assert_drawn(out / fig)
        assert_has_a_curve(out / fig)


def test_paper_needs_two_seeds(tmp_path):
    proc = run_cli("paper", "--seeds", "1", "--duration", "2", "--out", str(tmp_path / "p"))
    assert_one_line_error(proc, "--seeds")
    assert not (tmp_path / "p").exists()


# --------------------------------------------------------------------------- interruption, errors


def test_ctrl_c_exits_130_without_traceback(tmp_path):
    out = tmp_path / "run"
    # -v logs the first routing event on stderr once the mission loop is running: wait for it
    # rather than sleeping; 3000 s of simulation cannot finish before the signal lands
    proc = subprocess.Popen(
        [sys.executable, "-m", "windward.cli", "-v", "run", "paper", "--duration", "3000",
         "--no-figures", "--out", str(out)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        # as in a terminal: a child inherits an ignored SIGINT (a background job of a
        # script, or a test process that left it ignored) and Python keeps the ignore
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    try:
        seen = []
        for line in proc.stderr:
            seen.append(line)
            if "routing #1" in line:
                break
        else:
            pytest.fail(f"the mission never started: {''.join(seen)}")
        proc.send_signal(signal.SIGINT)
        stdout, stderr = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 130, stderr
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr
    assert stderr.strip().splitlines()[-1] == "windward run: interrupted"
    assert stdout == ""
    assert not out.exists(), "an interrupted run must not leave a run directory"
    assert not list(tmp_path.glob("*partial*")) and not list(tmp_path.glob(".*"))


def test_library_exception_is_one_line_without_traceback(tmp_path, monkeypatch, capsys):
    from windward.sim.mission import Mission

    def fail(self, *args, **kwargs):
        raise RuntimeError("CL-RRT tree exhausted at t = 1.00 s")

    monkeypatch.setattr(Mission, "run", fail)
    code = main(["run", "crossing", "--duration", "1", "--no-figures",
                 "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert code not in (0, 130)
    assert "Traceback" not in err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "CL-RRT tree exhausted at t = 1.00 s" in lines[0]
    assert lines[0].startswith("windward run: ")


@pytest.mark.parametrize(
    "args",
    [
        ["run", "crossing", "--seed", "-1", "--duration", "1", "--no-figures"],
        ["show", "crossing", "--what", "plan", "--seed", "-1"],
    ],
)
def test_negative_seed_is_bad_input(args, tmp_path):
    proc = run_cli(*args, "--out", str(tmp_path / "out.png" if args[0] == "show"
                                      else tmp_path / "run"), cwd=tmp_path)
    assert_one_line_error(proc, "--seed")


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux's /proc")
@pytest.mark.parametrize("args", [
    ("generate", "--vehicles", "3", "--targets", "10", "--out", "/proc/windward.yaml"),
    ("show", "paper", "--out", "/proc/windward.png"),
    ("show", "routing-demo", "--out", "/proc/windward.png"),
])
def test_out_file_that_cannot_be_written_is_bad_input(args):
    """/proc is a real folder that holds no new files: the write fails in the OS, and
    that is the user's --out, one line naming the file they gave (not its temporary
    name), exit 2."""
    proc = run_cli(*args)
    assert_one_line_error(proc, "--out: cannot write", args[-1])
    assert ".tmp" not in proc.stderr
