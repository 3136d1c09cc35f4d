"""windward.jit's on-disk cache, in real processes: after an edit of a file that a kernel's
code reached (a callee's module, a constant two imports away) a fresh process runs the edited
code, where numba's own ``cache=True`` (the control) runs the cached old code; with nothing
edited, or only a file the kernel does not import, it loads from the cache; and it works
from a read-only package directory (numba's user-wide cache directory).

The package is a copy of ``windward/jit.py`` beside a few tiny kernels (the mechanism is the
same as the real kernels', compiling them would take minutes)."""

from __future__ import annotations

import json
import os
import shutil
import stat
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

import pytest

import windward.jit

CONSTANTS = "OFFSET = {offset!r}\n"

# a relative import here, absolute ones elsewhere: the digest follows both
CALLEE = '''
from windward.jit import jit

from .constants import OFFSET

SCALE = {scale!r}


@jit()
def value(x):
    return SCALE * x + OFFSET
'''

CALLER = '''
from windward.callee import value
from windward.jit import jit


@jit()
def run(x):
    return 10.0 * value(x)
'''

# the control: numba's own cache, keyed on this file only
PLAIN_CALLER = '''
import numba

from windward.callee import value


@numba.njit(cache=True)
def run(x):
    return 10.0 * value(x)
'''

UNRELATED = '''
from windward.jit import jit

FACTOR = {factor!r}


@jit()
def other(x):
    return FACTOR * x
'''

PROBE = '''
import json
import os
import tempfile

import windward
from windward import callee, caller, plain_caller, unrelated


def writable(directory):
    try:
        tempfile.TemporaryFile(dir=directory).close()
    except OSError:
        return False
    return True


out = {"package": windward.__file__, "writable": writable(os.path.dirname(windward.__file__))}
for name, kernel in [("caller", caller.run), ("plain", plain_caller.run),
                     ("callee", callee.value), ("unrelated", unrelated.other)]:
    out[name] = {"result": kernel(1.0), "hits": sum(kernel.stats.cache_hits.values()),
                 "misses": sum(kernel.stats.cache_misses.values())}
print(json.dumps(out))
'''


def _write(package: Path, *, scale=1.0, offset=1.0, factor=1.0) -> None:
    files = {
        "__init__.py": "",
        "jit.py": Path(windward.jit.__file__).read_text(encoding="utf-8"),
        "constants.py": CONSTANTS.format(offset=offset),
        "callee.py": CALLEE.format(scale=scale),
        "caller.py": CALLER,
        "plain_caller.py": PLAIN_CALLER,
        "unrelated.py": UNRELATED.format(factor=factor),
    }
    package.mkdir(exist_ok=True)
    for name, text in files.items():
        path = package / name
        if not path.exists() or path.read_text(encoding="utf-8") != text:
            path.write_text(text, encoding="utf-8")


def _probe(root: Path, prefix: Sequence[str] = ()) -> dict:
    """One fresh process importing the copy (not the installed windward) and calling each
    kernel once: its result and its cache hits and misses."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("NUMBA_CACHE_DIR", "NUMBA_DISABLE_JIT", "NUMBA_CACHE_LOCATOR_CLASSES")}
    env["PYTHONPATH"] = str(root)
    env["XDG_CACHE_HOME"] = str(root / "user-cache")  # numba's user-wide cache directory
    done = subprocess.run([*prefix, sys.executable, "-c", PROBE], cwd=root, env=env,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout.strip().splitlines()[-1])
    assert Path(out["package"]).parent == root / "windward"
    return out


def _expected(scale, offset):
    return 10.0 * (scale * 1.0 + offset)


def _loaded(out, *names):
    return all(out[n]["hits"] > 0 and out[n]["misses"] == 0 for n in names)


def _compiled(out, *names):
    return all(out[n]["misses"] > 0 for n in names)


def test_an_edit_reaches_a_fresh_process_and_nothing_else_recompiles(tmp_path):
    package = tmp_path / "windward"
    _write(package)
    cold = _probe(tmp_path)
    assert cold["caller"]["result"] == cold["plain"]["result"] == _expected(1.0, 1.0)
    assert _compiled(cold, "caller", "plain", "callee", "unrelated")

    warm = _probe(tmp_path)  # nothing edited: everything from the cache
    assert warm["caller"]["result"] == _expected(1.0, 1.0)
    assert _loaded(warm, "caller", "plain", "callee", "unrelated")

    _write(package, factor=2.0)  # a file none of the others imports
    other = _probe(tmp_path)
    assert other["unrelated"]["result"] == 2.0 and _compiled(other, "unrelated")
    assert _loaded(other, "caller", "plain", "callee")

    _write(package, factor=2.0, scale=3.0)  # the callee's own constant
    edited = _probe(tmp_path)
    assert edited["callee"]["result"] == 4.0
    assert edited["caller"]["result"] == _expected(3.0, 1.0)
    assert _compiled(edited, "caller")
    # the control: numba's stamp (the caller's file only) runs the old callee
    assert edited["plain"]["result"] == _expected(1.0, 1.0)

    _write(package, factor=2.0, scale=3.0, offset=5.0)  # two imports away, no kernel there
    deep = _probe(tmp_path)
    assert deep["callee"]["result"] == 8.0
    assert deep["caller"]["result"] == _expected(3.0, 5.0)
    assert _loaded(deep, "unrelated")


def _read_only_prefix(package: Path) -> list[str]:
    """A command prefix under which ``package`` is read-only: the tree's write bits cleared, or,
    for root (who writes anyway), a private mount namespace with the directory bound read-only."""
    if os.geteuid() != 0:
        for path in [package, *package.rglob("*")]:
            path.chmod(path.stat().st_mode & ~(stat.S_IWUSR | stat.S_IWGRP | stat.S_IWOTH))
        return []
    if shutil.which("unshare") is None:
        pytest.skip("root without unshare: cannot make a read-only directory")
    prefix = ["unshare", "-m", "sh", "-c",
              'mount --bind "$1" "$1" && mount -o remount,bind,ro "$1" && shift && exec "$@"',
              "sh", str(package)]
    if subprocess.run([*prefix, "true"], capture_output=True).returncode != 0:
        pytest.skip("root without mount namespaces: cannot make a read-only directory")
    return prefix


def _make_writable(package: Path) -> None:
    for path in [package, *package.rglob("*")]:
        path.chmod(path.stat().st_mode | stat.S_IWUSR)


def test_a_read_only_package_caches_in_the_user_directory(tmp_path):
    package = tmp_path / "windward"
    _write(package)
    try:
        prefix = _read_only_prefix(package)
        cold = _probe(tmp_path, prefix)
        assert not cold["writable"]
        assert cold["caller"]["result"] == _expected(1.0, 1.0)
        warm = _probe(tmp_path, prefix)
        assert _loaded(warm, "caller", "callee")
        assert not list(package.rglob("*.nbi"))
        assert list((tmp_path / "user-cache").rglob("caller.run-*.nbi"))

        _make_writable(package)
        _write(package, scale=3.0)
        prefix = _read_only_prefix(package)
        edited = _probe(tmp_path, prefix)
        assert edited["caller"]["result"] == _expected(3.0, 1.0)
    finally:
        _make_writable(package)


def test_the_cache_option_is_not_the_callers():
    with pytest.raises(TypeError, match="always caches"):
        windward.jit.jit(cache=False)


@pytest.fixture
def numba_without_cache_classes(monkeypatch):
    """numba as a release might be that lacks the private caching class jit() builds on."""
    import numba.core.caching

    monkeypatch.delattr(numba.core.caching, "CompileResultCacheImpl")
    windward.jit._dependency_cache_class.cache_clear()
    windward.jit._warn_uncached.cache_clear()
    yield
    monkeypatch.undo()
    windward.jit._dependency_cache_class.cache_clear()
    windward.jit._warn_uncached.cache_clear()


def test_without_numba_s_interface_no_cache_and_one_warning(numba_without_cache_classes):
    from numba.core.caching import NullCache

    with pytest.warns(RuntimeWarning, match="without an on-disk cache") as caught:
        kernels = [windward.jit.jit()(lambda x: x + 1.0) for _ in range(3)]
    assert len(caught) == 1
    assert all(isinstance(kernel._cache, NullCache) for kernel in kernels)
    assert kernels[0](1.0) == 2.0


def _kernel_module(tmp_path: Path):
    """A module with one plain function, imported from a file in ``tmp_path`` (its cache there)."""
    import importlib.util

    path = tmp_path / "race_kernel.py"
    path.write_text("def plus_one(x):\n    return x + 1\n", encoding="utf-8")
    spec = importlib.util.spec_from_file_location("race_kernel", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_two_processes_saving_two_signatures_at_once_keep_each_its_own_code(tmp_path, monkeypatch):
    """Two pytest-xdist workers (or Dask processes) compiling one kernel for two signatures on a
    cold cache: numba's save reads the index, picks the first free data file, writes the index,
    then the data. Interleaved (A reads, B reads and writes its index, A writes its index and
    data, B its data), A's signature would name B's machine code. Played here by two threads on
    two dispatchers of one function (two caches of one index, as two processes have); a fresh
    cache must then load, for each signature, the code compiled for it."""
    import threading

    import numba.core.caching
    from numba import types

    module = _kernel_module(tmp_path)
    a, b, fresh = (windward.jit.jit()(module.plus_one) for _ in range(3))
    assert all(isinstance(k._cache._impl.locator, windward.jit._DependencyStampedLocator)
               for k in (a, b, fresh))
    sig_a, sig_b = (types.float64,), (types.int64,)
    for kernel, sig in ((a, sig_a), (b, sig_b)):
        kernel._cache.disable()  # compiled here, saved below in the interleaving
        kernel.compile(sig)
        kernel._cache.enable()

    b_wrote_its_index, a_done = threading.Event(), threading.Event()
    file_class = numba.core.caching.IndexDataCacheFile
    load_index, save_data = file_class._load_index, file_class._save_data

    def run_b():
        b._cache.save_overload(sig_b, b.overloads[sig_b])

    def a_loads_then_b_saves(self):
        overloads = load_index(self)
        if threading.current_thread() is threading.main_thread() and not a_done.is_set():
            threading.Thread(target=run_b).start()
            b_wrote_its_index.wait(timeout=1.0)  # B, if nothing holds it back
        return overloads

    def b_saves_data_after_a(self, name, data):
        if threading.current_thread() is not threading.main_thread():
            b_wrote_its_index.set()
            a_done.wait(timeout=30.0)
        save_data(self, name, data)

    monkeypatch.setattr(file_class, "_load_index", a_loads_then_b_saves)
    monkeypatch.setattr(file_class, "_save_data", b_saves_data_after_a)
    a._cache.save_overload(sig_a, a.overloads[sig_a])
    a_done.set()
    for thread in threading.enumerate():
        if thread is not threading.current_thread() and thread.name.startswith("Thread-"):
            thread.join(timeout=30.0)
    monkeypatch.undo()

    for sig in (sig_a, sig_b):
        loaded = fresh._cache.load_overload(sig, fresh.targetctx)
        assert loaded is not None and loaded.signature.args == sig


def test_every_kernel_module_imports_and_runs_as_python_with_numba_s_jit_off():
    """``NUMBA_DISABLE_JIT=1`` (kernels stepped through as Python, in a debugger or coverage):
    jit() hands the function back, and every module with kernels must import with it; the
    rollout's step, compiled at import, is then its Python function."""
    modules = ["windward.belief", "windward.planning.detmath",
               "windward.planning.global_planner", "windward.planning.kernels",
               "windward.planning.rollout_kernel", "windward.planning.trajectory",
               "windward.planning.tree_kernels", "windward.routing.heap",
               "windward.routing.incremental", "windward.routing.lap", "windward.sim.kernels"]
    code = ("import importlib, sys\n"
            f"for name in {modules!r}:\n"
            "    importlib.import_module(name)\n"
            "from windward.planning import rollout_kernel\n"
            "print(rollout_kernel._step is rollout_kernel._step_impl)\n")
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1"}
    done = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True,
                          text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["True"]


def test_a_save_nested_in_a_load_of_the_same_cache_directory_does_not_wait_on_itself(
        tmp_path, monkeypatch):
    """A load's unpickling may import a module whose import compiles and saves a kernel into
    the same cache directory: the save, in the thread that holds the load's shared lock, must
    not wait for that lock (it would wait forever)."""
    import threading

    import numba.core.caching
    from numba import types

    module = _kernel_module(tmp_path)
    a, b, fresh = (windward.jit.jit()(module.plus_one) for _ in range(3))
    sig_a, sig_b = (types.float64,), (types.int64,)
    a.compile(sig_a)  # compiled and saved
    b._cache.disable()
    b.compile(sig_b)
    b._cache.enable()

    file_class = numba.core.caching.IndexDataCacheFile
    load_data = file_class._load_data

    def load_data_saving_another(self, name):
        b._cache.save_overload(sig_b, b.overloads[sig_b])
        return load_data(self, name)

    monkeypatch.setattr(file_class, "_load_data", load_data_saving_another)
    loaded = []
    thread = threading.Thread(target=lambda: loaded.append(
        fresh._cache.load_overload(sig_a, fresh.targetctx)), daemon=True)
    thread.start()
    thread.join(timeout=60.0)
    assert not thread.is_alive(), "the nested save waited on its own thread's lock"
    monkeypatch.undo()
    assert loaded[0].signature.args == sig_a
    assert fresh._cache.load_overload(sig_b, fresh.targetctx).signature.args == sig_b


def test_a_cache_directory_locked_by_a_stopped_process_is_skipped_not_waited_for(
        tmp_path, monkeypatch):
    """Another process holding the directory's lock past ``LOCK_WAIT_S`` (stopped by Ctrl-Z or
    a debugger in a save): a load is a miss (the kernel compiles) and a save writes nothing,
    each after the wait and one warning, instead of waiting for ever; once it lets go the
    cache loads again. The holder is a real process taking a real ``flock``."""
    import fcntl
    import threading

    from numba import types

    module = _kernel_module(tmp_path)
    a, fresh, late = (windward.jit.jit()(module.plus_one) for _ in range(3))
    sig = (types.float64,)
    a.compile(sig)  # compiled and saved
    directory = Path(a._cache._cache_path)
    lock = directory / windward.jit._LOCK_NAME
    holder = subprocess.Popen(
        [sys.executable, "-c", "import fcntl, os, sys\n"
         f"fd = os.open({str(lock)!r}, os.O_RDWR | os.O_CREAT)\n"
         "fcntl.flock(fd, fcntl.LOCK_EX)\nprint('locked', flush=True)\nsys.stdin.read()\n"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        monkeypatch.setattr(windward.jit, "LOCK_WAIT_S", 0.3)
        windward.jit._warn_locked.cache_clear()
        index = {p.name: p.read_bytes() for p in directory.iterdir()}
        loaded = []
        with pytest.warns(RuntimeWarning, match="stayed locked by another process"):
            waiter = threading.Thread(target=lambda: loaded.append(
                fresh._cache.load_overload(sig, fresh.targetctx)), daemon=True)
            waiter.start()
            waiter.join(timeout=30.0)
        assert not waiter.is_alive(), "the load waited for the stopped process's lock"
        assert loaded == [None]
        late.compile((types.int64,))  # its save finds the lock held: nothing written
        assert {p.name: p.read_bytes() for p in directory.iterdir()} == index
    finally:
        holder.stdin.close()
        holder.wait(timeout=30)
        holder.stdout.close()
    fd = os.open(lock, os.O_RDWR)
    fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # let go: free again
    os.close(fd)
    assert fresh._cache.load_overload(sig, fresh.targetctx).signature.args == sig


def test_a_dependency_that_does_not_parse_is_stamped_by_its_bytes(tmp_path):
    """A kernel's module importing, lazily, a windward module with a syntax error (a file being
    edited): the kernel still compiles and caches (that module's code cannot be in it), and
    the broken file's bytes are still in its stamp, so editing it recompiles the kernel."""
    package = tmp_path / "windward"
    _write(package)
    lazy = UNRELATED.format(factor=1.0) + "\n\ndef later():\n    from windward import broken\n"
    (package / "unrelated.py").write_text(lazy, encoding="utf-8")
    (package / "broken.py").write_text("def half(:\n", encoding="utf-8")
    cold = _probe(tmp_path)
    assert cold["unrelated"]["result"] == 1.0 and _compiled(cold, "unrelated")
    assert _loaded(_probe(tmp_path), "unrelated")
    (package / "broken.py").write_text("def half(:\n    pass\n", encoding="utf-8")
    assert _compiled(_probe(tmp_path), "unrelated")
