"""Controllers from outside mrinav: import paths and installed entry points.

Two ways to name a controller that lives in a user's own package, both resolved by name in
every process that builds it (the benchmark's process-pool and Dask workers start fresh and
never saw an in-process :func:`~mrinav.controllers.register_controller`):

- **Import path** ``py:package.module:factory`` (:func:`import_factory`): the module is
  imported and ``factory`` (a dotted attribute path) taken from it. It must be importable
  in every worker — an installed package, or a folder on ``PYTHONPATH``.
- **Entry point** in the group :data:`ENTRY_POINT_GROUP` of an installed distribution
  (:func:`entry_point_names`, :func:`load_entry_point`), declared in its ``pyproject.toml``::

      [project.entry-points."mrinav.controllers"]
      my_push = "my_package.controllers:MyPush"

  The name (``my_push``) then appears in ``controller_names()``, in
  ``mrinav bench controllers --list`` and in the default benchmark. A shipped name wins
  over an entry point of the same name.

A factory is called ``factory(scenario, **settings)`` and returns a controller (a
:class:`~mrinav.controllers.base.Controller` subclass is one). :func:`source_of` describes
where a controller comes from (import path or entry point, distribution and version, a hash
of the module file) for the benchmark's JSON. Errors are one-line
:class:`~mrinav.config.ConfigError` naming the missing module or attribute.
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
from importlib import metadata
from pathlib import Path
from typing import Any, Callable

import mrinav
from mrinav.config import ConfigError

#: Entry-point group of installed packages' controllers.
ENTRY_POINT_GROUP = "mrinav.controllers"
#: Prefix of import-path controller names (``py:package.module:factory``).
IMPORT_PREFIX = "py"


def split_import_path(path: str) -> tuple[str, str]:
    """``"package.module:factory"`` → ``("package.module", "factory")`` (ConfigError otherwise)."""
    module, sep, attr = str(path).partition(":")
    ok = sep and module and attr and all(p.isidentifier() for p in module.split(".")) \
        and all(p.isidentifier() for p in attr.split("."))
    if not ok:
        raise ConfigError(f"controller = 'py:{path}': allowed py:package.module:factory "
                          f"(a module import path, a colon, the factory's name)")
    return module, attr


def import_factory(path: str) -> Callable[..., Any]:
    """The factory at the import path ``"package.module:factory"`` (``py:`` names).

    One-line :class:`~mrinav.config.ConfigError` if the module cannot be found, raises on
    import, or has no such attribute, or the attribute is not callable.
    """
    module, attr = split_import_path(path)
    name = f"py:{path}"
    try:
        mod = importlib.import_module(module)
    except ModuleNotFoundError as err:
        missing = err.name or module
        raise ConfigError(f"controller = {name!r}: no module named {missing!r} (install the package that "
                          f"provides {module!r} or put its folder on PYTHONPATH)") from None
    except Exception as err:  # the user's module raised while importing: name it on one line
        msg = str(err).splitlines()[0] if str(err) else ""
        raise ConfigError(f"controller = {name!r}: importing {module!r} raised {type(err).__name__}: {msg}") from None
    obj: Any = mod
    for part in attr.split("."):
        if not hasattr(obj, part):
            raise ConfigError(f"controller = {name!r}: module {module!r} has no attribute {attr!r}")
        obj = getattr(obj, part)
    if not callable(obj):
        raise ConfigError(f"controller = {name!r}: {module}.{attr} is a {type(obj).__name__}, not a factory "
                          f"(a Controller subclass or a function (scenario, **settings) -> controller)")
    return obj


def _entry_points() -> dict[str, metadata.EntryPoint]:
    """The group's entry points by name (the first distribution on ``sys.path`` wins)."""
    out: dict[str, metadata.EntryPoint] = {}
    for ep in metadata.entry_points(group=ENTRY_POINT_GROUP):
        out.setdefault(ep.name, ep)
    return out


def entry_point_names() -> list[str]:
    """Names of the installed entry points of :data:`ENTRY_POINT_GROUP`, sorted (valid
    registry names only: letters, digits, ``_``)."""
    return sorted(n for n in _entry_points() if n and n.replace("_", "").isalnum())


def _dist_of(ep: metadata.EntryPoint) -> tuple[str | None, str | None]:
    dist = getattr(ep, "dist", None)
    if dist is None:
        return None, None
    return dist.metadata["Name"], dist.version


def load_entry_point(name: str) -> Callable[..., Any] | None:
    """The factory of the entry point ``name`` (None if there is none); one-line
    ConfigError if it fails to load."""
    ep = _entry_points().get(name)
    if ep is None or not name.replace("_", "").isalnum():
        return None
    try:
        obj = ep.load()
    except Exception as err:
        dist, _ = _dist_of(ep)
        msg = str(err).splitlines()[0] if str(err) else ""
        raise ConfigError(f"controller = {name!r}: entry point {ep.name} = {ep.value} (group {ENTRY_POINT_GROUP}, "
                          f"distribution {dist}) failed to load: {type(err).__name__}: {msg}") from None
    if not callable(obj):
        raise ConfigError(f"controller = {name!r}: entry point {ep.name} = {ep.value} is not callable")
    return obj


def _distribution_of_module(module: str) -> tuple[str | None, str | None]:
    """``(distribution, version)`` that installs the top-level package of ``module``, or
    (None, None) for a module only on ``sys.path``."""
    top = module.split(".")[0]
    try:
        dists = metadata.packages_distributions().get(top) or []
    except Exception:
        dists = []
    for d in dists:
        try:
            return d, metadata.version(d)
        except metadata.PackageNotFoundError:
            continue
    return None, None


def _file_sha256(module: str) -> str | None:
    """SHA-256 of the module's source file (None without one)."""
    try:
        spec = importlib.util.find_spec(module)
    except (ImportError, ValueError):
        return None
    if spec is None or not spec.origin or not Path(spec.origin).is_file():
        return None
    return hashlib.sha256(Path(spec.origin).read_bytes()).hexdigest()


def _qualified(obj) -> str | None:
    mod, qual = getattr(obj, "__module__", None), getattr(obj, "__qualname__", None)
    return f"{mod}:{qual}" if mod and qual else None


def source_of(name: str, factory=None) -> dict:
    """Where the controller ``name`` comes from (JSON-ready):

    ``{"kind": "import_path" | "entry_point" | "mrinav" | "registered", "factory":
    "module:qualname", "distribution", "version", "module_sha256"}`` plus ``import_path``
    (``py:`` names) or ``entry_point`` (``name = module:attr``). ``kind`` ``mrinav``: shipped
    with mrinav; ``registered``: registered in this process by :func:`register_controller`
    (not reproducible in a fresh process). ``distribution``/``version``: the installed
    distribution providing the factory's top-level package (None for a folder on
    ``PYTHONPATH``); ``module_sha256``: of the factory module's file.
    """
    if name.startswith(IMPORT_PREFIX + ":"):
        path = name[len(IMPORT_PREFIX) + 1:]
        module, _ = split_import_path(path)
        dist, ver = _distribution_of_module(module)
        return {"kind": "import_path", "import_path": path, "factory": path, "distribution": dist, "version": ver,
                "module_sha256": _file_sha256(module)}
    qual = _qualified(factory) if factory is not None else None
    module = qual.split(":")[0] if qual else None
    if module and (module == "mrinav" or module.startswith("mrinav.")):
        return {"kind": "mrinav", "factory": qual, "distribution": "mrinav", "version": mrinav.__version__,
                "module_sha256": _file_sha256(module)}
    ep = _entry_points().get(name)
    if ep is not None:
        dist, ver = _dist_of(ep)
        return {"kind": "entry_point", "entry_point": f"{ep.name} = {ep.value}", "group": ENTRY_POINT_GROUP,
                "factory": ep.value, "distribution": dist, "version": ver,
                "module_sha256": _file_sha256(ep.value.partition(":")[0].strip())}
    dist, ver = _distribution_of_module(module) if module else (None, None)
    return {"kind": "registered", "factory": qual, "distribution": dist, "version": ver,
            "module_sha256": _file_sha256(module) if module else None}


__all__ = ["ENTRY_POINT_GROUP", "IMPORT_PREFIX", "split_import_path", "import_factory", "entry_point_names",
           "load_entry_point", "source_of"]
