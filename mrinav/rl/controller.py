"""A trained policy as a controller: ``rl:PATH`` in :func:`mrinav.controllers.make_controller`
and ``mrinav bench controllers --controllers rl:PATH``.

``PATH`` is a policy zip (with its ``.json`` record beside it), a ``mrinav train`` output
directory (its ``best_policy.zip``, else ``policy.zip``) or the name of a shipped policy
(:func:`mrinav.rl.policy.shipped_policies`, e.g. ``rl:ppo_tree_lookahead``). A bare name is
only ever a shipped policy (a file of that name in the working folder is not looked at; name
it as a path, ``rl:./NAME.zip``). The file is loaded once per process (SB3 zips are pickles:
only the package's own files and paths the user gives are loaded).

The controller is built from the scenario (as every controller) and checks that the policy
was trained for it: a policy of another scenario, of the other navigation physics (a policy
trained on a ``-v0`` id does not claim a ``-v1`` rung, nor the reverse; setting
``any_physics=True`` allows such a transfer on purpose) or in another carrier fluid raises
:class:`mrinav.controllers.base.NotApplicable` (the benchmark then skips that cell). ``act``
sees the observation only — the environment's observation, normalised with the statistics
saved with the policy — and returns the deterministic action, limited by
:class:`~mrinav.controllers.base.CommandLimits` like every controller's.
"""

from __future__ import annotations

import functools

import numpy as np
from pydantic import Field

from mrinav.config import Record
from mrinav.controllers.base import Controller, NotApplicable, register_prefix

from .policy import Policy, resolve_path


class RlSettings(Record):
    """Settings of an ``rl:`` controller."""

    torch_threads: int = Field(1, ge=1, le=64)
    """``torch.set_num_threads`` when the policy is loaded (1: a decision is a tiny MLP)."""

    any_physics: bool = False
    """Act on a rung of the other navigation physics than the policy's task (v0 ↔ v1, the same
    observation layout): a transfer study. Off: such a rung is not applicable."""


@functools.lru_cache(maxsize=32)
def _load(path: str, threads: int) -> Policy:
    return Policy(path, torch_threads=threads)


class RlController(Controller):
    """A stable-baselines3 policy trained by ``mrinav train`` (see the module docstring)."""

    name = "rl"
    Settings = RlSettings
    policy_path: str = ""

    def build(self) -> None:
        pol = _load(str(resolve_path(self.policy_path)), self.settings.torch_threads)
        scn = self._scenario_name
        if pol.scenario != scn:
            raise NotApplicable(f"rl:{self.policy_path} was trained on {pol.task}; it does not act in {scn!r}")
        want = getattr(self, "_physics", "v0")
        if policy_physics(pol) != want and not self.settings.any_physics:
            raise NotApplicable(f"rl:{self.policy_path} was trained on {pol.task} (physics {policy_physics(pol)}); "
                                f"this rung runs physics {want} (any_physics=True to transfer it anyway)")
        mine, theirs = fluid_key(self._fluid), policy_fluid_key(pol)
        if theirs is not None and mine != theirs:
            raise NotApplicable(f"rl:{self.policy_path} was trained in {theirs[0]} ({theirs[1]:g} Pa·s, "
                                f"{theirs[2]:g} kg/m³); this rung's fluid is {mine[0]} ({mine[1]:g} Pa·s, "
                                f"{mine[2]:g} kg/m³)")
        n = self.knowledge.layout.size
        if pol.obs_size != n or pol.action_dim != self.knowledge.dim:
            raise NotApplicable(f"rl:{self.policy_path}: observation {pol.obs_size}, action {pol.action_dim}; "
                                f"{scn!r} has {n}, {self.knowledge.dim}")
        self.policy = pol

    def __init__(self, scenario, **settings):
        self._scenario_name = scenario.name
        self._physics = getattr(scenario, "physics", "v0")
        self._fluid = getattr(scenario, "fluid", None)
        super().__init__(scenario, **settings)

    def command(self, observation: np.ndarray) -> np.ndarray:
        return self.policy.act(observation)

    def design(self) -> dict:
        m = self.policy.meta
        out = {"policy": str(self.policy.path), "algo": m["algo"], "task": m["task"], "selection": m.get("selection"),
               "command": m["training"]["command"], "seed": m["training"]["seed"],
               "env_steps": m["training"].get("env_steps"), "wall_s": m["training"].get("wall_s")}
        if "heldout" in m:
            out["heldout_success"] = m["heldout"]["success_rate"]
        return out


def policy_physics(pol: Policy) -> str:
    """The navigation physics (``"v0"``, ``"v1"``) of the task ``pol`` was trained on."""
    from .hyperparams import physics_of

    return physics_of(str(pol.task))


def fluid_key(f) -> tuple[str, float, float] | None:
    """``(name, viscosity [Pa·s], density [kg/m³])`` of a fluid record (None: none given)."""
    if f is None:
        return None
    return (str(f.name), float(f.viscosity), float(f.density))


@functools.lru_cache(maxsize=64)
def _task_fluid(scenario: str, physics: str) -> tuple[str, float, float] | None:
    from mrinav.config import ConfigError
    from mrinav.envs.scenarios import make_scenario

    try:
        return fluid_key(make_scenario(scenario, physics=physics).fluid)
    except (ConfigError, KeyError, ValueError):      # not a preset: nothing to compare against
        return None


def policy_fluid_key(pol: Policy) -> tuple[str, float, float] | None:
    """The carrier fluid ``pol`` was trained in: ``training.fluid`` of its record when
    ``mrinav train --fluid`` set one, else the task's own (its preset's default; None when
    the scenario is not a preset)."""
    rec = (pol.meta.get("training") or {}).get("fluid")
    if rec:
        return (str(rec["name"]), float(rec["viscosity_pa_s"]), float(rec["density_kg_m3"]))
    return _task_fluid(str(pol.scenario), policy_physics(pol))


def rl_factory(path: str):
    """The factory of ``rl:PATH`` (a subclass of :class:`RlController` bound to the path)."""
    if not path:
        from mrinav.config import ConfigError
        raise ConfigError("controller 'rl:': give a policy path, e.g. rl:runs/ppo/best_policy.zip")
    resolve_path(path)    # a one-line error for a missing file, before any episode
    return type("RlController", (RlController,), {"policy_path": path, "name": f"rl:{path}"})


register_prefix("rl", rl_factory)

__all__ = ["RlController", "RlSettings", "rl_factory"]
