"""Scenario schema, loading and ``--set`` overrides.

A scenario is one YAML file that says everything a run needs: the world, the
true disturbance field, the team's prior belief, the vehicles, the targets and
the settings of every planning level. :func:`load_scenario` reads a bundled
name or a path, applies dotted ``key=value`` overrides, validates the result
with pydantic and then checks what pydantic cannot see (targets inside
obstacles, ``k`` against the number of targets, ...). Every rejection is a
:class:`ScenarioError` whose message starts with the offending field path.
Every number has a physical range with its unit (``windward schema`` shows them); a
scenario must fit a memory and wall-time budget (:mod:`windward.budget`, checked
before the grid is allocated) and every target must be reachable from every start
(issue 12: a scenario that validates runs to the end). Files and YAML are read by
:mod:`windward.inputs`.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import (
    AfterValidator,
    BaseModel,
    ConfigDict,
    Field,
    StrictBool,
    StrictInt,
    ValidationError,
    field_validator,
)

from windward.budget import DEFAULT_BUDGET, Budget, BudgetError, check_budget
from windward.geometry import occupancy_grid, point_in_obstacle, world_grid
from windward.inputs import (
    MAX_FILE_BYTES,
    MAX_FORCE_N,
    MAX_GRID_SAMPLES,
    MAX_YAML_NODES,
    ScenarioError,
    check_grid_file,
    parse_override,
    read_text_file,
    safe_yaml_load,
    scenario_error_from,
)

__all__ = [
    "ScenarioError",
    "Scenario",
    "load_scenario",
    "apply_overrides",
    "parse_override",
    "bundled_scenarios",
    "scenario_json_schema",
    "check_plain_name",
    "PlainName",
    "read_text_file",
    "safe_yaml_load",
    "scenario_error_from",
    "check_consistency",
    "MAX_FILE_BYTES",
    "MAX_FORCE_N",
    "MAX_GRID_SAMPLES",
    "MAX_YAML_NODES",
]

GRAVITY_MPS2 = 9.81


# --------------------------------------------------------------------------- schema


MAX_SEED = 2**32 - 1  # numpy SeedSequence entropy: one unsigned 32-bit word

class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


Vec2 = tuple[float, float]

NAME_MAX_CHARS = 64
_PLAIN_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]*")
_CONTROL = re.compile(r"[\x00-\x1f\x7f]")


def check_plain_name(value: str) -> str:
    """A name that is safe as one path component: letters, digits and ``-_.``, starting
    with a letter or digit (so never ``.``, ``..`` or hidden), at most 64 characters.

    Raises
    ------
    ValueError
        With the rule, for pydantic to report under the field's path.
    """
    if len(value) > NAME_MAX_CHARS or not _PLAIN_NAME.fullmatch(value):
        raise ValueError(
            f"must be a plain name: 1-{NAME_MAX_CHARS} letters, digits, '-', '_' or '.', "
            "starting with a letter or digit (it names output files and directories)"
        )
    return value


def _check_label(value: str | None) -> str | None:
    if value is not None and (len(value) > NAME_MAX_CHARS or _CONTROL.search(value)):
        raise ValueError(f"must be at most {NAME_MAX_CHARS} characters, no control characters")
    return value


PlainName = Annotated[str, AfterValidator(check_plain_name)]
Label = Annotated[
    str | None,
    AfterValidator(_check_label),
    Field(description=f"optional label (at most {NAME_MAX_CHARS} characters), used in "
          "messages and figures"),
]
PositiveFloat = Annotated[float, Field(gt=0)]
NonNegFloat = Annotated[float, Field(ge=0)]


def num(default: Any, lo: float, hi: float, unit: str, text: str, *, gt: bool = False,
        lt: bool = False) -> Any:
    """A numeric field in [lo, hi] (``gt``/``lt``: open ends) with its unit and range in
    the description, which ``windward schema`` shows beside minimum and maximum."""
    left, right = "(" if gt else "[", ")" if lt else "]"
    bounds = {"gt" if gt else "ge": lo, "lt" if lt else "le": hi}
    unit_text = f" {unit}" if unit else ""

    def fmt(v: float) -> str:
        return str(v) if isinstance(v, int) else f"{v:g}"

    return Field(default, **bounds,
                 description=f"{text}; range {left}{fmt(lo)}, {fmt(hi)}{right}{unit_text}")


MAX_COORD_M = 1e4  # |y|, |z| of any point (m): a 20 km square
Coord = Annotated[float, Field(ge=-MAX_COORD_M, le=MAX_COORD_M)]
Point = tuple[Coord, Coord]
Force = Annotated[float, Field(ge=-MAX_FORCE_N, le=MAX_FORCE_N)]
ForceVec = tuple[Force, Force]
Unitless = Annotated[float, Field(ge=-1e3, le=1e3)]
GustStd = Annotated[float, Field(ge=0, le=MAX_FORCE_N)]


class Rect(_Model):
    """Axis-aligned rectangle in the y-z plane, metres."""

    y_min: float = num(..., -MAX_COORD_M, MAX_COORD_M, "m", "lower y edge")
    y_max: float = num(..., -MAX_COORD_M, MAX_COORD_M, "m", "upper y edge")
    z_min: float = num(..., -MAX_COORD_M, MAX_COORD_M, "m", "lower z edge")
    z_max: float = num(..., -MAX_COORD_M, MAX_COORD_M, "m", "upper z edge")
    name: Label = None

    def model_post_init(self, __context: Any) -> None:
        if not self.y_max > self.y_min:
            raise ValueError(f"y_max ({self.y_max}) must be > y_min ({self.y_min})")
        if not self.z_max > self.z_min:
            raise ValueError(f"z_max ({self.z_max}) must be > z_min ({self.z_min})")

    def contains(self, y: float, z: float, margin: float = 0.0) -> bool:
        return (
            self.y_min - margin <= y <= self.y_max + margin
            and self.z_min - margin <= z <= self.z_max + margin
        )


class WorldConfig(_Model):
    """The planar workspace: bounds, grid resolution and obstacles."""

    bounds: Rect = Field(
        default_factory=lambda: Rect(y_min=0.0, y_max=20.0, z_min=0.0, z_max=10.0),
        description="workspace bounds (m); must be a whole number of cells",
    )
    cell_size_m: float = num(
        0.5, 0.01, 100.0, "m", "edge of one grid cell, for the belief, the cost map and A*"
    )
    obstacles: list[Rect] = Field(default_factory=list, max_length=1000,
                                  description="rectangular obstacles (m), at most 1000")


# --- true disturbance field components (discriminated by ``type``)


class _Component(_Model):
    gust_std_N: GustStd | tuple[GustStd, GustStd] = Field(
        0.0,
        description="std of the gust noise (N) per axis (y, z); its variance is multiplied by "
        "the component's local envelope in [0, 1]; one value for both axes or [y, z]; "
        f"range [0, {MAX_FORCE_N:g}] N",
    )

    @field_validator("gust_std_N", mode="before")
    @classmethod
    def _gust_range(cls, v):
        # before the union: one clear message instead of one per union member
        values = v if isinstance(v, list | tuple) else [v]
        numbers = [x for x in values if isinstance(x, int | float) and not isinstance(x, bool)]
        if any(not 0 <= x <= MAX_FORCE_N for x in numbers):
            raise ValueError(f"gust std must be in [0, {MAX_FORCE_N:g}] N")
        return v


class UniformComponent(_Component):
    """A constant force everywhere."""

    type: Literal["uniform"]
    force_N: ForceVec = Field(
        description=f"force (dy, dz); each in [-{MAX_FORCE_N:g}, {MAX_FORCE_N:g}] N")


class JetComponent(_Component):
    """An elongated Gaussian draught (HVAC outlet, plume) along ``direction``."""

    type: Literal["jet"]
    center: Point = Field(description="centre of the jet (m)")
    direction: tuple[Unitless, Unitless] = Field(
        description="direction of the force (need not be unit length); components in "
        "[-1000, 1000], length >= 1e-6")
    strength_N: float = num(..., -MAX_FORCE_N, MAX_FORCE_N, "N",
                            "peak force magnitude at the centre")
    width_m: float = num(..., 1e-3, MAX_COORD_M, "m", "Gaussian sigma across the jet axis")
    length_m: float = num(1e9, 1e-3, 1e9, "m",
                          "Gaussian sigma along the jet axis; default: unbounded")

    @field_validator("direction")
    @classmethod
    def _nonzero(cls, v):
        if not math.hypot(*v) >= 1e-6:
            raise ValueError("direction must be a non-zero vector (length >= 1e-6)")
        return v


class VortexComponent(_Component):
    """A smooth vortex; the tangential force peaks at ``strength_N`` on the core radius."""

    type: Literal["vortex"]
    center: Point = Field(description="vortex centre (m)")
    strength_N: float = num(..., -MAX_FORCE_N, MAX_FORCE_N, "N",
                            "peak tangential force; > 0 counter-clockwise")
    core_radius_m: float = num(..., 1e-3, MAX_COORD_M, "m", "radius of peak force")


class GridComponent(_Component):
    """A gridded field from a ``.npy`` file of shape (ny, nz, 2), bilinear in between."""

    type: Literal["grid"]
    path: str = Field(max_length=4096,
                      description=".npy file (relative paths: to the scenario file); a finite "
                      f"(ny, nz, 2) array of forces in [-{MAX_FORCE_N:g}, {MAX_FORCE_N:g}] N")
    origin: Point = Field(description="(y, z) of the first sample (m)")
    spacing_m: float = num(..., 1e-3, MAX_COORD_M, "m", "sample spacing")


Component = Annotated[
    UniformComponent | JetComponent | VortexComponent | GridComponent,
    Field(discriminator="type"),
]


class FieldConfig(_Model):
    """A disturbance field as a sum of components."""

    components: list[Component] = Field(default_factory=list, max_length=100,
                                        description="at most 100 components")


class NoiseRegion(_Model):
    """A rectangle where the process noise Sigma_w is multiplied (Sect. 4: centre 3x)."""

    rect: Rect
    multiplier: float = num(..., 1e-3, 1e3, "", "factor on Sigma_w inside the rectangle")


class BeliefConfig(_Model):
    """The team's Kalman-filter belief of the disturbance (Sect. 2.2)."""

    prior: FieldConfig = Field(
        default_factory=FieldConfig,
        description="prior mean of the disturbance, as field components (empty: zero)",
    )
    # near-exact beliefs (1e-9 N, 1e-12 N^2/s) are legitimate oracles; zero is not allowed
    prior_std_N: float = num(1.0, 1e-9, MAX_FORCE_N, "N", "prior std per axis in every cell")
    process_noise_N2_per_s: float = num(
        0.01, 1e-12, 100.0, "N^2/s", "Sigma_w per axis: variance growth rate of every cell"
    )
    process_noise_regions: list[NoiseRegion] = Field(
        default_factory=list, max_length=100,
        description="regions where Sigma_w is multiplied (at most 100)"
    )
    measurement_noise_std_N: float = num(
        0.3, 1e-3, MAX_FORCE_N, "N", "std per axis of one observation's noise R, used by the "
        "filter"
    )
    measurement_rate_hz: float = num(10.0, 0.01, 1000.0, "Hz",
                                     "observations per second (at most one per mission.dt_s)")


class VehicleConfig(_Model):
    """2-D quadrotor in the y-z plane and its backstepping controller (eq. 1)."""

    mass_kg: float = num(0.5, 0.01, 100.0, "kg", "vehicle mass")
    inertia_kgm2: float = num(0.0025, 1e-6, 100.0, "kg m^2", "moment of inertia about the x axis")
    kp: float = num(4.0, 1e-3, 1e4, "N/m", "position gain")
    kv: float = num(3.0, 1e-3, 1e4, "N s/m", "velocity gain")
    kR: float = num(0.5, 1e-6, 1e4, "N m/rad", "attitude gain")
    kOmega: float = num(0.06, 1e-6, 1e4, "N m s/rad", "attitude-rate gain")
    max_thrust_N: float = num(9.0, 0.01, 1e4, "N", "thrust limit (must exceed the weight)")
    max_moment_Nm: float = num(0.5, 1e-4, 1e3, "N m", "|moment| limit")
    max_pitch_rad: float = num(0.6, 0.01, 1.5, "rad", "pitch beyond which a plan is infeasible")
    radius_m: float = num(0.2, 0.01, 10.0, "m", "vehicle radius; obstacles are inflated by it")
    sensor_noise_std_N: float = num(
        0.1, 0.0, MAX_FORCE_N, "N", "std per axis of the force sensor's noise, in the simulation"
    )


class TeamConfig(_Model):
    starts: list[Point] = Field(min_length=1, max_length=500,
                                description="one start position per vehicle (m), 1 to 500")


class Target(_Model):
    position: Point = Field(description="target location (m)")
    name: Label = None


class RoutingConfig(_Model):
    """Top level: navigation graph and assignment router (Sects. 2.2, 3.1, 3.3)."""

    k_nearest: StrictInt = num(
        4, 1, 100, "", "edges from each vertex to its k nearest targets (< number of targets)"
    )
    beta: float = num(
        1.0, 0.0, 1e3, "1/N", "weight of the cost map in the traversal cost "
        "|c_a - c_b| (1 + beta (m_a + m_b) / 2); shared by routing and the global planner",
    )
    delta: float = num(
        20.0, 0.0, 1e6, "cost units", "vertex weight delta of Sect. 3.1, scaled by lambda_i"
    )
    backend: Literal["assignment", "ortools"] = "assignment"
    fallback: Literal["all", "unserved"] = Field(
        "all", description="when the k-NN graph has no vertex-disjoint route system to the "
        "goals, add direct start -> goal edges from every start ('all'; the paper's "
        "scenarios) or only from the starts a maximum system leaves unserved ('unserved': "
        "far fewer edges to cost on a big team, other routes; every start again if those "
        "still admit none)",
    )
    ortools_time_limit_s: float = num(1.0, 0.01, 3600.0, "s", "OR-Tools search time per event")
    visit_radius_m: float = num(
        0.25, 1e-3, 50.0, "m", "a target is visited within this distance of its cell centre; "
        "at most half the cell size, so a visit observes the target's cell",
    )


class CLRRTConfig(_Model):
    """Closed-loop RRT local planner (Kuwata et al. 2009)."""

    expansions: StrictInt = num(
        200, 1, 100_000, "", "expansions per replan (deterministic budget)"
    )
    batch_size: StrictInt = num(50, 1, 10_000, "", "expansions simulated at once")
    wall_clock_budget_s: float | None = num(
        None, 1e-3, 60.0, "s", "optional time budget per replan; not deterministic"
    )
    horizon_s: float = num(3.0, 0.1, 600.0, "s", "how far ahead the local goal lies")
    sample_std_m: float = num(1.0, 1e-3, MAX_COORD_M, "m",
                              "spread of samples around the global path")
    rollout_dt_s: float = num(0.05, 1e-3, 0.1, "s", "integration step of branch rollouts")
    max_saturation_s: float = num(
        0.5, 0.0, 600.0, "s", "longest time thrust may sit at a limit in a feasible branch"
    )
    segment_s: float = num(
        1.0, 0.01, 60.0, "s at nominal speed",
        "longest straight reference segment of one expansion"
    )
    clearance_m: float = num(
        0.25, 0.0, 10.0, "m", "safety margin: least gap between a branch's body and an "
        "obstacle or wall; a root inside it may only move away. 0.25: above the 99th "
        "percentile of the tracking error on `paper` (0.15-0.20 m) and <= visit_radius_m "
        "(targets reachable)"
    )
    separation_m: float = num(
        0.7, 0.0, 100.0, "m", "least distance between a branch and another vehicle's "
        "committed predicted trajectory (centre to centre). 0.7: two radii (0.4) + sqrt(2) x "
        "the 99th-percentile tracking error (0.2 m) of two independent vehicles"
    )


class PlanningConfig(_Model):
    """Per-vehicle trajectory planning (Sect. 3.2)."""

    disturbance_aware: StrictBool = Field(
        True, description="false: both planners assume zero disturbance and a zero cost map"
    )
    nominal_speed_mps: float = num(1.0, 0.01, 100.0, "m/s", "cruise speed of the plans")
    max_accel_mps2: float = num(1.0, 0.01, 100.0, "m/s^2", "acceleration limit of the plans")
    clrrt: CLRRTConfig = Field(default_factory=CLRRTConfig)


class MissionConfig(_Model):
    duration_s: float = num(600.0, 0.0, 1e7, "s", "simulated time (>= dt_s)", gt=True)
    dt_s: float = num(0.01, 1e-4, 0.05, "s", "simulation step of the true dynamics (RK4)")
    replan_period_s: float = num(0.5, 1e-4, 3600.0, "s", "CL-RRT replan period (>= dt_s)")
    record_period_s: float = num(0.5, 1e-4, 1e5, "s", "time-series sampling period")
    seed: StrictInt = num(0, 0, MAX_SEED, "", "seed of every random stream of the run")


class MetricsConfig(_Model):
    """How the run's summary metrics are computed (Sect. 4, Fig. 9)."""

    warmup_s: float = num(
        60.0, 0.0, 1e7, "s", "warm-up excluded from steady_mean_target_uncertainty: the "
        "decay from the prior (about 30 s on `paper`) is over by then; a run no longer than "
        "the warm-up has no steady mean (null)")


class Scenario(_Model):
    """A complete, validated scenario. Build one with :func:`load_scenario`."""

    name: PlainName = Field(
        "unnamed", description=f"plain name (1-{NAME_MAX_CHARS} of A-Z a-z 0-9 - _ ., starting "
        "with a letter or digit): it names run directories and figure files"
    )
    description: str = Field("", max_length=2000, description="free text (<= 2000 characters)")
    world: WorldConfig = Field(default_factory=WorldConfig)
    field: FieldConfig = Field(default_factory=FieldConfig, description="the TRUE disturbance")
    belief: BeliefConfig = Field(default_factory=BeliefConfig)
    vehicle: VehicleConfig = Field(default_factory=VehicleConfig)
    team: TeamConfig
    targets: list[Target] = Field(min_length=2, max_length=5000,
                                  description="2 to 5000 targets (more than vehicles)")
    tour: list[Annotated[StrictInt, Field(ge=0, le=4999)]] | None = Field(
        None, max_length=5000,
        description="manual tour: a permutation of target indices (tour strategy)"
    )
    routing: RoutingConfig = Field(default_factory=RoutingConfig)
    planning: PlanningConfig = Field(default_factory=PlanningConfig)
    mission: MissionConfig = Field(default_factory=MissionConfig)
    metrics: MetricsConfig = Field(default_factory=MetricsConfig)

    @property
    def n_vehicles(self) -> int:
        return len(self.team.starts)

    def to_yaml(self) -> str:
        """The resolved scenario as YAML (round-trips through :func:`load_scenario`)."""
        return yaml.safe_dump(self.model_dump(mode="json"), sort_keys=False)


def scenario_json_schema() -> dict:
    """JSON Schema of a scenario file."""
    return Scenario.model_json_schema()


# --------------------------------------------------------------------------- loading


def bundled_scenarios() -> list[str]:
    """Names of the scenarios shipped inside the package."""
    root = resources.files("windward") / "scenarios"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".yaml"))


def _read_text(name_or_path: str | Path) -> tuple[str, Path | None]:
    """Text of a bundled scenario or file; the directory relative paths resolve against."""
    path = Path(name_or_path)
    try:
        exists = path.exists()
    except (OSError, ValueError):  # e.g. a name too long for the file system
        exists = False
    if not exists and isinstance(name_or_path, str) and name_or_path in bundled_scenarios():
        res = resources.files("windward") / "scenarios" / f"{name_or_path}.yaml"
        return res.read_text(encoding="utf-8"), None
    if not exists:
        known = ", ".join(bundled_scenarios())
        raise ScenarioError(
            "",
            f"no scenario file or bundled scenario named {str(name_or_path)!r} "
            f"(bundled: {known})",
        )
    text = read_text_file(path, MAX_FILE_BYTES)
    return text, path.resolve().parent


def _set_path(data: Any, parts: list[str], value: Any, full: str) -> None:
    node = data
    for i, part in enumerate(parts):
        last = i == len(parts) - 1
        where = ".".join(parts[: i + 1])
        if isinstance(node, list):
            try:
                idx = int(part)
            except ValueError:
                raise ScenarioError(where, f"{part!r} is not a list index ({full})") from None
            if not -len(node) <= idx < len(node):
                raise ScenarioError(where, f"index {idx} out of range (length {len(node)})")
            if last:
                node[idx] = value
            else:
                node = node[idx]
        elif isinstance(node, dict):
            if last:
                node[part] = value
            else:
                if node.get(part) is None:
                    node[part] = {}
                node = node[part]
        else:
            raise ScenarioError(where, f"cannot set a key inside a {type(node).__name__} ({full})")


def _apply_raw_overrides(data: dict, overrides: Iterable[str]) -> dict:
    for text in overrides:
        parts, value = parse_override(text)
        _set_path(data, parts, value, text)
    return data


# pydantic puts union member tags in error locations; they are not field names
_UNION_TAGS = frozenset({"uniform", "jet", "vortex", "grid", "float", "tuple[float, float]",
                         "constrained-float", "function-after[_check_label(), str]",
                         "function-after[_check_label(), nullable[str]]"})


def _validate(data: Any, base_dir: Path | None, budget: Budget = DEFAULT_BUDGET) -> Scenario:
    if not isinstance(data, dict):
        raise ScenarioError(
            "", f"a scenario must be a mapping of sections, got {type(data).__name__}"
        )
    try:
        scenario = Scenario.model_validate(data)
    except ValidationError as exc:
        raise scenario_error_from(exc, union_tags=_UNION_TAGS, model=Scenario) from None
    scenario = _resolve_paths(scenario, base_dir)
    check_consistency(scenario, budget)
    return scenario


def _resolve_paths(scenario: Scenario, base_dir: Path | None) -> Scenario:
    """Make gridded-field paths absolute (relative to the scenario file's folder)."""
    data = scenario.model_dump(mode="json")
    changed = False
    for section in (("field",), ("belief", "prior")):
        holder = data
        for key in section:
            holder = holder[key]
        for comp in holder["components"]:
            if comp["type"] == "grid" and not Path(comp["path"]).is_absolute():
                comp["path"] = str(((base_dir or Path.cwd()) / comp["path"]).resolve())
                changed = True
    return Scenario.model_validate(data) if changed else scenario


def check_consistency(s: Scenario, budget: Budget = DEFAULT_BUDGET) -> None:
    """Checks across fields that the schema alone cannot express: whole cells, vehicle
    stability, the resource budget (before the grid is allocated), points inside the
    bounds and outside obstacles, reachability, counts, periods, grid field files.

    Raises
    ------
    ScenarioError
        naming the first offending field.
    """

    b = s.world.bounds
    cell = s.world.cell_size_m
    for axis, lo, hi in (("y", b.y_min, b.y_max), ("z", b.z_min, b.z_max)):
        cells = (hi - lo) / cell
        if abs(cells - round(cells)) > 1e-6 or round(cells) < 2:
            raise ScenarioError(
                "world.cell_size_m",
                f"the {axis} extent {hi - lo:g} m is not a whole number (>= 2) of {cell:g} m cells",
            )
    v = s.vehicle
    weight = v.mass_kg * GRAVITY_MPS2
    if v.max_thrust_N <= weight:
        raise ScenarioError(
            "vehicle.max_thrust_N",
            f"{v.max_thrust_N:g} N cannot hold the vehicle's weight {weight:.3g} N",
        )
    # Closed loop (eq. 1) is stable for positive gains when the attitude loop is
    # clearly faster than the position loop (time-scale separation of backstepping);
    # we require its natural frequency to be at least 3x and both loops not under-damped
    # beyond zeta = 0.2.
    w_pos = math.sqrt(v.kp / v.mass_kg)
    w_att = math.sqrt(v.kR / v.inertia_kgm2)
    zeta_pos = v.kv / (2 * math.sqrt(v.kp * v.mass_kg))
    zeta_att = v.kOmega / (2 * math.sqrt(v.kR * v.inertia_kgm2))
    if w_att < 3 * w_pos:
        raise ScenarioError(
            "vehicle.kR",
            f"attitude loop ({w_att:.3g} rad/s) must be >= 3x faster than the position loop "
            f"({w_pos:.3g} rad/s) for the backstepping closed loop to be stable",
        )
    if zeta_pos < 0.2:
        raise ScenarioError("vehicle.kv", f"position loop damping {zeta_pos:.2g} < 0.2: unstable")
    if zeta_att < 0.2:
        raise ScenarioError(
            "vehicle.kOmega", f"attitude loop damping {zeta_att:.2g} < 0.2: unstable"
        )
    if v.max_pitch_rad >= math.pi / 2:
        raise ScenarioError("vehicle.max_pitch_rad", "must be < pi/2")

    for i, ob in enumerate(s.world.obstacles):
        if not (b.y_min <= ob.y_min and ob.y_max <= b.y_max and b.z_min <= ob.z_min
                and ob.z_max <= b.z_max):
            raise ScenarioError(f"world.obstacles.{i}", "obstacle lies (partly) outside the bounds")
    try:
        check_budget(s, budget)  # pure arithmetic: nothing is allocated before it passes
    except BudgetError as exc:
        raise ScenarioError(exc.field, exc.reason) from None
    grid = world_grid(s.world)
    occupied = occupancy_grid(grid, s.world.obstacles, v.radius_m)

    def check_point(path: str, p: Vec2) -> None:
        y, z = p
        if not b.contains(y, z):
            raise ScenarioError(
                path,
                f"({y:g}, {z:g}) lies outside the bounds "
                f"y [{b.y_min:g}, {b.y_max:g}], z [{b.z_min:g}, {b.z_max:g}]",
            )
        for j, ob in enumerate(s.world.obstacles):
            if point_in_obstacle((y, z), [ob], v.radius_m):  # Euclidean, as in occupancy
                label = ob.name or f"#{j}"
                raise ScenarioError(
                    path,
                    f"({y:g}, {z:g}) lies inside obstacle {label} "
                    f"(inflated by the vehicle radius {v.radius_m:g} m)",
                )
        iy, iz = grid.cell_of((y, z))
        if occupied[iy, iz]:
            raise ScenarioError(
                path, f"({y:g}, {z:g}) falls in a grid cell blocked by an inflated obstacle"
            )

    for i, t in enumerate(s.targets):
        check_point(f"targets.{i}.position", t.position)
    for i, p in enumerate(s.team.starts):
        check_point(f"team.starts.{i}", p)
    check_starts_apart(s)
    check_reachable(s, grid, occupied)
    n, m = s.n_vehicles, len(s.targets)
    if n >= m:
        # with n = m every target is a goal, and the paper's rule (Sect. 3.3: keep the
        # unvisited goals, add the most uncertain others) leaves an arriving vehicle only
        # the target it stands on: it would be re-routed to it at every tick
        raise ScenarioError(
            "team.starts", f"{n} vehicles but {m} targets: need more targets than vehicles"
        )
    if s.routing.k_nearest >= m:
        raise ScenarioError(
            "routing.k_nearest", f"k = {s.routing.k_nearest} must be < the number of targets ({m})"
        )
    if s.tour is not None and sorted(s.tour) != list(range(m)):
        raise ScenarioError("tour", f"must be a permutation of the target indices 0..{m - 1}")
    for i, region in enumerate(s.belief.process_noise_regions):
        r = region.rect
        if r.y_max <= b.y_min or r.y_min >= b.y_max or r.z_max <= b.z_min or r.z_min >= b.z_max:
            raise ScenarioError(f"belief.process_noise_regions.{i}.rect", "lies outside the bounds")
    if s.routing.visit_radius_m > cell / 2 + 1e-12:
        raise ScenarioError(
            "routing.visit_radius_m",
            f"{s.routing.visit_radius_m:g} m exceeds half the cell size ({cell / 2:g} m): a "
            "visit could miss the target's cell, whose uncertainty it should reduce",
        )
    mission = s.mission
    if mission.dt_s > 0.05:
        raise ScenarioError(
            "mission.dt_s", f"{mission.dt_s:g} s is too coarse for RK4 here (<= 0.05)"
        )
    if mission.record_period_s < mission.dt_s:
        raise ScenarioError("mission.record_period_s", "must be >= mission.dt_s")
    if s.belief.measurement_rate_hz * mission.dt_s > 1 + 1e-9:
        raise ScenarioError(
            "belief.measurement_rate_hz",
            f"{s.belief.measurement_rate_hz:g} Hz is more than one observation per "
            f"mission.dt_s ({1 / mission.dt_s:g} Hz)",
        )
    if mission.replan_period_s < mission.dt_s:
        raise ScenarioError("mission.replan_period_s", "must be >= mission.dt_s")
    if mission.duration_s < mission.dt_s:
        raise ScenarioError("mission.duration_s", "must be >= mission.dt_s")
    if s.planning.clrrt.rollout_dt_s > 0.1:
        raise ScenarioError("planning.clrrt.rollout_dt_s", "must be <= 0.1 s for a stable rollout")
    for section in ("field", "belief.prior"):
        comps = s.field.components if section == "field" else s.belief.prior.components
        for i, comp in enumerate(comps):
            if comp.type == "grid":
                check_grid_file(f"{section}.components.{i}.path", comp.path)


def check_starts_apart(s: Scenario) -> None:
    """Starts at least two vehicle radii plus ``planning.clrrt.clearance_m`` apart (centre
    to centre): two vehicles that start closer already collide or break the margin.

    Raises
    ------
    ScenarioError
        At ``team.starts.J`` naming the start ``I`` it is too close to.
    """
    least = 2 * s.vehicle.radius_m + s.planning.clrrt.clearance_m
    starts = s.team.starts
    for j in range(1, len(starts)):
        for i in range(j):
            d = math.dist(starts[i], starts[j])
            if d < least:
                raise ScenarioError(
                    f"team.starts.{j}",
                    f"({starts[j][0]:g}, {starts[j][1]:g}) is {d:.3g} m from team.starts.{i}; "
                    f"starts must be >= 2 x vehicle.radius_m + planning.clrrt.clearance_m = "
                    f"{least:g} m apart",
                )


def check_reachable(s: Scenario, grid, occupied) -> None:
    """Every target reachable from every start through free cells (4-connected: the
    router's 8-connected grid takes a diagonal step only past two free cells, so its
    components are the same). Connected components by ``scipy.ndimage.label``, an
    implementation independent of the router's Dijkstra.

    Raises
    ------
    ScenarioError
        At ``targets.J.position`` naming the first start it cannot be reached from.
    """
    import numpy as np
    from scipy import ndimage

    labels, _ = ndimage.label(~np.asarray(occupied, dtype=bool))
    start_cells = grid.cell_of(np.array(s.team.starts, dtype=float))
    target_cells = grid.cell_of(np.array([t.position for t in s.targets], dtype=float))
    start_label = labels[start_cells[:, 0], start_cells[:, 1]]
    target_label = labels[target_cells[:, 0], target_cells[:, 1]]
    for j, lab in enumerate(target_label):
        cut = np.flatnonzero(start_label != lab)
        if len(cut):
            i = int(cut[0])
            t = s.targets[j]
            label = f" {t.name!r}" if t.name else ""
            raise ScenarioError(
                f"targets.{j}.position",
                f"target {j}{label} at ({t.position[0]:g}, {t.position[1]:g}) cannot be reached "
                f"from team.starts.{i} ({s.team.starts[i][0]:g}, {s.team.starts[i][1]:g}): "
                "obstacles (inflated by vehicle.radius_m) wall it off",
            )


def apply_overrides(scenario: Scenario, overrides: Iterable[str],
                    budget: Budget = DEFAULT_BUDGET) -> Scenario:
    """A copy of ``scenario`` with dotted ``key=value`` overrides applied and re-validated
    (against ``budget``)."""
    data = scenario.model_dump(mode="json")
    return _validate(_apply_raw_overrides(data, overrides), None, budget)


def load_scenario(name_or_path: str | Path, overrides: Iterable[str] = (),
                  budget: Budget = DEFAULT_BUDGET) -> Scenario:
    """Load, override and validate a scenario.

    Parameters
    ----------
    name_or_path
        A bundled scenario name (``paper``, ``paper-center3x``, ``crossing``; see
        :func:`bundled_scenarios`) or the path of a YAML file.
    overrides
        Dotted ``key=value`` strings, values parsed as YAML, e.g.
        ``["mission.duration_s=120", "planning.disturbance_aware=false",
        "team.starts.0=[1, 2]"]``.
    budget
        The memory and wall-time budget the scenario must fit (:mod:`windward.budget`;
        default 8 GiB and 12 h), checked before anything is allocated.

    Returns
    -------
    Scenario
        Frozen, validated scenario.

    Raises
    ------
    ScenarioError
        The message names the offending field path and the reason.

    Examples
    --------
    >>> s = load_scenario("paper", ["mission.duration_s=60"])
    >>> s.mission.duration_s
    60.0
    """
    if isinstance(overrides, str):
        overrides = [overrides]  # one override given as a plain string
    text, base_dir = _read_text(name_or_path)
    data = safe_yaml_load(text)
    if not isinstance(data, dict):
        raise ScenarioError(
            "", f"a scenario must be a mapping of sections, got {type(data).__name__}"
        )
    data = _apply_raw_overrides(data, overrides)
    return _validate(data, base_dir, budget)
