"""Digests of the DEM engine's results (the bytes a behaviour-neutral change of the engine keeps).

``python tests/dem_digest.py --write`` records them in ``tests/golden/dem_digests.json``;
``python tests/dem_digest.py --check`` recomputes them and lists the keys that differ
(``tests/test_dem_bytes.py`` checks the force digests, the cheap part, in the suite).

A digest is the SHA-256 of the float64/int64/bool bytes of a result:

- ``forces|...``: :func:`mrinav.dem.compute_forces` (both backends, ``per_term`` and
  ``energies`` on; then again with the returned contact history) over shipped scenes ×
  term sets × moment laws × flows, on a compressed, moving state (contacts, walls, slip);
- ``step|...``: seeded runs of every integrator (both backends where they run);
- ``multistep|...``: the compiled loop (:class:`mrinav.dem.multistep.MultiStep`);
- ``plan|...``: :func:`mrinav.dem.plan.make_plan` of scenes built to trigger each decision
  (its JSON record, or the refusal's message);
- ``simulate|...``: ``mrinav simulate`` of a small preset (trajectory arrays and the plan).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

GOLDEN = Path(__file__).parent / "golden" / "dem_digests.json"

ALL = ("field", "dipole", "contact_normal", "contact_tangential", "wall", "drag", "gravity", "vdw")
SCENES = ("three-particles", "chains-80", "chains-3d", "agglomerate-transport", "size-regulation")


def _feed(h, x):
    if x is None:
        h.update(b"None")
    elif isinstance(x, dict):
        for k in sorted(x):
            h.update(str(k).encode())
            _feed(h, x[k])
    elif isinstance(x, (tuple, list)):
        h.update(b"(")
        for v in x:
            _feed(h, v)
        h.update(b")")
    elif isinstance(x, (bool, np.bool_)):
        h.update(b"T" if x else b"F")
    elif isinstance(x, (int, np.integer)):
        h.update(np.int64(x).tobytes())
    elif isinstance(x, (float, np.floating)):
        h.update(np.float64(x).tobytes())
    elif isinstance(x, str):
        h.update(x.encode())
    else:
        a = np.ascontiguousarray(np.asarray(x))
        h.update(str(a.dtype).encode() + str(a.shape).encode())
        h.update(a.tobytes())


def _hash(*xs) -> str:
    h = hashlib.sha256()
    for x in xs:
        _feed(h, x)
    return h.hexdigest()


def _result(r):
    c = r.contacts
    return (r.force, r.torque, r.moments, r.per_term, r.energies,
            None if c is None else (c.pairs, c.zeta, c.wall_zeta), r.slip, r.wall_slip, r.max_overlap)


def _state(pr, seed=0, squeeze=0.93):
    """A moving state with contacts: the prepared positions pulled toward their centroid."""
    from mrinav.dem import State

    rng = np.random.default_rng(seed)
    x = np.asarray(pr.positions, dtype=float)
    c = x.mean(axis=0)
    x = c + squeeze * (x - c)
    if pr.particles.n == 3:
        a = pr.particles.radius[0]
        x = np.array([[0.0, 0.0, 0.0], [2 * a * 0.99, 0.3 * a, 0.0], [4 * a * 0.99, 0.0, 0.0]])
    st = State.at_rest(x)
    a = float(np.mean(pr.particles.radius))
    st.velocities = 1e-3 * rng.standard_normal(st.positions.shape)
    st.omegas = 1e-3 / a * rng.standard_normal(st.positions.shape)
    if pr.scene.dim == 2:
        st.positions[:, 2] = 0.0
        st.velocities[:, 2] = 0.0
        st.omegas[:, :2] = 0.0
    return st


def _variants(ph):
    g = np.array([[0.0, 0.3, 0.0], [0.3, 0.0, 0.0], [0.0, 0.0, 0.0]])
    yield "plan", ph
    yield "all", ph.with_terms(ALL)
    for t in ALL:
        yield f"only-{t}", ph.with_terms({t})
    yield "all-grad", ph.with_terms(ALL).replace(gradient=g, B0=np.array([2.0, 1.0, 0.0]))
    yield "all-linear-grad", ph.with_terms(ALL).replace(gradient=g, magnetization="linear")
    yield "all-mutual", ph.with_terms(ALL).replace(magnetization="mutual")
    yield "all-friction", ph.with_terms(ALL).replace(friction=0.3, dipole_cutoff=8 * 1e-6,
                                                     vdw_cutoff=1e-6)
    yield "all-gravity", ph.with_terms(ALL).replace(gravity=(0.0, -9.81, 0.0))
    fl = ph.flow
    from dataclasses import replace
    yield "all-shear", ph.with_terms(ALL).replace(flow=replace(fl, kind="shear", rate=50.0))
    yield "all-extension", ph.with_terms(ALL).replace(flow=replace(fl, kind="extension", rate=50.0))
    if fl.kind != "none":
        yield "all-pulsatile", ph.with_terms(ALL).replace(
            flow=replace(fl, pulsatile_amplitude=0.3, pulsatile_frequency=1e4))


def force_digests(scenes=SCENES) -> dict:
    from mrinav.dem import compute_forces
    from mrinav.dem.simulate import prepare

    out = {}
    for s in scenes:
        pr = prepare(s)
        st0 = _state(pr)
        st0.t = 3e-5
        for name, ph in _variants(pr.plan.physics):
            for backend in ("numba", "numpy"):
                for damping in (True, False):
                    st = st0.copy()
                    r1 = compute_forces(st, pr.particles, ph, backend=backend, per_term=True,
                                        energies=True, damping=damping)
                    st.contacts = r1.contacts
                    st.moments = r1.moments
                    r2 = compute_forces(st, pr.particles, ph, backend=backend, damping=damping)
                    out[f"forces|{s}|{name}|{backend}|damping={damping}"] = _hash(_result(r1), _result(r2))
    return out


def _run_python(method, backend, st, particles, ph, dt, steps, seed):
    from mrinav.dem.integrators import make_integrator

    it = make_integrator(method, backend=backend)
    rng = np.random.default_rng(seed)
    traj = []
    for _ in range(steps):
        st = it.step(st, particles, ph, dt, rng)
        traj.append(st.positions)
    return st, traj


def _state_hash(st):
    c = st.contacts
    return (st.t, st.positions, st.velocities, st.omegas, st.moments, c.pairs, c.zeta, c.wall_zeta)


STEP_CASES = [
    # (scene, method, extra terms, changes, dt (None: plan's), steps, backends)
    ("three-particles", "overdamped", {"field", "contact_tangential", "brownian"}, {"friction": None}, None, 300, ("numba", "numpy")),
    ("three-particles", "newton_euler", {"field", "contact_tangential", "brownian"}, {"friction": 0.3}, 1e-11, 300, ("numba", "numpy")),
    ("three-particles", "drag_exact", {"field", "contact_tangential"}, {"friction": 0.3}, 2e-11, 300, ("numba", "numpy")),
    ("three-particles", "overdamped_inertial", {"field", "contact_tangential"}, {}, None, 200, ("numba",)),
    ("three-particles", "overdamped_implicit", {"field", "brownian"}, {}, None, 100, ("numba",)),
    ("three-particles", "rigid_overdamped", {"field"}, {}, None, 200, ("numba",)),
    ("three-particles", "overdamped", {"field"}, {"magnetization": "mutual"}, None, 100, ("numba", "numpy")),
    ("chains-80", "overdamped", set(), {}, None, 150, ("numba",)),
    ("chains-80", "newton_euler", {"contact_tangential"}, {}, 2e-11, 100, ("numba",)),
    ("chains-3d", "overdamped", set(), {}, None, 60, ("numba",)),
    ("size-regulation", "overdamped", set(), {}, None, 200, ("numba",)),
    ("agglomerate-transport", "rigid_overdamped", set(), {}, None, 30, ("numba",)),
    ("agglomerate-transport", "overdamped", set(), {}, 1e-7, 30, ("numba",)),
]

MULTISTEP_CASES = [
    ("three-particles", "overdamped", {"field", "contact_tangential", "brownian", "drag"}, {"friction": None}, None, 800),
    ("three-particles", "drag_exact", {"field", "contact_tangential", "drag"}, {"friction": 0.3}, 2e-11, 600),
    ("three-particles", "newton_euler", {"field", "contact_tangential", "brownian", "drag"}, {"friction": 0.3}, 1e-11, 600),
    ("three-particles", "overdamped", set(), {}, None, 500),
    ("chains-80", "overdamped", set(), {}, None, 150),
    ("chains-80", "newton_euler", {"contact_tangential", "field", "gravity"}, {"gravity": (0.0, -9.81, 0.0)}, 2e-11, 100),
    ("size-regulation", "overdamped", set(), {}, None, 300),
    ("size-regulation", "overdamped", {"vdw", "gravity"}, {"gravity": (0.0, -9.81, 0.0)}, None, 100),
]


def _case_physics(pr, extra, changes, grad=True):
    ph = pr.plan.physics.with_terms(set(pr.plan.physics.terms) | set(extra))
    if grad:
        g = np.array([[0.0, 0.3, 0.0], [0.3, 0.0, 0.0], [0.0, 0.0, 0.0]])
        ph = ph.replace(gradient=g, B0=np.array([2.0, 1.0, 0.0]))
    return ph.replace(**changes) if changes else ph


def step_digests() -> dict:
    from mrinav.dem import State
    from mrinav.dem.simulate import prepare

    out = {}
    for i, (s, method, extra, changes, dt, steps, backends) in enumerate(STEP_CASES):
        pr = prepare(s)
        ph = _case_physics(pr, extra, changes, grad=s == "three-particles")
        st0 = _state(pr, squeeze=1.0) if s == "three-particles" else State.at_rest(pr.positions)
        dt = pr.plan.dt if dt is None else dt
        for b in backends:
            st, traj = _run_python(method, b, st0, pr.particles, ph, dt, steps, i)
            out[f"step|{i}|{s}|{method}|{b}"] = _hash(_state_hash(st), traj)
    return out


def multistep_digests() -> dict:
    from mrinav.dem import State
    from mrinav.dem.multistep import MultiStep
    from mrinav.dem.simulate import prepare

    out = {}
    for i, (s, method, extra, changes, dt, steps) in enumerate(MULTISTEP_CASES):
        pr = prepare(s)
        ph = _case_physics(pr, extra, changes, grad=s == "three-particles")
        st0 = _state(pr, squeeze=1.0) if s == "three-particles" else State.at_rest(pr.positions)
        dt = pr.plan.dt if dt is None else dt
        ms = MultiStep(method, pr.particles, ph)
        rng = np.random.default_rng(i)
        res = []
        st = st0
        for chunk in (steps // 2, steps - steps // 2):
            if ms.brownian:
                ms.draw_noise(rng, chunk)
            st, status, ov, taken = ms.advance(st, chunk, dt)
            res.append((_state_hash(st), status, ov, taken))
        # a commanded field per call, as the aggregation env passes it
        b0 = np.array([0.0, 1.5, 0.0])
        g = np.array([[0.1, 0.0, 0.0], [0.0, -0.1, 0.0], [0.0, 0.0, 0.0]])
        if ms.brownian:
            ms.draw_noise(rng, 50)
        st, status, ov, taken = ms.advance(st, 50, dt, b0, g)
        res.append((_state_hash(st), status, ov, taken))
        out[f"multistep|{i}|{s}|{method}"] = _hash(res)
    return out


_BASE = {"dim": 2, "t_end": "10 us", "particles": {"count": 20, "radius": "200 nm"},
         "placement": {"size": ["10 um", "10 um", 0]}, "field": {"B0": ["3 T", 0, 0]}}
_G = [[0, "0.1 T/m", 0], ["0.1 T/m", 0, 0], [0, 0, 0]]
PLAN_VARIANTS = {
    "base": {}, "mutual": {"field": {"B0": ["20 mT", 0, 0]}},
    "linear": {"field": {"B0": ["20 mT", 0, 0]}, "particles": {"material": {"relative_permeability": 1.001}}},
    "gradient": {"field": {"B0": ["3 T", 0, 0], "gradient": _G}}, "no-field": {"field": {"B0": [0, 0, 0]}},
    "single": {"particles": {"count": 1}}, "walls": {"walls": {"kind": "channel", "width": "12 um"}},
    "heavy": {"particles": {"count": 2, "radius": "5 um"}, "field": {"B0": ["1 mT", 0, 0]}},
    "no-hamaker": {"forces": {"hamaker_scale": 0.0}},
    "brownian": {"particles": {"radius": "10 nm"}, "field": {"B0": ["5 mT", 0, 0]}},
    "large": {"particles": {"count": 4, "radius": "20 um"}},
    "cutoff": {"forces": {"dipole_cutoff": 6}},
    "big": {"dim": 3, "particles": {"count": 2500, "radius": "200 nm"}, "placement": {"size": ["20 um", "20 um", "20 um"]}},
    "overlap": {"forces": {"max_overlap": 0.03}}, "hertz": {"forces": {"contact_stiffness_scale": 1.0}},
    "forced": {"forces": {"vdw": "off", "gravity": "on"}, "integrator": {"dt": "1 ns"}},
    "drag-off": {"forces": {"drag": "off"}}, "budget": {"integrator": {"max_steps": 10}},
    "frictionless": {"forces": {"friction": 0.0}}, "friction": {"forces": {"friction": 0.3}},
    "all-on": {"forces": {t: "on" for t in ALL + ("brownian",)}},
    "newton-euler": {"integrator": {"kind": "newton_euler"}},
    "flow": {"walls": {"kind": "channel", "width": "12 um"},
             "flow": {"kind": "poiseuille", "mean_speed": "1 mm/s", "pulsatile_amplitude": 0.2,
                      "pulsatile_frequency": "1 Hz"}},
    "soft-refused": {"forces": {"contact_stiffness_scale": 1e-9}},
}


def plan_digests() -> dict:
    from mrinav.config import ConfigError, _deep_merge
    from mrinav.dem.plan import make_plan
    from mrinav.dem.scene import load_scene

    def one(scene, **kw):
        try:
            return json.dumps(make_plan(scene, **kw).to_dict(), sort_keys=True)
        except (ConfigError, ValueError) as err:
            return f"{type(err).__name__}: {err}"

    out = {}
    for name, over in PLAN_VARIANTS.items():
        try:
            sc = load_scene(_deep_merge(_BASE, over))
        except (ConfigError, ValueError) as err:
            out[f"plan|{name}"] = _hash(f"{type(err).__name__}: {err}")
            continue
        out[f"plan|{name}"] = _hash(one(sc))
        out[f"plan|{name}|tolerance=0.05"] = _hash(one(sc, tolerance=0.05))
    for s in SCENES:
        out[f"plan|{s}"] = _hash(one(load_scene(s)))
        out[f"plan|{s}|tolerance=0.05"] = _hash(one(load_scene(s), tolerance=0.05))
    return out


def simulate_digests() -> dict:
    import subprocess

    out = {}
    with tempfile.TemporaryDirectory() as d:
        cmd = [sys.executable, "-c", "import sys; from mrinav.cli import main; sys.exit(main())", "simulate", "three-particles", "--out", d, "--t-end", "3 us",
               "--no-pictures", "--no-progress"]
        subprocess.run(cmd, check=True, capture_output=True)
        z = np.load(Path(d) / "trajectory.npz")
        arrays = {k: z[k] for k in sorted(z.files)}
        summ = json.loads((Path(d) / "summary.json").read_text())
        out["simulate|three-particles|3us|trajectory"] = _hash(arrays)
        out["simulate|three-particles|3us|plan"] = _hash(json.dumps(summ.get("plan"), sort_keys=True))
    return out


def compute_all() -> dict:
    out = {}
    out.update(plan_digests())
    out.update(force_digests())
    out.update(step_digests())
    out.update(multistep_digests())
    out.update(simulate_digests())
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--write", action="store_true", help="record the digests (only on the commit that defines them)")
    ap.add_argument("--check", action="store_true", help="compare with the recorded digests")
    args = ap.parse_args()
    d = compute_all()
    if args.write:
        GOLDEN.parent.mkdir(exist_ok=True)
        GOLDEN.write_text(json.dumps(d, indent=1, sort_keys=True) + "\n")
    if args.check:
        rec = json.loads(GOLDEN.read_text())
        bad = sorted(k for k in set(rec) | set(d) if rec.get(k) != d.get(k))
        print(f"{len(d)} digests, {len(bad)} differ")
        for k in bad:
            print("DIFF", k)
        sys.exit(1 if bad else 0)
    print(json.dumps(d, indent=1, sort_keys=True))
