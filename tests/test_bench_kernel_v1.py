"""``mrinav bench env --kernel`` (mrinav.bench.kernel_v1): the v1 motion kernel's profile."""

from __future__ import annotations

import json

import numpy as np

from mrinav.bench.kernel_v1 import profile_preset
from mrinav.cli import main
from mrinav.nav import dynamics_v1 as v1


def test_kernel_profile_counts_steps_and_their_causes():
    r = profile_preset("phantom", envs=3, cycles=3, repeats=1)
    c = r["per_env_cycle"]
    assert list(c) == list(v1.COUNTER_NAMES)
    assert r["moving_env_cycles"] == 9 and r["cpu_us_per_env_cycle"] > 0
    assert c["accepted"] >= 1 and c["accepted"] >= c["piece_end"] + c["travel"]
    assert c["rejected"] >= c["rejected_first"] and c["rejected"] >= c["rejected_in_contact"]
    assert c["events"] >= c["wall_events"]


def test_kernel_profile_command(tmp_path):
    f = tmp_path / "k.json"
    assert main(["bench", "env", "--kernel", "--json", str(f), "--tasks", "phantom", "--kernel-envs", "2",
                 "--kernel-cycles", "2", "--repeats", "1"]) == 0
    res = json.loads(f.read_text())
    assert [p["preset"] for p in res["presets"]] == ["phantom"] and len(res["load_before"]) == 3
    assert main(["bench", "env", "--kernel", "--json", str(tmp_path / "x.json"), "--tasks", "nope"]) == 2
    assert not (tmp_path / "x.json").exists()


def test_finished_environments_take_no_step():
    """An environment whose bodies have all left takes no integrator step and keeps its state;
    its clock and impulse advance as for the others."""
    from mrinav.bench.kernel_v1 import _setup, _starts

    p, m, _ = _setup("phantom", None)
    pos, vel, seg, st, tm = _starts(p, 2, np.random.default_rng(1))
    st[1] = 1
    peak = np.full((2, p.dim), 0.02)
    ramp = np.full((2, p.dim), 1e-4)
    cnt = np.zeros((2, len(v1.COUNTER_NAMES)), np.int64)
    imp = np.zeros((2, p.dim))
    p1, v1_ = pos[1].copy(), vel[1].copy()
    v1.advance_cycle_v1(pos, vel, seg, st, tm, peak, ramp, p.cycle, p.tree, m.junc, p.bodies, m.phys, p.wtab, p.gvec,
                        p.mdir, m.integ, imp, cnt)
    assert cnt[0, 0] > 0 and np.all(cnt[1] == 0)
    np.testing.assert_array_equal(pos[1], p1)
    np.testing.assert_array_equal(vel[1], v1_)
    assert tm[0] == tm[1] == p.cycle.repetition_time and np.array_equal(imp[0], imp[1]) and np.all(imp[1] > 0)
