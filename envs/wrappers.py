"""Wrappers for ``mrinav/Navigate-v0`` (Gymnasium wrapper classes, usable with any wrapper stack).

- :class:`ObservableInfo`: ``info`` stripped to what a real controller may see (the
  environment's ``info`` carries the true segment, the outcome, the reward parts and, with
  ``privileged``, the true positions).
- :class:`PhysicalUnitsAction`: actions in T/m per axis instead of fractions of the
  scanner's limit.
- :class:`SavedNormalizeObservation`: gymnasium's running mean/variance observation
  normalisation whose statistics are saved with a policy (``.npz`` or ``.json``) and loaded
  back (frozen) for evaluation.

Example::

    import gymnasium as gym
    import mrinav
    from mrinav.envs.wrappers import ObservableInfo, PhysicalUnitsAction, SavedNormalizeObservation

    env = gym.make("mrinav/Navigate-phantom-v0")
    env = SavedNormalizeObservation(PhysicalUnitsAction(ObservableInfo(env)))
    obs, info = env.reset(seed=0)          # info: target_segment, sim_time_s, gradient_T_per_m
    obs, r, term, trunc, info = env.step([0.0, -0.04])   # −40 mT/m on y
    env.save("obs_stats.npz")
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, Iterable

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.wrappers import NormalizeObservation

#: The ``info`` keys a real controller may see (:data:`mrinav.envs.layout.INFO_FIELDS`): the
#: target, the scanner's clock and the gradient the scanner played out (its own output).
from .layout import OBSERVABLE_INFO


class ObservableInfo(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Strip ``info`` to the keys a real controller may see.

    The environment's ``info`` has ground truth for logging and evaluation: the true segment
    (``segment``), the outcome (``success``), the reward parts (computed from the true
    positions) and, with ``privileged=True``, ``true_position``. This wrapper passes only the
    keys in ``keep`` (default :data:`OBSERVABLE_INFO`: ``target_segment``, ``sim_time_s``,
    ``gradient_T_per_m``); observations, rewards and episode ends are unchanged. It refuses
    an environment with ``privileged=True`` (whose *observation* holds the true state),
    unless ``allow_privileged=True``.

    Example:
        >>> import gymnasium as gym, mrinav
        >>> from mrinav.envs.wrappers import ObservableInfo
        >>> env = ObservableInfo(gym.make("mrinav/Navigate-phantom-v0"))
        >>> obs, info = env.reset(seed=0)
        >>> sorted(info)
        ['gradient_T_per_m', 'sim_time_s', 'target_segment']

    Args:
        env: the environment.
        keep: the ``info`` keys passed on.
        allow_privileged: accept an environment with ``privileged=True``.
    """

    def __init__(self, env: gym.Env, keep: Iterable[str] = OBSERVABLE_INFO, allow_privileged: bool = False):
        gym.utils.RecordConstructorArgs.__init__(self, keep=tuple(keep), allow_privileged=allow_privileged)
        gym.Wrapper.__init__(self, env)
        if getattr(env.unwrapped, "privileged", False) and not allow_privileged:
            raise ValueError("ObservableInfo: the environment has privileged=True (the true state is in the "
                             "observation); pass allow_privileged=True to wrap it anyway")
        self.keep = tuple(keep)

    def _strip(self, info: dict) -> dict:
        return {k: info[k] for k in self.keep if k in info}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        return obs, self._strip(info)

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return obs, reward, terminated, truncated, self._strip(info)


class PhysicalUnitsAction(gym.ActionWrapper, gym.utils.RecordConstructorArgs):
    """Actions in physical units: the gradient command in T/m per axis.

    The action space becomes ``Box(-G_max, G_max, (dim,), float32)`` with ``G_max`` the
    scenario's ``scanner.max_gradient`` (the per-axis limit); an action ``g`` is passed on
    as ``g / G_max``. As in the environment, finite commands beyond the limit are clipped by
    the scanner model and NaN/±inf are refused.

    Example:
        >>> import gymnasium as gym, mrinav
        >>> from mrinav.envs.wrappers import PhysicalUnitsAction
        >>> env = PhysicalUnitsAction(gym.make("mrinav/Navigate-phantom-v0"))
        >>> float(env.action_space.high[0])          # clinical scanner, T/m
        0.03999999910593033
        >>> obs, info = env.reset(seed=0)
        >>> obs, r, term, trunc, info = env.step([0.0, -0.02])   # −20 mT/m along y

    Args:
        env: a navigation environment (its ``unwrapped.scenario.scanner`` gives ``G_max``).
        max_gradient: override ``G_max`` [T/m] (for other environments with a unit box).
    """

    def __init__(self, env: gym.Env, max_gradient: float | None = None):
        gym.utils.RecordConstructorArgs.__init__(self, max_gradient=max_gradient)
        gym.ActionWrapper.__init__(self, env)
        box = env.action_space
        if not (isinstance(box, spaces.Box) and np.all(box.low == -1.0) and np.all(box.high == 1.0)):
            raise ValueError(f"PhysicalUnitsAction: expected an action space Box(-1, 1), got {box}")
        if max_gradient is None:
            scn = getattr(env.unwrapped, "scenario", None)
            if scn is None:
                raise ValueError("PhysicalUnitsAction: the environment has no scenario; pass max_gradient")
            max_gradient = scn.scanner.max_gradient
        g = float(max_gradient)
        if not (np.isfinite(g) and g > 0.0):
            raise ValueError(f"PhysicalUnitsAction: max_gradient = {max_gradient!r}: allowed a positive number [T/m]")
        self.max_gradient = g
        self.action_space = spaces.Box(-g, g, box.shape, dtype=np.float32)

    def action(self, action):
        """T/m per axis → the fraction of ``G_max`` the environment takes."""
        return np.asarray(action, dtype=np.float64) / self.max_gradient

    def reverse_action(self, action):
        """A fraction of ``G_max`` → T/m per axis."""
        return np.asarray(action, dtype=np.float64) * self.max_gradient


class SavedNormalizeObservation(NormalizeObservation):
    """:class:`gymnasium.wrappers.NormalizeObservation` whose statistics can be saved and loaded.

    Observations are centred by the running mean and scaled by the running variance
    (``obs_rms``, updated on every ``reset`` and ``step`` while ``update_running_mean`` is
    True), exactly as gymnasium's wrapper. :meth:`save` writes ``mean``, ``var``, ``count``
    and ``epsilon`` to ``.npz`` (bitwise) or ``.json`` (decimal round trip of float64,
    exact as well); :meth:`load` reads them back and, by default, freezes the statistics
    (``update_running_mean = False``: evaluation with the training statistics).

    Example:
        >>> import gymnasium as gym, mrinav
        >>> from mrinav.envs.wrappers import SavedNormalizeObservation
        >>> env = SavedNormalizeObservation(gym.make("mrinav/Navigate-phantom-v0"))
        >>> obs, info = env.reset(seed=0)
        >>> env.save("policy_obs_stats.npz")                     # next to the policy
        >>> ev = SavedNormalizeObservation(gym.make("mrinav/Navigate-phantom-v0"))
        >>> ev.load("policy_obs_stats.npz")                      # frozen statistics

    Args:
        env: the environment.
        epsilon: added to the variance under the square root.
    """

    def statistics(self) -> dict[str, Any]:
        """``{"mean", "var", "count", "epsilon"}`` of the running statistics."""
        r = self.obs_rms
        return {"mean": np.array(r.mean, copy=True), "var": np.array(r.var, copy=True), "count": float(r.count),
                "epsilon": float(self.epsilon)}

    def set_statistics(self, stats: dict[str, Any], freeze: bool = True) -> None:
        """Set the running statistics (shape checked); ``freeze``: stop updating them."""
        r = self.obs_rms
        mean, var = np.asarray(stats["mean"]), np.asarray(stats["var"])
        if mean.shape != r.mean.shape or var.shape != r.var.shape:
            raise ValueError(f"SavedNormalizeObservation: statistics of shape {mean.shape} do not fit the "
                             f"observation shape {r.mean.shape}")
        r.mean = mean.astype(r.mean.dtype)
        r.var = var.astype(r.var.dtype)
        r.count = float(stats["count"])
        if "epsilon" in stats:
            self.epsilon = float(stats["epsilon"])
        if freeze:
            self.update_running_mean = False

    def save(self, path: str | Path) -> None:
        """Write the statistics to ``path`` (``.npz`` or ``.json``)."""
        p = Path(path)
        st = self.statistics()
        if p.suffix == ".json":
            p.write_text(json.dumps({"mean": st["mean"].astype(float).tolist(), "var": st["var"].astype(float).tolist(),
                                     "count": st["count"], "epsilon": st["epsilon"],
                                     "dtype": str(st["mean"].dtype)}, indent=1))
        elif p.suffix == ".npz":
            np.savez(p, **st)
        else:
            raise ValueError(f"SavedNormalizeObservation.save: path {str(p)!r}: allowed suffixes .npz, .json")

    def load(self, path: str | Path, freeze: bool = True) -> None:
        """Read statistics written by :meth:`save`; ``freeze``: stop updating them."""
        p = Path(path)
        if p.suffix == ".json":
            d = json.loads(p.read_text())
            dt = np.dtype(d.get("dtype", "float64"))
            st = {"mean": np.array(d["mean"], dtype=dt), "var": np.array(d["var"], dtype=dt), "count": d["count"],
                  "epsilon": d["epsilon"]}
        elif p.suffix == ".npz":
            with np.load(p) as z:
                st = {k: z[k] for k in z.files}
            st["count"], st["epsilon"] = float(st["count"]), float(st["epsilon"])
        else:
            raise ValueError(f"SavedNormalizeObservation.load: path {str(p)!r}: allowed suffixes .npz, .json")
        self.set_statistics(st, freeze=freeze)


__all__ = ["OBSERVABLE_INFO", "ObservableInfo", "PhysicalUnitsAction", "SavedNormalizeObservation"]
