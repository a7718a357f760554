"""``crident design SPEC.toml --out DIR``: optimisation-based plant-friendly input design.

The spec (format: :mod:`crident.formulations.spec`) holds a ``[plant]`` (optional), a ``[signal]``
table as for ``crident signal`` plus ``free``, an ``[objective]``, any number of ``[[limits]]`` and a
``[solver]`` table.  ``--solver``, ``--starts`` and ``--seed`` override the spec's ``[solver]``.

Outputs
-------
``DIR/signals.csv``
    Header ``k,t_min,u1..um,y1..yp`` (``y`` only with a plant), exactly one period, ``t_min = k T``.
``DIR/design.json``
    ``spec`` (the file as read), ``formulation`` (its ``describe()``), ``solve`` (the solve arguments
    used), every key of :meth:`crident.solvers.Result.to_dict` (``status``, ``feasible``, ``tol``,
    ``max_residual``, ``residuals``, ``metrics`` per channel ``{CF, PIPS, max_dx, max, min, f}``,
    ``solver``, ``objective``, ``solve_seconds``, ``seconds``, ``starts``, ``values`` ...) and
    ``signals_file`` (``signals.csv``, relative to the directory of ``design.json``).

Exit codes: 0 for a feasible design with status ``optimal`` or ``acceptable``; 1 when the solve finished
but the design is infeasible or the solver did not converge (both files are still written); 2 for a bad
spec or command line (nothing is written).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np

from crident.commands.signal import _finite
from crident.formulations.spec import SOLVER_NAMES, formulation_from_spec, load_spec

OK_STATUSES = ("optimal", "acceptable")


def register(subparsers: Any) -> None:
    """Add the ``design`` subcommand to ``subparsers`` (an ``argparse`` subparsers action)."""
    p = subparsers.add_parser(
        "design",
        help="optimise a multisine (phases, snow amplitudes) for minimum crest factor or peak under "
        "move-size and amplitude limits on u and y, from a TOML spec",
        description="Read SPEC.toml ([plant], [signal], [objective], [[limits]], [solver]; see "
        "crident.formulations.spec), solve the design and write DIR/design.json and DIR/signals.csv "
        "(one period, header k,t_min,u1..um,y1..yp).  Exit code 0: feasible optimal design; 1: solved "
        "but infeasible or not converged (files written); 2: bad input.",
    )
    p.add_argument("spec", type=Path, help="TOML design spec")
    p.add_argument("--out", type=Path, required=True, help="output directory (created if missing)")
    p.add_argument("--solver", choices=SOLVER_NAMES, default=None,
                   help="solver backend (overrides [solver] name)")
    p.add_argument("--starts", type=int, default=None,
                   help="number of random starts (overrides [solver] starts)")
    p.add_argument("--seed", type=int, default=None,
                   help="seed of the start points (overrides [solver] seed)")
    p.add_argument("--progress", action="store_true", help="show a progress bar over the starts")
    p.set_defaults(func=handler)


def write_signals(path: Path, signals: dict[str, np.ndarray], T: float) -> list[str]:
    """Write one period of ``u`` (and ``y``) as CSV with header ``k,t_min,u1..um,y1..yp``."""
    cols = [np.asarray(signals[s], dtype=float) for s in ("u", "y") if s in signals]
    names = [f"{s}{j + 1}" for s in ("u", "y") if s in signals for j in range(signals[s].shape[1])]
    N = cols[0].shape[0]
    table = np.column_stack([np.arange(N), np.arange(N) * T, *cols])
    header = ["k", "t_min", *names]
    np.savetxt(path, table, delimiter=",", header=",".join(header), comments="",
               fmt=["%d", "%.17g"] + ["%.17g"] * len(names))
    return header


def handler(args: argparse.Namespace) -> int:
    """Run ``crident design``; returns the exit code."""
    from crident.solvers import solve

    spec = load_spec(args.spec)
    formulation, kw = formulation_from_spec(spec)
    if args.solver is not None:
        kw["solver"] = args.solver
    if args.starts is not None:
        if args.starts < 1:
            raise ValueError(f"--starts must be >= 1, got {args.starts}")
        kw["starts"] = args.starts
    if args.seed is not None:
        kw["seed"] = args.seed
    result = solve(formulation, progress=bool(args.progress), **kw)

    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    T = float(formulation.signal.layout.T)
    csv = out / "signals.csv"
    write_signals(csv, result.signals, T)
    doc = {
        "spec": spec,
        "formulation": formulation.describe(),
        "solve": {k: v for k, v in kw.items() if k != "x0"} | {"x0": "x0" in kw},
        **result.to_dict(),
        "signals_file": csv.name,
    }
    js = out / "design.json"
    js.write_text(json.dumps(_finite(doc), indent=2, allow_nan=False, default=str) + "\n")

    ok = result.feasible and result.status in OK_STATUSES
    print(f"{formulation.name}: solver {result.solver}, status {result.status}, "
          f"{'feasible' if result.feasible else 'INFEASIBLE'} (max residual {result.max_residual:.3g}, "
          f"tol {result.tol:g}), objective {result.objective:.6g}, {len(result.starts)} start(s), "
          f"{result.seconds:.2f} s")
    print("  " + ", ".join(f"{ch}: CF={m['CF']:.4f}" for ch, m in result.metrics.items()))
    print(f"  wrote {csv} and {js}")
    return 0 if ok else 1
