"""One place for the numba options of the DEM kernels.

``jit`` compiles a serial kernel, ``pjit`` a parallel one (``prange`` loops); both cache
to disk. With ``NUMBA_DISABLE_JIT=1`` numba returns the Python functions unchanged and
``prange`` is ``range``, so every kernel also runs as plain Python.
"""

from __future__ import annotations

import types

import numba
from numba import prange

OPTIONS = dict(cache=True, nogil=True, error_model="numpy")

jit = numba.njit(**OPTIONS)
pjit = numba.njit(parallel=True, **OPTIONS)
#: parallel kernels whose inner loops are pure arithmetic: fastmath lets LLVM reassociate
#: and contract (FMA); results differ from the reference at the 1e-15 relative level.
pjit_fast = numba.njit(parallel=True, fastmath=True, **OPTIONS)

#: Below this many items a kernel runs its serial compilation: on a machine shared with
#: other processes, a parallel region waits for every thread at its barrier, which costs a
#: scheduler time slice (milliseconds) whenever a core is busy elsewhere.
PARALLEL_MIN_ITEMS = 20000


class Dual:
    """A kernel compiled twice, serial and parallel; calling picks by ``items``.

    ``kernel(items, *args)`` runs the parallel build when ``items >= min_items``
    and more than one numba thread is available; :meth:`use_parallel` tells which.
    """

    def __init__(self, func, fastmath: bool = False, min_items: int = PARALLEL_MIN_ITEMS):
        self.py_func = func
        self.min_items = min_items
        self.serial = numba.njit(fastmath=fastmath, **OPTIONS)(func)
        # a distinct function object and qualname, so the two builds do not share the
        # on-disk cache entry (numba keys its cache by qualified name and signature)
        twin = types.FunctionType(func.__code__, func.__globals__, func.__name__ + "_parallel",
                                  func.__defaults__, func.__closure__)
        twin.__qualname__ = func.__qualname__ + "_parallel"
        self.parallel = numba.njit(parallel=True, fastmath=fastmath, **OPTIONS)(twin)
        self.__doc__ = func.__doc__
        self.__name__ = func.__name__

    def use_parallel(self, items: int) -> bool:
        return items >= self.min_items and numba.get_num_threads() > 1

    def __call__(self, items, *args):
        if self.use_parallel(items):
            return self.parallel(*args)
        return self.serial(*args)


def dual(func=None, *, fastmath: bool = False, min_items: int = PARALLEL_MIN_ITEMS):
    """Decorator: :class:`Dual` compilation of ``func`` (see :class:`Dual`)."""
    if func is None:
        return lambda f: Dual(f, fastmath=fastmath, min_items=min_items)
    return Dual(func, fastmath=fastmath, min_items=min_items)


__all__ = ["jit", "pjit", "pjit_fast", "dual", "Dual", "prange", "OPTIONS", "PARALLEL_MIN_ITEMS"]
