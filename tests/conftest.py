"""Shared fixtures (kept small: anything used by one test file lives in that file)."""

from __future__ import annotations

from importlib import resources

import numpy as np
import pytest
import yaml


@pytest.fixture
def rng() -> np.random.Generator:
    """A fixed-seed Generator: tests are deterministic, tolerances are statistical."""
    return np.random.default_rng(20240601)


@pytest.fixture
def paper_data() -> dict:
    """The bundled ``paper`` scenario as a plain mapping (a fresh copy per test)."""
    text = (resources.files("windward") / "scenarios" / "paper.yaml").read_text(encoding="utf-8")
    return yaml.safe_load(text)


@pytest.fixture
def write_yaml(tmp_path):
    """Write a mapping (or raw text) to ``tmp_path/<name>`` and return the path."""

    def write(data, name: str = "scenario.yaml"):
        path = tmp_path / name
        path.parent.mkdir(parents=True, exist_ok=True)
        text = data if isinstance(data, str) else yaml.safe_dump(data, sort_keys=False)
        path.write_text(text, encoding="utf-8")
        return path

    return write


def pytest_addoption(parser):
    parser.addoption(
        "--slow",
        action="store_true",
        default=False,
        help="run the slow oracles at their large size (tests marked 'slow')",
    )


def pytest_configure(config):
    config.addinivalue_line("markers", "slow: a large-size oracle, run only with --slow")


def pytest_collection_modifyitems(config, items):
    if config.getoption("--slow"):
        return
    skip = pytest.mark.skip(reason="large oracle: run with --slow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip)
