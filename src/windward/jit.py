"""The one jit decorator of windward's kernels, with an on-disk cache that cannot run stale code.

numba's cache (``cache=True``) keys a function's compiled code on its own source file, yet
that code also holds what it reached in other files: the kernels it calls are compiled into
it and the module constants it reads are frozen into it. An upgraded install (pip leaves the
``.nbi`` / ``.nbc`` files in ``__pycache__``) or an edited tree would run the old callee.
:func:`jit` stamps each kernel's cache with the sources of its module and of every windward
module that module imports, transitively (and this file: it holds the options), so a change
in any of them recompiles the kernel. numba chooses where the cache lives as before
(``NUMBA_CACHE_DIR``, ``__pycache__`` beside the source, or the user's cache directory when
the package directory is read-only).

Not seen: an ``@overload`` registered by a module that the kernel's module does not import
(windward has none).
"""

from __future__ import annotations

import ast
import contextlib
import functools
import gc
import hashlib
import os
import threading
import time
import warnings
from collections.abc import Callable, Iterator

import numba

try:
    import fcntl
except ImportError:  # not POSIX: numba's unlocked cache files, as with its own cache=True
    fcntl = None

__all__ = ["jit"]

# Every kernel: IEEE arithmetic (no fastmath: no reassociation or contraction into FMA, so the
# kernels equal their numpy references to the bit), the GIL released (threaded Dask workers).
_OPTIONS = {"fastmath": False, "nogil": True}

_ROOT = os.path.dirname(os.path.realpath(__file__))
_PACKAGE = __name__.partition(".")[0]
# beside the index and data files in each cache directory (one per directory, kept)
_LOCK_NAME = "windward-jit.lock"
# how long a load or save waits for another process's lock on the cache directory (a save
# holds it for milliseconds): past it, the holder is stopped (Ctrl-Z, a debugger), so the
# kernel compiles without the cache rather than wait for it for ever
LOCK_WAIT_S = 60.0
# the cache directories this thread holds locked: a load's unpickling may import a module whose
# import compiles, and saves, a kernel (rollout_kernel's _step) into the same directory
_HELD = threading.local()


def jit(**extra) -> Callable[[Callable], Callable]:
    """numba's ``njit`` with windward's options and a cache stamped with its dependencies.

    Parameters
    ----------
    **extra
        Further ``numba.njit`` options (``error_model="numpy"``, ``inline="always"``);
        ``cache`` is not one: the cache is always on, when numba allows it safely.

    Returns
    -------
    decorator
        Turns a function into a numba dispatcher, compiled on its first call.

    Examples
    --------
    >>> from windward.jit import jit
    >>> _jit = jit()
    >>> @_jit
    ... def twice(x):
    ...     return 2.0 * x
    >>> twice(1.5)
    3.0
    """
    if "cache" in extra:
        raise TypeError("jit() always caches (stamped with the dependencies); no cache option")
    options = {**_OPTIONS, **extra}

    def decorate(func: Callable) -> Callable:
        dispatcher = numba.njit(**options)(func)
        if not numba.config.DISABLE_JIT:
            _enable_cache(dispatcher)
        return dispatcher

    return decorate


def _enable_cache(dispatcher) -> None:
    """Give ``dispatcher`` the dependency-stamped cache (numba's ``enable_caching`` with our
    class), or leave it uncached with a one-time warning where that cannot be done safely."""
    if not os.path.isfile(dispatcher.py_func.__code__.co_filename):
        return  # no source file (a doctest, an interpreter session): nothing to cache against
    cache_class = _dependency_cache_class()
    if cache_class is None or not hasattr(dispatcher, "_cache"):
        _warn_uncached("numba.core.caching or its Dispatcher changed")
        return
    try:
        cache = cache_class(dispatcher.py_func)
    except OSError:  # an imported module's source is unreadable
        _warn_uncached("the kernels' sources cannot be read")
        return
    # Fail safe: a numba whose cache no longer keeps the locator's stamp would key the cache on
    # something else (its own file, perhaps); then no cache at all: slow, never stale.
    locator = getattr(getattr(cache, "_impl", None), "locator", None)
    kept = getattr(getattr(cache, "_cache_file", None), "_source_stamp", None)
    if not isinstance(locator, _DependencyStampedLocator) or kept != locator.get_source_stamp():
        _warn_uncached("numba's cache no longer keeps the locator's source stamp")
        return
    dispatcher._cache = cache


@functools.cache
def _warn_uncached(reason: str) -> None:
    warnings.warn(f"windward's kernels compile without an on-disk cache ({reason}); "
                  "numba's own cache could run stale code after an upgrade", RuntimeWarning,
                  stacklevel=4)


@functools.cache
def _warn_locked(directory: str) -> None:
    warnings.warn(f"numba's cache in {directory} stayed locked by another process for "
                  f"{LOCK_WAIT_S:g} s (stopped?): its kernels compile without the cache",
                  RuntimeWarning, stacklevel=2)


@functools.cache
def _dependency_cache_class():
    """numba's ``FunctionCache`` whose locator's stamp covers the dependencies, or None.

    numba's caching classes are private (``numba.core.caching``; between 0.60 and 0.68 the
    locators lost their leading underscore and the stamp went from the file's mtime and size
    to its SHA-256). Rely only on what both have: ``FunctionCache._impl_class``,
    ``CompileResultCacheImpl.__init__(py_func)`` choosing ``self._locator`` (from numba's own
    list, or ``NUMBA_CACHE_LOCATOR_CLASSES`` in 0.68) and its ``locator`` property; wrap the
    locator it chose rather than replace it.
    """
    try:
        from numba.core.caching import CompileResultCacheImpl, FunctionCache
    except ImportError:
        return None
    if not isinstance(getattr(CompileResultCacheImpl, "locator", None), property):
        return None

    class DependencyCacheImpl(CompileResultCacheImpl):
        def __init__(self, py_func):
            super().__init__(py_func)
            self._locator = _DependencyStampedLocator(self._locator)

    class DependencyFunctionCache(FunctionCache):
        _impl_class = DependencyCacheImpl

        def __init__(self, py_func):
            super().__init__(py_func)
            self._cache_file = _LockedCacheFile(self._cache_file, self.cache_path)

    return DependencyFunctionCache


class _LockedCacheFile:
    """numba's index-and-data cache file with each save and load under a lock on the cache
    directory (exclusive to save, shared to load), so that processes compiling kernels at once
    (pytest-xdist's workers, Dask's) cannot mix their entries.

    numba's save reads the index, takes the first data file name it does not list, writes the
    index, then the data: two processes saving two signatures of one kernel at once could both
    take ``.1.nbc``, the index then naming one signature's code for the other; and a load between
    a save's index and its data could read a previous source's data file under the new index.
    """

    def __init__(self, cache_file, directory: str):
        self._file = cache_file
        self._directory = directory

    def save(self, key, data):
        with _directory_lock(self._directory, exclusive=True) as locked:
            if locked:
                self._file.save(key, data)

    def load(self, key):
        with _directory_lock(self._directory, exclusive=False) as locked:
            return self._file.load(key) if locked else None  # None: compile it

    def __getattr__(self, name: str):
        # everything else (flush, _source_stamp, _index_path)
        return getattr(self._file, name)


@contextlib.contextmanager
def _directory_lock(directory: str, *, exclusive: bool) -> Iterator[None]:
    """An advisory ``flock`` on the cache directory's lock file, released on leaving (or by the
    kernel when the process dies); yields whether the cache may be used. No second lock where
    this thread holds one (its own shared lock would block its exclusive one forever), and none
    where none can be had: no cache directory yet (nothing to load; a save creates it first), a
    read-only one, or no ``fcntl``. False (and one warning) when another process held it for
    :data:`LOCK_WAIT_S`: the caller then neither loads nor saves."""
    held = _HELD.__dict__.setdefault("directories", set())
    if directory in held:
        yield True
        return
    try:
        fd = os.open(os.path.join(directory, _LOCK_NAME), os.O_RDWR | os.O_CREAT, 0o666)
    except OSError:
        fd = None
    try:
        if fd is not None and fcntl is not None and not _flock(fd, exclusive, LOCK_WAIT_S):
            _warn_locked(directory)
            yield False
            return
        held.add(directory)
        yield True
    finally:
        held.discard(directory)
        if fd is not None:
            os.close(fd)


def _flock(fd: int, exclusive: bool, wait_s: float) -> bool:
    """Take the ``flock`` on ``fd`` within ``wait_s`` (polled: ``flock`` has no timeout)."""
    op = (fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH) | fcntl.LOCK_NB
    deadline, pause = time.monotonic() + wait_s, 0.001
    while True:
        try:
            fcntl.flock(fd, op)
            return True
        except BlockingIOError:
            if time.monotonic() >= deadline:
                return False
            time.sleep(pause)
            pause = min(2 * pause, 0.05)


class _DependencyStampedLocator:
    """numba's chosen cache locator (where the cache lives, how entries are named) with its
    source stamp extended by :func:`dependency_digest` of the function's file."""

    def __init__(self, locator):
        self._locator = locator

    @functools.cached_property
    def _stamp(self):
        return self._locator.get_source_stamp(), dependency_digest(self._locator._py_file)

    def get_source_stamp(self):
        return self._stamp

    def __getattr__(self, name: str):
        # everything else (get_cache_path, ensure_cache_path, get_disambiguator, _py_file)
        return getattr(self._locator, name)


def dependency_digest(path: str | os.PathLike) -> str:
    """SHA-256 over the source of ``path`` and of every windward module it imports, transitively.

    Parameters
    ----------
    path
        A Python source file (a kernel's module).

    Returns
    -------
    str
        Hex digest; it changes when any of those files' bytes change (and only then).
    """
    digests = {}
    todo = [os.path.realpath(path)]
    while todo:
        file = todo.pop()
        if file in digests:
            continue
        stat = os.stat(file)
        digests[file], dependencies = _source_facts(file, stat.st_mtime_ns, stat.st_size)
        todo.extend(dependencies)
    total = hashlib.sha256()
    for file in sorted(digests):
        total.update(_display_name(file).encode() + b"\0" + digests[file])
    return total.hexdigest()


@functools.cache
def _source_facts(file: str, mtime_ns: int, size: int) -> tuple[bytes, tuple[str, ...]]:
    """A source file's SHA-256 and the windward source files of the modules it imports.
    Memoized on the file's stat (as numba's own stamp is): a file edited while the process
    runs is read again."""
    with open(file, "rb") as source_file:
        source = source_file.read()
    modules = set(_imported_modules(source, file))
    files = {dep for name in modules if (dep := _module_file(name)) is not None}
    return hashlib.sha256(source).digest(), tuple(sorted(files))


def _imported_modules(source: bytes, file: str) -> Iterator[str]:
    """Every module an ``import`` anywhere in the file may load (a ``from m import x``: ``m``
    and ``m.x``, which may be a submodule); relative imports resolved against ``file``. None
    from a file that does not parse (being edited): importing it would fail, so no kernel
    holds its code, and its own bytes are in the stamp."""
    try:
        tree = _parse(source, file)
    except (SyntaxError, ValueError):  # ValueError: a null byte
        return
    for node in _statements(tree.body):
        if isinstance(node, ast.Import):
            yield from (alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            module = _absolute(node.module, node.level, file)
            if module is not None:
                yield module
                yield from (f"{module}.{alias.name}" for alias in node.names)


def _parse(source: bytes, file: str) -> ast.Module:
    """``ast.parse`` with the cyclic garbage collector paused: the tree's many new objects would
    trigger collections that walk all of numba's objects (half the time), and an AST holds no
    cycles (it is freed by reference counting)."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        return ast.parse(source, filename=file)
    finally:
        if enabled:
            gc.enable()


def _statements(body: list[ast.stmt]) -> Iterator[ast.stmt]:
    """The statements of ``body`` and of the blocks nested in them (an import is a statement:
    the expressions, most of a module's nodes, need no visit)."""
    for node in body:
        yield node
        for block in ("body", "orelse", "finalbody", "handlers", "cases"):
            nested = getattr(node, block, None)
            if isinstance(nested, list):
                yield from _statements(nested)


def _absolute(module: str | None, level: int, file: str) -> str | None:
    """The absolute name of ``from <level dots><module> import`` in ``file`` (None: a relative
    import in a file outside the package)."""
    if level == 0:
        return module
    if not file.startswith(_ROOT + os.sep):
        return None
    package = [_PACKAGE, *_package_parts(file)]
    base = package[:len(package) - (level - 1)]
    return ".".join([*base, module] if module else base)


def _package_parts(file: str) -> list[str]:
    """The subpackages from the package root to ``file``'s directory."""
    relative = os.path.relpath(os.path.dirname(file), _ROOT)
    return [] if relative == os.curdir else relative.split(os.sep)


def _module_file(name: str) -> str | None:
    """The source file of windward module ``name`` (a package: its ``__init__.py``); None for
    other packages' modules and for names that are not modules."""
    parts = name.split(".")
    if parts[0] != _PACKAGE:
        return None
    base = os.path.join(_ROOT, *parts[1:])
    for candidate in (base + ".py", os.path.join(base, "__init__.py")):
        if os.path.isfile(candidate):
            return candidate
    return None


def _display_name(file: str) -> str:
    """``file`` relative to the package root (so a moved install keeps its digests)."""
    if file.startswith(_ROOT + os.sep):
        return "/".join(os.path.relpath(file, _ROOT).split(os.sep))
    return os.path.basename(file)
