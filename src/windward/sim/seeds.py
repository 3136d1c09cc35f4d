"""The random streams of a run, all spawned from one seed (DESIGN.md, "Determinism").

Every part of windward that draws random numbers for a mission or a single flight
takes its generator from :func:`mission_rngs`, so one seed names one run.
"""

from __future__ import annotations

import numpy as np

__all__ = ["mission_rngs"]


def mission_rngs(seed: int) -> dict[str, np.random.Generator]:
    """The run's independent random streams, all spawned from ``seed`` (DESIGN.md).

    ``truth``: gusts and sensor noise of the simulated world; ``plan``: the
    CL-RRT's samples of the belief; ``routing``: the random strategy's goals.
    The streams are the same for every strategy, so strategies compared on one
    seed fly through the same gusts.
    """
    truth, plan, routing = np.random.SeedSequence(int(seed)).spawn(3)
    return {
        "truth": np.random.default_rng(truth),
        "plan": np.random.default_rng(plan),
        "routing": np.random.default_rng(routing),
    }
