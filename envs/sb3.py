"""An adapter of the batched navigation core to stable-baselines3's ``VecEnv`` API.

``NavigateSB3VecEnv(num_envs, scenario=..., max_episode_steps=...)`` steps the same
:class:`~mrinav.envs._core.NavigateCore` as the gymnasium environments (one physics
implementation) with SB3's conventions: ``step_wait`` returns ``(obs, rewards, dones,
infos)``, finished environments are reset at once, their last observation is in
``infos[i]["terminal_observation"]`` and a time-limit end sets
``infos[i]["TimeLimit.truncated"]``. ``seed(s)`` makes sub-environment ``i`` behave like
the single environment seeded with ``s + i`` at the next ``reset()``.

**Episode statistics.** The info of an episode's last step carries ``is_success`` and,
as :class:`stable_baselines3.common.monitor.Monitor` writes it, ``episode = {"r": return,
"l": length, "t": seconds since the adapter was built}``, so SB3's ``ep_info_buffer``
(rollout/ep_rew_mean, rollout/success_rate) and ``evaluate_policy`` work without a
wrapper; ``env_is_wrapped(Monitor)`` answers True for that reason. Wrapping the adapter
in ``VecMonitor`` also works (it overwrites ``episode`` with the same numbers).

**Sub-environments.** There are no per-environment objects (one batched core), so
:meth:`get_attr`, :meth:`set_attr` and :meth:`env_method` reach sub-environment ``i``
through a view, :class:`NavigateSubEnv`: its state properties read (and, for ``heat``,
write) row ``i`` of the core; its methods (``render``, ``seed``, ``reset``) act on that
row only; other attributes set with :meth:`set_attr` are stored per sub-environment.
:meth:`get_images` renders every sub-environment (``render_mode="rgb_array"``).

**Bolus trains** (scenarios whose coil heat carries over between episodes, such as
``bifurcation_heat``). Autoreset continues the procedure: the next episode of a
sub-environment is the next bolus, its coil heat carried over (as ``reset()`` without a
seed does in the single environment). By default a train never ends; with
``train_length=K`` a sub-environment starts a fresh train (a new key drawn from its own
seeded generator, episode counter 0: the heat state of a procedure in progress) after K
boluses, as the benchmark's trains of K boluses do. With ``train_as_episode=True`` as
well, the *learner's* episode is the whole train: a bolus end inside a train returns
``done = False`` (its info has ``is_success``, ``episode`` and ``bolus_end = True``; the next
observation is the next bolus's first), so a value function bootstraps across boluses and
sees what heating the coil now costs the boluses that follow; ``done`` comes at the train's
end (a terminal: the procedure is over).

**Mismatched worlds.** ``world=`` (a :class:`mrinav.envs.mismatch.Perturbation`) steps a
perturbed physical world with the nominal tracker and observation units (the benchmark's
mismatch conditions). **Domain randomisation** (``domain=``, a :class:`mrinav.envs.mismatch.DomainRandomization`).
The sub-environments are split into ``worlds`` groups, each stepped by its own core whose
physical world (body radius, magnetic volume, mean flow, tracking noise, latency) is drawn
from the ranges; the tracker, the observation's units and everything a controller may know
stay nominal (:func:`mrinav.envs.mismatch.world_params`). Every ``redraw_steps`` vector
steps each group gets a new world: its running episodes end as time-limit truncations
(``terminal_observation`` given, so SB3 bootstraps them) and restart in the new world,
their coil heat carried over.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from ._checks import check_float_actions
from ._core import OBS_BOUND, NavigateCore, observation_layout
from .navigate import _target_index, core_params, key_from, swarm_core_params
from .scenarios import Scenario, resolve_scenario

class NavigateSubEnv:
    """Sub-environment ``index`` of a :class:`NavigateSB3VecEnv` (what ``get_attr``,
    ``set_attr`` and ``env_method`` reach).

    Shared, read-only: ``scenario``, ``params``, ``privileged``, ``observation_space``,
    ``action_space``, ``max_episode_steps``, ``render_mode``, ``unwrapped`` (the view).
    Per sub-environment, from the core's row ``index``: ``position`` [nb, dim] m (true),
    ``velocity``, ``segment`` [nb] (true), ``estimate`` [nb, 2·dim] (Kalman state),
    ``sim_time_s``, ``target_segment``, ``heat`` [dim] (the coil's RMS moving average of
    G², (T/m)²; writable), ``episode`` (counter within the train), ``steps`` (cycles in this
    episode), ``bolus`` (episodes completed in this train), ``key``, ``last_action``,
    ``observation``, ``success``, ``world`` (the sub-environment's
    :class:`~mrinav.envs.mismatch.Perturbation`). Methods: :meth:`render`, :meth:`seed`,
    :meth:`reset`, :meth:`get_wrapper_attr`. Any other attribute set on a view is stored
    on that view only.
    """

    def __init__(self, vec: "NavigateSB3VecEnv", index: int):
        object.__setattr__(self, "_vec", vec)
        object.__setattr__(self, "index", int(index))

    # -- where the row lives -----------------------------------------------------------
    def _row(self):
        return self._vec._locate(self.index)

    # -- shared ------------------------------------------------------------------------
    @property
    def scenario(self) -> Scenario:
        return self._vec.scenario

    @property
    def params(self):
        return self._row()[0].p

    @property
    def core(self) -> NavigateCore:
        return self._row()[0]

    @property
    def privileged(self) -> bool:
        return self._vec.privileged

    @property
    def observation_space(self):
        return self._vec.observation_space

    @property
    def action_space(self):
        return self._vec.action_space

    @property
    def max_episode_steps(self):
        return self._vec.max_episode_steps

    @property
    def render_mode(self):
        return self._vec._render_mode

    @property
    def unwrapped(self) -> "NavigateSubEnv":
        return self

    @property
    def world(self):
        return self._vec._worlds[self._vec._group_of[self.index]]

    # -- per-row state -----------------------------------------------------------------
    @property
    def position(self) -> np.ndarray:
        c, j = self._row()
        return c.pos[j].copy()

    @property
    def velocity(self) -> np.ndarray:
        c, j = self._row()
        return c.vel[j].copy()

    @property
    def segment(self) -> np.ndarray:
        c, j = self._row()
        return c.seg[j].copy()

    @property
    def estimate(self) -> np.ndarray:
        c, j = self._row()
        return c.x_est[j].copy()

    @property
    def sim_time_s(self) -> float:
        c, j = self._row()
        return float(c.time[j])

    @property
    def target_segment(self) -> int:
        c, j = self._row()
        return int(c.p.route.leaves[c.target_idx[j]])

    @property
    def heat(self) -> np.ndarray:
        c, j = self._row()
        return c.rms[j].copy()

    @heat.setter
    def heat(self, value) -> None:
        c, j = self._row()
        c.rms[j] = np.broadcast_to(np.asarray(value, dtype=float), c.rms[j].shape)

    @property
    def episode(self) -> int:
        c, j = self._row()
        return int(c.episode[j])

    @property
    def key(self) -> int:
        c, j = self._row()
        return int(c.keys[j])

    @property
    def steps(self) -> int:
        return int(self._vec.steps[self.index])

    @property
    def bolus(self) -> int:
        return int(self._vec._bolus[self.index])

    @property
    def last_action(self) -> np.ndarray:
        c, j = self._row()
        return c.last_action[j].copy()

    @property
    def observation(self) -> np.ndarray:
        c, j = self._row()
        return c.obs[j].copy()

    @property
    def success(self) -> bool:
        c, j = self._row()
        return bool(np.all(c.decided[j] == 1))

    # -- methods -----------------------------------------------------------------------
    def seed(self, seed: int | None = None) -> list[int | None]:
        """Seed this sub-environment at the next ``reset()`` of the vector env."""
        self._vec._seeds[self.index] = seed
        return [seed]

    def reset(self, seed: int | None = None) -> np.ndarray:
        """Start a new episode of this sub-environment now (seeded: a new train, episode 0;
        otherwise the next bolus); returns its first observation. The vector env's next
        ``step`` continues from it."""
        return self._vec._reset_one(self.index, seed)

    def render(self) -> np.ndarray | None:
        """An rgb_array frame [H, W, 3] of this sub-environment's episode so far
        (``render_mode="rgb_array"``; None otherwise)."""
        if self.render_mode != "rgb_array":
            return None
        from .render import draw_navigation

        return draw_navigation(self.scenario, list(self._vec._history[self.index]), self.target_segment)

    def get_wrapper_attr(self, name: str) -> Any:
        return getattr(self, name)

    def __setattr__(self, name: str, value: Any) -> None:
        prop = getattr(type(self), name, None)
        if isinstance(prop, property):
            if prop.fset is None:
                raise AttributeError(f"sub-environment attribute {name!r} is read-only")
            prop.fset(self, value)
        else:
            object.__setattr__(self, name, value)

    def __repr__(self) -> str:
        return f"NavigateSubEnv({self.scenario.name!r}, index={self.index})"


class NavigateSB3VecEnv(VecEnv):
    """stable-baselines3 VecEnv over :class:`NavigateCore` (see the module docstring)."""

    def __init__(self, num_envs: int = 1, scenario: str | Scenario = "phantom", max_episode_steps: int | None | str = "scenario",
                 *, privileged: bool = False, render_mode: str | None = None, train_length: int | None = None,
                 train_as_episode: bool = False,
                 world=None, domain=None, worlds: int = 4, redraw_steps: int = 2048, domain_seed: int | None = None,
                 **overrides: Any):
        self.scenario = resolve_scenario(scenario, overrides)
        self.privileged = bool(privileged)
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode = {render_mode!r}: allowed None or 'rgb_array'")
        if train_length is not None and int(train_length) < 1:
            raise ValueError(f"train_length = {train_length!r}: allowed None or >= 1")
        self._render_mode = render_mode
        self.train_length = None if train_length is None else int(train_length)
        if train_as_episode and self.train_length is None:
            raise ValueError("train_as_episode needs a train_length")
        self.train_as_episode = bool(train_as_episode)
        self.params = core_params(self.scenario, self.privileged)
        self._rnd, self._ti = _target_index(self.scenario)
        n = int(num_envs)
        d = self.params.dim
        # world groups: one core each (nominal: a single group over every sub-environment)
        from .mismatch import Perturbation

        self.domain = domain
        self.redraw_steps = int(redraw_steps)
        g = 1 if domain is None else max(1, min(int(worlds), n))
        bounds = np.linspace(0, n, g + 1).round().astype(int)
        self._slices = [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:])]
        self._group_of = np.repeat(np.arange(g), np.diff(bounds))
        self._domain_rng = np.random.default_rng(domain_seed)
        if world is not None and domain is not None:
            raise ValueError("give world (one fixed world) or domain (randomised worlds), not both")
        self._swarm = swarm_core_params(self.scenario)
        if self._swarm is not None and (domain is not None or (world is not None and not world.nominal)):
            raise ValueError(f"scenario {self.scenario.name!r}: mismatch worlds and domain randomisation are not "
                             "available for swarm scenarios (their pair forces are built for the nominal bodies)")
        self._worlds = [world if world is not None else Perturbation() for _ in range(g)]
        self._cores: list[NavigateCore] = []
        for k, sl in enumerate(self._slices):
            p = self.params if self._worlds[k].nominal else self._world_params(self._worlds[k])
            if domain is not None:
                self._worlds[k] = domain.sample(self._domain_rng)
                p = self._world_params(self._worlds[k])
            self._cores.append(NavigateCore(p, sl.stop - sl.start, self._rnd, self._ti, ladder=self.scenario.ladder,
                                            swarm=self._swarm))
        self._views = [NavigateSubEnv(self, i) for i in range(n)]
        #: names, slices and units of the observation's fields (:class:`mrinav.envs.ObservationLayout`)
        self.observation_layout = observation_layout(self.params, self.scenario.ladder, self.scenario.swarm)
        obs_space = spaces.Box(-OBS_BOUND, OBS_BOUND, (self.observation_layout.size,), dtype=np.float32)
        super().__init__(n, obs_space, spaces.Box(-1.0, 1.0, (d,), dtype=np.float32))
        self.max_episode_steps = (self.scenario.max_episode_steps if max_episode_steps == "scenario"
                                  else max_episode_steps)
        self.steps = np.zeros(n, dtype=np.int64)
        self._bolus = np.zeros(n, dtype=np.int64)
        self._returns = np.zeros(n)
        self._rngs: list[np.random.Generator | None] = [None] * n
        self._actions = np.zeros((n, d))
        self._started = False
        self._vec_steps = 0
        self._t0 = time.time()
        self._history: list[list[dict]] = [[] for _ in range(n)]

    # -- the core rows ---------------------------------------------------------------
    @property
    def core(self) -> NavigateCore:
        """The core of the first world group (the only one without domain randomisation)."""
        return self._cores[0]

    @property
    def cores(self) -> list[NavigateCore]:
        return list(self._cores)

    def _locate(self, i: int) -> tuple[NavigateCore, int]:
        k = int(self._group_of[i])
        return self._cores[k], i - self._slices[k].start

    def _world_params(self, pert):
        return self.params if pert.nominal else core_params(self.scenario, self.privileged, world=pert)

    def _gather(self, name: str) -> np.ndarray:
        arrs = [getattr(c, name) for c in self._cores]
        return arrs[0].copy() if len(arrs) == 1 else np.concatenate(arrs, axis=0)

    # -- seeding / reset -------------------------------------------------------------
    def seed_each(self, seeds) -> list[int | None]:
        """Seed sub-environment ``i`` with ``seeds[i]`` at the next ``reset()`` (one seed per
        sub-environment, instead of ``seed(s)``'s ``s + i``)."""
        seeds = list(seeds)
        if len(seeds) != self.num_envs:
            raise ValueError(f"seed_each: {len(seeds)} seeds for {self.num_envs} sub-environments")
        self._seeds = [None if s is None else int(s) for s in seeds]
        return list(self._seeds)

    def _new_train(self, i: int, seed: int | None, *, fresh: bool = True) -> None:
        """Start a new train of sub-environment ``i``: a seeded generator (``fresh``) or the
        next draw of its own generator gives the key; episode counter 0."""
        c, j = self._locate(i)
        if fresh or self._rngs[i] is None:
            self._rngs[i] = seeding.np_random(seed)[0]
        c.keys[j] = key_from(self._rngs[i])
        c.episode[j] = 0
        self._bolus[i] = 0

    def reset(self):
        for i, s in enumerate(self._seeds):
            if s is not None or not self._started:
                self._new_train(i, s)
            else:
                c, j = self._locate(i)
                c.episode[j] += np.uint64(1)
        self._started = True
        for c in self._cores:
            c.reset(np.ones(c.num_envs, dtype=np.bool_))
        self.steps[:] = 0
        self._returns[:] = 0.0
        self._reset_seeds()
        self._reset_options()
        self._history = [[] for _ in range(self.num_envs)]
        self._snap_all()
        return self._gather("obs")

    def _reset_one(self, i: int, seed: int | None) -> np.ndarray:
        c, j = self._locate(i)
        if seed is not None or not self._started:
            self._new_train(i, seed)
        else:
            c.episode[j] += np.uint64(1)
        m = np.zeros(c.num_envs, dtype=np.bool_)
        m[j] = True
        c.reset(m)
        self.steps[i] = 0
        self._returns[i] = 0.0
        self._history[i] = []
        self._snap(i)
        return c.obs[j].copy()

    # -- stepping --------------------------------------------------------------------
    def step_async(self, actions: np.ndarray) -> None:
        self._actions = check_float_actions(actions, (self.num_envs, *self.action_space.shape),
                                      "NavigateSB3VecEnv.step_async", batched=True)

    def step_wait(self):
        parts, term, obs = [], [], []
        for c, sl in zip(self._cores, self._slices):
            c.step(self._actions[sl])
            parts.append(c.parts.sum(axis=1))
            term.append(c.terminated.copy())
            obs.append(c.obs.copy())
        self.steps += 1
        self._vec_steps += 1
        rewards = np.concatenate(parts).astype(np.float32)
        term = np.concatenate(term)
        obs = np.concatenate(obs)
        self._returns += rewards
        trunc = (self.steps >= self.max_episode_steps) if self.max_episode_steps else np.zeros_like(term)
        redraw = np.zeros_like(term)
        if self.domain is not None and self.redraw_steps > 0 and self._vec_steps % self.redraw_steps == 0:
            redraw[:] = True
        dones = term | trunc | redraw
        infos: list[dict] = [{} for _ in range(self.num_envs)]
        self._snap_all()
        learner_done = dones.copy()
        if dones.any():
            success = self._gather("decided")
            success = np.all(success == 1, axis=1)
            now = round(time.time() - self._t0, 6)
            for i in np.flatnonzero(dones):
                infos[i] = {"terminal_observation": obs[i].copy(),
                            "TimeLimit.truncated": bool((trunc[i] or redraw[i]) and not term[i]),
                            "is_success": bool(success[i]),
                            "episode": {"r": float(self._returns[i]), "l": int(self.steps[i]), "t": now}}
            if redraw.any():
                self._redraw_worlds()
            for c, sl in zip(self._cores, self._slices):
                m = dones[sl]
                if not m.any():
                    continue
                for j in np.flatnonzero(m):
                    i = sl.start + int(j)
                    self._bolus[i] += 1
                    if self.train_length is not None and self._bolus[i] >= self.train_length:
                        self._new_train(i, None, fresh=False)
                        if self.train_as_episode:    # the procedure is over: a terminal for the learner
                            infos[i]["TimeLimit.truncated"] = bool(redraw[i])
                    else:
                        c.episode[j] += np.uint64(1)
                        if self.train_as_episode and not redraw[i]:
                            # a bolus end inside a train: the learner's episode goes on
                            learner_done[i] = False
                            infos[i]["bolus_end"] = True
                            del infos[i]["terminal_observation"], infos[i]["TimeLimit.truncated"]
                c.reset(m)
                obs[sl][m] = c.obs[m]
            self.steps[dones] = 0
            self._returns[dones] = 0.0
            for i in np.flatnonzero(dones):
                self._history[i] = []
                self._snap(i)
        return obs, rewards, learner_done, infos

    def _redraw_worlds(self) -> None:
        """New worlds for every group (their episodes were just ended as truncations)."""
        for k, sl in enumerate(self._slices):
            old = self._cores[k]
            self._worlds[k] = self.domain.sample(self._domain_rng)
            new = NavigateCore(self._world_params(self._worlds[k]), old.num_envs, self._rnd, self._ti,
                               ladder=self.scenario.ladder)
            new.keys[:] = old.keys
            new.episode[:] = old.episode
            new.rms[:] = old.rms          # the coil's heat carries over to the next bolus
            self._cores[k] = new

    # -- rendering -------------------------------------------------------------------
    def _snap(self, i: int) -> None:
        if self._render_mode != "rgb_array":
            return
        c, j = self._locate(i)
        d = c.p.dim
        self._history[i].append({"t": float(c.time[j]), "pos": c.pos[j].copy(), "est": c.x_est[j, :, :d].copy(),
                                 "cov": c.P_est[j, :, :d, :d].copy(), "action": c.last_action[j].copy(),
                                 "gradient": c.peak[j].copy(), "segment": c.seg[j].copy()})

    def _snap_all(self) -> None:
        if self._render_mode == "rgb_array":
            for i in range(self.num_envs):
                self._snap(i)

    def get_images(self) -> list[np.ndarray | None]:
        """One rgb_array frame per sub-environment (its episode so far); None entries
        without ``render_mode="rgb_array"``."""
        return [v.render() for v in self._views]

    # -- VecEnv plumbing -------------------------------------------------------------
    def close(self) -> None:
        return None

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        """``attr_name`` of each sub-environment view (:class:`NavigateSubEnv`)."""
        return [getattr(self._views[i], attr_name) for i in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        """Set ``attr_name`` on each sub-environment view in ``indices`` (state properties
        such as ``heat`` write the core's row; read-only ones raise AttributeError)."""
        for i in self._get_indices(indices):
            setattr(self._views[i], attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        """Call ``method_name`` on each sub-environment view in ``indices``."""
        return [getattr(self._views[i], method_name)(*method_args, **method_kwargs) for i in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        """True for ``Monitor`` (the adapter writes Monitor's ``episode`` info itself)."""
        from stable_baselines3.common.monitor import Monitor

        wrapped = wrapper_class is Monitor
        return [wrapped] * len(self._get_indices(indices))

    def _get_indices(self, indices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        if isinstance(indices, (int, np.integer)):
            return [int(indices)]
        return [int(i) for i in indices]
