"""Subcommands of the ``mrinav`` command line (one module each, see :mod:`mrinav.cli`)."""
