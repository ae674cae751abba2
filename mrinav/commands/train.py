"""``mrinav train``: train a PPO or SAC agent on a task (:mod:`mrinav.rl.train`)."""

from __future__ import annotations

import shlex
import sys

from mrinav.commands import add_command, add_overwrite
from mrinav.fluids import FLUID_OPTION_HELP


def register(sub) -> None:
    p = add_command(
        sub, "train", help="train an RL agent (PPO, SAC) on a task; policy, curves, TensorBoard, summary.json",
        description="Train a stable-baselines3 agent on the batched environment (the SB3 VecEnv adapter over the "
                    "shared core). Writes DIR/policy.zip + policy.json (final), DIR/best_policy.zip (best on the "
                    "validation seeds 9000+), DIR/learning_curve.png, DIR/evaluations.json, DIR/summary.json (with "
                    "the held-out evaluation on seeds 9500+), DIR/hyperparams.toml and TensorBoard logs in DIR/tb. "
                    "Hyperparameter defaults per task: mrinav/rl/hyperparams/{ppo,sac}.toml (docs/rl.md). "
                    "Use a trained policy as a controller with `mrinav bench controllers --controllers rl:DIR`.")
    p.add_argument("--algo", required=True, choices=["ppo", "sac"], help="algorithm")
    p.add_argument("--task", required=True,
                   help="task id mrinav/Navigate-<scenario>-v0 or -v1 (the v1 body motion), or the scenario name "
                        "(its v0 id; e.g. bifurcation_heat)")
    p.add_argument("--total-steps", type=int, default=None,
                   help="environment steps (default: the task's n_timesteps in the hyperparameter file)")
    p.add_argument("--seed", type=int, default=0, help="K: sub-environment i is seeded 100 K + i")
    p.add_argument("--out", required=True, help="output directory")
    add_overwrite(p)
    p.add_argument("--n-envs", type=int, default=None, help="sub-environments (default: the task's n_envs)")
    p.add_argument("--hyperparams", default=None, metavar="TOML",
                   help="TOML file overriding the defaults (top-level keys; [ppo]/[sac] tables per algorithm)")
    p.add_argument("--fluid", default=None, help=FLUID_OPTION_HELP + " (default: the task's)")
    p.add_argument("--domain-randomization", action="store_true",
                   help="train on worlds drawn over the benchmark's mismatch ranges (radius, magnetic volume, "
                        "flow ±20 %%, noise ×1–2, latency +0/+1)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args) -> int:
    from mrinav.config import ConfigError

    try:
        from mrinav.rl.train import train, wilson_text
    except ImportError as err:     # the rl extra is missing
        raise ConfigError(f"mrinav train needs the rl extra (pip install 'mrinav[rl]'): {err}") from None
    if args.n_envs is not None and args.n_envs < 1:
        raise ConfigError(f"--n-envs = {args.n_envs}: allowed ≥ 1")
    from mrinav.fluids import fluid_option

    fluid, _ = fluid_option(args.fluid)        # one line naming --fluid, before anything is written
    from mrinav.io import claim_run_dir

    run_dir = claim_run_dir(args.out, "train", overwrite=args.overwrite)
    command = "mrinav " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv[1:2] == ["train"] else None
    s = train(args.algo, args.task, args.total_steps, args.seed, args.out, n_envs=args.n_envs,
              hyperparams=args.hyperparams, domain_randomization=args.domain_randomization, fluid=fluid,
              progress=not args.no_progress, command=command, prepare_out=run_dir.start)
    run_dir.finish()
    print(f"{s['algo']} on {s['task']}: {s['env_steps']} steps in {s['wall_s']:.0f} s "
          f"({s['env_steps_per_s']:.0f} steps/s, load {s['load_average']['during_1min_mean'] or 0:.1f})")
    for name, res in s["heldout"].items():
        print(f"  held-out success ({name}): {wilson_text(res)}")
    print(f"  wrote {args.out}/summary.json, policy.zip, best_policy.zip, learning_curve.png, tb/")
    return 0
