"""Gymnasium environments of mrinav (installed as ``mrinav.envs``).

:class:`ObservationLayout` (:mod:`.layout`) names the navigation observation's fields
(slices, units, privileged fields); ``env.observation_layout`` (also
``env.metadata["observation_layout"]``, through gymnasium's wrappers) is an environment's,
:func:`layout_of` an id's without building the environment.
"""

from .layout import INFO_FIELDS, OBSERVABLE_INFO, ObservationField, ObservationLayout

__all__ = ["ObservationLayout", "ObservationField", "INFO_FIELDS", "OBSERVABLE_INFO", "layout_of"]


def __getattr__(name):
    if name == "layout_of":     # with the environments (gymnasium), on first use
        from .navigate import layout_of

        return layout_of
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
