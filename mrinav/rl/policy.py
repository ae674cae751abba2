"""A trained policy on disk: the SB3 zip plus a JSON record of its observation normalisation
and provenance.

``policy.zip`` is stable-baselines3's own file (``model.save``); ``policy.json`` beside it
holds ``format``, ``algo``, ``task``, ``scenario``, ``obs_size``, ``action_dim``,
``obs_normalization`` (``mean``, ``var``, ``clip``, ``epsilon`` of VecNormalize, or null),
``training`` (command, seed, steps, wall time, hyperparameters, versions, git commit) and
``evaluation`` (held-out success with its Wilson interval). The normalisation is JSON, not
pickle, so loading it runs no code.

**Security.** An SB3 zip contains cloudpickled objects (the spaces, schedules): loading one
(:class:`Policy`) can run arbitrary code. Load only files you trust — the ones you trained
or the ones shipped with mrinav (:func:`shipped_policies`). ``mrinav bench controllers``
loads only the paths given on its command line (``rl:PATH``).
"""

from __future__ import annotations

import json
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from mrinav.config import ConfigError

FORMAT = "mrinav-rl-policy/1"


def metadata_path(zip_path: str | Path) -> Path:
    return Path(zip_path).with_suffix(".json")


def obs_normalization(venv) -> dict | None:
    """The observation normalisation of a VecNormalize wrapper as a JSON-ready dict (None
    when the environment is not normalised)."""
    from stable_baselines3.common.vec_env import VecNormalize

    v = venv
    while v is not None and not isinstance(v, VecNormalize):
        v = getattr(v, "venv", None)
    if v is None or not v.norm_obs:
        return None
    return {"mean": [float(x) for x in v.obs_rms.mean], "var": [float(x) for x in v.obs_rms.var],
            "count": float(v.obs_rms.count), "clip": float(v.clip_obs), "epsilon": float(v.epsilon)}


def normalize(obs, norm: dict | None) -> np.ndarray:
    """``obs`` normalised as VecNormalize does (identity for ``norm`` None)."""
    if norm is None:
        return np.asarray(obs)
    mean = np.asarray(norm["mean"], dtype=np.float64)
    var = np.asarray(norm["var"], dtype=np.float64)
    return np.clip((np.asarray(obs) - mean) / np.sqrt(var + norm["epsilon"]), -norm["clip"], norm["clip"])


def save_policy(model, zip_path: str | Path, meta: dict[str, Any]) -> Path:
    """Write ``zip_path`` (SB3) and its ``.json`` record; returns the zip path."""
    from mrinav.io import atomic_write_json

    zip_path = Path(zip_path)
    zip_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = zip_path.with_name(f".{zip_path.stem}.part.zip")
    model.save(tmp)
    tmp.replace(zip_path)
    atomic_write_json(metadata_path(zip_path), {"format": FORMAT, **meta})
    return zip_path


def shipped_dir() -> Path:
    return Path(str(resources.files("mrinav.rl").joinpath("policies")))


def shipped_policies() -> dict[str, Path]:
    """The policies shipped as package data: name → zip path (``mrinav/rl/policies/NAME.zip``)."""
    d = shipped_dir()
    return {p.stem: p for p in sorted(d.glob("*.zip")) if metadata_path(p).exists()}


def shipped_for(task: str) -> str | None:
    """The name of the shipped policy trained on ``task`` (a task id such as
    ``mrinav/Navigate-tree_lookahead-v1``, read from each policy's JSON record; the first
    name in sorted order if several are; None if none is). Domain-randomised policies
    (``training.domain_randomization`` set) are not the task's own policy and are left out."""
    for name, zp in shipped_policies().items():
        try:
            meta = json.loads(metadata_path(zp).read_text())
        except (OSError, ValueError):
            continue
        if meta.get("task") == task and not (meta.get("training") or {}).get("domain_randomization"):
            return name
    return None


def resolve_path(spec: str | Path) -> Path:
    """The zip of ``spec``: the name of a shipped policy, a zip file, or a ``mrinav train``
    output directory (its ``best_policy.zip``, else ``policy.zip``).

    A bare name (no folder part, no ``.zip``) is a shipped policy's name and resolves only to
    the package's own file, never to a file of that name in the working folder; a file of the
    user's is named as a path (``rl:./NAME.zip``, ``rl:runs/ppo``)."""
    s = str(spec)
    shipped = shipped_policies()
    if s in shipped:
        return shipped[s]
    p = Path(s).expanduser()
    if _is_bare_name(s):
        raise ConfigError(f"rl:{s}: no shipped policy of that name (shipped policies: "
                          f"{', '.join(shipped) or 'none'}); give a file or run directory as a path, "
                          f"e.g. rl:./{s}.zip")
    if p.is_dir():
        for name in ("best_policy.zip", "policy.zip"):
            if (p / name).exists():
                return p / name
        raise ConfigError(f"rl:{spec}: the directory has no best_policy.zip or policy.zip")
    if p.is_file():
        return p
    if p.suffix != ".zip" and p.with_suffix(".zip").is_file():
        return p.with_suffix(".zip")
    raise ConfigError(f"rl:{spec}: no such policy file or directory (shipped policies: "
                      f"{', '.join(shipped) or 'none'})")


def _is_bare_name(s: str) -> bool:
    """``s`` names a shipped policy rather than a path: no folder separator, no ``~``, no
    ``.zip`` suffix and not ``.``/``..``."""
    return bool(s) and "/" not in s and "\\" not in s and not s.startswith("~") and s not in (".", "..") \
        and not s.endswith(".zip")


class Policy:
    """A loaded policy: ``act(obs) -> action`` (deterministic), batch or single observation.

    Loading unpickles the SB3 zip: only load files you trust (module docstring).
    """

    def __init__(self, path: str | Path, torch_threads: int | None = 1):
        import torch

        self.path = resolve_path(path)
        mp = metadata_path(self.path)
        if not mp.exists():
            raise ConfigError(f"rl:{path}: {mp.name} (observation normalisation and provenance) is missing "
                              f"next to {self.path.name}")
        try:
            self.meta = json.loads(mp.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
            raise ConfigError(f"rl:{path}: {mp.name} is not a readable JSON record ({_one_line(err)})") from None
        if not isinstance(self.meta, dict) or self.meta.get("format") != FORMAT:
            raise ConfigError(f"{mp}: format {self.meta.get('format')!r}: expected {FORMAT!r}")
        if torch_threads is not None:
            torch.set_num_threads(int(torch_threads))
        self.algo = self.meta.get("algo")
        cls = _algo_class(self.algo)
        # schedules are replaced (not unpickled): a loaded policy only predicts
        custom = {"learning_rate": 0.0, "lr_schedule": lambda _: 0.0, "clip_range": lambda _: 0.0}
        try:
            self.model = cls.load(self.path, device="cpu", custom_objects=custom)
        except Exception as err:   # a corrupt or foreign zip: zipfile, pickle, torch or SB3 errors
            raise ConfigError(f"rl:{path}: {self.path.name} is not a loadable {self.algo} policy "
                              f"({type(err).__name__}: {_one_line(err)})") from None
        try:
            self.norm = self.meta.get("obs_normalization")
            self.obs_size = int(self.meta["obs_size"])
            self.action_dim = int(self.meta["action_dim"])
            self.scenario = self.meta["scenario"]
            self.task = self.meta["task"]
        except (KeyError, TypeError, ValueError) as err:
            raise ConfigError(f"rl:{path}: {mp.name}: missing or bad field {err}") from None

    def act(self, obs) -> np.ndarray:
        """Deterministic action(s) for ``obs`` ([obs_size] or [B, obs_size]), float32."""
        a, _ = self.model.predict(normalize(obs, self.norm), deterministic=True)
        return np.asarray(a, dtype=np.float32)

    __call__ = act


def _one_line(err: BaseException) -> str:
    text = " ".join(str(err).split())
    return text if len(text) <= 200 else text[:197] + "..."


def _algo_class(algo: str):
    from stable_baselines3 import PPO, SAC

    classes = {"ppo": PPO, "sac": SAC}
    if algo not in classes:
        raise ConfigError(f"policy algo {algo!r}: allowed {', '.join(classes)}")
    return classes[algo]


__all__ = ["FORMAT", "Policy", "save_policy", "obs_normalization", "normalize", "metadata_path", "shipped_policies", "shipped_for",
           "shipped_dir", "resolve_path"]
