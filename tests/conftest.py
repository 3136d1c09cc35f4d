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
