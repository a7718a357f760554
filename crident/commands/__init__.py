"""Subcommands of the ``crident`` console command, one module each (see :mod:`crident.cli`)."""
