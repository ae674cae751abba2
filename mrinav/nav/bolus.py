"""A bolus at the inlet: flow-weighted entry positions and outlet fractions with confidence
intervals.

**Entry positions** (:func:`inlet_offsets`). Bodies carried in by the flow cross the inlet
plane at a rate proportional to the local axial speed, so the entry positions of a bolus
that fills the inlet have density ``∝ u(x)`` over the part of the cross-section a body
centre can reach (within ``R − a_h`` of the axis). Per cross-section, in units of the
free radius ``c R`` (``c = 1 − a_h/R``), the returned offsets are:

- 3-D round tube: the disc ``ρ ≤ 1`` with density ``∝ 1 − c²ρ²`` (times ``ρ dρ dφ``); the
  squared radius has the closed-form inverse CDF
  ``x = (1 − √(1 − 2U(c² − c⁴/2)))/c²``, the angle is uniform;
- 2-D round tube (the tree is the mid-plane of a planar phantom of tubes): the lateral
  offset ``η`` in ``[−1, 1]`` with the marginal of the tube profile over the chord of the
  free disc, ``∝ s(1 − y²) − s³/3``, ``y = cη``, ``s = √(c² − y²)`` (``∝ (1 − y²)^{3/2}`` at
  ``c = 1``, the same integral the flow divider uses, :func:`mrinav.nav.vessels.divider_fraction`);
- 2-D slit (``channel``): ``∝ 1 − c²η²``.

The 2-D densities are inverted numerically (the CDF tabulated on 4097 points by Simpson's
rule and interpolated; error below 1e-6 of the unit interval: the density has a square-root edge for a_h > 0). The weight is the fluid's
speed at the body centre; a finite body lags the fluid by Faxén's correction and the wall
factor, which do not change the positions, only the times.

**Outlet fractions** (:func:`outlet_fractions`): per leaf the count, the fraction of the
bolus, its Wilson score interval (:func:`mrinav.stats.wilson_interval`) and the share of
the inlet flow that leaves through that leaf (:func:`flow_split`), which a neutral bolus of
small bodies follows.
"""

from __future__ import annotations

import math

import numpy as np

from mrinav.config import ConfigError
from mrinav.nav import vessels

#: Grid of the tabulated 2-D inverse CDFs (odd, for Simpson's rule).
CDF_POINTS = 4097


def _free_fraction(tree: vessels.VesselTree, body_radius: float) -> float:
    r = float(tree.radii[tree.root])
    if not (math.isfinite(body_radius) and 0.0 <= body_radius < r):
        raise ConfigError(f"body radius = {body_radius!r} m: allowed range [0, {r:g}) (the root's lumen radius)")
    return 1.0 - body_radius / r


def entry_density(tree: vessels.VesselTree, eta, body_radius: float = 0.0) -> np.ndarray:
    """Unnormalised density of 2-D entry offsets ``eta`` [-] (fraction of the free radius)."""
    c = _free_fraction(tree, body_radius)
    y = c * np.clip(np.asarray(eta, dtype=float), -1.0, 1.0)
    if tree.cross_section == "pipe":
        s = np.sqrt(np.maximum(c * c - y * y, 0.0))
        return s * (1.0 - y * y) - s**3 / 3.0
    if tree.cross_section == "channel":
        return 1.0 - y * y
    raise ConfigError(f"cross_section = {tree.cross_section!r}: bolus entry positions need 'pipe' or 'channel'")


def _cdf_2d(tree, body_radius):
    eta = np.linspace(-1.0, 1.0, CDF_POINTS)
    f = entry_density(tree, eta, body_radius)
    h = eta[1] - eta[0]
    # cumulative Simpson on pairs of intervals, trapezoid for the odd midpoints
    cum = np.zeros_like(eta)
    cum[1:] = np.cumsum(0.5 * h * (f[1:] + f[:-1]))
    even = np.arange(2, CDF_POINTS, 2)
    cum[even] = np.cumsum(h / 3.0 * (f[even - 2] + 4.0 * f[even - 1] + f[even]))
    cum[1::2] = cum[0:-1:2] + (h / 12.0) * (5.0 * f[0:-1:2] + 8.0 * f[1::2] - f[2::2])
    return eta, cum / cum[-1]


def inlet_offsets(tree: vessels.VesselTree, n: int, rng: np.random.Generator, body_radius: float = 0.0) -> np.ndarray:
    """``n`` flow-weighted entry offsets [n, dim − 1] in units of the free radius ``R − a_h``
    (the environments' ``start_offset`` convention, in the root's lateral basis)."""
    if not isinstance(n, (int, np.integer)) or n < 1:
        raise ConfigError(f"n = {n!r}: allowed an integer >= 1")
    c = _free_fraction(tree, body_radius)
    if tree.cross_section not in ("pipe", "channel"):
        raise ConfigError(f"cross_section = {tree.cross_section!r}: bolus entry positions need 'pipe' or 'channel'")
    if tree.dim == 3:
        u = rng.random(n)
        phi = 2.0 * math.pi * rng.random(n)
        x = (1.0 - np.sqrt(1.0 - 2.0 * u * (c * c - c**4 / 2.0))) / (c * c)      # ρ² in free-radius units
        rho = np.sqrt(np.clip(x, 0.0, 1.0))
        return np.stack([rho * np.cos(phi), rho * np.sin(phi)], axis=1)
    eta, cdf = _cdf_2d(tree, body_radius)
    return np.interp(rng.random(n), cdf, eta)[:, None]


def flow_split(tree: vessels.VesselTree, flow: vessels.NetworkFlow) -> dict[int, float]:
    """Share of the inlet flow leaving through each leaf ``{leaf segment: share}``."""
    q0 = float(flow.flows[tree.root])
    return {int(s): float(flow.flows[s]) / q0 for s in tree.leaves}


def outlet_fractions(outcome: np.ndarray, leaves, confidence: float = 0.95) -> dict:
    """Fractions of a bolus per outcome: ``outcome [n]`` holds the leaf segment a body left
    through, or −1 for a body still in the tree at the end. Returns ``{"n", "per_outlet":
    {leaf: {"count", "fraction", "ci"}}, "unresolved": {"count", "fraction", "ci"}}``
    (Wilson score intervals at ``confidence``)."""
    from mrinav.stats import wilson_interval

    out = np.asarray(outcome, dtype=np.int64)
    n = int(out.size)

    def cell(k):
        lo, hi = wilson_interval(int(k), n, confidence=confidence)
        return {"count": int(k), "fraction": k / n if n else 0.0, "ci": [lo, hi]}

    return {"n": n, "confidence": confidence,
            "per_outlet": {int(s): cell(int(np.sum(out == s))) for s in leaves},
            "unresolved": cell(int(np.sum(out < 0)))}
