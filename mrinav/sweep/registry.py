"""The task-kind registry of the sweep engine.

A *task kind* is a named pure function of a resolved specification and a seed::

    run_fn(spec: dict, seed: int | None, task_dir: pathlib.Path) -> dict   # JSON-able
    validate_fn(spec: dict) -> dict                                        # resolved spec

``validate_fn`` receives one task's specification as the user wrote it (the sweep's
``base`` merged with one grid point) and returns the *resolved* specification: every
default filled in, every unit string converted, every name looked up (e.g. a scene name
replaced by the scene's full content), as JSON-able data. It raises
:class:`mrinav.config.ConfigError` (one line naming the field and the allowed values) for
anything invalid; the engine calls it for every task before any task starts. The resolved
specification is what is hashed (the task's identity, hence its folder and its resume key)
and what ``run_fn`` receives.

``run_fn`` runs one task in a worker process. It must depend only on ``spec`` and ``seed``
(no global state, no clock, no host), so that the same task gives the same result serially,
on the local pool and on a Dask cluster. It may write files into ``task_dir`` (a fresh,
empty folder that becomes ``DIR/tasks/<task_id>/`` only once the task has finished). It
returns a JSON-able dict of result numbers; timing and provenance are added by the engine.
An exception is recorded as the task's error; it does not stop the sweep.

The seed: when the resolved spec has a top-level ``seed`` that is not None, the engine
passes it; otherwise, for a kind registered with ``uses_seed=True``, it derives one from
the task's hash (:func:`mrinav.sweep.engine.derive_seed`, a ``numpy.random.SeedSequence``
keyed by the hash); for ``uses_seed=False`` it passes None. Kinds use the ``seed``
argument, never ``spec["seed"]``.

Registering a kind is one line in the module that owns the physics, e.g. the controller
benchmark (``mrinav/bench/controllers.py``)::

    from mrinav.sweep.registry import register_task_kind
    register_task_kind("bench_controllers", run_episode_task, validate_episode_task)

with ``run_episode_task(spec, seed, task_dir)`` a module-level function (workers import it
by its qualified name), and that module's name added to :data:`KIND_MODULES` so that
``kind = "bench_controllers"`` in a sweep file finds it.
"""

from __future__ import annotations

import contextlib
import contextvars
import difflib
import importlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator

from mrinav.config import ConfigError

__all__ = ["TaskKind", "register_task_kind", "get_kind", "kind_names", "KIND_MODULES", "resolve_spec_path",
           "spec_base_dir"]

#: Modules that register task kinds when imported (imported on the first look-up):
#: ``simulate``, ``steerability``, ``navigate`` and ``train`` (:mod:`mrinav.sweep.kinds`),
#: ``bench_controllers`` (the controller benchmark's episodes, :mod:`mrinav.bench.controllers`),
#: ``aggregation`` (the size and break-up studies, :mod:`mrinav.aggregation`),
#: ``bench_convergence`` (the v1 convergence study's seeds, :mod:`mrinav.bench.convergence`).
KIND_MODULES: list[str] = ["mrinav.sweep.kinds", "mrinav.bench.controllers", "mrinav.bench.convergence"]

RunFn = Callable[[dict, "int | None", Any], dict]
ValidateFn = Callable[[dict], dict]


@dataclass(frozen=True)
class TaskKind:
    """A registered task kind (see the module docstring for the contract)."""

    name: str
    run: RunFn
    validate: ValidateFn
    uses_seed: bool = True
    """Whether the kind draws random numbers (then a seed is derived when the spec has none)."""
    version: int = 1
    """Part of every task's hash: raise it when a change of ``run`` changes results, so old
    results in an output folder are not reused."""
    description: str = ""


_KINDS: dict[str, TaskKind] = {}
_loaded: set[str] = set()


def register_task_kind(name: str, run_fn: RunFn, validate_fn: ValidateFn, *, uses_seed: bool = True,
                       version: int = 1, description: str = "", replace: bool = False) -> TaskKind:
    """Register the task kind ``name`` (``run_fn(spec, seed, task_dir) -> dict``,
    ``validate_fn(spec) -> resolved spec``); returns the :class:`TaskKind`.

    ``run_fn`` must be importable by its qualified name (a module-level function, not a
    lambda or closure), since worker processes receive it by reference. Registering the same
    functions again under the same name is a no-op; other functions need ``replace=True``.
    """
    if not name or not name.replace("_", "").replace("-", "").isalnum():
        raise ValueError(f"task kind name {name!r}: use letters, digits, '_' and '-'")
    for label, fn in (("run_fn", run_fn), ("validate_fn", validate_fn)):
        if not callable(fn):
            raise TypeError(f"{label} of task kind {name!r} is not callable")
    qual = getattr(run_fn, "__qualname__", "")
    if "<lambda>" in qual or "<locals>" in qual:
        raise ValueError(f"run_fn of task kind {name!r} must be a module-level function "
                         f"(workers import it by name), not {qual}")
    kind = TaskKind(name, run_fn, validate_fn, uses_seed=bool(uses_seed), version=int(version),
                    description=description)
    old = _KINDS.get(name)
    if old is not None and not replace and _ident(old) != _ident(kind):
        raise ValueError(f"task kind {name!r} is already registered by {old.run.__module__}; "
                         "pass replace=True to replace it")
    _KINDS[name] = kind
    return kind


def _ident(k: TaskKind) -> tuple:
    return (k.run.__module__, k.run.__qualname__, k.validate.__module__, k.validate.__qualname__,
            k.uses_seed, k.version)


def _load_modules() -> None:
    for mod in list(KIND_MODULES):
        if mod not in _loaded:
            _loaded.add(mod)
            importlib.import_module(mod)


def kind_names() -> list[str]:
    """Names of the registered task kinds (after importing :data:`KIND_MODULES`)."""
    _load_modules()
    return sorted(_KINDS)


def get_kind(name: str) -> TaskKind:
    """The registered kind ``name``; :class:`ConfigError` naming the known kinds otherwise."""
    _load_modules()
    if name not in _KINDS:
        known = sorted(_KINDS)
        close = difflib.get_close_matches(str(name), known, n=1)
        hint = f"; did you mean {close[0]!r}?" if close else ""
        raise ConfigError(f"kind = {name!r}: unknown task kind{hint} (allowed: {', '.join(known)})")
    return _KINDS[name]


_BASE_DIR: contextvars.ContextVar[Path | None] = contextvars.ContextVar("mrinav_sweep_base_dir", default=None)


@contextlib.contextmanager
def spec_base_dir(path: str | Path | None) -> Iterator[None]:
    """While validating, take relative paths in specifications from ``path`` (None: cwd)."""
    token = _BASE_DIR.set(Path(path).resolve() if path is not None else None)
    try:
        yield
    finally:
        _BASE_DIR.reset(token)


def resolve_spec_path(path: str | Path) -> Path:
    """An absolute path for a file named in a specification (for ``validate_fn``): relative
    paths are taken from the sweep file's folder (or the current folder)."""
    p = Path(path).expanduser()
    if p.is_absolute():
        return p
    base = _BASE_DIR.get()
    return (base / p) if base is not None else p.resolve()
