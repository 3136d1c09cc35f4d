"""The 2-D quadrotor of Sect. 2.1 in closed loop with its backstepping controller (eq. 1).

State ``x = (y, z, theta, dy, dz, dtheta)`` (m, m, rad, m/s, m/s, rad/s), z up.
The controller tracks a reference ``(p_d, v_d, a_d)``::

    f       = -kp (p - p_d) - kv (v - v_d) + m g e2 + m a_d       (DESIGN.md erratum: + m g e2)
    F       = clip([-sin th, cos th] . f, 0, F_max)
    theta_d = atan2(-f_y, f_z)
    M       = clip(-kR (th - theta_d) - kOmega (dth - dtheta_d), -M_max, M_max)

and the vehicle obeys ``m p'' = F (-sin th, cos th) - m g e2 + D``, ``J th'' = M``, with
``dtheta_d`` taken as zero (:func:`control`). Everything is batched over any leading
dimensions (vehicles x branches) by numpy broadcasting; RK4 holds D constant over a step.
This is the readable reference; the hot loops (CL-RRT rollouts, the simulator's flight)
run its scalar transcription in :mod:`windward.planning.kernels`, tested against it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from windward.scenario import GRAVITY_MPS2, VehicleConfig

__all__ = [
    "QuadrotorParams",
    "Control",
    "control",
    "closed_loop_derivative",
    "rk4_step",
    "simulate",
    "SimulationResult",
    "hover_state",
]


@dataclass(frozen=True)
class QuadrotorParams:
    """Vehicle and controller parameters of eq. (1).

    Parameters
    ----------
    mass : float
        m, kg.
    inertia : float
        J, kg m^2.
    kp, kv : float
        Position (N/m) and velocity (N s/m) gains.
    kR, kOmega : float
        Attitude (N m/rad) and attitude-rate (N m s/rad) gains.
    max_thrust : float
        Thrust limit F_max (N); thrust is clipped to [0, F_max].
    max_moment : float
        Moment limit (N m); |M| <= max_moment.
    gravity : float
        g, m/s^2.
    """

    mass: float
    inertia: float
    kp: float
    kv: float
    kR: float
    kOmega: float
    max_thrust: float
    max_moment: float
    gravity: float = GRAVITY_MPS2

    def __post_init__(self):
        for name in ("mass", "inertia", "kp", "kv", "kR", "kOmega", "max_thrust", "max_moment"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value > 0):
                raise ValueError(f"QuadrotorParams.{name} must be finite and > 0, got {value}")

    def as_array(self) -> np.ndarray:
        """(9,) float64: mass, inertia, kp, kv, kR, kOmega, max_thrust, max_moment, gravity
        (the packed form the compiled kernels of :mod:`windward.planning.kernels` take)."""
        return np.array([self.mass, self.inertia, self.kp, self.kv, self.kR, self.kOmega,
                         self.max_thrust, self.max_moment, self.gravity], dtype=float)

    @classmethod
    def from_config(cls, vehicle: VehicleConfig) -> QuadrotorParams:
        """Parameters of a scenario's ``vehicle`` section."""
        return cls(
            mass=vehicle.mass_kg,
            inertia=vehicle.inertia_kgm2,
            kp=vehicle.kp,
            kv=vehicle.kv,
            kR=vehicle.kR,
            kOmega=vehicle.kOmega,
            max_thrust=vehicle.max_thrust_N,
            max_moment=vehicle.max_moment_Nm,
        )


class Control(NamedTuple):
    """Controller output, each of shape (...,)."""

    thrust: np.ndarray  #: F, N, in [0, max_thrust]
    moment: np.ndarray  #: M, N m, |M| <= max_moment
    theta_d: np.ndarray  #: desired pitch, rad
    saturated: np.ndarray  #: bool, the unclipped thrust lay outside [0, max_thrust]


def hover_state(position) -> np.ndarray:
    """State (..., 6) at rest, level, at the (..., 2) ``position``."""
    p = np.asarray(position, dtype=float)
    x = np.zeros((*p.shape[:-1], 6))
    x[..., :2] = p
    return x


def _control(params: QuadrotorParams, x, pos_d, vel_d, acc_d):
    """Eq. (1) controller; returns F, M, theta_d, saturated, sin th, cos th."""
    m = params.mass
    fy = m * acc_d[..., 0] - params.kp * (x[..., 0] - pos_d[..., 0]) - params.kv * (
        x[..., 3] - vel_d[..., 0]
    )
    fz = (
        m * (acc_d[..., 1] + params.gravity)
        - params.kp * (x[..., 1] - pos_d[..., 1])
        - params.kv * (x[..., 4] - vel_d[..., 1])
    )
    th = x[..., 2]
    s = np.sin(th)
    c = np.cos(th)
    raw = c * fz - s * fy
    thrust = np.clip(raw, 0.0, params.max_thrust)
    saturated = raw != thrust
    theta_d = np.arctan2(-fy, fz)
    moment = np.clip(
        params.kR * (theta_d - th) - params.kOmega * x[..., 5],
        -params.max_moment,
        params.max_moment,
    )
    return thrust, moment, theta_d, saturated, s, c


def control(params: QuadrotorParams, x, ref_pos, ref_vel, ref_acc) -> Control:
    """The backstepping controller of eq. (1) (with DESIGN.md's ``+ m g e2``).

    ``dtheta_d`` is taken as zero. The analytic value needs the time derivative of ``f``,
    i.e. the vehicle's acceleration (which contains the unknown disturbance D: the
    controller has no disturbance feed-forward, DESIGN.md) and the reference jerk. With
    the attitude loop >= 3x faster than the position loop (checked by
    ``scenario.check_consistency``) the lag this costs is small and bounded; the circle
    test in ``tests/test_quadrotor.py`` derives that bound.

    Parameters
    ----------
    params : QuadrotorParams
    x : (..., 6) array_like
        State (y, z, theta, dy, dz, dtheta).
    ref_pos, ref_vel, ref_acc : (..., 2) array_like
        Reference p_d (m), v_d (m/s), a_d (m/s^2); broadcast against ``x``.

    Returns
    -------
    Control
        ``thrust`` F (N), ``moment`` M (N m), ``theta_d`` (rad), ``saturated`` (bool), each (...,).

    Examples
    --------
    >>> p = QuadrotorParams(0.5, 0.0025, 4.0, 3.0, 0.5, 0.06, 9.0, 0.5)
    >>> u = control(p, hover_state([1.0, 2.0]), [1.0, 2.0], [0, 0], [0, 0])
    >>> round(float(u.thrust), 3), float(u.moment) == 0.0  # hover: F = m g, no moment
    (4.905, True)
    """
    x = np.asarray(x, dtype=float)
    pos, vel, acc = (np.asarray(r, dtype=float) for r in (ref_pos, ref_vel, ref_acc))
    thrust, moment, theta_d, saturated, _, _ = _control(params, x, pos, vel, acc)
    return Control(thrust, moment, theta_d, saturated)


def closed_loop_derivative(params: QuadrotorParams, x, pos_d, vel_d, acc_d, disturbance):
    """Time derivative of the closed loop (eq. 1) and the thrust-saturation flag.

    Parameters
    ----------
    params : QuadrotorParams
    x : (..., 6) ndarray
        State.
    pos_d, vel_d, acc_d : (..., 2) ndarray
        Reference at this instant.
    disturbance : (..., 2) ndarray
        D = (d_y, d_z), N.

    Returns
    -------
    xdot : (..., 6) ndarray
    saturated : (...,) bool ndarray
    """
    thrust, moment, _, saturated, s, c = _control(params, x, pos_d, vel_d, acc_d)
    inv_m = 1.0 / params.mass
    xdot = np.empty(np.broadcast_shapes(x.shape, disturbance.shape[:-1] + (6,)))
    xdot[..., 0:2] = x[..., 3:5]
    xdot[..., 2] = x[..., 5]
    xdot[..., 3] = (disturbance[..., 0] - thrust * s) * inv_m
    xdot[..., 4] = (disturbance[..., 1] + thrust * c) * inv_m - params.gravity
    xdot[..., 5] = moment * (1.0 / params.inertia)
    return xdot, saturated


def rk4_step(params: QuadrotorParams, x, ref_t0, ref_mid, ref_t1, disturbance, dt: float):
    """One classical Runge-Kutta step of the closed loop; D is held over the step.

    Parameters
    ----------
    params : QuadrotorParams
    x : (..., 6) ndarray
        State at t.
    ref_t0, ref_mid, ref_t1 : (..., 3, 2) ndarray
        Reference rows (p_d, v_d, a_d) at t, t + dt/2 and t + dt.
    disturbance : (..., 2) ndarray
        Force D (N) applied during the step.
    dt : float
        Step (s).

    Returns
    -------
    x_next : (..., 6) ndarray
        State at t + dt.
    saturated : (...,) bool ndarray
        Thrust saturation at the start of the step.
    """
    k1, saturated = closed_loop_derivative(
        params, x, ref_t0[..., 0, :], ref_t0[..., 1, :], ref_t0[..., 2, :], disturbance
    )
    half = 0.5 * dt
    pm, vm, am = ref_mid[..., 0, :], ref_mid[..., 1, :], ref_mid[..., 2, :]
    k2, _ = closed_loop_derivative(params, x + half * k1, pm, vm, am, disturbance)
    k3, _ = closed_loop_derivative(params, x + half * k2, pm, vm, am, disturbance)
    k4, _ = closed_loop_derivative(
        params, x + dt * k3, ref_t1[..., 0, :], ref_t1[..., 1, :], ref_t1[..., 2, :], disturbance
    )
    return x + (dt / 6.0) * (k1 + 2.0 * (k2 + k3) + k4), saturated


@dataclass(frozen=True)
class SimulationResult:
    """A closed-loop simulation on the grid ``t_k = k dt``.

    Attributes
    ----------
    t : (K+1,) ndarray, s
    x : (K+1, ..., 6) ndarray
        States; ``x[0]`` is the initial state.
    thrust, moment : (K, ..., ) ndarray
        F (N) and M (N m) at the start of each step.
    saturated : (K, ...) bool ndarray
        Thrust saturation at the start of each step.
    """

    t: np.ndarray
    x: np.ndarray
    thrust: np.ndarray
    moment: np.ndarray
    saturated: np.ndarray


ReferenceFn = Callable[[np.ndarray], np.ndarray]


def simulate(
    params: QuadrotorParams,
    x0,
    reference: ReferenceFn,
    n_steps: int,
    dt: float,
    disturbance_fn: Callable[[np.ndarray, int], np.ndarray] | None = None,
) -> SimulationResult:
    """Integrate the closed loop with RK4 over ``n_steps`` steps of ``dt``.

    Parameters
    ----------
    params : QuadrotorParams
    x0 : (..., 6) array_like
        Initial state(s).
    reference : callable
        ``reference(t)`` with ``t`` a (T,) array of times returns a (T, ..., 3, 2)
        (or broadcastable (T, 3, 2)) array of rows (p_d, v_d, a_d). It is called once,
        at every half step.
    n_steps : int
        Number of steps K.
    dt : float
        Step (s).
    disturbance_fn : callable, optional
        ``disturbance_fn(x, k) -> (..., 2)`` N, evaluated at the start of step k and held
        over it. Default: no disturbance.

    Returns
    -------
    SimulationResult

    Raises
    ------
    ValueError
        If ``dt`` or ``n_steps`` is not positive, or the state turns non-finite.

    Examples
    --------
    >>> p = QuadrotorParams(0.5, 0.0025, 4.0, 3.0, 0.5, 0.06, 9.0, 0.5)
    >>> hold = lambda t: np.zeros((len(t), 3, 2)) + [[1.0, 2.0], [0, 0], [0, 0]]
    >>> r = simulate(p, hover_state([1.0, 2.0]), hold, 10, 0.01)
    >>> r.x.shape
    (11, 6)
    """
    if not (np.isfinite(dt) and dt > 0):
        raise ValueError(f"dt must be finite and > 0, got {dt}")
    if n_steps < 1:
        raise ValueError(f"n_steps must be >= 1, got {n_steps}")
    x = np.array(x0, dtype=float)
    if x.shape[-1:] != (6,):
        raise ValueError(f"x0 must have shape (..., 6), got {x.shape}")
    half_times = np.arange(2 * n_steps + 1) * (0.5 * dt)
    ref = np.asarray(reference(half_times), dtype=float)
    ref = np.broadcast_to(ref, (len(half_times), *x.shape[:-1], 3, 2))
    zero = np.zeros((*x.shape[:-1], 2))
    xs = np.empty((n_steps + 1, *x.shape))
    thrust = np.empty((n_steps, *x.shape[:-1]))
    moment = np.empty_like(thrust)
    sat = np.empty(thrust.shape, dtype=bool)
    xs[0] = x
    for k in range(n_steps):
        d = zero if disturbance_fn is None else np.asarray(disturbance_fn(x, k), dtype=float)
        r0 = ref[2 * k]
        f, mom, _, _, _, _ = _control(params, x, r0[..., 0, :], r0[..., 1, :], r0[..., 2, :])
        thrust[k] = f
        moment[k] = mom
        x, sat[k] = rk4_step(params, x, r0, ref[2 * k + 1], ref[2 * k + 2], d, dt)
        xs[k + 1] = x
    if not np.all(np.isfinite(xs)):
        raise ValueError("simulation diverged: the state holds NaN or infinite values")
    return SimulationResult(np.arange(n_steps + 1) * dt, xs, thrust, moment, sat)
