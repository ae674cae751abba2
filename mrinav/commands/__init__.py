"""Subcommands of the ``mrinav`` command line (one module each, see :mod:`mrinav.cli`)."""

from __future__ import annotations

import argparse

#: Help of ``--overwrite`` in the commands that write one run into ``--out``.
OVERWRITE_HELP = "replace the run already in --out (its files are removed first; other files stay)"


def add_command(sub, name: str, help: str, description: str) -> argparse.ArgumentParser:
    """Add the subcommand ``name`` to the subparsers ``sub``, its ``--help`` showing each
    option's default; returns its parser."""
    return sub.add_parser(name, help=help, description=description,
                          formatter_class=argparse.ArgumentDefaultsHelpFormatter)


def add_overwrite(parser) -> None:
    """Add ``--overwrite`` (:data:`OVERWRITE_HELP`) to ``parser`` or to a group of it."""
    parser.add_argument("--overwrite", action="store_true", help=OVERWRITE_HELP)
