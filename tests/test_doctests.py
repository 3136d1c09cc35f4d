"""The examples in the docstrings under src/windward run and print what they show.

Every module of the package is imported and its docstring examples are run with
the standard :mod:`doctest` runner (no option flags: an example must print
exactly what its docstring shows). Examples marked ``# doctest: +SKIP`` in the
source are skipped by the runner itself.
"""

from __future__ import annotations

import doctest
import importlib
import inspect
import pkgutil

import pytest

import windward

MODULES = sorted(m.name for m in pkgutil.walk_packages(windward.__path__, "windward."))

# A module whose examples currently fail because of a bug in the product (see the reason);
# strict, so the mark must be removed once the bug is fixed.
KNOWN_BROKEN: dict[str, str] = {}


def run_doctests(name: str) -> tuple[doctest.TestResults, str]:
    """Run the docstring examples of module ``name``.

    Returns
    -------
    results : doctest.TestResults
        Failed and attempted example counts.
    report : str
        The runner's report of the failures ('' when none failed).
    """
    module = importlib.import_module(name)
    finder = doctest.DocTestFinder(exclude_empty=True)
    runner = doctest.DocTestRunner(verbose=False)
    lines: list[str] = []
    for test in finder.find(module, name):
        runner.run(test, out=lines.append)
    return runner.summarize(verbose=False), "".join(lines)


@pytest.mark.parametrize(
    "name",
    [
        pytest.param(n, marks=pytest.mark.xfail(strict=True, reason=KNOWN_BROKEN[n]))
        if n in KNOWN_BROKEN else n
        for n in MODULES
    ],
)
def test_docstring_examples_pass(name):
    results, report = run_doctests(name)
    assert results.failed == 0, report


def test_every_module_with_examples_is_collected():
    # without this, a finder that sees no examples (a module skipped by the walk, a docstring
    # doctest cannot reach) would make every test above pass vacuously
    assert {"windward.world", "windward.scenario", "windward.sim.mission"} <= set(MODULES)
    for name in MODULES:
        source = inspect.getsource(importlib.import_module(name))
        runnable = [
            line for line in source.splitlines()
            if line.lstrip().startswith(">>>") and "doctest: +SKIP" not in line
        ]
        if runnable:
            attempted = run_doctests(name)[0].attempted
            assert attempted >= len(runnable), (name, attempted, len(runnable))
