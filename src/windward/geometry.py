"""Geometry of the y-z plane: the regular grid, obstacle occupancy, point-in-obstacle.

The grid is shared by the belief (one Kalman filter per cell, the paper's Sect. 2.2),
the cost map and the graph searches (Sects. 2.2, 3.3) and the planners' collision
checks (Sect. 3.2). Obstacles are axis-aligned rectangles, any object with
``y_min``, ``y_max``, ``z_min``, ``z_max`` (e.g. :class:`windward.scenario.Rect`).

This module imports nothing else from windward: it is the floor of the house.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["Grid", "world_grid", "occupancy_grid", "point_in_obstacle"]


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


def world_grid(world) -> Grid:
    """The grid covering a world's bounds at its cell size.

    ``world`` is anything with ``bounds`` (``y_min``, ``y_max``, ``z_min``, ``z_max``) and
    ``cell_size_m``, e.g. a scenario's :class:`~windward.scenario.WorldConfig`.
    """
    b = world.bounds
    ny = int(round((b.y_max - b.y_min) / world.cell_size_m))
    nz = int(round((b.z_max - b.z_min) / world.cell_size_m))
    return Grid((b.y_min, b.z_min), (ny, nz), world.cell_size_m)


def occupancy_grid(grid: Grid, obstacles: Sequence, inflate_m: float = 0.0) -> np.ndarray:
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


def point_in_obstacle(points: np.ndarray, obstacles: Sequence, inflate_m: float = 0.0):
    """Boolean (...,) mask: which (..., 2) points lie within ``inflate_m`` of an obstacle."""
    p = np.asarray(points, dtype=float)
    hit = np.zeros(p.shape[:-1], dtype=bool)
    for ob in obstacles:
        dy = np.maximum(0.0, np.maximum(ob.y_min - p[..., 0], p[..., 0] - ob.y_max))
        dz = np.maximum(0.0, np.maximum(ob.z_min - p[..., 1], p[..., 1] - ob.z_max))
        hit |= dy * dy + dz * dz <= inflate_m * inflate_m
    return hit
