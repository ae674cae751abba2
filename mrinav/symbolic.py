"""casadi for the symbolic use of :mod:`mrinav.laws` (nonlinear MPC).

The laws call ``np.sqrt``, ``np.log``, ``np.maximum`` … on their arguments; on casadi
symbols these dispatch to casadi's own functions. casadi ≥ 3.7 asks callers to opt in to
its type-preserving NumPy support (``GlobalOptions.setNumpyMode(1)``; the legacy mode warns
and is to change). :func:`casadi_module` imports casadi with that mode set, once.
"""

from __future__ import annotations


def casadi_module():
    """The ``casadi`` module, with casadi-aware NumPy dispatch enabled where supported."""
    import casadi as ca

    try:
        ca.GlobalOptions.setNumpyMode(1)
    except AttributeError:  # casadi < 3.7: NumPy dispatch is the only behaviour
        pass
    return ca
