"""The OR-Tools backend of plan_routes against the exact optimum of eq. (10).

OR-Tools' routing solver (path-cheapest-arc first solution, then guided local
search until the time limit) is a heuristic: its documentation promises no
optimality gap, and the result depends on how many iterations fit in the time
limit, hence on the machine's load. What is asserted:

* every plan is a valid route system (vertex-disjoint start -> goal paths on
  existing edges, each goal ending one route) whose reported cost equals the
  cost recomputed from its routes, and whose lower bound is the assignment
  value of eq. (7) computed by an independent MILP;
* it is no better than the exact optimum (a plan cheaper than the MILP optimum
  would mean the reported cost or the oracle is wrong);
* on at least 75 % of the instances it finds the exact optimum (to 1e-9).

Measured (k-NN instances of ``test_routing_oracle``, the paper's size): with
0.1 s, 79 of 80 (seed 1) and 26 of 27 (seed 4000, the instances below) optimal;
with 0.02 s, a fifth of the limit as on a loaded machine, 75 of 80 and 24 of 27
(89 %), worst gaps 49 % and 82 %. The 82 % instance (seed 4000, the first) stays
at 82 % with 2 s: the optimum threads 8 more interior vertices along a chain of
the sparse graph that guided local search never reaches, so some instances are
missed whatever the time. 75 % is therefore not a guarantee but a floor below
the rate measured at a fifth of the time limit (binomial false-alarm rate ~2 %
even if that reduced rate, 0.89, were the true one; ~0 at the rate at 0.1 s);
penalties scaled by 0.5 or 2 in the model (planted) give 48 % and 59 %.
"""

from __future__ import annotations

import numpy as np
import pytest

from test_routing_oracle import (
    PAPER_SIZE,
    assert_plan_is_its_routes,
    instances,
    milp_optimum,
)
from windward.routing import NoRouteError, plan_routes

pytest.importorskip("ortools")

TIME_LIMIT_S = 0.1


def test_ortools_plans_are_valid_and_mostly_optimal():
    """Validity on every instance, the exact optimum on most (see the module docstring)."""
    feasible = optimal = 0
    gaps = []
    for A, starts, goals in instances(4000, 30, **PAPER_SIZE):
        want = milp_optimum(A, starts, goals)
        if want is None:
            with pytest.raises(NoRouteError):
                plan_routes(A, starts, goals, backend="ortools", time_limit_s=TIME_LIMIT_S)
            continue
        feasible += 1
        plan = plan_routes(A, starts, goals, backend="ortools", time_limit_s=TIME_LIMIT_S)
        assert_plan_is_its_routes(A, starts, goals, plan)
        bound, _ = milp_optimum(A, starts, goals, allow_subtours=True)
        assert plan.lower_bound == pytest.approx(bound, rel=1e-9, abs=1e-12)
        assert plan.cost >= want[0] * (1 - 1e-9) - 1e-12
        gap = plan.cost / want[0] - 1.0
        gaps.append(gap)
        optimal += gap <= 1e-9
    assert feasible >= 20
    assert optimal >= 0.75 * feasible, f"OR-Tools optimal on {optimal} of {feasible}; gaps {gaps}"


def test_ortools_ignores_edges_out_of_goals_and_into_starts():
    # 0 -> 2 -> 3 is the only real route; the cheap edges 3 -> 1 (out of the goal) and
    # 1 -> 0 (into the start) must not be used, and the interior vertex 1 is paid
    inf = np.inf
    A = np.full((4, 4), inf)
    A[0, 2], A[2, 3] = 5.0, 5.0
    A[0, 1], A[3, 1], A[1, 0] = 0.1, 0.1, 0.1
    A[1, 1], A[2, 2] = 7.0, 1.0
    plan = plan_routes(A, [0], [3], backend="ortools", time_limit_s=TIME_LIMIT_S)
    assert plan.routes == [[0, 2, 3]]
    assert plan.unvisited == [1]
    assert plan.cost == pytest.approx(17.0)
