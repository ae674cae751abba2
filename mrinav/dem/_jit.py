"""One place for the numba options of the DEM kernels.

``jit`` compiles a serial kernel, ``pjit`` a parallel one (``prange`` loops); both cache
to disk. With ``NUMBA_DISABLE_JIT=1`` numba returns the Python functions unchanged and
``prange`` is ``range``, so every kernel also runs as plain Python.
"""

from __future__ import annotations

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


__all__ = ["jit", "pjit", "pjit_fast", "FAST", "dual", "Dual", "prange", "OPTIONS", "PARALLEL_MIN_ITEMS"]
