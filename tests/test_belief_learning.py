"""The belief learns the truth (issue 9, item 2; paper Sect. 2.2 and Fig. 8).

Two statements with oracles derived here:

* synthetic: a field that IS the filter's model (a random walk per cell, observed with
  noise R) is tracked with an error inside a bound derived from R, the process noise
  and the number of observations of each cell;
* a paper mission: in every cell the vehicles observed, the belief mean lies within a
  bound of the true mean derived from the cell's posterior covariance, the gust and
  sensor noise and the field's variation inside the cell; and the Fig. 8 edge cost
  error falls over the routing events by more than its own fluctuations explain.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.stats import kendalltau

from windward import load_scenario
from windward.belief import DisturbanceBelief
from windward.geometry import Grid
from windward.sim.build import build_belief
from windward.sim.mission import Mission

# --------------------------------------------------------------------------- synthetic


def averaging_bound(n: np.ndarray, r: float, q_dt: float) -> np.ndarray:
    """Upper bound on the per-axis posterior variance after ``n`` observations, one every
    step, of a random walk with step variance ``q_dt`` observed with noise variance ``r``.

    The Kalman filter is the minimum-variance estimator under its model, so its variance
    is at most that of any other unbiased estimator: the mean of the last k observations.
    Its error is the noise mean (variance r / k) plus the mean drift of the k observed
    states away from the current one; the m-th last increment enters k - m of them, so
    that drift has variance q_dt / k^2 sum_{a=1}^{k-1} a^2 = q_dt (k - 1)(2k - 1) / (6k).
    The bound is the best window: min over 1 <= k <= n of r / k + q_dt (k-1)(2k-1) / (6k)
    ("sqrt(R/n) plus the drift": r / n while the drift is small, a floor of order
    sqrt(r q_dt) once it is not).
    """
    k = np.arange(1, int(n.max()) + 1, dtype=float)
    per_window = r / k + q_dt * (k - 1) * (2 * k - 1) / (6 * k)
    return np.minimum.accumulate(per_window)[n - 1]


@pytest.fixture(scope="module")
def tracked():
    """A 20 x 10 grid of cells whose true force is a random walk with the paper's rates
    (10 Hz measurements, Sigma_w = 0.01 N^2/s, R = 0.3^2 N^2, prior std 1 N). Cell i is
    observed in the last n_i of N rounds (n_i from 1 to N), so every cell's last
    observation is the last round and the bound above applies as it stands."""
    rng = np.random.default_rng(9)
    grid = Grid((0.0, 0.0), (20, 10), 1.0)
    p0, q, r, dt, rounds = 1.0, 0.01, 0.09, 0.1, 300
    belief = DisturbanceBelief(grid, [0.3, 0.0], p0, q, r)
    shape = (*grid.shape, 2)
    truth = belief.mean + np.sqrt(p0) * rng.standard_normal(shape)  # a draw from the prior
    n_obs = np.geomspace(1, rounds, grid.n_cells).round().astype(int).reshape(grid.shape)
    rng.shuffle(n_obs.reshape(-1))
    centres = grid.centers()
    for k in range(rounds):
        belief.predict(dt)
        truth = truth + np.sqrt(q * dt) * rng.standard_normal(shape)
        seen = n_obs >= rounds - k
        z = truth[seen] + np.sqrt(r) * rng.standard_normal((int(seen.sum()), 2))
        belief.update(centres[seen], z)
    return {"belief": belief, "truth": truth, "bound": averaging_bound(n_obs, r, q * dt)}


def test_error_within_four_sigma_of_the_averaging_bound(tracked):
    """|mean - truth| <= 4 sqrt(bound) per axis in every cell: the error is N(0, P) with
    P <= bound, so with 400 components a false alarm has probability < 400 * 6.3e-5."""
    err = tracked["belief"].mean - tracked["truth"]
    limit = 4 * np.sqrt(tracked["bound"])[..., None]
    worst = np.unravel_index(np.argmax(np.abs(err) / limit), err.shape)
    assert np.all(np.abs(err) <= limit), (worst, err[worst], limit[worst[:2]])


def test_filter_covariance_obeys_the_bound_and_is_calibrated(tracked):
    """The filter's own P (isotropic here) is <= the bound; and the errors normalised by it
    are standard normal: the mean of e^2 / P over 400 components is 1 within 4 standard
    errors sqrt(2 / 400) of a chi-square mean."""
    cov = tracked["belief"].cov
    np.testing.assert_allclose(cov[..., 0, 1], 0.0, atol=1e-15)
    p = cov[..., 0, 0]
    np.testing.assert_allclose(cov[..., 1, 1], p, rtol=1e-12)
    assert np.all(p <= tracked["bound"] * (1 + 1e-12))
    err = tracked["belief"].mean - tracked["truth"]
    nees = (err**2 / p[..., None]).mean()
    assert abs(nees - 1.0) <= 4 * np.sqrt(2 / err.size), nees


# --------------------------------------------------------------------------- a mission

MISSION_S = 150.0


@pytest.fixture(scope="module")
def mission_run():
    """A 150 s adaptive mission on ``paper`` (seed 0), advanced by hand to keep the belief:
    from record tick to record tick (``Mission.advance`` is that many ``step`` calls in one
    compiled loop, and stops early at a visit), as ``Mission.run`` flies it."""
    scenario = load_scenario("paper")
    mission = Mission(scenario, "adaptive", seed=0)
    state = mission.initial_state()
    n_ticks, every = round(MISSION_S / mission.dt), mission.record_every
    while state.tick < n_ticks:
        mission.advance(state, min(n_ticks, (state.tick // every + 1) * every) - state.tick)
    return scenario, mission, state


def within_cell_extremes(mission, cells: np.ndarray, samples: int = 21):
    """Per cell: the largest |D(p) - D(centre)| per axis over points p of the cell, and the
    largest per-axis observation noise variance (gust variance at p + sensor variance).

    Dense sampling of the cell; the sampling gap is covered by adding the largest slope
    seen between neighbouring samples times the gap."""
    grid, truth = mission.grid, mission.truth
    h = grid.cell_size
    u = np.linspace(0.0, 1.0, samples)
    lo = np.asarray(grid.origin) + cells * h  # (C, 2) lower-left corners
    pts = lo[:, None, None, :] + h * np.stack(np.meshgrid(u, u, indexing="ij"), -1)[None]
    d = truth.mean(pts)  # (C, s, s, 2)
    centre = truth.mean(grid.center_of(cells))[:, None, None, :]
    gap = h / (samples - 1)
    slope = max(np.abs(np.diff(d, axis=1)).max(), np.abs(np.diff(d, axis=2)).max()) / gap
    spread = np.abs(d - centre).max(axis=(1, 2)) + slope * gap
    sensor = mission.scenario.vehicle.sensor_noise_std_N ** 2
    noise = truth.gust_variance(pts).max(axis=(1, 2)) + sensor  # (C, 2)
    return spread, noise


def test_belief_converges_to_the_truth_in_observed_cells(mission_run):
    """In every observed cell the mean is a convex combination of the prior mean m0 and the
    observations z_k (each update is m <- (1 - K) m + K z with scalar K, as every matrix is
    isotropic here), with weights w_0 + sum w_k = 1. Under the filter's model its variance
    P >= w_0^2 P0 + R sum w_k^2. Each z_k = D(p_k) + gust + sensor noise, p_k in the cell,
    so per axis

        |m - D(c)| <= sqrt(P / P0) |m0 - D(c)|  +  max_p |D(p) - D(c)|
                      + 4 sqrt(P / R) sigma_max

    (prior residue, the field's variation inside the cell, 4 sigma of the noise sum). A
    cell counts as observed once P < R (at least one observation's worth of information:
    a vehicle crossing a 0.5 m cell at 1 m/s takes about five)."""
    scenario, mission, state = mission_run
    belief = state.belief
    cfg = scenario.belief
    p0, r = cfg.prior_std_N**2, cfg.measurement_noise_std_N**2
    prior = build_belief(scenario).mean
    p = belief.cov[..., 0, 0]
    observed = np.argwhere(p < r)
    assert len(observed) >= 30, "the vehicles should have observed many cells in 150 s"
    iy, iz = observed.T
    truth_c = mission.truth.mean(mission.grid.center_of(observed))
    spread, noise = within_cell_extremes(mission, observed)
    pc = p[iy, iz][:, None]
    limit = (
        np.sqrt(pc / p0) * np.abs(prior[iy, iz] - truth_c)
        + spread
        + 4 * np.sqrt(pc / r) * np.sqrt(noise)
    )
    err = np.abs(belief.mean[iy, iz] - truth_c)
    worst = np.argmax(err / limit)
    assert np.all(err <= limit), (observed[worst // 2], err.flat[worst], limit.flat[worst])
    # and the belief is far closer to the truth there than the prior was
    prior_err = np.abs(prior[iy, iz] - truth_c)
    assert err.mean() < prior_err.mean() / 2


def test_edge_cost_error_falls_over_the_mission(mission_run):
    """Fig. 8: the edge cost error decreases over successive routing events.

    Two statistics of the data: Kendall's tau of the error against the event index is
    negative with one-sided p < 1e-3; and the drop first - last exceeds 4 s sqrt(N - 1),
    what a trendless random walk with the observed event-to-event step std s would
    reach over the N events at 4 sigma."""
    _, _, state = mission_run
    e = np.array([ev.edge_cost_error for ev in state.events])
    assert len(e) >= 10
    tau = kendalltau(np.arange(len(e)), e, alternative="less")
    assert tau.pvalue < 1e-3, tau
    s = np.std(np.diff(e), ddof=1)
    assert e[0] - e[-1] > 4 * s * np.sqrt(len(e) - 1), (e[0], e[-1], s)
