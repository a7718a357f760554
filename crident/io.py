"""The one writer of ``signals.csv`` and of JSON result files, shared by ``signal``, ``design`` and ``reproduce``.

Conventions
-----------
``signals.csv``
    Header ``k,t_min,<signal><channel>...``: the sample number ``k = 0 .. Ns-1``, the time ``t_min = k T``
    in minutes, then every published signal, one column per channel (``u1..um``, then ``y1..yp``, then
    ``r1..``, then any other signal in alphabetical order), exactly one period.  Every number is written
    repr-exact (``format(x, ".17g")``): reading the file back gives the very same floats.  A NaN or an
    infinite sample is refused (:class:`ValueError` naming the column and the sample): a ``signals.csv``
    holds only finite numbers.
JSON
    :func:`to_jsonable` (the one JSON cleaner) turns numpy arrays and scalars into plain data and maps
    NaN and +-inf to ``null``; floats are written by :mod:`json`, i.e. repr-exact.

Every writer is atomic: it writes a temporary file in the destination folder and moves it into place
with :func:`os.replace`, so an interrupted run leaves either the old file or the complete new one,
never a half-written file.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from crident.errors import InputError
from crident.signals.layout import to_jsonable

__all__ = [
    "SIGNAL_ORDER",
    "atomic_write_text",
    "ensure_dir",
    "format_number",
    "ordered_signals",
    "read_signals_csv",
    "signals_csv_text",
    "to_json_text",
    "to_jsonable",
    "write_json",
    "write_signals_csv",
]

SIGNAL_ORDER = ("u", "y", "r")
"""The signals that lead the columns of ``signals.csv``, in this order; any other follows alphabetically."""


def format_number(x: float) -> str:
    """A float as the shortest-safe repr-exact text of ``signals.csv`` (``format(x, ".17g")``)."""
    return format(float(x), ".17g")


def ensure_dir(path: str | Path, what: str = "--out") -> Path:
    """Create the folder ``path`` (and its parents) if missing; returns it as a :class:`~pathlib.Path`.

    Raises
    ------
    InputError
        When ``path`` exists and is not a folder, cannot be created or is not writable (the message names
        ``what`` and the path).
    """
    p = Path(path)
    try:
        p.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError) as exc:
        raise InputError(f"{what}: {p} is not a folder (a file is in the way: {exc.filename})") from exc
    except PermissionError as exc:
        raise InputError(f"{what}: cannot create the folder {p}: permission denied") from exc
    if not os.access(p, os.W_OK | os.X_OK):
        raise InputError(f"{what}: the folder {p} is not writable")
    return p


def atomic_write_text(path: str | Path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically (temporary file in the same folder, then :func:`os.replace`).

    The parent folder is created if missing.  On any error the temporary file is removed and ``path`` is
    left as it was.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return path


def ordered_signals(signals: Mapping[str, Any]) -> list[str]:
    """Signal names in the column order of ``signals.csv``: u, y, r, then the others alphabetically."""
    first = [s for s in SIGNAL_ORDER if s in signals]
    return first + sorted(s for s in signals if s not in SIGNAL_ORDER)


def signals_csv_text(T: float, signals: Mapping[str, np.ndarray]) -> str:
    """The text of ``signals.csv`` (see the module notes) for one period of ``signals``.

    Parameters
    ----------
    T : float
        Sampling time in minutes (``t_min = k T``).
    signals : mapping of str to array_like
        Arrays of shape ``(Ns,)`` or ``(Ns, channels)``, all with the same ``Ns``.

    Raises
    ------
    ValueError
        No signal, signals of different lengths, or a NaN / infinite sample (the message names the column
        and the sample ``k``).
    """
    names = ordered_signals(signals)
    if not names:
        raise ValueError("signals: nothing to write (no signal given)")
    cols: list[np.ndarray] = []
    header = ["k", "t_min"]
    Ns = None
    for s in names:
        x = np.asarray(signals[s], dtype=float)
        x = x.reshape(x.shape[0], -1) if x.ndim else x.reshape(1, 1)
        if Ns is None:
            Ns = x.shape[0]
        elif x.shape[0] != Ns:
            raise ValueError(f"signals: signal {s!r} has {x.shape[0]} samples, expected {Ns} (one period each)")
        for j in range(x.shape[1]):
            bad = np.flatnonzero(~np.isfinite(x[:, j]))
            if bad.size:
                raise ValueError(f"signals: column {s}{j + 1} holds a non-finite value {x[bad[0], j]!r} at "
                                 f"k = {int(bad[0])}; signals.csv takes finite numbers only")
        cols.append(x)
        header += [f"{s}{j + 1}" for j in range(x.shape[1])]
    T = float(T)
    if not math.isfinite(T):
        raise ValueError(f"T: must be finite, got {T!r}")
    data = np.column_stack(cols)
    lines = [",".join(header)]
    for k in range(data.shape[0]):
        lines.append(",".join([str(k), format_number(k * T), *(format(v, ".17g") for v in data[k].tolist())]))
    return "\n".join(lines) + "\n"


def write_signals_csv(path: str | Path, T: float, signals: Mapping[str, np.ndarray]) -> Path:
    """Write one period of every signal to ``path`` (``signals.csv`` format, atomic); returns the path.

    Parameters
    ----------
    path : str or Path
        Output file (parent folders are created).
    T : float
        Sampling time in minutes.
    signals : mapping of str to array_like
        Arrays of shape ``(Ns, channels)`` (see :func:`signals_csv_text`).
    """
    return atomic_write_text(path, signals_csv_text(T, signals))


def read_signals_csv(path: str | Path) -> tuple[list[str], np.ndarray]:
    """Read a ``signals.csv``: the header names and the data array, shape ``(Ns, 2 + columns)``."""
    path = Path(path)
    with path.open() as fh:
        header = fh.readline().strip().split(",")
    return header, np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


def _default(obj: Any) -> Any:
    """JSON fallback for objects :func:`to_jsonable` leaves alone (paths, sets, other objects as text)."""
    if isinstance(obj, (set, frozenset)):
        return sorted(to_jsonable(list(obj)), key=str)
    if isinstance(obj, complex):
        return [obj.real, obj.imag] if math.isfinite(abs(obj)) else None
    return str(obj)


def to_json_text(obj: Any) -> str:
    """``obj`` as indented JSON text (NaN and inf as ``null``, floats repr-exact), with a final newline."""
    return json.dumps(to_jsonable(obj), indent=2, allow_nan=False, default=_default) + "\n"


def write_json(path: str | Path, obj: Any) -> Path:
    """Write ``obj`` as JSON to ``path`` atomically (see :func:`to_json_text`); returns the path."""
    return atomic_write_text(path, to_json_text(obj))
