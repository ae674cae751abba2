"""Smaller hardening items: the Maxwell guard's suggestion prints 0 for round-off, a one-line
notice before a slow first compile, and the README's set-up facts."""

import importlib
import io
import sys
from pathlib import Path

import numpy as np
import pytest

from mrinav import jit
from mrinav.dem.model import maxwell_message


@pytest.mark.parametrize("g,suggested", [
    ([[0.1, 0, 0], [0, 0.2, 0], [0, 0, 0.3]], "[[-0.1, 0, 0], [0, 0, 0], [0, 0, 0.1]]"),
    ([[0.1, 0, 0], [0, 0.1, 0], [0, 0, 0.1]], "[[0, 0, 0], [0, 0, 0], [0, 0, 0]]"),
    ([[0, 0.02, 0], [0, 0, 0], [0, 0, 0]], "[[0, 0.02, 0], [0.02, 0, 0], [0, 0, 0]]"),
])
def test_maxwell_suggestion_prints_zero_for_round_off(g, suggested):
    msg = maxwell_message(g)
    assert f"did you mean {suggested} T/m?" in msg and "e-17" not in msg and "\n" not in msg


KERNEL = '''
import numba

@numba.njit(cache=True)
def slow_kernel_for_test(x):
    return x * 2.0 + 1.0
'''


def test_compile_notice_once_and_only_before_a_real_compile(tmp_path, monkeypatch):
    (tmp_path / "kmod_hardening.py").write_text(KERNEL)
    monkeypatch.syspath_prepend(str(tmp_path))
    mod = importlib.import_module("kmod_hardening")
    k = mod.slow_kernel_for_test
    sig = (jit.numba.float64,)
    monkeypatch.setitem(jit.COMPILE_SECONDS, "slow_kernel_for_test", (7, "a test kernel"))
    monkeypatch.setattr(jit, "_ANNOUNCED", set())
    assert jit.will_compile(k, sig) and jit.cache_empty(k)
    buf = io.StringIO()
    assert jit.compile_notice(k, sig, what="the test kernel", stream=buf)
    assert buf.getvalue() == "mrinav: compiling the test kernel (first use, ~7 s; cached on disk afterwards)\n"
    assert k(1.0) == 3.0
    assert not jit.will_compile(k, sig) and not jit.cache_empty(k)   # compiled in this process
    monkeypatch.setattr(jit, "_ANNOUNCED", set())
    mod = importlib.reload(mod)                             # a new dispatcher: loads from the disk cache
    assert not jit.will_compile(mod.slow_kernel_for_test, sig) and not jit.cache_empty(mod.slow_kernel_for_test)
    assert not jit.compile_notice(mod.slow_kernel_for_test, sig, stream=buf)
    monkeypatch.delitem(jit.COMPILE_SECONDS, "slow_kernel_for_test")
    assert not jit.compile_notice(k, (jit.numba.int64,), stream=buf)   # not listed as slow: silent


def test_the_swarm_task_announces_its_first_compile(monkeypatch, capsys):
    from mrinav.envs.navigate import NavigateEnv

    assert jit.COMPILE_SECONDS["navigate_step_swarm"][0] >= 5
    monkeypatch.setattr(jit, "_ANNOUNCED", set())
    monkeypatch.setattr(jit, "will_compile", lambda kernel, sig: True)   # as with an empty cache
    env = NavigateEnv("swarm_injection")
    env.reset(seed=0)
    env.step(np.zeros(env.action_space.shape, np.float32))
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.startswith("mrinav: compiling")]
    assert lines == ["mrinav: compiling the navigation kernels (first use, ~60 s; cached on disk afterwards)",
                     "mrinav: compiling the swarm step (Navigate-swarm_injection-v0) (first use, ~80 s; cached on disk "
                     "afterwards)"]


def test_simulate_announces_the_aggregation_kernels_first_compile(tmp_path, monkeypatch, capsys):
    from mrinav.commands.simulate import announce_dem_compile
    from mrinav.dem.multistep import advance_kernel

    monkeypatch.setattr(jit, "_ANNOUNCED", set())
    monkeypatch.setattr(jit, "cache_empty", lambda kernel: kernel is advance_kernel)
    announce_dem_compile()
    announce_dem_compile()                     # once per process
    announce_dem_compile("numpy")
    err = capsys.readouterr().err
    assert err == (f"mrinav: compiling the aggregation simulator's kernels (first use, ~{jit.DEM_COMPILE_SECONDS} s; "
                   "cached on disk afterwards)\n")
def test_readme_states_what_set_up_downloads_and_first_run_times():
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    setup = text[text.index("## Set-up"):text.index("## What `mrinav demo` produces")]
    assert "PyPI" in setup and "GB" in setup and "first run" in setup.lower()
    assert "swarm_injection" in setup


def test_the_aggregate_env_announces_its_first_compile(monkeypatch, capsys):
    import gymnasium as gym

    import mrinav  # noqa: F401
    from mrinav.dem.multistep import advance_kernel

    monkeypatch.setattr(jit, "_ANNOUNCED", set())
    monkeypatch.setattr(jit, "cache_empty", lambda kernel: kernel is advance_kernel)   # as with an empty cache
    gym.make("mrinav/Aggregate-v0").close()
    gym.make("mrinav/Aggregate-v0").close()    # once per process
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("mrinav: compiling")]
    assert lines == [f"mrinav: compiling the aggregation loop (first use, ~{jit.AGGREGATE_COMPILE_SECONDS} s; "
                     "cached on disk afterwards)"]


def test_the_v1_ids_announce_their_first_compile(monkeypatch, capsys):
    import gymnasium as gym

    import mrinav  # noqa: F401

    monkeypatch.setattr(jit, "_ANNOUNCED", set())
    monkeypatch.setattr(jit, "will_compile", lambda kernel, sig: True)   # as with an empty cache
    env = gym.make("mrinav/Navigate-v1")
    env.reset(seed=0)
    env.step(np.zeros(env.action_space.shape, np.float32))
    env.close()
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("mrinav: compiling")]
    assert "mrinav: compiling the v1 motion kernels (Navigate-*-v1) (first use, ~100 s; cached on disk afterwards)" \
        in lines
