"""``mrinav bench bolus``: inject N bodies with flow-weighted entry positions into a scenario,
hold one gradient command, and report the fraction reaching each outlet with Wilson
confidence intervals next to the flow split (JSON and a figure).

The bodies are independent (one body per environment of the compiled step) and move with
the scenario's physics (``--physics v1`` by default, the v1 motion; ``v0`` the fixed
sub-step motion): :func:`mrinav.envs.bolus.run_bolus`. The JSON has ``scenario``,
``physics``, ``fluid``, ``body``, ``scanner``, ``gradient_T_per_m``, ``n``, ``seed``,
``cycles``, ``outlets`` (per leaf: ``count``, ``fraction``, ``ci``, ``flow_split``),
``unresolved`` (bodies still in the tree after ``--max-cycles``), ``entry`` (how entry
positions were drawn) and ``wall_s``. Everything is validated before anything is written;
the figure and the JSON are written atomically, the figure first.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from mrinav.fluids import FLUID_OPTION_HELP, fluid_option
from mrinav.nav.sources import HELD_SOURCE_OPTION_HELP, SOURCE_OPTION_HELP


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--json", required=True, help="output JSON file")
    p.add_argument("--figure", default=None, help="output figure (default: the JSON path with .png)")
    p.add_argument("--scenario", default="phantom",
                   help="a scenario preset (mrinav.envs.scenarios.SCENARIOS), or 'tree' with --tree")
    p.add_argument("--tree", default=None, help="a vessel tree JSON file (mrinav.nav.vessels.load_tree)")
    p.add_argument("--mean-speed", default=None,
                   help="root mean flow speed with --tree, e.g. '1 cm/s' (a bare number is m/s)")
    p.add_argument("--n", type=int, default=200, help="bodies in the bolus")
    p.add_argument("--gradient", default=None,
                   help="held gradient per axis, comma-separated, e.g. '0,-40 mT/m' or '0,-0.04' (T/m); "
                        "default zero")
    p.add_argument("--physics", default="v1", choices=["v0", "v1"], help="body motion")
    p.add_argument("--tolerance", type=float, default=None, help="v1 local error target (default the v1 default)")
    p.add_argument("--body", default=None, help="body preset or JSON dict of Body fields (default the scenario's)")
    act = p.add_mutually_exclusive_group()
    act.add_argument("--scanner", default=None, help="scanner preset or JSON dict (default the scenario's)")
    act.add_argument("--source", default=None, help=SOURCE_OPTION_HELP)
    p.add_argument("--held-source", default=None, help=HELD_SOURCE_OPTION_HELP)
    p.add_argument("--fluid", default=None, help=FLUID_OPTION_HELP + " (default: the scenario's)")
    p.add_argument("--seed", type=int, default=0, help="seed of the entry positions")
    p.add_argument("--max-cycles", type=int, default=None, help="MRI cycles at most (default the scenario's limit)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _json_or_name(value, flag):
    from mrinav.config import ConfigError

    if value is None or not value.lstrip().startswith("{"):
        return value
    try:
        return json.loads(value)
    except json.JSONDecodeError as e:
        raise ConfigError(f"{flag} {value!r}: not a JSON dict ({e.msg})") from None


def parse_gradient(text: str | None, dim: int):
    """``'0,-40 mT/m'`` → array [T/m]; a unit on the last value applies to every value."""
    from mrinav.config import ConfigError, parse_quantity

    if text is None:
        return np.zeros(dim)
    parts = [s.strip() for s in str(text).split(",")]
    unit = None
    last = parts[-1].split(None, 1)
    if len(last) == 2:
        parts[-1], unit = last
    try:
        vals = [float(parse_quantity(f"{v} {unit}" if unit else v, "T/m")) for v in parts]
    except ValueError as e:
        raise ConfigError(f"--gradient {text!r}: {e} (e.g. '0,-40 mT/m')") from None
    if len(vals) != dim:
        raise ConfigError(f"--gradient {text!r}: allowed {dim} values (one per axis of the {dim}-D tree)")
    return np.array(vals)


def build(args):
    """The scenario of the arguments (validated; nothing written)."""
    from mrinav.config import ConfigError, parse_quantity
    from mrinav.envs.scenarios import SCENARIOS, build_scenario, make_scenario

    body = _json_or_name(args.body, "--body")
    scanner = _json_or_name(args.scanner, "--scanner")
    from mrinav.nav.sources import held_source_option, navigation_source_option

    fluid, _ = fluid_option(args.fluid)
    src, _ = navigation_source_option(getattr(args, "source", None))
    held, _ = held_source_option(getattr(args, "held_source", None))
    ov = dict(body=body, scanner=scanner, source=src, held_source=held, fluid=fluid, physics=args.physics,
              tolerance=args.tolerance)
    if args.tree is not None:
        from mrinav.nav.vessels import load_tree

        if args.mean_speed is None:
            raise ConfigError("--tree: --mean-speed is required (the root's mean flow speed, e.g. '1 cm/s')")
        try:
            v = float(parse_quantity(args.mean_speed, "m/s"))
        except ValueError as e:
            raise ConfigError(f"--mean-speed {args.mean_speed!r}: {e}") from None
        if not 0.0 < v <= 10.0:
            raise ConfigError(f"--mean-speed {args.mean_speed!r}: allowed range (0, 10] m/s")
        tree = load_tree(args.tree)
        kw = {k: x for k, x in ov.items() if x is not None}
        return build_scenario(tree, v, **kw)
    if args.scenario not in SCENARIOS:
        raise ConfigError(f"--scenario {args.scenario!r}: allowed {', '.join(SCENARIOS)} (or --tree FILE)")
    return make_scenario(args.scenario, body=body, scanner=scanner, source=src, held_source=held, fluid=fluid,
                         physics=args.physics, tolerance=args.tolerance)


def figure(scn, res):
    """Outlet fractions with their intervals against the flow split, and the entry offsets."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mrinav.nav.bolus import entry_density

    leaves = [int(s) for s in scn.tree.leaves]
    fr = res.fractions["per_outlet"]
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(9.0, 3.6))
    x = np.arange(len(leaves))
    f = np.array([fr[s]["fraction"] for s in leaves])
    lo = np.array([fr[s]["ci"][0] for s in leaves])
    hi = np.array([fr[s]["ci"][1] for s in leaves])
    ax.bar(x, f, color="#4c78a8", label=f"bolus (n = {res.fractions['n']}), Wilson 95 %")
    ax.errorbar(x, f, yerr=[f - lo, hi - f], fmt="none", ecolor="k", capsize=4)
    ax.scatter(x, [res.flow_split[s] for s in leaves], marker="_", s=600, color="#e45756", zorder=3,
               label="flow split")
    ax.set_xticks(x, [f"leaf {s}" for s in leaves])
    ax.set_ylabel("fraction of the bolus")
    ax.set_ylim(0, 1)
    ax.legend(fontsize=7, loc="upper left")
    un = res.fractions["unresolved"]["count"]
    ax.set_title(f"{scn.name}: G = {np.round(res.gradient * 1e3, 1).tolist()} mT/m"
                 + (f", {un} still in the tree" if un else ""), fontsize=8)
    off = res.offsets[:, 0]
    bx.hist(off, bins=40, range=(-1, 1), density=True, color="#9ecae9", label="entry offsets (first lateral axis)")
    if scn.tree.dim == 2:
        e = np.linspace(-1, 1, 401)
        d = entry_density(scn.tree, e, scn.bodies[0].hydrodynamic_radius)
        bx.plot(e, d / np.trapezoid(d, e), color="k", lw=1, label="flow-weighted density")
    bx.set_xlabel("lateral offset / free radius")
    bx.legend(fontsize=7)
    fig.tight_layout()
    return fig


def write_bolus(scn, n: int, gradient, out, fig_path, *, seed: int = 0, max_cycles: int | None = None,
                progress: bool = True) -> dict:
    """Run a bolus of ``n`` bodies through the scenario ``scn`` under the held ``gradient``
    [T/m per axis] (:func:`mrinav.envs.bolus.run_bolus`) and write the figure ``fig_path`` and
    the JSON ``out`` (atomically, the figure first); prints a one-line summary and returns the
    JSON's dict. The gradient is checked against the scanner's limit before anything runs."""
    from mrinav.envs.bolus import command, run_bolus
    from mrinav.fluids import fluid_summary
    from mrinav.io import atomic_path

    out, fig_path = Path(out), Path(fig_path)
    g = np.asarray(gradient, dtype=float)
    command(scn, g)                         # the gradient within the scanner's limits
    t0 = time.perf_counter()
    res = run_bolus(scn, n, gradient=g, seed=seed, max_cycles=max_cycles, progress=progress)
    wall = time.perf_counter() - t0
    leaves = [int(s) for s in scn.tree.leaves]
    data = {
        "scenario": scn.name, "description": scn.description, "physics": scn.physics,
        "tolerance": scn.tolerance, "fluid": fluid_summary(scn.fluid),
        "body": scn.bodies[0].model_dump(), "scanner": scn.scanner.model_dump(),
        "field_source": (None if scn.field_source is None else
                         {"kind": type(scn.field_source).__name__, "held": bool(scn.field_source_held),
                          **scn.field_source.model_dump()}),
        "gradient_T_per_m": res.gradient.tolist(), "n": n, "seed": seed, "cycles": res.cycles,
        "max_cycles": int(max_cycles or scn.max_episode_steps),
        "outlets": {str(s): {**res.fractions["per_outlet"][s], "flow_split": res.flow_split[s]} for s in leaves},
        "unresolved": res.fractions["unresolved"],
        "exit_time_s": {"median": float(np.nanmedian(res.exit_time)) if np.isfinite(res.exit_time).any() else None,
                        "max": float(np.nanmax(res.exit_time)) if np.isfinite(res.exit_time).any() else None},
        "entry": {"axial_m": scn.start_axial, "density": "axial fluid speed over the free inlet cross-section "
                  "(mrinav.nav.bolus.inlet_offsets)"},
        "wall_s": wall,
    }
    fig = figure(scn, res)
    import matplotlib.pyplot as plt

    with atomic_path(fig_path) as tmp_fig, atomic_path(out) as tmp_json:
        fig.savefig(tmp_fig, dpi=130, format=fig_path.suffix.lstrip(".") or "png")
        tmp_json.write_text(json.dumps(data, indent=1, default=_default) + "\n")
    plt.close(fig)
    per = ", ".join(f"leaf {s}: {res.fractions['per_outlet'][s]['fraction']:.3f} "
                    f"[{res.fractions['per_outlet'][s]['ci'][0]:.3f}, {res.fractions['per_outlet'][s]['ci'][1]:.3f}] "
                    f"(flow {res.flow_split[s]:.3f})" for s in leaves)
    print(f"bolus {scn.name} ({scn.physics}, n = {n}): {per}; still in the tree "
          f"{res.fractions['unresolved']['count']}; wrote {out}, {fig_path}")
    return data


def run(args) -> int:
    from mrinav.config import ConfigError
    from mrinav.io import check_out_path

    if not 1 <= args.n <= 1_000_000:
        raise ConfigError(f"--n {args.n}: allowed an integer in [1, 1000000]")
    if not 0 <= args.seed < 2**63:
        raise ConfigError(f"--seed {args.seed}: allowed an integer in [0, 2^63)")
    if args.max_cycles is not None and not 1 <= args.max_cycles <= 10**7:
        raise ConfigError(f"--max-cycles {args.max_cycles}: allowed an integer in [1, 1e7]")
    out = Path(args.json)
    fig_path = Path(args.figure) if args.figure else out.with_suffix(".png")
    for path, flag in ((out, "--json"), (fig_path, "--figure")):
        if path.is_dir():
            raise ConfigError(f"{flag} {path}: is a folder, not a file")
        check_out_path(path.parent if str(path.parent) else ".", flag)
    scn = build(args)
    g = parse_gradient(args.gradient, scn.tree.dim)
    write_bolus(scn, args.n, g, out, fig_path, seed=args.seed, max_cycles=args.max_cycles,
                progress=not args.no_progress)
    return 0


def _default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    raise TypeError(type(o).__name__)
