"""Two baseline policies for ``mrinav/Navigate-v0`` (full controllers live in mrinav.controllers).

Both see only the observation (the Kalman estimate), never the true state.

- :func:`zero_policy`: no gradient; the flow alone decides the branch.
- :func:`push_policy`: push toward the target side. The observation carries, for the segment
  the estimate is in, the unit normal of the next flow divider pointing toward the route's
  child; the policy commands the full gradient along it (averaged over the bodies). Once
  the estimate is inside the target leaf (no divider ahead) it stops.
"""

from __future__ import annotations

import numpy as np

from .layout import ObservationLayout


def zero_policy(obs: np.ndarray, dim: int, n_bodies: int = 1, privileged: bool = False) -> np.ndarray:
    """The zero command [dim] float32."""
    return np.zeros(dim, dtype=np.float32)


def push_policy(obs: np.ndarray, dim: int, n_bodies: int = 1, privileged: bool = False) -> np.ndarray:
    """Full gradient toward the target side of the next flow divider [dim] float32."""
    f = ObservationLayout.build(dim, n_bodies, privileged)["divider_normal"]
    n = np.mean([obs[s] for s in f.slices], axis=0)
    norm = float(np.linalg.norm(n))
    if norm < 1e-6:
        return np.zeros(dim, dtype=np.float32)
    a = n / np.max(np.abs(n))   # the largest per-axis command reaches the limit
    return np.clip(a, -1.0, 1.0).astype(np.float32)


POLICIES = {"zero": zero_policy, "push": push_policy}
