"""The ``crident`` console command.

Every subcommand lives in its own module under :mod:`crident.commands`; each module exposes
``register(subparsers)`` which adds its parser and sets ``func`` to the handler.  The handler takes the
parsed arguments and returns the process exit code.

Errors: a :class:`crident.errors.InputError` (a bad spec, argument or path; the commands convert a
missing or unreadable user file into one, naming the path) is printed as one line on stderr with exit
code 2.  Any other exception is a bug in crident and propagates as such (a traceback, exit code 1).
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from crident.errors import InputError

COMMANDS = ("guideline", "signal", "design", "reproduce")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser with every available subcommand registered."""
    parser = argparse.ArgumentParser(
        prog="crident",
        description="Plant-friendly multivariable system identification: guidelines, signal design, "
        "optimisation-based input design and thesis reproductions.",
    )
    from crident import __version__

    parser.add_argument("--version", action="version", version=f"crident {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        try:
            mod = importlib.import_module(f"crident.commands.{name}")
        except ModuleNotFoundError as exc:  # a command whose module is not part of this build
            if exc.name != f"crident.commands.{name}":
                raise
            continue
        mod.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``crident`` command; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except InputError as exc:
        msg = " ".join(str(exc).split())  # one line
        print(f"crident {args.command}: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
