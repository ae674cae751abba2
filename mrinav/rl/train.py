"""``mrinav train``: PPO or SAC on a task of the ladder, on the batched SB3 VecEnv adapter.

:func:`train` runs one training and writes into ``out``:

| file | contents |
|---|---|
| ``policy.zip`` + ``policy.json`` | the final policy (SB3 zip) and its observation normalisation and provenance (:mod:`mrinav.rl.policy`) |
| ``best_policy.zip`` + ``best_policy.json`` | the policy of the best evaluation on the validation seeds |
| ``evaluations.json`` | every evaluation: environment steps, wall time, validation success with its Wilson interval, mean return, training success rate, load average |
| ``learning_curve.png`` | validation success and return against environment steps and against wall time |
| ``summary.json`` | command, seeds, hyperparameters and their sources, steps, wall time, steps/s, load average, final held-out evaluation of both policies, versions, files |
| ``hyperparams.toml`` | the resolved hyperparameters (``--hyperparams`` it to repeat the run) |
| ``tb/`` | TensorBoard logs (SB3's losses and rollout statistics, plus ``eval/*``) |

Seeds (:mod:`mrinav.rl.evaluate`): sub-environment ``i`` is seeded ``100·K + i``; the
evaluation callback uses the validation seeds 9000+, the final evaluation the held-out
seeds 9500+; the benchmark's seeds (10 000+) are never seen.
"""

from __future__ import annotations

import json
import math
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from mrinav.config import ConfigError

from .evaluate import HELDOUT_SEED_BASE, VALIDATION_SEED_BASE, evaluate, seed_block, training_seed
from .hyperparams import algo_kwargs, physics_of, resolve, task_id_of
from .policy import normalize, obs_normalization, save_policy


def _git_commit() -> str | None:
    try:
        here = Path(__file__).resolve().parent
        out = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, timeout=5)
        return out.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def _versions() -> dict:
    import gymnasium
    import stable_baselines3
    import torch

    import mrinav

    return {"mrinav": mrinav.__version__, "git_commit": _git_commit(), "stable_baselines3": stable_baselines3.__version__,
            "torch": torch.__version__, "gymnasium": gymnasium.__version__, "numpy": np.__version__,
            "python": platform.python_version()}


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(type(v))


def hyperparams_toml(hp, algo: str, sources: list[str]) -> str:
    lines = [f"# resolved hyperparameters of `mrinav train --algo {algo}` (sources: {'; '.join(sources)})"]
    for k, v in hp.model_dump().items():
        lines.append(f"# {k} = None (the default)" if v is None else f"{k} = {_toml_value(v)}")
    return "\n".join(lines) + "\n"


def effort_penalty_wrapper(venv, weight: float):
    """A VecEnv wrapper subtracting ``weight · mean(a²)`` (actions clipped to [−1, 1]) from the
    training reward; ``info["episode"]`` (the adapter's) keeps the environment's return."""
    from stable_baselines3.common.vec_env import VecEnvWrapper

    class EffortPenalty(VecEnvWrapper):
        def reset(self):
            return self.venv.reset()

        def step_async(self, actions):
            self._a = np.clip(np.asarray(actions, dtype=np.float64), -1.0, 1.0)
            self.venv.step_async(actions)

        def step_wait(self):
            obs, rew, done, infos = self.venv.step_wait()
            pen = weight * np.mean(self._a.reshape(len(rew), -1) ** 2, axis=1)
            return obs, (rew - pen).astype(np.float32), done, infos

    return EffortPenalty(venv)


def _make_callbacks(ctx: dict):
    from stable_baselines3.common.callbacks import BaseCallback

    class Progress(BaseCallback):
        """A tqdm bar over environment steps (postfix: last validation success)."""

        def _on_training_start(self) -> None:
            from tqdm import tqdm

            self.bar = tqdm(total=ctx["total_steps"], unit="step", unit_scale=True, desc=f"train {ctx['algo']}",
                            disable=not ctx["progress"], dynamic_ncols=True, mininterval=1.0)
            self.last = 0

        def _on_step(self) -> bool:
            n = self.num_timesteps
            self.bar.update(n - self.last)
            self.last = n
            if ctx["records"]:
                r = ctx["records"][-1]
                self.bar.set_postfix_str(f"val success {r['success_rate']:.2f}", refresh=False)
            return True

        def _on_training_end(self) -> None:
            self.bar.close()

    class Validation(BaseCallback):
        """Evaluates on the validation seeds every ``eval_freq`` steps; saves the best policy."""

        def _on_training_start(self) -> None:
            from collections import deque

            self.next_eval = 0
            self.episodes = deque(maxlen=100)     # the last 100 training boluses: (success, return)
            self._evaluate()

        def _on_step(self) -> bool:
            for info in self.locals.get("infos", ()):
                if "episode" in info:
                    self.episodes.append((bool(info.get("is_success", False)), float(info["episode"]["r"])))
            if self.num_timesteps >= self.next_eval:
                self._evaluate()
            return True

        def _on_training_end(self) -> None:
            if not ctx["records"] or ctx["records"][-1]["steps"] < self.num_timesteps:
                self._evaluate()

        def _evaluate(self) -> None:
            hp = ctx["hp"]
            norm = obs_normalization(self.model.get_env())
            model = self.model

            def act(obs):
                return model.predict(normalize(obs, norm), deterministic=True)[0]

            t0 = time.perf_counter()
            trains = max(1, math.ceil(hp.eval_episodes / hp.eval_boluses))
            res = evaluate(act, ctx["scenario"], seed_block(VALIDATION_SEED_BASE, trains), hp.eval_boluses)
            eval_s = time.perf_counter() - t0
            ctx["eval_wall"] += eval_s
            buf = [e[0] for e in self.episodes]
            rets = [e[1] for e in self.episodes]
            rec = {"steps": int(self.num_timesteps), "wall_s": time.perf_counter() - ctx["t0"],
                   "train_wall_s": time.perf_counter() - ctx["t0"] - ctx["eval_wall"],
                   "success_rate": res["success_rate"], "success_ci": res["success_ci"], "successes": res["successes"],
                   "n": res["n"], "mean_return": res["mean_return"], "mean_length": res["mean_length"],
                   "train_success_rate": float(np.mean(buf)) if buf else None,
                   "train_mean_return": float(np.mean(rets)) if rets else None,
                   "eval_s": eval_s, "load_1min": os.getloadavg()[0]}
            ctx["records"].append(rec)
            self.logger.record("eval/success_rate", rec["success_rate"])
            self.logger.record("eval/mean_return", rec["mean_return"])
            self.logger.record("eval/mean_length", rec["mean_length"])
            self.logger.record("eval/wall_s", rec["wall_s"])
            self.logger.record("time/load_1min", rec["load_1min"])
            if self.num_timesteps > 0:
                self.logger.dump(self.num_timesteps)
            key = (rec["success_rate"], rec["mean_return"])
            if ctx["best"] is None or key > ctx["best"][0]:
                ctx["best"] = (key, rec)
                save_policy(self.model, ctx["out"] / "best_policy.zip",
                            ctx["meta"](norm, selection=f"best validation evaluation (steps {rec['steps']})", rec=rec))
            from mrinav.io import atomic_write_json

            atomic_write_json(ctx["out"] / "evaluations.json", {"validation_seeds": res["seeds"],
                                                                "boluses": hp.eval_boluses, "records": ctx["records"]})
            self.next_eval = self.num_timesteps + hp.eval_freq

    return Progress(), Validation()


def plot_learning_curve(records: list[dict], path, title: str, references: dict | None = None) -> None:
    """Validation success and return against environment steps and wall time (2 × 2 panels)."""
    from matplotlib.figure import Figure

    from mrinav.viz.plotting import atomic_savefig

    fig = Figure(figsize=(9.0, 6.0))
    axes = fig.subplots(2, 2, squeeze=False)
    steps = np.array([r["steps"] for r in records])
    wall = np.array([r["wall_s"] for r in records]) / 60.0
    succ = np.array([r["success_rate"] for r in records])
    lo = np.array([r["success_ci"][0] for r in records])
    hi = np.array([r["success_ci"][1] for r in records])
    ret = np.array([r["mean_return"] for r in records])
    tr_s = np.array([np.nan if r["train_success_rate"] is None else r["train_success_rate"] for r in records])
    tr_r = np.array([np.nan if r["train_mean_return"] is None else r["train_mean_return"] for r in records])
    for col, (x, xl) in enumerate(((steps, "environment steps"), (wall, "wall time [min]"))):
        ax = axes[0][col]
        ax.fill_between(x, lo, hi, alpha=0.25, color="tab:blue", lw=0)
        ax.plot(x, succ, "-o", ms=2.5, color="tab:blue", label="validation (Wilson 95 %)")
        ax.plot(x, tr_s, "-", lw=0.8, color="0.5", label="training episodes (last 100)")
        for name, val in (references or {}).items():
            ax.axhline(val, ls="--", lw=0.8, color="0.3")
            ax.text(x[0] if len(x) else 0, val, f" {name}", fontsize=7, va="bottom", color="0.3")
        ax.set_ylim(-0.03, 1.03)
        ax.set_ylabel("success rate")
        ax.set_xlabel(xl)
        ax = axes[1][col]
        ax.plot(x, ret, "-o", ms=2.5, color="tab:orange", label="validation")
        ax.plot(x, tr_r, "-", lw=0.8, color="0.5", label="training episodes (last 100)")
        ax.set_ylabel("episode return")
        ax.set_xlabel(xl)
    axes[0][0].legend(fontsize=7, loc="lower right")
    axes[1][0].legend(fontsize=7, loc="lower right")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    atomic_savefig(fig, path)


def train(algo: str, task: str, total_steps: int | None, seed: int, out, *, n_envs: int | None = None,
          hyperparams=None, domain_randomization: bool = False, progress: bool = True,
          command: str | None = None, prepare_out=None, fluid=None) -> dict:
    """Train ``algo`` on ``task``; returns the summary (also written to ``out/summary.json``).

    ``fluid``: the carrier fluid of the training and evaluation environments, a spec of
    :func:`mrinav.fluids.fluid` (a name such as ``"water"``, a dict or a record; None: the
    task's own), recorded in ``summary.json`` and the policies' metadata (``training.fluid``).

    ``prepare_out(path)``: called instead of creating ``out`` once the inputs are validated,
    right before the first file is written (``mrinav train`` claims its run folder there,
    :func:`mrinav.io.claim_run_dir`)."""
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.utils import set_random_seed
    from stable_baselines3.common.vec_env import VecNormalize

    from mrinav.envs.mismatch import DomainRandomization
    from mrinav.envs.scenarios import make_scenario
    from mrinav.envs.sb3 import NavigateSB3VecEnv
    from mrinav.fluids import fluid_summary
    from mrinav.io import atomic_write_json, atomic_write_text

    tid, scn_name = task_id_of(task)
    hp, sources = resolve(algo, task, hyperparams, n_envs=n_envs)
    steps = int(total_steps if total_steps is not None else hp.n_timesteps)
    if steps < 1:
        raise ConfigError(f"--total-steps = {steps}: allowed ≥ 1")
    # the scenario (validated before anything is written): the task's, in ``fluid`` if given
    scenario = make_scenario(scn_name, physics=physics_of(tid), **({} if fluid is None else {"fluid": fluid}))
    fluid_rec = None if fluid is None else {"spec": fluid if isinstance(fluid, (str, dict)) else None,
                                            **fluid_summary(scenario.fluid)}
    first_seed = training_seed(int(seed), hp.n_envs)
    out = Path(out)
    if prepare_out is None:
        out.mkdir(parents=True, exist_ok=True)
    else:
        prepare_out(out)
    torch.set_num_threads(hp.torch_threads)
    set_random_seed(int(seed))
    domain = DomainRandomization() if domain_randomization else None
    env = NavigateSB3VecEnv(hp.n_envs, scenario, train_length=hp.train_length, train_as_episode=hp.train_as_episode,
                            domain=domain, worlds=hp.dr_worlds,
                            redraw_steps=hp.dr_redraw_steps, domain_seed=int(seed))
    env.seed(first_seed)
    base = effort_penalty_wrapper(env, hp.effort_penalty) if hp.effort_penalty > 0 else env
    venv = VecNormalize(base, norm_obs=hp.normalize_obs, norm_reward=hp.normalize_reward, clip_obs=hp.clip_obs,
                        gamma=getattr(hp, "gamma", 0.99))
    cls = {"ppo": PPO, "sac": SAC}[algo]
    model = cls("MlpPolicy", venv, seed=int(seed), device="cpu", verbose=0, tensorboard_log=str(out / "tb"),
                **algo_kwargs(hp))
    command = command or " ".join(["mrinav", "train", "--algo", algo, "--task", tid, "--total-steps", str(steps),
                                   "--seed", str(seed), "--out", str(out)]
                                  + (["--n-envs", str(n_envs)] if n_envs else [])
                                  + (["--hyperparams", str(hyperparams)] if hyperparams else [])
                                  + (["--domain-randomization"] if domain_randomization else [])
                                  + (["--fluid", json.dumps(fluid) if isinstance(fluid, dict) else str(fluid)]
                                     if isinstance(fluid, (str, dict)) else []))
    versions = _versions()
    dim = env.action_space.shape[0]
    training = {"command": command, "seed": int(seed), "training_env_seeds": [first_seed, first_seed + hp.n_envs - 1],
                "total_steps": steps, "hyperparameters": hp.model_dump(), "hyperparameter_sources": sources,
                "domain_randomization": domain.as_dict() if domain else None, "fluid": fluid_rec,
                "versions": versions}

    def meta(norm, selection: str, rec: dict | None = None, extra: dict | None = None) -> dict:
        m = {"algo": algo, "task": tid, "scenario": scn_name, "obs_size": int(env.observation_space.shape[0]),
             "action_dim": int(dim), "obs_normalization": norm, "selection": selection,
             "training": {**training, "env_steps": int(model.num_timesteps),
                          "wall_s": time.perf_counter() - ctx["t0"]}}
        if rec is not None:
            m["validation"] = {k: rec[k] for k in ("steps", "wall_s", "success_rate", "success_ci", "successes", "n",
                                                   "mean_return")}
        if extra:
            m.update(extra)
        return m

    ctx = {"hp": hp, "algo": algo, "scenario": scenario, "out": out, "records": [], "best": None, "meta": meta,
           "total_steps": steps, "progress": progress and sys.stderr.isatty(), "t0": time.perf_counter(),
           "eval_wall": 0.0}
    loads = [os.getloadavg()]
    interrupted = False
    cb = _make_callbacks(ctx)
    try:
        model.learn(total_timesteps=steps, callback=list(cb), tb_log_name=f"{algo}_{scn_name}_s{seed}",
                    progress_bar=False)
    except KeyboardInterrupt:
        interrupted = True
    wall = time.perf_counter() - ctx["t0"]
    loads.append(os.getloadavg())
    norm = obs_normalization(venv)
    final_rec = ctx["records"][-1] if ctx["records"] else None
    save_policy(model, out / "policy.zip", meta(norm, "final", final_rec))
    # final evaluation on held-out seeds (never selected on): the final and the best policy
    from .policy import Policy

    trains = max(1, math.ceil(hp.final_eval_episodes / hp.eval_boluses))
    heldout = seed_block(HELDOUT_SEED_BASE, trains)
    final_eval = {}
    for name in ("policy", "best_policy"):
        if not (out / f"{name}.zip").exists():
            continue
        pol = Policy(out / f"{name}.zip", torch_threads=hp.torch_threads)
        res = evaluate(pol.act, scenario, heldout, hp.eval_boluses)
        res.pop("episodes")
        final_eval[name] = res
        m = json.loads((out / f"{name}.json").read_text())
        m["heldout"] = res
        atomic_write_json(out / f"{name}.json", m)
    best_rec = ctx["best"][1] if ctx["best"] else None
    summary = {
        "algo": algo, "task": tid, "scenario": scn_name, "command": command, "seed": int(seed),
        "interrupted": interrupted, "env_steps": int(model.num_timesteps), "wall_s": wall,
        "eval_wall_s": ctx["eval_wall"], "env_steps_per_s": model.num_timesteps / max(wall - ctx["eval_wall"], 1e-9),
        "load_average": {"start": loads[0], "end": loads[-1],
                         "during_1min_mean": float(np.mean([r["load_1min"] for r in ctx["records"]])) if ctx["records"] else None,
                         "during_1min_max": float(np.max([r["load_1min"] for r in ctx["records"]])) if ctx["records"] else None},
        "cpu_count": os.cpu_count(), "hyperparameters": hp.model_dump(), "hyperparameter_sources": sources,
        "domain_randomization": domain.as_dict() if domain else None,
        "fluid": fluid_rec,     # None: the task's own fluid
        "seeds": {"training_envs": [first_seed, first_seed + hp.n_envs - 1],
                  "validation": [VALIDATION_SEED_BASE, VALIDATION_SEED_BASE + max(1, math.ceil(hp.eval_episodes / hp.eval_boluses)) - 1],
                  "heldout": [heldout[0], heldout[-1]], "boluses_per_train": hp.eval_boluses},
        "final_validation": final_rec, "best_validation": best_rec, "heldout": final_eval,
        "first_validation_at_least": {f"{t:.2f}": next((r["wall_s"] for r in ctx["records"] if r["success_rate"] >= t), None)
                                      for t in (0.5, 0.8, 0.9, 0.95)},
        "versions": versions,
        "files": ["policy.zip", "policy.json", "best_policy.zip", "best_policy.json", "evaluations.json",
                  "learning_curve.png", "summary.json", "hyperparams.toml", "tb/"],
    }
    atomic_write_text(out / "hyperparams.toml", hyperparams_toml(hp, algo, sources))
    if ctx["records"]:
        plot_learning_curve(ctx["records"], out / "learning_curve.png",
                            f"{algo.upper()} on {tid}, seed {seed}" + (" (domain randomisation)" if domain else ""))
    atomic_write_json(out / "summary.json", summary)
    return summary


def wilson_text(res: dict) -> str:
    lo, hi = res["success_ci"]
    return f"{res['successes']}/{res['n']} = {res['success_rate']:.3f} [{lo:.3f}, {hi:.3f}]"


__all__ = ["train", "plot_learning_curve", "hyperparams_toml", "wilson_text"]
