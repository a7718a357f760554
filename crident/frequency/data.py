"""Checks and cycle splitting of periodic input/output records (shared by the estimators)."""

from __future__ import annotations

import numbers
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from crident.errors import InputError, as_record, as_signal
from crident.record import ExperimentRecord

_SAMPLES: dict[str, Any] = {"min_columns": 1, "axes": ("sample", "channel")}
"""The rules of a record's signals here: at least one channel, finite samples (the first bad one is named)."""


def _as_2d(name: str, x: Any) -> NDArray[np.float64]:
    """A signal ``(N, channels)`` (1-D: one channel) of finite samples; the message names the first bad one."""
    return as_signal(name, x, **_SAMPLES)


def check_period(Ns: Any) -> int:
    """``Ns`` (the period, samples) as an int ``>= 2`` or an :class:`InputError` naming ``period``."""
    if not (isinstance(Ns, numbers.Integral) and not isinstance(Ns, bool)) or Ns < 2:
        raise InputError(f"period must be an integer number of samples >= 2, got {Ns!r}")
    return int(Ns)


def check_record(u: Any, y: Any, Ns: int, name: str = "record") -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Check one periodic record and return ``(u, y)`` as float arrays of shapes (N, m), (N, p).

    Refused with an :class:`~crident.errors.InputError`: non-finite samples, ``u`` and ``y`` of different
    lengths, a record shorter than one period, and a length that is not a whole number of periods.
    """
    Ns = check_period(Ns)
    u, y = as_record(u, y, name=name, **_SAMPLES)
    N = u.shape[0]
    if N < Ns:
        raise InputError(f"{name}: the record ({N} samples) is shorter than one period (period = {Ns} samples)")
    if N % Ns:
        raise InputError(f"{name}: the record length {N} is not a whole number of periods of {Ns} samples "
                         f"({N / Ns:.4g} periods)")
    return u, y


def periodic_record(u: Any, y: Any, Ns: Any, T: Any, skip: Any, skip_cycles: Any, what: str
                    ) -> tuple[ExperimentRecord, int, int]:
    """``(record, Ns, skip)``: the data of a periodic estimator through :meth:`ExperimentRecord.of` (one path
    for a record and for raw arrays), its period (``Ns`` or the record's; required) and the cycles to skip
    (``skip``, or the former keyword ``skip_cycles``; default 1)."""
    if skip is not None and skip_cycles is not None:
        raise InputError("skip: give skip (whole cycles) or its former name skip_cycles, not both")
    skip = 1 if skip is None and skip_cycles is None else skip if skip is not None else skip_cycles
    if Ns is not None:
        Ns = check_period(Ns)
    rec = ExperimentRecord.of(u, y, T=T, period=Ns)
    if rec.period is None:
        raise InputError(f"period: {what} needs the period of the input (Ns samples): give Ns or a record with a "
                         "period")
    return rec, check_period(rec.period), skip


def grid_record(u: Any, y: Any, Ns: Any, T: Any, skip: Any, what: str) -> tuple[ExperimentRecord, int]:
    """``(record, Ns)`` for the estimators on a grid of ``Ns`` (spectral analysis, ARX responses): the data
    through :meth:`ExperimentRecord.of` (one path for a record and for raw arrays), the grid ``Ns`` (default the
    record's period) and ``skip`` whole cycles of every experiment dropped (``record.cycles``; needs a period,
    ``Ns`` for raw arrays)."""
    if Ns is not None:
        Ns = check_period(Ns)
    rec = ExperimentRecord.of(u, y, T=T)
    if Ns is None:
        if rec.period is None:
            raise InputError(f"Ns: {what} needs the grid Ns (samples per period): give Ns or a record with a "
                             "period")
        Ns = check_period(rec.period)
    if not (isinstance(skip, numbers.Integral) and not isinstance(skip, bool)) or skip < 0:
        raise InputError(f"skip must be an integer number of cycles >= 0, got {skip!r}")
    if skip:
        rec = (rec if rec.period is not None else rec.with_period(Ns)).cycles(int(skip))
    return rec, Ns


def as_records(u: Any, y: Any) -> list[tuple[Any, Any]]:
    """``[(u, y)]`` for one record or the pairs of two equal-length lists of records (experiments)."""
    if isinstance(u, (list, tuple)) and u and all(np.ndim(x) == 2 for x in u):
        if not isinstance(y, (list, tuple)):
            raise InputError("y must be a list of records when u is a list of 2-D records")
        if len(u) != len(y):
            raise InputError(f"u and y must list the same number of records, got {len(u)} and {len(y)}")
        return list(zip(u, y, strict=True))
    return [(u, y)]


def cycle_spectra(records: Sequence[tuple[Any, Any]], Ns: int, skip_cycles: int, *, groups: bool = False
                  ) -> Any:
    """Per-cycle one-sided DFTs of every kept cycle of every record.

    With ``groups=True`` a third array is returned: the record (0-based) of every kept cycle, shape ``(K,)``.

    Returns
    -------
    U : ndarray of complex, shape (K, Ns//2 + 1, m)
    Y : ndarray of complex, shape (K, Ns//2 + 1, p)
        ``numpy.fft.rfft`` of each kept cycle (``K`` kept cycles over all records).
    """
    if not (isinstance(skip_cycles, numbers.Integral) and not isinstance(skip_cycles, bool)) or skip_cycles < 0:
        raise InputError(f"skip must be an integer number of cycles >= 0, got {skip_cycles!r}")
    Us, Ys, G = [], [], []
    shape = None
    for r, (u, y) in enumerate(records):
        u, y = check_record(u, y, Ns, name=f"record {r + 1}" if len(records) > 1 else "record")
        if shape is None:
            shape = (u.shape[1], y.shape[1])
        elif (u.shape[1], y.shape[1]) != shape:
            raise InputError(f"record {r + 1} has {u.shape[1]} inputs and {y.shape[1]} outputs, record 1 has "
                             f"{shape[0]} and {shape[1]}: every record must have the same channels")
        C = u.shape[0] // Ns
        if C <= skip_cycles:
            raise InputError(f"skip = {skip_cycles} leaves no cycle of record {r + 1} ({C} cycles of "
                             f"{Ns} samples): it must be below the number of cycles")
        Us.append(np.fft.rfft(u.reshape(C, Ns, -1)[skip_cycles:], axis=1))
        Ys.append(np.fft.rfft(y.reshape(C, Ns, -1)[skip_cycles:], axis=1))
        G.append(np.full(C - skip_cycles, r, dtype=np.int64))
    if groups:
        return np.concatenate(Us), np.concatenate(Ys), np.concatenate(G)
    return np.concatenate(Us), np.concatenate(Ys)
