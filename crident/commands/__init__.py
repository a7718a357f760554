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


def add_executor_options(p: argparse.ArgumentParser, *, default: str = "pool") -> None:
    """Add ``--workers N``, ``--dask`` and ``--scheduler ADDRESS`` (and ``--serial`` when the default is a local
    pool) to ``p``: where the command's independent tasks run (:func:`executor_from_args`)."""
    if default == "pool":
        p.add_argument("--workers", default=None, help="worker processes (default: the cores; 2 for --dask)")
        p.add_argument("--serial", action="store_true", help="run in this process (no workers)")
    else:
        p.add_argument("--workers", default=None,
                       help="worker processes of a local pool for the starts and seed sweeps (default 1: this "
                            "process; 2 for --dask); the numbers do not depend on it")
    p.add_argument("--dask", action="store_true", help="run on a Dask LocalCluster started for the run")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS", help="run on the Dask scheduler at ADDRESS")


def parse_workers(text: Any, name: str = "--workers") -> int | None:
    """``--workers``: ``None`` when not given, else an integer in 1 .. 10000 (an :class:`InputError` naming it)."""
    from crident.errors import InputError

    if text is None:
        return None
    try:
        value = int(text)
    except (TypeError, ValueError):
        raise InputError(f"{name}: must be an integer >= 1, got {text!r}") from None
    if value < 1 or value > 10_000:
        raise InputError(f"{name}: must be an integer in 1 .. 10000, got {value}")
    return value


def executor_from_args(args: argparse.Namespace, default: str = "pool") -> Any:
    """The :class:`crident.executor.Executor` of ``--serial``/``--workers``/``--dask``/``--scheduler``.

    ``default`` is the kind without a choice: ``"pool"`` (``crident bench``: a local pool of the cores) or
    ``"serial"`` (``crident reproduce``: this process, and a local pool when ``--workers`` is above 1).

    Raises
    ------
    InputError
        Two of ``--serial``, ``--dask``, ``--scheduler`` together, or a bad ``--workers``.
    """
    from crident.errors import InputError
    from crident.executor import executor

    serial = bool(getattr(args, "serial", False))
    dask = bool(getattr(args, "dask", False))
    scheduler = getattr(args, "scheduler", None)
    if sum([serial, dask, scheduler is not None]) > 1:
        raise InputError("--serial, --dask and --scheduler: choose at most one")
    workers = parse_workers(getattr(args, "workers", None))
    if dask or scheduler is not None:
        return executor("dask", workers, scheduler)
    if serial:
        if workers not in (None, 1):
            raise InputError(f"--workers: --serial runs in this process (one worker), got {workers}")
        return executor("serial")
    if default == "serial" and (workers is None or workers == 1):
        return executor("serial")
    return executor("pool", workers)
