"""Every registered env id: a bad action (wrong shape, non-numeric dtype, non-finite) is a
one-line ValueError naming the expected shape, raised before any state changes (the
episode continues exactly as if the call had not been made); unknown reset options are
refused. Property-based (hypothesis) over action and option inputs."""

import gymnasium as gym
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import mrinav  # noqa: F401  (registers the ids)
from mrinav.envs.sb3 import NavigateSB3VecEnv

IDS = sorted(k for k in gym.registry if k.startswith("mrinav/"))
FAST = settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture],
                derandomize=True)


def _bad_actions(shape):
    n = int(np.prod(shape))
    return [np.zeros(n + 1, np.float32), np.zeros((1, *shape), np.float32), np.float32(0.2), np.zeros((n, n + 1)),
            np.array(["a"] * n), np.zeros(shape, np.complex128), np.zeros(shape, bool), None, [[0.1], [0.2, 0.3]],
            np.full(shape, np.nan), np.full(shape, -np.inf)]


def _run(env, actions, seed=7):
    out = []
    o, _ = env.reset(seed=seed)
    out.append(np.asarray(o).tobytes())
    for a in actions:
        o, r, term, trunc, info = env.step(a)
        out.append(np.asarray(o).tobytes() + np.float64(r).tobytes())
        if term or trunc:
            break
    return out


@pytest.mark.parametrize("env_id", IDS)
def test_bad_actions_are_one_line_errors_and_change_nothing(env_id):
    env = gym.make(env_id)
    shape = env.action_space.shape
    rng = np.random.default_rng(0)
    acts = [rng.uniform(-1, 1, shape).astype(np.float32) for _ in range(6)]
    ref = _run(gym.make(env_id), acts)
    got = []
    o, _ = env.reset(seed=7)
    got.append(np.asarray(o).tobytes())
    for i, a in enumerate(acts):
        if i == 2:
            for bad in _bad_actions(shape):
                with pytest.raises(ValueError) as err:
                    env.step(bad)
                msg = str(err.value)
                assert "\n" not in msg, msg
                assert (f"shape {shape}" in msg or "not finite" in msg), msg
        o, r, term, trunc, _ = env.step(a)
        got.append(np.asarray(o).tobytes() + np.float64(r).tobytes())
        if term or trunc:
            break
    assert got == ref


@pytest.mark.parametrize("env_id", IDS)
def test_unknown_reset_options_are_refused(env_id):
    env = gym.make(env_id)
    for bad in ({"no_such_option": 1}, {"seed": 3}, ["target"]):
        with pytest.raises(ValueError) as err:
            env.reset(seed=0, options=bad)
        assert "\n" not in str(err.value) and ".reset" in str(err.value)
    env.reset(seed=0, options={})
    env.reset(seed=0, options=None)


def test_aggregate_wrong_length_action_does_not_advance_time():
    env = gym.make("mrinav/Aggregate-v0").unwrapped
    env.reset(seed=0)
    for _ in range(3):
        env.step(np.zeros(env.action_space.shape, np.float32))
    t, steps, pos = env.state.t, env.steps, env.state.positions.copy()
    for bad in (np.zeros(env.action_space.shape[0] + 2), np.zeros((2, 2)), 0.5):
        with pytest.raises(ValueError, match=rf"expected shape \({env.action_space.shape[0]},\)"):
            env.step(bad)
    assert (env.state.t, env.steps) == (t, steps) and np.array_equal(env.state.positions, pos)


def test_vector_and_sb3_envs_check_the_batch_shape():
    venv = gym.make_vec("mrinav/Navigate-v0", num_envs=3, vectorization_mode="vector_entry_point")
    venv.reset(seed=0)
    for bad in (np.zeros((2, 2)), np.zeros(6), np.zeros((3, 3)), np.zeros((3, 2), complex)):
        with pytest.raises(ValueError, match=r"^Navigate-v0 \(vector\)\.step: .*(expected shape \(3, 2\)|dtype)"):
            venv.step(bad)
    assert (venv.unwrapped.steps == 0).all()
    sb = NavigateSB3VecEnv(3)
    sb.reset()
    for bad in (np.zeros((2, 2)), np.zeros(6), np.zeros((3, 3))):
        with pytest.raises(ValueError, match=r"^NavigateSB3VecEnv\.step_async: .*expected shape \(3, 2\)"):
            sb.step(bad)


# ------------------------------------------------------------------------------------------
# property-based: any array handed to step is either a valid action or refused cleanly
# ------------------------------------------------------------------------------------------

_DTYPES = st.sampled_from([np.float32, np.float64, np.int64, np.int8, np.bool_, np.complex64, np.uint8])


def _arrays(shape):
    shapes = st.one_of(st.just(shape), hnp.array_shapes(min_dims=0, max_dims=3, min_side=0, max_side=4))
    return _DTYPES.flatmap(lambda dt: shapes.flatmap(lambda sh: hnp.arrays(dt, sh)))


@pytest.fixture(scope="module")
def envs():
    return {i: (gym.make(i), gym.make(i)) for i in IDS}


@pytest.mark.parametrize("env_id", IDS)
def test_property_any_action_input(env_id, envs):
    env, twin = envs[env_id]
    shape = env.action_space.shape
    env.reset(seed=1)
    twin.reset(seed=1)
    state = {"done": False}

    @FAST
    @given(a=_arrays(shape))
    def check(a):
        if state["done"]:
            env.reset(seed=1)
            twin.reset(seed=1)
            state["done"] = False
        valid = a.shape == shape and a.dtype.kind in "fiu" and bool(np.isfinite(a.astype(np.float64)).all())
        if valid:
            o1, r1, t1, u1, _ = env.step(a)
            o2, r2, t2, u2, _ = twin.step(np.asarray(a, np.float64))
        else:
            with pytest.raises(ValueError) as err:
                env.step(a)
            assert "\n" not in str(err.value)
            z = np.zeros(shape, np.float32)
            o1, r1, t1, u1, _ = env.step(z)
            o2, r2, t2, u2, _ = twin.step(z)
        assert np.array_equal(o1, o2) and r1 == r2
        state["done"] = bool(t1 or u1)

    check()


_OPTION_VALUES = st.one_of(
    st.none(), st.booleans(), st.integers(-5, 40), st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8), st.lists(st.floats(-2, 2) | st.just(float("nan")), max_size=6),
    st.lists(st.lists(st.floats(-2, 2), min_size=1, max_size=3), max_size=5),
    st.sampled_from(["agglomerate_300um", "bead_200nm", "no_such_body"]),
    st.dictionaries(st.sampled_from(["hydrodynamic_radius", "solid_volume", "x"]), st.floats(-1, 1), max_size=2))


@pytest.mark.parametrize("env_id", IDS)
def test_property_any_reset_options(env_id, envs):
    """Any ``options`` dict: unknown keys are refused; known keys with any value either reset
    the env (a finite observation) or raise a one-line ValueError naming the option."""
    env, _ = envs[env_id]
    known = ["target", "start_offset", "body"] if "Navigate" in env_id else []
    keys = st.sampled_from(known) | st.text(alphabet="abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=12) \
        if known else st.text(alphabet="abcdefghijklmnopqrstuvwxyz_", min_size=1, max_size=12)

    @FAST
    @given(opts=st.dictionaries(keys, _OPTION_VALUES, min_size=1, max_size=3))
    def check(opts):
        try:
            obs, info = env.reset(seed=0, options=opts)
        except ValueError as err:
            msg = str(err)
            assert "\n" not in msg and ".reset" in msg, msg
            if not set(opts) <= set(known):
                assert "reset option" in msg
        else:
            assert set(opts) <= set(known) and np.isfinite(obs).all()

    check()
