"""Every registered v0 id keeps its bytes: seeded trajectories hash to the recorded digests
(tests/golden/v0_digests.json, written by ``python tests/golden_digest.py --write`` at the
commit that defined them)."""

import json

import pytest

import golden_digest as gd

_RECORDED = json.loads(gd.GOLDEN.read_text())


@pytest.mark.parametrize("env_id,steps", gd.CASES)
def test_v0_single_env_bytes(env_id, steps):
    for s in gd.SEEDS:
        key = f"{env_id}|seed={s}|steps={steps}"
        assert gd.digest(env_id, s, steps) == _RECORDED[key], key


@pytest.mark.parametrize("env_id,n,steps", gd.VECTOR_CASES)
def test_v0_vector_env_bytes(env_id, n, steps):
    key = f"{env_id}|vector={n}|seed={gd.SEEDS[0]}|steps={steps}"
    assert gd.vector_digest(env_id, n, gd.SEEDS[0], steps) == _RECORDED[key], key
