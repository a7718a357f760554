"""``crident reproduce TABLE --out DIR``: reproduce a table of the thesis.

Tables: ``table1`` (Shell fractionator: shifted PRBS, shifted and zippered multisines), ``table2``
(Model0 open-loop designs), ``gamma-ranges`` (the gamma intervals (2.78), (2.79), (2.134), (4.119),
(4.122)).  ``--quick`` runs a few starts (a first look, and the mode the tests use); the default is the
full search.  Writes ``DIR/TABLE.json``, ``DIR/TABLE.md`` and, per case, ``DIR/TABLE/<case>/signals.csv``
and PNG figures.
"""

from __future__ import annotations

import argparse
import importlib
from pathlib import Path
from typing import Any

from crident.errors import InputError
from crident.io import ensure_dir

TABLES = {"table1": "crident.reproduce.table1", "table2": "crident.reproduce.table2",
          "gamma-ranges": "crident.reproduce.gamma_ranges"}


def register(subparsers: Any) -> None:
    """Add the ``reproduce`` subcommand to ``subparsers`` (an ``argparse`` subparsers action)."""
    p = subparsers.add_parser("reproduce", help="reproduce a table of the thesis (table1, table2, gamma-ranges)",
                              description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("table", choices=sorted(TABLES), help="which table")
    p.add_argument("--out", required=True, type=Path, help="output folder")
    p.add_argument("--quick", action="store_true", help="a few starts only (fast)")
    p.add_argument("--starts", type=int, default=None, help="override the number of starts per case")
    p.add_argument("--seed", type=int, default=0, help="seed of the random starts (default 0)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=handler)


def handler(args: argparse.Namespace) -> int:
    """Run ``crident reproduce``; returns 0, or 1 when a design of the table is infeasible."""
    mod = importlib.import_module(TABLES[args.table])
    out = ensure_dir(args.out)
    if args.table == "gamma-ranges":
        rows = mod.reproduce(out)
        for r in rows:
            print(r)
        return 0
    settings = mod.Settings.quick() if args.quick else mod.Settings()
    settings.seed = args.seed
    if args.starts is not None:
        if args.starts < 1:
            raise InputError(f"--starts: must be >= 1, got {args.starts}")
        settings.set_starts(args.starts)
    rows = mod.reproduce(out, settings, progress=not args.no_progress)
    print((out / f"{args.table}.md").read_text())
    bad = [r["case"] for r in rows if not r.get("feasible", True)]
    if bad:
        print(f"infeasible designs: {bad}")
        return 1
    return 0
