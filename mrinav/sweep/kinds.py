"""The task kinds mrinav ships: ``simulate``, ``steerability``, ``navigate`` and ``train``.

Each kind is a record of its task fields (validated like every configuration: unknown key
or bad value → one-line :class:`mrinav.config.ConfigError`), a ``validate`` function that
returns the resolved specification, and a ``run`` function ``(spec, seed, task_dir) ->
dict`` (see :mod:`mrinav.sweep.registry`). Heavy modules are imported inside ``run``.

``simulate`` — one aggregation run (``mrinav simulate``):
    ``scene`` (a shipped scenario name or a TOML path, relative to the sweep file),
    ``overrides`` (scene fields, nested tables merge, unit strings allowed, e.g.
    ``{t_end = "20 us", field = {B0 = ["1 T", 0, 0]}}``), ``seed`` (default: the scene's),
    ``pictures`` (PNGs and GIF, default false), ``backend`` (``numba``/``numpy``). Writes
    the run's outputs (``trajectory.npz``, ``summary.json``, …) into the task folder;
    returns the summary's numbers (steps, step [s], chain statistics, largest agglomerate,
    final overlap, energies [J]) without the wall-clock fields.

``steerability`` — the steerability analysis (``mrinav steerability``):
    ``config`` (a TOML file of :class:`mrinav.steerability.SteerabilityConfig`, optional),
    ``overrides`` (its fields), ``observations`` (compute the paper's observations,
    default true), ``figures`` (write the figures and ``steerability.json`` into the task
    folder, default false). Returns the key numbers of ``steerability.json``: per vessel the
    smallest gradient for C_MD = 1 [T/m] and its λ, per vessel and gradient λ_opt, the
    optimal diameter [m], C_MD,max and whether it steers. Deterministic, no seed.

``navigate`` — one episode of ``mrinav/Navigate-v0`` (``mrinav navigate``):
    ``scenario`` (a preset name), ``policy`` (``zero``/``push``), ``seed`` (default: derived
    from the task hash), ``max_steps`` (default: the scenario's), ``overrides`` (scenario
    options: scanner, body, n_bodies, tracking, target, substeps, pulsatility, inertial,
    arrival_fraction, max_episode_steps), ``render`` (write ``episode.png``/``.gif``,
    default false). Returns success, steps, simulated time [s], segments, return, gradient
    statistics [T/m], tracking error [m] and the feasibility numbers.

``train`` — one ``mrinav train`` run (PPO/SAC on the batched SB3 adapter, :mod:`mrinav.rl.train`):
    ``algo`` (``ppo``/``sac``), ``task`` (a task id ``mrinav/Navigate-<scenario>-v0`` or the
    scenario name), ``seed`` (required, ``mrinav train --seed K``: sub-environment ``i`` is
    seeded ``100 K + i``, below the validation seeds), ``total_steps`` (default: the task's
    ``n_timesteps``), ``hyperparameters`` (fields of ``PPOHyperparams``/``SACHyperparams``
    over the packaged per-task defaults; resolved in full, so a change of the packaged
    defaults names new tasks), ``domain_randomization`` (default false). The run's output
    directory is ``run/`` inside the task folder (``policy.zip``, ``best_policy.zip``,
    ``summary.json``, ``learning_curve.png``, ``tb/``, …); returns the run's summary. Needs
    the ``rl`` extra.

The controller benchmark's episodes are the kind ``bench_controllers``, registered by
:mod:`mrinav.bench.controllers`.
"""

from __future__ import annotations

from typing import Any, Literal

from pydantic import Field

from mrinav.config import ConfigError, Record, load
from mrinav.sweep.registry import register_task_kind, resolve_spec_path

__all__ = ["SimulateTask", "SteerabilityTask", "NavigateTask", "TrainTask"]


def _validated(model, spec: dict):
    return load(model, spec)


# ---------------------------------------------------------------------------------------
# simulate
# ---------------------------------------------------------------------------------------


class SimulateTask(Record):
    """Fields of a ``simulate`` task."""

    scene: str
    """A shipped scenario name (e.g. ``chains-80``) or a scene TOML file (relative paths:
    from the sweep file's folder)."""
    overrides: dict[str, Any] = Field(default_factory=dict)
    """Scene fields replacing the scene's (nested tables merge; unit strings allowed)."""
    seed: int | None = Field(None, ge=0, le=2**63 - 1)
    """Seed of the run's random draws (default: the scene's ``seed``)."""
    pictures: bool = False
    """Write the PNGs and the GIF (slow; the trajectory and summary are always written)."""
    backend: Literal["numba", "numpy"] = "numba"
    """Force backend (numpy: the O(N²) reference)."""


def _scene_source(name: str) -> str:
    from mrinav.dem.scene import scenario_names

    if name in scenario_names():
        return name
    p = resolve_spec_path(name)
    if p.suffix == ".toml" or p.exists():
        return str(p)
    return name   # load_scene names the known scenarios


def validate_simulate(spec: dict) -> dict:
    """Resolve a ``simulate`` task: the scene's full content (with overrides and seed)."""
    from mrinav.dem.scene import load_scene

    t = _validated(SimulateTask, spec)
    over = dict(t.overrides)
    if t.seed is not None:
        over["seed"] = t.seed
    try:
        scene = load_scene(_scene_source(t.scene), **over)
    except ConfigError as err:
        raise ConfigError(f"scene {t.scene!r}: {err}") from None
    data = scene.model_dump(mode="json")
    return {"scene": data, "seed": scene.seed, "pictures": t.pictures, "backend": t.backend}


_SIM_KEYS = ("scene", "n_particles", "dim", "t_end_s", "n_steps", "dt_s", "dt_halvings", "integrator", "frames",
             "max_overlap_final", "energies_J")


def run_simulate(spec: dict, seed: int | None, task_dir) -> dict:
    """Run the scene into ``task_dir``; the summary's numbers (no wall-clock fields)."""
    from mrinav.dem.scene import load_scene
    from mrinav.dem.simulate import simulate

    scene = load_scene({**spec["scene"], "seed": int(seed)})
    s = simulate(scene, task_dir, progress=False, backend=spec["backend"], write_pictures=spec["pictures"])
    out = {k: s[k] for k in _SIM_KEYS if k in s}
    if "chains" in s:
        out["chains"] = s["chains"]
    aggs = s.get("agglomerates") or []
    out["n_agglomerates_listed"] = len(aggs)
    if aggs:
        out["largest_agglomerate"] = aggs[0]
    out["files"] = [*s["outputs"], "summary.json"]
    return out


# ---------------------------------------------------------------------------------------
# steerability
# ---------------------------------------------------------------------------------------


class SteerabilityTask(Record):
    """Fields of a ``steerability`` task."""

    config: str | None = None
    """A TOML file of SteerabilityConfig fields (relative paths: from the sweep file's folder)."""
    overrides: dict[str, Any] = Field(default_factory=dict)
    """SteerabilityConfig fields (model, duty_cycle, magnetic_fraction, gradients, vessels, …)."""
    observations: bool = True
    """Also compute the paper's observations (i)–(iii) (about 0.1 s)."""
    figures: bool = False
    """Write the Fig. 2 figures and ``steerability.json`` into the task folder."""


def validate_steerability(spec: dict) -> dict:
    """Resolve a ``steerability`` task: the full configuration."""
    from mrinav.steerability import SteerabilityConfig

    t = _validated(SteerabilityTask, spec)
    src = str(resolve_spec_path(t.config)) if t.config else None
    try:
        cfg = load(SteerabilityConfig, src, **t.overrides)
    except ConfigError as err:
        raise ConfigError(f"overrides: {err}") from None
    return {"config": cfg.model_dump(mode="json"), "observations": t.observations, "figures": t.figures}


def run_steerability(spec: dict, seed: int | None, task_dir) -> dict:
    """The key numbers of ``steerability.json`` for the task's configuration."""
    from mrinav import steerability as st

    cfg = load(st.SteerabilityConfig, spec["config"])
    if spec["figures"]:
        res = st.write_outputs(cfg, task_dir)
    else:
        res = st.analyse(cfg)
        if spec["observations"]:
            res["observations"] = st.observations(cfg)
    vessels = {}
    for v in res["vessels"]:
        vessels[v["name"]] = {
            "min_gradient_for_steering_T_per_m": v["min_gradient_for_steering_T_per_m"],
            "lambda_at_min_gradient": v["lambda_at_min_gradient"],
            "gradients": {f"{c['gradient_T_per_m'] * 1e3:g}mT_per_m": {
                "lambda_opt": c["lambda_opt"], "particle_diameter_opt_m": c["particle_diameter_opt_m"],
                "c_md_max": c["c_md_max"], "steerable": c["steerable"]} for c in v["curves"]},
        }
    out = {"model": res["model"], "vessels": vessels}
    if spec["observations"] or spec["figures"]:
        out["observations"] = res["observations"]
    return out


# ---------------------------------------------------------------------------------------
# navigate
# ---------------------------------------------------------------------------------------


class NavigateTask(Record):
    """Fields of a ``navigate`` task."""

    scenario: str = "phantom"
    """Scenario preset: phantom, phantom_swarm, tree3d, artery_clinical, arteriole_bead."""
    policy: Literal["zero", "push"] = "push"
    """Baseline policy (controllers: the ``bench_controllers`` kind of the controller benchmark)."""
    seed: int | None = Field(None, ge=0, le=2**32 - 1)
    """Episode seed (default: derived from the task's hash)."""
    max_steps: int | None = Field(None, ge=1, le=1_000_000)
    """Time limit in cycles (default: the scenario's)."""
    overrides: dict[str, Any] = Field(default_factory=dict)
    """Scenario options (scanner, body, n_bodies, tracking, target, substeps, pulsatility,
    inertial, arrival_fraction, max_episode_steps, fluid — a name or a table of
    :func:`mrinav.fluids.fluid`, physics, tolerance)."""
    render: bool = False
    """Write ``episode.png`` and ``episode.gif`` into the task folder."""


def validate_navigate(spec: dict) -> dict:
    """Resolve a ``navigate`` task (builds the scenario once to check the options)."""
    from mrinav.envs.scenarios import make_scenario

    t = _validated(NavigateTask, spec)
    try:
        make_scenario(t.scenario, **t.overrides)
    except ConfigError as err:
        raise ConfigError(f"scenario {t.scenario!r}: {err}") from None
    except TypeError as err:   # a preset given an option it does not take
        raise ConfigError(f"scenario {t.scenario!r}: overrides: {err}") from None
    return t.model_dump(mode="json")


def run_navigate(spec: dict, seed: int | None, task_dir) -> dict:
    """One episode; the summary's numbers (without the scanner/body/plan echo)."""
    from mrinav.envs.navigate_run import play_episode, write_episode
    from mrinav.envs.scenarios import make_scenario

    scn = make_scenario(spec["scenario"], **spec["overrides"])
    summary, hist, target = play_episode(scn, spec["policy"], seed=int(seed), max_steps=spec["max_steps"])
    summary["scenario"] = spec["scenario"]
    summary["fluid"] = {"name": scn.fluid.name, "viscosity_pa_s": scn.fluid.viscosity,
                        "density_kg_m3": scn.fluid.density}
    for k in ("scanner", "body", "plan"):
        summary.pop(k, None)
    if spec["render"]:
        summary["files"] = write_episode(scn, hist, target, task_dir)
    return summary


# ---------------------------------------------------------------------------------------
# train
# ---------------------------------------------------------------------------------------


class TrainTask(Record):
    """Fields of a ``train`` task (one ``mrinav train`` run)."""

    algo: Literal["ppo", "sac"]
    """Algorithm (stable-baselines3 PPO or SAC)."""
    task: str
    """Task id ``mrinav/Navigate-<scenario>-v0`` or the scenario name (e.g. ``phantom``)."""
    seed: int = Field(ge=0, le=89)
    """``mrinav train --seed K``: sub-environment ``i`` is seeded ``100 K + i`` (below the
    validation seeds 9000+; ``100 K + n_envs ≤ 9000``)."""
    total_steps: int | None = Field(None, ge=1, le=10**9)
    """Environment steps (default: the task's ``n_timesteps``)."""
    hyperparameters: dict[str, Any] = Field(default_factory=dict)
    """Fields of ``PPOHyperparams``/``SACHyperparams`` replacing the packaged per-task
    defaults (``mrinav/rl/hyperparams/{ppo,sac}.toml``), e.g. ``{n_envs = 4, learning_rate = 1e-3}``."""
    domain_randomization: bool = False
    """Train on worlds drawn over the benchmark's mismatch ranges (``--domain-randomization``)."""


#: The run's output directory inside the task folder.
TRAIN_RUN_DIR = "run"
#: The resolved hyperparameters written for ``mrinav train --hyperparams`` (inside the task folder).
TRAIN_HYPERPARAMS = "hyperparams_in.toml"


def _rl_available() -> None:
    import importlib.util

    for mod in ("stable_baselines3", "torch"):
        if importlib.util.find_spec(mod) is None:
            raise ConfigError(f"kind = 'train' needs the rl extra (pip install 'mrinav[rl]'): {mod} is not installed")


def validate_train(spec: dict) -> dict:
    """Resolve a ``train`` task: the task id and every hyperparameter (packaged defaults +
    the task's ``hyperparameters``), validated like ``mrinav train``'s."""
    t = _validated(TrainTask, spec)
    _rl_available()
    from mrinav.rl.evaluate import training_seed
    from mrinav.rl.hyperparams import resolve, task_id_of

    try:
        tid, _ = task_id_of(t.task)
    except ConfigError as err:
        raise ConfigError(str(err).replace("--task", "task", 1)) from None
    try:
        hp, _ = resolve(t.algo, tid, None, **t.hyperparameters)
    except ConfigError as err:
        raise ConfigError(f"hyperparameters: {err}") from None
    try:
        training_seed(t.seed, hp.n_envs)
    except ConfigError as err:
        raise ConfigError(str(err).replace("--seed", "seed", 1)) from None
    steps = int(t.total_steps if t.total_steps is not None else hp.n_timesteps)
    return {"algo": t.algo, "task": tid, "seed": t.seed, "total_steps": steps,
            "hyperparameters": hp.model_dump(mode="json"), "domain_randomization": t.domain_randomization}


def run_train(spec: dict, seed: int | None, task_dir) -> dict:
    """Train into ``task_dir/run``; the run's summary (paths in it relative to the task folder)."""
    from pathlib import Path

    from mrinav.io import atomic_write_json, atomic_write_text
    from mrinav.rl.hyperparams import record_class
    from mrinav.rl.train import hyperparams_toml, train

    task_dir = Path(task_dir)
    hp = load(record_class(spec["algo"]), spec["hyperparameters"])
    hp_file = task_dir / TRAIN_HYPERPARAMS
    atomic_write_text(hp_file, hyperparams_toml(hp, spec["algo"], ["the sweep task's resolved hyperparameters"]))
    out = task_dir / TRAIN_RUN_DIR
    command = " ".join(["mrinav", "train", "--algo", spec["algo"], "--task", spec["task"], "--total-steps",
                        str(spec["total_steps"]), "--seed", str(int(seed)), "--out", TRAIN_RUN_DIR,
                        "--hyperparams", TRAIN_HYPERPARAMS]
                       + (["--domain-randomization"] if spec["domain_randomization"] else []))
    summary = train(spec["algo"], spec["task"], spec["total_steps"], int(seed), out, hyperparams=hp_file,
                    domain_randomization=spec["domain_randomization"], progress=False, command=command)
    if summary["hyperparameters"] != spec["hyperparameters"]:
        diff = sorted(k for k in spec["hyperparameters"] if summary["hyperparameters"].get(k) != spec["hyperparameters"][k])
        raise RuntimeError(f"the run's hyperparameters differ from the task's in {', '.join(diff)} "
                           "(a None value the packaged defaults set cannot be written to TOML)")
    # paths relative to the task folder (it is renamed from its .part name when the task ends)
    summary["hyperparameter_sources"] = [TRAIN_HYPERPARAMS if s == str(hp_file) else s
                                         for s in summary["hyperparameter_sources"]]
    summary["out"] = TRAIN_RUN_DIR
    atomic_write_json(out / "summary.json", summary)
    return summary


# ---------------------------------------------------------------------------------------
# aggregation (the studies of mrinav.aggregation; imported when a task is validated or run)
# ---------------------------------------------------------------------------------------


def validate_aggregation(spec: dict) -> dict:
    """:func:`mrinav.aggregation.validate_aggregation_task`."""
    from mrinav.aggregation import validate_aggregation_task

    return validate_aggregation_task(spec)


def run_aggregation(spec: dict, seed: int | None, task_dir) -> dict:
    """:func:`mrinav.aggregation.run_aggregation_task`."""
    from mrinav.aggregation import run_aggregation_task

    return run_aggregation_task(spec, seed, task_dir)


register_task_kind("simulate", run_simulate, validate_simulate, uses_seed=True,
                   description="one aggregation run (mrinav simulate): scene + overrides")
register_task_kind("steerability", run_steerability, validate_steerability, uses_seed=False,
                   description="the steerability analysis (mrinav steerability): config overrides")
register_task_kind("navigate", run_navigate, validate_navigate, uses_seed=True,
                   description="one Navigate-v0 episode (mrinav navigate): scenario, policy, seed")
register_task_kind("train", run_train, validate_train, uses_seed=False,
                   description="one RL training run (mrinav train): algo, task, seed, hyperparameters")
register_task_kind("aggregation", run_aggregation, validate_aggregation, uses_seed=True,
                   description="aggregation studies of the simulator: size, thermal, breakup, "
                   "breakup_threshold (mrinav.aggregation)")
