"""Property-based fuzzing of the scenario contract (issue 12): a mutated bundled scenario
is either refused with one ScenarioError line, or it runs a short mission to the end
with finite summary values.

The mutations work field by field on the bundled scenarios' YAML mappings: any leaf
gets a different type, its sign flipped, its magnitude scaled over many orders (1e-300
to 1e300), a list is emptied or its items duplicated, obstacles are dropped over starts
and targets, starts are stacked. The mission is 1 s long and validated against a small
budget (4 GiB, 30 s of estimated wall time), so a scenario that passes also runs quickly;
the oracle is the contract itself: ``ScenarioError`` (one line) or finite numbers.
``benchmarks/fuzz.py`` runs the same property for longer with random seeds; its results
are in RELIABILITY.md.
"""

from __future__ import annotations

import copy
import math
from importlib import resources

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from windward.budget import Budget
from windward.scenario import ScenarioError, load_scenario
from windward.sim.mission import Mission

FUZZ_BUDGET = Budget(memory_bytes=4 * 2**30, wall_s=30.0)
FUZZ_DURATION_S = 1.0
BASES = ("crossing", "paper")


def base_data(name: str) -> dict:
    text = (resources.files("windward") / "scenarios" / f"{name}.yaml").read_text()
    return yaml.safe_load(text)


def leaf_paths(node, prefix=()):
    """Every path to a leaf or a list of the mapping (lists are mutation targets too)."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield from leaf_paths(v, (*prefix, k))
    elif isinstance(node, list):
        yield prefix
        for i, v in enumerate(node):
            yield from leaf_paths(v, (*prefix, i))
    else:
        yield prefix


def get(node, path):
    for p in path:
        node = node[p]
    return node


def put(node, path, value):
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value


ODD_VALUES = st.sampled_from(
    [None, True, False, "", "abc", "1e400", ".nan", [], {}, [1, 2, 3], {"a": 1}, 0, -1,
     2**63, -(2**63), 1e-320, 1e308, "../x", "\x00"])


@st.composite
def mutation(draw, data: dict):
    """One mutated copy of ``data`` and a label of what was done."""
    data = copy.deepcopy(data)
    paths = [p for p in leaf_paths(data) if p]
    # magnitudes are where overflow hides: "scale" is drawn three times as often
    kind = draw(st.sampled_from(["type", "sign", "scale", "scale", "scale", "list",
                                 "obstacle", "starts"]))
    if kind == "obstacle":
        points = list(data["team"]["starts"]) + [t["position"] for t in data["targets"]]
        y, z = draw(st.sampled_from(points))
        w, h = draw(st.floats(0.05, 6.0)), draw(st.floats(0.05, 6.0))
        ob = {"y_min": y - w / 2, "y_max": y + w / 2, "z_min": z - h / 2, "z_max": z + h / 2}
        data["world"].setdefault("obstacles", []).append(ob)
        return data, f"obstacle over {y, z}"
    if kind == "starts":
        k = draw(st.integers(0, len(data["team"]["starts"]) - 1))
        data["team"]["starts"] = [data["team"]["starts"][k]] * draw(st.integers(1, 4))
        return data, "stacked starts"
    numeric = [p for p in paths if isinstance(get(data, p), int | float)
               and not isinstance(get(data, p), bool)]
    path = draw(st.sampled_from(numeric if kind in ("sign", "scale") else paths))
    value = get(data, path)
    if kind == "list":
        lists = [p for p in paths if isinstance(get(data, p), list)]
        path = draw(st.sampled_from(lists))
        value = get(data, path)
        new = [] if draw(st.booleans()) else value + value
        put(data, path, new)
        return data, f"{'.'.join(map(str, path))} list -> {len(new)} items"
    if kind == "sign" and isinstance(value, int | float) and not isinstance(value, bool):
        new = -value
    elif kind == "scale" and isinstance(value, int | float) and not isinstance(value, bool):
        exp = draw(st.integers(-300, 300) | st.integers(-8, 8))
        new = value * 10.0**exp if value else 10.0**exp
        if isinstance(value, int) and abs(new) < 2**62:
            new = int(new)
    else:
        new = draw(ODD_VALUES)
    put(data, path, new)
    return data, f"{'.'.join(map(str, path))}: {value!r} -> {new!r}"


def check_contract(data: dict, tmp_path) -> str:
    """The property: ScenarioError in one line, or a finite short mission. Returns the
    outcome ("rejected" or "ran") for statistics."""
    path = tmp_path / "fuzz.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False, allow_unicode=True))
    try:
        s = load_scenario(path, [f"mission.duration_s={FUZZ_DURATION_S}"], budget=FUZZ_BUDGET)
    except ScenarioError as exc:
        assert "\n" not in str(exc) and str(exc), repr(exc)
        return "rejected"
    strategy = "tour" if s.tour is not None else "adaptive"
    result = Mission(s, strategy, s.mission.seed).run()
    for key, value in result.summary.items():
        values = value if isinstance(value, list) else [value]
        for v in values:
            if isinstance(v, float):
                assert math.isfinite(v), f"summary {key} = {v}"
    assert result.summary["sim_time_s"] == pytest.approx(FUZZ_DURATION_S)
    return "ran"


@pytest.mark.parametrize("base", BASES)
def test_mutated_scenarios_are_refused_or_run_finite(base, tmp_path_factory):
    data = base_data(base)
    tmp = tmp_path_factory.mktemp(f"fuzz-{base}")
    outcomes = []

    @settings(max_examples=200 if base == "crossing" else 100, deadline=None, derandomize=True,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(mutation(data))
    def prop(mutated):
        outcomes.append(check_contract(mutated[0], tmp))

    prop()
    # the generator reaches both sides of the contract
    assert "rejected" in outcomes and "ran" in outcomes
