"""Mutation testing of the core modules with mutmut 3, within a wall-time budget.

A habit, not CI (too slow; issue 9 item 7): rerun after big changes and record the score
and the surviving mutants in TESTING.md. Each module runs, in turn, in its own copy of the
project (``build/mutation/<module>/``: ``src/``, ``tests/`` and a ``pyproject.toml`` whose
``[tool.mutmut]`` section is narrowed to that module and its tests), so the tree stays
clean and mutmut's verdicts survive between runs; ``--fresh`` starts over. The modules
share the budget in order; the report goes to ``build/mutation/report.md``.

Modules are addressed by dotted name, optionally followed by ``:`` and comma-separated
function globs (``Class.method`` for methods), e.g. ``windward.routing.search:PlanState.*``.
Edit :data:`MODULES` when the package layout changes; a module that no longer exists is
reported and skipped. Each module lists the test files that exercise it: only those run
(mutmut then runs, for each mutant, the selected tests that call the mutated function).

Examples
--------
::

    python scripts/mutation.py --list
    python scripts/mutation.py -m windward.belief -m windward.routing.costs --budget 20
    python scripts/mutation.py -m "windward.routing.search:_try_*,local_search" --budget 30
    python scripts/mutation.py --report-only          # the table and survivors of the last run

Score: detected / checked, where detected = killed + timeout (+ caught by type check) and
checked counts every mutant with a verdict; "no tests" (no selected test calls the
function) and "survived" are the misses. Mutants still unchecked when the budget ran out
are listed as such and run first next time (without ``--fresh``).
"""

from __future__ import annotations

import argparse
import datetime as dt
import fnmatch
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
import tomllib
from collections import Counter
from importlib.metadata import version
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

# module[:function globs] -> the test files that exercise it (paths relative to the root).
# Keep heavy consumers (whole missions, sweeps) out: every selected test that calls a
# mutated function runs for each of its mutants.
_ROUTER_TESTS = (
    "tests/test_routing_oracle.py",  # brute force / MILP optimum at the paper's size
    "tests/test_routing_assignment.py",
    "tests/test_routing_ortools.py",
    "tests/test_routing_search.py",  # local optimality, kicks, branch and bound as units
)
MODULES: dict[str, tuple[str, ...]] = {
    "windward.belief": ("tests/test_belief.py", "tests/test_kernels.py"),
    "windward.routing.costs": ("tests/test_routing_costs.py", "tests/test_routing_graph.py"),
    "windward.routing.problem": _ROUTER_TESTS,
    "windward.routing.assignment": _ROUTER_TESTS,
    "windward.routing.search": _ROUTER_TESTS,
    "windward.routing.strategies": ("tests/test_routing_strategies.py",),
    # unit oracles only: tests/test_mission_oracles.py recomputes the summary from whole
    # missions (20-30 s per mutant)
    "windward.sim.metrics": ("tests/test_sim_metrics.py", "tests/test_routing_graph.py"),
    "windward.geometry": ("tests/test_world.py",),
}

# verdicts as `mutmut results --all=True` prints them
DETECTED = ("killed", "timeout", "caught by type check")
PENDING = ("not checked", "check was interrupted by user")
NOT_COUNTED = PENDING + ("skipped",)


class Spec:
    """One entry of the module list: a dotted module (or package) and function globs.

    Parameters
    ----------
    text : str
        ``"pkg.mod"`` or ``"pkg.mod:func*,Class.meth"``.
    """

    def __init__(self, text: str):
        self.text = text
        module, _, funcs = text.partition(":")
        self.module = module.strip()
        self.functions = [f.strip() for f in funcs.split(",") if f.strip()]

    def files(self, src: Path) -> list[Path]:
        """The source files of the module (all of a package's), relative to ``src``'s parent."""
        base = src.joinpath(*self.module.split("."))
        if base.with_suffix(".py").is_file():
            return [base.with_suffix(".py").relative_to(src.parent)]
        if (base / "__init__.py").is_file():
            return sorted(p.relative_to(src.parent) for p in base.rglob("*.py"))
        return []

    def owns(self, key: str) -> bool:
        """Whether mutant ``key`` (``pkg.mod.x_func__mutmut_3``) belongs to this entry."""
        prefix = self.module + "."
        if not key.startswith(prefix):
            return False
        rest = key[len(prefix):]
        if not self.functions:
            return True
        if "." in rest.partition("__mutmut_")[0]:  # a submodule's function: no filter fits
            return False
        return any(fnmatch.fnmatchcase(readable(rest), f) for f in self.functions)

    def run_globs(self) -> list[str]:
        """Mutant-name globs for ``mutmut run`` (it reruns every mutant they match)."""
        if not self.functions:
            return [f"{self.module}.*"]
        return [f"{self.module}.{mangle(f)}__mutmut_*" for f in self.functions]


def mangle(function: str) -> str:
    """mutmut's name of a function (``x_f``) or method (``xǁClsǁm``) for a readable glob."""
    cls, dot, meth = function.partition(".")
    return f"x\u01c1{cls}\u01c1{meth}" if dot else f"x_{function}"


def readable(rest: str) -> str:
    """``xǁClsǁm__mutmut_3`` -> ``Cls.m``; ``x_f__mutmut_3`` -> ``f``."""
    name = rest.partition("__mutmut_")[0]
    if name.startswith("x\u01c1"):
        return ".".join(p for p in name[2:].split("\u01c1") if p)
    return name[2:] if name.startswith("x_") else name


def toml_value(value) -> str:
    """A TOML literal for the simple values a ``[tool.mutmut]`` section holds."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (int, float)):
        return repr(value)
    if isinstance(value, str):
        return json.dumps(value)  # a JSON string is a valid TOML basic string
    if isinstance(value, list):
        return "[" + ", ".join(toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {value!r} to TOML")


def sync_tree(src: Path, dst: Path) -> bool:
    """Mirror ``src`` into ``dst``, copying only changed files (mutmut compares mtimes).

    Returns whether anything changed.
    """
    changed = False
    wanted = set()
    for path in src.rglob("*"):
        rel = path.relative_to(src)
        if "__pycache__" in rel.parts or rel.suffix == ".pyc" or path.is_dir():
            continue
        wanted.add(rel)
        target = dst / rel
        if target.is_file() and target.read_bytes() == path.read_bytes():
            continue
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(path, target)
        changed = True
    if dst.is_dir():
        for path in list(dst.rglob("*")):
            rel = path.relative_to(dst)
            if path.is_file() and "__pycache__" not in rel.parts and rel not in wanted:
                path.unlink()
                changed = True
    return changed


def prepare(work: Path, specs: list[Spec], tests: list[str]) -> bool:
    """Copy the project into ``work`` with a narrowed ``[tool.mutmut]``.

    Returns whether the sources, the tests or the configuration changed since the last copy.
    """
    work.mkdir(parents=True, exist_ok=True)
    changed = sync_tree(ROOT / "src", work / "src")
    changed |= sync_tree(ROOT / "tests", work / "tests")
    text = (ROOT / "pyproject.toml").read_text(encoding="utf-8")
    cfg = dict(tomllib.loads(text).get("tool", {}).get("mutmut", {}))
    files = sorted({str(f) for s in specs for f in s.files(ROOT / "src")})
    cfg.update(
        only_mutate=files,
        mutants_dir="mutants",  # inside the work copy
        pytest_add_cli_args_test_selection=tests,
        # the copy is inside the repository: git's paths would not be the copy's
        use_git_change_detection=False,
    )
    # drop the original section (up to the next table header) and write the narrowed one
    text = re.sub(r"(?ms)^\[tool\.mutmut\]\n.*?(?=^\[|\Z)", "", text).rstrip() + "\n"
    text += "\n[tool.mutmut]\n" + "".join(f"{k} = {toml_value(v)}\n" for k, v in cfg.items())
    target = work / "pyproject.toml"
    if not target.is_file() or target.read_text(encoding="utf-8") != text:
        target.write_text(text, encoding="utf-8")
        changed = True
    return changed


def mutmut(work: Path, *args: str, check: bool = True) -> str:
    """Run a quick mutmut command in ``work`` and return its output."""
    proc = subprocess.run([sys.executable, "-m", "mutmut", *args], cwd=work, env=env_for(work),
                          capture_output=True, text=True)
    if check and proc.returncode != 0:
        raise SystemExit(f"mutmut {' '.join(args)} failed:\n{proc.stdout}\n{proc.stderr}")
    return proc.stdout


def env_for(work: Path) -> dict[str, str]:
    """The environment of mutmut: subprocesses the tests start import the mutated copy too."""
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(
        [str(work / "mutants" / "src"), *filter(None, [env.get("PYTHONPATH")])]
    )
    env.setdefault("MPLBACKEND", "Agg")
    return env


def results(work: Path) -> dict[str, str]:
    """Every mutant's verdict from ``mutmut results --all=True`` ({} before the first run)."""
    if not (work / "mutants").is_dir():
        return {}
    out = {}
    for line in mutmut(work, "results", "--all=True", check=False).splitlines():
        key, sep, status = line.strip().rpartition(": ")
        if sep and "__mutmut_" in key:
            out[key] = status
    return out


def run(work: Path, names: list[str], max_children: int, budget_s: float, log: Path) -> str:
    """``mutmut run`` until done or ``budget_s`` seconds; SIGINT then lets it save and stop."""
    # PYTHONPATH names mutants/src: it must exist when Python starts, else the import system
    # caches it as missing and the tests silently import the unmutated package
    (work / "mutants" / "src").mkdir(parents=True, exist_ok=True)
    cmd = [sys.executable, "-m", "mutmut", "run", "--max-children", str(max_children), *names]
    start = time.monotonic()
    with open(log, "w", encoding="utf-8") as out:
        proc = subprocess.Popen(cmd, cwd=work, env=env_for(work), stdout=out,
                                stderr=subprocess.STDOUT, start_new_session=True)
        try:
            proc.wait(timeout=budget_s)
            return f"finished (exit {proc.returncode}) in {time.monotonic() - start:.0f} s"
        except subprocess.TimeoutExpired:
            # the main process only: it catches KeyboardInterrupt, stops its workers and
            # keeps the verdicts so far; killed workers would be recorded as verdicts
            proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=120)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
        return f"budget of {budget_s:.0f} s used up: stopped (unchecked mutants run next time)"


def tally(specs: list[Spec], verdicts: dict[str, str]) -> list[tuple[Spec, Counter, list[str]]]:
    """Per entry: the count of each verdict and the keys of the missed mutants."""
    rows = []
    for spec in specs:
        mine = {k: v for k, v in verdicts.items() if spec.owns(k)}
        missed = sorted(k for k, v in mine.items() if v not in DETECTED + NOT_COUNTED)
        rows.append((spec, Counter(mine.values()), missed))
    return rows


def score_line(c: Counter) -> str:
    checked = sum(n for v, n in c.items() if v not in NOT_COUNTED)
    detected = sum(c[v] for v in DETECTED)
    score = f"{100 * detected / checked:.1f}%" if checked else "n/a"
    parts = ", ".join(f"{v} {n}" for v, n in sorted(c.items()))
    return f"{score} ({detected}/{checked} detected; {parts})"


def git_commit() -> str:
    def git(*a):
        return subprocess.run(["git", *a], cwd=ROOT, capture_output=True, text=True).stdout.strip()

    head = git("rev-parse", "--short", "HEAD") or "unknown"
    dirty = git("status", "--porcelain", "--untracked-files=no", "--", "src", "tests")
    return head + (" (+ uncommitted changes in src/tests)" if dirty else "")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("-m", "--module", action="append", dest="modules", metavar="MOD[:FUNCS]",
                   help="a module to mutate (repeatable); default: every entry of MODULES")
    p.add_argument("--tests", nargs="+", metavar="PATH",
                   help="pytest paths to select instead of the modules' test files")
    p.add_argument("--all-tests", action="store_true", help="select the whole tests/ directory")
    p.add_argument("--budget", type=float, default=60.0, help="wall-time budget, minutes")
    p.add_argument("--max-children", type=int, default=1, help="parallel mutant workers")
    p.add_argument("--workdir", type=Path, default=ROOT / "build" / "mutation")
    p.add_argument("--fresh", action="store_true", help="forget earlier verdicts")
    p.add_argument("--report-only", action="store_true", help="do not run; report the last run")
    p.add_argument("--list", action="store_true", help="show the module list and exit")
    args = p.parse_args(argv)

    specs = [Spec(t) for t in (args.modules or MODULES)]
    missing = [s for s in specs if not s.files(ROOT / "src")]
    for s in missing:
        print(f"skipped {s.module}: no such module under src/ (edit MODULES in {__file__})")
    specs = [s for s in specs if s not in missing]
    if args.list:
        for s in specs:
            print(f"{s.text}\n    files: {[str(f) for f in s.files(ROOT / 'src')]}\n"
                  f"    tests: {tests_for(s, args)}")
        return 0
    if not specs:
        return 1

    work = args.workdir.resolve()
    if args.fresh and work.exists():
        shutil.rmtree(work)
    command = " ".join(["python scripts/mutation.py", *(argv if argv is not None else
                                                       sys.argv[1:])])
    deadline = time.monotonic() + 60 * args.budget
    lines = [
        "# Mutation run",
        "",
        f"- command: `{command}`",
        f"- date: {dt.datetime.now().astimezone():%Y-%m-%d %H:%M %Z}; commit {git_commit()}",
        f"- mutmut {version('mutmut')}, {args.max_children} worker(s), budget {args.budget:g} min",
        "",
        "| module | tests | run | score |",
        "| --- | --- | --- | --- |",
    ]
    details = []
    for spec in specs:
        # one copy per entry: mutmut runs, for each mutant, every selected test that calls
        # the mutated function, so a shared selection would run (say) whole missions for
        # every belief mutant
        sub = work / re.sub(r"[^A-Za-z0-9_.-]+", "_", spec.text)[:80]
        tests = tests_for(spec, args)
        if tests is None:
            lines.append(f"| `{spec.text}` | none found: give --tests or edit MODULES | | |")
            continue
        status = "not run (--report-only)"
        left = deadline - time.monotonic()
        if not args.report_only and left < 30:
            status = "not run: budget used up"
        elif not args.report_only:
            status = check(spec, sub, tests, args.max_children, left)
        verdicts = results(sub)
        ((_, counts, missed),) = tally([spec], verdicts)
        lines.append(f"| `{spec.text}` | {' '.join(tests)} | {status} | {score_line(counts)} |")
        pending = sum(counts[v] for v in PENDING)
        if pending:
            details.append(f"`{spec.text}`: {pending} mutants still unchecked.\n")
        for key in missed:
            diff = mutmut(sub, "show", key, check=False).strip()
            details += [f"## {key} ({verdicts[key]})", "", "```diff", diff, "```", ""]
    report = "\n".join([*lines, "", *details])
    work.mkdir(parents=True, exist_ok=True)
    (work / "report.md").write_text(report, encoding="utf-8")
    print(report)
    print(f"(written to {work / 'report.md'})")
    return 0


def tests_for(spec: Spec, args: argparse.Namespace) -> list[str] | None:
    """The pytest paths selected for ``spec``: the options, MODULES, or namesake test files."""
    if args.all_tests:
        return ["tests/"]
    if args.tests:
        return list(args.tests)
    mapped = MODULES.get(spec.text) or MODULES.get(spec.module) or ()
    found = [t for t in mapped if (ROOT / t).is_file()]
    if not found:  # an unlisted or moved module: its namesake test files
        stem = "test_" + "_".join(spec.module.split(".")[1:]) + "*.py"
        found = [str(t.relative_to(ROOT)) for t in sorted((ROOT / "tests").glob(stem))]
    return found or None


def check(spec: Spec, sub: Path, tests: list[str], max_children: int, budget_s: float) -> str:
    """Bring ``sub`` up to date and run the mutants of ``spec`` that have no verdict yet."""
    changed = prepare(sub, [spec], tests)
    before = {} if changed else {k: v for k, v in results(sub).items() if spec.owns(k)}
    if before:
        # resume: exactly the mutants without a verdict (names make mutmut rerun them)
        names = sorted(k for k, v in before.items() if v in PENDING)
        if not names:
            return "nothing left to check (--fresh starts over)"
    else:
        # every mutant of only_mutate, or those of the function globs; after a change of
        # the sources or tests mutmut reuses the verdicts of unchanged functions itself
        names = spec.run_globs() if spec.functions else []
    print(f"{spec.text}: mutating {[str(f) for f in spec.files(ROOT / 'src')]} with {tests}; "
          f"log {sub / 'mutmut-run.log'}", flush=True)
    return run(sub, names, max_children, budget_s, sub / "mutmut-run.log")


if __name__ == "__main__":
    sys.exit(main())
