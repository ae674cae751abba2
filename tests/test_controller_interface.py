"""One controller interface for the navigation and the aggregation tasks."""

from __future__ import annotations

import numpy as np
import pytest

from mrinav.config import ConfigError
from mrinav.controllers import Controller, make_controller
from mrinav.controllers.base import NotApplicable
from mrinav.controllers.aggregation import AggregateLimits, aggregate_scenario
from mrinav.controllers.nmpc import NMPCSettings


def test_aggregation_and_navigation_controllers_share_the_base():
    agg = make_controller("agg_size_law", aggregate_scenario("size"))
    nav = make_controller("pid", "phantom")
    for c in (agg, nav):
        assert isinstance(c, Controller)
        c.reset(0)
        assert c.last_action.dtype == np.float32 and not np.any(c.last_action)
        assert set(c.describe()) == {"name", "privileged", "settings", "design"}
    assert isinstance(agg.limits, AggregateLimits)
    a = agg.act(np.zeros(agg.knowledge.size_index + 1))
    assert a.dtype == np.float32 and a.shape == (agg.knowledge.n_actions,) and np.all(np.abs(a) <= 1.0)
    assert np.array_equal(agg.limits.apply([np.nan, 3.0, -0.5]), np.array([0.0, 1.0, -0.5], dtype=np.float32))
    with pytest.raises(NotApplicable):
        make_controller("pid", aggregate_scenario("size"))      # a navigation controller, an aggregation task
    with pytest.raises(NotApplicable):
        make_controller("agg_off", "phantom")


def test_nmpc_settings_are_a_validated_record():
    with pytest.raises(ConfigError, match="qp_solver"):
        make_controller("nmpc", "phantom", qp_solver="cplex")
    with pytest.raises(ConfigError, match="n_free"):
        make_controller("nmpc", "phantom", horizon=4, n_free=6)
    with pytest.raises(ConfigError, match="oracle"):
        make_controller("nmpc", "phantom", oracle=True)
    with pytest.raises(ValueError, match="lumen_margin"):
        NMPCSettings(lumen_margin=1.5)
    c = make_controller("nmpc", "phantom", model_substeps=[2, 1], time_budget=0.05)
    assert isinstance(c.settings, NMPCSettings) and c.settings.model_substeps == (2, 1)
    assert c.core.settings is c.settings and c.describe()["settings"]["time_budget"] == 0.05
