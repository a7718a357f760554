"""``crident guideline``: signal design guidelines with their inequality report.

Example::

    crident guideline --kind zippered --tau-low 48 --tau-high 74 --alpha 2 --beta 3 --channels 2 --T 4 --json

prints the design (``w_low``, ``w_high``, ``ns``, ``T``, ``Ns`` and ``D``, ``T_sw``, ``nr`` where they
apply) and ``inequalities``, a list of ``{name, lhs, rhs, holds}``.  Without ``--json`` a readable table
is printed.  An infeasible request (:class:`~crident.signals.guidelines.InfeasibleDesignError`) or a bad
argument is raised as a :class:`crident.errors.InputError`, which :func:`crident.cli.main` prints to
stderr with exit code 2.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

from crident.errors import InputError
from crident.signals.guidelines import KINDS, Design, design


def register(subparsers: Any) -> None:
    """Add the ``guideline`` parser to the ``crident`` subcommands and set its handler.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The object returned by ``ArgumentParser.add_subparsers``.
    """
    p = subparsers.add_parser(
        "guideline",
        help="design a zippered/shifted multisine or PRBS from dominant time constants (thesis Ch. 2)",
        description="Multisine (2.38)-(2.45), shifted multisine (2.93)-(2.101) and PRBS (2.83)-(2.88) "
        "design guidelines: the shortest feasible design and every inequality with both sides.  "
        "Times in minutes, frequencies in rad/min.",
    )
    p.add_argument("--kind", choices=KINDS, required=True, help="signal family")
    p.add_argument("--tau-low", type=float, required=True, dest="tau_low",
                   help="fastest dominant time constant tau_L (min)")
    p.add_argument("--tau-high", type=float, required=True, dest="tau_high",
                   help="slowest dominant time constant tau_H (min)")
    p.add_argument("--alpha", type=float, required=True,
                   help="closed-loop speed-up factor (w_high = alpha/tau_L)")
    p.add_argument("--beta", type=float, required=True,
                   help="settling-time factor (w_low = 1/(beta tau_H))")
    p.add_argument("--channels", type=int, required=True, help="number of input channels m")
    p.add_argument("--delta", type=int, default=0, help="low-frequency notch lines per channel (default 0)")
    p.add_argument("--T", type=float, default=None, dest="T", help="fixed sampling time (min)")
    p.add_argument("--Ns", type=int, default=None, dest="Ns", help="fixed period length (samples)")
    p.add_argument("--json", action="store_true", help="print the design as JSON")
    p.set_defaults(func=run)


def format_design(d: Design) -> str:
    """Readable multi-line report of a design and its inequalities.

    Parameters
    ----------
    d : Design

    Returns
    -------
    str
    """
    rows = [
        ("kind", d.kind),
        ("w_low (rad/min)", f"{d.w_low:.6g}"),
        ("w_high (rad/min)", f"{d.w_high:.6g}"),
    ]
    if d.ns is not None:
        rows.append(("ns (lines per channel)", str(d.ns)))
    rows += [("T (min)", f"{d.T:.6g}"), ("Ns (samples)", str(d.Ns)),
             ("cycle (min)", f"{d.cycle_minutes:.6g}")]
    if d.D is not None:
        rows.append(("D (samples)", str(d.D)))
    if d.T_sw is not None:
        rows += [("T_sw (min)", f"{d.T_sw:.6g}"), ("nr", str(d.nr)),
                 ("2^nr - 1 (switch periods)", str(2**d.nr - 1)),
                 ("T_sw/T (samples)", str(d.switch_samples))]
    width = max(len(k) for k, _ in rows)
    lines = [f"{k:<{width}}  {v}" for k, v in rows]
    lines.append("")
    name_w = max(len(q.name) for q in d.inequalities)
    lines.append(f"{'inequality':<{name_w}}  {'lhs':>12}  {'rhs':>12}  holds")
    for q in d.inequalities:
        lines.append(f"{q.name:<{name_w}}  {q.lhs:>12.6g}  {q.rhs:>12.6g}  {'yes' if q.holds else 'NO'}")
    return "\n".join(lines)


OPTION_OF = {"tau_L": "--tau-low", "tau_H": "--tau-high", "alpha": "--alpha", "beta": "--beta", "m": "--channels",
             "delta": "--delta", "T": "--T", "Ns": "--Ns"}
"""The command-line option of each parameter of :func:`crident.signals.guidelines.design`."""


def _name_option(msg: str) -> str:
    """``msg`` prefixed with the option of the parameter it starts with (``--tau-low: tau_L must ...``)."""
    first = msg.split(" ", 1)[0]
    return f"{OPTION_OF[first]}: {msg}" if first in OPTION_OF else msg


def run(args: argparse.Namespace) -> int:
    """Handler of ``crident guideline``: print the design; returns the exit code 0.

    Raises
    ------
    InputError
        Bad input or an infeasible request (the guidelines' ``ValueError``, converted; reported by
        :func:`crident.cli.main`, exit code 2).
    """
    try:
        d = design(args.kind, args.tau_low, args.tau_high, args.alpha, args.beta, args.channels, args.delta,
                   T=args.T, Ns=args.Ns)
    except ValueError as exc:  # every argument is the user's: a refused one (InputError too) is an input error
        raise InputError(_name_option(str(exc))) from exc
    if args.json:
        print(json.dumps(d.to_dict(), indent=2, allow_nan=False))
    else:
        print(format_design(d))
    return 0
