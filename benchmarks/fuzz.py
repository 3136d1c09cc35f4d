"""The longer fuzz campaign of issue 12 (the CI test is tests/test_fuzz.py).

Runs the same property as the test (a mutated bundled scenario is refused with one
ScenarioError line, or a 1 s mission runs to the end with finite summary values) for
many more examples with a random seed, and prints examples tried, refused, run, and
every failure with its mutation (a failure is any other exception or a non-finite
value). Record the figures in RELIABILITY.md.

    PYTHONPATH=src python benchmarks/fuzz.py --examples 1000 --seed 1
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
import traceback
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))

from hypothesis import HealthCheck, given, seed, settings  # noqa: E402

from test_fuzz import BASES, base_data, check_contract, mutation  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--examples", type=int, default=1000, help="examples per base scenario")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="windward-fuzz-"))
    counts = {"rejected": 0, "ran": 0, "failed": 0}
    failures: list[str] = []
    t0 = time.perf_counter()
    for base in BASES:
        data = base_data(base)

        @settings(max_examples=args.examples, deadline=None, database=None,
                  suppress_health_check=list(HealthCheck))
        @given(mutation(data))
        def prop(mutated):
            try:
                counts[check_contract(mutated[0], tmp)] += 1
            except Exception as exc:  # a contract failure: record it and go on
                counts["failed"] += 1
                where = traceback.extract_tb(exc.__traceback__)[-1]
                failures.append(f"{base}: {mutated[1]} -> {type(exc).__name__}: "  # noqa: B023
                                f"{str(exc).splitlines()[0][:160]} "
                                f"({Path(where.filename).name}:{where.lineno})")

        seed(args.seed)(prop)()
    total = sum(counts.values())
    print(f"examples {total} (rejected {counts['rejected']}, ran {counts['ran']}, "
          f"failed {counts['failed']}) in {time.perf_counter() - t0:.0f} s, seed {args.seed}")
    for f in failures:
        print("FAIL", f)
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
