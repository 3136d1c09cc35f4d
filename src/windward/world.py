"""The world: a regular grid over the y-z plane, obstacles, and the TRUE disturbance field.

The grid is shared by the belief (one Kalman filter per cell), the cost map and
the graph searches. The :class:`DisturbanceField` is the ground truth the
vehicles fly in; planners never see it, they see the belief.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from windward.scenario import (
    Component,
    FieldConfig,
    GridComponent,
    JetComponent,
    Rect,
    UniformComponent,
    VortexComponent,
    WorldConfig,
)

__all__ = ["Grid", "world_grid", "occupancy_grid", "DisturbanceField", "field_from_config"]


@dataclass(frozen=True)
class Grid:
    """A regular grid of square cells over the y-z plane.

    Parameters
    ----------
    origin : (2,) float
        (y0, z0) of the lower-left corner of cell (0, 0), metres.
    shape : (2,) int
        (ny, nz), the number of cells along y and z.
    cell_size : float
        Edge length of a cell, metres.

    Examples
    --------
    >>> g = Grid((0.0, 0.0), (4, 2), 0.5)
    >>> g.cell_of([[0.1, 0.9], [1.99, 0.0]]).tolist()
    [[0, 1], [3, 0]]
    """

    origin: tuple[float, float]
    shape: tuple[int, int]
    cell_size: float

    def __post_init__(self):
        object.__setattr__(self, "origin", (float(self.origin[0]), float(self.origin[1])))
        object.__setattr__(self, "shape", (int(self.shape[0]), int(self.shape[1])))
        object.__setattr__(self, "cell_size", float(self.cell_size))
        if self.shape[0] < 1 or self.shape[1] < 1:
            raise ValueError(f"Grid shape must be positive, got {self.shape}")
        if not (np.isfinite(self.cell_size) and self.cell_size > 0):
            raise ValueError(f"Grid cell_size must be > 0, got {self.cell_size}")

    @property
    def n_cells(self) -> int:
        return self.shape[0] * self.shape[1]

    @property
    def extent(self) -> tuple[float, float, float, float]:
        """(y_min, y_max, z_min, z_max) in metres."""
        y0, z0 = self.origin
        return (y0, y0 + self.shape[0] * self.cell_size, z0, z0 + self.shape[1] * self.cell_size)

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Boolean (...,) mask: which of the (..., 2) points lie inside the grid."""
        p = np.asarray(points, dtype=float)
        y0, y1, z0, z1 = self.extent
        return (p[..., 0] >= y0) & (p[..., 0] <= y1) & (p[..., 1] >= z0) & (p[..., 1] <= z1)

    def cell_of(self, points) -> np.ndarray:
        """Cell indices (..., 2) int of the (..., 2) points; the upper edge is in the last cell.

        Raises
        ------
        ValueError
            If any point lies outside the grid or is not finite.
        """
        p = np.asarray(points, dtype=float)
        if p.shape[-1:] != (2,):
            raise ValueError(f"points must have shape (..., 2), got {p.shape}")
        inside = self.contains(p)
        if not np.all(inside):
            bad = p[~inside].reshape(-1, 2)[0]
            y0, y1, z0, z1 = self.extent
            raise ValueError(
                f"point ({bad[0]:g}, {bad[1]:g}) lies outside the grid "
                f"y [{y0:g}, {y1:g}], z [{z0:g}, {z1:g}]"
            )
        idx = np.floor((p - np.asarray(self.origin)) / self.cell_size).astype(np.intp)
        idx[..., 0] = np.minimum(idx[..., 0], self.shape[0] - 1)
        idx[..., 1] = np.minimum(idx[..., 1], self.shape[1] - 1)
        return idx

    def flat_index(self, cells) -> np.ndarray:
        """Row-major flat index iy * nz + iz of (..., 2) cell indices."""
        c = np.asarray(cells, dtype=np.intp)
        return c[..., 0] * self.shape[1] + c[..., 1]

    def centers(self) -> np.ndarray:
        """Cell centres, (ny, nz, 2) metres."""
        y = self.origin[0] + (np.arange(self.shape[0]) + 0.5) * self.cell_size
        z = self.origin[1] + (np.arange(self.shape[1]) + 0.5) * self.cell_size
        yy, zz = np.meshgrid(y, z, indexing="ij")
        return np.stack([yy, zz], axis=-1)

    def center_of(self, cells) -> np.ndarray:
        """Centres (..., 2) of the (..., 2) cell indices."""
        c = np.asarray(cells, dtype=float)
        return np.asarray(self.origin) + (c + 0.5) * self.cell_size


def world_grid(world: WorldConfig) -> Grid:
    """The grid covering a scenario's world bounds at its cell size."""
    b = world.bounds
    ny = int(round((b.y_max - b.y_min) / world.cell_size_m))
    nz = int(round((b.z_max - b.z_min) / world.cell_size_m))
    return Grid((b.y_min, b.z_min), (ny, nz), world.cell_size_m)


def occupancy_grid(grid: Grid, obstacles: Sequence[Rect], inflate_m: float = 0.0) -> np.ndarray:
    """Boolean (ny, nz) occupancy: a cell is blocked when any part of it lies within
    ``inflate_m`` of an obstacle (obstacles grown by the vehicle radius).

    The test is exact for rectangles: the distance between the cell square and
    the obstacle rectangle is compared with ``inflate_m``.
    """
    occ = np.zeros(grid.shape, dtype=bool)
    c = grid.centers()
    h = grid.cell_size / 2
    for ob in obstacles:
        # signed gaps between the cell square and the rectangle (< 0: overlap on that axis)
        gy = np.maximum(ob.y_min - (c[..., 0] + h), (c[..., 0] - h) - ob.y_max)
        gz = np.maximum(ob.z_min - (c[..., 1] + h), (c[..., 1] - h) - ob.z_max)
        dist = np.hypot(np.maximum(gy, 0.0), np.maximum(gz, 0.0))
        occ |= ((gy < 0) & (gz < 0)) | (dist < inflate_m)
    return occ


def point_in_obstacle(points: np.ndarray, obstacles: Sequence[Rect], inflate_m: float = 0.0):
    """Boolean (...,) mask: which (..., 2) points lie within ``inflate_m`` of an obstacle."""
    p = np.asarray(points, dtype=float)
    hit = np.zeros(p.shape[:-1], dtype=bool)
    for ob in obstacles:
        dy = np.maximum(0.0, np.maximum(ob.y_min - p[..., 0], p[..., 0] - ob.y_max))
        dz = np.maximum(0.0, np.maximum(ob.z_min - p[..., 1], p[..., 1] - ob.z_max))
        hit |= dy * dy + dz * dz <= inflate_m * inflate_m
    return hit


# --------------------------------------------------------------------------- the true field


def _gust_var(std) -> np.ndarray:
    s = np.broadcast_to(np.asarray(std, dtype=float), (2,))
    return s * s


@dataclass(frozen=True)
class _Term:
    """One evaluated component: mean force (..., 2) and envelope (...,) in [0, 1]."""

    kind: str
    params: dict
    gust_var: np.ndarray = field(default_factory=lambda: np.zeros(2))

    def evaluate(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k, q = self.kind, self.params
        if k == "uniform":
            f = np.broadcast_to(q["force"], p.shape).copy()
            return f, np.ones(p.shape[:-1])
        if k == "jet":
            d = p - q["center"]
            along = d @ q["u"]
            perp = d @ q["n"]
            env = np.exp(-0.5 * (perp / q["width"]) ** 2 - 0.5 * (along / q["length"]) ** 2)
            return q["strength"] * env[..., None] * q["u"], env
        if k == "vortex":
            d = p - q["center"]
            r2 = np.einsum("...i,...i->...", d, d)
            rc = q["core"]
            # smooth vortex: |F| = S * 2 r rc / (r^2 + rc^2), peak S at r = rc
            scale = q["strength"] * 2 * rc / (r2 + rc * rc)
            tang = np.stack([-d[..., 1], d[..., 0]], axis=-1)
            f = scale[..., None] * tang
            env = np.abs(scale) * np.sqrt(r2) / max(abs(q["strength"]), 1e-300)
            return f, env
        if k == "grid":
            return _bilinear(q["values"], q["origin"], q["spacing"], p), _bilinear_env(q, p)
        raise AssertionError(k)


def _bilinear(values: np.ndarray, origin: np.ndarray, spacing: float, p: np.ndarray) -> np.ndarray:
    """Bilinear interpolation of a (ny, nz, c) sample array, clamped at its edges."""
    ny, nz = values.shape[:2]
    u = np.clip((p[..., 0] - origin[0]) / spacing, 0, ny - 1)
    v = np.clip((p[..., 1] - origin[1]) / spacing, 0, nz - 1)
    i0 = np.minimum(np.floor(u).astype(np.intp), ny - 2)
    j0 = np.minimum(np.floor(v).astype(np.intp), nz - 2)
    fu = (u - i0)[..., None]
    fv = (v - j0)[..., None]
    return (
        values[i0, j0] * (1 - fu) * (1 - fv)
        + values[i0 + 1, j0] * fu * (1 - fv)
        + values[i0, j0 + 1] * (1 - fu) * fv
        + values[i0 + 1, j0 + 1] * fu * fv
    )


def _bilinear_env(q: dict, p: np.ndarray) -> np.ndarray:
    mag = np.linalg.norm(_bilinear(q["values"], q["origin"], q["spacing"], p), axis=-1)
    return mag / q["peak"] if q["peak"] > 0 else np.zeros(p.shape[:-1])


def _term(comp: Component) -> _Term:
    gv = _gust_var(comp.gust_std_N)
    if isinstance(comp, UniformComponent):
        return _Term("uniform", {"force": np.asarray(comp.force_N, float)}, gv)
    if isinstance(comp, JetComponent):
        u = np.asarray(comp.direction, float)
        u = u / np.linalg.norm(u)
        return _Term(
            "jet",
            {
                "center": np.asarray(comp.center, float),
                "u": u,
                "n": np.array([-u[1], u[0]]),
                "strength": float(comp.strength_N),
                "width": float(comp.width_m),
                "length": float(comp.length_m),
            },
            gv,
        )
    if isinstance(comp, VortexComponent):
        return _Term(
            "vortex",
            {
                "center": np.asarray(comp.center, float),
                "strength": float(comp.strength_N),
                "core": float(comp.core_radius_m),
            },
            gv,
        )
    if isinstance(comp, GridComponent):
        values = np.load(comp.path, allow_pickle=False).astype(float)
        peak = float(np.max(np.linalg.norm(values, axis=-1)))
        return _Term(
            "grid",
            {
                "values": values,
                "origin": np.asarray(comp.origin, float),
                "spacing": float(comp.spacing_m),
                "peak": peak,
            },
            gv,
        )
    raise TypeError(f"unknown field component {comp!r}")


class DisturbanceField:
    """A spatially-varying stochastic disturbance force: a sum of components.

    Each component contributes a mean force and gust noise whose per-axis
    variance is the component's ``gust_std_N**2`` times its local envelope (1
    for a uniform force; the Gaussian profile of a jet; |F| / peak for a vortex
    or a gridded field), so gusts live where the flow is.

    Parameters
    ----------
    components
        Component configurations (see :mod:`windward.scenario`).
    """

    def __init__(self, components: Sequence[Component] = ()):
        self._terms = [_term(c) for c in components]

    def mean(self, points) -> np.ndarray:
        """Mean force (..., 2) N at the (..., 2) points (m)."""
        p = np.asarray(points, dtype=float)
        out = np.zeros(p.shape)
        for t in self._terms:
            out += t.evaluate(p)[0]
        return out

    def gust_variance(self, points) -> np.ndarray:
        """Per-axis gust variance (..., 2) N^2 at the (..., 2) points."""
        p = np.asarray(points, dtype=float)
        out = np.zeros(p.shape)
        for t in self._terms:
            if np.any(t.gust_var > 0):
                out += t.evaluate(p)[1][..., None] * t.gust_var
        return out

    def sample(self, points, rng: np.random.Generator) -> np.ndarray:
        """One draw (..., 2) N of the force at the (..., 2) points: mean + gust noise."""
        p = np.asarray(points, dtype=float)
        mean = np.zeros(p.shape)
        var = np.zeros(p.shape)
        for t in self._terms:
            f, env = t.evaluate(p)
            mean += f
            var += env[..., None] * t.gust_var
        return mean + np.sqrt(var) * rng.standard_normal(p.shape)

    def on_grid(self, grid: Grid) -> np.ndarray:
        """Mean force at the cell centres, (ny, nz, 2)."""
        return self.mean(grid.centers())


def field_from_config(cfg: FieldConfig) -> DisturbanceField:
    """The :class:`DisturbanceField` a scenario's field section describes."""
    return DisturbanceField(cfg.components)
