"""``crident signal SPEC.toml --out DIR``: synthesise one period of an identification input signal.

The spec file holds a ``[signal]`` table; the example is that of :mod:`crident.signals.spec` (which
validates and builds the table), e.g. the ``[signal]`` table of the Table 2 design example in
:mod:`crident.formulations.spec` without its ``free`` key.

Keys (each layout accepts only the keys that apply to it; any other key is an error):

``layout``, ``channels``, ``Ns``, ``T``, ``ns``, ``delta``, ``na``, ``hf``, ``lf``, ``gamma``,
``direction``, ``secondary`` (``"modified"`` | ``"zippered"``), ``snow`` (``[low, high]``),
``coefficient`` (``"amplitude"`` | ``"power"``), ``suppress`` (list of ints), ``phases``, ``seed``,
``shift`` (``D`` in samples for ``shifted`` and ``prbs``), ``nr`` and ``switch`` (registers and switching
time in samples, for ``prbs``), ``amplitude``, ``lines`` (for ``custom``: ``[[k, a], ...]`` or
``[[signal.lines]]`` tables).  The table is validated and built by :mod:`crident.signals.spec`.

Defaults: ``phases = "schroeder"`` (2.112), ``seed = 0``, ``channels = 1``; the other defaults are those of
the constructors in :mod:`crident.signals.layouts`.  ``T`` is required by every layout (also ``prbs``,
whose period is ``(2**nr - 1) * switch`` samples).

Outputs (written by :mod:`crident.io`, together: :func:`crident.io.run_output`): ``DIR/signals.csv``
(header ``k,t_min,u1..um``, exactly one period, repr-exact numbers), ``DIR/signal.json`` (the spec, the
layout with its lines, the excited lines of each channel with their coefficients, the phases and the
metrics of every channel) and ``DIR/manifest.json``.  A bad spec or ``--out`` is an
:class:`crident.errors.InputError` (exit code 2, nothing written).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np

from crident.commands import add_spec_command, command_line, report_replaced
from crident.errors import InputError
from crident.io import ensure_dir, run_output, write_json, write_signals_csv
from crident.signals.layout import Layout
from crident.signals.metrics import signal_metrics
from crident.signals.spec import (
    ALLOWED_KEYS,
    KEYS_BY_LAYOUT,
    LAYOUT_NAMES,
    build_layout,
    check_signal_table,
)
from crident.signals.spec import REQUIRED_KEYS as REQUIRED
from crident.signals.synthesis import PHASE_NAMES, phases_by_name

__all__ = ["ALLOWED_KEYS", "KEYS_BY_LAYOUT", "LAYOUT_NAMES", "PHASE_NAMES", "REQUIRED", "build_layout", "handler",
           "make_signal", "read_spec", "register", "validate_spec", "write_outputs"]


def keys_text() -> str:
    """The keys of a ``[signal]`` table for ``crident signal --help`` (plain text): each key with its type and
    meaning, then the keys each layout takes and needs."""
    import textwrap

    from crident.signals.spec import SIGNAL_KEYS

    width = max(len(k) for k in SIGNAL_KEYS)
    rows = [textwrap.fill(f"{key.doc} ({key.type})" if key.doc else key.type, 100,
                          initial_indent=f"  {k:<{width}}  ", subsequent_indent=" " * (width + 4))
            for k, key in SIGNAL_KEYS.items()]
    rows.append(textwrap.fill("accepted and ignored (the [signal] table of a `crident design` spec: the signal "
                              "has the table's phases)", 100, initial_indent=f"  {'free':<{width}}  ",
                              subsequent_indent=" " * (width + 4)))
    per = [textwrap.fill(f"keys {', '.join(KEYS_BY_LAYOUT[name])}; needs {', '.join(REQUIRED[name])}", 100,
                         initial_indent=f"  {name}: ", subsequent_indent="    ") for name in KEYS_BY_LAYOUT]
    return ("Read the [signal] table of SPEC.toml, synthesise one period and write DIR/signals.csv (header "
            "k,t_min,u1..um)\nand DIR/signal.json.  Example: the [signal] table of the Table 2 design example "
            "(crident.formulations.spec).\n\nkeys of [signal]:\n" + "\n".join(rows)
            + "\n\nper layout:\n" + "\n".join(per) + "\n\nDefaults: phases = \"schroeder\", seed = 0, "
            "channels = 1; the others those of crident.signals.layouts.")


def register(subparsers: Any) -> None:
    """Add the ``signal`` subcommand to ``subparsers`` (an ``argparse`` subparsers action)."""
    p = add_spec_command(
        subparsers, "signal",
        help="synthesise one period of a multisine (flat, notch, zippered, modified zippered, shifted, custom) "
        "or PRBS input from a TOML spec",
        description=keys_text(),
        spec_help="TOML file with a [signal] table (that of a design spec too)", handler=handler)
    p.formatter_class = argparse.RawDescriptionHelpFormatter


def read_spec(path: Path) -> dict[str, Any]:
    """Read and validate the ``[signal]`` table of a TOML file (see :func:`validate_spec`).

    Raises
    ------
    InputError
        Unreadable or malformed file (the message names the path), missing ``[signal]`` table, or any
        rule of :func:`crident.signals.spec.check_signal_table`.
    """
    from crident.formulations.spec import load_spec

    doc = load_spec(path)
    if "signal" not in doc:
        raise InputError(f"signal: the spec {path} must contain a [signal] table")
    return validate_spec(doc["signal"])


DESIGN_KEYS = ("free",)
"""Keys of a design spec's ``[signal]`` table (:mod:`crident.formulations.spec`) that ``crident signal`` accepts
and ignores: the signal it writes has the table's fixed phases (``phases``, default Schroeder)."""


def validate_spec(spec: dict[str, Any]) -> dict[str, Any]:
    """The checked ``[signal]`` table (:func:`crident.signals.spec.check_signal_table`); a design spec's ``free``
    is checked as ``crident design`` checks it, then dropped (:data:`DESIGN_KEYS`)."""
    from crident.formulations.spec import FREE
    from crident.signals.spec import Key

    extra = {"free": Key("string", choices=FREE, doc="a design spec's decision variables (ignored here)")}
    out = check_signal_table(spec, "signal", extra=extra)
    for k in DESIGN_KEYS:
        out.pop(k, None)
    return out


def _prbs(spec: dict[str, Any]) -> np.ndarray:
    from crident.signals.prbs import prbs_signal  # lazy: maintained in its own module

    ch = spec.get("channels", 1)
    try:
        x = prbs_signal(spec["nr"], spec["switch"], channels=ch, D=spec.get("shift"),
                        amplitude=float(spec.get("amplitude", 1.0)))
    except InputError as exc:
        raise InputError(f"signal: {exc}") from exc
    except ValueError as exc:  # the PRBS constructor refuses a parameter of the spec
        raise InputError(f"signal: {exc}") from exc
    return np.asarray(x, dtype=float)


def _excited_from_layout(layout: Layout, phases: np.ndarray) -> list[dict[str, Any]]:
    C = layout.coefficient_matrix() * np.exp(1j * phases)[:, None]
    w = layout.frequencies
    out = []
    for c in range(layout.channels):
        rows = []
        for l, ln in enumerate(layout.lines):
            if c not in ln.channels:
                continue
            p = ln.channels.index(c)
            rows.append({
                "index": int(ln.index), "omega_rad_min": float(w[l]), "role": ln.role,
                "shared": len(ln.channels) > 1, "amplitude": float(abs(C[l, c])),
                "offset": float(ln.offset[p]), "phase": float(phases[l]),
                "coefficient": [float(C[l, c].real), float(C[l, c].imag)],
                **({"bounds": list(ln.bounds)} if ln.bounds is not None else {}),
            })
        out.append({"channel": f"u{c + 1}", "lines": rows})
    return out


def _excited_from_fft(x: np.ndarray, T: float) -> list[dict[str, Any]]:
    N = x.shape[0]
    X = np.fft.rfft(x, axis=0)
    out = []
    for c in range(x.shape[1]):
        tol = 1e-9 * max(float(np.max(np.abs(X[1:, c]))), 1e-300)
        rows = []
        for i in np.flatnonzero(np.abs(X[:, c]) > tol):
            if i == 0:
                continue
            scale = 1.0 if 2 * i == N else 2.0
            rows.append({"index": int(i), "omega_rad_min": 2 * math.pi * i / (N * T),
                         "amplitude": float(scale * abs(X[i, c]) / N), "phase": float(np.angle(X[i, c])),
                         "coefficient": [float(scale * X[i, c].real / N), float(scale * X[i, c].imag / N)]})
        out.append({"channel": f"u{c + 1}", "mean": float(X[0, c].real / N), "lines": rows})
    return out


def make_signal(spec: dict[str, Any]) -> tuple[np.ndarray, dict[str, Any]]:
    """Synthesise one period of a validated spec.

    Returns
    -------
    x : numpy.ndarray, shape (Ns, m)
        One period, one column per channel.
    info : dict
        JSON-ready description (spec, layout, excited lines per channel, phases, metrics).
    """
    T = float(spec["T"])
    if spec["layout"] == "prbs":
        x = _prbs(spec)
        if x.ndim == 1:
            x = x[:, None]
        info: dict[str, Any] = {"layout": None, "Ns": int(x.shape[0]), "T": T,
                                "excited": _excited_from_fft(x, T), "phases": None}
    else:
        layout = build_layout(spec)
        phases = phases_by_name(layout, spec.get("phases", "schroeder"), spec.get("seed", 0))
        x = layout.synthesize(phases)
        info = {"layout": layout.to_dict(), "Ns": layout.Ns, "T": layout.T,
                "excited": _excited_from_layout(layout, phases), "phases": phases.tolist()}
    info["spec"] = spec
    info["metrics"] = {f"u{c + 1}": m for c, m in enumerate(signal_metrics(x))}
    return x, info


def write_outputs(out: Path, x: np.ndarray, T: float, info: dict[str, Any]) -> tuple[Path, Path]:
    """Write ``signals.csv`` and ``signal.json`` into ``out`` (created if missing); returns their paths."""
    out = ensure_dir(out)
    csv = write_signals_csv(out / "signals.csv", T, {"u": x})
    js = write_json(out / "signal.json", info)
    return csv, js


def handler(args: argparse.Namespace) -> int:
    """Run ``crident signal``; returns the exit code (0 on success).

    ``--out`` is checked first, then the spec; the files are written together (:func:`crident.io.run_output`).
    """
    rd = run_output(args.out, command_line(args))
    spec = read_spec(args.spec)
    with rd:
        x, info = make_signal(spec)
        csv, js = write_outputs(rd.path, x, float(spec["T"]), info)
    cfs = ", ".join(f"{k}: CF={v['CF']:.4f}" for k, v in info["metrics"].items())
    print(f"wrote {rd.out / csv.name} and {rd.out / js.name} ({x.shape[0]} samples x {x.shape[1]} channels; {cfs})")
    report_replaced(rd)
    return 0
