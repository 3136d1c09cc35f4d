"""Scenario schema, loader and overrides (issue 2, section 2).

Oracles: the rules the issue states (what must be accepted, what must be
rejected and under which field path), PyYAML for YAML typing, and
independent geometry for the points that must or must not be accepted.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

import windward
from windward.budget import Budget
from windward.scenario import (
    MAX_FILE_BYTES,
    MAX_YAML_NODES,
    Rect,
    Scenario,
    ScenarioError,
    apply_overrides,
    bundled_scenarios,
    check_consistency,
    load_scenario,
    parse_override,
    safe_yaml_load,
    scenario_json_schema,
)

SETTINGS = settings(max_examples=40, deadline=None)


def assert_rejected(path: str, load, *args, **kwargs) -> ScenarioError:
    """``load(*args, **kwargs)`` raises a one-line ScenarioError whose .path is ``path``."""
    with pytest.raises(ScenarioError) as info:
        load(*args, **kwargs)
    err = info.value
    assert err.path == path, f"expected path {path!r}, got {err.path!r}: {err}"
    text = str(err)
    assert "\n" not in text, "the CLI prints one line"
    if path:
        assert text.startswith(f"{path}: ") and err.reason
    return err


# --------------------------------------------------------------------------- public names


def test_scenario_error_is_value_error_and_exported():
    assert issubclass(ScenarioError, ValueError)
    assert windward.ScenarioError is ScenarioError
    assert "ScenarioError" in windward.__all__ and "load_scenario" in windward.__all__
    assert windward.load_scenario is load_scenario
    err = ScenarioError("vehicle.mass_kg", "must be > 0")
    assert (err.path, err.reason, str(err)) == (
        "vehicle.mass_kg",
        "must be > 0",
        "vehicle.mass_kg: must be > 0",
    )


def test_json_schema_lists_every_section():
    schema = scenario_json_schema()
    for section in Scenario.model_fields:
        assert section in schema["properties"]
    assert set(schema["required"]) == {"team", "targets"}


# --------------------------------------------------------------------------- bundled


def test_bundled_names():
    assert {"paper", "paper-center3x", "crossing"} <= set(bundled_scenarios())


@pytest.mark.parametrize("name", bundled_scenarios())
def test_every_bundled_scenario_loads_and_round_trips(name, tmp_path):
    s = load_scenario(name)
    assert isinstance(s, Scenario)
    path = tmp_path / f"{name}.yaml"
    path.write_text(s.to_yaml(), encoding="utf-8")
    again = load_scenario(path)
    assert again == s
    assert load_scenario(str(path)) == s  # str paths too


def test_bundled_scenarios_match_the_issue():
    paper = load_scenario("paper")
    assert paper.n_vehicles == 3 and len(paper.targets) == 10
    assert len(paper.world.obstacles) >= 2
    assert paper.belief.prior != paper.field, "the prior must not be the truth"
    assert paper.tour is not None  # the manual-tour baseline needs one

    c3 = load_scenario("paper-center3x")
    (region,) = c3.belief.process_noise_regions
    assert region.multiplier == 3.0
    # the same as paper except the name, description and the region
    a = paper.model_dump(exclude={"name", "description"})
    b = c3.model_dump(exclude={"name", "description"})
    b["belief"]["process_noise_regions"] = []
    assert a == b
    # the region holds the strongest part of the true field (the "centre")
    from windward.geometry import world_grid
    from windward.world import field_from_config

    grid = world_grid(paper.world)
    mag = np.linalg.norm(field_from_config(paper.field).on_grid(grid), axis=-1)
    iy, iz = np.unravel_index(np.argmax(mag), mag.shape)
    y, z = grid.center_of((iy, iz))
    assert region.rect.contains(y, z)

    crossing = load_scenario("crossing")
    assert crossing.n_vehicles == 1 and len(crossing.targets) >= 1


def test_round_trip_with_every_optional_field(write_yaml, paper_data, tmp_path):
    np.save(tmp_path / "f.npy", np.ones((3, 4, 2)))
    data = paper_data
    data["field"]["components"].append(
        {"type": "grid", "path": "f.npy", "origin": [0, 0], "spacing_m": 2.0}
        | {"gust_std_N": [0.1, 0.2]}
    )
    data["planning"]["clrrt"] = {"wall_clock_budget_s": 0.25}
    data["targets"][0]["name"] = "yes"  # a YAML 1.1 boolean word must survive as a string
    s = load_scenario(write_yaml(data))
    path = tmp_path / "out" / "again.yaml"
    path.parent.mkdir()
    path.write_text(s.to_yaml(), encoding="utf-8")
    again = load_scenario(path)
    assert again == s
    assert again.targets[0].name == "yes"
    assert again.field.components[-1].path == str((tmp_path / "f.npy").resolve())


# --------------------------------------------------------------------------- overrides


def test_overrides_from_the_issue():
    s = load_scenario(
        "paper",
        ["mission.duration_s=120", "planning.disturbance_aware=false", "team.starts.0=[1, 2]"],
    )
    assert s.mission.duration_s == 120.0 and isinstance(s.mission.duration_s, float)
    assert s.planning.disturbance_aware is False
    assert s.team.starts[0] == (1.0, 2.0)
    base = load_scenario("paper")
    assert s.team.starts[1:] == base.team.starts[1:]
    # nothing else changed
    assert s.model_dump(exclude={"mission", "planning", "team"}) == base.model_dump(
        exclude={"mission", "planning", "team"}
    )


def test_overrides_apply_in_order_and_reach_nested_lists():
    s = load_scenario(
        "paper",
        [
            "mission.seed=3",
            "mission.seed=5",  # later wins
            "targets.2.position.1=6.0",
            "team.starts.-1=[12, 1]",  # negative index: the last vehicle
            "planning.clrrt.expansions=17",
            "routing.backend=ortools",
            "routing.fallback=unserved",
            "description=a=b",  # only the first '=' splits
        ],
    )
    assert s.mission.seed == 5
    base = load_scenario("paper")
    assert s.targets[2].position == (base.targets[2].position[0], 6.0)
    assert s.team.starts[-1] == (12.0, 1.0)
    assert s.planning.clrrt.expansions == 17
    assert s.routing.backend == "ortools"
    assert s.routing.fallback == "unserved" and base.routing.fallback == "all"
    assert s.description == "a=b"


def test_apply_overrides_equals_load_with_overrides():
    overrides = ["mission.duration_s=30", "vehicle.kp=5", "tour=[9, 8, 7, 6, 5, 4, 3, 2, 1, 0]"]
    assert apply_overrides(load_scenario("paper"), overrides) == load_scenario("paper", overrides)


@pytest.mark.parametrize(
    "value",
    ["120", "1.5", "false", "no", "on", "[1, 2]", "{a: 1}", "'quoted'", "~", "abc", ".nan", "1e3"],
)
def test_override_values_use_yaml_typing(value):
    parts, parsed = parse_override(f"a.b={value}")
    assert parts == ["a", "b"]
    expected = yaml.safe_load(value)
    if isinstance(expected, float) and math.isnan(expected):
        assert math.isnan(parsed)
    else:
        assert parsed == expected and type(parsed) is type(expected)


def test_override_yaml_typing_reaches_the_schema():
    s = load_scenario("paper", ["planning.disturbance_aware=no", "targets.0.name='123'"])
    assert s.planning.disturbance_aware is False
    assert s.targets[0].name == "123"  # quoted: a string, not a number


@pytest.mark.parametrize(
    "override, path",
    [
        ("mission.duration_s", "--set"),  # no '='
        ("=3", "--set"),  # empty key
        ("mission..seed=3", "--set"),
        ("team.starts.3=[1, 1]", "team.starts.3"),  # index out of range
        ("team.starts.-4=[1, 1]", "team.starts.-4"),
        ("team.starts.first=[1, 1]", "team.starts.first"),  # not an index
        ("mission.seed.x=1", "mission.seed.x"),  # a key inside a number
        ("mission.seed=[1", "mission.seed"),  # invalid YAML value
        ("mission.seed=!!int abc", "mission.seed"),  # a YAML constructor error
    ],
)
def test_bad_override_strings(override, path):
    assert_rejected(path, load_scenario, "paper", [override])


@SETTINGS
@given(
    st.one_of(
        st.floats(allow_nan=True, allow_infinity=True),
        st.sampled_from(["nan", "inf", "-inf", ".inf", ".NaN", "-.inf"]),
    )
)
def test_duration_accepted_iff_finite_and_at_least_dt(value):
    """Documented rule: duration_s is a finite number >= dt_s (0.01 s in paper) and at
    most 1e7 s (its schema range; issue 12)."""
    text = value if isinstance(value, str) else repr(value)
    number = float(text.replace(".inf", "inf").replace(".NaN", "nan"))
    override = [f"mission.duration_s={text}"]
    if math.isfinite(number) and 0.01 <= number <= 1e7:
        roomy = Budget(memory_bytes=1e15, wall_s=1e15)  # the range, not the budget, is tested
        assert load_scenario("paper", override, budget=roomy).mission.duration_s == number
    else:
        assert_rejected("mission.duration_s", load_scenario, "paper", override)


# --------------------------------------------------------------------------- rejections


@pytest.mark.parametrize(
    "override, path",
    [
        # unknown keys at any level
        ("foo=1", "foo"),
        ("vehicle.foo=1", "vehicle.foo"),
        ("world.bounds.foo=1", "world.bounds.foo"),
        ("planning.clrrt.foo=1", "planning.clrrt.foo"),
        ("targets.0.foo=1", "targets.0.foo"),
        ("world.obstacles.1.foo=1", "world.obstacles.1.foo"),
        ("field.components.1.foo=1", "field.components.1.foo"),  # inside a field component
        ("field.components.2.width_m=1", "field.components.2.width_m"),  # a jet key on a vortex
        ("belief.prior.components.0.foo=1", "belief.prior.components.0.foo"),
        # wrong types
        ("vehicle.mass_kg=heavy", "vehicle.mass_kg"),
        ("vehicle.mass_kg=[1, 2]", "vehicle.mass_kg"),
        ("routing.k_nearest=2.5", "routing.k_nearest"),
        ("mission.seed=-1", "mission.seed"),
        ("planning.disturbance_aware=[1]", "planning.disturbance_aware"),
        ("name=[1]", "name"),
        ("team.starts=5", "team.starts"),
        ("team.starts.0=[1]", "team.starts.0.1"),  # the missing z
        ("team.starts.0=[1, 2, 3]", "team.starts.0"),
        ("targets.0.position=here", "targets.0.position"),
        ("world={a: 1}", "world.a"),
        ("world=5", "world"),
        ("world.obstacles={a: 1}", "world.obstacles"),
        ("field.components.0.type=tornado", "field.components.0"),
        ("field.components.0.gust_std_N=abc", "field.components.0.gust_std_N"),
        ("routing.backend=magic", "routing.backend"),
        ("routing.fallback=some", "routing.fallback"),
        # NaN and infinite numbers
        ("vehicle.kp=.nan", "vehicle.kp"),
        ("vehicle.kp=.inf", "vehicle.kp"),
        ("belief.prior_std_N=.inf", "belief.prior_std_N"),
        ("routing.beta=.nan", "routing.beta"),
        ("team.starts.0=[.nan, 1]", "team.starts.0.0"),
        ("targets.1.position=[1, -.inf]", "targets.1.position.1"),
        ("field.components.1.strength_N=.inf", "field.components.1.strength_N"),
        ("field.components.0.force_N=[.nan, 0]", "field.components.0.force_N.0"),
        ("field.components.0.gust_std_N=[.nan, 1]", "field.components.0.gust_std_N"),
        ("world.obstacles.0.y_max=.inf", "world.obstacles.0.y_max"),
        # physically impossible values
        ("vehicle.mass_kg=0", "vehicle.mass_kg"),
        ("vehicle.mass_kg=-0.5", "vehicle.mass_kg"),
        ("vehicle.inertia_kgm2=0", "vehicle.inertia_kgm2"),
        ("vehicle.inertia_kgm2=-1e-3", "vehicle.inertia_kgm2"),
        ("mission.duration_s=-10", "mission.duration_s"),
        ("mission.duration_s=0", "mission.duration_s"),
        ("vehicle.kp=0", "vehicle.kp"),
        ("vehicle.max_thrust_N=4.0", "vehicle.max_thrust_N"),  # < m g = 4.9 N
        ("field.components.0.gust_std_N=-0.1", "field.components.0.gust_std_N"),
        ("field.components.1.direction=[0, 0]", "field.components.1.direction"),
        ("world.obstacles.0.y_max=4", "world.obstacles.0"),  # y_max < y_min
        ("world.cell_size_m=0.3", "world.cell_size_m"),  # 20 m is not whole cells
        ("world.obstacles.0.y_max=21", "world.obstacles.0"),  # outside the bounds
        ("vehicle.max_pitch_rad=1.6", "vehicle.max_pitch_rad"),  # >= pi / 2
        ("mission.dt_s=0.1", "mission.dt_s"),  # too coarse for the dynamics
        ("mission.replan_period_s=0.001", "mission.replan_period_s"),  # < dt
        ("planning.clrrt.rollout_dt_s=0.5", "planning.clrrt.rollout_dt_s"),
        ("planning.clrrt.expansions=0", "planning.clrrt.expansions"),
        (
            "belief.process_noise_regions=[{rect: {y_min: 30, y_max: 31, z_min: 0, z_max: 1},"
            " multiplier: 2}]",
            "belief.process_noise_regions.0.rect",
        ),
        (
            "belief.process_noise_regions=[{rect: {y_min: 1, y_max: 2, z_min: 0, z_max: 1},"
            " multiplier: 0}]",
            "belief.process_noise_regions.0.multiplier",
        ),
        # unstable gains: attitude slower than position, or (almost) undamped loops
        ("vehicle.kR=0.001", "vehicle.kR"),
        ("vehicle.kv=0.01", "vehicle.kv"),
        ("vehicle.kOmega=0.0001", "vehicle.kOmega"),
        # targets / starts outside the bounds
        ("targets.0.position=[-1, 1]", "targets.0.position"),
        ("targets.3.position=[20.5, 5]", "targets.3.position"),
        ("team.starts.1=[5, 10.5]", "team.starts.1"),
        ("team.starts.2=[10, -0.01]", "team.starts.2"),
        # inside an obstacle (pillar: y 5..6, z 0..3.5), or inside it once inflated by 0.2 m
        ("targets.0.position=[5.5, 2]", "targets.0.position"),
        ("targets.0.position=[6.1, 2]", "targets.0.position"),
        ("team.starts.0=[5.5, 3.6]", "team.starts.0"),
        ("team.starts.0=[4.85, 3.65]", "team.starts.0"),  # diagonal, 0.21 m from the corner
        # graph sizes
        ("routing.k_nearest=10", "routing.k_nearest"),
        ("routing.k_nearest=11", "routing.k_nearest"),
        ("routing.k_nearest=0", "routing.k_nearest"),
        # manual tour is not a permutation of 0..9
        ("tour=[0, 1, 2, 3, 4, 5, 6, 7, 8, 8]", "tour"),
        ("tour=[0, 1, 2]", "tour"),
        ("tour=[0, 1, 2, 3, 4, 5, 6, 7, 8, 10]", "tour"),
        ("tour=[]", "tour"),
    ],
)
def test_rejections_name_the_field(override, path):
    assert_rejected(path, load_scenario, "paper", [override])


def test_inflated_obstacle_boundary_cases_are_accepted():
    # positive controls for the inflated-obstacle rejections above: a cell away from the pillar
    s = load_scenario(
        "paper",
        ["targets.0.position=[6.6, 2]", "team.starts.0=[4.4, 1]", "routing.k_nearest=9"],
    )
    assert s.targets[0].position == (6.6, 2.0) and s.routing.k_nearest == 9
    assert load_scenario("paper", ["tour=[9, 8, 7, 6, 5, 4, 3, 2, 1, 0]"]).tour[0] == 9


def test_as_many_vehicles_as_targets_or_more():
    """n >= m is refused: with n = m every target is a goal and an arriving vehicle would be
    re-routed to the target it stands on at every tick (Sect. 3.3's goal rule)."""
    base = load_scenario("crossing")
    assert len(base.targets) == 2
    for starts in ("[[1, 1], [2, 2], [3, 3]]", "[[1, 1], [2, 2]]"):
        assert_rejected("team.starts", load_scenario, "crossing", [f"team.starts={starts}"])
    assert load_scenario("crossing", ["team.starts=[[1, 1]]"]).n_vehicles == 1


def _rect_distance(p, r) -> float:
    dy = max(r.y_min - p[0], 0.0, p[0] - r.y_max)
    dz = max(r.z_min - p[1], 0.0, p[1] - r.z_max)
    return math.hypot(dy, dz)


def _small_world(obstacle: dict, target) -> dict:
    """10 m x 5 m, 0.5 m cells, one obstacle kept within y [2, 8]; the start and the
    second target sit in far corners, so only the first target can collide."""
    return {
        "world": {
            "bounds": {"y_min": 0.0, "y_max": 10.0, "z_min": 0.0, "z_max": 5.0},
            "cell_size_m": 0.5,
            "obstacles": [obstacle],
        },
        "team": {"starts": [[0.25, 0.25]]},
        "targets": [{"position": list(target)}, {"position": [9.75, 4.75]}],
        "routing": {"k_nearest": 1},
    }


@SETTINGS
@given(
    st.floats(2.0, 6.0),
    st.floats(0.0, 3.0),
    st.floats(0.1, 2.0),
    st.floats(0.1, 2.0),
    st.floats(-0.5, 10.5),
    st.floats(-0.5, 5.5),
)
def test_target_position_accepted_iff_free(oy, oz, ow, oh, y, z):
    """Oracle (independent geometry, radius r = 0.2 m): a target must be rejected when
    it is outside the bounds, within r of the obstacle, or in a cell that some sample
    shows within r; it must be accepted when it is inside and every point of its cell
    keeps more than r (dense samples, 1-Lipschitz distance)."""
    obstacle = {"y_min": oy, "y_max": oy + ow, "z_min": oz, "z_max": min(oz + oh, 5.0)}
    data = _small_world(obstacle, (y, z))
    ob = Rect(**obstacle)
    r, cell = 0.2, 0.5
    inside = 0.0 <= y <= 10.0 and 0.0 <= z <= 5.0
    if not inside or _rect_distance((y, z), ob) <= r:
        assert_rejected("targets.0.position", _checked, data)
        return
    iy, iz = min(int(y // cell), 19), min(int(z // cell), 9)
    ticks = np.linspace(0.0, cell, 11)
    step = ticks[1] * math.sqrt(2) / 2  # every cell point is within this of a sample
    samples = [(iy * cell + u, iz * cell + v) for u in ticks for v in ticks]
    clearance = min(_rect_distance(c, ob) for c in samples)
    if clearance < r:
        assert_rejected("targets.0.position", _checked, data)
    elif clearance - step > r:
        assert _checked(data).targets[0].position == (y, z)
    # otherwise the cell is within sampling error of the radius: either answer is right


def _checked(data: dict) -> Scenario:
    """Schema validation, then the cross-field checks load_scenario runs."""
    scenario = Scenario.model_validate(data)
    check_consistency(scenario)
    return scenario


def test_point_near_an_obstacle_corner_uses_euclidean_inflation():
    # corner (5.82, 3.32); the target is 0.19 m off along both axes (0.27 m away) and its
    # cell [6, 6.5] x [3.5, 4] keeps 0.25 m > r = 0.2 m: free, so accepted
    obstacle = {"y_min": 5.0, "y_max": 5.82, "z_min": 0.0, "z_max": 3.32}
    assert _checked(_small_world(obstacle, (6.01, 3.51))).targets[0].position == (6.01, 3.51)
    assert_rejected("targets.0.position", _checked, _small_world(obstacle, (5.95, 3.45)))


# --------------------------------------------------------------------------- files


def test_unknown_keys_and_non_finite_numbers_in_a_file(write_yaml, paper_data):
    paper_data["vehicle"]["wings"] = 2
    assert_rejected("vehicle.wings", load_scenario, write_yaml(paper_data))
    del paper_data["vehicle"]["wings"]
    paper_data["field"]["components"][1]["colour"] = "red"
    assert_rejected("field.components.1.colour", load_scenario, write_yaml(paper_data))
    del paper_data["field"]["components"][1]["colour"]
    assert load_scenario(write_yaml(paper_data)) == load_scenario("paper")
    text = write_yaml(paper_data).read_text()
    nan_text = text.replace("kp: 4.0", "kp: .nan")
    inf_text = text.replace("mass_kg: 0.5", "mass_kg: .inf")
    assert nan_text != text and inf_text != text
    assert_rejected("vehicle.kp", load_scenario, write_yaml(nan_text))
    assert_rejected("vehicle.mass_kg", load_scenario, write_yaml(inf_text))


@pytest.mark.parametrize(
    "text",
    [
        "",  # empty
        "# only a comment\n",
        "\n\n   \n",
        "- 1\n- 2\n",  # a list
        "42\n",  # a scalar
        "just text\n",
        "null\n",
        "a: 1\n---\nb: 2\n",  # two documents
        "team: [1,\n",  # not YAML
        "a: &x [*x]\n",  # a recursive alias
        "team: !!int abc\n",  # YAML constructor errors
        "mission: {seed: 2001-13-45}\n",
        "? [a, b]\n: 1\n",  # an unhashable key
        "name: !!python/object:os.system x\n",  # no arbitrary objects
        "[" * 100_000 + "]" * 100_000,  # nested too deeply for a recursive parser
    ],
)
def test_empty_non_mapping_and_invalid_files(write_yaml, text):
    assert_rejected("", load_scenario, write_yaml(text))


def test_billion_laughs_is_refused_before_expansion(write_yaml):
    # 9 levels of 9 aliases: 9**9 = 387 million nodes once expanded
    lines = ["l0: &l0 [lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    for i in range(1, 10):
        refs = ", ".join([f"*l{i - 1}"] * 9)
        lines.append(f"l{i}: &l{i} [{refs}]")
    err = assert_rejected("", load_scenario, write_yaml("\n".join(lines) + "\n"))
    assert "alias" in str(err)


def test_alias_below_the_node_bound_is_fine(write_yaml, paper_data):
    text = yaml.safe_dump(paper_data, sort_keys=False)
    text = text.replace("world:\n", "_anchor: &s {y_min: 0.0}\nworld:\n", 1)
    assert_rejected("_anchor", load_scenario, write_yaml(text))  # aliases parse; key is unknown


def _aliased_sequence(n_nodes: int) -> str:
    """A YAML flow sequence that expands to exactly ``n_nodes`` nodes, written small with
    aliases: the outer sequence (1 node), ``reps`` uses of a 100-node anchored sequence
    (itself plus 99 scalars), then single scalars for the remainder."""
    reps, extra = divmod(n_nodes - 1, 100)
    items = ["&a [" + ", ".join(["x"] * 99) + "]", *["*a"] * (reps - 1), *["y"] * extra]
    return "[" + ", ".join(items) + "]"


def test_alias_bound_is_exactly_the_node_count():
    # the documented bound counts nodes after alias expansion: a document of exactly
    # MAX_YAML_NODES expanded nodes loads (in a few kB of text), one node more is refused
    text = _aliased_sequence(MAX_YAML_NODES)
    assert len(text) < 20_000
    value = safe_yaml_load(text)
    assert 1 + len(value) + sum(len(v) for v in value if isinstance(v, list)) == MAX_YAML_NODES
    err = assert_rejected("", safe_yaml_load, _aliased_sequence(MAX_YAML_NODES + 1))
    assert "alias" in str(err) and str(MAX_YAML_NODES) in str(err)


def test_alias_bomb_in_an_override_does_not_hang():
    names = "abcdefghi"
    value = "[&a [1, 1, 1, 1, 1, 1, 1, 1, 1]"
    for i in range(1, 9):
        value += f", &{names[i]} [" + ", ".join([f"*{names[i - 1]}"] * 9) + "]"
    value += "]"
    for key in ("foo", "tour", "targets", "description"):
        with pytest.raises(ScenarioError):
            load_scenario("paper", [f"{key}={value}"])


def test_huge_file_is_refused(write_yaml, paper_data):
    paper_data["description"] = "x" * MAX_FILE_BYTES
    assert_rejected("", load_scenario, write_yaml(paper_data))
    paper_data["description"] = "x" * 1000
    assert load_scenario(write_yaml(paper_data)).description == "x" * 1000


def test_unreadable_missing_directory_and_binary_files(tmp_path, write_yaml, monkeypatch):
    assert_rejected("", load_scenario, tmp_path / "missing.yaml")
    assert_rejected("", load_scenario, "no-such-bundled-scenario")
    assert_rejected("", load_scenario, "x" * 5000)  # the OS refuses the name itself
    assert_rejected("", load_scenario, tmp_path)  # a directory
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(b"\xff\xfe\x00\x81team: 1")
    assert_rejected("", load_scenario, binary)
    # unreadable: the test may run as root, so make the read itself fail
    path = write_yaml("name: x\n")

    def refuse(*args, **kwargs):
        raise PermissionError(13, "Permission denied")

    monkeypatch.setattr(windward.io.os, "open", refuse)
    err = assert_rejected("", load_scenario, path)
    assert "Permission denied" in str(err)


# --------------------------------------------------------------------------- grid components


def _grid_component(path):
    return {"type": "grid", "path": str(path), "origin": [0.0, 0.0], "spacing_m": 1.0}


@pytest.mark.parametrize("section", ["field", "belief.prior"])
def test_grid_component_paths_resolve_against_the_scenario_file(
    section, write_yaml, paper_data, tmp_path, monkeypatch
):
    values = np.arange(5 * 4 * 2, dtype=float).reshape(5, 4, 2)
    (tmp_path / "sub").mkdir()
    np.save(tmp_path / "sub" / "f.npy", values)
    holder = paper_data["field"] if section == "field" else paper_data["belief"]["prior"]
    holder["components"] = [_grid_component("f.npy")]
    path = write_yaml(paper_data, "sub/scenario.yaml")
    monkeypatch.chdir(tmp_path)  # a relative path must not resolve against the cwd
    s = load_scenario(path)
    comps = s.field.components if section == "field" else s.belief.prior.components
    assert comps[0].path == str((tmp_path / "sub" / "f.npy").resolve())


@pytest.mark.parametrize(
    "make",
    [
        "missing",
        "empty",
        "text",
        "npz",
        "strings",
        "objects",
        "truncated",
        "shape2d",
        "shape_one_row",
        "three_channels",
        "nan",
        "inf",
    ],
)
@pytest.mark.parametrize("section", ["field", "belief.prior"])
def test_missing_or_invalid_npy_is_rejected(make, section, tmp_path, write_yaml, paper_data):
    f = tmp_path / "f.npy"
    if make == "empty":
        f.write_bytes(b"")
    elif make == "text":
        f.write_text("not an array")
    elif make == "npz":
        np.savez(tmp_path / "f", a=np.zeros((3, 3, 2)))
        (tmp_path / "f.npz").rename(f)
    elif make == "strings":
        np.save(f, np.full((3, 3, 2), "a"))
    elif make == "objects":
        np.save(f, np.empty((3, 3, 2), dtype=object), allow_pickle=True)
    elif make == "truncated":
        np.save(f, np.zeros((6, 6, 2)))
        f.write_bytes(f.read_bytes()[:-50])
    elif make != "missing":
        arr = {
            "shape2d": np.zeros((3, 3)),
            "shape_one_row": np.zeros((1, 5, 2)),
            "three_channels": np.zeros((3, 3, 3)),
            "nan": np.where(np.eye(3)[..., None], np.nan, 0.0) * np.ones((3, 3, 2)),
            "inf": np.full((3, 3, 2), np.inf),
        }[make]
        np.save(f, arr)
    holder = paper_data["field"] if section == "field" else paper_data["belief"]["prior"]
    holder["components"].append(_grid_component("f.npy"))
    index = len(holder["components"]) - 1
    assert_rejected(f"{section}.components.{index}.path", load_scenario, write_yaml(paper_data))
