"""The ``windward`` command: exit codes, one-line errors, no tracebacks."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from windward.cli import main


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


def test_show_writes_png(tmp_path):
    out = tmp_path / "fig.png"
    assert main(["show", "paper", "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_help_for_every_command():
    for cmd in ("run", "compare", "paper", "validate", "schema", "show"):
        proc = run_cli(cmd, "--help")
        assert proc.returncode == 0
        assert "usage: windward" in proc.stdout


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
