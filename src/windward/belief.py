"""The team's shared belief of the disturbance: one Kalman filter per grid cell (Sect. 2.2).

Process model (a random walk per cell)::

    D_{k+1} = D_k + w_k,    w_k ~ N(0, Sigma_w dt)

Measurement model (a direct, noisy observation of the force in the cell)::

    z_k = D_k + v_k,        v_k ~ N(0, R)

The magnitude of the mean is the cost map; ``trace(cov)`` at a target is the
surveillance uncertainty the router drives down (Sect. 3.3). All operations are
vectorized over cells; several measurements of one cell in one ``update`` call
are applied in the order given.
"""

from __future__ import annotations

import numpy as np

from windward._deprecated import moved
from windward.geometry import Grid

__all__ = ["DisturbanceBelief", "process_noise_map"]


def _as_cell_vectors(value, grid: Grid, name: str) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    target = (*grid.shape, 2)
    if a.shape == (2,):
        a = np.broadcast_to(a, target)
    if a.shape != target:
        raise ValueError(f"{name} must have shape (2,) or {target}, got {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} holds NaN or infinite values")
    return np.array(a, dtype=float)


def _as_cell_matrices(value, grid: Grid, name: str, allow_zero: bool = False) -> np.ndarray:
    a = np.asarray(value, dtype=float)
    target = (*grid.shape, 2, 2)
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} holds NaN or infinite values")
    if a.ndim == 0:
        a = a * np.eye(2)
    elif a.shape == grid.shape and a.shape != (2, 2):  # on a 2 x 2 grid, (2, 2) is a matrix
        a = a[..., None, None] * np.eye(2)
    if a.shape == (2, 2):
        a = np.broadcast_to(a, target)
    if a.shape != target:
        raise ValueError(
            f"{name} must be a scalar, (2, 2), {grid.shape} or {target}; got {a.shape}"
        )
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} holds NaN or infinite values")
    if not np.allclose(a, np.swapaxes(a, -1, -2)):
        raise ValueError(f"{name} must be symmetric")
    eig = np.linalg.eigvalsh(a)
    if np.any(eig < 0) or (not allow_zero and np.any(eig <= 0)):
        kind = "positive semi-definite" if allow_zero else "positive definite"
        raise ValueError(f"{name} must be {kind}")
    return np.array(a, dtype=float)


def _inv2(m: np.ndarray) -> np.ndarray:
    """Inverse of (..., 2, 2) matrices in closed form."""
    a, b, c, d = m[..., 0, 0], m[..., 0, 1], m[..., 1, 0], m[..., 1, 1]
    det = a * d - b * c
    out = np.empty_like(m)
    out[..., 0, 0] = d / det
    out[..., 0, 1] = -b / det
    out[..., 1, 0] = -c / det
    out[..., 1, 1] = a / det
    return out


def _chol2(m: np.ndarray) -> np.ndarray:
    """Lower Cholesky factor of (..., 2, 2) SPD matrices in closed form."""
    l11 = np.sqrt(m[..., 0, 0])
    l21 = m[..., 1, 0] / l11
    l22 = np.sqrt(np.maximum(m[..., 1, 1] - l21 * l21, 0.0))
    out = np.zeros_like(m)
    out[..., 0, 0] = l11
    out[..., 1, 0] = l21
    out[..., 1, 1] = l22
    return out


class DisturbanceBelief:
    """Per-cell Gaussian belief N(mean, cov) of the 2-D disturbance force.

    Parameters
    ----------
    grid : Grid
        The cells of the belief.
    prior_mean : (2,) or (ny, nz, 2) array_like, N
        Prior mean force, one value for all cells or one per cell.
    prior_cov : scalar, (2, 2), (ny, nz) or (ny, nz, 2, 2), N^2
        Prior covariance (a scalar is a variance per axis; a (2, 2) array is one matrix
        for all cells, even on a 2 x 2 grid).
    process_noise : scalar, (2, 2), (ny, nz) or (ny, nz, 2, 2), N^2/s
        Sigma_w, the growth rate of the covariance (Sect. 2.2); may vary by cell.
    measurement_noise : scalar or (2, 2), N^2
        R, the covariance of one observation's noise.

    Attributes
    ----------
    mean : (ny, nz, 2) ndarray
    cov : (ny, nz, 2, 2) ndarray

    Examples
    --------
    >>> from windward.geometry import Grid
    >>> b = DisturbanceBelief(Grid((0, 0), (2, 2), 1.0), [0, 0], 1.0, 0.1, 0.5)
    >>> b.update([[0.5, 0.5]], [[1.0, 0.0]])
    >>> round(float(b.mean[0, 0, 0]), 4)
    0.6667
    """

    @classmethod
    def from_config(cls, cfg, grid: Grid, prior_mean, process_noise=None) -> DisturbanceBelief:
        """The prior belief of the belief section ``cfg`` (``scenario.belief``) on ``grid``.

        ``prior_mean`` (the prior field on the grid, N) is evaluated by the caller
        (:func:`windward.sim.build.build_belief`): the belief does not know the world.
        ``process_noise`` defaults to :func:`process_noise_map` of the section.
        """
        if process_noise is None:
            process_noise = process_noise_map(cfg, grid)
        return cls(grid, prior_mean=prior_mean, prior_cov=cfg.prior_std_N**2,
                   process_noise=process_noise, measurement_noise=cfg.measurement_noise_std_N**2)

    def __init__(self, grid: Grid, prior_mean, prior_cov, process_noise, measurement_noise):
        self.grid = grid
        self.mean = _as_cell_vectors(prior_mean, grid, "prior_mean")
        self.cov = _as_cell_matrices(prior_cov, grid, "prior_cov")
        self.process_noise = _as_cell_matrices(
            process_noise, grid, "process_noise", allow_zero=True
        )
        r = np.asarray(measurement_noise, dtype=float)
        r = r * np.eye(2) if r.ndim == 0 else r
        if r.shape != (2, 2):
            raise ValueError(f"measurement_noise must be a scalar or (2, 2), got {r.shape}")
        one_cell = Grid((0, 0), (1, 1), 1.0)
        self.measurement_noise = _as_cell_matrices(r, one_cell, "measurement_noise")[0, 0]

    # ------------------------------------------------------------------ filter

    @property
    def cov(self) -> np.ndarray:
        """Covariance (ny, nz, 2, 2), N^2, with every prediction so far included.

        Reading never mutates: with predictions pending (:meth:`predict`) it returns a new
        array ``cov + Sigma_w dt``; after :meth:`apply_predictions` the stored array itself.
        """
        if self._pending_dt:
            return self._cov + self.process_noise * self._pending_dt
        return self._cov

    @property
    def pending_dt(self) -> float:
        """Prediction time (s) summed by :meth:`predict` and not yet applied."""
        return self._pending_dt

    def apply_predictions(self) -> None:
        """Apply the pending predictions: ``cov += Sigma_w dt_pending`` (one addition for
        all of them, the arithmetic the filter is defined with). :meth:`update` calls it;
        so does the simulator wherever it reads the covariance in bulk (before a replan,
        before recording the targets' uncertainty), so those reads allocate nothing."""
        if self._pending_dt:
            self._cov += self.process_noise * self._pending_dt
            self._pending_dt = 0.0

    @cov.setter
    def cov(self, value) -> None:
        self._cov = value
        self._pending_dt = 0.0

    def predict(self, dt: float) -> None:
        """Advance every cell by ``dt`` seconds: ``cov += Sigma_w dt`` (the mean is unchanged).

        The random walk adds the same Sigma_w dt whatever the steps, so predictions are
        summed and applied once, by :meth:`apply_predictions` (a mission predicts every
        0.01 s but reads the covariance far less often).
        """
        if not (np.isfinite(dt) and dt >= 0):
            raise ValueError(f"dt must be finite and >= 0, got {dt}")
        self._pending_dt += float(dt)

    def update(self, points, z) -> None:
        """Fuse direct observations ``z`` (M, 2) N taken at ``points`` (M, 2) m.

        Measurements of the same cell are applied in the order given (round k
        applies the k-th measurement of every cell at once). The covariance
        update uses the Joseph form, so it stays symmetric positive definite.

        Raises
        ------
        ValueError
            If a point lies outside the grid, shapes disagree or values are not finite.
        """
        p = np.asarray(points, dtype=float)
        zz = np.asarray(z, dtype=float)
        if p.size and p.shape[-1:] != (2,) or zz.size and zz.shape[-1:] != (2,):
            # reshaping e.g. a transposed (2, M) array would silently pair wrong coordinates
            raise ValueError(f"points {p.shape} and z {zz.shape} must have shape (..., 2)")
        p = p.reshape(-1, 2)
        zz = zz.reshape(-1, 2)
        if p.shape != zz.shape:
            raise ValueError(f"points {p.shape} and z {zz.shape} must have the same shape")
        if not np.all(np.isfinite(zz)):
            raise ValueError("measurements hold NaN or infinite values")
        if len(p) == 0:
            return
        flat = self.grid.flat_index(self.grid.cell_of(p))
        self.apply_predictions()
        # rank of each measurement among those of its cell, preserving order
        order = np.argsort(flat, kind="stable")
        sorted_cells = flat[order]
        first = np.r_[0, np.flatnonzero(np.diff(sorted_cells)) + 1]
        counts = np.diff(np.r_[first, len(sorted_cells)])
        rank = np.empty(len(flat), dtype=np.intp)
        rank[order] = np.arange(len(flat)) - np.repeat(first, counts)
        mean = self.mean.reshape(-1, 2)
        cov = self.cov.reshape(-1, 2, 2)
        R = self.measurement_noise
        eye = np.eye(2)
        for k in range(int(rank.max()) + 1):
            sel = rank == k
            cells = flat[sel]
            P = cov[cells]
            K = P @ _inv2(P + R)
            innovation = zz[sel] - mean[cells]
            mean[cells] += np.einsum("nij,nj->ni", K, innovation)
            IK = eye - K
            P_new = IK @ P @ np.swapaxes(IK, -1, -2) + K @ R @ np.swapaxes(K, -1, -2)
            cov[cells] = 0.5 * (P_new + np.swapaxes(P_new, -1, -2))
        # reshape() copies a non-contiguous array (e.g. an assigned view): write back
        self.mean = mean.reshape(self.mean.shape)
        self.cov = cov.reshape(self.cov.shape)

    # ------------------------------------------------------------------ read-outs

    def cost_map(self) -> np.ndarray:
        """Cost map (ny, nz): the magnitude of the mean force in each cell (N), Sect. 2.2."""
        return np.linalg.norm(self.mean, axis=-1)

    def uncertainty(self, points) -> np.ndarray:
        """trace(Sigma_D) (...,) N^2 of the cells holding the (..., 2) points (Sect. 2.2)."""
        cells = self.grid.cell_of(points)
        c = self.cov[cells[..., 0], cells[..., 1]]
        return c[..., 0, 0] + c[..., 1, 1]

    def uncertainty_map(self) -> np.ndarray:
        """trace(Sigma_D) of every cell, (ny, nz)."""
        return self.cov[..., 0, 0] + self.cov[..., 1, 1]

    def mean_at(self, points) -> np.ndarray:
        """Mean force (..., 2) of the cells holding the (..., 2) points."""
        cells = self.grid.cell_of(points)
        return self.mean[cells[..., 0], cells[..., 1]]

    def sample(self, points, rng: np.random.Generator) -> np.ndarray:
        """One draw (..., 2) N from each point's cell belief N(mean, cov)."""
        cells = self.grid.cell_of(points)
        m = self.mean[cells[..., 0], cells[..., 1]]
        L = _chol2(self.cov[cells[..., 0], cells[..., 1]])
        e = rng.standard_normal(m.shape)
        return m + np.einsum("...ij,...j->...i", L, e)

    def copy(self) -> DisturbanceBelief:
        """An independent copy (for snapshots)."""
        new = object.__new__(DisturbanceBelief)
        new.grid = self.grid
        new.mean = self.mean.copy()
        new.cov = self.cov.copy()  # the pending predictions included; the original unchanged
        new.process_noise = self.process_noise
        new.measurement_noise = self.measurement_noise
        return new


def process_noise_map(cfg, grid: Grid) -> np.ndarray:
    """Sigma_w per cell (ny, nz, 2, 2) of the belief section ``cfg`` (``scenario.belief``):
    the base rate times every region multiplier whose rectangle holds the cell centre
    (Sect. 4's centre region grows 3x faster)."""
    cfg = getattr(cfg, "belief", cfg)  # a whole scenario still works
    scale = np.ones(grid.shape)
    c = grid.centers()
    for region in cfg.process_noise_regions:
        r = region.rect
        inside = (
            (c[..., 0] >= r.y_min) & (c[..., 0] <= r.y_max)
            & (c[..., 1] >= r.z_min) & (c[..., 1] <= r.z_max)
        )
        scale = np.where(inside, scale * region.multiplier, scale)
    return cfg.process_noise_N2_per_s * scale[..., None, None] * np.eye(2)


# deprecated: the builder lives in the simulator (the belief does not read the world)
__getattr__ = moved(__name__, "windward.sim.build", ("belief_from_scenario",))
