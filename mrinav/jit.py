"""The one place where mrinav sets its numba options (every compiled kernel uses these).

Two option sets (what each costs: docs/engine.md, Measured; docs/environments.md, Benchmark):

- aggregation simulator (:mod:`mrinav.dem`): ``jit`` compiles a serial kernel, ``pjit`` a
  parallel one (``prange`` loops), :func:`dual` both (picked per call by size and timing);
  ``nogil`` and NumPy's error model (division by zero gives inf/NaN, not an exception).
- navigation core (:mod:`mrinav.nav`, :mod:`mrinav.envs`): ``njit`` (cache only, numba's
  default error model), ``njit_kernel`` for the step's allocation-free hot kernels
  (compiled without numba's reference counting), ``pjit_nav`` for the batch driver's
  parallel variant, :func:`jit_law` to compile a :mod:`mrinav.laws` function for use
  inside kernels, and :class:`Bound` to call a kernel on fixed argument objects without
  numba's per-call type dispatch.

:func:`refresh_cache` drops a module's on-disk cache when a module its kernels inline has
changed. Everything caches to disk. With ``NUMBA_DISABLE_JIT=1`` numba returns the Python
functions unchanged and ``prange`` is ``range``, so every kernel also runs as plain Python.
"""

from __future__ import annotations

import inspect
import sys
import time
import types

import numba
from numba import prange

OPTIONS = dict(cache=True, nogil=True, error_model="numpy")

jit = numba.njit(**OPTIONS)
pjit = numba.njit(parallel=True, **OPTIONS)
#: Local fast-math flags for the pair kernels: no NaN/inf/signed-zero care, reciprocal and
#: function approximations allowed. Reassociation and FMA contraction are left out on
#: purpose: with them the serial and parallel builds round differently (tested), and the
#: timing switch between the two (:class:`Dual`) would break bitwise determinism.
FAST = {"nnan", "ninf", "nsz", "arcp", "afn"}
pjit_fast = numba.njit(parallel=True, fastmath=FAST, **OPTIONS)

#: Below this many items a kernel runs its serial compilation: on a machine shared with
#: other processes, a parallel region waits for every thread at its barrier, which costs a
#: scheduler time slice (milliseconds) whenever a core is busy elsewhere.
PARALLEL_MIN_ITEMS = 20000


class Dual:
    """A kernel compiled twice, serial and parallel; calling picks by ``items`` and timing.

    ``kernel(items, *args)`` runs the serial build below ``min_items`` items or with one
    numba thread; above, it runs whichever build has been faster recently (each is timed
    now and then), since on a shared machine a parallel region can be slower than serial.
    """

    def __init__(self, func, fastmath=False, min_items: int = PARALLEL_MIN_ITEMS):
        self.py_func = func
        self.min_items = min_items
        fastmath = set(fastmath) if isinstance(fastmath, (set, frozenset)) else fastmath
        self.serial = numba.njit(fastmath=fastmath, **OPTIONS)(func)
        # a distinct function object and qualname, so the two builds do not share the
        # on-disk cache entry (numba keys its cache by qualified name and signature)
        twin = types.FunctionType(func.__code__, func.__globals__, func.__name__ + "_parallel",
                                  func.__defaults__, func.__closure__)
        twin.__qualname__ = func.__qualname__ + "_parallel"
        self.parallel = numba.njit(parallel=True, fastmath=fastmath, **OPTIONS)(twin)
        self.__doc__ = func.__doc__
        self.__name__ = func.__name__

    #: every this many eligible calls, the variant not in use is timed once
    PROBE_EVERY = 50

    def use_parallel(self, items: int) -> bool:
        """Whether the parallel build is *eligible* (size and threads); the choice between
        the two builds is then made by timing (see :meth:`__call__`)."""
        return items >= self.min_items and numba.get_num_threads() > 1

    def __call__(self, items, *args):
        """Run the kernel. For eligible sizes both builds are timed now and then and the
        faster one runs (the other cores of a shared machine may be busy). Both builds do
        the same arithmetic in the same order, so the choice never changes a result."""
        if not self.use_parallel(items):
            return self.serial(*args)
        self._calls = getattr(self, "_calls", 0) + 1
        times = getattr(self, "_times", None)
        if times is None:
            times = self._times = {"serial": None, "parallel": None}
        if times["parallel"] is None:
            pick = "parallel"
        elif times["serial"] is None:
            pick = "serial"
        else:
            best = min(times, key=times.get)
            other = "serial" if best == "parallel" else "parallel"
            # probe the other build less often the slower it was (a parallel region that
            # waited for a busy core costs milliseconds): every 50 calls at a ratio ≤ 2,
            # up to every 400 calls at a ratio ≥ 16
            ratio = times[other] / max(times[best], 1e-12)
            every = self.PROBE_EVERY * int(min(8.0, max(1.0, ratio / 2.0)))
            pick = other if self._calls % every == 0 else best
        fn = self.parallel if pick == "parallel" else self.serial
        t0 = time.perf_counter()
        out = fn(*args)
        dt = time.perf_counter() - t0
        seen = self._seen = getattr(self, "_seen", set())
        if pick not in seen:          # first call of a build: compilation or cache load
            seen.add(pick)
            return out
        old = times[pick]
        times[pick] = dt if old is None else 0.7 * old + 0.3 * dt
        return out


def dual(func=None, *, fastmath=False, min_items: int = PARALLEL_MIN_ITEMS):
    """Decorator: :class:`Dual` compilation of ``func`` (see :class:`Dual`)."""
    if func is None:
        return lambda f: Dual(f, fastmath=fastmath, min_items=min_items)
    return Dual(func, fastmath=fastmath, min_items=min_items)


# ---------------------------------------------------------------------------------------
# Navigation core
# ---------------------------------------------------------------------------------------

def one_build(dispatcher):
    """Make compiled callers of numba ``dispatcher`` call its build for the plain types of
    their arguments.

    numba types a constant argument in compiled code as a literal (``Literal[int](0)``,
    ``Literal[bool](True)``) and compiles the callee once per distinct literal: a kernel
    called as ``f(..., 0, 0)``, ``f(..., 1, 3)`` and ``f(..., 1, 2)`` is built three times, and
    every kernel it calls with such a value again (the v1 step's first compile was 258 s
    instead of ~70 s). Here a call's argument types lose their literal values before the
    callee is compiled or chosen; the callee's code is unchanged (it never branches on a
    literal), so results are unchanged. Returns ``dispatcher``.
    """
    get = dispatcher.get_call_template

    def get_call_template(args, kws):
        return get(tuple(numba.types.unliteral(a) for a in args),
                   {k: numba.types.unliteral(v) for k, v in kws.items()})

    dispatcher.get_call_template = get_call_template
    dispatcher.one_build = True
    return dispatcher


def _one_build(decorator):
    """``decorator`` (a ``numba.njit(...)`` decorator) followed by :func:`one_build`."""
    return lambda func: one_build(decorator(func))


#: Navigation kernels: cache to disk, numba's default options otherwise (one build per
#: plain signature: :func:`one_build`).
njit = _one_build(numba.njit(cache=True))
#: For the hot kernels of a step (and their helpers), which allocate nothing: compiled
#: without numba's reference-counting runtime (NRT). With it, every array argument of a
#: compiled call and every view (``pos[b]``) costs an atomic increment and decrement of a
#: reference count, executed per body and sub-step (the largest part of a body sub-step's
#: time in a profile: docs/environments.md, Benchmark). Without it a kernel cannot create
#: arrays: callers pass scratch.
#: Results are unchanged (same arithmetic). ``_nrt`` is a numba target option that is not
#: part of its documented API: if a numba release refuses it, :func:`_kernel_decorator`
#: falls back to :data:`njit` (same results, slower).


def _kernel_decorator(**options):
    try:
        from numba.core.cpu import CPUTargetOptions
        known = hasattr(CPUTargetOptions, "_nrt")
    except ImportError:
        known = False
    dec = numba.njit(cache=True, _nrt=False, **options) if known else numba.njit(cache=True, **options)
    return dec if options.get("inline") == "always" else _one_build(dec)


njit_kernel = _kernel_decorator()
#: :data:`njit_kernel` inlined into its callers at numba's IR level (``inline="always"``):
#: for a helper called per environment and sub-step with many arguments (numba passes an
#: array as its whole descriptor, 7–15 words, and a record as all of its fields), where
#: passing them costs more than the work. Same operations in the same order, so the same
#: results.
njit_kernel_inline = _kernel_decorator(inline="always")

_LAWS_JIT: dict = {}


def refresh_cache(namespace: dict, dependencies: tuple[str, ...]) -> None:
    """Drop a module's on-disk numba cache when a module its kernels call into has changed.

    numba keys a cached kernel on its own source file only; kernels here inline kernels and
    laws from other modules, so an edit there would leave a stale compiled kernel. Call at
    the end of a module with its ``globals()`` and the dotted names of the modules its
    kernels call; a stamp (hash of their sources) next to the cache decides.
    """
    import hashlib
    import importlib.util
    from pathlib import Path

    h = hashlib.sha256()
    for dep in dependencies:
        h.update(Path(importlib.util.find_spec(dep).origin).read_bytes())
    digest = h.hexdigest()[:20]
    found = []
    for v in namespace.values():
        if isinstance(v, numba.core.registry.CPUDispatcher):
            found.append(v)
        else:   # kernels compiled twice (mrinav.jit.Dual: .serial and .parallel)
            found.extend(d for d in (getattr(v, "serial", None), getattr(v, "parallel", None))
                         if isinstance(d, numba.core.registry.CPUDispatcher))
    disps = [v for v in found if v.py_func.__module__ == namespace["__name__"]
             and getattr(v, "_cache", None) is not None]
    if not disps or not hasattr(disps[0]._cache, "_cache_path"):
        return
    stamp = Path(disps[0]._cache._cache_path) / (namespace["__name__"].rsplit(".", 1)[-1] + ".deps-stamp")
    try:
        if stamp.exists() and stamp.read_text() == digest:
            return
        for d in disps:
            d._cache.flush()
        stamp.parent.mkdir(parents=True, exist_ok=True)
        stamp.write_text(digest)
    except OSError:
        return


def jit_law(fn):
    """A compiled version of a :mod:`mrinav.laws` function for use inside kernels.

    The law itself stays plain Python (it also serves NumPy arrays and casadi). Laws that
    call other laws get those callees compiled too. The compiled twin has its own qualified
    name (suffix ``_nav``) so its on-disk cache entry is distinct from other modules' builds.
    """
    if fn in _LAWS_JIT:
        return _LAWS_JIT[fn]
    g = dict(fn.__globals__)
    for name in fn.__code__.co_names:
        v = g.get(name)
        if inspect.isfunction(v) and v.__module__ == fn.__module__:
            g[name] = jit_law(v)
    twin = types.FunctionType(fn.__code__, g, fn.__name__ + "_nav", fn.__defaults__, fn.__closure__)
    twin.__qualname__ = fn.__qualname__ + "_nav"
    twin.__module__ = fn.__module__
    out = njit(twin)
    _LAWS_JIT[fn] = out
    return out

#: Parallel variant of the navigation batch driver (``prange`` over environments).
pjit_nav = _one_build(numba.njit(cache=True, parallel=True))


#: Kernels whose first compile (empty numba cache) takes more than a few seconds: name →
#: ``(seconds, what)``, the first-compile times in README (First-run times); the first use
#: prints one line, :func:`compile_notice`. ``navigate_reset`` is the first navigation
#: kernel any environment calls (its seconds include the step's compile that follows);
#: ``navigate_step_swarm`` comes on top of it. :data:`DEM_COMPILE_SECONDS`: the aggregation
#: simulator's kernels (``mrinav simulate chains-80`` from an empty cache) [s].
DEM_COMPILE_SECONDS = 60
#: The compiled aggregation loop behind ``mrinav/Aggregate-v0`` and the size task (an
#: empty cache: ``gym.make`` + ``reset`` + one step) [s].
AGGREGATE_COMPILE_SECONDS = 10
COMPILE_SECONDS: dict[str, tuple[int, str]] = {
    "navigate_reset": (60, "the navigation kernels"),
    "navigate_step_swarm": (80, "the swarm step (Navigate-swarm_injection-v0)"),
    "navigate_step_v1": (100, "the v1 motion kernels (Navigate-*-v1)"),
}

_ANNOUNCED: set[str] = set()


def will_compile(kernel, sig: tuple) -> bool:
    """Whether calling numba dispatcher ``kernel`` with argument types ``sig`` compiles: not
    compiled in this process and not in the on-disk cache for the current source (False
    when that cannot be told: numba's cache internals are not public API)."""
    try:
        if tuple(sig) in kernel.overloads:
            return False
        cache = kernel._cache
        key = cache._index_key(tuple(sig), kernel.targetctx.codegen())
        return key not in cache._cache_file._load_index()
    except Exception:
        return False


def compile_notice(kernel, sig: tuple, what: str | None = None, stream=None) -> bool:
    """Print ``mrinav: compiling WHAT (first use, ~N s; cached on disk afterwards)`` once per
    process before a compile of ``kernel`` that :data:`COMPILE_SECONDS` lists as slow and that
    :func:`will_compile`; returns whether it printed."""
    name = getattr(getattr(kernel, "py_func", None), "__name__", None)
    entry = COMPILE_SECONDS.get(name)
    if entry is None or name in _ANNOUNCED or not will_compile(kernel, sig):
        return False
    _ANNOUNCED.add(name)
    secs, label = entry
    print(f"mrinav: compiling {what or label} (first use, ~{secs} s; cached on disk afterwards)",
          file=stream or sys.stderr, flush=True)
    return True


def cache_empty(kernel) -> bool:
    """Whether numba dispatcher ``kernel`` has nothing compiled in this process and nothing
    in its on-disk cache for the current source (its first call will compile; False when
    that cannot be told)."""
    try:
        return not kernel.overloads and not kernel._cache._cache_file._load_index()
    except Exception:
        return False


def notice_if_uncached(kernel, what: str, seconds: int, stream=None) -> bool:
    """Print ``mrinav: compiling WHAT (first use, ~SECONDS s; …)`` once per process if
    :func:`cache_empty` (for entry points that are not :class:`Bound`: the aggregation
    simulator's loop); returns whether it printed."""
    key = f"uncached:{what}"
    if key in _ANNOUNCED or not cache_empty(kernel):
        return False
    _ANNOUNCED.add(key)
    print(f"mrinav: compiling {what} (first use, ~{seconds} s; cached on disk afterwards)",
          file=stream or sys.stderr, flush=True)
    return True


class Bound:
    """``kernel(*args)`` for arguments that are the same objects on every call, without
    numba's per-call dispatch.

    A call through a numba dispatcher computes the type fingerprint of every argument,
    field by field for a named tuple; for the navigation step's records that is a
    noticeable part of a single-environment step (figures: docs/environments.md,
    Benchmark; ``experiments/dispatch_cost.py``). ``Bound(kernel, *args)()``
    resolves the compiled overload for the types of ``args`` on its first call (compiling
    it or loading it from the disk cache, as a call would: :meth:`Dispatcher.compile`) and
    then calls that overload's entry point directly with ``args``.

    The caller keeps ``args`` fixed: the same objects (their contents may change), since
    the entry point unboxes them by the types resolved at the first call without checking
    them again. Under ``NUMBA_DISABLE_JIT`` (or for a plain function) it just calls
    ``kernel(*args)``.
    """

    __slots__ = ("kernel", "args", "_entry")

    def __init__(self, kernel, *args):
        self.kernel = kernel
        self.args = args
        self._entry = None

    def _resolve(self):
        k = self.kernel
        if isinstance(k, numba.core.registry.CPUDispatcher):
            try:   # Dispatcher.compile and typeof_pyval: stable for years, but not documented API
                sig = tuple(k.typeof_pyval(a) for a in self.args)
                compile_notice(k, sig)
                return k.compile(sig)
            except AttributeError:
                return k   # a numba without them: the ordinary dispatch (same results, slower)
        return k

    def __call__(self):
        entry = self._entry
        if entry is None:
            entry = self._entry = self._resolve()
        return entry(*self.args)

    def __reduce__(self):   # copies and pickles resolve again (an entry point is not picklable)
        return (Bound, (self.kernel, *self.args))


__all__ = ["jit", "pjit", "pjit_fast", "FAST", "dual", "Dual", "prange", "OPTIONS", "PARALLEL_MIN_ITEMS",
           "njit", "njit_kernel", "njit_kernel_inline", "pjit_nav", "jit_law", "refresh_cache", "Bound",
           "COMPILE_SECONDS", "compile_notice", "will_compile", "cache_empty", "notice_if_uncached",
           "DEM_COMPILE_SECONDS"]
