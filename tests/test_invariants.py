"""Issue 10 invariant: the restructure does not change behaviour.

The fixture ``pre_restructure_summaries.json`` was written by
``fixtures/make_pre_restructure_summaries.py`` on the tree before the
restructure (commit 552f63e). Rerunning the same missions (same scenario, strategy,
seed and duration) must give the same summary, number for number: every float is
compared exactly, because the restructure moves code but performs the same floating
point operations in the same order. Wall-clock fields are excluded.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import windward

FIXTURE = Path(__file__).parent / "fixtures" / "pre_restructure_summaries.json"
EXPECTED = json.loads(FIXTURE.read_text(encoding="utf-8"))
WALL_CLOCK = ("wall_time_s", "real_time_factor")


@pytest.mark.parametrize("key", sorted(EXPECTED))
def test_same_seed_same_summary(key):
    name, strategy = key.split("/")
    result = windward.run_mission(windward.load_scenario(name), strategy, seed=0, duration=120.0)
    got = {
        k: v
        for k, v in result.summary.items()
        if k not in WALL_CLOCK and not k.startswith("time_")
    }
    # JSON round trip: tuples become lists, numpy scalars become Python numbers, as in
    # the fixture; json keeps every float's repr, so equality is exact equality.
    assert json.loads(json.dumps(got, sort_keys=True)) == EXPECTED[key]
