"""The TRUE disturbance field the vehicles fly in (Sect. 2.1: the force D of eq. (1)).

A :class:`DisturbanceField` is a sum of components (uniform, jet, vortex, gridded
samples), each with a mean force and gust noise whose variance follows the
component's envelope. Planners never see it; they see the belief
(:mod:`windward.belief`). :meth:`DisturbanceField.terms` exposes the evaluated
components for the numba kernels (:mod:`windward.sim.kernels`).

``Grid``, ``world_grid``, ``occupancy_grid`` and ``point_in_obstacle`` moved to
:mod:`windward.geometry`; importing them from here still works for one release, with a
DeprecationWarning.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from windward import geometry
from windward._deprecated import moved
from windward.scenario import (
    Component,
    FieldConfig,
    GridComponent,
    JetComponent,
    UniformComponent,
    VortexComponent,
)

__all__ = ["DisturbanceField", "FieldTerm", "field_from_config"]

_MOVED_TO_GEOMETRY = ("Grid", "world_grid", "occupancy_grid", "point_in_obstacle")


__getattr__ = moved(__name__, "windward.geometry", _MOVED_TO_GEOMETRY)


# --------------------------------------------------------------------------- the true field


def _gust_var(std) -> np.ndarray:
    s = np.broadcast_to(np.asarray(std, dtype=float), (2,))
    return s * s


@dataclass(frozen=True)
class FieldTerm:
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


def _term(comp: Component) -> FieldTerm:
    gv = _gust_var(comp.gust_std_N)
    if isinstance(comp, UniformComponent):
        return FieldTerm("uniform", {"force": np.asarray(comp.force_N, float)}, gv)
    if isinstance(comp, JetComponent):
        u = np.asarray(comp.direction, float)
        u = u / np.linalg.norm(u)
        return FieldTerm(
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
        return FieldTerm(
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
        return FieldTerm(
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
        self._terms = tuple(_term(c) for c in components)

    @property
    def terms(self) -> tuple[FieldTerm, ...]:
        """The evaluated components (kind, parameters, gust variance), in order."""
        return self._terms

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

    def on_grid(self, grid: geometry.Grid) -> np.ndarray:
        """Mean force at the cell centres, (ny, nz, 2)."""
        return self.mean(grid.centers())


def field_from_config(cfg: FieldConfig) -> DisturbanceField:
    """The :class:`DisturbanceField` a scenario's field section describes."""
    return DisturbanceField(cfg.components)
