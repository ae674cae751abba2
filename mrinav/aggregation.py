"""Aggregation studies with the simulator: agglomerate size and break-up (docs/aggregation.md).

Every study here is a pure function ``(config: dict, seed: int) -> dict`` of JSON-able
values, so that a sweep engine can call it on a grid of configs and seeds:

- :func:`breakup_run` — a pre-formed chain or compact agglomerate of ``n`` spheres held at
  one Mason number in simple shear or planar extension: broken or not, when, into what;
- :func:`breakup_threshold` — the critical Mason number of such a structure, by bisection
  on :func:`breakup_run` in log Mn;
- :func:`size_run` — a random cloud of spheres aggregating in a field and a simple shear
  (or no flow): the cluster-size statistics against time;
- :func:`thermal_run` — the same with Brownian motion at a given magnetic coupling Γ and
  volume fraction φ0 (the aggregation-parameter criterion of Andreu et al.).

Each builds a scene (:mod:`mrinav.dem.scene`), lets the plan choose the terms, contact
softening and step (:mod:`mrinav.dem.plan`), and steps the planned integrator, checking
the state with the guard, exactly as ``mrinav simulate`` does, without writing files.

Definitions (docs/aggregation.md §1)
------------------------------------
- head-to-tail contact force ``F_dd = 6 μ0 m² / (4π (2a)⁴)``;
- magnetic time ``t_mag = 6πηa² / F_dd`` (drag of a sphere moving by a over F_dd);
- Mason number ``Mn = 6πηa² γ̇ / F_dd = γ̇ t_mag`` (``ε̇`` for extension), for saturated
  spheres ``36 η γ̇ / (μ0 M²)`` with M = m/V (:func:`mrinav.laws.mason_number`);
- vdW ratio ``Λ = F_vdw(δ) / F_dd`` (the cohesion van der Waals adds at contact);
- magnetic coupling ``Γ = μ0 m² / (2π (2a)³ k_B T)``; aggregation parameter
  ``N* = √(φ0 e^(Γ−1))`` (:func:`mrinav.laws.aggregation_parameter`).
"""

from __future__ import annotations

import difflib
import math
import time
from dataclasses import replace as _replace
from typing import Any

import numpy as np

from mrinav import laws
from mrinav.analysis import clusters
from mrinav.config import ConfigError
from mrinav.constants import K_B
from mrinav.dem.guard import check_state, check_step
from mrinav.dem.integrators import make_integrator
from mrinav.dem.model import State
from mrinav.dem.scene import load_scene
from mrinav.dem.simulate import prepare

__all__ = ["DEFAULTS", "chain_positions", "hexagonal_positions", "cuboctahedron_positions",
           "fcc_cluster_positions",
           "structure_positions", "scales_of", "breakup_scene", "breakup_run",
           "breakup_threshold", "size_scene", "size_run", "thermal_run", "cluster_sizes",
           "size_stats", "free_draining_chain_threshold", "dipolar_cohesion", "fit_power_law"]

#: Defaults of every study config (SI). The physical case: 200 nm composite beads
#: (composite_50, a = 100 nm) in blood at 3 T (saturated: B_sat = 0.20 T).
DEFAULTS: dict[str, Any] = {
    "dim": 2,
    "radius": 100e-9,
    "material": "composite_50",
    "viscosity": None,            # None: blood (3.5 mPa s)
    "B": 3.0,                     # field magnitude [T]
    "vdw": False,                 # False: Hamaker constant 0 (stabilised beads)
    "max_overlap": 0.1,           # contact softening target [a]
    "tol": 0.05,                  # bond tolerance of the cluster analysis
    "magnetization": "auto",      # moment law (the plan's choice by default)
}


# ---------------------------------------------------------------------------------------
# Structures
# ---------------------------------------------------------------------------------------


def chain_positions(n: int, radius: float, axis=(1.0, 0.0, 0.0), gap: float = 1e-3) -> np.ndarray:
    """[n, 3] centres of a straight chain along ``axis`` centred at 0, spacing 2a(1 + gap)."""
    u = np.asarray(axis, dtype=float)
    u = u / np.linalg.norm(u)
    s = (np.arange(n) - 0.5 * (n - 1)) * 2.0 * radius * (1.0 + gap)
    return s[:, None] * u[None, :]


def hexagonal_positions(shells: int, radius: float, axis=(1.0, 0.0, 0.0), gap: float = 1e-3) -> np.ndarray:
    """A 2-D hexagonal patch of ``1 + 3 shells (shells + 1)`` spheres (7, 19, 37, ...), one
    lattice row along ``axis`` (in the x–y plane), spacing 2a(1 + gap)."""
    d = 2.0 * radius * (1.0 + gap)
    pts = []
    for i in range(-shells, shells + 1):
        for j in range(-shells, shells + 1):
            k = -i - j
            if max(abs(i), abs(j), abs(k)) <= shells:
                pts.append((d * (i + 0.5 * j), d * (math.sqrt(3.0) / 2.0) * j))
    p = np.array(pts)
    u = np.asarray(axis, dtype=float)[:2]
    u = u / np.linalg.norm(u)
    rot = np.array([[u[0], -u[1]], [u[1], u[0]]])
    q = p @ rot.T
    return np.column_stack([q, np.zeros(len(q))])


def cuboctahedron_positions(radius: float, gap: float = 1e-3) -> np.ndarray:
    """The 13-sphere cuboctahedron (a centre sphere and its 12 fcc neighbours) [13, 3];
    the square faces are normal to x, y, z (rows of 3 along the face diagonals)."""
    d = 2.0 * radius * (1.0 + gap) / math.sqrt(2.0)
    pts = [(0.0, 0.0, 0.0)]
    for a in (-1, 1):
        for b in (-1, 1):
            pts += [(a * d, b * d, 0.0), (a * d, 0.0, b * d), (0.0, a * d, b * d)]
    return np.array(pts)


def fcc_cluster_positions(shells: int, radius: float, gap: float = 1e-3) -> np.ndarray:
    """Cuboctahedral fcc cluster of ``shells`` shells (13, 55, 147 spheres) [n, 3]: the fcc
    sites ``p`` (integer coordinates of even sum, times 2a(1 + gap)/√2) with
    ``max(|x|, |y|, |z|) ≤ shells`` and ``|x| + |y| + |z| ≤ 2·shells`` (vertices at
    (±shells, ±shells, 0) and permutations)."""
    k = 2 * shells
    pts = []
    for x in range(-k, k + 1):
        for y in range(-k, k + 1):
            for z in range(-k, k + 1):
                if ((x + y + z) % 2 == 0 and max(abs(x), abs(y), abs(z)) <= shells
                        and abs(x) + abs(y) + abs(z) <= k):
                    pts.append((x, y, z))
    return np.array(pts, dtype=float) * (2.0 * radius * (1.0 + gap) / math.sqrt(2.0))


def structure_positions(structure: str, n: int, radius: float, axis) -> np.ndarray:
    """Centres of ``structure``: ``chain`` (n spheres along ``axis``), ``hex`` (2-D patch
    with n = 7, 19, 37, 61), ``cubocta`` (3-D, n = 13), ``fcc`` (3-D cuboctahedral
    clusters, n = 13, 55, 147)."""
    if structure == "chain":
        return chain_positions(n, radius, axis)
    if structure == "hex":
        shells = {7: 1, 19: 2, 37: 3, 61: 4}.get(n)
        if shells is None:
            raise ValueError(f"structure 'hex': n = {n}; allowed 7, 19, 37, 61")
        return hexagonal_positions(shells, radius, axis)
    if structure == "cubocta":
        if n != 13:
            raise ValueError(f"structure 'cubocta': n = {n}; allowed 13")
        return cuboctahedron_positions(radius)
    if structure == "fcc":
        shells = {13: 1, 55: 2, 147: 3}.get(n)
        if shells is None:
            raise ValueError(f"structure 'fcc': n = {n}; allowed 13, 55, 147")
        return fcc_cluster_positions(shells, radius)
    raise ValueError(f"structure = {structure!r}: allowed chain, hex, cubocta, fcc")


# ---------------------------------------------------------------------------------------
# Scenes and scales
# ---------------------------------------------------------------------------------------


def _cfg(config: dict) -> dict:
    c = dict(DEFAULTS)
    c.update(config)
    return c


def _material(c: dict) -> dict:
    mat = {"preset": c["material"]}
    if not c["vdw"]:
        mat["hamaker_constant"] = 0.0
    return mat


def _fluid(c: dict) -> dict:
    f = {"preset": "blood"}
    if c.get("viscosity") is not None:
        f["viscosity"] = float(c["viscosity"])
    return f


def scales_of(scene) -> dict:
    """``{F_dd, F_vdw, Lambda, t_mag, moment, viscosity, radius, Gamma}`` of a scene (its plan's
    characteristic scales; SI)."""

    sc = prepare(scene).plan.scales
    a = sc["radius_median_m"]
    eta = sc["viscosity_Pa_s"]
    m = sc["moment_Am2"]
    f_dd = float(laws.dipole_contact_force(m, a))
    f_vdw = float(sc["vdw_contact_force_N"])   # 0 when the scene sets the Hamaker constant to 0
    kt = K_B * scene.forces.temperature
    return {"F_dd": f_dd, "F_vdw": f_vdw, "Lambda": f_vdw / f_dd,
            "t_mag": float(laws.magnetic_time(eta, a, m)), "moment": m, "viscosity": eta,
            "radius": a, "Gamma": float(laws.magnetic_coupling(m, a, kt)) if kt > 0 else math.inf}


def breakup_scene(config: dict, seed: int = 0, rate: float = 0.0):
    """The scene of :func:`breakup_run` (with flow rate ``rate`` [1/s])."""

    c = _cfg(config)
    flow = c["flow"]
    if flow not in ("shear", "extension"):
        raise ValueError(f"flow = {flow!r}: allowed shear, extension")
    # extension: field along the stretching axis x; shear: field along the gradient axis y
    # (chains start along the field)
    axis = (1.0, 0.0, 0.0) if flow == "extension" else (0.0, 1.0, 0.0)
    if c.get("field_axis") is not None:
        axis = tuple(float(v) for v in c["field_axis"])
    structure = c.get("structure", "chain")
    dim = 3 if structure in ("cubocta", "fcc") else int(c["dim"])
    a = float(c["radius"])
    pos = structure_positions(structure, int(c["n"]), a, axis)
    b0 = [float(c["B"]) * v / math.sqrt(sum(x * x for x in axis)) for v in axis]
    return load_scene({
        "name": f"breakup-{structure}-{c['n']}-{flow}", "dim": dim, "seed": int(seed),
        "t_end": 1e-6,  # placeholder: the run sets its own duration
        "particles": {"count": len(pos), "radius": a, "material": _material(c)},
        "placement": {"kind": "explicit", "positions": pos.tolist()},
        "fluid": _fluid(c),
        "flow": {"kind": flow, "rate": float(rate)},
        "field": {"B0": b0},
        "forces": {"friction": 0.0, "max_overlap": float(c["max_overlap"]), "brownian": "off",
                   "gravity": "off", "magnetization": c.get("magnetization", "auto")},
        "integrator": {"kind": "overdamped", "safety": 1.0, "max_steps": 10**9},
        "output": {"frames": 2},
    })


# ---------------------------------------------------------------------------------------
# Stepping
# ---------------------------------------------------------------------------------------


def _stepper(scene, guard: bool = True):
    """(prepared scene, integrator, state, dt) for a scene, as mrinav simulate starts it
    (``guard=False``: the plan's step without the guard's check, see :func:`thermal_run`)."""

    prep = prepare(scene)
    plan = prep.plan
    dt = plan.dt
    if guard:
        dt = check_step(prep.particles, plan.physics, dt, plan.integrator, policy="adapt")
    integ = make_integrator(plan.integrator, backend="numba")
    return prep, integ, State.at_rest(prep.positions), dt


def cluster_sizes(positions, radii, tol: float = 0.05) -> np.ndarray:
    """Sizes of all clusters (free spheres included), largest first."""
    lab = clusters(positions, radii, tol)
    return np.sort(np.bincount(lab))[::-1]


def breakup_run(config: dict, seed: int = 0) -> dict:
    """One structure of ``n`` spheres held at one Mason number; broken or not.

    Config keys (with :data:`DEFAULTS`): ``structure`` (``chain``/``hex``/``cubocta``),
    ``n``, ``flow`` (``shear``/``extension``), ``mason`` (Mn = rate·t_mag, > 0) or ``rate``
    (γ̇ or ε̇ [1/s], instead of ``mason``), ``dim``,
    ``radius``, ``material``, ``viscosity``, ``B``, ``vdw``, ``max_overlap``, ``tol``,
    ``t_tmag`` (duration in magnetic times after the flow starts; default ``50 + 5n``
    in extension, where the tension is set at once but a bond loaded just above its
    strength opens slowly, the half-chains' drag growing with n, and ``40 + 5n + 10/Mn``
    in shear, where the structure must also turn to its tilt (10 strain units); capped by
    ``max_tmag`` = 5000), ``relax_tmag`` (settling in the field without flow before the
    flow starts; default 5), ``field_axis`` (override of the field direction).

    Broken: the structure is more than one cluster (bond tolerance ``tol``) at the end,
    or at any check (every magnetic time; the run stops there). Times count from the
    start of the flow.
    """
    c = _cfg(config)
    base = breakup_scene(c, seed, 0.0)
    s = scales_of(base)
    if c.get("rate") is not None:
        rate = float(c["rate"])
        mn = rate * s["t_mag"]
    else:
        mn = float(c["mason"])
        rate = mn / s["t_mag"]
    scene = breakup_scene(c, seed, rate)

    prep, integ, state, dt = _stepper(scene)
    # start at the softened contacts' equilibrium spacing 2a − ξ (the scene must not
    # overlap, so it holds the structure at 2a(1 + 10⁻³)): started at 2a, a long chain
    # compacts from its ends and the fronts tear its middle open (the closer, compacted
    # spheres attract the front sphere more than the not yet compacted ones ahead)
    xi = float(prep.plan.scales.get("overlap_soft", 0.0)) * s["radius"]
    state = State.at_rest(prep.positions * (2.0 * s["radius"] - xi) / (2.0 * s["radius"] * 1.001))
    n_sph = len(prep.positions)
    default_t = (50.0 + 5.0 * n_sph) if c["flow"] == "extension" else (40.0 + 5.0 * n_sph + 10.0 / mn)
    t_tmag = float(c.get("t_tmag") or min(default_t, float(c.get("max_tmag", 5000.0))))
    t_end = t_tmag * s["t_mag"]
    check = max(1, int(round(s["t_mag"] / dt)))
    n_steps = int(math.ceil(t_end / dt))
    radii = prep.particles.radius
    physics = prep.plan.physics

    wall0 = time.perf_counter()
    # settle the structure in the field without flow (contacts at their equilibrium overlap)
    still = physics.replace(flow=_replace(physics.flow, rate=0.0))
    n_relax = int(math.ceil(float(c.get("relax_tmag", 5.0)) * s["t_mag"] / dt))
    for _ in range(n_relax):
        state = integ.step(state, prep.particles, still, dt, None)
    state.t = 0.0
    broken_at = None
    sizes = cluster_sizes(state.positions, radii, c["tol"])
    initial_clusters = len(sizes)
    if initial_clusters > 1:   # fell apart in the field alone: threshold 0
        return {"structure": c.get("structure", "chain"), "n": int(c["n"]), "flow": c["flow"],
                "mason": mn, "rate_per_s": rate, "broken": True, "t_break_tmag": 0.0,
                "unstable_at_rest": True, "fragments": [int(v) for v in sizes],
                "t_run_tmag": 0.0, "steps": 0, "dt_s": dt, "t_mag_s": s["t_mag"],
                "F_dd_N": s["F_dd"], "Lambda": s["Lambda"], "dim": scene.dim,
                "wall_s": time.perf_counter() - wall0}
    k = 0
    while k < n_steps:
        m = min(check, n_steps - k)
        for _ in range(m):
            state = integ.step(state, prep.particles, physics, dt, None)
        k += m
        check_state(state, integ.last, max_overlap=0.5, dt=dt, method=prep.plan.integrator)
        sizes = cluster_sizes(state.positions, radii, c["tol"])
        if len(sizes) > initial_clusters:
            broken_at = state.t / s["t_mag"]
            break
    return {
        "structure": c.get("structure", "chain"), "n": int(c["n"]), "flow": c["flow"],
        "mason": mn, "rate_per_s": rate, "broken": broken_at is not None,
        "t_break_tmag": broken_at, "unstable_at_rest": False, "fragments": [int(v) for v in sizes],
        "t_run_tmag": state.t / s["t_mag"], "steps": k, "dt_s": dt,
        "t_mag_s": s["t_mag"], "F_dd_N": s["F_dd"], "Lambda": s["Lambda"],
        "dim": scene.dim, "wall_s": time.perf_counter() - wall0,
    }


def breakup_threshold(config: dict, seed: int = 0, guess: float | None = None,
                      rel_width: float = 0.05, max_runs: int = 14,
                      max_mason: float = 30.0) -> dict:
    """Critical Mason number of a structure: the smallest Mn that breaks it, by bisection
    in log Mn on :func:`breakup_run` (``config`` without ``mason``).

    Starts from ``guess`` (default: the free-draining chain model), brackets by factors of
    2, then halves the log bracket until hi/lo ≤ 1 + ``rel_width``. Returns ``{lo, hi,
    mason_c (geometric mean), runs: [...]}``; ``lo`` held, ``hi`` broke. A structure that
    holds at ``max_mason`` gets ``hi = None`` (threshold above it); one that falls apart
    in the field alone gets ``lo = 0``, ``mason_c = 0``.
    """
    c = _cfg(config)
    runs = []

    def run(mn):
        r = breakup_run({**c, "mason": mn}, seed)
        runs.append(r)
        return r["broken"]

    if guess is None:
        lam = 0.0
        if c["vdw"]:
            lam = scales_of(breakup_scene(c, seed))["Lambda"]
        guess = free_draining_chain_threshold(int(c["n"]), c["flow"], lam) if c.get("structure", "chain") == "chain" else 0.3
        if not math.isfinite(guess):
            guess = 0.3
    lo = hi = None
    mn = min(guess, max_mason)
    while len(runs) < max_runs and (lo is None or hi is None):
        if run(mn):
            if runs[-1].get("unstable_at_rest"):
                lo = 0.0
                hi = mn
                break
            hi = mn
            mn = mn / 2.0
        else:
            lo = mn
            if mn >= max_mason:
                break
            mn = min(mn * 2.0, max_mason)
    while lo and hi and hi / lo > 1.0 + rel_width and len(runs) < max_runs:
        mid = math.sqrt(lo * hi)
        if run(mid):
            hi = mid
        else:
            lo = mid
    return {"structure": c.get("structure", "chain"), "n": int(c["n"]), "flow": c["flow"],
            "vdw": bool(c["vdw"]), "lo": lo, "hi": hi,
            "mason_c": math.sqrt(lo * hi) if lo and hi else (0.0 if lo == 0.0 else None),
            "Lambda": runs[0]["Lambda"] if runs else None, "guess": guess,
            "runs": runs, "wall_s": sum(r["wall_s"] for r in runs)}


# ---------------------------------------------------------------------------------------
# Free-draining chain model (the comparison for the break-up measurements)
# ---------------------------------------------------------------------------------------


def dipolar_cohesion(n: int, cut: int | None = None) -> float:
    """Σ over sphere pairs (i ≤ cut < j) of ``(j − i)⁻⁴``: the head-to-tail attraction
    across the bond after sphere ``cut`` of a straight saturated chain, in units of F_dd
    (default: the middle bond)."""
    if cut is None:
        cut = n // 2
    s = 0.0
    for i in range(1, cut + 1):
        for j in range(cut + 1, n + 1):
            s += (j - i) ** -4.0
    return s


def _tension_coeff(n: int, cut: int) -> float:
    """Σ_{j > cut} (s_j / 2a) for a chain with s_j = (j − (n+1)/2) 2a: the axial drag across
    bond ``cut`` per 6πηa·ε̇·2a."""
    return sum(j - 0.5 * (n + 1) for j in range(cut + 1, n + 1))


def free_draining_chain_threshold(n: int, flow: str, vdw_ratio: float = 0.0) -> float:
    """Critical Mason number of a rigid straight chain of ``n`` saturated spheres in the
    free-draining (Stokes drag per sphere, no hydrodynamic interaction) model.

    ``extension`` (field and chain along the stretching axis): the axial drag across the
    weakest bond, ``Mn·2·T_k`` F_dd with ``T_k = Σ_{j>k} (j − (n+1)/2)``, against the
    dipolar attraction ``C_k`` plus ``Λ`` (vdW at contact). ``shear`` (field along the
    gradient axis): the chain tilts by φ from the field where the magnetic couple
    ``F_dd a sin 2φ S(n)``, ``S = Σ_d (n − d) d⁻³``, balances the viscous couple
    ``2πηa³γ̇ n(n² − 1) cos²φ``, i.e. ``tan φ = Mn n(n² − 1) / (6 S)``; the axial strain
    rate is γ̇ sinφ cosφ and the attraction of the pairs at angle φ to the field is
    ``C_k (3cos²φ − 1)/2`` (saturated moments stay along the field). The threshold is the
    smallest Mn at which tension exceeds cohesion at some bond (solved by bisection);
    ``inf`` if it never does (in shear the tension saturates as the chain turns towards
    the flow, so a large enough vdW cohesion holds at any Mn).
    """
    if n < 2:
        return math.inf
    cuts = range(1, n)
    if flow == "extension":
        return min((dipolar_cohesion(n, k) + vdw_ratio) / (2.0 * _tension_coeff(n, k))
                   for k in cuts)
    if flow != "shear":
        raise ValueError(f"flow = {flow!r}: allowed shear, extension")
    s_n = sum((n - d) * d ** -3.0 for d in range(1, n))

    def breaks(mn):
        phi = math.atan(mn * n * (n * n - 1) / (6.0 * s_n))
        ext = math.sin(phi) * math.cos(phi)
        for k in cuts:
            tension = mn * 2.0 * _tension_coeff(n, k) * ext
            cohesion = dipolar_cohesion(n, k) * (3 * math.cos(phi) ** 2 - 1) / 2 + vdw_ratio
            if tension > cohesion:
                return True
        return False

    lo, hi = 1e-8, 1e3
    if not breaks(hi):
        # the tilted rigid chain's tension saturates (1.5 S n/(n² − 1) F_dd as φ → 90°):
        # a cohesion above it (vdW) never breaks in this model
        return math.inf
    for _ in range(200):
        mid = math.sqrt(lo * hi)
        if breaks(mid):
            hi = mid
        else:
            lo = mid
        if hi / lo < 1 + 1e-9:
            break
    return math.sqrt(lo * hi)


# ---------------------------------------------------------------------------------------
# Size study: a cloud aggregating in a field and a shear flow
# ---------------------------------------------------------------------------------------


def size_stats(sizes: np.ndarray) -> dict:
    """Cluster-size statistics: ``n_mean`` (number average over all clusters, free
    spheres included), ``chain_mean`` (mean size of clusters ≥ 2, the simulator's
    ``mean_chain_length``), ``weight_mean`` (Σs²/Σs), ``max``, ``fraction_free``."""
    s = np.asarray(sizes, dtype=float)
    ch = s[s >= 2]
    return {"n_mean": float(s.mean()), "chain_mean": float(ch.mean()) if len(ch) else 0.0,
            "weight_mean": float((s * s).sum() / s.sum()), "max": int(s.max()),
            "fraction_free": float((s == 1).sum() / s.sum())}


def size_scene(config: dict, seed: int = 0, rate: float = 0.0):
    """The scene of :func:`size_run`: ``count`` spheres placed at random (no overlap, gap
    ≥ 0.2 a) in a square (2-D) or cube at area/volume fraction ``phi``."""

    c = _cfg(config)
    dim = int(c["dim"])
    a = float(c["radius"])
    n = int(c["count"])
    phi = float(c["phi"])
    vol = n * (math.pi * a * a if dim == 2 else 4.0 / 3.0 * math.pi * a**3)
    side = (vol / phi) ** (1.0 / dim)
    axis = tuple(float(v) for v in c.get("field_axis", (0.0, 1.0, 0.0)))
    nrm = math.sqrt(sum(v * v for v in axis))
    forces = {"friction": 0.0, "max_overlap": float(c["max_overlap"]), "gravity": "off",
              "brownian": "on" if c.get("brownian") else "off",
              "magnetization": c.get("magnetization", "auto")}
    if c.get("dipole_cutoff") is not None:
        forces["dipole_cutoff"] = c["dipole_cutoff"]
    if c.get("temperature") is not None:
        forces["temperature"] = float(c["temperature"])
    flow = {"kind": "shear", "rate": float(rate)} if rate else {"kind": "none"}
    walls = {"kind": "none"}
    size = [side, side, side if dim == 3 else 0.0]
    if c.get("pipe"):
        # 3-D: a pipe along x holding the cloud (no lateral escape), length/diameter given;
        # φ = N V / (π D²/4 · L), centres uniform in the pipe (the placement rejects the
        # corners of the bounding box outside the wall)
        ld = float(c["pipe"])
        diam = (4.0 * vol / (phi * math.pi * ld)) ** (1.0 / 3.0)
        walls = {"kind": "pipe", "width": diam}
        size = [ld * diam, diam, diam]
    return load_scene({
        "name": "size", "dim": dim, "seed": int(seed), "t_end": 1e-6,  # placeholder
        "particles": {"count": n, "radius": a, "material": _material(c)},
        "placement": {"kind": "random", "size": size, "min_gap": 0.2 * a,
                      "max_attempts": 5_000_000},
        "fluid": _fluid(c), "walls": walls, "flow": flow,
        "field": {"B0": [float(c["B"]) * v / nrm for v in axis]},
        "forces": forces,
        "integrator": {"kind": "overdamped", "safety": float(c.get("safety", 1.0)),
                       "max_steps": 10**9, **({"dt": float(c["dt"])} if c.get("dt") else {})},
        "output": {"frames": 2},
    })


def size_run(config: dict, seed: int = 0) -> dict:
    """Aggregation of a random cloud in a field and a simple shear at Mason number ``mason``.

    Config keys (with :data:`DEFAULTS`): ``count``, ``phi`` (area or volume fraction),
    ``mason`` (0: no flow), ``t_tmag`` (duration in magnetic times), ``frames`` (number
    of analysed times, log-spaced from 1 t_mag), ``extra_times`` (more analysed times
    [t_mag]), ``extra_tols`` (further bond tolerances analysed, ``stats_tol``), ``field_axis`` (default y: across the
    flow, in the shear plane), ``dipole_cutoff`` (diameters; default the plan's), ``dim``,
    ``radius``, ``material``, ``viscosity``, ``B``, ``vdw``, ``max_overlap``, ``tol``.

    Returns the time series ``t_tmag``, ``strain`` and, per time, :func:`size_stats` and
    the size histogram; plus the scales.
    """
    c = _cfg(config)
    mn = float(c.get("mason", 0.0))
    base = size_scene(c, seed, 0.0)
    s = scales_of(base)
    rate = mn / s["t_mag"]
    scene = size_scene(c, seed, rate)
    return _cloud_run(c, scene, s, rate, seed)


def _cloud_run(c: dict, scene, s: dict, rate: float, seed: int, guard: bool = True) -> dict:
    prep, integ, state, dt = _stepper(scene, guard)
    t_unit = s["t_mag"] if c.get("time_unit", "t_mag") == "t_mag" else float(c["time_unit_s"])
    t_end = float(c["t_tmag"]) * t_unit
    frames = int(c.get("frames", 12))
    extra = [float(v) * t_unit for v in c.get("extra_times", ()) if 0 < float(v) * t_unit <= t_end]
    times = np.unique(np.concatenate([[0.0], np.geomspace(t_unit, t_end, frames), extra]))
    tols = [float(v) for v in c.get("extra_tols", ())]
    radii = prep.particles.radius
    physics = prep.plan.physics
    rng = prep.rng
    wall0 = time.perf_counter()
    out_t, stats, hists = [], [], []
    stats_extra: dict[str, list] = {f"{v:g}": [] for v in tols}
    k_total = 0
    for t_target in times:
        n = int(round((t_target - state.t) / dt))
        for q in range(n):
            state = integ.step(state, prep.particles, physics, dt, rng)
            if (q + 1) % 500 == 0:
                check_state(state, integ.last, max_overlap=0.5, dt=dt, method=prep.plan.integrator)
        k_total += n
        sz = cluster_sizes(state.positions, radii, c["tol"])
        out_t.append(state.t / t_unit)
        stats.append(size_stats(sz))
        hists.append({str(int(k)): int(v) for k, v in zip(*np.unique(sz, return_counts=True))})
        for v in tols:
            stats_extra[f"{v:g}"].append(size_stats(cluster_sizes(state.positions, radii, v)))
    return {
        "config": {k: (list(v) if isinstance(v, tuple) else v) for k, v in c.items()},
        "seed": int(seed), "t": out_t, "strain": [t * t_unit * rate for t in out_t],
        "stats": stats, "stats_tol": stats_extra, "hist": hists, "rate_per_s": rate, "dt_s": dt, "steps": k_total,
        "t_mag_s": s["t_mag"], "F_dd_N": s["F_dd"], "Lambda": s["Lambda"], "Gamma": s["Gamma"],
        "terms": sorted(physics.terms), "wall_s": time.perf_counter() - wall0,
    }


def thermal_run(config: dict, seed: int = 0) -> dict:
    """Brownian aggregation at magnetic coupling ``Gamma`` and volume fraction ``phi``.

    3-D, in a pipe along x of length/diameter ``pipe`` (default 12; the cloud cannot
    escape sideways, and spreads along x only by diffusion), field along x, its magnitude
    set below saturation to give Γ with linear moments (``magnetization = linear``:
    m = χB, Eq. 12 without mutual induction). Time in Brownian times ``τ_D = 6πηa³/k_BT``.
    Config keys as :func:`size_run` plus ``Gamma``, ``t_tauD`` (duration), ``brownian_step``
    (r.m.s. Brownian displacement per step per axis [a], default 0.05).

    The step is ``min((s a)²/(2D), 0.5 γ/k′)`` — the Brownian rule and half the softened
    contact's relaxation time — not the guard's: the guard's force scale takes the
    saturation moment (``guard.stable_step``), ~10³× the F_dd of these unsaturated
    moments, and its step would be ~100× smaller than needed. The state is still checked
    (non-finite values, overlaps) every 500 steps.
    """

    c = _cfg({"dim": 3, "field_axis": (1.0, 0.0, 0.0), "brownian": True, "pipe": 12.0,
              "magnetization": "linear", **config})
    gamma = float(c["Gamma"])
    probe = size_scene({**c, "B": 0.01}, seed, 0.0)
    s0 = scales_of(probe)
    # Γ ∝ m² and m ∝ B below saturation (linear law, Eq. 12)
    b = 0.01 * math.sqrt(gamma / s0["Gamma"])
    c["B"] = b
    scene = size_scene(c, seed, 0.0)
    s = scales_of(scene)
    if s["moment"] >= 0.999 * float(np.max(_saturation_moment(scene))):
        raise ValueError(f"Gamma = {gamma}: needs a saturated moment; lower Gamma")
    kt = K_B * scene.forces.temperature
    tau_d = 6.0 * math.pi * s["viscosity"] * s["radius"] ** 3 / kt
    sc = prepare(scene).plan.scales
    step = float(c.get("brownian_step", 0.05))
    dt = min(step * step * tau_d / 2.0, 0.5 * float(sc.get("contact_time_soft_s", math.inf)))
    scene = load_scene(scene, integrator={"dt": dt})
    c["time_unit"] = "tau_D"
    c["time_unit_s"] = tau_d
    c["t_tmag"] = float(c["t_tauD"])
    r = _cloud_run(c, scene, s, 0.0, seed, guard=False)
    r.update({"B_T": b, "tau_D_s": tau_d, "Gamma_measured": s["Gamma"],
              "N_star": float(laws.aggregation_parameter(float(c["phi"]), s["Gamma"]))})
    return r


def _saturation_moment(scene):
    return prepare(scene).particles.saturation_moment


# ---------------------------------------------------------------------------------------
# Fits
# ---------------------------------------------------------------------------------------


def fit_power_law(x, y, n_boot: int = 2000, seed: int = 0) -> dict:
    """Least-squares fit of ``log y = log A + b log x``: ``{A, b, b_se, b_ci95, A_ci95,
    n}``; standard error from the fit, 95 % interval from a bootstrap over the points."""
    lx = np.log(np.asarray(x, dtype=float))
    ly = np.log(np.asarray(y, dtype=float))
    n = len(lx)
    X = np.column_stack([np.ones(n), lx])
    coef, res, *_ = np.linalg.lstsq(X, ly, rcond=None)
    resid = ly - X @ coef
    dof = max(n - 2, 1)
    cov = (resid @ resid / dof) * np.linalg.inv(X.T @ X)
    rng = np.random.default_rng(seed)
    bs = []
    for _ in range(n_boot):
        idx = rng.integers(0, n, n)
        if len(np.unique(lx[idx])) < 2:
            continue
        cb, *_ = np.linalg.lstsq(X[idx], ly[idx], rcond=None)
        bs.append(cb)
    bs = np.array(bs)
    return {"A": float(np.exp(coef[0])), "b": float(coef[1]), "b_se": float(math.sqrt(cov[1, 1])),
            "b_ci95": [float(v) for v in np.percentile(bs[:, 1], [2.5, 97.5])],
            "A_ci95": [float(v) for v in np.exp(np.percentile(bs[:, 0], [2.5, 97.5]))],
            "n": n}


# ---------------------------------------------------------------------------------------
# The sweep engine's task kind ``aggregation`` (docs/sweeps.md, docs/aggregation.md §6)
# ---------------------------------------------------------------------------------------

#: Studies of the ``aggregation`` task kind: function, required config keys, allowed keys.
_COMMON_KEYS = frozenset(DEFAULTS) | {"field_axis", "magnetization"}
_STUDY_KEYS: dict[str, tuple[str, frozenset, frozenset]] = {
    "size": ("size_run", frozenset({"count", "phi"}),
             _COMMON_KEYS | {"count", "phi", "mason", "t_tmag", "frames", "extra_times", "extra_tols",
                             "dipole_cutoff", "brownian", "temperature", "pipe", "safety", "dt"}),
    "thermal": ("thermal_run", frozenset({"count", "phi", "Gamma", "t_tauD"}),
                _COMMON_KEYS | {"count", "phi", "Gamma", "t_tauD", "frames", "extra_times", "extra_tols",
                                "dipole_cutoff", "brownian_step", "pipe", "temperature"}),
    "breakup": ("breakup_run", frozenset({"n", "flow"}),
                _COMMON_KEYS | {"structure", "n", "flow", "mason", "rate", "t_tmag", "relax_tmag",
                                "max_tmag"}),
    "breakup_threshold": ("breakup_threshold", frozenset({"n", "flow"}),
                          _COMMON_KEYS | {"structure", "n", "flow", "t_tmag", "relax_tmag", "max_tmag",
                                          "guess", "rel_width", "max_runs", "max_mason"}),
}
#: Defaults a study sets over :data:`DEFAULTS` (:func:`thermal_run`'s own).
_STUDY_DEFAULTS: dict[str, dict] = {
    "thermal": {"dim": 3, "field_axis": [1.0, 0.0, 0.0], "brownian": True, "pipe": 12.0, "magnetization": "linear"},
}
#: Keys a task may carry for the analysis (table columns), not passed to the study.
_NOTE_KEYS = frozenset({"case", "label"})
_THRESHOLD_ARGS = ("guess", "rel_width", "max_runs", "max_mason")


def _positive(spec: dict, key: str, lo: float = 0.0, hi: float = math.inf, closed_lo: bool = False) -> None:
    if key not in spec or spec[key] is None:
        return
    v = spec[key]
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(float(v)):
        raise ConfigError(f"{key} = {v!r}: must be a finite number")
    ok = (v >= lo if closed_lo else v > lo) and v <= hi
    if not ok:
        left = "[" if closed_lo else "("
        raise ConfigError(f"{key} = {v!r}: allowed {left}{lo:g}, {hi:g}]")


def validate_aggregation_task(spec: dict) -> dict:
    """Resolve one ``aggregation`` task: ``study`` (``size``, ``thermal``, ``breakup``,
    ``breakup_threshold``), the study's config keys at the top level (those of
    :func:`size_run`, :func:`thermal_run`, :func:`breakup_run`, :func:`breakup_threshold`
    with :data:`DEFAULTS` filled in), an optional ``seed``, and optional ``case`` / ``label``
    notes for the analysis. A misspelt or missing key is refused naming it."""

    s = dict(spec)
    study = s.pop("study", None)
    if study not in _STUDY_KEYS:
        raise ConfigError(f"study = {study!r}: allowed {', '.join(_STUDY_KEYS)}")
    _, required, allowed = _STUDY_KEYS[study]
    seed = s.pop("seed", None)
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int) or seed < 0):
        raise ConfigError(f"seed = {seed!r}: a non-negative integer")
    for k in s:
        if k not in allowed and k not in _NOTE_KEYS:
            close = difflib.get_close_matches(k, sorted(allowed), n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise ConfigError(f"{k}: unknown key of study {study!r}{hint} (allowed: {', '.join(sorted(allowed))})")
    missing = sorted(required - set(s))
    if study == "breakup" and "mason" not in s and "rate" not in s:
        missing.append("mason (or rate)")
    if missing:
        raise ConfigError(f"study {study!r}: missing {', '.join(missing)}")
    if s.get("flow", "shear") not in ("shear", "extension"):
        raise ConfigError(f"flow = {s['flow']!r}: allowed shear, extension")
    if s.get("structure", "chain") not in ("chain", "hex", "cubocta", "fcc"):
        raise ConfigError(f"structure = {s['structure']!r}: allowed chain, hex, cubocta, fcc")
    if s.get("dim", 2) not in (2, 3):
        raise ConfigError(f"dim = {s['dim']!r}: allowed 2, 3")
    _positive(s, "phi", 0.0, 0.6)
    _positive(s, "radius", 0.0, 1e-3)
    _positive(s, "B", 0.0, 20.0)
    _positive(s, "mason", 0.0, 1e3, closed_lo=study == "size")
    _positive(s, "rate", 0.0)
    _positive(s, "t_tmag", 0.0)
    _positive(s, "t_tauD", 0.0)
    _positive(s, "Gamma", 0.0)
    for key in ("count", "n"):
        if key in s and (isinstance(s[key], bool) or not isinstance(s[key], int) or s[key] < 1):
            raise ConfigError(f"{key} = {s[key]!r}: a positive integer")
    out = {"study": study, **{k: s[k] for k in sorted(s)}}
    for k, v in {**DEFAULTS, **_STUDY_DEFAULTS.get(study, {})}.items():
        out.setdefault(k, v)
    out["seed"] = seed
    return out


_CLOCK_KEYS = frozenset({"wall_s", "cpu_s"})


def _jsonable(x, drop: frozenset = frozenset()):
    if isinstance(x, dict):
        return {str(k): _jsonable(v, drop) for k, v in x.items() if k not in drop}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v, drop) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist(), drop)
    if isinstance(x, np.generic):
        return x.item()
    return x


def run_aggregation_task(spec: dict, seed: int | None, task_dir) -> dict:
    """Run one resolved ``aggregation`` task: the study's function on its config and seed
    (a pure function: the same spec and seed give the same result). The studies' own clock
    readings (``wall_s``, ``cpu_s``, at any depth) are left out of the result: the engine
    records each task's wall time in its provenance."""
    spec = dict(spec)
    study = spec.pop("study")
    spec.pop("seed", None)
    notes = {k: spec.pop(k) for k in list(spec) if k in _NOTE_KEYS}
    fn = globals()[_STUDY_KEYS[study][0]]
    s = 0 if seed is None else int(seed)
    if study == "breakup_threshold":
        kw = {k: spec.pop(k) for k in _THRESHOLD_ARGS if k in spec}
        r = fn(spec, s, **kw)
    else:
        r = fn(spec, s)
    r = _jsonable(r, _CLOCK_KEYS)
    r.update(notes)
    return r
