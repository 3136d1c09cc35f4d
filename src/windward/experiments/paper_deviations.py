"""The report's "Deviations from the paper" section (issue 13).

Where windward departs from the text of Desaraju, Liu and Michael, and which
values of the bundled scenarios are ours, not the paper's (which gives none),
with the reason for each. The numbers are read from the scenario the report ran,
so the section cannot drift from the runs.
"""

from __future__ import annotations

from windward.scenario import Scenario

__all__ = ["deviations_markdown"]


def deviations_markdown(scenario: Scenario, centre_noise_factor: float | None = None) -> list[str]:
    """The section's markdown lines for the base scenario (``paper``).

    Parameters
    ----------
    scenario : Scenario
        The resolved base scenario of the report.
    centre_noise_factor : float, optional
        The centre region's Sigma_w multiplier of ``paper-center3x``.
    """
    b, w = scenario.belief, scenario.world.bounds
    r, c, v = scenario.routing, scenario.planning.clrrt, scenario.vehicle
    gusts = sorted({float(np_max(comp.gust_std_N)) for comp in scenario.field.components})
    centre = (f" (x{centre_noise_factor:g} in the centre region of `paper-center3x`)"
              if centre_noise_factor else "")
    return [
        "## Deviations from the paper",
        "",
        "**Measurement model.** The paper writes the observation as z_k = mu_D + nu_k with "
        "nu_k ~ N(0, Sigma_D), the cell's own belief covariance. Read literally, the Kalman "
        "gain is 1/2 at every update and the covariance halves per observation whatever the "
        "sensor, so the uncertainty would not depend on how noisy the draught is. windward "
        f"observes each cell with a fixed noise R = ({b.measurement_noise_std_N:g} N)^2 I "
        "(`belief.measurement_noise_std_N`), the reading under which the filter is a filter.",
        "",
        "**The router.** The paper solves its eq. (10) with the Hungarian algorithm on the "
        "bipartite graph (one assignment). windward solves the same objective more strongly: "
        "the assignment (SciPy's `linear_sum_assignment`), then subtours the assignment "
        "closes are spliced into routes where that lowers the cost, a local search (insertion, "
        "relocation, swap, or-opt, tail exchange), and a branch and bound on the "
        "assignment's subtours that usually proves the plan optimal at this size; the "
        "assignment's value is kept as a lower bound (every plan carries its optimality "
        "gap). Routes are "
        "vertex-disjoint as in the paper. The tour baseline uses no router: each vehicle "
        "flies single-vertex routes along the cycle.",
        "",
        "**lambda normalised over all targets.** The paper prints lambda_i = trace_i / "
        "sum_{j=1..n} trace_j, a sum over the n vehicles' goals; windward sums over all m "
        "targets, so the lambda_i form a distribution and delta_i = delta lambda_i stays "
        "bounded by delta whatever the goals.",
        "",
        f"**The clearance and separation margins.** The CL-RRT keeps {c.clearance_m:g} m "
        "between a branch's body and any obstacle or wall (`planning.clrrt.clearance_m`: "
        "above the 99th percentile of the tracking error on `paper`, 0.15-0.20 m, and no "
        f"larger than the visit radius) and {c.separation_m:g} m between a branch and another "
        "vehicle's committed prediction (`planning.clrrt.separation_m`: two radii plus "
        "sqrt(2) x the 99th-percentile tracking error). Neither is in the paper; claim (d) "
        "above is measured with the separation margin on and off.",
        "",
        "**The rest-point correction.** The paper's controller has no integral action, so a "
        "vehicle holding still under a force D rests D / kp off its reference. When a vehicle "
        "is at rest near its goal, the CL-RRT adds the observed rest error (the part of the "
        "steady offset the belief's mean gets wrong) to its predicted rest points, so the "
        "next rest lands on the goal (`CLRRT.rest_bias`).",
        "",
        f"**Snapped targets.** The belief resolves a target only as its "
        f"{scenario.world.cell_size_m:g} m cell, so targets are moved to their cell centres "
        f"and a visit (within {r.visit_radius_m:g} m, at most half a cell) always observes "
        "the cell whose uncertainty it is meant to reduce.",
        "",
        "**Visits, the tour and the metrics (ours).** A visit is a vehicle reaching the next "
        "target of its route from outside its visit radius (the paper does not define one). "
        "The tour baseline spreads the vehicles "
        "evenly round the cycle (phase slots round(j m / n) apart, the rotation and the "
        "assignment of slots to vehicles minimising the total distance) and each vehicle "
        "then advances its own pointer one vertex per arrival, so a delayed vehicle never "
        "makes the others skip (the rule does not hold the spacing in time: unequal leg "
        f"times can still close it over a long mission). The steady mean excludes the first "
        f"{scenario.metrics.warmup_s:g} s (`metrics.warmup_s`), the decay from the prior.",
        "",
        "**Invented scenario values** (the paper gives none of them):",
        "",
        f"- world {w.y_max - w.y_min:g} m x {w.z_max - w.z_min:g} m, cells of "
        f"{scenario.world.cell_size_m:g} m: three vehicles at "
        f"{scenario.planning.nominal_speed_mps:g} m/s cover ten targets about 18 s apart "
        "in time, so a 600 s mission revisits every target about 30 times; a cell is 2.5 "
        "vehicle radii, fine enough for the draught's width and coarse enough for a fast "
        "A* and Dijkstra.",
        f"- noises: prior std {b.prior_std_N:g} N per axis (the prior's jet is 1.0 N and "
        "1.8 m off the true 2.5 N draught, an error of one to two prior stds), Sigma_w = "
        f"{b.process_noise_N2_per_s:g} N^2/s per axis{centre} (a cell left alone for "
        f"{b.prior_std_N ** 2 / b.process_noise_N2_per_s:g} s regains the prior's variance, "
        "several revisit intervals, so the order of visits matters), R from a "
        f"{b.measurement_noise_std_N:g} N std (about the strongest gusts, std "
        f"{', '.join(f'{g:g}' for g in gusts)} N, with the sensor's {v.sensor_noise_std_N:g} "
        f"N added: the filter's R is the noise the draught really shows), "
        f"{b.measurement_rate_hz:g} Hz.",
        f"- k = {r.k_nearest}: each target links to its {r.k_nearest} nearest "
        f"({r.k_nearest * len(scenario.targets)} directed edges), a sparse graph like the "
        "paper's Fig. 6(c); with k = 1 three vertex-disjoint routes often do not exist and "
        "the router falls back to direct start-goal edges.",
        f"- delta = {r.delta:g}: with lambda summing to 1 a target of average uncertainty "
        f"weighs delta / m = {r.delta / len(scenario.targets):g} cost units, a fifth of a "
        "typical edge (about 11 on the true "
        "cost map), so a route detours through a vertex only when it is markedly more "
        "uncertain than the rest or the detour is short.",
        f"- beta = {r.beta:g} 1/N: a cell under the draught's peak (about 2.9 N) costs about "
        "four times its length, so routes and global paths avoid the draught without "
        "refusing it when it is the only way.",
    ]


def np_max(value) -> float:
    """Largest entry of a scalar or a 2-vector (a component's gust std, N)."""
    return max(value) if isinstance(value, list | tuple) else float(value)
