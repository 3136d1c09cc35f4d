"""Golden summaries: the missions' behaviour does not change by accident.

The fixture ``golden_summaries.json`` is written by ``fixtures/make_golden_summaries.py``
(first, as ``pre_restructure_summaries.json``, on the tree before the issue 10
restructure, commit 552f63e; regenerated for issue 13, whose even tour and arrival
visits change the results on purpose). Rerunning the same missions (same scenario,
strategy, seed and duration) must give the same summary, number for number: every
float is compared exactly, as a refactor performs the same floating point operations
in the same order. Wall-clock fields are excluded. A change that alters behaviour on
purpose regenerates the fixture in its own commit, naming the numbers that changed.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

import windward

FIXTURE = Path(__file__).parent / "fixtures" / "golden_summaries.json"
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
