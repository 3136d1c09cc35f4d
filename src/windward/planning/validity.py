"""The world as CL-RRT sees it: bounds, inflated obstacles, pitch limit, safety margins.

:class:`ValidityChecker` answers the planner's state-validity questions (Sect. 3.2): is a
position out of bounds or within the vehicle radius of an obstacle (the test the
simulator counts collisions with), what is its signed clearance, is a state within the
pitch limit. The compiled feasibility kernel (:mod:`windward.planning.kernels`) reads the
packed form :attr:`ValidityChecker.packed`.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from windward.geometry import point_in_obstacle
from windward.planning import kernels
from windward.scenario import Rect

__all__ = ["ValidityChecker"]


@dataclass(frozen=True)
class ValidityChecker:
    """The world as the planner sees it: bounds, inflated obstacles, pitch limit, margins.

    Parameters
    ----------
    bounds : Rect
        Workspace bounds (m).
    obstacles : sequence of Rect
    radius_m : float
        Vehicle radius; obstacles are inflated by it.
    max_pitch_rad : float
    clearance_m : float
        Safety margin: a feasible branch keeps :meth:`clearance` >= ``clearance_m`` (unless
        its root is already closer, see :class:`windward.planning.clrrt.CLRRT`),
        ``planning.clrrt.clearance_m``.
    separation_m : float
        Least distance between the centres of two vehicles' predicted trajectories,
        ``planning.clrrt.separation_m``.
    """

    bounds: Rect
    obstacles: tuple[Rect, ...]
    radius_m: float
    max_pitch_rad: float
    clearance_m: float = 0.0
    separation_m: float = 0.0

    def __post_init__(self):
        for name in ("radius_m", "clearance_m", "separation_m"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be finite and >= 0, got {value}")

    @cached_property
    def packed(self) -> tuple[np.ndarray, np.ndarray]:
        """Bounds (4,) and obstacles (K, 4), rows (y_min, y_max, z_min, z_max), for the
        compiled kernels."""
        b = self.bounds
        return (np.array([b.y_min, b.y_max, b.z_min, b.z_max], dtype=float),
                kernels.pack_rects(self.obstacles))

    def collides(self, points) -> np.ndarray:
        """Bool (...,): the (..., 2) points lie out of bounds or within ``radius_m`` of an
        obstacle. The fleet counts collisions with this same test."""
        p = np.asarray(points, dtype=float)
        b = self.bounds
        out = (p[..., 0] < b.y_min) | (p[..., 0] > b.y_max) | (p[..., 1] < b.z_min) | (
            p[..., 1] > b.z_max
        )
        return out | point_in_obstacle(p, self.obstacles, self.radius_m)

    def clearance(self, points) -> np.ndarray:
        """Signed clearance of vehicle centres: the gap between body and nearest surface.

        The least of the signed distance (negative inside) to every obstacle rectangle and
        to the walls of the bounds, minus ``radius_m``. A point with clearance < 0 near an
        obstacle is within the inflated obstacle (:meth:`collides`); the bounds count as
        walls here, whereas :meth:`collides` flags only centres outside them.

        Parameters
        ----------
        points : (..., 2) array_like
            Positions (y, z), m.

        Returns
        -------
        (...,) ndarray
            Clearance, m.

        Examples
        --------
        >>> from windward.scenario import Rect
        >>> c = ValidityChecker(Rect(y_min=0, y_max=20, z_min=0, z_max=10),
        ...                     (Rect(y_min=5, y_max=6, z_min=0, z_max=3.5),), 0.2, 0.6)
        >>> c.clearance([[5.5, 4.0], [5.5, 3.0]]).round(3).tolist()
        [0.3, -0.7]
        """
        p = np.asarray(points, dtype=float)
        y, z = p[..., 0], p[..., 1]
        b = self.bounds
        c = np.minimum(np.minimum(y - b.y_min, b.y_max - y),
                       np.minimum(z - b.z_min, b.z_max - z)) - self.radius_m
        for o in self.obstacles:
            qy = np.maximum(o.y_min - y, y - o.y_max)
            qz = np.maximum(o.z_min - z, z - o.z_max)
            oy = np.maximum(qy, 0.0)
            oz = np.maximum(qz, 0.0)
            d = np.sqrt(oy * oy + oz * oz) + np.minimum(np.maximum(qy, qz), 0.0) - self.radius_m
            c = np.minimum(c, d)
        return c

    def valid_states(self, states) -> np.ndarray:
        """Bool (...,): the (..., 6) states are collision-free and within the pitch limit."""
        s = np.asarray(states, dtype=float)
        return ~self.collides(s[..., :2]) & (np.abs(s[..., 2]) <= self.max_pitch_rad)
