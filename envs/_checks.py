"""Checks on what a caller hands an environment's ``step`` and ``reset`` (shared by the
single, vector, SB3 and aggregation environments).

:func:`check_actions` runs before a step changes any state: the action must be a real
(integer or floating) array of exactly the action space's shape (a one-line
:class:`ValueError` naming the expected shape otherwise), and finite. Finite actions outside
the action box are clipped by the scanner model (unchanged); NaN and ±inf are refused with a
:class:`ValueError` naming the action, since the clip would otherwise turn them into an
ordinary-looking command (or NaN into an undefined one).
"""

from __future__ import annotations

import math

import numpy as np

#: Up to this many entries the check loops in Python (cheaper than a NumPy call per step).
SMALL = 16


def finite_actions(actions, where: str, batched: bool = False) -> np.ndarray:
    """``actions`` as a float64 array, or ``ValueError`` if an entry is NaN or ±inf.

    ``batched``: the first axis indexes sub-environments, which the message names.
    """
    a = np.asarray(actions, dtype=np.float64)
    if a.size <= SMALL:
        if all(map(math.isfinite, a.ravel().tolist())):
            return a
    elif np.isfinite(a).all():
        return a
    if batched and a.ndim >= 1 and a.shape[0] > 0:
        rows = np.flatnonzero(~np.isfinite(a.reshape(a.shape[0], -1)).all(axis=1))
        i = int(rows[0])
        raise ValueError(f"{where}: action of sub-environment {i} is not finite: "
                         f"{np.asarray(a[i]).tolist()} (sub-environments with non-finite actions: "
                         f"{rows.tolist()}); NaN and ±inf are refused, finite values outside "
                         "[-1, 1] are clipped")
    raise ValueError(f"{where}: action is not finite: {a.tolist()}; NaN and ±inf are refused, "
                     "finite values outside [-1, 1] are clipped")


def check_actions(actions, shape: tuple[int, ...], where: str, batched: bool = False) -> np.ndarray:
    """``actions`` as a float64 array of ``shape``, else a one-line ``ValueError``.

    Refused: a non-numeric, boolean or complex array (or ``None``), an array of any other
    shape (the message names the expected one), and NaN or ±inf (:func:`finite_actions`).
    ``batched``: the first axis indexes sub-environments.
    """
    try:
        a = np.asarray(actions)
    except (TypeError, ValueError) as err:   # ragged nested sequences
        raise ValueError(f"{where}: action is not an array of shape {tuple(shape)} ({err})") from None
    if a.dtype.kind not in "fiu":
        raise ValueError(f"{where}: action of dtype {a.dtype} ({_short(actions)}): expected a real-valued array "
                         f"of shape {tuple(shape)}")
    if a.shape != tuple(shape):
        what = "actions" if batched else "action"
        raise ValueError(f"{where}: {what} of shape {a.shape}: expected shape {tuple(shape)}"
                         + (" (sub-environments × action components)" if batched else ""))
    return finite_actions(a, where, batched=batched)


def check_float_actions(actions, shape: tuple[int, ...], where: str, batched: bool = False) -> np.ndarray:
    """:func:`check_actions` for a caller that copies the result into its own float64 buffer
    (the navigation environments): a floating-point NumPy array of ``shape`` passes with
    the same checks but unconverted (float32 as it is); anything else goes through
    :func:`check_actions`, whose messages it shares."""
    if type(actions) is np.ndarray and actions.dtype.kind == "f" and actions.shape == shape:
        if actions.size <= SMALL:
            if all(map(math.isfinite, actions.ravel().tolist())):
                return actions
        elif np.isfinite(actions).all():
            return actions
    return check_actions(actions, shape, where, batched=batched)


def check_no_options(options, where: str) -> None:
    """``reset(options=...)`` of an environment that takes none: ``None`` or ``{}``, else a
    one-line ``ValueError`` naming the first key."""
    if options is None:
        return
    if not isinstance(options, dict):
        raise ValueError(f"{where}: options must be None or a dict, got {type(options).__name__}; "
                         "this environment takes no reset options")
    if options:
        raise ValueError(f"{where}: unknown reset option {sorted(map(str, options))[0]!r} "
                         "(this environment takes no reset options)")


def _short(x) -> str:
    text = " ".join(repr(x).split())
    return text if len(text) <= 60 else text[:57] + "..."
