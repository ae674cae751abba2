"""The DEM engine keeps its bytes: forces of both backends, seeded integrator runs, the
compiled loop and ``mrinav simulate`` hash to the digests recorded in
tests/golden/dem_digests.json (written by ``python tests/dem_digest.py --write`` at the
commit that defined them)."""

import json

import pytest

import dem_digest as dd

_RECORDED = json.loads(dd.GOLDEN.read_text())


@pytest.mark.parametrize("part", ["plan_digests", "force_digests", "step_digests", "multistep_digests", "simulate_digests"])
def test_dem_digests_unchanged(part):
    got = getattr(dd, part)()
    assert got, part
    bad = sorted(k for k, v in got.items() if _RECORDED.get(k) != v)
    assert not bad, f"{len(bad)} of {len(got)} digests differ, e.g. {bad[:5]}"
