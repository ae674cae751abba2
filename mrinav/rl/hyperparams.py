"""Hyperparameters of ``mrinav train``: documented records and their per-task defaults.

Following the RL Zoo's convention (one hyperparameter file per algorithm, one entry per
environment id), the defaults live in ``mrinav/rl/hyperparams/ppo.toml`` and ``sac.toml``:
a ``[default]`` table and one table per task id, e.g.
``["mrinav/Navigate-tree_lookahead-v0"]``, whose keys override ``[default]``. A user file
(``mrinav train --hyperparams FILE.toml``) overrides both: its top-level keys apply to any
algorithm, keys in a ``[ppo]`` or ``[sac]`` table to that algorithm only (so one file can
serve both). ``--n-envs`` on the command line wins over every file. Every key is a field of
:class:`PPOHyperparams` or :class:`SACHyperparams` (a :class:`mrinav.config.Record`: unknown
keys and out-of-range values are one-line errors naming the field).

:func:`resolve` returns the record and the chain of sources it came from (recorded in the
run's ``summary.json`` and in the saved policy's metadata).
"""

from __future__ import annotations

import tomllib
from importlib import resources
from pathlib import Path
from typing import Literal

from pydantic import Field

from mrinav.config import ConfigError, Record, load, load_toml

ALGOS = ("ppo", "sac")


class TrainSettings(Record):
    """Settings every algorithm shares (environment, evaluation, network)."""

    n_envs: int = Field(16, ge=1, le=100)
    """Sub-environments of the batched SB3 VecEnv adapter (one compiled core) [-]."""
    n_timesteps: int = Field(1_000_000, ge=1)
    """Default training budget in environment steps (``--total-steps`` overrides) [-]."""
    normalize_obs: bool = True
    """Running mean/variance normalisation of the observation (VecNormalize); its statistics
    are saved with the policy (as JSON, no pickle) and applied by the ``rl:`` controller."""
    normalize_reward: bool = False
    """Scale rewards by the running std of the discounted return (training only)."""
    clip_obs: float = Field(10.0, gt=0.0)
    """Clip of the normalised observation [-]."""
    train_length: int | None = Field(None, ge=1)
    """Bolus trains in training (rungs with coil heat carried over): a sub-environment starts
    a fresh train after this many boluses (None: one endless train per sub-environment)."""
    train_as_episode: bool = False
    """With ``train_length``: the learner's episode is the whole train (bolus ends inside a
    train are not episode ends, the value bootstraps across them), so the cost of heating the
    coil for the boluses that follow enters the return."""
    effort_penalty: float = Field(0.0, ge=0.0)
    """Training only: an extra −w · mean(a²) per cycle added to the environment's reward (whose
    own effort term is −0.01 · mean(a²)), so that a command's cost in coil heat is felt within
    the bolus. Evaluations, curves and the benchmark use the environment's reward."""
    net_arch: list[int] = Field(default_factory=lambda: [64, 64])
    """Hidden layer sizes of the policy (and, separately, of the value function / critics)."""
    activation: Literal["tanh", "relu"] = "tanh"
    """Activation of the hidden layers."""
    eval_freq: int = Field(50_000, ge=1)
    """Evaluate every this many environment steps (on validation seeds) [-]."""
    eval_episodes: int = Field(64, ge=1)
    """Validation episodes (boluses) per evaluation [-]."""
    eval_boluses: int = Field(1, ge=1)
    """Boluses per validation train (1: every episode a fresh seeded reset; > 1: trains of
    this many boluses from one seeded reset, heat carried over, as the benchmark does)."""
    final_eval_episodes: int = Field(200, ge=1)
    """Episodes (boluses) of the final evaluation on held-out seeds [-]."""
    dr_worlds: int = Field(4, ge=1)
    """Domain randomisation only: world groups (one core each) among the sub-environments."""
    dr_redraw_steps: int = Field(2048, ge=1)
    """Domain randomisation only: vector steps between world redraws."""
    torch_threads: int = Field(1, ge=1)
    """``torch.set_num_threads`` during training (1 on a shared machine)."""


class PPOHyperparams(TrainSettings):
    """PPO (stable-baselines3 ``PPO``, ``MlpPolicy``)."""

    learning_rate: float = Field(3e-4, gt=0.0)
    """Adam step size (constant) [-]."""
    n_steps: int = Field(256, ge=1)
    """Steps per sub-environment per rollout (rollout = n_steps × n_envs) [-]."""
    batch_size: int = Field(512, ge=2)
    """Minibatch size [-]."""
    n_epochs: int = Field(10, ge=1)
    """Passes over each rollout [-]."""
    gamma: float = Field(0.99, gt=0.0, le=1.0)
    """Discount factor [-]."""
    gae_lambda: float = Field(0.95, ge=0.0, le=1.0)
    """GAE λ [-]."""
    clip_range: float = Field(0.2, gt=0.0)
    """PPO clip ε [-]."""
    ent_coef: float = Field(0.0, ge=0.0)
    """Entropy bonus [-]."""
    vf_coef: float = Field(0.5, ge=0.0)
    """Value-loss weight [-]."""
    max_grad_norm: float = Field(0.5, gt=0.0)
    """Gradient clipping [-]."""
    target_kl: float | None = Field(None, gt=0.0)
    """Early stop of the epochs at this approximate KL (None: off)."""
    log_std_init: float = 0.0
    """Initial log standard deviation of the Gaussian policy [-]."""
    ortho_init: bool = True
    """Orthogonal initialisation of the networks."""


class SACHyperparams(TrainSettings):
    """SAC (stable-baselines3 ``SAC``, ``MlpPolicy``)."""

    learning_rate: float = Field(3e-4, gt=0.0)
    """Adam step size (constant) [-]."""
    buffer_size: int = Field(300_000, ge=1)
    """Replay buffer size [transitions]."""
    learning_starts: int = Field(10_000, ge=0)
    """Transitions collected before the first update [-]."""
    batch_size: int = Field(256, ge=1)
    """Minibatch size [-]."""
    tau: float = Field(0.005, gt=0.0, le=1.0)
    """Polyak coefficient of the target critics [-]."""
    gamma: float = Field(0.99, gt=0.0, le=1.0)
    """Discount factor [-]."""
    train_freq: int = Field(1, ge=1)
    """Vector steps between updates (each vector step is n_envs transitions) [-]."""
    gradient_steps: int = Field(2, ge=-1)
    """Gradient steps per update (−1: as many as transitions collected) [-]."""
    ent_coef: str = "auto"
    """Entropy coefficient: ``"auto"``, ``"auto_0.1"`` (learned, initial value) or a number as text."""
    log_std_init: float = -3.0
    """Initial log std of the squashed Gaussian (SB3's default) [-]."""


def _default_file(algo: str) -> dict:
    text = resources.files("mrinav.rl").joinpath("hyperparams", f"{algo}.toml").read_text(encoding="utf-8")
    return tomllib.loads(text)


def task_id_of(task: str) -> tuple[str, str]:
    """``(task id, scenario name)`` from a task id (``-v0`` or ``-v1``) or a scenario name (its
    v0 id)."""
    from mrinav._registration import NO_V1, TASK_STEPS, task_id

    name, version = task, 0
    for v in (0, 1):
        if task.startswith("mrinav/Navigate-") and task.endswith(f"-v{v}"):
            name, version = task[len("mrinav/Navigate-"):-len(f"-v{v}")], v
    if name not in TASK_STEPS or (version == 1 and name in NO_V1):
        allowed = [task_id(n) for n in TASK_STEPS] + [task_id(n, 1) for n in TASK_STEPS if n not in NO_V1]
        raise ConfigError(f"--task = {task!r}: allowed {', '.join(allowed)} "
                          f"(or the scenario names {', '.join(TASK_STEPS)})")
    return task_id(name, version), name


def physics_of(tid: str) -> str:
    """The navigation physics (``"v0"``, ``"v1"``) of a task id from :func:`task_id_of`."""
    return "v1" if tid.endswith("-v1") else "v0"


def _task_key(table: dict, tid: str) -> str | None:
    """The key of a task's table in a defaults file: its own id, else (a v1 id) its v0 id's
    (same task and observation; only the body's motion differs); None if neither is there."""
    for key in (tid, tid[:-len("-v1")] + "-v0" if tid.endswith("-v1") else tid):
        if key in table:
            return key
    return None


def record_class(algo: str) -> type[TrainSettings]:
    if algo not in ALGOS:
        raise ConfigError(f"--algo = {algo!r}: allowed {', '.join(ALGOS)}")
    return PPOHyperparams if algo == "ppo" else SACHyperparams


def defaults(algo: str, task: str) -> dict:
    """The packaged defaults of ``algo`` for ``task`` (``[default]`` merged with the task's table)."""
    record_class(algo)
    tid, _ = task_id_of(task)
    table = _default_file(algo)
    out = dict(table.get("default", {}))
    key = _task_key(table, tid)
    out.update(table[key] if key else {})
    return out


def resolve(algo: str, task: str, user_file: str | Path | None = None, **cli) -> tuple[TrainSettings, list[str]]:
    """The hyperparameters of a run and their sources (packaged defaults, the user file, CLI)."""
    cls = record_class(algo)
    tid, _ = task_id_of(task)
    data = defaults(algo, task)
    key = _task_key(_default_file(algo), tid)
    sources = [f"mrinav/rl/hyperparams/{algo}.toml [default]" + (f" + [\"{key}\"]" if key else "")]
    if user_file is not None:
        user = load_toml(user_file)
        other = [a for a in ALGOS if a != algo]
        flat = {k: v for k, v in user.items() if k not in ALGOS}
        data.update(flat)
        data.update(user.get(algo, {}))
        for a in other:
            if a in user and not isinstance(user[a], dict):
                raise ConfigError(f"{user_file}: [{a}] must be a table")
        sources.append(str(user_file))
    given = {k: v for k, v in cli.items() if v is not None}
    if given:
        data.update(given)
        sources.append("command line: " + ", ".join(f"{k}={v}" for k, v in given.items()))
    hp = load(cls, data)
    if isinstance(hp, PPOHyperparams) and hp.batch_size > hp.n_steps * hp.n_envs:
        raise ConfigError(f"batch_size = {hp.batch_size}: allowed ≤ n_steps × n_envs = {hp.n_steps * hp.n_envs}")
    return hp, sources


def algo_kwargs(hp: TrainSettings) -> dict:
    """Keyword arguments of the SB3 algorithm constructor from the record."""
    import torch

    act = {"tanh": torch.nn.Tanh, "relu": torch.nn.ReLU}[hp.activation]
    if isinstance(hp, PPOHyperparams):
        return dict(learning_rate=hp.learning_rate, n_steps=hp.n_steps, batch_size=hp.batch_size, n_epochs=hp.n_epochs,
                    gamma=hp.gamma, gae_lambda=hp.gae_lambda, clip_range=hp.clip_range, ent_coef=hp.ent_coef,
                    vf_coef=hp.vf_coef, max_grad_norm=hp.max_grad_norm, target_kl=hp.target_kl,
                    policy_kwargs=dict(net_arch=dict(pi=list(hp.net_arch), vf=list(hp.net_arch)), activation_fn=act,
                                       log_std_init=hp.log_std_init, ortho_init=hp.ortho_init))
    ent = hp.ent_coef
    try:
        ent = float(ent)
    except ValueError:
        if not ent.startswith("auto"):
            raise ConfigError(f"ent_coef = {ent!r}: allowed 'auto', 'auto_<initial>' or a number") from None
    return dict(learning_rate=hp.learning_rate, buffer_size=hp.buffer_size, learning_starts=hp.learning_starts,
                batch_size=hp.batch_size, tau=hp.tau, gamma=hp.gamma, train_freq=hp.train_freq,
                gradient_steps=hp.gradient_steps, ent_coef=ent,
                policy_kwargs=dict(net_arch=list(hp.net_arch), activation_fn=act, log_std_init=hp.log_std_init))


def documented_fields(algo: str) -> list[tuple[str, str, str]]:
    """``(name, default, description)`` of every field (docs table)."""
    cls = record_class(algo)
    out = []
    for name, f in cls.model_fields.items():
        d = f.default_factory() if f.default_factory is not None else f.default
        out.append((name, repr(d), (f.description or "").replace("\n", " ")))
    return out


def defaults_table(algo: str, tasks=("phantom", "bifurcation_heat", "tree_lookahead")) -> str:
    """Markdown: every field of ``algo``'s record with its resolved default per task (docs/rl.md);
    bold where the packaged file sets a value other than the record's own default."""
    cls = record_class(algo)
    base = cls().model_dump()
    res = {t: resolve(algo, t)[0].model_dump() for t in tasks}
    lines = ["| key | " + " | ".join(tasks) + " | meaning |", "|---|" + "---|" * len(tasks) + "---|"]
    for name, f in cls.model_fields.items():
        cells = [f"**{res[t][name]}**" if res[t][name] != base[name] else str(res[t][name]) for t in tasks]
        doc = " ".join((f.description or "").split())
        lines.append(f"| `{name}` | " + " | ".join(cells) + f" | {doc} |")
    return "\n".join(lines) + "\n"


__all__ = ["ALGOS", "defaults_table", "TrainSettings", "PPOHyperparams", "SACHyperparams", "task_id_of", "physics_of", "record_class", "defaults",
           "resolve", "algo_kwargs", "documented_fields"]
