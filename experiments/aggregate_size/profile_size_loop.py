"""Where the time of an ``Aggregate-size-v0`` environment step goes, compiled loop and Python path.

Usage: ``python experiments/aggregate_size/profile_size_loop.py [ROUNDS] [--id ID] [--json FILE]``

Both backends of the id in this process, seeded alike and stepped into a state with
contacts (20 random actions). Then, in ``ROUNDS`` interleaved rounds (medians reported):

* the compiled env step and its parts: the loop call with its Brownian draws
  (``MultiStep.advance(..., rng=)``), the rest of the step (tracking, clusters, observation);
  the draws alone as NumPy makes them (``MultiStep.draw_noise``) and as the loop makes them
  (:func:`mrinav.dem.multistep.draw_normals`, 250 calls in a compiled harness);
* inside the loop, per simulator step, each compiled piece timed alone on the loop's own
  state and buffers by a compiled harness that calls it many times: the pair kernel, the
  contact collection and history merge, the contact kernel and scatter, the one-body term,
  the overdamped update with its noise scaling, the finiteness check and the copies;
* the Python env step, and a cProfile of it (top functions by total time).
"""

from __future__ import annotations

import argparse
import cProfile
import json
import os
import pstats
import io
import time
import warnings

import gymnasium as gym
import numba
import numpy as np

import mrinav.envs  # noqa: F401  (registers the ids)
from mrinav.dem import multistep as ms


def _median_time(fn, reps: int, rounds: int) -> float:
    out = []
    for _ in range(rounds):
        t = time.perf_counter()
        for _ in range(reps):
            fn()
        out.append((time.perf_counter() - t) / reps)
    return float(np.median(out))


@numba.njit
def _time_pair(reps, pos, m0, rad, start, index, all_pairs, bounds, rc2, fbuf, ebuf, ncont, work):
    for _ in range(reps):
        ms._pair_kernel_uniform(pos, m0, rad, start, index, all_pairs, bounds, rc2, False, fbuf, ebuf, ncont, work)


@numba.njit
def _time_draws(reps, rng, out):
    for _ in range(reps):
        ms.draw_normals(rng, out)


@numba.njit
def _time_contacts(reps, pos, vel, om, rad, mass, young, poisson, start, index, all_pairs, ncont, offs, pairs_old,
                   zeta_old,
                   pairs_b, zp, zeta_new, sl, fc, tci, tcj, e_c, rel, k_scale, kappa, friction, force, torque,
                   do_n, do_t):
    k = 0
    for _ in range(reps):
        k = ms._offsets(ncont, offs)
        if k > 0:
            new_pairs = pairs_b[:k]
            ms._collect_contacts(pos, rad, start, index, all_pairs, offs, new_pairs)
            zp[:k, :] = 0.0
            if pairs_old.shape[0] > 0:
                ms._merge(pairs_old, zeta_old, new_pairs, zp[:k])
            ms._contact_kernel(new_pairs, zp[:k], pos, vel, om, rad, mass, young, poisson, k_scale, 0.0, kappa, 0.0,
                               friction, do_n, do_t, fc[:k], tci[:k], tcj[:k], zeta_new[:k], sl[:k], e_c[:k],
                               rel[:k])
            ms._scatter_contacts(new_pairs, fc[:k], tci[:k], tcj[:k], force, torque)
    return k


@numba.njit
def _time_update(reps, pos, force, torque, rad, visc, lf, lm, dt, noise, amp, nv, nw, x, v, w):
    n = pos.shape[0]
    for _ in range(reps):
        for i in range(n):
            for c in range(3):
                nv[i, c] = amp * noise[0, 0, i, c]
                nw[i, c] = amp * noise[0, 1, i, c]
        ms._overdamped_update(pos, force, torque, rad, visc, lf, lm, 0, 0.0, 1.0, dt, True, nv, nw, x, v, w)


@numba.njit
def _time_copies(reps, pos, vel, om, x, v, w):
    n = pos.shape[0]
    ok = True
    for _ in range(reps):
        ok = ms._finite(x) and ms._finite(v) and ms._finite(w)
        for i in range(n):
            for c in range(3):
                pos[i, c] = x[i, c]
                vel[i, c] = v[i, c]
                om[i, c] = w[i, c]
    return ok


def profile(env_id: str = "mrinav/Aggregate-size-v0", rounds: int = 7, steps: int = 20) -> dict:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        envs = {b: gym.make(env_id, backend=b) for b in ("compiled", "python")}
    rng = np.random.default_rng(0)
    space = envs["compiled"].action_space
    actions = [rng.uniform(space.low, space.high).astype(np.float32) for _ in range(steps)]
    for env in envs.values():
        env.reset(seed=0)
        for a in actions:
            env.step(a)
    u = envs["compiled"].unwrapped
    st = u._stepper
    spa = u.steps_per_action
    load0 = os.getloadavg()

    def env_round(env, reps):
        def f():
            for a in actions:
                env.step(a)
        return _median_time(f, reps, 1) / len(actions)

    b0, grad = u._command(actions[0])
    state0 = u.state
    g = np.random.default_rng(1)

    def advance():
        st.advance(state0, spa, u.dt, b0, grad, rng=g)

    def draws():
        st.draw_noise(g, spa)

    step_noise = np.zeros((2, st.particles.n, 3))

    def draws_in_loop():
        _time_draws(spa, g, step_noise)

    # the loop's own state after one call (contacts, moments) for the per-piece harness
    new, *_ = st.advance(state0, spa, u.dt, b0, grad, rng=g)
    draws_in_loop()
    ph = st.physics.replace(B0=b0, gradient=grad)
    from mrinav.dem.kernels_magnetic import external_moments
    mom = np.zeros((st.particles.n, 3))
    ms._external_moments(new.positions, b0, grad, st.spheres.saturation_moment, st.spheres.susceptibility,
                         st.switches.saturated, mom)
    m0 = mom[0].copy()
    use_list = bool(np.isfinite(st.list_cutoff))
    scr = ms.Scratch.allocate(st.particles.n, st.kmax, st.list_capacity if use_list else 0)
    sp, par = st.spheres, st.params
    pos = new.positions.copy()
    listed = ms.build_pairs(pos, par.list_cutoff2, scr.start, scr.index) if use_list else -1
    all_pairs = not use_list
    vel, om = new.velocities.copy(), new.omegas.copy()
    reps = 2000
    pieces = {}
    times = {k: [] for k in ("env_compiled", "env_python", "draws", "advance", "draws_in_loop")}
    piece_rounds = {k: [] for k in ("pair_kernel", "contacts", "update_and_noise", "finite_and_copies")}
    hp, hz = new.contacts.pairs.copy(), new.contacts.zeta.copy()
    for r in range(rounds):
        times["env_compiled"].append(env_round(envs["compiled"], 5))
        times["env_python"].append(env_round(envs["python"], 1))
        times["draws"].append(_median_time(draws, 50, 1))
        times["advance"].append(_median_time(advance, 20, 1))
        times["draws_in_loop"].append(_median_time(draws_in_loop, 50, 1))
        # per simulator step pieces (first call compiles the harness)
        for name, fn in (
            ("pair_kernel", lambda: _time_pair(reps, pos, m0, sp.radius, scr.start, scr.index, all_pairs, scr.bounds,
                                                par.dipole_cutoff2, scr.fbuf, scr.ebuf, scr.ncont, scr.pair_work)),
            ("contacts", lambda: _time_contacts(reps, pos, vel, om, sp.radius, sp.mass, sp.youngs_modulus,
                                                sp.poisson_ratio, scr.start, scr.index, all_pairs, scr.ncont, scr.offs, hp,
                                                hz,
                                                scr.pairs_b, scr.zeta_p, scr.zeta_b, scr.slip, scr.fc, scr.tci,
                                                scr.tcj, scr.e_c, scr.rel, par.stiffness_scale,
                                                par.tangential_stiffness, par.friction, scr.force, scr.torque,
                                                st.switches.terms.contact_normal,
                                                st.switches.terms.contact_tangential)),
            ("update_and_noise", lambda: _time_update(reps, pos, scr.force, scr.torque, sp.radius, par.viscosity,
                                                      par.lambda_f, par.lambda_m, u.dt, st.noise, 1.0, scr.noise_v,
                                                      scr.noise_w, scr.x, scr.v, scr.w)),
            ("finite_and_copies", lambda: _time_copies(reps, pos.copy(), vel.copy(), om.copy(), pos, vel, om)),
        ):
            if r == 0:
                scr.bounds[0], scr.bounds[1] = 0, st.particles.n
                fn()                              # compile
            t = time.perf_counter()
            fn()
            piece_rounds[name].append((time.perf_counter() - t) / reps)
    med = {k: float(np.median(v)) for k, v in times.items()}
    pieces = {k: float(np.median(v)) for k, v in piece_rounds.items()}
    # cProfile of the Python path
    pr = cProfile.Profile()
    env = envs["python"]
    pr.enable()
    for a in actions[:5]:
        env.step(a)
    pr.disable()
    s = io.StringIO()
    pstats.Stats(pr, stream=s).sort_stats("tottime").print_stats(18)
    contacts = int(new.contacts.pairs.shape[0])
    return {"env": env_id, "rounds": rounds, "n": int(st.particles.n), "steps_per_action": spa,
            "contacts_in_state": contacts, "listed_pairs": int(listed), "median_s_per_env_step": med,
            "speedup": med["env_python"] / med["env_compiled"],
            "rest_of_compiled_env_step_s": med["env_compiled"] - med["advance"],
            "loop_s_per_sim_step": med["advance"] / spa, "numpy_draws_s_per_sim_step": med["draws"] / spa,
            "loop_draws_s_per_sim_step": med["draws_in_loop"] / spa,
            "pieces_s_per_sim_step": pieces, "rounds_s": {**times, **piece_rounds},
            "python_profile": s.getvalue(), "load_average_start": load0, "load_average_end": os.getloadavg()}


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("rounds", nargs="?", type=int, default=7)
    p.add_argument("--id", default="mrinav/Aggregate-size-v0")
    p.add_argument("--json", default=None)
    a = p.parse_args()
    out = profile(a.id, a.rounds)
    if a.json:
        with open(a.json, "w") as f:
            json.dump(out, f, indent=1)
    med = out["median_s_per_env_step"]
    print(f"{out['env']}: N = {out['n']}, {out['steps_per_action']} simulator steps per env step, "
          f"{out['contacts_in_state']} contacts, "
          f"{'all pairs' if out['listed_pairs'] < 0 else str(out['listed_pairs']) + ' listed pairs'}; load {out['load_average_start'][0]:.2f} -> "
          f"{out['load_average_end'][0]:.2f}")
    print(f"  env step: compiled {1e3 * med['env_compiled']:.3f} ms, python {1e3 * med['env_python']:.3f} ms, "
          f"speed-up {out['speedup']:.1f}x")
    print(f"  compiled step = loop with its draws {1e3 * med['advance']:.3f} + rest "
          f"{1e3 * out['rest_of_compiled_env_step_s']:.3f} ms")
    print(f"  per simulator step: loop with its draws {1e6 * out['loop_s_per_sim_step']:.2f} us; the draws "
          f"{1e6 * out['loop_draws_s_per_sim_step']:.2f} us in the loop, {1e6 * out['numpy_draws_s_per_sim_step']:.2f} "
          f"us by NumPy; pieces: " +
          ", ".join(f"{k} {1e6 * v:.2f} us" for k, v in out["pieces_s_per_sim_step"].items()))
    print(out["python_profile"])


if __name__ == "__main__":
    main()
