"""The package's import graph: the layer order, no circle, every module imports alone, no
production import of the force reference twin.

The graph counts every import of a package module, at module level *and* inside functions
(a function-local import only postpones a circle, it does not remove it). ``envs/`` and
``controllers/`` are installed as ``mrinav.envs`` and ``mrinav.controllers``.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = {"mrinav": ROOT / "mrinav", "mrinav.envs": ROOT / "envs", "mrinav.controllers": ROOT / "controllers"}


def _modules() -> dict[str, Path]:
    out = {}
    for pkg, folder in FOLDERS.items():
        for f in sorted(folder.rglob("*.py")):
            rel = f.relative_to(folder).with_suffix("").parts
            if pkg == "mrinav" and rel[0] in ("envs", "controllers"):
                continue
            parts = [p for p in rel if p != "__init__"]
            out[".".join([pkg, *parts])] = f
    return out


MODULES = _modules()


def _package_of(name: str, path: Path) -> str:
    return name if path.name == "__init__.py" else name.rsplit(".", 1)[0]


def imports_of(name: str, path: Path) -> set[str]:
    """Package modules that ``name`` imports (module level and function-local)."""
    tree = ast.parse(path.read_text(), filename=str(path))
    pkg = _package_of(name, path)
    found = set()
    for node in ast.walk(tree):
        targets = []
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")
                base = base[: len(base) - (node.level - 1)]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            targets = [mod] + [f"{mod}.{a.name}" for a in node.names]
        for t in targets:
            if t in MODULES:
                found.add(t)
    found.discard(name)
    return found


def _cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out = {}, {}, [], set(), []
    counter = [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in graph:
        if v not in index:
            visit(v)
    return out


def _graph() -> dict[str, set[str]]:
    return {m: imports_of(m, p) for m, p in MODULES.items()}


#: The layers of the package, lowest first (docs/architecture.md): a module may import its own
#: layer and the layers below it, never one above (function-local imports included). A
#: module belongs to the layer of the longest prefix listed (the root package ``mrinav``
#: itself matches only itself, so a new top-level module must be placed here).
LAYERS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("foundation", ("mrinav", "mrinav._registration", "mrinav.constants", "mrinav.config", "mrinav.laws",
                    "mrinav.symbolic", "mrinav.jit", "mrinav.io", "mrinav.stats", "mrinav.hydrodynamics", "mrinav.fluids",
                    "mrinav.viz")),
    ("analysis", ("mrinav.analysis",)),
    ("dem", ("mrinav.dem",)),
    ("studies", ("mrinav.aggregation", "mrinav.steerability")),
    ("nav", ("mrinav.nav",)),
    ("envs", ("mrinav.envs",)),
    ("controllers", ("mrinav.controllers",)),
    ("rl", ("mrinav.rl",)),
    ("sweep", ("mrinav.sweep",)),
    ("bench", ("mrinav.bench",)),
    ("commands", ("mrinav.commands", "mrinav.cli")),
)


def layer_of(module: str, layers=LAYERS) -> int:
    """Index in ``layers`` of the longest listed prefix of ``module`` (KeyError if none)."""
    best, rank = -1, None
    for i, (_, prefixes) in enumerate(layers):
        for p in prefixes:
            if (module == p or ("." in p and module.startswith(p + "."))) and len(p) > best:
                best, rank = len(p), i
    if rank is None:
        raise KeyError(module)
    return rank


def upward_imports(graph: dict[str, set[str]], layers=LAYERS) -> list[str]:
    """Every import of a module from a higher layer, as ``"a (layer) -> b (layer)"``."""
    out = []
    for m, targets in sorted(graph.items()):
        lm = layer_of(m, layers)
        for t in sorted(targets):
            lt = layer_of(t, layers)
            if lt > lm:
                out.append(f"{m} ({layers[lm][0]}) -> {t} ({layers[lt][0]})")
    return out


def test_the_layer_check_can_fail():
    layers = (("low", ("p", "p.a")), ("high", ("p.b", "p.a.top")))
    assert layer_of("p.a.x", layers) == 0 and layer_of("p.a.top.y", layers) == 1 and layer_of("p", layers) == 0
    with pytest.raises(KeyError):
        layer_of("p.c", layers)
    assert upward_imports({"p.a.x": {"p.b.y"}, "p.b.y": {"p.a.x"}}, layers) == ["p.a.x (low) -> p.b.y (high)"]
    assert upward_imports({"p.a.top": {"p.a.x"}, "p.b": {"p.a.top.y"}}, layers) == []


def test_every_module_has_a_layer():
    missing = []
    for m in MODULES:
        try:
            layer_of(m)
        except KeyError:
            missing.append(m)
    assert not missing, missing


def test_lower_layers_never_import_upper_ones():
    """The layer order of :data:`LAYERS`, imports at module level and inside functions alike."""
    up = upward_imports(_graph())
    assert not up, "imports up the layers:\n" + "\n".join(up)


def test_the_cycle_finder_can_fail():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": set()}) == [["a", "b", "c"]]
    assert _cycles({"a": {"b"}, "b": set()}) == []


def test_no_import_circle():
    cycles = _cycles(_graph())
    assert not cycles, "import circles: " + "; ".join(" <-> ".join(c) for c in cycles)


def test_no_production_import_of_the_force_reference():
    """The NumPy force reference is the kernels' test oracle; production code imports it
    only where a user asks for it (``compute_forces(backend="numpy")`` in mrinav.dem)."""
    users = sorted(m for m, p in MODULES.items() if "mrinav.dem.forces_ref" in imports_of(m, p))
    assert users == ["mrinav.dem"], users


def test_navigation_physics_has_no_gymnasium_import():
    for m, p in MODULES.items():
        if m.startswith("mrinav.nav"):
            tree = ast.parse(p.read_text())
            names = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
            names |= {(n.module or "").split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)}
            assert "gymnasium" not in names, m


@pytest.mark.parametrize("module", sorted(MODULES))
def test_module_imports_alone(module):
    """Each module imports in a fresh interpreter by itself (order-dependent circles fail here)."""
    r = subprocess.run([sys.executable, "-c", f"import {module}"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
