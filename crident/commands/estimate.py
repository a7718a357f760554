"""``crident estimate frf DATA.csv [DATA2.csv ...] --period N --method etfe|spa|arx|mod --out DIR``: frequency
responses from data.

``DATA.csv`` is read by :func:`crident.record.read_record`: crident's own ``signals.csv`` (header
``k,t_min,u1..,y1..,r1..``, e.g. the one ``crident design`` writes; the ``u*`` columns are the inputs, the ``y*``
columns the outputs), a :meth:`~crident.record.ExperimentRecord.to_csv` file, or a historian export (a time column,
tag names as headers, an optional units row).  ``--inputs`` / ``--outputs`` take tag names (comma-separated) or
counts (the first value columns after the time column).  Several files are several experiments of one record
(same channels, ``T`` and period; the ETFE pools them cycle by cycle).  Every experiment must be a whole number of
periods of ``--period`` samples (default: the period a ``to_csv`` file carries).  ``--skip-cycles`` (default 1)
whole cycles of transient are dropped from each.  ``--method etfe`` is the ETFE (3.2); ``spa`` spectral
analysis with a Hamming lag window of ``--lags`` samples (3.3); ``arx`` the response of an
``ARX(--na, --nb, --nk)`` model (3.4); ``mod`` the ETFE smoothed over frequency by Model-on-Demand local
polynomial regression with an adaptive bandwidth (:func:`crident.frequency.mod_smooth`, Stenman et al. 2000:
``--mod-order`` 0/1/2, ``--kernel``, ``--k-min``/``--k-max`` neighbouring lines, ``--criterion`` cp/aic/gcv,
default cp where the ETFE has its noise variance (two or more kept cycles), else aic; ``--axis`` linear or log
frequency).  The lines are ``--lines`` or every bin an input excites: by the layout of ``--layout signal.json``
(the file ``crident signal`` writes) when given, else by the data (``--excitation floor``, the default: a bin
whose power stands ``--floor-factor`` (100, 20 dB) above the input's noise floor, the median of the bins below
the lines, so data rounded to a few digits keep their designed lines and no others; ``--excitation power``: the
former rule, power above 1e-10 of the largest, for exact data).  The sampling time is the step of the whole time
column (``t_min``, a timestamp, or another numeric time column; a non-uniform or constant column is refused,
naming it), else ``--T`` (minutes), else 1; ``--T`` with a time column must agree with it.

Outputs, written together (:func:`crident.io.run_output`): ``DIR/frf.json``
(:meth:`crident.frequency.FrequencyResponse.to_dict`: ``frequencies`` in rad/min, ``response`` with ``real``
and ``imag`` of shape (lines, p, m), null where an element is not defined), and the plots
``DIR/frf_magnitude.png``, ``DIR/frf_phase.png``, ``DIR/frf_singular_values.png``.

Refused (exit code 2, :class:`~crident.errors.InputError`, naming the option or the file and column): an
unreadable file, an unknown tag in ``--inputs``/``--outputs``, a count beyond the columns, missing or non-numeric
samples (the row and tag named), a time column that is not uniform or constant, a ``--T`` that disagrees with it,
files that disagree in channels or ``T``, a record shorter than one period or not a whole number of periods, a
requested ``--lines`` bin on which no input has power, and an input without power on a line that the
``--layout`` assigns to it.  A failed ARX solve (a regressor without full rank, e.g. noise-free data and orders
above the plant's) prints the solver's status and exits with code 1.
"""

from __future__ import annotations

import argparse
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np

from crident.commands import command_line, report_replaced
from crident.errors import InputError, SolveFailed

METHODS = ("etfe", "spa", "arx", "mod")
EXIT_SOLVE_FAILED = 1
"""Exit code when the ARX fit's solve fails (its status is printed on stderr; no file is written)."""


def register(subparsers: Any) -> None:
    """Add the ``estimate`` parser (subcommand ``frf``) to the ``crident`` subcommands.

    Parameters
    ----------
    subparsers : argparse._SubParsersAction
        The object returned by ``ArgumentParser.add_subparsers``.
    """
    p = subparsers.add_parser("estimate", help="estimate models from data (frequency responses: thesis Ch. 3)",
                              description="Estimation from input/output data.")
    sub = p.add_subparsers(dest="what", metavar="WHAT")
    f = sub.add_parser("frf", help="frequency response from multi-cycle periodic data",
                       description="Frequency response (ETFE (3.2)) from periodic data u1..um, y1..yp.")
    f.add_argument("data", nargs="+",
                   help="CSV file(s): a signals.csv (k,t_min,u1..,y1..), a record file or a historian export; "
                        "several files are several experiments")
    f.add_argument("--period", type=int, default=None,
                   help="period of the input, samples (default: the period a record file carries)")
    f.add_argument("--method", choices=METHODS, default="etfe",
                   help="etfe (3.2), spa (3.3: Hamming lag window, needs --lags), arx (3.4; --na --nb --nk) or mod "
                        "(the ETFE smoothed by Model-on-Demand over frequency)")
    f.add_argument("--lags", type=int, default=None, help="spa: lag-window width L (samples)")
    f.add_argument("--na", type=int, default=2, help="arx: output lags (default 2)")
    f.add_argument("--nb", type=int, default=10, help="arx: input coefficients (default 10)")
    f.add_argument("--nk", type=int, default=1, help="arx: input delay, samples (default 1)")
    f.add_argument("--mod-order", type=int, default=1, dest="mod_order",
                   help="mod: local polynomial order in frequency, 0, 1 or 2 (default 1)")
    f.add_argument("--kernel", default="tricube", help="mod: tricube (default), epanechnikov, gaussian or uniform")
    f.add_argument("--k-min", type=int, default=None, dest="k_min",
                   help="mod: fewest neighbouring lines (default: order + 2)")
    f.add_argument("--k-max", type=int, default=None, dest="k_max",
                   help="mod: most neighbouring lines (default: all of an element's lines)")
    f.add_argument("--criterion", default=None, choices=("cp", "aic", "gcv"),
                   help="mod: local bandwidth criterion (default cp with the ETFE noise variance, else aic)")
    f.add_argument("--axis", default="linear", choices=("linear", "log"),
                   help="mod: local polynomial in w (default) or log10 w")
    f.add_argument("--skip-cycles", "--skip", type=int, default=1, dest="skip_cycles",
                   help="whole cycles of transient dropped at the start of every experiment (default 1)")
    f.add_argument("--T", type=float, default=None, dest="T",
                   help="sampling time, minutes (default: the step of the time column, else 1; with a time "
                        "column it must agree)")
    f.add_argument("--excitation", choices=("floor", "power"), default="floor",
                   help="without --layout, which bins an input excites: floor (default: power 20 dB above the "
                        "noise floor) or power (above 1e-10 of the largest, exact data only)")
    f.add_argument("--floor-factor", type=float, default=None, dest="floor_factor",
                   help="--excitation floor: how far above the noise floor (power ratio, default 100)")
    f.add_argument("--layout", default=None,
                   help="signal.json of `crident signal` (its layout says which input excites which line)")
    f.add_argument("--lines", default=None, help="comma-separated DFT bins to estimate (default: every excited bin)")
    f.add_argument("--inputs", default=None,
                   help="the input tags (comma-separated names) or their count (the first value columns); "
                        "default the u* columns of a signals.csv")
    f.add_argument("--outputs", default=None,
                   help="the output tags (comma-separated names) or their count (the value columns after the "
                        "inputs); default the y* columns of a signals.csv, or every other column")
    f.add_argument("--out", required=True, help="output folder")
    f.set_defaults(func=run)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])


def _tags(option: str, text: str | None) -> Any:
    """``--inputs``/``--outputs``: ``None``, a count (an integer) or a list of tag names."""
    if text is None:
        return None
    text = text.strip()
    if re.fullmatch(r"\d+", text):
        return int(text)
    names = [t.strip() for t in text.split(",")]
    if not text or any(not t for t in names):
        raise InputError(f"{option} must be a count or comma-separated tag names, got {text!r}")
    return names


def _reading_error(exc: InputError) -> InputError:
    """A refusal of :func:`crident.record.read_record` under the option the user gave (the file's own errors
    name the file, the row and the column already)."""
    msg = str(exc)
    for key, opt in (("inputs", "--inputs"), ("outputs", "--outputs"), ("T = ", "--T"), ("period = ", "--period"),
                     ("time_column", "DATA")):
        if msg.startswith(key):
            return InputError(f"{opt}: {msg}")
    return InputError(f"DATA: {msg}")


def read_data(paths: Any, *, inputs: Any = None, outputs: Any = None, T: float | None = None,
              period: int | None = None) -> Any:
    """The record of one or several data files (:func:`crident.record.read_records`); refusals name the
    option (``--inputs``, ``--outputs``, ``--T``, ``--period``) or ``DATA`` and the file.

    Returns
    -------
    crident.record.ExperimentRecord
        One experiment per file.
    """
    from crident.record import read_records

    try:
        return read_records([paths] if isinstance(paths, (str, Path)) else list(paths), inputs=inputs,
                            outputs=outputs, T=T, period=period)
    except InputError as exc:
        raise _reading_error(exc) from exc


def read_layout(path: str | None) -> Any:
    """The :class:`~crident.signals.layout.Layout` of a ``signal.json`` (or of a bare layout dict), or ``None``."""
    if path is None:
        return None
    import json

    from crident.signals.layout import Layout

    try:
        doc = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise InputError(f"--layout: cannot read {path} as JSON: {exc}") from exc
    d = doc.get("layout", doc) if isinstance(doc, dict) else None
    if not isinstance(d, dict) or "lines" not in d:
        raise InputError(f"--layout: {path} holds no layout (a signal.json of `crident signal` with a 'layout')")
    try:
        return Layout.from_dict(d)
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"--layout: the layout in {path} is not valid: {exc}") from exc


def _lines(text: str | None) -> list[int] | None:
    if text is None:
        return None
    try:
        return [int(x) for x in re.split(r"[,\s]+", text.strip()) if x]
    except ValueError as exc:
        raise InputError(f"--lines must be comma-separated integer DFT bins, got {text!r}") from exc


def run(args: argparse.Namespace) -> int:
    """Handler of ``crident estimate frf``; returns the exit code (0 on success).

    ``--out`` is checked first, then the data; the files are written together.
    """
    from crident.frequency import arx_response, etfe, mod_smooth, spa
    from crident.frequency.data import cycle_spectra
    from crident.frequency.etfe import checked_excitation, select_lines
    from crident.io import run_output, write_json

    rd = run_output(args.out, command_line(args))
    if args.T is not None and not (np.isfinite(args.T) and args.T > 0):
        raise InputError(f"--T must be a finite sampling time > 0 (minutes), got {args.T!r}")
    rec = read_data(args.data, inputs=_tags("--inputs", args.inputs), outputs=_tags("--outputs", args.outputs),
                    T=args.T)
    period = args.period if args.period is not None else rec.period
    if period is None:
        raise InputError("--period: give the period of the input (samples); the data files do not carry one")
    layout = read_layout(args.layout)
    if args.method == "spa" and args.lags is None:
        raise InputError("--lags: --method spa needs the lag-window width L (samples)")
    floor = {} if args.floor_factor is None else {"floor_factor": args.floor_factor}
    try:
        if args.period is not None and rec.period is not None and rec.period != args.period:
            raise InputError(f"period = {args.period} disagrees with the period {rec.period} the data carry")
        rec = rec.with_period(period)
        if args.method in ("etfe", "mod"):
            frf = etfe(rec, skip=args.skip_cycles, layout=layout, lines=_lines(args.lines),
                       excitation=args.excitation, **floor)
            if args.method == "mod":
                try:
                    frf = mod_smooth(frf, order=args.mod_order, kernel=args.kernel, k_min=args.k_min,
                                     k_max=args.k_max, criterion=args.criterion, axis=args.axis)
                except InputError as exc:
                    raise InputError(f"--method mod: {exc}") from exc
        else:  # the same checks of the periodic record, and the excited lines, as the ETFE
            U, _, groups = cycle_spectra(list(rec.experiments), period, args.skip_cycles, groups=True)
            if layout is not None and layout.Ns != period:
                raise InputError(f"layout has Ns = {layout.Ns}, the period is {period}")
            idx = select_lines(checked_excitation(U, layout, rule=args.excitation, groups=groups, Ns=period, **floor),
                               period, _lines(args.lines))
            if args.method == "spa":
                frf = spa(rec, lags=args.lags, lines=idx, skip=args.skip_cycles)
            else:
                frf = arx_response(rec, na=args.na, nb=args.nb, nk=args.nk, lines=idx, skip=args.skip_cycles)
    except SolveFailed as exc:  # reported with its status; nothing is written
        print(f"crident estimate frf: error: the {args.method} fit failed: {' '.join(str(exc).split())}",
              file=sys.stderr)
        return EXIT_SOLVE_FAILED
    except InputError as exc:
        msg = str(exc)
        if msg.startswith("layout ") or msg.startswith("input u"):
            raise InputError(f"--layout: {msg}") from exc
        for name, opt in (("period", "--period"), ("skip", "--skip-cycles"), ("lines", "--lines"),
                          ("lags", "--lags"), ("ARX order", "--na/--nb/--nk"), ("na", "--na"), ("nb", "--nb"),
                          ("nk", "--nk"), ("floor_factor", "--floor-factor")):
            if msg.startswith(name + ":"):
                raise InputError(f"{opt}:{msg[len(name) + 1:]}") from exc
            if msg.startswith(name + " "):
                raise InputError(f"{opt}: {msg}") from exc
        if msg.startswith("--method mod:"):
            raise
        raise InputError(f"DATA: {msg}") from exc
    with rd:
        doc = {**frf.to_dict(), "data": [str(d) for d in args.data], "skip_cycles": int(args.skip_cycles),
               "options": {"lags": args.lags} if args.method == "spa" else
               {"na": args.na, "nb": args.nb, "nk": args.nk} if args.method == "arx" else
               {"order": args.mod_order, "kernel": args.kernel, "k_min": args.k_min, "k_max": args.k_max,
                "criterion": args.criterion, "axis": args.axis} if args.method == "mod" else {},
               "inputs": int(rec.m), "outputs": int(rec.p), "input_names": list(rec.inputs),
               "output_names": list(rec.outputs), "samples": [int(n) for n in rec.samples],
               "excitation": "layout" if layout is not None else args.excitation}
        write_json(rd / "frf.json", doc)
        frf.plot_magnitude(rd / "frf_magnitude.png")
        frf.plot_phase(rd / "frf_phase.png")
        frf.plot_singular_values(rd / "frf_singular_values.png")
    L, p, m = frf.shape
    print(f"wrote {rd.out / 'frf.json'} ({frf.method}: {L} lines, {p}x{m}, {int(frf.defined.sum())} defined elements)")
    report_replaced(rd)
    return 0
