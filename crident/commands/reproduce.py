"""``crident reproduce TABLE --out DIR``: reproduce a table of the thesis.

Tables: ``table1`` (Shell fractionator: shifted PRBS, shifted and zippered multisines), ``table2`` (Model0
open-loop designs), ``table3`` (the Model0 closed-loop design), ``gamma-ranges`` (the gamma intervals (2.78),
(2.79), (2.134), (4.119), (4.122)), ``fig35`` (Figures 34-36: PI controllers from 2nd-order ARX models of each
Table 2 / Table 3 signal, noise-free and at SNR -10 dB over ``--seeds`` noise seeds; ``--signals DIR`` reads
the signals of an earlier ``reproduce table2 --out DIR`` run instead of designing them), ``chapter3`` (Chapter 3
Section 7, Figures 46-54: unweighted and control-relevant [1 1 1] MFD fits of the modified Shell fractionator
(3.81) from the ETFE of the thesis' zippered design with its mask T_m (``--design full-column``: the departure,
run beside it), noise-free and with sigma_d^2 = 2 over ``--seeds`` seeds, MPC tracking on the true plant, a
claims page), ``table7`` (the Weischedel-McAvoy column's zippered and shifted multisine
parameters from the guidelines, with the column model's time constants checked against the prior), ``weyl-model0``
(Chapter 5, Section 3.3: the Weyl-discrepancy designs of Experiments 1 and 2 on Model0, the min CF(y)
comparison and a crest-factor Pareto sweep, with state-space plots like Figures 108-109), ``table8`` (cases A-F
of Table 5 designed with their ARX / NARX / PI-ARX predictors and run on the Weischedel-McAvoy column, with the
MPC setpoint test), ``table13`` (Chapter 5 Section 4: min CF(u), min CF(y) and Weyl designs with the NARX
predictor on the column, MoD models validated on a second Weyl signal, MoD-MPC setpoint series on the column),
``table10`` (Chapter 4 Section 2.2: the SISO monitoring stages on 1/(10s+1), min CF(u) under move and amplitude
limits, one monitoring session) and ``table11`` (Chapter 4 Section 7: the Jacobsen-Skogestad monitoring sessions
over ``--seeds`` noise seeds, stages 1, 2, 3a and 3b, each session with its ``session.toml``).
``all`` runs every table (``--only T1,T2``: those) into one ``DIR``, each exactly as ``crident reproduce TABLE
--out DIR`` runs it (``--jobs N`` of them at once in worker processes, default 2, the same files), then writes
``DIR/index.html`` (the thesis' numbers beside ours with the deltas coloured, every claim, every figure, the solver
statistics) and one page ``DIR/<table>.html`` per table (:mod:`crident.report`).
``--quick`` runs a
few starts (a first look, and the mode the tests use; for fig35: no signal design and 4 seeds; for chapter3: 3
seeds); the default is
the full search.
Writes ``DIR/TABLE.json``, ``DIR/TABLE.md`` and, per case, ``DIR/TABLE/<case>/signals.csv``
and PNG figures, all moved into ``DIR`` together with ``DIR/manifest.json`` at the end
(:func:`crident.io.run_output`).  ``--out``, ``--seed`` and ``--starts`` are checked before any work.
Ctrl-C stops the run at once (exit code 130): the cases completed before it are written, their rows in
``TABLE.json`` with ``"partial": true`` and the manifest ``complete: false``.
"""

from __future__ import annotations

import argparse
import importlib
from pathlib import Path
from typing import Any

from crident import interrupt
from crident.commands import add_executor_options, check_count, command_line, executor_from_args, report_replaced
from crident.io import RunDir, run_output

TABLES = {"table1": "crident.reproduce.table1", "table2": "crident.reproduce.table2",
          "table3": "crident.reproduce.table3", "gamma-ranges": "crident.reproduce.gamma_ranges",
          "fig35": "crident.reproduce.fig35",
          "chapter3": "crident.reproduce.chapter3",
          "table7": "crident.reproduce.table7",
          "weyl-model0": "crident.reproduce.weyl_model0",
          "table8": "crident.reproduce.table8",
          "table13": "crident.reproduce.table13",
          "table10": "crident.reproduce.table10",
          "table11": "crident.reproduce.table11",
          }


TABLE_HELP = {
    "table1": "Shell fractionator: shifted PRBS, shifted and zippered multisines",
    "table2": "Model0 open-loop designs (four cases)",
    "table3": "the Model0 closed-loop design",
    "gamma-ranges": "the gamma intervals (2.78), (2.79), (2.134), (4.119), (4.122)",
    "fig35": "Figures 34-36: PI controllers from ARX models of each Table 2 / Table 3 signal, noise-free and at "
             "SNR -10 dB over --seeds noise seeds (--signals DIR: the signals of an earlier reproduce table2)",
    "chapter3": "Chapter 3 Section 7, Figures 46-54: unweighted and control-relevant MFD fits of the Shell (3.81), "
                "MPC tracking, a claims page",
    "table7": "the Weischedel-McAvoy column's multisine parameters from the guidelines, with the column checked",
    "weyl-model0": "Chapter 5 Section 3.3: the Weyl-discrepancy designs on Model0, the min CF(y) comparison and a "
                   "crest-factor Pareto sweep (Figures 108-109)",
    "table8": "cases A-F of Table 5 designed and run on the Weischedel-McAvoy column, with the MPC setpoint test",
    "table13": "Chapter 5 Section 4: min CF(u), min CF(y) and Weyl designs on the column, MoD models, MoD-MPC",
    "table10": "Chapter 4 Section 2.2: the SISO monitoring stages on 1/(10s+1), one monitoring session",
    "table11": "Chapter 4 Section 7: the Jacobsen-Skogestad monitoring sessions over --seeds noise seeds",
}
"""One line per table for ``crident reproduce --help`` (plain text: the help prints no docstring markup)."""


def help_text() -> str:
    """The plain-text description of ``crident reproduce --help``: one line per table, then the outputs."""
    import textwrap

    width = max(len(t) for t in TABLES)
    rows = [textwrap.fill(TABLE_HELP.get(t, ""), 100, initial_indent=f"  {t:<{width}}  ",
                          subsequent_indent=" " * (width + 4)) for t in TABLES]
    return ("Reproduce a table of the thesis into DIR.\n\ntables:\n" + "\n".join(rows) + "\n"
            f"  {'all':<{width}}  every table into DIR (--only T1,T2: those; --jobs N at once, default 2), with "
            "DIR/index.html and a page\n" + " " * (width + 4) + "per table\n\n"
            "--quick runs a few starts (a first look, and the mode the tests use); the default is the full search.\n"
            "Writes DIR/TABLE.json, DIR/TABLE.md and, per case, DIR/TABLE/<case>/signals.csv and PNG figures, moved\n"
            "into DIR together with DIR/manifest.json at the end.  --out, --seed and --starts are checked before any\n"
            "work.  --workers N (a local pool), --dask (a Dask LocalCluster) or --scheduler ADDRESS run the starts\n"
            "and seed sweeps in parallel, with the same numbers.  Ctrl-C stops the run at once (exit code 130): the\n"
            "cases completed before it are written, their rows marked \"partial\": true and the manifest complete:\n"
            "false.")


def register(subparsers: Any) -> None:
    """Add the ``reproduce`` subcommand to ``subparsers`` (an ``argparse`` subparsers action)."""
    p = subparsers.add_parser("reproduce",
                              help=f"reproduce a table of the thesis ({', '.join(TABLES)})",
                              description=help_text(), formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("table", choices=[*sorted(TABLES), "all"],
                   help="which table (listed above), or all: every one into DIR with DIR/index.html")
    p.add_argument("--out", required=True, type=Path, help="output folder")
    p.add_argument("--quick", action="store_true", help="a few starts only (fast)")
    p.add_argument("--starts", type=int, default=None, help="override the number of starts per case")
    p.add_argument("--seed", type=int, default=0, help="seed of the random starts (default 0)")
    p.add_argument("--seeds", type=int, default=None,
                   help="fig35: noise seeds per case (default 100; quick 4); chapter3: noise seeds (default 20; "
                        "quick 3); table11: noise seeds from --seed (default 10; quick 2); weyl-model0: designs per "
                        "case, seeds from --seed (default 5; quick 2)")
    p.add_argument("--signals", type=Path, default=None,
                   help="fig35: the output folder of an earlier `reproduce table2` run to take the signals from")
    p.add_argument("--limits", default=None,
                   help="weyl-model0: the limits |u|,|du|,|y|,|dy| over the second cycle, four numbers > 0 "
                        "separated by commas (default 1,0.5,1,0.5; the box C_y follows |y|)")
    p.add_argument("--pareto", choices=("y", "u", "both", "none"), default=None,
                   help="weyl-model0: what the crest-factor bound of the Pareto sweep limits (default y; none: no "
                        "sweep)")
    p.add_argument("--design", default=None,
                   help="chapter3: the experiment of the claims and figures (default zippered, the thesis'; "
                        "full-column is the departure; the other design is run beside it)")
    p.add_argument("--only", default=None,
                   help="all: the tables to run, separated by commas (default every table, in the listed order)")
    add_executor_options(p, default="serial")
    p.add_argument("--jobs", default=None,
                   help="all: how many tables run at once, each in a worker process (default 2, or 1 with --workers, "
                        "--dask or --scheduler; 1: one after another in this process); the numbers do not depend "
                        "on it")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=handler)


def handler(args: argparse.Namespace) -> int:
    """Run ``crident reproduce``; returns 0, or 1 when a design of the table is infeasible (``all``: when any
    table's run returned 1 or failed)."""
    if args.table == "all":
        return run_all(args)
    for opt in ("only", "jobs"):
        if getattr(args, opt, None) is not None:
            from crident.errors import InputError

            raise InputError(f"--{opt}: only all takes it, not {args.table}")
    return run_table(args)


def run_table(args: argparse.Namespace, echo: bool = True) -> int:
    """``crident reproduce TABLE``: the one path every table takes, alone or under ``all`` (so the numbers of
    ``all`` are those of the single reproduction by construction); ``echo`` prints the Markdown report."""
    rd = run_output(args.out, command_line(args))
    seed = check_count(args.seed, "--seed", 0)
    starts = None if args.starts is None else check_count(args.starts, "--starts", 1)
    for opt, value, takers in (("--seeds", args.seeds, ("fig35", "chapter3", "table11", "weyl-model0")),
                               ("--signals", args.signals, ("fig35",)),
                               ("--design", getattr(args, "design", None), ("chapter3",))):
        if value is not None and args.table not in takers:
            from crident.errors import InputError

            also = f" (and {', '.join(takers[1:])})" if len(takers) > 1 else ""
            raise InputError(f"{opt}: only {takers[0]} takes it{also}, not {args.table}")
    if args.limits is not None and args.table != "weyl-model0":
        from crident.errors import InputError

        raise InputError(f"--limits: only weyl-model0 takes it, not {args.table}")
    if getattr(args, "pareto", None) is not None and args.table != "weyl-model0":
        from crident.errors import InputError

        raise InputError(f"--pareto: only weyl-model0 takes it, not {args.table}")
    limits = None if args.limits is None else _limits(args.limits)
    seeds = None if args.seeds is None else check_count(args.seeds, "--seeds", 1)
    if args.signals is not None and not (args.signals / "table2").is_dir():
        from crident.errors import InputError

        raise InputError(f"--signals: {args.signals} has no table2/ folder (the --out of `crident reproduce table2`)")
    ex = executor_from_args(args, default="serial")  # checked before any work
    mod = importlib.import_module(TABLES[args.table])
    if args.table == "gamma-ranges":
        with rd:
            rows = mod.reproduce(rd.path)
        if echo:
            for r in rows:
                print(r)
        report_replaced(rd)
        args.written = [f["name"] for f in rd.files]
        return 0
    settings = mod.Settings.quick() if args.quick else mod.Settings()
    settings.seed = seed
    if starts is not None:
        settings.set_starts(starts)
    if seeds is not None:
        settings.seeds = seeds
    if args.signals is not None:
        settings.signals_dir = args.signals
    if getattr(args, "design", None) is not None:
        from crident.errors import require_choice

        settings.design = require_choice("--design", args.design, ("zippered", "full-column"), joined=True)
    if limits is not None:
        settings.max_abs_u, settings.max_du, settings.max_abs_y, settings.max_dy = limits
        settings.box = limits[2]
    if getattr(args, "pareto", None) == "none":
        settings.pareto_cf = ()
    elif getattr(args, "pareto", None) is not None:
        settings.pareto_signal = args.pareto
    from threadpoolctl import threadpool_limits

    from crident.executor import using

    # the table's multistarts and seed sweeps run on the executor (the default, one process, as the plain loops);
    # BLAS and OpenMP on one thread, as in every executor's workers: the same numbers alone, under `all` and in a pool
    with rd, ex, using(None if ex.kind == "serial" else ex), threadpool_limits(limits=1):
        try:
            rows = mod.reproduce(rd.path, settings, progress=not args.no_progress)
        except interrupt.Interrupted as exc:
            if not exc.partial:  # no case completed: nothing is written (the run folder is discarded)
                raise
            with interrupt.deferred():  # a second Ctrl-C still exits at once
                rd.commit(partial=True)
            raise interrupt.Interrupted(
                f"{exc.what} ({len(exc.partial)} completed case(s) written to {rd.out / (args.table + '.json')}, "
                "marked partial)") from None
    if echo:
        print(_read_report(rd, args.table))
    report_replaced(rd)
    args.written = [f["name"] for f in rd.files]
    bad = [r["case"] for r in rows if not r.get("feasible", True)]
    if bad:
        print(f"infeasible designs: {bad}")
        return 1
    return 0


ALL_REFUSED = ("starts", "seeds", "signals", "limits", "pareto", "design")
"""The options ``reproduce all`` refuses (each belongs to one table or changes the tables' own settings)."""


def all_tables(only: str | None) -> list[str]:
    """The tables of ``reproduce all``: every key of :data:`TABLES` in order, or those ``--only`` names (checked:
    each a table, none twice)."""
    from crident.errors import InputError

    if only is None:
        return list(TABLES)
    names = [t.strip() for t in str(only).split(",") if t.strip()]
    bad = [t for t in names if t not in TABLES]
    if not names or bad:
        raise InputError(f"--only: {', '.join(bad) or 'nothing'} is not a table; allowed: {', '.join(TABLES)}")
    if len(set(names)) != len(names):
        raise InputError(f"--only: a table named twice in {only!r}")
    return [t for t in TABLES if t in names]


COST = {"quick": {"table1": 3, "table2": 23, "table3": 5, "gamma-ranges": 0, "fig35": 7, "chapter3": 11,
                  "table7": 1, "weyl-model0": 12, "table8": 46, "table13": 21, "table10": 4, "table11": 14},
        "full": {"table1": 7, "table2": 206, "table3": 70, "gamma-ranges": 0, "fig35": 285, "chapter3": 35,
                 "table7": 4, "weyl-model0": 2430, "table8": 823, "table13": 156, "table10": 33, "table11": 962}}
"""CPU seconds of each table, quick and full (``benchmarks/results_reproduce_all.md``): the order in which
``reproduce all --jobs N`` hands the tables to its workers, longest first, so that the longest table does not start
last.  Only the order depends on them, never a number."""


def all_jobs(args: argparse.Namespace) -> int:
    """``reproduce all``'s ``--jobs``: the tables run at once (default 2, at most the cores; 1 when the tables' own
    sweeps go to ``--workers``, ``--dask`` or ``--scheduler``, which ``--jobs`` above 1 refuses beside it)."""
    import os

    from crident.commands import parse_workers
    from crident.errors import InputError

    jobs = parse_workers(getattr(args, "jobs", None), "--jobs")
    sweeps = (getattr(args, "dask", False) or getattr(args, "scheduler", None) is not None
              or parse_workers(getattr(args, "workers", None)) not in (None, 1))
    if jobs is None:
        return 1 if sweeps else max(1, min(2, os.cpu_count() or 1))
    if jobs > 1 and sweeps:
        raise InputError(f"--jobs {jobs}: the tables run in worker processes of their own; with --workers, --dask or "
                         "--scheduler (the tables' sweeps on that executor) use --jobs 1")
    return jobs


def _one_table(args: argparse.Namespace, table: str) -> argparse.Namespace:
    """The arguments of ``crident reproduce TABLE`` inside ``reproduce all``."""
    import copy
    import shlex

    one = copy.copy(args)
    one.table, one.written = table, []
    one.command_line = "crident " + shlex.join(  # the manifest records the single command this run is
        ["reproduce", table, "--out", str(args.out), *(["--quick"] if args.quick else []),
         *(["--seed", str(args.seed)] if args.seed else [])])
    return one


def _cpu() -> float:
    """CPU seconds of this process and its waited-for children so far (user + system)."""
    import resource

    me, kids = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return me.ru_utime + me.ru_stime + kids.ru_utime + kids.ru_stime


def _run_one(one: argparse.Namespace, label: str) -> dict[str, Any]:
    """Run one table of ``reproduce all`` through :func:`run_table`: its entry (``name``, ``files``, ``seconds``
    (wall), ``cpu_seconds``, ``exit``, ``error``).  A table that fails is an entry with its error (the traceback on
    standard error); Ctrl-C propagates."""
    import sys
    import time

    print(f"{label} crident reproduce {one.table}", file=sys.stderr, flush=True)
    t0, c0 = time.perf_counter(), _cpu()
    error = None
    try:
        code = run_table(one, echo=False)
    except Exception as exc:  # shown on the index with its traceback on stderr; the other tables still run
        if interrupt.interrupted():
            raise
        import traceback

        traceback.print_exc(file=sys.stderr)
        code, error = 1, f"{type(exc).__name__}: {' '.join(str(exc).split())}"
        print(f"  {one.table} failed: {error}", file=sys.stderr)
    secs, cpu = time.perf_counter() - t0, _cpu() - c0
    print(f"  {one.table}: exit {code}, {secs:.1f} s wall, {cpu:.1f} s CPU", file=sys.stderr, flush=True)
    return {"name": one.table, "files": list(one.written), "seconds": secs, "cpu_seconds": cpu, "exit": code,
            "error": error}


def _pooled_table(task: tuple[argparse.Namespace, str]) -> dict[str, Any]:
    """A worker's table of ``reproduce all --jobs N``: the table run by :func:`run_table` into the folder
    ``one.out`` of its own (moved into the run's ``--out`` by the parent, :func:`_move_in`)."""
    one, label = task
    return _run_one(one, label)


def _move_in(out: Path, one: argparse.Namespace, private: Path) -> None:
    """Move the files a worker wrote into ``private`` (all but its manifest) into ``out`` as the run of ``one``'s
    command (:func:`crident.io.run_output`: the manifest records it as ``crident reproduce TABLE --out DIR`` would)."""
    import os

    from crident.io import MANIFEST

    with run_output(out, one.command_line) as rd:
        for name in one.written:
            if name == MANIFEST:
                continue
            dest = rd.path / name
            dest.parent.mkdir(parents=True, exist_ok=True)
            os.replace(private / name, dest)
    report_replaced(rd)


def run_all(args: argparse.Namespace) -> int:
    """``crident reproduce all --out DIR [--quick] [--only T1,T2] [--jobs N]``: every table into ``DIR`` through
    :func:`run_table` (exactly as ``crident reproduce TABLE --out DIR`` runs it), then ``DIR/index.html`` and one
    ``DIR/<table>.html`` per table (:mod:`crident.report`).  With ``--jobs N`` above 1 (the default is 2) the tables
    run on a local pool of ``N`` worker processes (:class:`crident.executor.LocalPool`, one BLAS thread each, as
    :func:`run_table` holds it alone), longest first (:data:`COST`), each into a folder of its own that is moved
    into ``DIR`` as it completes; the files are those of the single reproductions, byte for byte.  The tables' own
    progress bars are off in a pool (two would overwrite each other); each table's start and end are printed.  A
    table that fails is shown on the index with its error and the others still run; returns 1 when any table
    failed or returned 1, else 0."""
    import shutil
    import tempfile
    import time

    from crident.errors import InputError
    from crident.io import check_out_dir

    for opt in ALL_REFUSED:
        if getattr(args, opt, None) is not None:
            raise InputError(f"--{opt}: reproduce all runs every table with its own settings; run "
                             f"`crident reproduce TABLE --{opt} ...` alone")
    tables = all_tables(getattr(args, "only", None))
    out = check_out_dir(args.out)
    check_count(args.seed, "--seed", 0)
    jobs = all_jobs(args)
    executor_from_args(args, default="serial")  # the tables' sweep options, checked before any work
    t_all = time.perf_counter()
    labels = {t: f"[{k}/{len(tables)}]" for k, t in enumerate(tables, 1)}
    if jobs == 1 or len(tables) == 1:
        entries = [_run_one(_one_table(args, t), labels[t]) for t in tables]
    else:
        import os

        from crident.executor import LocalPool

        full = Path(os.path.abspath(out))
        parent = full.parent
        while not parent.is_dir():
            parent = parent.parent
        scratch = Path(tempfile.mkdtemp(dir=parent, prefix=f".{full.name or 'out'}.crident-all-"))
        try:
            mine = {}
            for t in tables:
                one = _one_table(args, t)
                one.no_progress = True
                one.out = scratch / t
                mine[t] = one
            order = sorted(tables, key=lambda t: -COST["quick" if args.quick else "full"].get(t, 0))
            done: dict[str, dict[str, Any]] = {}

            def moved(i: int, entry: dict[str, Any]) -> None:
                t = order[i]
                done[t] = entry
                if entry["files"]:
                    real = _one_table(args, t)
                    real.written = entry["files"]
                    _move_in(args.out, real, scratch / t)

            try:
                LocalPool(min(jobs, len(tables))).map(_pooled_table, [(mine[t], labels[t]) for t in order],
                                                      desc="tables", on_result=moved)
            except interrupt.Interrupted as exc:  # the tables completed before it are in DIR, each a whole run
                kept = [t for t in tables if t in done and done[t]["files"]]
                raise interrupt.Interrupted(
                    f"{exc.what} ({len(kept)} completed table(s) written to {args.out}"
                    f"{': ' + ', '.join(kept) if kept else ''}; no index.html)", partial=kept or None) from None
            entries = [done[t] for t in tables]
        finally:
            shutil.rmtree(scratch, ignore_errors=True)
    write_index(args.out, entries, command_line(args))
    cpu = sum(e["cpu_seconds"] for e in entries)
    print(f"wrote {args.out / 'index.html'} ({len(tables)} tables, {time.perf_counter() - t_all:.1f} s wall, "
          f"{cpu:.1f} s CPU in the tables, {jobs} at once)")
    return 1 if any(e["exit"] != 0 for e in entries) else 0


def write_index(out: Path, entries: list[dict[str, Any]], command: str = "crident reproduce all") -> list[str]:
    """Write ``out/index.html`` and each table's own page ``out/<table>.html`` from the files the tables wrote
    (``entries``: ``name``, ``files``, ``seconds``, ``exit``, ``error``), as one run of ``out`` (its manifest
    lists the pages).  Returns the pages' names."""
    from crident.report import index_page, reproduction_page

    with run_output(out, command) as rd:
        for e in entries:
            if e["files"]:
                e["page"] = reproduction_page(out, e["name"], e["files"], write_to=rd.path).name
        index_page(out, entries, write_to=rd.path)
    return [f["name"] for f in rd.files]


def _limits(text: str) -> tuple[float, float, float, float]:
    """``--limits U,DU,Y,DY``: four finite numbers > 0."""
    import math

    from crident.errors import InputError

    parts = [p.strip() for p in str(text).split(",")]
    try:
        vals = tuple(float(p) for p in parts)
    except ValueError:
        raise InputError(f"--limits must be four numbers |u|,|du|,|y|,|dy| separated by commas, got {text!r}") from None
    if len(vals) != 4 or not all(math.isfinite(v) and v > 0 for v in vals):
        raise InputError(f"--limits must be four finite numbers > 0 (|u|,|du|,|y|,|dy|), got {text!r}")
    return vals  # type: ignore[return-value]


def _read_report(rd: RunDir, table: str) -> str:
    """The Markdown report of ``table`` from the committed output folder."""
    return (rd.out / f"{table}.md").read_text(encoding="utf-8")
