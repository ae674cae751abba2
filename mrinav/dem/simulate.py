"""Simulation driver: run a scene, record frames, write trajectory, pictures and summary.

:func:`simulate` is what ``mrinav simulate`` runs:

1. load and validate the scene (a configuration error is raised before anything is
   written), build particles and initial positions from the seed, make the plan;
2. step the plan's integrator frame by frame (frames evenly spaced over ``[0, t_end]``),
   recording positions, velocities, spins, moments and — if asked — the force of every
   planned term on every sphere at each frame;
3. write ``trajectory.npz``, ``trajectory.xyz``, the pictures and, last,
   ``summary.json`` (its presence marks a complete run).

Determinism: all random numbers come from the scene's seed (:func:`rng_streams`); each
frame segment starts with a fresh integrator (a fresh neighbour list), so a run's result
does not depend on when checkpoints were written, and a resumed run is bitwise equal to an
uninterrupted one.

Checkpoints: at frame boundaries, at most every ``output.checkpoint_every`` wall seconds,
and when the run is interrupted (KeyboardInterrupt), the driver writes
``DIR/checkpoint.npz`` (atomically) with the state, the random-generator state and the
frames so far: plain arrays and a JSON record (version, scene digest), no pickle.
``resume=True`` checks the version and the scene digest, then continues from it; it is
deleted when the run completes.

Step policy: each frame segment is stepped with ``n`` equal steps of ``Δt_frame / n``. If
the guard refuses a state in the segment (non-finite values, exploding overlaps) the
segment is repeated from its start with half the step (``policy = "adapt"``, up to 10
times, and the smaller step is kept), or the run stops with the guard's message
(``policy = "refuse"``).
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from mrinav import laws
from mrinav.config import ConfigError
from mrinav.io import atomic_path, atomic_write_json
from mrinav.dem import compute_forces
import mrinav.dem.guard as _guard
from mrinav.dem.integrators import make_integrator
from mrinav.dem.model import Flow, State
from mrinav.dem.plan import make_plan
from mrinav.dem.scene import (Scene, build_particles, check_scene, initial_positions, load_scene,
                    rng_streams, sample_radii)
from mrinav.dem.terms import DRAG

__all__ = ["simulate", "prepare", "Prepared", "SimulationStopped", "scene_digest",
           "CHECKPOINT", "MAX_HALVINGS"]

CHECKPOINT = "checkpoint.npz"
#: The pickled checkpoint of earlier versions: never loaded (``--resume`` refuses it).
LEGACY_CHECKPOINT = "checkpoint.pkl"
CHECKPOINT_VERSION = 2
MAX_HALVINGS = 10
#: Above this N the force history stores per-term magnitude statistics only.
FULL_FORCE_HISTORY_MAX_N = 1000


class SimulationStopped(RuntimeError):
    """The guard refused the run (policy ``refuse``, or ``adapt`` exhausted)."""


def scene_digest(scene: Scene) -> str:
    """SHA-256 of the scene's canonical JSON (identifies a checkpoint's scene)."""
    text = json.dumps(scene.model_dump(mode="json"), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


@dataclass
class Prepared:
    """A scene made ready to run: particles, initial state, plan, random stream."""

    scene: Scene
    particles: Any
    positions: np.ndarray
    plan: Any
    rng: np.random.Generator


def prepare(scene_or_name: Any, dt_override: float | None = None) -> Prepared:
    """Validate the scene, build particles and positions, and make the plan (no output)."""

    scene = check_scene(scene_or_name) if isinstance(scene_or_name, Scene) else load_scene(scene_or_name)
    streams = rng_streams(scene)
    radii = sample_radii(scene, streams["radii"])
    particles = build_particles(scene, radii)
    positions = initial_positions(scene, particles.radius, streams["placement"])
    plan = make_plan(scene, particles, positions, dt_override=dt_override)
    return Prepared(scene, particles, positions, plan, streams["dynamics"])


@dataclass
class _Record:
    """Frames recorded so far (lists of arrays, one entry per frame)."""

    times: list = field(default_factory=list)
    positions: list = field(default_factory=list)
    velocities: list = field(default_factory=list)
    omegas: list = field(default_factory=list)
    moments: list = field(default_factory=list)
    forces: dict = field(default_factory=dict)   # term -> list of [N, 3] (or [N] magnitudes)
    energies: dict = field(default_factory=dict)  # potential term -> list of floats [J]
    steps: list = field(default_factory=list)    # cumulative steps at each frame


def _record_frame(rec: _Record, state, particles, physics, integrator_name: str, backend: str,
                  force_history: bool, step_count: int) -> None:
    """Append one frame to ``rec`` (all of it or, if interrupted, nothing)."""

    moments = state.moments
    forces = {}
    energies = {}
    if force_history:
        overdamped = integrator_name == "overdamped"
        res = compute_forces(state, particles, physics, backend=backend, per_term=True,
                             energies=True, damping=not overdamped)
        moments = res.moments
        full = particles.n <= FULL_FORCE_HISTORY_MAX_N
        for term in sorted(physics.terms):
            f = res.per_term[term][0]
            if overdamped and term == DRAG:
                # the overdamped velocity makes the drag balance all other forces
                f = -(res.force - f)
            forces[term] = f.copy() if full else np.linalg.norm(f, axis=1)
        for term, e in (res.energies or {}).items():
            if term in physics.terms:
                energies[term] = float(e)
    frame = (float(state.t), state.positions.copy(), state.velocities.copy(),
             state.omegas.copy(), np.array(moments, dtype=float).copy())
    rec.times.append(frame[0])
    rec.positions.append(frame[1])
    rec.velocities.append(frame[2])
    rec.omegas.append(frame[3])
    rec.moments.append(frame[4])
    for term, f in forces.items():
        rec.forces.setdefault(term, []).append(f)
    for term, e in energies.items():
        rec.energies.setdefault(term, []).append(e)
    rec.steps.append(int(step_count))


def _checkpoint_payload(digest, k, state, rng, rec, n_seg, halvings, wall_s, dt_plan) -> dict:
    return {"version": CHECKPOINT_VERSION, "scene_digest": digest, "frame": k,
            "state": state.arrays(), "rng_state": rng.bit_generator.state, "record": rec,
            "n_seg": n_seg, "halvings": halvings, "wall_s": wall_s, "dt_plan": dt_plan}


def _write_checkpoint(path: Path, payload: dict) -> None:
    """``payload`` as an ``.npz`` of plain arrays plus a JSON ``meta`` entry (no pickle: a
    checkpoint is read with ``allow_pickle=False``, its version and scene digest first)."""
    rec: _Record = payload["record"]
    meta = {k: payload[k] for k in ("version", "scene_digest", "frame", "rng_state", "n_seg", "halvings", "wall_s",
                                    "dt_plan")}
    meta["times"] = [float(x) for x in rec.times]
    meta["steps"] = [int(x) for x in rec.steps]
    meta["energies"] = {t: [float(x) for x in v] for t, v in rec.energies.items()}
    meta["force_terms"] = sorted(rec.forces)
    arrays = {f"state__{k}": np.asarray(v) for k, v in payload["state"].items()}
    for name in ("positions", "velocities", "omegas", "moments"):
        arrays[f"rec__{name}"] = np.array(getattr(rec, name), dtype=np.float64)
    for t in meta["force_terms"]:
        arrays[f"force__{t}"] = np.array(rec.forces[t], dtype=np.float64)
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            np.savez(fh, meta=np.array(json.dumps(meta)), **arrays)


def _read_checkpoint(path: Path, digest: str) -> dict:
    """The payload of checkpoint ``path``, refused (:class:`ConfigError`) if it is not a
    checkpoint of this version and scene. Reads no pickle."""
    hint = "; remove it or run without --resume"
    try:
        with np.load(path, allow_pickle=False) as z:
            if "meta" not in z.files:
                raise ValueError("no meta entry")
            meta = json.loads(str(z["meta"][()]))
            if not isinstance(meta, dict):
                raise ValueError("meta is not a JSON object")
            if meta.get("version") != CHECKPOINT_VERSION or meta.get("scene_digest") != digest:
                raise ConfigError(f"--resume: {path} belongs to a different scene or version{hint}")
            arrays = {k: z[k] for k in z.files if k != "meta"}
    except ConfigError:
        raise
    except Exception as err:   # not a zip, truncated, or a pickle-bearing entry
        raise ConfigError(f"--resume: {path}: not a readable checkpoint ({type(err).__name__}: "
                          f"{' '.join(str(err).split())[:160]}){hint}") from None
    try:
        rec = _Record(times=list(meta["times"]), steps=list(meta["steps"]),
                      energies={t: list(v) for t, v in meta["energies"].items()})
        for name in ("positions", "velocities", "omegas", "moments"):
            setattr(rec, name, list(arrays[f"rec__{name}"]))
        rec.forces = {t: list(arrays[f"force__{t}"]) for t in meta["force_terms"]}
        payload = {k: meta[k] for k in ("version", "scene_digest", "frame", "rng_state", "n_seg", "halvings",
                                        "wall_s", "dt_plan")}
        payload["state"] = {k.removeprefix("state__"): v for k, v in arrays.items() if k.startswith("state__")}
        payload["record"] = rec
    except (KeyError, TypeError, ValueError, AttributeError) as err:
        raise ConfigError(f"--resume: {path}: incomplete checkpoint (missing {err}){hint}") from None
    if len(rec.times) != int(payload["frame"]) + 1 or any(len(getattr(rec, n)) != len(rec.times)
                                                           for n in ("positions", "velocities", "omegas", "moments",
                                                                     "steps")):
        raise ConfigError(f"--resume: {path}: its frames do not match its frame counter{hint}")
    return payload


def _checkpoint_state(payload: dict, particles, path: Path):
    """The checkpoint's state, refused (:class:`ConfigError`, before anything is written)
    if its arrays do not fit the scene, are not finite or hold coincident spheres."""

    try:
        state = State.from_arrays(payload["state"])
    except (KeyError, TypeError, ValueError) as err:
        raise ConfigError(f"--resume: {path}: unreadable state ({err}); remove it or run "
                          "without --resume") from None
    n = particles.n
    for name in ("positions", "velocities", "omegas"):
        arr = getattr(state, name)
        if arr.shape != (n, 3):
            raise ConfigError(f"--resume: {path}: {name} has shape {arr.shape}, the scene has "
                              f"{n} spheres; remove it or run without --resume")
        if not np.all(np.isfinite(arr)):
            k = int(np.flatnonzero(~np.isfinite(arr).all(axis=1))[0])
            raise ConfigError(f"--resume: {path}: sphere {k} has non-finite {name} "
                              f"{arr[k].tolist()}; remove it or run without --resume")
    hit = _guard.coincident_pair(state.positions, particles.radius)
    if hit is not None:
        raise ConfigError(f"--resume: {path}: " + _guard.coincident_message(*hit, state.positions,
                                                                     particles.radius)
                          + "; remove it or run without --resume")
    return state


def _progress(enabled: bool | None, total: int, desc: str):
    from tqdm import tqdm

    if enabled is None:
        enabled = sys.stderr.isatty()
    return tqdm(total=total, desc=desc, unit="step", disable=not enabled, unit_scale=True,
                dynamic_ncols=True, leave=False)


def simulate(scene_or_name: Any, out_dir: str | Path, *, resume: bool = False,
             progress: bool | None = None, backend: str = "numba",
             frame_callback: Callable[[int, Any], None] | None = None,
             write_pictures: bool | None = None, dt_override: float | None = None,
             prepare_out: Callable[[Path], Any] | None = None) -> dict:
    """Run a scene and write its outputs into ``out_dir``.

    Parameters
    ----------
    scene_or_name : Scene, dict, TOML path or scenario name
    out_dir : path
        Output folder (created).
    resume : bool
        Continue from ``out_dir/checkpoint.npz`` if it exists (it must belong to the same
        scene and checkpoint version, checked before its arrays are read; no pickle);
        otherwise start from the beginning.
    progress : bool or None
        Show a tqdm progress bar; None: only on a terminal.
    backend : {"numba", "numpy"}
        Force backend of the integrator.
    frame_callback : callable(frame_index, state) or None
        Called after each recorded frame (tests use it to interrupt a run).
    write_pictures : bool or None
        Override ``output.plots`` / ``output.animation`` (None: as the scene says).
    dt_override : float or None
        Step [s] instead of the plan's.
    prepare_out : callable(path) or None
        Called instead of creating ``out_dir``, once every input (and the checkpoint) has
        been validated and right before the first file is written (``mrinav simulate``
        claims its run folder there, :func:`mrinav.io.claim_run_dir`).

    Returns
    -------
    dict — the summary (also written to ``out_dir/summary.json``).

    Raises
    ------
    ConfigError
        Invalid scene, or a checkpoint of another scene with ``resume=True``. Raised before
        any file is written.
    SimulationStopped
        The step guard refused the run.
    """

    t_start = time.perf_counter()
    prep = prepare(scene_or_name, dt_override=dt_override)
    scene, particles, plan = prep.scene, prep.particles, prep.plan
    physics, method = plan.physics, plan.integrator
    out = Path(out_dir)
    digest = scene_digest(scene)
    ck_path = out / CHECKPOINT
    payload = None
    if resume and not ck_path.exists() and (out / LEGACY_CHECKPOINT).exists():
        raise ConfigError(f"--resume: {out / LEGACY_CHECKPOINT} is a pickled checkpoint of an earlier mrinav "
                          "(not loaded: unpickling runs code); remove it or run without --resume")
    if resume and ck_path.exists():
        payload = _read_checkpoint(ck_path, digest)
        resumed = _checkpoint_state(payload, particles, ck_path)
        try:
            type(prep.rng.bit_generator)().state = payload["rng_state"]
        except (TypeError, ValueError, KeyError) as err:
            raise ConfigError(f"--resume: {ck_path}: bad generator state ({err}); remove it or run without "
                              "--resume") from None
    # the step policy: a user step above the guard's limit is refused or adapted up front
    dt = plan.dt
    try:
        dt = _guard.check_step(particles, physics, dt, method, policy=scene.integrator.policy)
    except _guard.StepRefused as err:
        raise SimulationStopped(str(err)) from None
    frames = scene.output.frames
    dt_frame = scene.t_end / (frames - 1)
    n_seg0 = max(1, int(math.ceil(dt_frame / dt - 1e-9)))
    if n_seg0 * (frames - 1) > scene.integrator.max_steps:
        raise SimulationStopped(
            f"the step guard allows dt = {dt:.3g} s, so t_end = {scene.t_end:g} s needs "
            f"{n_seg0 * (frames - 1)} steps, above integrator.max_steps = "
            f"{scene.integrator.max_steps}")
    if prepare_out is None:
        out.mkdir(parents=True, exist_ok=True)
    else:
        prepare_out(out)
    rng = prep.rng
    if payload is not None:
        state = resumed
        rng.bit_generator.state = payload["rng_state"]
        rec: _Record = payload["record"]
        k0 = int(payload["frame"])
        n_seg = int(payload["n_seg"])
        halvings = int(payload["halvings"])
        wall_before = float(payload["wall_s"])
    else:
        state = State.at_rest(prep.positions)
        rec = _Record()
        k0 = 0
        n_seg = n_seg0
        halvings = 0
        wall_before = 0.0
        _record_frame(rec, state, particles, physics, method, backend,
                      scene.output.force_history, 0)
    steps_done = rec.steps[-1]
    total_steps_est = steps_done + (frames - 1 - k0) * n_seg
    last_ck = time.perf_counter()
    t_loop = time.perf_counter()
    bar = _progress(progress, total_steps_est, scene.name)
    bar.update(steps_done)
    max_overlap = 0.5
    k = k0
    frame_state = state
    rng_at_frame = rng.bit_generator.state
    try:
        for k in range(k0, frames - 1):
            t_target = (k + 1) * dt_frame
            seg_start = state
            rng_at_frame = rng.bit_generator.state
            tries = 0
            while True:
                integ = make_integrator(method, backend=backend)
                h = (t_target - seg_start.t) / n_seg
                s = seg_start
                try:
                    for q in range(n_seg):
                        s = integ.step(s, particles, physics, h, rng)
                        if (q + 1) % 100 == 0 or q + 1 == n_seg:
                            _guard.check_state(s, integ.last, max_overlap=max_overlap, dt=h, method=method)
                    break
                except (_guard.StepRefused, FloatingPointError, ArithmeticError) as err:
                    if scene.integrator.policy == "refuse" or tries >= MAX_HALVINGS:
                        raise SimulationStopped(
                            f"{err} (segment {k} → {k + 1}, t = {seg_start.t:.4g} s; policy "
                            f"{scene.integrator.policy!r}, {tries} halvings tried)") from None
                    tries += 1
                    halvings += 1
                    n_seg *= 2
                    bar.total = bar.n + (frames - 1 - k) * n_seg
            # snap the time onto the frame grid (no drift from repeated additions)
            s.t = t_target if k + 1 < frames - 1 else scene.t_end
            state = s
            steps_done += n_seg
            _record_frame(rec, state, particles, physics, method, backend,
                          scene.output.force_history, steps_done)
            frame_state = state
            bar.update(n_seg)
            if frame_callback is not None:
                frame_callback(k + 1, state)
            now = time.perf_counter()
            if now - last_ck >= scene.output.checkpoint_every and k + 1 < frames - 1:
                _write_checkpoint(ck_path, _checkpoint_payload(
                    digest, k + 1, state, rng, rec, n_seg, halvings,
                    wall_before + now - t_loop, plan.dt))
                last_ck = now
    except KeyboardInterrupt:
        # save the last recorded frame's state and the generator state at that frame
        done = len(rec.times) - 1
        if done > k0 and abs(frame_state.t - rec.times[-1]) <= 1e-12 * abs(rec.times[-1]):
            if len(rec.times) - 1 == k:  # interrupted inside the segment after frame k
                rng.bit_generator.state = rng_at_frame
            _write_checkpoint(ck_path, _checkpoint_payload(
                digest, done, frame_state, rng, rec, n_seg, halvings,
                wall_before + time.perf_counter() - t_loop, plan.dt))
        bar.close()
        raise
    bar.close()
    wall_sim = wall_before + time.perf_counter() - t_loop

    summary = _write_outputs(out, scene, particles, plan, rec, steps_done, wall_sim,
                             halvings, n_seg, payload is not None, write_pictures)
    summary["wall_total_s"] = time.perf_counter() - t_start
    atomic_write_json(out / "summary.json", summary)
    ck_path.unlink(missing_ok=True)
    return summary


def _stack(rec: _Record) -> dict:
    arrays = {
        "times": np.array(rec.times),
        "positions": np.array(rec.positions),
        "velocities": np.array(rec.velocities),
        "omegas": np.array(rec.omegas),
        "moments": np.array(rec.moments),
        "steps": np.array(rec.steps, dtype=np.int64),
    }
    for term, vals in rec.forces.items():
        arrays[f"force_{term}"] = np.array(vals)
    for term, vals in getattr(rec, "energies", {}).items():
        arrays[f"energy_{term}"] = np.array(vals)
    return arrays


def _chain_history(scene: Scene, positions: np.ndarray, radii: np.ndarray):
    from mrinav.analysis import chain_statistics, clusters

    b0 = np.array(scene.field.B0, dtype=float)
    fdir = b0 if np.linalg.norm(b0) > 0 else None
    tol = scene.output.bond_tolerance
    labels = np.array([clusters(p, radii, tol) for p in positions])
    keys = ("n_chains", "mean_chain_length", "fraction_in_chains", "mean_angle_to_field_deg",
            "max_chain_length")
    hist = {k: [] for k in keys}
    stats = None
    for p in positions:
        stats = chain_statistics(p, radii, fdir, tol)
        for k2 in keys:
            v = stats[k2]
            hist[k2].append(np.nan if v is None else float(v))
    return labels, {k: np.array(v) for k, v in hist.items()}, stats


def _write_outputs(out: Path, scene: Scene, particles, plan, rec: _Record, n_steps: int,
                   wall_s: float, halvings: int, n_seg: int, resumed: bool,
                   write_pictures: bool | None) -> dict:
    from mrinav.viz import snapshots as viz
    from mrinav.analysis import agglomerate_properties, cluster_summary
    from mrinav.viz.export import write_npz, write_xyz

    arrays = _stack(rec)
    radii = particles.radius
    labels, hist, final = _chain_history(scene, arrays["positions"], radii)
    b0 = np.array(scene.field.B0, dtype=float)
    has_field = bool(np.linalg.norm(b0) > 0 or np.any(np.array(scene.field.gradient) != 0))
    write_npz(out / "trajectory.npz", radii=radii, magnetic_volume=particles.magnetic_volume,
              clusters=labels, plan_json=np.array(json.dumps(plan.to_dict())),
              scene_json=np.array(json.dumps(scene.model_dump(mode="json"))),
              **{f"chains_{k}": v for k, v in hist.items()}, **arrays)
    outputs = ["trajectory.npz"]
    if scene.output.xyz:
        write_xyz(out / "trajectory.xyz", arrays["times"], arrays["positions"], radii,
                  arrays["moments"], labels)
        outputs.append("trajectory.xyz")
    plots = scene.output.plots if write_pictures is None else write_pictures
    anim = scene.output.animation if write_pictures is None else write_pictures
    wk, ww = scene.walls.kind, scene.walls.width
    flow_text = ""
    if scene.flow.kind != "none":
        flow_text = f"{scene.flow.kind} flow, mean {scene.flow.mean_speed * 100:.3g} cm/s"
    if plots:
        if scene.output.snapshots > 0:
            idx = viz.plot_snapshots(out / "snapshots.png", arrays["times"], arrays["positions"],
                                     radii, labels, n=scene.output.snapshots, walls_kind=wk,
                                     width=ww, b0=b0, title=scene.name, flow_text=flow_text)
            outputs.append("snapshots.png")
            kf = idx[-1]
            viz.plot_snapshot(out / "snapshot_final.png", arrays["positions"][kf], radii,
                              labels[kf], walls_kind=wk, width=ww, b0=b0,
                              title=f"{scene.name}: t = {arrays['times'][kf] * 1e6:.4g} µs")
            outputs.append("snapshot_final.png")
        if rec.forces:
            viz.plot_forces(out / "forces.png", arrays["times"],
                            {t: arrays[f"force_{t}"] for t in rec.forces}, title=scene.name)
            outputs.append("forces.png")
        if has_field:
            viz.plot_chain_history(out / "chains.png", arrays["times"], hist,
                                   final["length_distribution"], title=scene.name)
            outputs.append("chains.png")
    if anim:
        viz.write_animation(out / "animation.gif", arrays["times"], arrays["positions"], radii,
                            labels, walls_kind=wk, width=ww, b0=b0,
                            max_frames=scene.output.animation_frames, title=scene.name)
        outputs.append("animation.gif")

    summary: dict = {
        "scene": scene.name,
        "seed": scene.seed,
        "n_particles": int(particles.n),
        "dim": scene.dim,
        "t_end_s": float(arrays["times"][-1]),
        "n_steps": int(n_steps),
        "dt_s": float(scene.t_end / (scene.output.frames - 1) / n_seg),
        "dt_halvings": int(halvings),
        "integrator": plan.integrator,
        "wall_s": float(wall_s),
        "particle_steps_per_s": float(particles.n * n_steps / wall_s) if wall_s > 0 else None,
        "frames": int(len(arrays["times"])),
        "resumed": bool(resumed),
        "plan": plan.to_dict(),
        "outputs": outputs,
    }
    if has_field:
        summary["chains"] = {k: final[k] for k in (
            "n_clusters", "fraction_in_chains", "mean_chain_length", "mean_angle_to_field_deg",
            "n_chains", "max_chain_length", "length_distribution", "fraction_linear",
            "mean_bow", "tilt_upper_deg", "tilt_lower_deg")}
    recs = cluster_summary(arrays["positions"][-1], radii, b0 if has_field else None,
                           scene.output.bond_tolerance)
    summary["agglomerates"] = [
        {"size": r["size"], "linear": r["linear"], "angle_to_field_deg": r["angle_to_field_deg"],
         **agglomerate_properties(arrays["positions"][-1][r["members"]], radii[r["members"]],
                                  particles.magnetic_volume[r["members"]]).to_dict()}
        for r in recs[:10]]
    summary["max_overlap_final"] = float(_max_overlap(arrays["positions"][-1], radii))
    summary["energies_J"] = {k[7:]: {"start": float(v[0]), "end": float(v[-1])}
                             for k, v in arrays.items() if k.startswith("energy_")}
    if scene.flow.kind == "poiseuille" and scene.dim == 2:
        summary["advection"] = _advection_profile(scene, arrays["times"], arrays["positions"])
    return summary


def _advection_profile(scene: Scene, times: np.ndarray, positions: np.ndarray,
                       bins: int = 5) -> list[dict]:
    """Mean x-displacement over the run per band of initial y, against the Poiseuille flow.

    The expected displacement of a sphere that follows its streamline is the time integral
    of ``u(y)``; with the quasi-steady pulsation this is ``∫ v̄(t) dt · (3/2)(1 − (2y/l)²)``.
    """

    w = scene.walls.width
    flow = Flow(kind="poiseuille", mean_speed=scene.flow.mean_speed, width=w,
                pulsatile_amplitude=scene.flow.pulsatile_amplitude,
                pulsatile_frequency=scene.flow.pulsatile_frequency, dim=2)
    vbar = np.array([flow.mean_speed_at(t) for t in times])
    travel = float(np.sum(0.5 * (vbar[1:] + vbar[:-1]) * np.diff(times)))  # ∫ v̄ dt
    y0 = positions[0][:, 1]
    dx = positions[-1][:, 0] - positions[0][:, 0]
    edges = np.linspace(-w / 2.0, w / 2.0, bins + 1)
    out = []
    for lo, hi in zip(edges[:-1], edges[1:]):
        sel = (y0 >= lo) & (y0 < hi)
        if not np.any(sel):
            continue
        yc = float(np.mean(y0[sel]))
        out.append({"y_m": yc, "n": int(sel.sum()), "mean_dx_m": float(dx[sel].mean()),
                    "poiseuille_dx_m": float(laws.poiseuille_channel_speed(
                        y0[sel], 1.0, w).mean() * travel)})
    return out


def _max_overlap(pos: np.ndarray, radii: np.ndarray) -> float:
    from mrinav.analysis import bond_pairs

    pairs = bond_pairs(pos, radii, tol=0.0)
    if len(pairs) == 0:
        return 0.0
    d = np.linalg.norm(pos[pairs[:, 0]] - pos[pairs[:, 1]], axis=1)
    xi = radii[pairs[:, 0]] + radii[pairs[:, 1]] - d
    return float(np.max(xi / np.minimum(radii[pairs[:, 0]], radii[pairs[:, 1]])))
