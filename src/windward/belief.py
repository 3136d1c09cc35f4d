"""The team's shared belief of the disturbance: one Kalman filter per grid cell (Sect. 2.2).

Process model (a random walk per cell)::

    D_{k+1} = D_k + w_k,    w_k ~ N(0, Sigma_w dt)

Measurement model (a direct, noisy observation of the force in the cell)::

    z_k = D_k + v_k,        v_k ~ N(0, R)

The magnitude of the mean is the cost map; ``trace(cov)`` at a target is the
surveillance uncertainty the router drives down (Sect. 3.3). All operations are
vectorized over cells; several measurements of one cell in one ``update`` call
are applied in the order given.

:meth:`DisturbanceBelief.fuse_steps` is the simulator's path: the predictions and updates
of a whole flying interval in one compiled (numba) call, an exact transcription of
:meth:`~DisturbanceBelief.predict` and :meth:`~DisturbanceBelief.update` (the numpy
reference; ``tests/test_belief.py`` checks them equal bit for bit). numpy's stacked
2 x 2 ``@`` runs OpenBLAS's dgemm, which rounds ``a_i0 b_0j + a_i1 b_1j`` as one fused
multiply-add ``fma(a_i1, b_1j, a_i0 b_0j)``; the kernel does the same (:func:`_fma`).
"""

from __future__ import annotations

import logging
import math

import numpy as np
from numba import types
from numba.extending import intrinsic

from windward._deprecated import moved
from windward.geometry import Grid
from windward.jit import jit

__all__ = ["DisturbanceBelief", "process_noise_map"]

log = logging.getLogger(__name__)

_jit = jit()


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


# --------------------------------------------------------------------------- compiled path


@intrinsic
def _fma(typingctx, a, b, c):
    """a * b + c rounded once (LLVM's fma intrinsic; the hardware instruction)."""
    sig = types.float64(types.float64, types.float64, types.float64)

    def codegen(context, builder, signature, args):
        return builder.fma(*args)

    return sig, codegen


@_jit
def _dot2(a0, b0, a1, b1, fused):
    """One entry a0 b0 + a1 b1 of a 2 x 2 product, rounded as numpy's ``@`` rounds it."""
    if fused:
        return _fma(a1, b1, a0 * b0)
    return a0 * b0 + a1 * b1


@_jit
def _mat2(a, b, fused):
    """(2, 2) product a @ b (numpy's rounding, see :func:`_dot2`)."""
    out = np.empty((2, 2))
    for i in range(2):
        for j in range(2):
            out[i, j] = _dot2(a[i, 0], b[0, j], a[i, 1], b[1, j], fused)
    return out


@_jit
def _mat2_t(a, b, fused):
    """(2, 2) product a @ b.T (numpy's rounding, see :func:`_dot2`)."""
    out = np.empty((2, 2))
    for i in range(2):
        for j in range(2):
            out[i, j] = _dot2(a[i, 0], b[j, 0], a[i, 1], b[j, 1], fused)
    return out


@_jit
def _add_predictions(cov, Q, pending):
    """``cov += Q * pending`` on flat (C, 2, 2) arrays: the product rounded, then the sum,
    the two roundings of numpy's ``cov + Sigma_w dt`` (no fused multiply-add)."""
    for c in range(cov.shape[0]):
        for a in range(2):
            for b in range(2):
                cov[c, a, b] += Q[c, a, b] * pending


@_jit
def _update_cell(mean, cov, c, z0, z1, R, fused):
    """One measurement of flat cell ``c``: the Joseph-form update of :meth:`update`."""
    P = cov[c].copy()
    a = P[0, 0] + R[0, 0]
    b = P[0, 1] + R[0, 1]
    cc = P[1, 0] + R[1, 0]
    d = P[1, 1] + R[1, 1]
    det = a * d - b * cc
    inv = np.empty((2, 2))
    inv[0, 0] = d / det
    inv[0, 1] = -b / det
    inv[1, 0] = -cc / det
    inv[1, 1] = a / det
    K = _mat2(P, inv, fused)
    i0 = z0 - mean[c, 0]
    i1 = z1 - mean[c, 1]
    mean[c, 0] += K[0, 0] * i0 + K[0, 1] * i1  # einsum: plain products, summed in order
    mean[c, 1] += K[1, 0] * i0 + K[1, 1] * i1
    IK = np.empty((2, 2))
    IK[0, 0] = 1.0 - K[0, 0]
    IK[0, 1] = 0.0 - K[0, 1]
    IK[1, 0] = 0.0 - K[1, 0]
    IK[1, 1] = 1.0 - K[1, 1]
    A = _mat2_t(_mat2(IK, P, fused), IK, fused)
    B = _mat2_t(_mat2(K, R, fused), K, fused)
    for i in range(2):
        for j in range(2):
            cov[c, i, j] = 0.5 * ((A[i, j] + B[i, j]) + (A[j, i] + B[j, i]))


@_jit
def _fuse_steps(mean, cov, Q, R, pending, dt, n_steps, steps, points, z, origin0, origin1,
                cell_size, ny, nz, y0, y1, z0, z1, fused):
    """:meth:`DisturbanceBelief.fuse_steps` on flat (C, 2) mean and (C, 2, 2) cov, Q.

    Returns the pending prediction time and the index of the observation instant whose
    measurements are not finite (-1: none; then nothing of that instant is applied)."""
    elapsed = 0
    n = points.shape[1]
    for o in range(steps.shape[0]):
        for _ in range(steps[o] - elapsed):
            pending += dt
        elapsed = steps[o]
        m = 0
        for i in range(n):
            p0 = points[o, i, 0]
            p1 = points[o, i, 1]
            if p0 >= y0 and p0 <= y1 and p1 >= z0 and p1 <= z1:
                m += 1
                if not (math.isfinite(z[o, i, 0]) and math.isfinite(z[o, i, 1])):
                    return pending, o
        if m == 0:
            continue
        if pending:
            _add_predictions(cov, Q, pending)
            pending = 0.0
        for i in range(n):
            p0 = points[o, i, 0]
            p1 = points[o, i, 1]
            if not (p0 >= y0 and p0 <= y1 and p1 >= z0 and p1 <= z1):
                continue
            iy = min(int(math.floor((p0 - origin0) / cell_size)), ny - 1)
            iz = min(int(math.floor((p1 - origin1) / cell_size)), nz - 1)
            _update_cell(mean, cov, iy * nz + iz, z[o, i, 0], z[o, i, 1], R, fused)
    for _ in range(n_steps - elapsed):
        pending += dt
    return pending, -1


def _kernel_rounding() -> bool | None:
    """Which rounding of the 2 x 2 products makes the kernel equal numpy's :meth:`update`
    here, bit for bit, on a random interval: True fused (OpenBLAS's FMA kernels), False
    plain, None neither (then :meth:`DisturbanceBelief.fuse_steps` runs the reference)."""
    rng = np.random.default_rng(12345)
    grid = Grid((0.0, 0.0), (3, 4), 1.0)
    a = rng.standard_normal((2, *grid.shape, 2, 2))
    spd = a @ np.swapaxes(a, -1, -2) + 0.2 * np.eye(2)
    b = DisturbanceBelief(grid, rng.standard_normal((*grid.shape, 2)), spd[0], 0.05 * spd[1],
                          [[0.3, 0.1], [0.1, 0.2]])
    steps = np.arange(0, 40, 4)
    points = rng.uniform(0.0, 3.0, (len(steps), 5, 2))
    z = rng.standard_normal(points.shape)
    want = b.copy()
    want.fuse_steps(0.01, 41, steps, points, z, compiled=False)
    for fused in (True, False):
        got = b.copy()
        got._fuse_compiled(0.01, 41, steps, points, z, fused)
        if np.array_equal(got.mean, want.mean) and np.array_equal(got.cov, want.cov):
            return fused
    return None


_ROUNDING: list = []  # the probe's answer, computed on first use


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
            # in place, one pass, no covariance-sized temporary: the same two roundings
            c = self.grid.n_cells
            if not self._cov.flags.c_contiguous:
                self._cov = np.ascontiguousarray(self._cov)
            _add_predictions(self._cov.reshape(c, 2, 2),
                             np.ascontiguousarray(self.process_noise).reshape(c, 2, 2),
                             float(self._pending_dt))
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

    def fuse_steps(self, dt: float, n_steps: int, steps, points, z, compiled: bool = True):
        """Predict and observe over ``n_steps`` steps of ``dt`` s (a simulator's interval).

        Step j = 0 .. n_steps - 1 starts ``steps[o] == j`` with the observations ``z[o]``
        (n, 2) N taken at ``points[o]`` (n, 2) m (``steps`` increasing); points outside
        the grid observe nothing. The same as::

            for each observation instant o, in order:
                predict(dt) once per step since the previous instant
                update(points[o][inside], z[o][inside])   # if any point is inside
            predict(dt) once per remaining step

        ``compiled`` (default): one compiled call, equal to that loop bit for bit
        (:func:`_kernel_rounding`); False runs the loop itself (the reference).

        Raises
        ------
        ValueError
            If the measurements of an instant are not finite (as :meth:`update`; what came
            before that instant is applied).
        """
        steps = np.asarray(steps, dtype=np.int64).reshape(-1)
        points = np.asarray(points, dtype=float)
        z = np.asarray(z, dtype=float)
        if points.ndim != 3 or points.shape[0] != len(steps) or points.shape[2] != 2 \
                or z.shape != points.shape:
            raise ValueError(f"points {points.shape} and z {z.shape} must both have shape "
                             f"({len(steps)}, n, 2)")
        if not (np.isfinite(dt) and dt >= 0):
            raise ValueError(f"dt must be finite and >= 0, got {dt}")
        if compiled and not _ROUNDING:
            _ROUNDING.append(_kernel_rounding())
            if _ROUNDING[0] is None:
                log.warning("belief: the compiled update matches numpy's rounding neither "
                            "fused nor plain on this machine; the numpy reference runs "
                            "(same numbers, slower)")
        if compiled and _ROUNDING[0] is not None:
            self._fuse_compiled(dt, n_steps, steps, points, z, _ROUNDING[0])
            return
        elapsed = 0
        for j, p, zz in zip(steps, points, z, strict=True):
            for _ in range(j - elapsed):
                self.predict(dt)
            elapsed = j
            inside = self.grid.contains(p)
            if inside.all():
                self.update(p, zz)
            elif inside.any():
                self.update(p[inside], zz[inside])
        for _ in range(n_steps - elapsed):
            self.predict(dt)

    def _fuse_compiled(self, dt, n_steps, steps, points, z, fused: bool) -> None:
        """:meth:`fuse_steps` as one call of the kernel, in place on mean and cov."""
        g = self.grid
        if not (self.mean.flags.c_contiguous and self._cov.flags.c_contiguous):
            self.mean = np.ascontiguousarray(self.mean)
            self._cov = np.ascontiguousarray(self._cov)
        c = g.n_cells
        y0, y1, z0, z1 = g.extent
        pending, bad = _fuse_steps(
            self.mean.reshape(c, 2), self._cov.reshape(c, 2, 2),
            np.ascontiguousarray(self.process_noise).reshape(c, 2, 2), self.measurement_noise,
            float(self._pending_dt), float(dt), int(n_steps), steps,
            np.ascontiguousarray(points), np.ascontiguousarray(z), g.origin[0], g.origin[1],
            g.cell_size, g.shape[0], g.shape[1], y0, y1, z0, z1, bool(fused))
        self._pending_dt = pending
        if bad >= 0:
            raise ValueError("measurements hold NaN or infinite values")

    # ------------------------------------------------------------------ read-outs

    def cost_map(self) -> np.ndarray:
        """Cost map (ny, nz): the magnitude of the mean force in each cell (N), Sect. 2.2.

        A new array per call (the caller may write into it), computed afresh: comparing the
        mean with a kept copy to reuse an earlier map cost more than this computation.
        ``sqrt(f_y * f_y + f_z * f_z)`` is ``np.linalg.norm(mean, axis=-1)`` bit for bit
        (its sum over an axis of two is that one addition), without its generic reduction.
        """
        m = self.mean
        return np.sqrt(m[..., 0] * m[..., 0] + m[..., 1] * m[..., 1])

    def uncertainty(self, points) -> np.ndarray:
        """trace(Sigma_D) (...,) N^2 of the cells holding the (..., 2) points (Sect. 2.2)."""
        return self.cell_uncertainty(self.grid.cell_of(points))

    def cell_uncertainty(self, cells) -> np.ndarray:
        """trace(Sigma_D) (...,) N^2 of the cells of (..., 2) int indices (:meth:`uncertainty`
        with the cells looked up once, e.g. a mission's fixed targets)."""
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
