"""``crident bench``: the design-problem suite over the registered solvers, on a local pool or a Dask cluster.

Example::

    crident bench --quick --out bench-run                  # a local process pool (one worker per core)
    crident bench --quick --out bench-run --workers 1      # one worker: the same table
    crident bench --dask --workers 2 --out bench-run       # a Dask LocalCluster of 2 worker processes
    crident bench --scheduler tcp://host:8786 --out bench-run --problems table2-case1,column-916

Each task is ``(problem, solver, seed)``: one seeded start of :func:`crident.solvers.solve`
(:mod:`crident.reproduce.bench`).  The rows come back in task order whatever finished first, so the table's
deterministic columns (everything but ``cpu_seconds`` and ``wall_seconds``) are the same to the last bit for
the serial run, any pool size and any Dask cluster.  Outputs, written together (:func:`crident.io.run_output`):
``bench.csv``, ``bench.json``, ``bench.md``, ``bench.png`` and ``manifest.json``.  A progress bar counts the
tasks on a terminal (``--no-progress`` turns it off).  Exit code 0 when the suite ran (failed solves are rows
with ``ok = no``, not errors), 2 on a bad option.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from crident.commands import add_executor_options
from crident.errors import InputError


def _names(text: str | None) -> list[str] | None:
    return None if text is None else text.split(",")


def register(subparsers: Any) -> None:
    """Add the ``bench`` parser to the ``crident`` subcommands and set its handler.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The object returned by ``ArgumentParser.add_subparsers``.
    """
    p = subparsers.add_parser(
        "bench", help="run the design-problem suite over the registered solvers (local pool or Dask)",
        description="The design problems of Tables 1-3 and 13 and the column cases (Ns = 210 to 8192) over the "
        "registered solvers, one seeded start per task, on a local process pool (default), one process "
        "(--serial), a Dask LocalCluster (--dask) or a Dask scheduler (--scheduler).  The table is "
        "the same for every executor and worker count, except its timing columns.")
    p.add_argument("--out", type=Path, default=None,
                   help="output directory (bench.csv, .json, .md, .png); required unless --list")
    p.add_argument("--quick", action="store_true", help="a small subset that runs in seconds")
    p.add_argument("--problems", default=None, help="comma-separated problem names (default all)")
    p.add_argument("--solvers", default=None, help="comma-separated solver names (default every registered one)")
    p.add_argument("--seeds", default="1", help="seeded starts per (problem, solver), seeds 0..N-1 (default 1)")
    add_executor_options(p, default="pool")
    p.add_argument("--list", action="store_true", help="list the problems and solvers and exit")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def _int(text: str | None, name: str, low: int) -> int | None:
    if text is None:
        return None
    try:
        value = int(text)
    except ValueError:
        raise InputError(f"{name}: must be an integer >= {low}, got {text!r}") from None
    if value < low or value > 10_000:
        raise InputError(f"{name}: must be an integer in {low} .. 10000, got {value}")
    return value


def run(args: argparse.Namespace) -> int:
    """Handle ``crident bench``; returns the exit code."""
    from crident.commands import command_line, executor_from_args, report_replaced
    from crident.io import run_output
    from crident.reproduce import bench

    if args.list:
        for name, p in bench.PROBLEMS.items():
            print(f"{name:16s} {p.title}")
        print("solvers: " + ", ".join(bench.registered_solvers()))
        return 0
    if args.out is None:
        raise InputError("--out: required (the folder for bench.csv, .json, .md and .png)")
    ex = executor_from_args(args, default="pool")
    seeds = _int(args.seeds, "--seeds", 1)
    task_list = bench.tasks(_names(args.problems), _names(args.solvers), quick=args.quick, seeds=seeds or 1)
    rd = run_output(args.out, command_line(args))
    progress = not args.no_progress and sys.stderr.isatty()
    with ex:
        rows = bench.run(ex, task_list, progress=progress)
    with rd:
        bench.write(rd.path, rows, repr(ex))
    report_replaced(rd)
    n_ok = sum(bool(r["ok"]) for r in rows)
    n_acc = sum(bool(r["accepted"]) for r in rows)
    print(f"{len(rows)} tasks on {ex!r}: {n_acc} accepted, {n_ok} ok; written to {rd.out}")
    return 0
