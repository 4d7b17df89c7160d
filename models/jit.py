"""Compiled kernels: numba's ``njit`` with its on-disk cache in a per-user directory.

Every compiled function of the toolbox is decorated with :func:`njit` from this module (a
thin wrapper of :func:`numba.njit` that turns caching on). The compiled machine code is
cached on disk so that only the first run after an install (or after a change of the
source) compiles, and that cache lives **outside the installed package**:

* ``EMS_CACHE_DIR`` (environment variable), if set;
* else the per-user cache directory: ``$XDG_CACHE_HOME/hev-ems`` or ``~/.cache/hev-ems``
  (Linux and other Unix), ``~/Library/Caches/hev-ems`` (macOS),
  ``%LOCALAPPDATA%\\hev-ems\\Cache`` (Windows);
* where that directory cannot be written, a folder ``hev-ems-<user>`` in the temporary
  directory (with a warning).

Why not numba's default: numba writes its cache next to the source, into
``site-packages/{models,ems}/**/__pycache__``. A later ``pip install -e .`` into the same
environment removes only the files pip recorded; the leftover folders then become empty
namespace packages that shadow the real code. ``NUMBA_CACHE_DIR`` is not used either: it
would move the cache of every other numba user in the process too.

Invalidation: numba checks only the source file that defines a cached function, but a
kernel inlines functions from other modules of the toolbox. Here the source stamp of every
kernel is the hash of every source that compiled code can depend on: all of
``models/physics/`` (the physics and its constants: limits, tolerances, point layout) and
every module of ``cycles``, ``models`` and ``ems`` that imports numba or this module (where
kernels are defined). A kernel module takes its constants from its own file or from
``models/physics/``; editing any other file (a report, a study, the command line) does not
recompile anything. The cache is keyed by the sources' place inside the toolbox
(``models/physics``), not by where they are installed: the same sources installed twice
(``pip install .``, then ``pip install -e .``, as the README's two commands do) share one set
of compiled kernels. Every read and write of an entry holds the cache's lock
(:func:`cache_lock`), so that processes compiling at once (a warm-up on several cores, a
study's workers, two checkouts of different sources) never see half an entry. Two checkouts
of different sources take turns in one cache (each one's stamp invalidates the other's
entries): give each its own ``EMS_CACHE_DIR`` to keep both warm.

User components: a kernel compiled for a record type defined outside the toolbox (a user's
machine model, :func:`models.physics.machine.register_machine`) is not written to the
cache (the cache index would then name a class that another process may not be able to
import); it compiles in each process. A cache entry that cannot be read is a cache miss.
``python -m models.jit`` prints the cache directory; deleting it is always safe.

Threads. The parallel kernels (dynamic programming's stage) run on numba's OpenMP threads,
the grid evaluations on a pool of Python threads (:func:`run_threaded`), both on every core
by default. ``EMS_NUM_THREADS`` (environment variable, a whole number from 1 to the cores
numba sees) sets both, in the process that imports the toolbox; :func:`set_threads` sets the
kernels' count of the calling thread. Under load (another busy process on one of the cores)
OpenMP's spinning threads fight that process for the core: this module sets
``OMP_WAIT_POLICY=PASSIVE`` unless the environment already sets it (waiting threads sleep),
which keeps dynamic programming within 2x of its quiet time with one core busy (spinning
threads give nearly 3x; ``benchmarks/under_load.py``), at a cost when the machine is quiet:
each stage wakes the sleeping threads (tens of microseconds; set ``OMP_WAIT_POLICY=ACTIVE``
on a machine of one's own). Stages too small to pay for that run on the calling thread alone
(:data:`ems.dp.kernels.PARALLEL_STAGE_CELLS`). The grid evaluations are cut into more
pieces than threads, so that a thread slowed by the other process does fewer of them.
"""
from __future__ import annotations

import contextlib
import functools
import getpass
import hashlib
import os
import re
import sys
import tempfile
import warnings
from pathlib import Path

try:
    import fcntl
except ImportError:  # Windows
    fcntl = None

import numba
from numba.core import caching, types

ENV_VAR = "EMS_CACHE_DIR"
THREADS_VAR = "EMS_NUM_THREADS"
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")  # before numba starts its OpenMP threads (module docstring)
_PACKAGES = ("cycles", "models", "ems")
_ROOT = Path(__file__).resolve().parent.parent  # the folder that holds the packages


def _default_cache_dir() -> Path:
    if sys.platform == "win32":
        base = os.environ.get("LOCALAPPDATA") or str(Path.home() / "AppData" / "Local")
        return Path(base) / "hev-ems" / "Cache"
    if sys.platform == "darwin":
        return Path.home() / "Library" / "Caches" / "hev-ems"
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "hev-ems"


@functools.cache
def cache_dir() -> Path:
    """The directory of the compiled-kernel cache (module docstring), created if needed."""
    given = os.environ.get(ENV_VAR)
    path = Path(given).expanduser() if given else _default_cache_dir()
    try:
        path.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=path).close()
        return path
    except OSError as exc:
        fallback = Path(tempfile.gettempdir()) / f"hev-ems-{getpass.getuser()}"
        warnings.warn(f"compiled-kernel cache directory {path} is not writable ({exc}); using {fallback} "
                      f"(set {ENV_VAR} to choose another)", RuntimeWarning, stacklevel=2)
        fallback.mkdir(parents=True, exist_ok=True)
        return fallback


_KERNEL_SOURCE = re.compile(rb"^\s*(from\s+numba|import\s+numba|from\s+\S*jit\s+import)", re.M)


def _kernel_source(path: Path, text: bytes) -> bool:
    """Can compiled code depend on this file (module docstring)?"""
    rel = path.relative_to(_ROOT).parts
    return rel[:2] == ("models", "physics") or bool(_KERNEL_SOURCE.search(text))


@functools.cache
def source_stamp() -> str:
    """SHA-256 of every source compiled code can depend on (path and content; module docstring)."""
    h = hashlib.sha256()
    for pkg in _PACKAGES:
        for f in sorted((_ROOT / pkg).rglob("*.py")):
            text = f.read_bytes()
            if _kernel_source(f, text):
                h.update(str(f.relative_to(_ROOT)).encode())
                h.update(text)
    return h.hexdigest()


def set_threads(n: int) -> None:
    """Run the compiled kernels of the calling thread on ``n`` threads (numba's
    :func:`numba.set_num_threads`, at most the size of its thread pool, ``NUMBA_NUM_THREADS``).
    A study's Dask workers run with one each (:mod:`ems.executor`)."""
    numba.set_num_threads(max(1, min(int(n), numba.config.NUMBA_NUM_THREADS)))


def env_threads() -> int | None:
    """The thread count ``EMS_NUM_THREADS`` asks for (module docstring), None where unset;
    raises ValueError naming the variable, its value and the range where it is not a whole
    number from 1 to the cores numba sees."""
    raw = os.environ.get(THREADS_VAR, "").strip()
    if not raw:
        return None
    top = numba.config.NUMBA_NUM_THREADS
    try:
        n = int(raw)
    except ValueError:
        n = 0
    if not 1 <= n <= top:
        raise ValueError(f"environment variable {THREADS_VAR} = {raw!r} must be a whole number from 1 to {top} "
                         f"(the cores numba sees, NUMBA_NUM_THREADS)")
    return n


def pool_threads() -> int:
    """Threads of the grid evaluations (:func:`run_threaded`): ``EMS_NUM_THREADS``, else the
    cores this process may run on (at most 8)."""
    n = env_threads()
    if n is not None:
        return n
    return min(len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1, 8)


_ENV_THREADS = env_threads()  # (checked at import: a bad value stops it, naming the variable)
if _ENV_THREADS is not None:
    set_threads(_ENV_THREADS)


def _is_toolbox_file(py_file: str) -> bool:
    try:
        rel = Path(py_file).resolve().relative_to(_ROOT)
    except ValueError:
        return False
    return rel.parts[0] in _PACKAGES


class ToolboxCacheLocator(caching._CacheLocator):
    """Numba cache locator for the toolbox's own functions (module docstring); functions
    of any other file are left to numba's locators."""

    def __init__(self, py_func, py_file):
        self._lineno = py_func.__code__.co_firstlineno
        self._path = str(cache_dir() / self.get_suitable_cache_subpath(py_file))

    @classmethod
    def get_suitable_cache_subpath(cls, py_file):
        """The source's folder inside the toolbox (``models_physics``), not its absolute path:
        the same sources installed at two places (``pip install .``, then ``pip install -e .``
        as the README's two commands do) share their compiled kernels."""
        rel = Path(py_file).resolve().relative_to(_ROOT).parent
        return "_".join(rel.parts)

    def get_cache_path(self):
        return self._path

    def get_source_stamp(self):
        return source_stamp()

    def get_disambiguator(self):
        return str(self._lineno)

    @classmethod
    def from_function(cls, py_func, py_file):
        if not _is_toolbox_file(py_file):
            return None
        self = cls(py_func, py_file)
        self.ensure_cache_path()
        return self


def _install_locator():
    impl = getattr(caching, "CacheImpl", None) or caching._CacheImpl  # renamed in numba 0.61
    classes = impl._locator_classes
    if ToolboxCacheLocator not in classes:
        classes.insert(0, ToolboxCacheLocator)


_install_locator()


def _foreign(t) -> bool:
    """Does the numba type ``t`` hold a named-tuple record class from outside the toolbox?"""
    cls = getattr(t, "instance_class", None)
    if cls is not None and str(getattr(cls, "__module__", "")).split(".")[0] not in _PACKAGES:
        return True
    inner = getattr(t, "types", None)
    if isinstance(inner, tuple):
        return any(_foreign(x) for x in inner)
    dtype = getattr(t, "dtype", None)
    return dtype is not None and dtype is not t and _foreign(dtype)


#: can processes lock the cache against each other (:func:`cache_lock`)?
SHARED_CACHE = fcntl is not None


@contextlib.contextmanager
def cache_lock():
    """Hold the cache directory's lock (an exclusive ``flock`` on its ``.lock`` file) for the
    block: a cache entry is an index file and a data file, read and written apart, so that
    without it two processes compiling at once (:func:`ems.warmup.warm_up` on several cores,
    two studies) could give one signature's index entry another's data. Where ``fcntl`` is
    missing (Windows) it holds nothing and :data:`SHARED_CACHE` is False."""
    if fcntl is None:
        yield
        return
    with open(cache_dir() / ".lock", "ab") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


class _ToolboxFunctionCache(caching.FunctionCache):
    """numba's function cache, without entries for foreign record types, with unreadable
    entries as misses, and each load and save under :func:`cache_lock` (module docstring)."""

    def save_overload(self, sig, data):
        if any(_foreign(t) for t in sig):
            return
        with cache_lock():
            try:
                super().save_overload(sig, data)
            except Exception:  # an index this process cannot read: start it anew
                try:
                    os.remove(self._cache_file._index_path)
                    super().save_overload(sig, data)
                except Exception:
                    pass

    def load_overload(self, sig, target_context):
        with cache_lock():
            try:
                return super().load_overload(sig, target_context)
            except Exception:
                return None


def _unliteral_calls(get_call_template):
    """A compiled caller's constant argument (``f(x, False)``, ``row(rec, 0, ...)``) types as
    its plain type (``bool``, ``int64``), not as a literal: numba would otherwise compile one
    more specialisation of the callee per constant value (first-run compile time)."""

    def unliteral_template(args, kws):
        return get_call_template(tuple(types.unliteral(a) for a in args),
                                 {k: types.unliteral(v) for k, v in kws.items()})

    return unliteral_template


def njit(*args, noalloc=False, **kwargs):
    """:func:`numba.njit` with ``cache=True`` (cache location and rules: module docstring) and
    ``error_model="numpy"``: a float division by zero gives IEEE's inf or NaN, as numpy's
    does, instead of numba's default check that raises ``ZeroDivisionError``. The check is a
    branch in every division, and a loop with a branch is not vectorised: with it, the
    battery's Rint current (a square root and a division) in dynamic programming's stage
    ran one control at a time (2.4x the stage's time with one thread on this machine,
    ``benchmarks/dp_throughput.py``). The test suite's results are the same either way (no
    kernel divided by zero there: it would have raised).

    ``noalloc=True`` (or the decorator :func:`noalloc`): the function allocates no array
    (it reads records and writes into arrays it is given), and is compiled without numba's
    reference counting. With it, numba increments and decrements the count of every array
    of a record (a named tuple of arrays) at each call, with atomic instructions: 3 to 7
    times the cost of the physics itself in the operating-point loops. A function that
    allocates says so (``noalloc=False``, the default, sets it explicitly: numba would
    otherwise inherit the caller's setting).
    """
    kwargs.setdefault("cache", True)
    kwargs.setdefault("error_model", "numpy")
    kwargs["_nrt"] = not noalloc

    def wrap(func):
        dispatcher = numba.njit(**kwargs)(func)
        if isinstance(getattr(dispatcher, "_cache", None), caching.FunctionCache):
            dispatcher._cache = _ToolboxFunctionCache(dispatcher.py_func)
        if hasattr(dispatcher, "get_call_template"):  # (not with NUMBA_DISABLE_JIT: a plain function)
            dispatcher.get_call_template = _unliteral_calls(dispatcher.get_call_template)
        return dispatcher

    if args and callable(args[0]):
        return wrap(args[0])
    return wrap


def noalloc(func):
    """``@noalloc``: :func:`njit` for a function that allocates no array (see there)."""
    return njit(func, noalloc=True)


#: grid evaluations of at least this many points run on every core (:func:`run_threaded`)
PARALLEL_MIN_POINTS = 20_000
#: slices of a grid evaluation per thread (:func:`run_threaded`)
PIECES_PER_THREAD = 4

_POOL = None


def point_loop(func):
    """``@point_loop``: :func:`noalloc` for a loop over points that releases the GIL, so that
    :func:`run_threaded` can run it on every core."""
    return njit(func, noalloc=True, nogil=True)


def run_threaded(loop, args: tuple, per_point: tuple) -> None:
    """``loop(*args)`` (a :func:`point_loop`) over every point: ``per_point`` are the
    positions of the per-point arrays among ``args`` (first axis the points); from
    :data:`PARALLEL_MIN_POINTS` points on, they are cut into one contiguous slice per core,
    each run by a thread of a shared pool (the loop releases the GIL): :data:`PIECES_PER_THREAD`
    slices per thread, taken in turn, so that a thread slowed by another process does fewer."""
    global _POOL
    n = len(args[per_point[0]])
    workers = pool_threads()
    if n < PARALLEL_MIN_POINTS or workers < 2:
        loop(*args)
        return
    if _POOL is None or _POOL._max_workers != workers:
        from concurrent.futures import ThreadPoolExecutor

        _POOL = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="hev-ems")
    pieces = workers * PIECES_PER_THREAD
    cuts = [n * i // pieces for i in range(pieces + 1)]
    jobs = [_POOL.submit(loop, *(a[lo:hi] if i in per_point else a for i, a in enumerate(args)))
            for lo, hi in zip(cuts[:-1], cuts[1:])]
    for j in jobs:
        j.result()


def entry_point(dispatcher, *args):
    """The compiled function of ``dispatcher`` for the types of ``args`` (compiled, or loaded
    from the cache, now): calling it skips the dispatcher's type resolution, which for a
    record (a named tuple of arrays) costs several microseconds per call. For the hot
    one-point calls of the forward model; arguments must keep those types."""
    sig = tuple(numba.typeof(a) for a in args)
    dispatcher.compile(sig)
    return dispatcher.overloads[sig].entry_point


if __name__ == "__main__":
    print(cache_dir())
