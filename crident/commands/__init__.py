"""Subcommands of the ``crident`` console command, one module each (see :mod:`crident.cli`).

The helpers here are shared by the commands that read a TOML spec and write a run folder.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # the parsers are built without crident.io (numpy, the signal layer): see crident.cli
    from crident.io import RunDir


def add_spec_command(subparsers: Any, name: str, help: str, description: str, spec_help: str,
                     handler: Callable[[argparse.Namespace], int]) -> argparse.ArgumentParser:
    """Add the subcommand ``name`` that reads a TOML spec (positional ``spec``) and writes the folder ``--out``;
    returns its parser (for further options)."""
    p = subparsers.add_parser(name, help=help, description=description)
    p.add_argument("spec", type=Path, help=spec_help)
    p.add_argument("--out", type=Path, required=True,
                   help="output directory (created if missing; the run's files are moved in together, "
                   "with manifest.json)")
    p.set_defaults(func=handler)
    return p


def command_line(args: argparse.Namespace) -> str:
    """The command line of the run, for its manifest (set by :func:`crident.cli.main`)."""
    return str(getattr(args, "command_line", f"crident {getattr(args, 'command', '')}".strip()))


def report_replaced(rd: RunDir) -> None:
    """Print the one line saying what of an earlier run in the output folder was replaced (if anything)."""
    if rd.summary:
        print(rd.summary)


def check_count(value: Any, name: str, minimum: int) -> int:
    """``value`` when it is an integer >= ``minimum`` (a command-line override such as ``--starts``)."""
    from crident.errors import require_int

    return require_int(f"{name}:", value, minimum)
