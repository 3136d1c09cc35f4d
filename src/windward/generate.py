"""Generated scenarios: a warehouse floor of any size for n vehicles and m targets.

:func:`generate_scenario` builds a valid :class:`windward.scenario.Scenario` from four
numbers, deterministically (same arguments, same YAML byte for byte):

* the floor: shelf rows (rectangles one cell-multiple thick) with cross aisles, a free
  border along the walls; its size grows with n and m unless given;
* the TRUE field (paper Sect. 2): HVAC outlets (jets of 1-3 N, spread apart), one
  vortex, a weak drift;
* the prior belief (Sect. 2.2, Sect. 4's "misplaced and underestimated" draught): the
  drift, and most outlets shifted, turned and weakened; the vortex unknown;
* targets in free cells with a minimum spacing (Poisson-disk dart throwing over the
  free cells in a seeded order), starts apart from each other and from the targets,
  all in one connected region of the free grid (every target reachable from every start).

:func:`floor_plan` returns the layout with the spacings it used (for tests and figures);
:func:`scenario_yaml` writes a scenario as the YAML ``windward generate`` saves.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import yaml
from scipy import ndimage

from windward.geometry import Grid, occupancy_grid
from windward.scenario import Rect, Scenario, check_consistency

__all__ = ["GenerateError", "FloorPlan", "floor_plan", "generate_scenario", "default_size",
           "scenario_yaml"]

CELL_M = 0.5
AREA_PER_TARGET_M2 = 16.0  # the warehouse: 200 targets on 80 x 40 m
AREA_PER_VEHICLE_M2 = 60.0
MIN_AREA_M2 = 200.0  # the paper's 20 x 10 m
MIN_SIDE_M = 8.0
MAX_SIDE_M = 400.0
MAX_TARGETS = 5000
MAX_VEHICLES = 500
BORDER_M = 2.0  # free strip along the walls
RACK_THICKNESS_M = 1.0
ROW_PITCH_M = 6.0  # rack + aisle
RACK_LENGTH_M = (8.0, 16.0)
CROSS_AISLE_M = (2.5, 4.0)
JET_STRENGTH_N = (1.0, 3.0)
START_SPACING_M = 1.5  # > planning.clrrt.separation_m (0.7) = 2 radii + margin
START_TARGET_GAP_M = 1.0  # starts this far from any target (> visit_radius_m)
SHELF_SEED_TAG = 0x57A4E  # entropy tags: one independent stream per part of the layout


class GenerateError(ValueError):
    """A generator argument is invalid; ``param`` names it (``n_vehicles``, ``size_m``...)."""

    def __init__(self, param: str, reason: str):
        self.param = param
        self.reason = reason
        super().__init__(f"{param}: {reason}")


@dataclass(frozen=True)
class FloorPlan:
    """A generated layout.

    Attributes
    ----------
    size_m : (Y, Z) floor size (m)
    obstacles : list of Rect
    targets : (m, 2) cell centres (m)
    starts : (n, 2) cell centres (m)
    target_spacing_m : least distance between two targets (m), guaranteed
    start_spacing_m : least distance between two starts (m), guaranteed
    free : (ny, nz) bool, passable cells (obstacles inflated by the vehicle radius)
    """

    size_m: tuple[float, float]
    obstacles: list[Rect]
    targets: np.ndarray
    starts: np.ndarray
    target_spacing_m: float
    start_spacing_m: float
    free: np.ndarray


def default_size(n_vehicles: int, n_targets: int) -> tuple[float, float]:
    """Floor size (Y, Z) m, 2:1, for n vehicles and m targets.

    Area = max(16 m^2 per target, 60 m^2 per vehicle, 200 m^2), sides rounded up to
    whole metres: (3, 10) gives the paper's 20 x 10 m, (20, 200) the warehouse's 80 x 40 m.
    """
    area = max(AREA_PER_TARGET_M2 * n_targets, AREA_PER_VEHICLE_M2 * n_vehicles, MIN_AREA_M2)
    z = float(math.ceil(math.sqrt(area / 2.0) - 1e-9))
    return (2.0 * z, z)


def _check_args(n_vehicles, n_targets, size_m, seed) -> tuple[float, float]:
    for name, v, hi in (("n_vehicles", n_vehicles, MAX_VEHICLES),
                        ("n_targets", n_targets, MAX_TARGETS)):
        if isinstance(v, bool) or not isinstance(v, int | np.integer):
            raise GenerateError(name, f"must be an integer, got {v!r}")
        if not 1 <= v <= hi:
            raise GenerateError(name, f"must be in 1..{hi}, got {v}")
    if n_targets < 2:
        raise GenerateError("n_targets", f"must be >= 2 (routing joins k >= 1 neighbours), "
                            f"got {n_targets}")
    if n_vehicles >= n_targets:
        raise GenerateError("n_vehicles", f"{n_vehicles} vehicles but {n_targets} targets: "
                            "a scenario needs more targets than vehicles")
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise GenerateError("seed", f"must be a non-negative integer, got {seed!r}")
    if size_m is None:
        return default_size(int(n_vehicles), int(n_targets))
    try:
        y, z = (float(v) for v in size_m)
    except (TypeError, ValueError):
        raise GenerateError(
            "size_m", f"must be two numbers (Y, Z) in metres, got {size_m!r}") from None
    for axis, v in (("Y", y), ("Z", z)):
        if not (math.isfinite(v) and MIN_SIDE_M <= v <= MAX_SIDE_M):
            raise GenerateError("size_m", f"{axis} = {v:g} m must be in "
                                f"[{MIN_SIDE_M:g}, {MAX_SIDE_M:g}] m")
        if abs(v / CELL_M - round(v / CELL_M)) > 1e-9:
            raise GenerateError("size_m", f"{axis} = {v:g} m must be a multiple of the "
                                f"{CELL_M:g} m cell")
    return (y, z)


def _rng(seed: int, part: int) -> np.random.Generator:
    """An independent stream per part, so that changing one part leaves the others."""
    return np.random.default_rng([int(seed), SHELF_SEED_TAG, part])


def _snap(v: float) -> float:
    return round(v / CELL_M) * CELL_M


def _shelves(size: tuple[float, float], rng: np.random.Generator) -> list[Rect]:
    """Shelf rows along y, one every ROW_PITCH_M in z, cut by cross aisles."""
    y_len, z_len = size
    lo, hi = BORDER_M + 1.0, z_len - BORDER_M - 1.0 - RACK_THICKNESS_M
    if hi < lo:
        return []
    n_rows = int((hi - lo) // ROW_PITCH_M) + 1
    spare = (hi - lo) - (n_rows - 1) * ROW_PITCH_M
    racks = []
    for r in range(n_rows):
        z0 = _snap(lo + spare / 2 + r * ROW_PITCH_M)
        y = _snap(BORDER_M + rng.uniform(*CROSS_AISLE_M) / 2)
        seg = 0
        while True:
            length = _snap(rng.uniform(*RACK_LENGTH_M))
            y1 = min(y + length, y_len - BORDER_M)
            if y1 - y < RACK_LENGTH_M[0] / 2:
                break
            if rng.random() > 0.15:  # some bays stay open floor
                racks.append(Rect(y_min=y, y_max=y1, z_min=z0, z_max=z0 + RACK_THICKNESS_M,
                                  name=f"rack-{r}-{seg}"))
                seg += 1
            y = _snap(y1 + rng.uniform(*CROSS_AISLE_M))
    return racks


def _candidate_cells(grid: Grid, free: np.ndarray) -> np.ndarray:
    """Flat indices of cells fit for a target or a start: free with all 8 neighbours free,
    at least 1 m from the walls, in the largest connected free region."""
    labels, count = ndimage.label(free)  # 4-connected = the 8-connected grid without
    # corner cutting (routing.costs.grid_edges), so one label is one reachable region
    if count == 0:
        return np.zeros(0, dtype=np.intp)
    sizes = np.bincount(labels.ravel())[1:]
    main = labels == 1 + int(np.argmax(sizes))
    ok = ndimage.binary_erosion(main, structure=np.ones((3, 3), bool), border_value=0)
    edge = int(round(1.0 / grid.cell_size))
    ok[:edge], ok[-edge:], ok[:, :edge], ok[:, -edge:] = False, False, False, False
    return np.flatnonzero(ok.ravel())


def _dart_throw(grid: Grid, cells: np.ndarray, count: int, spacing: float,
                rng: np.random.Generator, blocked: np.ndarray | None = None,
                shrink: float = 0.85, min_spacing: float = 2 * CELL_M) -> tuple[np.ndarray, float]:
    """``count`` cells of ``cells`` pairwise >= spacing apart (Poisson-disk-like).

    Cells are tried in one seeded order; when a pass ends short, the spacing shrinks by
    ``shrink`` and the pass repeats keeping the cells already taken, so every pair stays
    >= the final spacing. Returns (flat indices, final spacing m).
    """
    order = cells[rng.permutation(len(cells))]
    taken: list[int] = []
    excluded = np.zeros(grid.n_cells, bool) if blocked is None else blocked.ravel().copy()
    while True:
        reach = int(math.ceil(spacing / grid.cell_size))
        off = np.arange(-reach, reach + 1)
        dy, dz = np.meshgrid(off, off, indexing="ij")
        # a cell within `spacing` (centre to centre, with a little slack for round-off)
        disk = (dy * dy + dz * dz) * grid.cell_size**2 < spacing**2 - 1e-9
        sy, sz = dy[disk], dz[disk]
        excluded_now = excluded.copy()
        for c in taken:
            _stamp(excluded_now, c, sy, sz, grid.shape)
        for c in order:
            if len(taken) == count:
                break
            if excluded_now[c]:
                continue
            taken.append(int(c))
            _stamp(excluded_now, int(c), sy, sz, grid.shape)
        if len(taken) == count:
            return np.array(taken, dtype=np.intp), spacing
        if spacing <= min_spacing:
            return np.array(taken, dtype=np.intp), spacing
        spacing = max(min_spacing, spacing * shrink)


def _stamp(mask: np.ndarray, c: int, sy: np.ndarray, sz: np.ndarray,
           shape: tuple[int, int]) -> None:
    iy, iz = divmod(c, shape[1])
    y, z = iy + sy, iz + sz
    ok = (y >= 0) & (y < shape[0]) & (z >= 0) & (z < shape[1])
    mask[y[ok] * shape[1] + z[ok]] = True


def floor_plan(n_vehicles: int, n_targets: int, size_m: tuple[float, float] | None = None,
               seed: int = 0, radius_m: float = 0.2) -> FloorPlan:
    """The floor, targets and starts of :func:`generate_scenario` (same arguments).

    Raises
    ------
    GenerateError
        For an invalid argument, or a floor too small for the targets and starts.
    """
    size = _check_args(n_vehicles, n_targets, size_m, seed)
    grid = Grid((0.0, 0.0), (round(size[0] / CELL_M), round(size[1] / CELL_M)), CELL_M)
    obstacles = _shelves(size, _rng(seed, 1))
    free = ~occupancy_grid(grid, obstacles, radius_m)
    cells = _candidate_cells(grid, free)
    area = len(cells) * CELL_M**2
    spacing0 = max(2 * CELL_M, 0.6 * math.sqrt(area / n_targets)) if len(cells) else 0.0
    picked, t_spacing = _dart_throw(grid, cells, n_targets, spacing0, _rng(seed, 2))
    if len(picked) < n_targets:
        raise GenerateError("size_m", f"a {size[0]:g} x {size[1]:g} m floor holds only "
                            f"{len(picked)} targets {2 * CELL_M:g} m apart, not {n_targets}")
    # starts: far enough from every target that no vehicle starts on a visit
    near = np.zeros(grid.n_cells, bool)
    reach = int(math.ceil(START_TARGET_GAP_M / CELL_M))
    off = np.arange(-reach, reach + 1)
    dy, dz = np.meshgrid(off, off, indexing="ij")
    disk = (dy * dy + dz * dz) * CELL_M**2 < START_TARGET_GAP_M**2 - 1e-9
    for c in picked:
        _stamp(near, int(c), dy[disk], dz[disk], grid.shape)
    s0 = max(START_SPACING_M, 0.5 * math.sqrt(area / n_vehicles))
    starts, s_spacing = _dart_throw(grid, cells, n_vehicles, s0, _rng(seed, 3), blocked=near,
                                    min_spacing=START_SPACING_M)
    if len(starts) < n_vehicles:
        raise GenerateError("size_m", f"a {size[0]:g} x {size[1]:g} m floor has room for only "
                            f"{len(starts)} starts {START_SPACING_M:g} m apart, not {n_vehicles}")
    centre = grid.centers().reshape(-1, 2)
    return FloorPlan(size, obstacles, centre[picked], centre[starts], t_spacing, s_spacing, free)


def _r(v: float, digits: int = 2) -> float:
    return float(round(float(v), digits))


def _field(size: tuple[float, float], seed: int) -> tuple[list[dict], list[dict]]:
    """The true field's components and the prior's (YAML dicts)."""
    rng = _rng(seed, 4)
    y_len, z_len = size
    area = y_len * z_len
    n_jets = int(min(12, max(2, round(area / 400.0))))
    spacing = min(10.0, 0.6 * math.sqrt(area / n_jets))
    centres: list[tuple[float, float]] = []
    for _ in range(2000):  # dart throwing in the continuum; the first n_jets kept
        p = (rng.uniform(2.0, y_len - 2.0), rng.uniform(2.0, z_len - 2.0))
        if all(math.dist(p, q) >= spacing for q in centres):
            centres.append(p)
            if len(centres) == n_jets:
                break
    truth = [{"type": "uniform", "force_N": [_r(rng.uniform(-0.3, 0.3)),
                                              _r(rng.uniform(-0.1, 0.1))], "gust_std_N": 0.05}]
    prior = [{"type": "uniform", "force_N": list(truth[0]["force_N"])}]
    known = rng.random(len(centres)) > 0.25
    known[0] = True  # the prior knows at least one outlet
    for j, (cy, cz) in enumerate(centres):
        angle = rng.uniform(0, 2 * math.pi)
        strength = rng.uniform(*JET_STRENGTH_N)
        width, length = rng.uniform(1.0, 2.0), rng.uniform(2.0, 4.0)
        truth.append({"type": "jet", "center": [_r(cy), _r(cz)],
                      "direction": [_r(math.cos(angle), 3), _r(math.sin(angle), 3)],
                      "strength_N": _r(strength), "width_m": _r(width), "length_m": _r(length),
                      "gust_std_N": _r(0.1 * strength)})
        shift = rng.normal(0.0, 1.5, 2)
        turn = angle + rng.uniform(-0.5, 0.5)
        if known[j]:
            prior.append({"type": "jet",
                          "center": [_r(np.clip(cy + shift[0], 0, y_len)),
                                     _r(np.clip(cz + shift[1], 0, z_len))],
                          "direction": [_r(math.cos(turn), 3), _r(math.sin(turn), 3)],
                          "strength_N": _r(strength * rng.uniform(0.4, 0.8)),
                          "width_m": _r(width * rng.uniform(0.8, 1.2)),
                          "length_m": _r(length * rng.uniform(0.8, 1.2))})
    # the vortex: the candidate point farthest from every outlet
    cand = np.column_stack([rng.uniform(3.0, y_len - 3.0, 64), rng.uniform(3.0, z_len - 3.0, 64)])
    d = np.min(np.linalg.norm(cand[:, None] - np.asarray(centres)[None], axis=-1), axis=1)
    vy, vz = cand[int(np.argmax(d))]
    truth.append({"type": "vortex", "center": [_r(vy), _r(vz)],
                  "strength_N": _r(rng.choice([-1.0, 1.0]) * rng.uniform(0.4, 0.8)),
                  "core_radius_m": _r(rng.uniform(1.5, 3.0)), "gust_std_N": 0.1})
    return truth, prior


def _scenario_data(n_vehicles: int, n_targets: int, size_m, seed: int) -> dict:
    plan = floor_plan(n_vehicles, n_targets, size_m, seed)
    truth, prior = _field(plan.size_m, seed)
    y_len, z_len = plan.size_m
    return {
        "name": f"generated-n{n_vehicles}-m{n_targets}-s{seed}",
        "description": f"generated warehouse: {n_vehicles} vehicles, {n_targets} targets "
                       f"(>= {plan.target_spacing_m:.2f} m apart), {y_len:g} x {z_len:g} m, "
                       f"{len(plan.obstacles)} racks, {len(truth) - 2} HVAC outlets",
        "world": {"bounds": {"y_min": 0.0, "y_max": y_len, "z_min": 0.0, "z_max": z_len},
                  "cell_size_m": CELL_M,
                  "obstacles": [o.model_dump(mode="json") for o in plan.obstacles]},
        "field": {"components": truth},
        "belief": {"prior": {"components": prior}, "prior_std_N": 1.0,
                   "process_noise_N2_per_s": 0.01, "measurement_noise_std_N": 0.3,
                   "measurement_rate_hz": 10.0},
        "team": {"starts": [[float(y), float(z)] for y, z in plan.starts]},
        "targets": [{"position": [float(y), float(z)]} for y, z in plan.targets],
        # fallback unserved: a big team's fallback costs direct edges from its few
        # unserved starts, not from all n to all n goals (the paper's scenarios keep all)
        "routing": {"k_nearest": min(4, n_targets - 1), "beta": 1.0, "delta": 20.0,
                    "visit_radius_m": 0.25, "fallback": "unserved"},
        "mission": {"duration_s": 600.0, "dt_s": 0.01, "replan_period_s": 0.5,
                    "record_period_s": 0.5, "seed": int(seed)},
    }


def generate_scenario(n_vehicles: int, n_targets: int, size_m: tuple[float, float] | None = None,
                      seed: int = 0) -> Scenario:
    """A validated warehouse scenario for n vehicles and m targets.

    Parameters
    ----------
    n_vehicles : int
        Team size n, 1 <= n < m.
    n_targets : int
        Number of targets m >= 2.
    size_m : (Y, Z), optional
        Floor size in metres, each in [8, 400] and a multiple of 0.5 m; default
        :func:`default_size` (grows with n and m).
    seed : int
        Seed of the layout, the field and the mission (``mission.seed``).

    Returns
    -------
    Scenario
        Validated (:func:`windward.scenario.load_scenario`'s checks included), named
        ``generated-n{n}-m{m}-s{seed}``, a 600 s mission.

    Raises
    ------
    GenerateError
        A bad argument, or a floor too small for the targets and starts.

    Examples
    --------
    >>> s = generate_scenario(3, 10, seed=1)
    >>> s.n_vehicles, len(s.targets), s.world.bounds.y_max
    (3, 10, 20.0)
    """
    data = _scenario_data(n_vehicles, n_targets, size_m, seed)
    scenario = Scenario.model_validate(data)
    check_consistency(scenario)  # the loader's checks beyond the schema
    return scenario


def scenario_yaml(scenario: Scenario | dict, header: str = "") -> str:
    """A scenario as YAML (short lists inline), optionally under a ``# header`` comment."""
    data = scenario if isinstance(scenario, dict) else scenario.model_dump(
        mode="json", exclude_none=True)
    body = yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=120)
    lines = "".join(f"# {line}\n".replace("# \n", "#\n") for line in header.splitlines())
    return lines + body
