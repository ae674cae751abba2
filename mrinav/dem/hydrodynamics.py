"""Sphere hydrodynamics of the aggregation engine: :mod:`mrinav.hydrodynamics`, re-exported.

The functions live one layer below the engine (they need only :mod:`mrinav.laws`), where the
agglomerate analysis and the navigation bridge import them too.
"""

from mrinav.hydrodynamics import HYDRODYNAMICS, mobility_matrix, rigid_mobility, rigid_system, rigid_velocity, skew

__all__ = ["HYDRODYNAMICS", "skew", "mobility_matrix", "rigid_system", "rigid_velocity", "rigid_mobility"]
