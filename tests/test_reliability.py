"""Reliability contract of issue 12: files, names, CLI numbers, ranges, budgets,
reachability, the record, write failures and non-finite states.

Each "example found" of the issue is a test here (named after it); each class of
bad input has a test beside it. Oracles: the OS (``stat``, real devices, pipes,
symlinks), PyYAML's composer (line numbers), an independent flood fill for
reachability, and a second run of the recorded scenario for the record.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from windward.scenario import ScenarioError, load_scenario

PY = [sys.executable, "-m", "windward.cli"]


def run_cli(*args: str, cwd=None, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([*PY, *args], capture_output=True, text=True, cwd=cwd,
                          timeout=timeout)


def one_line(proc: subprocess.CompletedProcess, code: int = 2, *fragments: str) -> str:
    assert proc.returncode == code, (proc.returncode, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    for f in fragments:
        assert f in lines[0], lines[0]
    return lines[0]


def rejected(path: str, *args, **kwargs) -> ScenarioError:
    """``load_scenario(*args)`` raises a one-line ScenarioError at field ``path``."""
    with pytest.raises(ScenarioError) as info:
        load_scenario(*args, **kwargs)
    err = info.value
    assert err.path == path, f"expected {path!r}, got {err.path!r}: {err}"
    assert "\n" not in str(err)
    return err


# --------------------------------------------------------------------------- 5. files


def test_example_validate_dev_zero_is_refused_at_once():
    """``windward validate /dev/zero`` used to read until MemoryError."""
    proc = run_cli("validate", "/dev/zero", timeout=30)
    one_line(proc, 2, "/dev/zero", "character device")


@pytest.mark.parametrize("device", ["/dev/zero", "/dev/urandom", "/dev/null"])
def test_devices_and_symlinks_to_them_are_not_scenarios(device, tmp_path):
    if not Path(device).exists():
        pytest.skip(f"no {device}")
    err = rejected("", device)
    assert "not a regular file" in str(err)
    link = tmp_path / "s.yaml"
    link.symlink_to(device)
    assert "not a regular file" in str(rejected("", link))


def test_a_named_pipe_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "pipe.yaml"
    os.mkfifo(fifo)
    assert "named pipe" in str(rejected("", fifo))


def test_the_size_limit_counts_the_bytes_read_not_st_size(tmp_path, monkeypatch, paper_data):
    from windward import io
    from windward.scenario import MAX_FILE_BYTES

    path = tmp_path / "big.yaml"
    paper_data["description"] = "x" * (MAX_FILE_BYTES + 10)
    path.write_text(yaml.safe_dump(paper_data))
    real_fstat = os.fstat

    def lying_fstat(fd):  # a /proc-like file: st_size says 0
        st = real_fstat(fd)
        return os.stat_result((*st[:6], 0, *st[7:]))

    monkeypatch.setattr(io.os, "fstat", lying_fstat)
    assert "larger than" in str(rejected("", path))


def test_a_sweep_file_must_be_a_regular_file():
    from windward.experiments import load_sweep

    with pytest.raises(ScenarioError, match="not a regular file"):
        load_sweep("/dev/zero")


def test_example_duplicate_mission_key_is_an_error(write_yaml):
    text = (Path(load_scenario.__code__.co_filename).parent / "scenarios" / "crossing.yaml")
    body = text.read_text() + "mission:\n  duration_s: 5.0\n"
    err = rejected("mission", write_yaml(body))
    assert "duplicate key 'mission'" in str(err) and "line" in str(err)


@pytest.mark.parametrize(
    "text, path",
    [
        ("a: 1\nb: 2\na: 3\n", "a"),
        ("mission:\n  dt_s: 0.01\n  dt_s: 0.02\n", "mission.dt_s"),
        ("targets:\n  - {position: [1, 1], position: [2, 2]}\n", "targets.0.position"),
        ("1: a\n1: b\n", "1"),
    ],
)
def test_duplicate_keys_anywhere_are_errors(text, path, write_yaml):
    err = rejected(path, write_yaml(text))
    assert "duplicate key" in str(err)


def test_equal_values_under_different_keys_and_merges_are_fine(write_yaml, paper_data):
    from windward.scenario import safe_yaml_load

    assert safe_yaml_load("a: 1\nb: 1\n'1': x\n1: y\n") == {"a": 1, "b": 1, "1": "x", 1: "y"}
    assert safe_yaml_load("base: &b {x: 1}\nc:\n  <<: *b\n  y: 2\n")["c"] == {"x": 1, "y": 2}


def _grid_scenario(write_yaml, paper_data, npy_path) -> Path:
    paper_data["field"]["components"].append(
        {"type": "grid", "path": str(npy_path), "origin": [0.0, 0.0], "spacing_m": 1.0})
    return write_yaml(paper_data)


@pytest.mark.parametrize(
    "make, reason",
    [
        ("directory", "is a directory"),
        ("broken_link", "broken symbolic link"),
        ("device", "not a regular file"),
        ("huge_header", "samples"),
        ("too_strong", "limit is"),
        ("text", "not a .npy file"),
    ],
)
def test_grid_field_files_give_the_true_reason(make, reason, tmp_path, write_yaml, paper_data):
    f = tmp_path / "f.npy"
    if make == "directory":
        f.mkdir()
    elif make == "broken_link":
        f.symlink_to(tmp_path / "gone.npy")
    elif make == "device":
        f.symlink_to("/dev/zero")
    elif make == "huge_header":  # a header claiming 1e8 samples; no data is read
        with open(f, "wb") as fh:
            np.lib.format.write_array_header_1_0(
                fh, {"descr": "<f8", "fortran_order": False, "shape": (10_000, 10_000, 2)})
    elif make == "too_strong":
        np.save(f, np.full((3, 3, 2), 1e6))
    elif make == "text":
        f.write_text("y, z, fy, fz\n")
    err = rejected("field.components.3.path", _grid_scenario(write_yaml, paper_data, f))
    assert reason in str(err).lower(), str(err)


# --------------------------------------------------------------------------- 6. names


@pytest.mark.parametrize(
    "name",
    ["../escape_dir/evil", "..", ".", ".hidden", "a/b", "/abs", "a\\b", "", "x" * 65,
     "a b", "a\nb", "naïve", "-rf"],
)
def test_scenario_names_must_be_plain(name):
    err = rejected("name", "crossing", [f"name={json.dumps(name)}"])
    assert "plain name" in str(err)


@pytest.mark.parametrize("name", ["crossing", "a", "x" * 64, "run_1.v2-b", "0day"])
def test_plain_names_are_accepted(name):
    assert load_scenario("crossing", [f"name={name}"]).name == name


def test_example_name_escape_writes_nothing_outside(tmp_path, write_yaml):
    """``name: "../escape_dir/evil"``: show, run and compare used to write outside."""
    data = yaml.safe_load(
        (Path(load_scenario.__code__.co_filename).parent / "scenarios" / "crossing.yaml")
        .read_text())
    data["name"] = "../escape_dir/evil"
    work = tmp_path / "work"
    work.mkdir()
    path = write_yaml(data)
    for cmd in (["show", str(path)], ["run", str(path), "--duration", "1"],
                ["compare", str(path), "--seeds", "0", "--duration", "1"]):
        one_line(run_cli(*cmd, cwd=work), 2, "name", "plain name")
    assert not (tmp_path / "escape_dir").exists()
    assert list(work.iterdir()) == []


def test_sweep_names_must_be_plain(tmp_path):
    from windward.experiments import load_sweep

    f = tmp_path / "s.yaml"
    f.write_text("name: ../../evil\nbase: crossing\nseeds: [0]\n")
    with pytest.raises(ScenarioError, match="plain name"):
        load_sweep(f)


@pytest.mark.parametrize("label", ["x" * 65, "bad\x00label", "new\nline"])
def test_labels_are_bounded_and_printable(label):
    err = rejected("targets.0.name", "crossing", [f"targets.0.name={json.dumps(label)}"])
    assert "characters" in str(err)


def test_default_run_dir_refuses_path_parts(tmp_path):
    from windward.io import RunDirError, default_run_dir

    for bad in ("../x", ".x", "a/b", ""):
        with pytest.raises(RunDirError):
            default_run_dir(tmp_path, bad, "adaptive", 0)
    assert default_run_dir(tmp_path, "ok", "adaptive", 0).parent == tmp_path
