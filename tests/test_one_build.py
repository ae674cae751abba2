"""Kernels are built once per plain signature, not once per literal argument (mrinav.jit.one_build)."""

import numba
import numpy as np

from mrinav.jit import one_build


def test_a_kernel_called_with_different_constants_is_built_once():
    callee = one_build(numba.njit(lambda x, k, flag: x * k if flag else x - k))

    @numba.njit
    def caller(x):
        return callee(x, 0, True) + callee(x, 1, True) + callee(x, 3, False) + callee(x, np.int64(2), False)

    assert caller(2.0) == 2.0 * 0 + 2.0 * 1 + (2.0 - 3) + (2.0 - 2)
    assert len(callee.signatures) == 1, callee.signatures
    (sig,) = callee.signatures
    assert not any(isinstance(a, numba.types.Literal) for a in sig)


def test_the_navigation_kernels_are_one_build():
    # every compiled (not IR-inlined) kernel of the v1 motion and of the env core is built once
    # per plain signature by its compiled callers
    from mrinav.envs import _core
    from mrinav.nav import dynamics, dynamics_v1

    for mod in (dynamics_v1, dynamics, _core):
        kernels = [v for v in vars(mod).values() if isinstance(v, numba.core.registry.CPUDispatcher)
                   and v.targetoptions.get("inline", "never") == "never"]
        assert kernels, mod.__name__
        plain = [k.py_func.__qualname__ for k in kernels if not getattr(k, "one_build", False)]
        assert not plain, (mod.__name__, plain)
