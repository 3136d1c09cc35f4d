"""Scenario schema, loading and ``--set`` overrides.

A scenario is one YAML file that says everything a run needs: the world, the
true disturbance field, the team's prior belief, the vehicles, the targets and
the settings of every planning level. :func:`load_scenario` reads a bundled
name or a path, applies dotted ``key=value`` overrides, validates the result
with pydantic and then checks what pydantic cannot see (targets inside
obstacles, ``k`` against the number of targets, ...). Every rejection is a
:class:`ScenarioError` whose message starts with the offending field path.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from importlib import resources
from pathlib import Path
from typing import Annotated, Any, Literal

import yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    StrictBool,
    StrictInt,
    ValidationError,
    field_validator,
)

from windward.geometry import occupancy_grid, point_in_obstacle, world_grid

__all__ = [
    "ScenarioError",
    "Scenario",
    "load_scenario",
    "apply_overrides",
    "parse_override",
    "bundled_scenarios",
    "scenario_json_schema",
]

GRAVITY_MPS2 = 9.81
MAX_FILE_BYTES = 1 << 20  # a scenario is a few kB; 1 MiB is generous and bounded
MAX_YAML_NODES = 200_000  # after alias expansion: guards against "billion laughs"


class ScenarioError(ValueError):
    """A scenario (or sweep) file or override is invalid.

    The message starts with the dotted path of the offending field, then the
    reason, e.g. ``vehicle.mass_kg: must be > 0 (got -1.0)``.
    """

    def __init__(self, path: str, reason: str):
        self.path = path
        self.reason = reason
        super().__init__(f"{path}: {reason}" if path else reason)


# --------------------------------------------------------------------------- schema


class _Model(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False)


Vec2 = tuple[float, float]
PositiveFloat = Annotated[float, Field(gt=0)]
NonNegFloat = Annotated[float, Field(ge=0)]


class Rect(_Model):
    """Axis-aligned rectangle in the y-z plane, metres."""

    y_min: float
    y_max: float
    z_min: float
    z_max: float
    name: str | None = Field(None, description="optional label, used in messages and figures")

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
    cell_size_m: PositiveFloat = Field(
        0.5, description="edge of one grid cell (m), for the belief, the cost map and A*"
    )
    obstacles: list[Rect] = Field(default_factory=list, description="rectangular obstacles (m)")


# --- true disturbance field components (discriminated by ``type``)


class _Component(_Model):
    gust_std_N: float | Vec2 = Field(
        0.0,
        description="std of the gust noise (N) per axis (y, z); its variance is multiplied by "
        "the component's local envelope in [0, 1]; one value for both axes or [y, z]",
    )

    @field_validator("gust_std_N")
    @classmethod
    def _nonneg_gust(cls, v):
        vals = v if isinstance(v, tuple) else (v,)
        if any(x < 0 for x in vals):
            raise ValueError("gust std must be >= 0")
        return v


class UniformComponent(_Component):
    """A constant force everywhere."""

    type: Literal["uniform"]
    force_N: Vec2 = Field(description="force (dy, dz) in newtons")


class JetComponent(_Component):
    """An elongated Gaussian draught (HVAC outlet, plume) along ``direction``."""

    type: Literal["jet"]
    center: Vec2 = Field(description="centre of the jet (m)")
    direction: Vec2 = Field(description="direction of the force (need not be unit length)")
    strength_N: float = Field(description="peak force magnitude at the centre (N)")
    width_m: PositiveFloat = Field(description="Gaussian sigma across the jet axis (m)")
    length_m: PositiveFloat = Field(
        1e9, description="Gaussian sigma along the jet axis (m); default: unbounded"
    )

    @field_validator("direction")
    @classmethod
    def _nonzero(cls, v):
        if math.hypot(*v) == 0:
            raise ValueError("direction must be a non-zero vector")
        return v


class VortexComponent(_Component):
    """A smooth vortex; the tangential force peaks at ``strength_N`` on the core radius."""

    type: Literal["vortex"]
    center: Vec2 = Field(description="vortex centre (m)")
    strength_N: float = Field(description="peak tangential force (N); > 0 counter-clockwise")
    core_radius_m: PositiveFloat = Field(description="radius of peak force (m)")


class GridComponent(_Component):
    """A gridded field from a ``.npy`` file of shape (ny, nz, 2), bilinear in between."""

    type: Literal["grid"]
    path: str = Field(description=".npy file (relative paths: to the scenario file)")
    origin: Vec2 = Field(description="(y, z) of the first sample (m)")
    spacing_m: PositiveFloat = Field(description="sample spacing (m)")


Component = Annotated[
    UniformComponent | JetComponent | VortexComponent | GridComponent,
    Field(discriminator="type"),
]


class FieldConfig(_Model):
    """A disturbance field as a sum of components."""

    components: list[Component] = Field(default_factory=list)


class NoiseRegion(_Model):
    """A rectangle where the process noise Sigma_w is multiplied (Sect. 4: centre 3x)."""

    rect: Rect
    multiplier: PositiveFloat = Field(description="factor on Sigma_w inside the rectangle")


class BeliefConfig(_Model):
    """The team's Kalman-filter belief of the disturbance (Sect. 2.2)."""

    prior: FieldConfig = Field(
        default_factory=FieldConfig,
        description="prior mean of the disturbance, as field components (empty: zero)",
    )
    prior_std_N: PositiveFloat = Field(1.0, description="prior std per axis in every cell (N)")
    process_noise_N2_per_s: PositiveFloat = Field(
        0.01, description="Sigma_w per axis: variance growth rate of every cell (N^2/s)"
    )
    process_noise_regions: list[NoiseRegion] = Field(
        default_factory=list, description="regions where Sigma_w is multiplied"
    )
    measurement_noise_std_N: PositiveFloat = Field(
        0.3, description="std per axis of one observation's noise R, used by the filter (N)"
    )
    measurement_rate_hz: PositiveFloat = Field(10.0, description="observations per second")


class VehicleConfig(_Model):
    """2-D quadrotor in the y-z plane and its backstepping controller (eq. 1)."""

    mass_kg: PositiveFloat = 0.5
    inertia_kgm2: PositiveFloat = 0.0025
    kp: PositiveFloat = Field(4.0, description="position gain (N/m)")
    kv: PositiveFloat = Field(3.0, description="velocity gain (N s/m)")
    kR: PositiveFloat = Field(0.5, description="attitude gain (N m/rad)")
    kOmega: PositiveFloat = Field(0.06, description="attitude-rate gain (N m s/rad)")
    max_thrust_N: PositiveFloat = Field(9.0, description="thrust limit (N)")
    max_moment_Nm: PositiveFloat = Field(0.5, description="|moment| limit (N m)")
    max_pitch_rad: PositiveFloat = Field(0.6, description="pitch beyond which a plan is infeasible")
    radius_m: PositiveFloat = Field(0.2, description="vehicle radius (m); obstacles are inflated")
    sensor_noise_std_N: NonNegFloat = Field(
        0.1, description="std per axis of the force sensor's noise (N), in the simulation"
    )


class TeamConfig(_Model):
    starts: list[Vec2] = Field(min_length=1, description="one start position per vehicle (m)")


class Target(_Model):
    position: Vec2 = Field(description="target location (m)")
    name: str | None = None


class RoutingConfig(_Model):
    """Top level: navigation graph and assignment router (Sects. 2.2, 3.1, 3.3)."""

    k_nearest: StrictInt = Field(
        4, ge=1, description="edges from each vertex to its k nearest targets"
    )
    beta: NonNegFloat = Field(
        1.0,
        description="weight of the cost map in the traversal cost "
        "|c_a - c_b| (1 + beta (m_a + m_b) / 2), 1/N; shared by routing and the global planner",
    )
    delta: NonNegFloat = Field(
        20.0, description="vertex weight delta of Sect. 3.1, scaled by lambda_i (cost units)"
    )
    backend: Literal["assignment", "ortools"] = "assignment"
    ortools_time_limit_s: PositiveFloat = 1.0
    visit_radius_m: PositiveFloat = Field(
        0.25,
        description="a target is visited within this distance of its cell centre (m); "
        "at most half the cell size, so a visit observes the target's cell",
    )


class CLRRTConfig(_Model):
    """Closed-loop RRT local planner (Kuwata et al. 2009)."""

    expansions: StrictInt = Field(
        200, ge=1, description="expansions per replan (deterministic budget)"
    )
    batch_size: StrictInt = Field(50, ge=1, description="expansions simulated at once")
    wall_clock_budget_s: PositiveFloat | None = Field(
        None, description="optional time budget per replan (s); not deterministic"
    )
    horizon_s: PositiveFloat = Field(3.0, description="how far ahead the local goal lies (s)")
    sample_std_m: PositiveFloat = Field(1.0, description="spread of samples around the global path")
    rollout_dt_s: PositiveFloat = Field(0.05, description="integration step of branch rollouts (s)")
    max_saturation_s: NonNegFloat = Field(
        0.5, description="longest time thrust may sit at a limit in a feasible branch (s)"
    )
    segment_s: PositiveFloat = Field(
        1.0, description="longest straight reference segment of one expansion (s at nominal speed)"
    )
    clearance_m: NonNegFloat = Field(
        0.25, description="safety margin: least gap between a branch's body and an obstacle or "
        "wall (m); a root inside it may only move away. 0.25: above the 99th percentile of "
        "the tracking error on `paper` (0.15-0.20 m) and <= visit_radius_m (targets reachable)"
    )
    separation_m: NonNegFloat = Field(
        0.7, description="least distance between a branch and another vehicle's committed "
        "predicted trajectory (m, centre to centre). 0.7: two radii (0.4) + sqrt(2) x the "
        "99th-percentile tracking error (0.2 m) of two independent vehicles"
    )


class PlanningConfig(_Model):
    """Per-vehicle trajectory planning (Sect. 3.2)."""

    disturbance_aware: StrictBool = Field(
        True, description="false: both planners assume zero disturbance and a zero cost map"
    )
    nominal_speed_mps: PositiveFloat = 1.0
    max_accel_mps2: PositiveFloat = 1.0
    clrrt: CLRRTConfig = Field(default_factory=CLRRTConfig)


class MissionConfig(_Model):
    duration_s: PositiveFloat = 600.0
    dt_s: PositiveFloat = Field(0.01, description="simulation step of the true dynamics (s)")
    replan_period_s: PositiveFloat = Field(0.5, description="CL-RRT replan period (s)")
    record_period_s: PositiveFloat = Field(0.5, description="time-series sampling period (s)")
    seed: StrictInt = Field(0, ge=0)


class MetricsConfig(_Model):
    """How the run's summary metrics are computed (Sect. 4, Fig. 9)."""

    warmup_s: NonNegFloat = Field(
        60.0,
        description="warm-up (s, >= 0) excluded from steady_mean_target_uncertainty: the "
        "decay from the prior (about 30 s on `paper`) is over by then; a run no longer than "
        "the warm-up has no steady mean (null)",
    )


class Scenario(_Model):
    """A complete, validated scenario. Build one with :func:`load_scenario`."""

    name: str = "unnamed"
    description: str = ""
    world: WorldConfig = Field(default_factory=WorldConfig)
    field: FieldConfig = Field(default_factory=FieldConfig, description="the TRUE disturbance")
    belief: BeliefConfig = Field(default_factory=BeliefConfig)
    vehicle: VehicleConfig = Field(default_factory=VehicleConfig)
    team: TeamConfig
    targets: list[Target] = Field(min_length=1)
    tour: list[int] | None = Field(
        None, description="manual tour: a permutation of target indices (tour strategy)"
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
    if path.is_dir():
        raise ScenarioError("", f"{path} is a directory, not a scenario file")
    try:
        size = path.stat().st_size
        if size > MAX_FILE_BYTES:
            raise ScenarioError("", f"{path} is {size} bytes; the limit is {MAX_FILE_BYTES}")
        raw = path.read_bytes()
        text = raw.decode("utf-8")
    except OSError as exc:
        raise ScenarioError("", f"cannot read {path}: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise ScenarioError("", f"{path} is not UTF-8 text") from None
    return text, path.resolve().parent


def _expanded_size(node: yaml.Node, memo: dict[int, int]) -> int:
    """Node count with aliases expanded (shared nodes counted each time they are used)."""
    key = id(node)
    if key in memo:
        return memo[key]
    memo[key] = MAX_YAML_NODES + 1  # a node seen while being sized is a recursive alias
    if isinstance(node, yaml.SequenceNode):
        size = 1 + sum(_expanded_size(n, memo) for n in node.value)
    elif isinstance(node, yaml.MappingNode):
        size = 1 + sum(_expanded_size(k, memo) + _expanded_size(v, memo) for k, v in node.value)
    else:
        size = 1
    memo[key] = min(size, MAX_YAML_NODES + 1)
    return memo[key]


def safe_yaml_load(text: str, what: str = "scenario") -> Any:
    """``yaml.safe_load`` bounded in size, with alias bombs refused."""
    if len(text.encode("utf-8")) > MAX_FILE_BYTES:
        raise ScenarioError("", f"{what} is larger than {MAX_FILE_BYTES} bytes")
    try:
        node = yaml.compose(text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ScenarioError("", f"{what} is not valid YAML{where}: {problem}") from None
    except RecursionError:
        raise ScenarioError("", f"{what} is nested too deeply") from None
    if node is None:
        raise ScenarioError("", f"{what} is empty")
    try:
        too_big = _expanded_size(node, {}) > MAX_YAML_NODES
    except RecursionError:
        raise ScenarioError("", f"{what} is nested too deeply") from None
    if too_big:
        raise ScenarioError(
            "", f"{what} expands to more than {MAX_YAML_NODES} YAML nodes (alias bomb?)"
        )
    try:
        return yaml.safe_load(text)
    except (yaml.YAMLError, RecursionError, ValueError, TypeError) as exc:
        # constructors raise ValueError too (e.g. ``!!int abc``, a date 2001-13-45);
        # the message must stay on one line
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        problem = getattr(exc, "problem", None) or (str(exc).splitlines() or [repr(exc)])[0]
        raise ScenarioError("", f"{what} is not valid YAML{where}: {problem}") from None


def parse_override(text: str) -> tuple[list[str], Any]:
    """Split ``a.b.c=value`` into the key path and the YAML-typed value."""
    if "=" not in text:
        raise ScenarioError("--set", f"{text!r} is not of the form key=value")
    key, _, value_text = text.partition("=")
    key = key.strip()
    parts = key.split(".")
    if not key or any(not p for p in parts):
        raise ScenarioError("--set", f"{text!r} has an empty key")
    try:
        value = yaml.safe_load(value_text) if value_text.strip() else None
    except (yaml.YAMLError, ValueError, TypeError, RecursionError):  # e.g. !!int abc
        raise ScenarioError(key, f"value {value_text!r} is not valid YAML") from None
    return parts, value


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
_UNION_TAGS = frozenset({"uniform", "jet", "vortex", "grid", "float", "tuple[float, float]"})


def scenario_error_from(
    exc: ValidationError, note: str = "", union_tags: frozenset[str] = frozenset()
) -> ScenarioError:
    """The first error of a pydantic ``ValidationError`` as a one-line :class:`ScenarioError`
    (field path without the ``union_tags`` pydantic inserts, reason, the offending scalar
    value; ``note`` appended in brackets)."""
    err = exc.errors()[0]
    msg = err["msg"]
    if err["type"] == "extra_forbidden":
        msg = "unknown key"
    elif msg.startswith("Value error, "):
        msg = msg[len("Value error, ") :]
    got = err.get("input")
    scalar_input = got is not None and not isinstance(got, dict | list)
    if err["type"] not in ("extra_forbidden", "missing") and scalar_input:
        msg = f"{msg} (got {got!r})"
    path = ".".join(str(p) for p in err["loc"] if not (isinstance(p, str) and p in union_tags))
    return ScenarioError(path, f"{msg} [{note}]" if note else msg)


def _validate(data: Any, base_dir: Path | None) -> Scenario:
    if not isinstance(data, dict):
        raise ScenarioError(
            "", f"a scenario must be a mapping of sections, got {type(data).__name__}"
        )
    try:
        scenario = Scenario.model_validate(data)
    except ValidationError as exc:
        raise scenario_error_from(exc, union_tags=_UNION_TAGS) from None
    scenario = _resolve_paths(scenario, base_dir)
    check_consistency(scenario)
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


def check_consistency(s: Scenario) -> None:
    """Checks across fields that the schema alone cannot express.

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
    n, m = s.n_vehicles, len(s.targets)
    if n > m:
        raise ScenarioError("team.starts", f"{n} vehicles but only {m} targets (need n <= m)")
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
                _check_grid_file(f"{section}.components.{i}.path", comp.path)


def _check_grid_file(path_field: str, path: str) -> None:
    import numpy as np

    p = Path(path)
    if not p.is_file():
        raise ScenarioError(path_field, f"no such file {path}")
    try:
        arr = np.load(p, allow_pickle=False, mmap_mode="r")
    except (OSError, ValueError, EOFError) as exc:
        raise ScenarioError(path_field, f"cannot read {path} as .npy: {exc}") from None
    if not isinstance(arr, np.ndarray):  # an .npz archive loads as NpzFile
        raise ScenarioError(path_field, f"{path} is not a single .npy array")
    if arr.dtype.kind not in "iuf":
        raise ScenarioError(path_field, f"array dtype {arr.dtype} is not real numbers")
    if arr.ndim != 3 or arr.shape[2] != 2 or arr.shape[0] < 2 or arr.shape[1] < 2:
        raise ScenarioError(path_field, f"array shape {arr.shape} is not (ny >= 2, nz >= 2, 2)")
    if not np.all(np.isfinite(arr)):
        raise ScenarioError(path_field, "array holds NaN or infinite values")


def apply_overrides(scenario: Scenario, overrides: Iterable[str]) -> Scenario:
    """A copy of ``scenario`` with dotted ``key=value`` overrides applied and re-validated."""
    data = scenario.model_dump(mode="json")
    return _validate(_apply_raw_overrides(data, overrides), None)


def load_scenario(name_or_path: str | Path, overrides: Iterable[str] = ()) -> Scenario:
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
    return _validate(data, base_dir)
