"""Batched ``mrinav/Navigate-v0``: the same :class:`~mrinav.envs._core.NavigateCore` at B = num_envs.

Created by ``gym.make_vec("mrinav/Navigate-v0", num_envs=N, vectorization_mode="vector_entry_point")``.
Sub-environment ``i`` seeded with ``seed + i`` produces exactly the episodes of the single
environment seeded with ``seed + i`` (tests check it). Autoreset follows gymnasium's
``NEXT_STEP`` mode; the time limit (``max_episode_steps``) truncates inside the vector env,
like gymnasium's own vector environments.

Arguments as :class:`~mrinav.envs.navigate.NavigateEnv` (reward weights included), plus
``num_envs``, ``max_episode_steps``, ``parallel`` and ``render_envs``. ``reset(options=...)``
takes ``target`` and ``start_offset`` (applied to every sub-environment of that reset; the
autoresets inside ``step`` draw as usual); ``body`` is refused. ``render()``
(``render_mode="rgb_array"``) returns a tuple of frames, one per sub-environment of
``render_envs`` (default: all), each with that environment's own episode history (kept only
when a render mode is set). ``get_state()`` / ``set_state()`` copy and restore every
sub-environment (core arrays, generators, step counters, autoreset flags).
"""

from __future__ import annotations

import copy
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ._checks import check_float_actions
from ._core import EFFORT_WEIGHT, OBS_BOUND, TERMINAL_REWARD, NavigateCore, observation_layout
from .navigate import (_target_index, apply_reset_options, check_reset_options, core_params, key_from, reward_weights,
                       swarm_core_params)
from .scenarios import Scenario, resolve_scenario


class NavigateVectorEnv(VectorEnv):
    """``num_envs`` navigation environments stepped together (see :class:`NavigateEnv`)."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 15, "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, max_episode_steps: int | None | str = "scenario", scenario: str | Scenario = "phantom",
                 *, privileged: bool = False, render_mode: str | None = None, parallel: bool = False,
                 render_envs=None, progress_weight: float = 1.0, terminal_reward: float = TERMINAL_REWARD,
                 effort_weight: float = EFFORT_WEIGHT, world=None, **overrides: Any):
        self.scenario = resolve_scenario(scenario, overrides)
        self.world = world
        self.num_envs = int(num_envs)
        # "scenario": the scenario's own limit (as gym.make's TimeLimit and `mrinav navigate`)
        self.max_episode_steps = (self.scenario.max_episode_steps if max_episode_steps == "scenario"
                                  else max_episode_steps)
        self.privileged = bool(privileged)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode = {render_mode!r}: allowed None or 'rgb_array'")
        self.render_mode = render_mode
        self.render_envs = list(range(self.num_envs)) if render_envs is None else [int(i) for i in render_envs]
        if any(not 0 <= i < self.num_envs for i in self.render_envs):
            raise ValueError(f"render_envs = {render_envs!r}: allowed indices in [0, {self.num_envs - 1}]")
        self.reward_weights = {"progress_weight": float(progress_weight), "terminal_reward": float(terminal_reward),
                               "effort_weight": float(effort_weight)}
        self._w = reward_weights(progress_weight, terminal_reward, effort_weight)
        self.params = core_params(self.scenario, self.privileged, world)
        rnd, ti = _target_index(self.scenario)
        self.core = NavigateCore(self.params, self.num_envs, rnd, ti, parallel=parallel, ladder=self.scenario.ladder,
                                 swarm=swarm_core_params(self.scenario))
        d = self.params.dim
        self.single_action_space = spaces.Box(-1.0, 1.0, (d,), dtype=np.float32)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        #: names, slices and units of the observation's fields (:class:`mrinav.envs.ObservationLayout`)
        self.observation_layout = observation_layout(self.params, self.scenario.ladder, self.scenario.swarm)
        self.metadata = {**type(self).metadata, "observation_layout": self.observation_layout}
        n = self.observation_layout.size
        self.single_observation_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (n,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.steps = np.zeros(self.num_envs, dtype=np.int64)
        self.prev_done = np.zeros(self.num_envs, dtype=np.bool_)
        self._rngs: list[np.random.Generator] | None = None
        #: the info masks (every entry is set for every environment): one read-only array
        self._all = np.ones(self.num_envs, dtype=np.bool_)
        self._all.flags.writeable = False
        #: per sub-environment episode histories (only with a render mode)
        self._histories: list[list[dict]] | None = None
        self._renderer = None

    def _seed_all(self, seed: int | list[int] | None) -> None:
        if seed is None:
            seeds = [None] * self.num_envs
        elif isinstance(seed, int):
            seeds = [seed + i for i in range(self.num_envs)]
        else:
            seeds = list(seed)
        self._rngs = [seeding.np_random(s)[0] for s in seeds]
        for i, r in enumerate(self._rngs):
            self.core.keys[i] = key_from(r)
        self.core.episode[:] = 0

    def reset(self, *, seed: int | list[int] | None = None, options: dict | None = None):
        opts = check_reset_options(options, self.params, "Navigate-v0 (vector).reset", allow_body=False)
        super().reset(seed=seed if isinstance(seed, int) or seed is None else None)
        if seed is not None or self._rngs is None:
            self._seed_all(seed)
        else:
            self.core.episode += np.uint64(1)
        every = np.ones(self.num_envs, dtype=np.bool_)
        self.core.reset(every)
        apply_reset_options(self.core, every, opts)
        self.steps[:] = 0
        self.prev_done[:] = False
        if self.render_mode is not None:
            self._histories = [[self._snapshot(i)] for i in range(self.num_envs)]
        return self.core.obs.copy(), {}

    def step(self, actions):
        c = self.core
        if self.prev_done.any():   # the step discarded by the autoreset must not heat the next bolus's coil
            rms_done = c.rms[self.prev_done].copy()
        c.step(check_float_actions(actions, self.action_space.shape, "Navigate-v0 (vector).step", batched=True))
        self.steps += 1
        parts = c.parts.copy() if self._w is None else c.parts * self._w
        reward = parts.sum(axis=1)
        terminated = c.terminated.copy()
        truncated = (self.steps >= self.max_episode_steps) if self.max_episode_steps else np.zeros_like(terminated)
        m = self.prev_done
        if m.any():
            c.rms[m] = rms_done
            c.episode[m] += np.uint64(1)
            c.reset(m)
            self.steps[m] = 0
            reward[m] = 0.0
            parts[m] = 0.0
            terminated[m] = False
            truncated[m] = False
        if self._histories is not None:
            for i in range(self.num_envs):
                if m[i]:
                    self._histories[i] = [self._snapshot(i)]
                else:
                    self._histories[i].append(self._snapshot(i))
        self.prev_done = terminated | truncated
        info = {"reward_progress": parts[:, 0], "reward_terminal": parts[:, 1], "reward_effort": parts[:, 2],
                "success": np.all(c.decided == 1, axis=1), "segment": c.seg.copy(),
                "sim_time_s": c.time.copy()}
        if c.swarm_state is not None:   # swarm tasks: success by the delivered fraction of the dose
            info.update(success=c.swarm_state.delivered >= self.scenario.swarm.success_fraction - 1e-12,
                        delivered_fraction=c.swarm_state.delivered.copy())
        info.update({f"_{k}": self._all for k in list(info)})
        return c.obs.copy(), reward, terminated, truncated, info

    def _snapshot(self, i: int) -> dict:
        c, d = self.core, self.params.dim
        return {"t": float(c.time[i]), "pos": c.pos[i].copy(), "est": c.x_est[i, :, :d].copy(),
                "cov": c.P_est[i, :, :d, :d].copy(), "action": c.last_action[i].copy(),
                "gradient": c.peak[i].copy(), "segment": c.seg[i].copy(),
                **({} if c.swarm_state is None else {"units": c.swarm_state.units[i].copy(),
                                                     "events": c.swarm_state.events[i].copy(),
                                                     "status": c.status[i].copy()})}

    def history(self, i: int) -> list[dict]:
        """The current episode's snapshots of sub-environment ``i`` (with a render mode)."""
        if self._histories is None:
            raise ValueError("history: kept only with render_mode='rgb_array' (after reset)")
        return self._histories[i]

    def render(self):
        """A tuple of frames [H, W, 3] uint8, one per sub-environment of ``render_envs``."""
        if self.render_mode != "rgb_array":
            return None
        from .render import NavigationRenderer

        if self._renderer is None:
            self._renderer = NavigationRenderer(self.scenario, self.params.n_bodies, "rgb_array")
        leaves = self.params.route.leaves
        hists = self._histories or [[self._snapshot(i)] for i in range(self.num_envs)]
        return tuple(self._renderer.frame(hists[i], int(leaves[self.core.target_idx[i]])) for i in self.render_envs)

    def get_state(self) -> dict:
        """A copy of every sub-environment's state (see the module docstring)."""
        return {"core": self.core.state_copy(), "steps": self.steps.copy(), "prev_done": self.prev_done.copy(),
                "rngs": None if self._rngs is None else [copy.deepcopy(r.bit_generator.state) for r in self._rngs],
                "histories": None if self._histories is None else [list(h) for h in self._histories]}

    def set_state(self, state: dict) -> None:
        """Restore a :meth:`get_state` copy (the core's arrays written in place)."""
        for name, arr in self.core.state_arrays().items():
            arr[...] = state["core"][name]
        self.steps[...] = state["steps"]
        self.prev_done[...] = state["prev_done"]
        if state["rngs"] is None:
            self._rngs = None
        else:
            self._rngs = [seeding.np_random(None)[0] for _ in state["rngs"]]
            for r, st in zip(self._rngs, state["rngs"]):
                r.bit_generator.state = copy.deepcopy(st)
        self._histories = None if state["histories"] is None else [list(h) for h in state["histories"]]

    def close_extras(self, **kwargs):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def make_vector_env_v0(num_envs: int = 1, **kwargs) -> NavigateVectorEnv:
    """Vector entry point of the v0 ids: :class:`NavigateVectorEnv` with a
    ``DeprecationWarning`` naming the v1 id (:func:`mrinav.envs.navigate.deprecation_v0`)."""
    from mrinav._registration import NO_V1, task_id

    from .navigate import deprecation_v0

    scn = kwargs.get("scenario", "phantom")
    if isinstance(scn, str) and "scenario" in kwargs and scn not in NO_V1:
        deprecation_v0(task_id(scn, 0))
    elif "scenario" not in kwargs or not isinstance(scn, str):
        deprecation_v0("mrinav/Navigate-v0")
    return NavigateVectorEnv(num_envs=num_envs, **kwargs)
