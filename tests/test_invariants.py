"""Issue 10 invariant: behaviour changes only on purpose.

The fixture ``golden_summaries.json`` is written by ``fixtures/make_golden_summaries.py``
(first on the tree before the restructure, commit 552f63e, as
``pre_restructure_summaries.json``; regenerated only by a commit that changes behaviour
deliberately and says which numbers changed and why). Rerunning the same missions (same
scenario, strategy, seed and duration) must give the same summary, number for number:
every float is compared exactly, because a refactoring performs the same floating point
operations in the same order. Wall-clock fields are excluded.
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
