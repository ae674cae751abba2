"""The ``mrinav`` command line.

Each subcommand lives in :mod:`mrinav.commands` as a module with ``register(subparsers)``;
it adds its parser and sets ``func(args) -> int``. Configuration errors
(:class:`mrinav.config.ConfigError`) print one line and exit with status 2, before any
output file is written; so do errors of the file system (``OSError``: a full disk, a
folder without permission), with its message and the file.
"""

from __future__ import annotations

import argparse
import importlib
import sys

from mrinav import __version__
from mrinav.config import ConfigError

#: Subcommand modules, in the order ``mrinav --help`` lists them.
COMMANDS = ("demo", "steerability", "bench", "simulate", "plan", "navigate", "sweep", "train")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mrinav",
        description="mrinav: a testbed for MRI-guided magnetic drug delivery "
                    "(steerability, aggregation simulator, navigation environments).")
    parser.add_argument("--version", action="version", version=f"mrinav {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMANDS:
        importlib.import_module(f"mrinav.commands.{name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except ConfigError as err:
        print(f"mrinav {args.command}: error: {_one_line(err)}", file=sys.stderr)
        return 2
    except OSError as err:   # the file system refused (disk full, permissions …): one line too
        where = f": {err.filename}" if getattr(err, "filename", None) else ""
        print(f"mrinav {args.command}: error: {err.strerror or type(err).__name__}{where}", file=sys.stderr)
        return 2


def _one_line(err: BaseException) -> str:
    return " ".join(str(err).split())


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
