"""The sweep engine's ``aggregation`` task kind: validation and equality with a direct call."""

from __future__ import annotations

import pytest

from mrinav import aggregation as ag
from mrinav.config import ConfigError
from mrinav.sweep import get_kind, run_tasks


def test_kind_is_registered_and_validates():
    k = get_kind("aggregation")
    r = k.validate({"study": "breakup", "n": 4, "flow": "extension", "mason": 0.2, "seed": 3})
    assert r["study"] == "breakup" and r["seed"] == 3 and r["B"] == ag.DEFAULTS["B"]
    th = k.validate({"study": "thermal", "count": 10, "phi": 0.01, "Gamma": 4.0, "t_tauD": 1.0})
    assert th["dim"] == 3 and th["magnetization"] == "linear"      # thermal_run's own defaults
    with pytest.raises(ConfigError, match="did you mean 'mason'"):
        k.validate({"study": "breakup", "n": 4, "flow": "shear", "masson": 0.2})
    with pytest.raises(ConfigError, match="missing mason"):
        k.validate({"study": "breakup", "n": 4, "flow": "shear"})
    with pytest.raises(ConfigError, match="study = 'sizes'"):
        k.validate({"study": "sizes", "count": 10, "phi": 0.1})
    with pytest.raises(ConfigError, match=r"phi = 0.9: allowed \(0, 0.6\]"):
        k.validate({"study": "size", "count": 10, "phi": 0.9})
    with pytest.raises(ConfigError, match="flow = 'couette'"):
        k.validate({"study": "breakup_threshold", "n": 4, "flow": "couette"})


def test_sweep_result_equals_the_direct_call(tmp_path):
    specs = [{"study": "breakup", "n": 4, "flow": "extension", "mason": mn, "seed": 0, "case": "ext"}
             for mn in (0.02, 0.5)]
    rows = run_tasks("aggregation", specs, tmp_path / "sw", serial=True, progress=False, log=None)
    assert [r["status"] for r in rows] == ["ok", "ok"]
    for spec, row in zip(specs, rows):
        config = {k: v for k, v in spec.items() if k not in ("study", "seed", "case")}
        direct = ag._jsonable(ag.breakup_run(config, 0), frozenset({"wall_s", "cpu_s"}))
        got = dict(row["result"])
        assert got.pop("case") == "ext"
        assert got == direct
    # a weak flow holds the chain, a strong one breaks it (the physics, not just plumbing)
    assert rows[0]["result"]["broken"] is False and rows[1]["result"]["broken"] is True
    again = run_tasks("aggregation", specs, tmp_path / "sw", serial=True, progress=False, log=None)
    assert [r["result"] for r in again] == [r["result"] for r in rows]     # resumed, not rerun
