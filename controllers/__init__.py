"""Controllers of mrinav (installed as ``mrinav.controllers``).

The interface and registry are in :mod:`mrinav.controllers.base`, the baselines (zero,
constant, push, pid, lqr, push_oracle) in :mod:`mrinav.controllers.baselines`; ``nmpc`` and
``oracle`` come from :mod:`mrinav.controllers.nmpc` when that module exists. See
docs/controllers.md.
"""

from .base import (LAZY_MODULES, PRIVILEGED_NAMES, BodyView, CommandLimits, Controller, ControllerProtocol,
                   NoSettings, PriorKnowledge, controller_names, controller_source, get_factory, is_privileged,
                   make_controller, read_observation, register_controller, unregister_controller)

__all__ = ["Controller", "ControllerProtocol", "CommandLimits", "PriorKnowledge", "BodyView", "NoSettings",
           "read_observation", "register_controller", "unregister_controller", "make_controller", "controller_names",
           "get_factory", "controller_source",
           "is_privileged", "LAZY_MODULES", "PRIVILEGED_NAMES"]
