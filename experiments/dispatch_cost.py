"""Cost of a numba call with a record argument, through the dispatcher and through
:class:`mrinav.jit.Bound` (as quoted in docs/environments.md, "Benchmark").

Usage: python experiments/dispatch_cost.py [FIELDS]. A trivial compiled kernel takes a
named tuple of FIELDS (default 60, about the navigation step's records) arrays of 3
floats; another takes one bare array. Prints the median over 7 rounds of 20000 calls of
each, in µs per call, and the load average.
"""

import os
import statistics
import sys
import timeit
from typing import NamedTuple

import numpy as np

from mrinav.jit import Bound, njit


@njit
def _first_of_record(r):
    return r[0][0]


@njit
def _first(a):
    return a[0]


def main(n_fields: int = 60, calls: int = 20000, rounds: int = 7) -> None:
    rec_type = NamedTuple("Rec", [(f"f{i}", np.ndarray) for i in range(n_fields)])
    rec = rec_type(*[np.zeros(3) for _ in range(n_fields)])
    arr = np.zeros(3)
    bound = Bound(_first_of_record, rec)
    cases = ((f"record of {n_fields} arrays, dispatcher", lambda: _first_of_record(rec)),
             (f"record of {n_fields} arrays, Bound", bound),
             ("one array, dispatcher", lambda: _first(arr)))
    for _, f in cases:
        f()                                   # compile (or load from the cache) first
    for name, f in cases:
        t = statistics.median(timeit.repeat(f, number=calls, repeat=rounds)) / calls
        print(f"{name}: {t * 1e6:.2f} µs per call")
    print("load average (1, 5, 15 min):", os.getloadavg())


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 60)
