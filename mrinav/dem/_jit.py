"""One place for the numba options of the DEM kernels.

``jit`` compiles a serial kernel, ``pjit`` a parallel one (``prange`` loops); both cache
to disk. With ``NUMBA_DISABLE_JIT=1`` numba returns the Python functions unchanged and
``prange`` is ``range``, so every kernel also runs as plain Python.
"""

from __future__ import annotations

import numba
from numba import prange

OPTIONS = dict(cache=True, nogil=True, error_model="numpy")

jit = numba.njit(**OPTIONS)
pjit = numba.njit(parallel=True, **OPTIONS)

__all__ = ["jit", "pjit", "prange", "OPTIONS"]
