"""``crident design SPEC.toml --out DIR``: optimisation-based plant-friendly input design.

The spec (format: :mod:`crident.formulations.spec`) holds a ``[plant]`` (optional), a ``[signal]``
table as for ``crident signal`` plus ``free``, an ``[objective]``, any number of ``[[limits]]`` and a
``[solver]`` table.  ``--solver``, ``--starts`` and ``--seed`` override the spec's ``[solver]``.  The
solver name (from the spec or ``--solver``) is checked against the solver registry,
:func:`crident.solvers.available`, so a backend registered with :func:`crident.solvers.register` is
reachable by name.

Outputs
-------
``DIR/signals.csv``
    Header ``k,t_min,u1..um,y1..yp`` (``y`` only with a plant; every published signal, in the order u, y,
    r, then the others), exactly one period, ``t_min = k T``, written by :mod:`crident.io`.
``DIR/design.json``
    ``spec`` (the file as read), ``formulation`` (its ``describe()``), ``solve`` (the solve arguments
    used), every key of :meth:`crident.solvers.Result.to_dict` (``status``, ``feasible``, ``tol``,
    ``max_residual``, ``residuals``, ``metrics`` per channel ``{CF, PIPS, max_dx, max, min, f}``,
    ``solver``, ``objective``, ``solve_seconds``, ``seconds``, ``starts``, ``values`` ...) and
    ``signals_file`` (``signals.csv``, relative to the directory of ``design.json``).
``DIR/export.csv``, ``DIR/export.mat``
    Only with an ``[export]`` table (``stem`` names them) and a verified design (:attr:`Result.ok`): the designed
    signal (``u``; ``r``, the setpoints, with ``[loop]``) in engineering units with the fade periods
    (:mod:`crident.export`).
``DIR/report.html``, ``DIR/signals.png``, ``DIR/state_space.png``
    The page an operations engineer signs off before a test (:func:`crident.report.design_report`): the solver's
    status and verdict, the files to load into the control system (the ``[export]`` files, linked), every limit
    with its residual, the crest factors and PIPS, one cycle and the spectrum of each signal, the state-space plot.
``DIR/manifest.json``
    The run's files (name, bytes, sha256), the command, the time and ``complete`` (:func:`crident.io.run_output`:
    the files are written together; an earlier run's files this run does not write are removed).

Progress: on a terminal (stderr a TTY) a bar counts the starts, with the backend's iterations so far and the
time left; ``--no-progress`` turns it off and ``--progress`` forces it (e.g. into a log file).

Exit codes: 0 for a feasible design with status ``optimal`` or ``acceptable``; 1 when the solve finished
but the design is infeasible or the solver did not converge (both files are still written; one line on stderr
gives the status and the largest residual); 2 for a bad spec, command line or ``--out``, and for limits that no
phase choice can meet (:mod:`crident.formulations.precheck`; all checked before the solve, nothing is written;
one line naming the key or the limit and its bound); 130 when interrupted
(Ctrl-C): the starts completed before the interrupt are written, ``design.json`` saying ``"partial": true``
and ``"interrupted"`` (what was stopped) and the manifest ``complete: false``; with no completed start
nothing is written.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

from crident.commands import add_spec_command, check_count, command_line, report_replaced

if TYPE_CHECKING:  # the handler imports these (the parser is built without them: crident.cli)
    from crident.io import RunDir

OK_STATUSES = ("optimal", "acceptable")


def register(subparsers: Any) -> None:
    """Add the ``design`` subcommand to ``subparsers`` (an ``argparse`` subparsers action)."""
    p = add_spec_command(
        subparsers, "design",
        help="optimise a multisine (phases, snow amplitudes) for minimum crest factor or peak under "
        "move-size and amplitude limits on u and y, from a TOML spec",
        description="Read SPEC.toml ([plant], [signal], [objective], [[limits]], [solver]; see "
        "crident.formulations.spec; optional [loop] for a closed-loop design, [export] for the control "
        "system's files), solve the design and write DIR/design.json and DIR/signals.csv "
        "(one period, header k,t_min,u1..um,y1..yp) and, with [export], DIR/export.csv and DIR/export.mat "
        "(engineering units, offsets, scales, fade cycles; crident.export).  Exit code 0: feasible optimal "
        "design; 1: solved but infeasible or not converged (files written); 2: bad input.",
        spec_help="TOML design spec", handler=handler)
    p.add_argument("--solver", default=None,
                   help="solver backend: auto or a registered name (crident.solvers.available()); "
                   "overrides [solver] name")
    p.add_argument("--starts", type=int, default=None,
                   help="number of random starts (overrides [solver] starts)")
    p.add_argument("--seed", type=int, default=None,
                   help="seed of the start points (overrides [solver] seed)")
    p.add_argument("--progress", action="store_true", default=None,
                   help="show the progress bar over the starts (with the solver's iterations and the time left) "
                   "even when stderr is not a terminal; the default shows it on a terminal only")
    p.add_argument("--no-progress", action="store_false", dest="progress", help="no progress bar")


def check_solver_name(name: str, key: str = "solver.name") -> str:
    """``name`` when it is ``"auto"`` or a backend of the solver registry (:func:`crident.solvers.available`,
    which includes backends a user registered); an :class:`InputError` at ``key`` otherwise."""
    from crident.errors import InputError
    from crident.solvers import available

    allowed = ("auto", *available())
    if name not in allowed:
        raise InputError(f"{key}: unknown value {name!r}; allowed: {', '.join(allowed)}")
    return name


def _write_design(rd: RunDir, spec: dict[str, Any], formulation: Any, kw: dict[str, Any],
                  result: Any) -> tuple[Path, Path]:
    """Write ``signals.csv`` and ``design.json`` of ``result`` into the run folder ``rd``; a partial result
    (the completed starts of an interrupted solve) has ``"partial": true`` and ``"interrupted"`` in the JSON."""
    from crident.io import write_json, write_signals_csv

    T = float(formulation.signal.layout.T)
    csv = write_signals_csv(rd / "signals.csv", T, result.signals)
    doc = {
        "spec": spec,
        "formulation": formulation.describe(),
        "solve": {k: v for k, v in kw.items() if k != "x0"} | {"x0": "x0" in kw},
        **result.to_dict(),
        "signals_file": csv.name,
    }
    js = write_json(rd / "design.json", doc)
    return csv, js


def _write_export(rd: RunDir, spec: dict[str, Any], result: Any) -> list[Path]:
    """Write the spec's ``[export]`` files (:mod:`crident.export`) into ``rd``; none when the spec has no
    ``[export]`` table or the design is not ok (a failed design is never exported)."""
    from crident.export import plant_export, write_export
    from crident.formulations.spec import export_from_spec

    opts = export_from_spec(spec)
    if opts is None or not result.ok:
        return []
    stem = opts.pop("stem")
    return list(write_export(plant_export(result, **opts), rd.path, stem))


def _write_report(rd: RunDir, spec: dict[str, Any], formulation: Any, result: Any, spec_file: Any,
                  files: list[str], exported: list[Path]) -> Path:
    """Write ``report.html`` with ``signals.png`` and ``state_space.png`` (:func:`crident.report.design_report`)
    into ``rd``, linking ``files`` and the ``[export]`` files."""
    from crident.report import design_report

    if exported:
        why = ""
    elif "export" in spec:
        why = "the design is not a verified optimal design, so nothing is exported"
    else:
        why = "the spec has no [export] table"
    return design_report(rd.path, result, float(formulation.signal.layout.T), title=formulation.name,
                         spec_file=str(spec_file), files=files, exported=[p.name for p in exported],
                         not_exported=why)


def show_progress(flag: bool | None, stream: Any = None) -> bool:
    """Whether to show the progress bar: ``--progress`` (True) or ``--no-progress`` (False) as given, else
    (``None``) when ``stream`` (default stderr, where the bar is drawn) is a terminal."""
    if flag is not None:
        return bool(flag)
    stream = sys.stderr if stream is None else stream
    isatty = getattr(stream, "isatty", None)
    return bool(isatty()) if callable(isatty) else False


def infeasible_line(result: Any) -> str:
    """The one line ``crident design`` prints for a design that is not ok: the status, the largest residual
    and where it is, the tolerance."""
    worst = max(result.residuals.items(), key=lambda kv: (kv[1] != kv[1], kv[1]), default=("none", 0.0))
    what = "infeasible" if not result.feasible else "not converged"
    return (f"{what}: status {result.status}, largest residual {worst[1]:.3g} in {worst[0]} (tol {result.tol:g}), "
            f"best of {len(result.starts)} start(s), {result.seconds:.1f} s")


def handler(args: argparse.Namespace) -> int:
    """Run ``crident design``; returns the exit code."""
    import warnings

    from crident import interrupt
    from crident.formulations.spec import formulation_from_spec, load_spec
    from crident.io import run_output
    from crident.solvers import SolveWarning, solve

    rd = run_output(args.out, command_line(args))  # the output place is checked before the spec and the solve
    spec = load_spec(args.spec)
    import crident.control  # noqa: F401  (registers the [loop.controller] kind "mpc")

    formulation, kw = formulation_from_spec(spec)
    if args.solver is not None:
        kw["solver"] = check_solver_name(args.solver, "--solver")
    else:
        check_solver_name(kw["solver"])
    if args.starts is not None:
        kw["starts"] = check_count(args.starts, "--starts", 1)
    if args.seed is not None:
        kw["seed"] = check_count(args.seed, "--seed", 0)
    with rd:
        try:
            with warnings.catch_warnings():  # a design that is not ok is said in one line below, not as a warning
                warnings.simplefilter("ignore", SolveWarning)
                result = solve(formulation, progress=show_progress(getattr(args, "progress", None)), **kw)
        except interrupt.Interrupted as exc:
            if exc.partial is None:  # no start completed: nothing is written (the run folder is discarded)
                raise
            with interrupt.deferred():  # a second Ctrl-C still exits at once
                _write_design(rd, spec, formulation, kw, exc.partial)
                rd.commit(partial=True)
            raise interrupt.Interrupted(
                f"{exc.what} ({len(exc.partial.starts)} completed start(s) written to {rd.out / 'design.json'}, "
                "marked partial)") from None
        with interrupt.deferred("writing the design"):  # every file and the manifest, or none
            csv, js = _write_design(rd, spec, formulation, kw, result)
            exported = _write_export(rd, spec, result)
            _write_report(rd, spec, formulation, result, args.spec, [csv.name, js.name], exported)
            rd.commit()

    ok = result.feasible and result.status in OK_STATUSES
    if not ok:
        print(f"crident design: {infeasible_line(result)}; written to {rd.out / js.name}", file=sys.stderr)
        report_replaced(rd)
        return 1
    print(f"{formulation.name}: solver {result.solver}, status {result.status}, "
          f"feasible (max residual {result.max_residual:.3g}, "
          f"tol {result.tol:g}), objective {result.objective:.6g}, {len(result.starts)} start(s), "
          f"{result.seconds:.2f} s")
    print("  " + ", ".join(f"{ch}: CF={m['CF']:.4f}" for ch, m in result.metrics.items()))
    print(f"  wrote {rd.out / csv.name}, {rd.out / js.name} and {rd.out / 'report.html'}")
    if exported:
        print("  export for the control system: " + ", ".join(str(rd.out / p.name) for p in exported))
    elif "export" in spec:
        print("  export: not written (the design is not a verified optimal design)")
    report_replaced(rd)
    return 0
