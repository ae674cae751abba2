"""Gymnasium environments of mrinav (installed as ``mrinav.envs``).

:class:`ObservationLayout` (:mod:`.layout`) names the navigation observation's fields
(slices, units, privileged fields); ``env.observation_layout`` is an environment's.
"""

from .layout import INFO_FIELDS, OBSERVABLE_INFO, ObservationField, ObservationLayout

__all__ = ["ObservationLayout", "ObservationField", "INFO_FIELDS", "OBSERVABLE_INFO"]
