"""The registry of force terms (mrinav.dem.terms): every term has its twin, its kernel, a scene
switch and a plan rule, and its two forms agree when it runs alone."""

import importlib
import inspect

import numpy as np
import pytest

from mrinav.dem import Flow, Physics, State, Walls, compute_forces, terms
from mrinav.dem.scene import ForcesSpec, load_scene


def _resolve(ref: str):
    module, _, name = ref.partition(":")
    return getattr(importlib.import_module(module), name)


@pytest.mark.parametrize("name", terms.TERMS)
def test_every_term_has_its_twin_kernel_switch_and_plan_rule(name):
    t = terms.REGISTRY[name]
    assert t.name == name and t.kind in terms.KINDS
    assert callable(_resolve(t.reference)), t.reference
    kernel = _resolve(t.kernel)
    py = getattr(getattr(kernel, "serial", kernel), "py_func", kernel)
    assert t.switch in inspect.signature(py).parameters, (t.kernel, t.switch)
    assert name in ForcesSpec.model_fields, f"scene forces.{name} switch missing"
    assert set(t.needs) <= set(terms.NEEDS)


def test_the_force_twins_cover_the_registry():
    from mrinav.dem import forces_ref

    assert set(forces_ref.TWINS) == set(terms.TERMS) - terms.names(kinds=("noise",))
    assert terms.PAIR_TERMS == {"dipole", "vdw", "contact_normal", "contact_tangential"}
    assert terms.MOBILITY_TERMS == {"drag", "brownian"}
    assert terms.POTENTIAL_TERMS == ("field", "dipole", "contact_normal", "wall", "gravity", "vdw")
    assert terms.ordered({"vdw", "field"}) == ("field", "vdw")
    sw = terms.switches({"dipole"})
    assert sw.dipole and not sw.vdw and sw == terms.switches(frozenset({"dipole"}))


def test_a_malformed_term_is_refused():
    rule = terms.REGISTRY["drag"].plan
    with pytest.raises(ValueError, match="Term.kind = 'magic'"):
        terms.Term("x", "magic", set(), False, "", "", "", rule)
    with pytest.raises(ValueError, match="Term.needs"):
        terms.Term("x", "pair", {"spin"}, False, "", "", "", rule)


def test_plan_rules_answer_for_a_scene():
    from mrinav.dem.plan import make_plan

    plan = make_plan(load_scene("chains-80"))
    for name in terms.TERMS:
        d = [x for x in plan.decisions if x.name == f"term:{name}"]
        assert len(d) == 1 and isinstance(d[0].reason, str), name
        assert d[0].value == (name in plan.terms)


def _state(n=12, seed=3):
    rng = np.random.default_rng(seed)
    a = 2e-7
    pos = (rng.random((n, 3)) - 0.5) * 1.2e-6
    s = State.at_rest(pos)
    s.velocities = rng.normal(size=(n, 3)) * 1e-3
    s.omegas = rng.normal(size=(n, 3)) * 1e3
    return s, a


@pytest.mark.parametrize("name", sorted(set(terms.TERMS) - terms.names(kinds=("noise",))))
def test_each_term_alone_kernel_equals_twin(name):
    from mrinav.constants import MAGNETITE
    from mrinav.dem import Particles

    s, a = _state()
    p = Particles.from_material(np.full(s.n, a), MAGNETITE)
    ph = Physics(B0=(0.01, 0.02, 0.005), gradient=np.diag([0.2, -0.1, -0.1]), walls=Walls("pipe", 1.4e-6),
                 flow=Flow("poiseuille", 0.01, 1.4e-6), gravity=(0, -9.8, 0), friction=0.3,
                 magnetization="linear", terms={name})
    ref = compute_forces(s, p, ph, backend="numpy", energies=True)
    fast = compute_forces(s, p, ph, backend="numba", energies=True)
    scale_f = max(np.abs(ref.force).max(), 1e-300)
    scale_t = max(np.abs(ref.torque).max(), 1e-300)
    np.testing.assert_allclose(fast.force, ref.force, rtol=0, atol=1e-10 * scale_f)
    np.testing.assert_allclose(fast.torque, ref.torque, rtol=0, atol=1e-10 * scale_t)
    assert set(ref.energies) == set(fast.energies) == ({name} & set(terms.POTENTIAL_TERMS))
    for k, e in ref.energies.items():
        assert fast.energies[k] == pytest.approx(e, rel=1e-9, abs=1e-300)


def test_the_compiled_loop_refuses_a_term_it_does_not_compute(monkeypatch):
    from mrinav.dem import multistep
    from mrinav.dem.simulate import prepare

    pr = prepare("three-particles")
    assert multistep.LOOP_TERMS <= set(terms.TERMS)
    assert multistep.unsupported("overdamped", pr.particles, pr.plan.physics) is None
    monkeypatch.setattr(multistep, "LOOP_TERMS", multistep.LOOP_TERMS - {"vdw"})
    why = multistep.unsupported("overdamped", pr.particles, pr.plan.physics.with_terms({"vdw", "drag"}))
    assert why is not None and "vdw" in why
