"""The experiment record: the data of periodic identification tests (the role MATLAB's ``iddata`` plays).

An :class:`ExperimentRecord` holds one or several experiments (records) that share their channels, the
sampling time ``T`` (minutes) and the period (``Ns`` samples, or ``None``): per experiment the inputs
``u`` ``(N_e, m)`` and outputs ``y`` ``(N_e, p)`` as read-only float64 arrays, the channel names and
units, the operating point (``u_op``, ``y_op``: the data are deviations from it, :meth:`absolute` adds it
back), an optional mask of missing or BAD samples, and optional extra signals that travel with the data
(the reference ``r`` of a closed-loop test, the noise-free output and the noise of a simulated one).

Operations return new records, never change one: :meth:`cycles` drops the leading transient cycles
(``skip``, in cycles), :meth:`merge` joins the experiments of two records, :meth:`append` adds samples to
an experiment (one cycle at a time, as the data arrive during a test; appending is concatenation, so a
record built cycle by cycle is bitwise the record read whole), :meth:`detrend`, :meth:`select`.
:meth:`ExperimentRecord.of` is the one coercion the estimators call: a record passes as it is, raw arrays
``(u, y)`` become a one-experiment record.

Files
-----
:func:`read_record` reads

* crident's own ``signals.csv`` (header ``k,t_min,u1..,y1..,r1..``, :mod:`crident.io`): the ``u*``
  columns are the inputs, the ``y*`` columns the outputs, other signals (``r*``, ...) extra signals, and
  ``T`` comes from ``t_min`` (or from ``T=`` when only ``k`` is there);
* a record written by :meth:`ExperimentRecord.to_csv` (the same columns after a ``# crident-record``
  line that carries names, units, operating point, period and mask);
* a plant historian export: a time column (ISO timestamps, or numbers in ``time_unit``), tag names as
  the header, an optional units row below it, and samples that may be missing (an empty cell), ``BAD``,
  ``NaN`` or any other text.  ``missing="refuse"`` refuses such a sample with the data row, the file line
  and the tag named; ``missing="mask"`` keeps it as NaN and marks it in :attr:`ExperimentRecord.mask`.

The sampling time comes from the whole time column: a column that does not increase by one constant step
(to ``1e-6`` of the step) is refused naming the first row that breaks it, and a constant column is
refused naming the column.  When ``t_min = k T`` holds exactly for some ``T`` of at most 15 significant
digits (as in every ``signals.csv`` crident writes), that ``T`` is returned, so ``T`` is bitwise the
design's.

pandas is optional: :meth:`ExperimentRecord.to_pandas` and :meth:`ExperimentRecord.from_pandas` import
it when called.

This module is a base-layer module beside :mod:`crident.signals`: it imports only numpy, the standard
library, :mod:`crident.errors`, :mod:`crident.io`, :mod:`crident.signals` (and :mod:`crident._html` for its
notebook view).
"""

from __future__ import annotations

import csv
import datetime as _dt
import io as _io
import json
import math
import numbers
import re
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from crident.errors import InputError, as_float_array, as_signal, require_finite
from crident.io import atomic_write_text, format_number, to_jsonable

__all__ = ["ExperimentRecord", "MISSING_POLICIES", "read_record", "read_records"]

MISSING_POLICIES = ("refuse", "mask")
"""The policies of :func:`read_record` for a missing or BAD sample."""

DETREND_KINDS = ("mean", "linear", "none")

RESERVED = ("experiment", "k", "t_min")
"""Column names of a record's table (:meth:`ExperimentRecord.to_pandas`, :meth:`ExperimentRecord.to_csv`)
that no channel may take."""

META_PREFIX = "# crident-record "
"""The first line of a file written by :meth:`ExperimentRecord.to_csv`, followed by its JSON metadata."""

TIME_NAMES = ("t_min", "time", "timestamp", "date", "datetime", "date/time", "date time", "time stamp")
"""Header names (case-insensitive) that :func:`read_record` takes for the time column by default."""

TIME_UNITS = {"min": 1.0, "s": 1.0 / 60.0, "h": 60.0, "ms": 1.0 / 60000.0}
"""Numeric time units of :func:`read_record` (``time_unit=``), in minutes."""

_BAD_CHARS = (",", '"', "\n", "\r")


# ----------------------------------------------------------------------------------------- small checks
def _frozen(a: NDArray[Any]) -> NDArray[Any]:
    out = np.array(a, copy=True)
    out.flags.writeable = False
    return out


def _int(name: str, value: Any, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or int(value) < low:
        raise InputError(f"{name} must be an integer >= {low}, got {value!r}")
    return int(value)


def _names(what: str, names: Any, n: int, default: str) -> tuple[str, ...]:
    if names is None:
        return tuple(f"{default}{j + 1}" for j in range(n))
    if isinstance(names, str):
        names = [names]
    try:
        out = tuple(names)
    except TypeError as exc:
        raise InputError(f"{what} must be a sequence of channel names, got {names!r}") from exc
    if len(out) != n:
        raise InputError(f"{what} must name {n} channel(s), got {len(out)}: {list(out)!r}")
    for s in out:
        if not isinstance(s, str) or not s.strip():
            raise InputError(f"{what}: a channel name must be a non-empty string, got {s!r}")
        if any(c in s for c in _BAD_CHARS):
            raise InputError(f"{what}: channel name {s!r} holds a comma, quote or newline")
        if s in RESERVED:
            raise InputError(f"{what}: channel name {s!r} is reserved (the columns {', '.join(RESERVED)})")
    return out


def _units(what: str, units: Any, n: int) -> tuple[str | None, ...]:
    if units is None:
        return (None,) * n
    if isinstance(units, str):
        units = [units]
    out = tuple(units)
    if len(out) != n:
        raise InputError(f"{what} must give {n} unit(s) (a string or None per channel), got {len(out)}")
    for s in out:
        if s is not None and (not isinstance(s, str) or any(c in s for c in _BAD_CHARS)):
            raise InputError(f"{what}: a unit must be None or a string without comma, quote or newline, got {s!r}")
    return tuple(None if s is None or s == "" else s for s in out)


def _experiments(name: str, value: Any) -> list[Any]:
    """A list of per-experiment arrays: a list or tuple of numpy arrays is several experiments, anything else
    one."""
    if isinstance(value, (list, tuple)) and value and all(isinstance(v, np.ndarray) for v in value):
        return list(value)
    if isinstance(value, (list, tuple)) and not value:
        raise InputError(f"{name} must hold at least one experiment, got an empty list")
    return [value]


def _plain(where: str, v: Any) -> Any:
    """``v`` as a fresh copy of plain JSON data (an :class:`InputError` names ``where`` and what breaks it)."""
    if v is None or isinstance(v, (bool, str)):
        return v
    if isinstance(v, numbers.Integral):
        return int(v)
    if isinstance(v, numbers.Real):
        if not math.isfinite(float(v)):
            raise InputError(f"provenance: {where} must be a finite number, got {v!r}")
        return float(v)
    if isinstance(v, Mapping):
        out = {}
        for k, x in v.items():
            if not isinstance(k, str):
                raise InputError(f"provenance: {where} must have string keys, got {k!r}")
            out[k] = _plain(f"{where}[{k!r}]", x)
        return out
    if isinstance(v, (list, tuple)):
        return [_plain(f"{where}[{i}]", x) for i, x in enumerate(v)]
    raise InputError(f"provenance: {where} must be plain JSON data (str, number, bool, None, list, mapping), got "
                     f"{type(v).__name__}")


def _provenance(value: Any) -> dict[str, Any] | None:
    if value is None:
        return None
    if not isinstance(value, Mapping):
        raise InputError(f"provenance must be a mapping of plain JSON data, got {type(value).__name__}")
    return _plain("provenance", value) or None


def _same_T(a: float, b: float) -> bool:
    return math.isclose(a, b, rel_tol=1e-9, abs_tol=0.0)


# ------------------------------------------------------------------------------------------- the record
class ExperimentRecord:
    """Periodic-test data: one or several experiments (records) sharing channels, ``T`` and period.

    Parameters
    ----------
    u : array_like, shape (N, m), or list of ndarray, shape (N_e, m)
        The inputs, deviations from ``u_op``; a list of numpy arrays is one array per experiment.  A 1-D
        array is one channel.
    y : array_like, shape (N, p), or list of ndarray, shape (N_e, p)
        The outputs likewise (``p`` may be 0: a record of inputs only).
    T : float
        Sampling time (min), ``> 0``.
    period : int, optional
        The period ``Ns`` in samples; ``None`` when the record is not periodic (or the period is unknown).
    inputs, outputs : sequence of str, optional
        Channel names (default ``u1..um``, ``y1..yp``): unique, without comma, quote or newline, none of
        ``experiment``, ``k``, ``t_min``.
    input_units, output_units : sequence of (str or None), optional
        Units per channel.
    u_op, y_op : array_like, shape (m,) / (p,), optional
        The operating point (default zeros): the data are deviations from it.
    t0 : float, optional
        Time of the first sample (min).
    mask : list of ndarray of bool, shape (N_e, m + p), optional
        Per experiment ``True`` where a sample is missing or BAD (its value is stored as NaN).  Every sample
        that is not masked must be finite.  A mask without any ``True`` is dropped (``mask`` is ``None``).
    extra : mapping of str to array_like, optional
        Extra signals that travel with the data, per name an array ``(N, k)`` (or a list of arrays, one per
        experiment): the reference ``r`` of a closed-loop test, ``y_clean`` and ``noise`` of a simulated one.
        They are cut and appended with the data but never detrended.
    provenance : mapping, optional
        Where the data come from, as plain JSON data (string keys; strings, finite numbers, booleans, ``None``,
        lists and mappings of them): e.g. ``{"source": "simulation", "plant": "model0", "seed": 3}`` of
        :func:`crident.estimation.run_experiment`, or a plant test's site, tags and date.  It travels with
        every copy (cuts, selections, appends), is written and read back by :meth:`to_dict`, :meth:`to_csv` and
        :meth:`to_pandas`, and counts in ``==``.  :meth:`merge` of records of different provenance keeps
        both, as ``{"merged": [first, second]}``.

    Raises
    ------
    InputError
        A rule above broken; the message names the parameter (and the experiment).
    """

    __hash__ = None  # type: ignore[assignment]

    def __init__(self, u: Any, y: Any, T: float, *, period: int | None = None, inputs: Sequence[str] | None = None,
                 outputs: Sequence[str] | None = None, input_units: Sequence[str | None] | None = None,
                 output_units: Sequence[str | None] | None = None, u_op: Any = None, y_op: Any = None,
                 t0: float = 0.0, mask: Any = None, extra: Mapping[str, Any] | None = None,
                 provenance: Mapping[str, Any] | None = None) -> None:
        self._T = require_finite("T", T, positive=True)
        self._provenance = _provenance(provenance)
        self._period = None if period is None else _int("period", period, 1)
        self._t0 = require_finite("t0", t0)
        us, ys = _experiments("u", u), _experiments("y", y)
        if len(us) != len(ys):
            raise InputError(f"u and y must hold the same number of experiments, got {len(us)} and {len(ys)}")
        n = len(us)
        masks = self._check_masks(mask, n)
        u_list, y_list = [], []
        m = p = None
        for e in range(n):
            tag = "" if n == 1 else f"[{e}]"
            mk = masks[e]
            ue = as_signal(f"u{tag}", us[e], m, finite=False)
            ye = as_signal(f"y{tag}", ys[e], p, finite=False)
            m, p = ue.shape[1], ye.shape[1]
            if ue.shape[0] != ye.shape[0]:
                raise InputError(f"u{tag} and y{tag} must have the same number of samples N, got {ue.shape[0]} and "
                                 f"{ye.shape[0]}")
            if mk is None:  # the shared rule and message of crident.errors: every sample finite
                as_signal(f"u{tag}", ue, axes=("sample", "channel"))
                as_signal(f"y{tag}", ye, axes=("sample", "channel"))
            else:
                both = np.hstack([ue, ye])
                if mk.shape != both.shape:
                    raise InputError(f"mask{tag} must have shape (N, m + p) = {both.shape}, got {mk.shape}")
                both = np.where(mk, np.nan, both)
                bad = ~np.isfinite(both) & ~mk
                if bad.any():
                    i, j = (int(v) for v in np.argwhere(bad)[0])
                    name, col = ("u", j) if j < m else ("y", j - m)
                    raise InputError(f"{name}{tag} must hold finite samples where not masked: sample {i} of channel "
                                     f"{col + 1} is {float(both[i, j])!r} ({int(bad.sum())} in all)")
            # without a mask the given arrays themselves (copied in their memory order, so that a reduction
            # over a record's channel sums as it does over the array it was built from)
            u_list.append(_frozen(both[:, :m] if mk is not None else ue))
            y_list.append(_frozen(both[:, m:] if mk is not None else ye))
        assert m is not None and p is not None
        self._u: tuple[NDArray[np.float64], ...] = tuple(u_list)
        self._y: tuple[NDArray[np.float64], ...] = tuple(y_list)
        if any(mk is not None and mk.any() for mk in masks):
            self._mask: tuple[NDArray[np.bool_], ...] | None = tuple(
                _frozen(np.zeros((self._u[e].shape[0], m + p), dtype=bool) if masks[e] is None else masks[e])
                for e in range(n))
        else:
            self._mask = None
        self._inputs = _names("inputs", inputs, m, "u")
        self._outputs = _names("outputs", outputs, p, "y")
        dup = sorted({s for s in self._inputs + self._outputs if (self._inputs + self._outputs).count(s) > 1})
        if dup:
            raise InputError(f"inputs and outputs: channel names must be unique, {dup[0]!r} is given twice")
        self._input_units = _units("input_units", input_units, m)
        self._output_units = _units("output_units", output_units, p)
        self._u_op = _frozen(np.zeros(m) if u_op is None else as_float_array("u_op", u_op, shape=(m,)))
        self._y_op = _frozen(np.zeros(p) if y_op is None else as_float_array("y_op", y_op, shape=(p,)))
        self._extra = self._check_extra(extra, n)

    # -------------------------------------------------------------------------------------- validation
    @staticmethod
    def _check_masks(mask: Any, n: int) -> list[NDArray[np.bool_] | None]:
        if mask is None:
            return [None] * n
        items = list(mask) if isinstance(mask, (list, tuple)) else [mask]
        if len(items) != n:
            raise InputError(f"mask must hold one array per experiment ({n}), got {len(items)}")
        out: list[NDArray[np.bool_] | None] = []
        for e, mk in enumerate(items):
            if mk is None:
                out.append(None)
                continue
            a = np.asarray(mk)
            if a.dtype != bool or a.ndim != 2:
                raise InputError(f"mask{'' if n == 1 else f'[{e}]'} must be a 2-D boolean array (N, m + p), got "
                                 f"dtype {a.dtype} and shape {a.shape}")
            out.append(a)
        return out

    def _check_extra(self, extra: Mapping[str, Any] | None, n: int) -> dict[str, tuple[NDArray[np.float64], ...]]:
        if extra is None:
            return {}
        if not isinstance(extra, Mapping):
            raise InputError(f"extra must be a mapping of signal names to arrays, got {type(extra).__name__}")
        out: dict[str, tuple[NDArray[np.float64], ...]] = {}
        channels = set(self._inputs + self._outputs)
        for name, value in extra.items():
            if not isinstance(name, str) or not name or any(c in name for c in _BAD_CHARS) or name in RESERVED:
                raise InputError(f"extra: a signal name must be a non-empty string without comma, quote or newline "
                                 f"and none of {', '.join(RESERVED)}, got {name!r}")
            items = _experiments(f"extra[{name!r}]", value)
            if len(items) != n:
                raise InputError(f"extra[{name!r}] must hold one array per experiment ({n}), got {len(items)}")
            arrs = []
            k = None
            for e, v in enumerate(items):
                a = as_signal(f"extra[{name!r}]{'' if n == 1 else f'[{e}]'}", v, k, axes=("sample", "channel"))
                if a.shape[0] != self._u[e].shape[0]:
                    raise InputError(f"extra[{name!r}] must have the N = {self._u[e].shape[0]} samples of experiment "
                                     f"{e}, got {a.shape[0]}")
                k = a.shape[1]
                arrs.append(_frozen(a))
            clash = [c for c in (f"{name}{j + 1}" for j in range(k or 0)) if c in channels]
            if clash:
                raise InputError(f"extra[{name!r}]: its column {clash[0]!r} clashes with a channel name")
            out[name] = tuple(arrs)
        return out

    # ------------------------------------------------------------------------------------- properties
    @property
    def provenance(self) -> dict[str, Any] | None:
        """Where the data come from (a copy of the plain JSON mapping given), or ``None``."""
        return None if self._provenance is None else _plain("provenance", self._provenance)

    @property
    def T(self) -> float:
        """Sampling time (min)."""
        return self._T

    @property
    def period(self) -> int | None:
        """The period ``Ns`` in samples, or ``None``."""
        return self._period

    @property
    def t0(self) -> float:
        """Time of the first sample (min)."""
        return self._t0

    @property
    def inputs(self) -> tuple[str, ...]:
        """Input channel names."""
        return self._inputs

    @property
    def outputs(self) -> tuple[str, ...]:
        """Output channel names."""
        return self._outputs

    @property
    def input_units(self) -> tuple[str | None, ...]:
        """Input units (``None`` where unknown)."""
        return self._input_units

    @property
    def output_units(self) -> tuple[str | None, ...]:
        """Output units (``None`` where unknown)."""
        return self._output_units

    @property
    def u_op(self) -> NDArray[np.float64]:
        """Operating point of the inputs, shape (m,)."""
        return self._u_op

    @property
    def y_op(self) -> NDArray[np.float64]:
        """Operating point of the outputs, shape (p,)."""
        return self._y_op

    @property
    def m(self) -> int:
        """Number of inputs."""
        return len(self._inputs)

    @property
    def p(self) -> int:
        """Number of outputs."""
        return len(self._outputs)

    @property
    def n_experiments(self) -> int:
        """Number of experiments."""
        return len(self._u)

    @property
    def experiments(self) -> tuple[tuple[NDArray[np.float64], NDArray[np.float64]], ...]:
        """``((u_e, y_e), ...)``: the read-only arrays ``(N_e, m)``, ``(N_e, p)`` of every experiment."""
        return tuple(zip(self._u, self._y, strict=True))

    def _single(self, what: str) -> None:
        if len(self._u) != 1:
            raise InputError(f"{what}: the record holds {len(self._u)} experiments; use .experiments or "
                             f".experiment(i)")

    @property
    def u(self) -> NDArray[np.float64]:
        """The inputs ``(N, m)`` of the single experiment (:class:`InputError` when there are several)."""
        self._single("u")
        return self._u[0]

    @property
    def y(self) -> NDArray[np.float64]:
        """The outputs ``(N, p)`` of the single experiment (:class:`InputError` when there are several)."""
        self._single("y")
        return self._y[0]

    @property
    def samples(self) -> tuple[int, ...]:
        """``N_e`` per experiment."""
        return tuple(int(a.shape[0]) for a in self._u)

    def _need_period(self, what: str) -> int:
        if self._period is None:
            raise InputError(f"{what} needs the period: the record has period=None (give period= when it is made, "
                             f"or ExperimentRecord.of(record, period=...))")
        return self._period

    @property
    def n_cycles(self) -> tuple[int, ...]:
        """Whole cycles per experiment (``N_e // period``); needs the period."""
        P = self._need_period("n_cycles")
        return tuple(n // P for n in self.samples)

    @property
    def mask(self) -> tuple[NDArray[np.bool_], ...] | None:
        """Per experiment ``(N_e, m + p)``, ``True`` where a sample is missing or BAD; ``None`` when none is."""
        return self._mask

    @property
    def extras(self) -> tuple[str, ...]:
        """Names of the extra signals."""
        return tuple(self._extra)

    def extra(self, name: str, experiment: int | None = None) -> NDArray[np.float64]:
        """The extra signal ``name``, shape ``(N_e, k)``, of ``experiment`` (``None``: the single experiment).

        Raises
        ------
        InputError
            An unknown name (the known ones are listed), or ``experiment=None`` with several experiments.
        """
        if name not in self._extra:
            raise InputError(f"extra: the record has no signal {name!r} (it has {list(self._extra) or 'none'})")
        if experiment is None:
            self._single(f"extra({name!r})")
            return self._extra[name][0]
        return self._extra[name][self._index(experiment)]

    def require_complete(self, what: str = "the record") -> ExperimentRecord:
        """``self`` when no sample is masked; else an :class:`InputError` that names ``what``, the first masked
        sample (experiment, sample, channel) and the count, for the users of the data that need every sample."""
        if self._mask is None:
            return self
        e = next(i for i, mk in enumerate(self._mask) if mk.any())
        i, j = (int(v) for v in np.argwhere(self._mask[e])[0])
        chan = (self._inputs + self._outputs)[j]
        n = int(sum(int(mk.sum()) for mk in self._mask))
        raise InputError(f"{what} must hold no missing sample: sample {i} of {chan!r} in experiment {e} is masked "
                         f"({n} masked in all); select other channels or cut the record around them")

    # ------------------------------------------------------------------------------------------ copies
    def _meta(self) -> dict[str, Any]:
        return {"T": self._T, "period": self._period, "inputs": self._inputs, "outputs": self._outputs,
                "input_units": self._input_units, "output_units": self._output_units, "u_op": self._u_op,
                "y_op": self._y_op, "t0": self._t0, "provenance": self._provenance}

    def _replace(self, us: Sequence[NDArray[np.float64]], ys: Sequence[NDArray[np.float64]],
                 masks: Sequence[NDArray[np.bool_] | None] | None, extra: Mapping[str, Sequence[Any]],
                 **changes: Any) -> ExperimentRecord:
        meta = {**self._meta(), **changes}
        return ExperimentRecord(list(us), list(ys), mask=None if masks is None else list(masks),
                                extra={k: list(v) for k, v in extra.items()}, **meta)

    def _index(self, i: Any, what: str = "experiment") -> int:
        n = len(self._u)
        if isinstance(i, bool) or not isinstance(i, numbers.Integral) or not -n <= int(i) < n:
            raise InputError(f"{what} must be an integer in [-{n}, {n - 1}] (the record holds {n} experiment(s)), "
                             f"got {i!r}")
        return int(i) % n

    def experiment(self, i: int) -> ExperimentRecord:
        """Experiment ``i`` (negative counts from the end) as its own record."""
        e = self._index(i)
        masks = None if self._mask is None else [self._mask[e]]
        return self._replace([self._u[e]], [self._y[e]], masks, {k: [v[e]] for k, v in self._extra.items()})

    def cycles(self, skip: int = 0, count: int | None = None) -> ExperimentRecord:
        """The record without the first ``skip`` whole cycles of every experiment (the transient), keeping
        ``count`` cycles when given (else all the rest).

        Parameters
        ----------
        skip : int
            Leading cycles dropped, ``>= 0``.
        count : int, optional
            Cycles kept, ``>= 1``.

        Raises
        ------
        InputError
            No period; an experiment that is not a whole number of cycles; ``skip`` (+ ``count``) beyond the
            cycles of an experiment (the experiment and its cycles are named).
        """
        P = self._need_period("cycles")
        skip = _int("skip", skip, 0)
        count = None if count is None else _int("count", count, 1)
        us, ys, ms = [], [], []
        ex: dict[str, list[Any]] = {k: [] for k in self._extra}
        for e, n in enumerate(self.samples):
            if n % P:
                raise InputError(f"cycles: experiment {e} has {n} samples, not a whole number of cycles of period "
                                 f"{P} ({n // P} cycles and {n % P} samples)")
            C = n // P
            stop = C if count is None else skip + count
            if skip >= C or stop > C:
                want = f"skip={skip}" + ("" if count is None else f" and count={count}")
                raise InputError(f"cycles: {want} needs more than the {C} cycle(s) of experiment {e}"
                                 if count is None else f"cycles: {want} needs {stop} cycles, experiment {e} has {C}")
            sl = slice(skip * P, stop * P)
            us.append(self._u[e][sl])
            ys.append(self._y[e][sl])
            ms.append(None if self._mask is None else self._mask[e][sl])
            for k, v in self._extra.items():
                ex[k].append(v[e][sl])
        return self._replace(us, ys, None if self._mask is None else ms, ex, t0=self._t0 + skip * P * self._T)

    def cycle(self, i: int, experiment: int = 0) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """``(u, y)`` of the whole cycle ``i`` (negative counts from the end) of ``experiment``.

        Raises
        ------
        InputError
            No period, or ``i`` is not a whole cycle of the experiment.
        """
        P = self._need_period("cycle")
        e = self._index(experiment)
        C = self._u[e].shape[0] // P
        if isinstance(i, bool) or not isinstance(i, numbers.Integral) or not -C <= int(i) < C:
            raise InputError(f"cycle must be an integer in [-{C}, {C - 1}] (experiment {e} has {C} whole cycles), "
                             f"got {i!r}")
        c = int(i) % C
        sl = slice(c * P, (c + 1) * P)
        return self._u[e][sl], self._y[e][sl]

    def _compatible(self, other: ExperimentRecord, what: str) -> None:
        if not isinstance(other, ExperimentRecord):
            raise InputError(f"{what}: other must be an ExperimentRecord, got {type(other).__name__}")
        for name in ("inputs", "outputs", "input_units", "output_units", "period"):
            a, b = getattr(self, name), getattr(other, name)
            if a != b:
                raise InputError(f"{what}: the records differ in {name}: {a!r} and {b!r}")
        if not _same_T(self._T, other._T):
            raise InputError(f"{what}: the records differ in T: {self._T!r} and {other._T!r}")
        for name in ("u_op", "y_op"):
            if not np.array_equal(getattr(self, name), getattr(other, name)):
                raise InputError(f"{what}: the records differ in the operating point {name}: "
                                 f"{getattr(self, name).tolist()} and {getattr(other, name).tolist()}")
        if set(self._extra) != set(other._extra):
            raise InputError(f"{what}: the records differ in their extra signals: {sorted(self._extra)} and "
                             f"{sorted(other._extra)}")

    def _masks_or_false(self) -> list[NDArray[np.bool_]]:
        if self._mask is not None:
            return list(self._mask)
        return [np.zeros((n, self.m + self.p), dtype=bool) for n in self.samples]

    def merge(self, other: ExperimentRecord) -> ExperimentRecord:
        """A record with the experiments of ``self`` followed by those of ``other``.

        Raises
        ------
        InputError
            The records differ in channels, units, ``T``, period, operating point or extra signals (named).
        """
        self._compatible(other, "merge")
        masks = None if self._mask is None and other._mask is None else \
            self._masks_or_false() + other._masks_or_false()
        ex = {k: list(v) + list(other._extra[k]) for k, v in self._extra.items()}
        prov = self._provenance
        if other._provenance != prov:
            prov = {"merged": [self._provenance or {}, other._provenance or {}]}
        return self._replace(list(self._u) + list(other._u), list(self._y) + list(other._y), masks, ex,
                             provenance=prov)

    def append(self, u: Any, y: Any = None, experiment: int = -1, *, mask: Any = None,
               extra: Mapping[str, Any] | None = None) -> ExperimentRecord:
        """A new record with the samples ``u`` ``(n, m)``, ``y`` ``(n, p)`` appended to ``experiment`` (default
        the last), e.g. one cycle as the data arrive during a test.  Appending is concatenation: a record
        built cycle by cycle is bitwise the record of all the samples at once.

        Parameters
        ----------
        u, y : array_like, shape (n, m) / (n, p)
            The new samples (deviations from the operating point).  ``u`` may also be an
            :class:`ExperimentRecord` of one experiment with the same channels (``y`` is then ``None``): its
            samples, mask and extra signals are appended.
        experiment : int
            The experiment that grows.
        mask : ndarray of bool, shape (n, m + p), optional
            The missing samples among the new ones.
        extra : mapping, optional
            The new samples of every extra signal of the record (required when it has any).
        """
        e = self._index(experiment)
        if isinstance(u, ExperimentRecord):
            if y is not None:
                raise InputError("append: give either a record or the arrays (u, y), not a record and y")
            self._compatible(u, "append")
            u._single("append")
            new = u
        else:
            if extra is None and self._extra:
                raise InputError(f"append: the record carries the extra signals {list(self._extra)}; give their new "
                                 f"samples as extra=")
            if extra is not None and set(extra) != set(self._extra):
                raise InputError(f"append: extra must hold the record's extra signals {sorted(self._extra)}, got "
                                 f"{sorted(extra)}")
            ua = as_signal("u", u, self.m, finite=False)
            ya = as_signal("y", y, self.p, finite=False) if self.p else np.zeros((ua.shape[0], 0))
            new = ExperimentRecord(ua, ya, self._T, inputs=self._inputs, outputs=self._outputs,
                                   mask=None if mask is None else [mask], extra=extra)
        us, ys = list(self._u), list(self._y)
        us[e] = np.vstack([us[e], new._u[0]])
        ys[e] = np.vstack([ys[e], new._y[0]])
        masks = None
        if self._mask is not None or new._mask is not None:
            masks = self._masks_or_false()
            masks[e] = np.vstack([masks[e], new._masks_or_false()[0]])
        ex = {k: list(v) for k, v in self._extra.items()}
        for k in ex:
            ex[k][e] = np.vstack([ex[k][e], new._extra[k][0]])
        return self._replace(us, ys, masks, ex)

    def absolute(self) -> tuple[tuple[NDArray[np.float64], NDArray[np.float64]], ...]:
        """``((u_e + u_op, y_e + y_op), ...)``: the absolute values of every experiment."""
        return tuple((u + self._u_op, y + self._y_op) for u, y in zip(self._u, self._y, strict=True))

    def detrend(self, kind: str = "mean") -> ExperimentRecord:
        """The record with the mean (``"mean"``) or the least-squares line ``a + b k`` (``"linear"``) of every
        channel of every experiment removed, over its samples that are not masked (``"none"``: unchanged).
        The operating point and the extra signals are left as they are.

        Raises
        ------
        InputError
            ``kind`` not one of ``mean``, ``linear``, ``none``.
        """
        if kind not in DETREND_KINDS:
            raise InputError(f"detrend: kind must be one of {', '.join(DETREND_KINDS)}, got {kind!r}")
        if kind == "none":
            return self._replace(self._u, self._y, self._mask, self._extra)
        us, ys = [], []
        for e in range(len(self._u)):
            X = np.hstack([self._u[e], self._y[e]])
            keep = None if self._mask is None else ~self._mask[e]
            out = np.array(X, copy=True)
            k = np.arange(X.shape[0], dtype=float)
            for j in range(X.shape[1]):
                rows = slice(None) if keep is None else keep[:, j]
                x, kk = X[rows, j], k[rows]
                if x.size == 0:
                    continue
                if kind == "mean" or x.size < 2:
                    out[:, j] = X[:, j] - np.mean(x)
                else:
                    A = np.column_stack([np.ones_like(kk), kk - kk.mean()])
                    coef = np.linalg.lstsq(A, x, rcond=None)[0]
                    out[:, j] = X[:, j] - (coef[0] + coef[1] * (k - kk.mean()))
            us.append(out[:, :self.m])
            ys.append(out[:, self.m:])
        return self._replace(us, ys, self._mask, self._extra)

    def _pick(self, what: str, sel: Any, names: tuple[str, ...]) -> list[int]:
        if sel is None:
            return list(range(len(names)))
        if isinstance(sel, (str, numbers.Integral)):
            sel = [sel]
        out = []
        for s in sel:
            if isinstance(s, str):
                if s not in names:
                    raise InputError(f"{what}: no channel named {s!r} (the channels are {list(names)})")
                out.append(names.index(s))
            elif isinstance(s, numbers.Integral) and not isinstance(s, bool) and -len(names) <= int(s) < len(names):
                out.append(int(s) % len(names))
            else:
                raise InputError(f"{what}: {s!r} is neither a channel name nor an index in [0, {len(names) - 1}]")
        if len(set(out)) != len(out):
            raise InputError(f"{what}: a channel is selected twice: {list(sel)!r}")
        return out

    def select(self, inputs: Any = None, outputs: Any = None) -> ExperimentRecord:
        """The record of the chosen channels (names or indices, in the order given; ``None``: all).

        Raises
        ------
        InputError
            An unknown name or an index out of range (named), or a channel chosen twice.
        """
        ii = self._pick("inputs", inputs, self._inputs)
        oo = self._pick("outputs", outputs, self._outputs)
        cols = ii + [self.m + j for j in oo]
        masks = None if self._mask is None else [mk[:, cols] for mk in self._mask]
        return self._replace([u[:, ii] for u in self._u], [y[:, oo] for y in self._y], masks, self._extra,
                             inputs=[self._inputs[j] for j in ii], outputs=[self._outputs[j] for j in oo],
                             input_units=[self._input_units[j] for j in ii],
                             output_units=[self._output_units[j] for j in oo],
                             u_op=self._u_op[ii], y_op=self._y_op[oo])

    def with_provenance(self, provenance: Mapping[str, Any] | None, *, update: bool = False) -> ExperimentRecord:
        """The same record with another provenance (``None``: none); with ``update`` the given keys are added to
        (or replace those of) the record's own."""
        if update and provenance is not None:
            provenance = {**(self._provenance or {}), **_plain("provenance", dict(provenance))}
        return self._replace(self._u, self._y, self._mask, self._extra, provenance=provenance)

    def with_period(self, period: int | None) -> ExperimentRecord:
        """The same record with another period (``None``: not periodic)."""
        return self._replace(self._u, self._y, self._mask, self._extra, period=period)

    # ---------------------------------------------------------------------------------------- coercion
    @classmethod
    def of(cls, u: Any, y: Any = None, *, T: float | None = None, period: int | None = None) -> ExperimentRecord:
        """THE coercion every estimator calls.

        A record is returned as it is (``T`` and ``period``, when given, must match it; a record without a
        period takes ``period``); raw arrays ``(u, y)`` become a one-experiment record (``T`` 1.0 when
        ``None``), or several experiments when both are lists of numpy arrays.

        Raises
        ------
        InputError
            ``T`` or ``period`` that disagree with the record's, a record given with ``y``, arrays without
            ``y``, or arrays that break the rules of :class:`ExperimentRecord`.
        """
        if isinstance(u, ExperimentRecord):
            if y is not None:
                raise InputError("y: give either a record or the arrays (u, y), not a record and y")
            if T is not None and not _same_T(require_finite("T", T, positive=True), u.T):
                raise InputError(f"T = {T!r} disagrees with the record's sampling time T = {u.T!r}")
            if period is not None:
                period = _int("period", period, 1)
                if u.period is None:
                    return u.with_period(period)
                if period != u.period:
                    raise InputError(f"period = {period} disagrees with the record's period {u.period}")
            return u
        if y is None:
            raise InputError("y: the outputs are required with raw arrays (give (u, y) or an ExperimentRecord)")
        return cls(u, y, 1.0 if T is None else T, period=period)

    # -------------------------------------------------------------------------------------- comparison
    def __eq__(self, other: object) -> bool:
        """Bitwise equality of data, masks, extra signals and every attribute."""
        if not isinstance(other, ExperimentRecord):
            return NotImplemented

        def same(a: NDArray[Any], b: NDArray[Any]) -> bool:
            return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()

        if (self._T, self._period, self._t0, self._inputs, self._outputs, self._input_units, self._output_units) != (
                other._T, other._period, other._t0, other._inputs, other._outputs, other._input_units,
                other._output_units):
            return False
        if not (same(self._u_op, other._u_op) and same(self._y_op, other._y_op)):
            return False
        if len(self._u) != len(other._u) or (self._mask is None) != (other._mask is None):
            return False
        if not all(same(a, b) for a, b in zip(self._u + self._y, other._u + other._y, strict=True)):
            return False
        if self._mask is not None and other._mask is not None and not all(
                same(a, b) for a, b in zip(self._mask, other._mask, strict=True)):
            return False
        if set(self._extra) != set(other._extra) or self._provenance != other._provenance:
            return False
        return all(same(a, b) for k in self._extra for a, b in zip(self._extra[k], other._extra[k], strict=True))

    def __repr__(self) -> str:
        per = "" if self._period is None else f", period={self._period}"
        return (f"ExperimentRecord({len(self._u)} experiment(s) of {list(self.samples)} samples, "
                f"inputs={list(self._inputs)}, outputs={list(self._outputs)}, T={self._T!r}{per}"
                f"{', masked' if self._mask is not None else ''}"
                f"{', extra=' + str(list(self._extra)) if self._extra else ''})")

    def _repr_html_(self) -> str:
        """The notebook view: what the record holds (experiments, samples, sampling time, period and cycles, start
        time, masked samples, extra signals) and per channel its unit, operating point and mean / rms / min / max
        of the deviations over every experiment (masked samples left out)."""
        from crident import _html as h

        masked = 0 if self._mask is None else int(sum(int(mk.sum()) for mk in self._mask))
        cycles = None if self._period is None else list(self.n_cycles)
        info = [("experiments", len(self._u)), ("samples per experiment", list(self.samples)),
                ("T (min)", self._T), ("period (samples)", self._period), ("whole cycles", cycles),
                ("t0 (min)", self._t0), ("masked samples", masked),
                ("extra signals", ", ".join(f"{k} ({v[0].shape[1]})" for k, v in self._extra.items()) or None),
                ("provenance", None if self._provenance is None else json.dumps(self._provenance, sort_keys=True))]
        rows = []
        for kind, names, units, op, arrays in (("input", self._inputs, self._input_units, self._u_op, self._u),
                                               ("output", self._outputs, self._output_units, self._y_op, self._y)):
            for j, name in enumerate(names):
                x = np.concatenate([a[:, j] for a in arrays])
                x = x[np.isfinite(x)]
                stats = ([float(x.mean()), float(np.sqrt(np.mean(x * x))), float(x.min()), float(x.max())] if x.size
                         else [None] * 4)
                rows.append([name, kind, units[j], float(op[j]), *stats])
        table = h.table(["channel", "kind", "unit", "operating point", "mean", "rms", "min", "max"], rows)
        return h.fragment("crident ExperimentRecord", h.fields(info),
                          h.section("Channels (deviations from the operating point)", table))

    # --------------------------------------------------------------------------------- dict, CSV, pandas
    def _columns(self) -> list[str]:
        cols = list(self._inputs + self._outputs)
        for k, v in self._extra.items():
            cols += [f"{k}{j + 1}" for j in range(v[0].shape[1])]
        return cols

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON data: the attributes and, per experiment, ``u``, ``y`` (nested lists, masked samples
        ``None``), ``mask`` (or ``None``) and ``extra``, and ``provenance`` when the record has one; :meth:`from_dict`
        reads it back exactly."""
        exps = []
        for e in range(len(self._u)):
            exps.append({"u": to_jsonable(self._u[e]), "y": to_jsonable(self._y[e]),
                         "mask": None if self._mask is None else self._mask[e].tolist(),
                         "extra": {k: to_jsonable(v[e]) for k, v in self._extra.items()}})
        meta = to_jsonable({**self._meta(), "inputs": list(self._inputs), "outputs": list(self._outputs),
                            "input_units": list(self._input_units), "output_units": list(self._output_units)})
        if meta["provenance"] is None:  # no key: the files of a record without provenance stay as they were
            del meta["provenance"]
        return {**meta, "experiments": exps}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ExperimentRecord:
        """The record of :meth:`to_dict` (or of its JSON text read back).

        Raises
        ------
        InputError
            A missing key (named) or data that break the rules of :class:`ExperimentRecord`.
        """
        if not isinstance(d, Mapping):
            raise InputError(f"from_dict: expected a mapping, got {type(d).__name__}")
        for key in ("T", "inputs", "outputs", "experiments"):
            if key not in d:
                raise InputError(f"from_dict: the key {key!r} is missing")
        exps = d["experiments"]
        if not isinstance(exps, Sequence) or not exps:
            raise InputError("from_dict: 'experiments' must be a non-empty list")
        m, p = len(d["inputs"]), len(d["outputs"])

        def arr(v: Any, width: int) -> NDArray[np.float64]:
            a = np.array([[math.nan if x is None else x for x in row] for row in v], dtype=float)
            return a.reshape(len(v), width)

        us = [arr(x["u"], m) for x in exps]
        ys = [arr(x["y"], p) for x in exps]
        masks = [None if x.get("mask") is None else np.asarray(x["mask"], dtype=bool).reshape(-1, m + p)
                 for x in exps]
        names = list(exps[0].get("extra", {}) or {})
        extra = {k: [np.asarray(x["extra"][k], dtype=float).reshape(len(x["extra"][k]), -1) for x in exps]
                 for k in names}
        return cls(us, ys, d["T"], period=d.get("period"), inputs=d["inputs"], outputs=d["outputs"],
                   input_units=d.get("input_units"), output_units=d.get("output_units"), u_op=d.get("u_op"),
                   y_op=d.get("y_op"), t0=d.get("t0", 0.0), mask=masks if any(mk is not None for mk in masks) else None,
                   extra=extra or None, provenance=d.get("provenance"))

    def _csv_meta(self) -> dict[str, Any]:
        meta = self.to_dict()
        del meta["experiments"]
        meta["extra"] = {k: int(v[0].shape[1]) for k, v in self._extra.items()}
        meta["masked"] = self._mask is not None
        return meta

    def to_csv(self, path: str | Path) -> Path:
        """Write the record to ``path`` (atomic): a ``# crident-record {json}`` line with the attributes, then
        the header ``[experiment,]k,t_min,<inputs>,<outputs>,<extra columns>`` and one row per sample
        (numbers repr-exact, masked samples ``nan``).  :func:`read_record` reads it back exactly (the
        ``experiment`` column only when there are several)."""
        several = len(self._u) > 1
        header = (["experiment"] if several else []) + ["k", "t_min"] + self._columns()
        lines = [META_PREFIX + json.dumps(self._csv_meta(), allow_nan=False), ",".join(header)]
        for e in range(len(self._u)):
            X = np.hstack([self._u[e], self._y[e], *[v[e] for v in self._extra.values()]])
            for k in range(X.shape[0]):
                cells = ([str(e)] if several else []) + [str(k), format_number(self._t0 + k * self._T)]
                cells += [format(v, ".17g") for v in X[k].tolist()]
                lines.append(",".join(cells))
        return atomic_write_text(path, "\n".join(lines) + "\n")

    def to_pandas(self) -> Any:
        """A :class:`pandas.DataFrame`: the columns ``experiment``, ``k``, ``t_min``, the channels and the extra
        signals' columns, one row per sample; ``df.attrs["crident_record"]`` holds the attributes, so
        :meth:`from_pandas` reads it back exactly."""
        import pandas as pd

        frames = []
        for e in range(len(self._u)):
            X = np.hstack([self._u[e], self._y[e], *[v[e] for v in self._extra.values()]])
            n = X.shape[0]
            k = np.arange(n)
            data: dict[str, Any] = {"experiment": np.full(n, e, dtype=int), "k": k, "t_min": self._t0 + k * self._T}
            for j, c in enumerate(self._columns()):
                data[c] = X[:, j]
            frames.append(pd.DataFrame(data))
        df = pd.concat(frames, ignore_index=True)
        df.attrs["crident_record"] = self._csv_meta()
        return df

    @classmethod
    def from_pandas(cls, df: Any, *, inputs: Any = None, outputs: Any = None, T: float | None = None,
                    period: int | None = None, missing: str = "refuse", input_units: Any = None,
                    output_units: Any = None, u_op: Any = None, y_op: Any = None, time_column: Any = "auto",
                    time_unit: str = "min") -> ExperimentRecord:
        """A record from a :class:`pandas.DataFrame`.

        A frame of :meth:`to_pandas` is read back exactly (its ``attrs`` give every default).  Otherwise:
        ``inputs``/``outputs`` are lists of column names or counts (the first columns after the time and
        ``experiment`` columns), as in :func:`read_record`; an ``experiment`` column splits the rows into
        experiments (in order of appearance); the time comes from the time column (``time_column``, default: a
        column named as in :data:`TIME_NAMES`, else a :class:`pandas.DatetimeIndex`) or from ``T``.
        ``missing`` is the policy of :func:`read_record` for NaN samples.
        """
        import pandas as pd

        if not isinstance(df, pd.DataFrame):
            raise InputError(f"from_pandas: df must be a pandas DataFrame, got {type(df).__name__}")
        meta = df.attrs.get("crident_record")
        cols = [str(c) for c in df.columns]
        if len(set(cols)) != len(cols):
            dup = next(c for c in cols if cols.count(c) > 1)
            raise InputError(f"from_pandas: the column {dup!r} is given twice (duplicate tags)")
        groups: list[Any]
        if "experiment" in cols:
            groups = [g for _, g in df.groupby("experiment", sort=False)]
        else:
            groups = [df]
        recs = []
        for g in groups:
            values = {str(c): list(g[c]) if g[c].dtype.kind == "M" else g[c].to_numpy() for c in g.columns}
            table = _Table(source="from_pandas", header=[str(c) for c in g.columns], cells=None, values=values,
                           lines=np.arange(len(g)) + 2, units=None, meta=meta)
            if isinstance(g.index, pd.DatetimeIndex) and time_column == "auto" and not any(
                    c.lower() in TIME_NAMES for c in cols):
                table.index_seconds = np.asarray((g.index - g.index[0]).total_seconds(), dtype=float) \
                    if len(g) else np.zeros(0)
            recs.append(_build(table, inputs=inputs, outputs=outputs, T=T, period=period, missing=missing,
                               time_column=time_column, time_unit=time_unit, input_units=input_units,
                               output_units=output_units, u_op=u_op, y_op=y_op))
        out = recs[0]
        for r in recs[1:]:
            out = out.merge(r)
        return out


# ----------------------------------------------------------------------------------------- file reading
_MISSING_TEXT = {"", "bad", "nan", "na", "n/a", "#n/a", "null", "none", "?", "-", "--", "no data", "i/o timeout",
                 "shutdown", "calc failed", "bad input", "not connected", "comm fail", "scan off", "pt created"}


def _number(cell: str) -> float | None:
    try:
        return float(cell)
    except ValueError:
        return None


def _cell_value(cell: Any) -> float | None:
    """A cell (text from a file, or a frame's value) as a float, ``None`` when it is no number."""
    if isinstance(cell, str):
        return _number(cell)
    try:
        return float(cell)
    except (TypeError, ValueError):
        return None


_DATE_FORMATS = ("%m/%d/%Y %H:%M:%S", "%m/%d/%Y %H:%M", "%d-%b-%Y %H:%M:%S", "%d-%b-%y %H:%M:%S",
                 "%d-%b-%Y %H:%M:%S.%f", "%Y/%m/%d %H:%M:%S", "%d.%m.%Y %H:%M:%S")


def _fast_column(col: list[Any]) -> NDArray[np.float64] | None:
    """A column of numbers converted at once (each text cell as :func:`float` reads it), ``None`` when a cell is no
    number (the caller then reads cell by cell, naming the first bad one)."""
    try:
        if col and all(isinstance(c, str) for c in col):
            return np.array([float(c) for c in col], dtype=float)
        return np.asarray(col, dtype=float)
    except (TypeError, ValueError):
        return None


def _show(cell: Any) -> str:
    """A cell as its message shows it: text quoted, a frame's number as a plain float."""
    if isinstance(cell, str):
        return repr(cell)
    v = _cell_value(cell)
    return repr(v) if v is not None else repr(cell)


def _timestamp(cell: str) -> float | None:
    """Seconds since the epoch of an ISO (or common historian) timestamp, ``None`` when it is none.  A naive
    timestamp is taken as UTC."""
    text = cell.strip()
    if not text or _number(text) is not None:
        return None
    t: _dt.datetime | None = None
    try:
        t = _dt.datetime.fromisoformat(text.replace("Z", "+00:00"))
    except ValueError:
        for fmt in _DATE_FORMATS:
            try:
                t = _dt.datetime.strptime(text, fmt)
                break
            except ValueError:
                continue
    if t is None:
        return None
    if t.tzinfo is None:
        t = t.replace(tzinfo=_dt.UTC)
    return t.timestamp()


class _Table:
    """A table read from a file or a frame: header, raw cells (text) or values (arrays), file line numbers."""

    def __init__(self, *, source: str, header: list[str], cells: list[list[str]] | None,
                 values: dict[str, Any] | None, lines: Any, units: list[str] | None, meta: Any) -> None:
        self.source, self.header, self.cells, self.values = source, header, cells, values
        self.lines = np.asarray(lines, dtype=int)
        self.units, self.meta = units, meta
        self.index_seconds: NDArray[np.float64] | None = None

    @property
    def n(self) -> int:
        if self.cells is not None:
            return len(self.cells)
        assert self.values is not None
        return len(next(iter(self.values.values()))) if self.values else 0

    def column(self, j: int) -> list[Any]:
        if self.cells is not None:
            return [row[j] if j < len(row) else "" for row in self.cells]
        assert self.values is not None
        return list(self.values[self.header[j]])

    def where(self, i: int) -> str:
        return f"row {i + 1} (line {int(self.lines[i])})"


def _split_lines(text: str) -> tuple[dict[str, Any] | None, list[tuple[int, list[str]]]]:
    meta = None
    rows: list[tuple[int, list[str]]] = []
    raw = text.splitlines()
    body_start = 0
    for n, line in enumerate(raw):
        if line.startswith("#"):
            if line.startswith(META_PREFIX):
                try:
                    meta = json.loads(line[len(META_PREFIX):])
                except ValueError as exc:
                    raise InputError(f"line {n + 1}: the crident-record line is not valid JSON ({exc})") from exc
            body_start = n + 1
            continue
        break
    for n, cells in enumerate(csv.reader(_io.StringIO("\n".join(raw[body_start:])))):
        if not cells or all(not c.strip() for c in cells):
            continue
        rows.append((body_start + n + 1, [c.strip() for c in cells]))
    return meta, rows


def _time_values(table: _Table, j: int, unit: str) -> tuple[NDArray[np.float64], float, bool]:
    """The time column ``j``: its values in their own unit (numbers in ``unit``; timestamps in seconds after the
    first), the factor to minutes, and whether it holds timestamps.  A cell that is no time is refused naming
    the row."""
    name = table.header[j]
    col = table.column(j)
    out = np.empty(len(col))
    stamps: bool | None = None
    for i, c in enumerate(col):
        v = s = None
        if isinstance(c, str):
            v = _number(c)
            s = None if v is not None else _timestamp(c)
        elif hasattr(c, "timestamp"):
            try:
                s = float(c.timestamp())
            except (TypeError, ValueError, OverflowError):
                s = None
        else:
            v = _cell_value(c)
        if v is not None and math.isfinite(v) and stamps is not True:
            out[i], stamps = v, False
        elif s is not None and math.isfinite(s) and stamps is not False:
            out[i], stamps = s, True
        else:
            raise InputError(f"{table.source}: {table.where(i)}: the time column {name!r} holds {_show(c)}, not a "
                             + ("timestamp" if stamps else "number" if stamps is False else "time"))
    if stamps:
        return out - out[0], 1.0 / 60.0, True
    if unit not in TIME_UNITS:
        raise InputError(f"time_unit must be one of {', '.join(TIME_UNITS)}, got {unit!r}")
    return out, TIME_UNITS[unit], False


def _sampling_time(t: NDArray[np.float64], factor: float, name: str, table: _Table, T: float | None) -> float:
    """``T`` (min) from the whole time column ``t`` (in its own unit, ``factor`` to minutes), see the module
    notes: a step ``c`` for which ``t[0] + k c`` is the column exactly is preferred (tried: the first step, the
    mean step and the mean step to 15 and 12 significant digits), else the mean step."""
    N = t.size
    if N < 2:
        if T is None:
            raise InputError(f"{table.source}: the time column {name!r} has {N} row(s), too few for a sampling time; "
                             f"give T=")
        return T
    d = np.diff(t)
    if np.all(d == 0):
        raise InputError(f"{table.source}: the time column {name!r} is constant ({float(t[0])!r} on every row): "
                         f"it gives no sampling time")
    step = (t[-1] - t[0]) / (N - 1)
    ref = float(np.median(d))
    bad = np.flatnonzero(~(np.abs(d - ref) <= 1e-6 * abs(ref)) | (d <= 0))
    if ref <= 0 or bad.size:
        i = int(bad[0]) + 1 if bad.size else 1
        raise InputError(f"{table.source}: the time column {name!r} is not uniform: {table.where(i)} is "
                         f"{float(d[i - 1] * factor)!r} min after the row before, the column's median step is "
                         f"{float(ref * factor)!r} min")
    k = np.arange(N, dtype=float)
    found = step
    for c in (d[0], step, float(f"{step:.15g}"), float(f"{step:.12g}")):
        if c > 0 and np.array_equal(t[0] + k * c, t):
            found = c
            break
    found = found * factor if factor != 1.0 else found
    if T is not None:
        if not math.isclose(T, found, rel_tol=1e-6):
            raise InputError(f"T = {T!r} disagrees with the time column {name!r} of {table.source}, whose step is "
                             f"{found!r} min")
        return T
    return found


def _resolve(what: str, sel: Any, available: list[str], taken: set[str], source: str) -> list[str]:
    if isinstance(sel, bool):
        raise InputError(f"{what} must be a list of tag names or a count, got {sel!r}")
    if isinstance(sel, numbers.Integral):
        n = int(sel)
        free = [c for c in available if c not in taken]
        if n < 0 or n > len(free):
            raise InputError(f"{what} = {n}: {source} has {len(free)} value column(s) left for it ({free})")
        return free[:n]
    if isinstance(sel, str):
        sel = [sel]
    out = []
    for s in sel:
        s = str(s)
        if s not in available:
            raise InputError(f"{what}: {source} has no tag {s!r} (its tags are {available})")
        if s in taken or s in out:
            raise InputError(f"{what}: the tag {s!r} is selected twice")
        out.append(s)
    return out


_SIGNAL_COLUMN = re.compile(r"^([A-Za-z_][\w.]*?)(\d+)$")


def _build(table: _Table, *, inputs: Any, outputs: Any, T: float | None, period: int | None, missing: str,
           time_column: Any, time_unit: str, input_units: Any = None, output_units: Any = None, u_op: Any = None,
           y_op: Any = None) -> ExperimentRecord:
    if missing not in MISSING_POLICIES:
        raise InputError(f"missing must be one of {', '.join(MISSING_POLICIES)}, got {missing!r}")
    if T is not None:
        T = require_finite("T", T, positive=True)
    header = table.header
    meta = table.meta if isinstance(table.meta, Mapping) else None
    lower = [h.lower() for h in header]
    # the time column
    if time_column is None:
        tj = None
    elif time_column == "auto":
        tj = next((lower.index(n) for n in TIME_NAMES if n in lower), None)
        if tj is None and header and "k" not in lower and table.n and table.cells is not None and \
                _timestamp(table.column(0)[0]) is not None:
            tj = 0
    else:
        if str(time_column) not in header:
            raise InputError(f"time_column: {table.source} has no column {time_column!r} (its columns are {header})")
        tj = header.index(str(time_column))
    kj = lower.index("k") if "k" in lower else None
    skip_cols = {"experiment"} | {header[j] for j in (tj, kj) if j is not None}
    available = [h for h in header if h not in skip_cols]
    # the channels
    signals_csv = False
    if meta is not None and inputs is None and outputs is None:
        ins, outs = list(meta.get("inputs", [])), list(meta.get("outputs", []))
        for c in ins + outs:
            if c not in available:
                raise InputError(f"{table.source}: the crident-record line names the channel {c!r}, which no column "
                                 f"holds")
    elif inputs is None and outputs is None:
        groups: dict[str, list[str]] = {}
        for h in available:  # columns that are no <signal><channel> are left out
            mt = _SIGNAL_COLUMN.match(h)
            if mt is not None:
                groups.setdefault(mt.group(1), []).append(h)
        if "u" not in groups:
            raise InputError(f"inputs: {table.source} has no u1.. columns; name the input tags (or give their count) "
                             f"with inputs= (its columns are {available})")
        signals_csv = True
        ins, outs = groups.pop("u"), groups.pop("y", [])
    else:
        if inputs is None:
            raise InputError(f"inputs: give the input tags (names or a count) of {table.source} together with outputs=")
        ins = _resolve("inputs", inputs, available, set(), table.source)
        if outputs is None:
            outs = [c for c in available if c not in ins]
        else:
            outs = _resolve("outputs", outputs, available, set(ins), table.source)
    # the time
    t, factor, stamps = None, 1.0, False
    if tj is not None:
        t, factor, stamps = _time_values(table, tj, time_unit if header[tj].lower() != "t_min" else "min")
    elif table.index_seconds is not None:
        t, factor, stamps = table.index_seconds, 1.0 / 60.0, True
    if meta is not None and T is None:
        T = float(meta["T"])
    if t is not None:
        T = _sampling_time(t, factor, header[tj] if tj is not None else "index", table, T)
    elif kj is not None:
        kk = _fast_column(table.column(kj)) if table.n else np.zeros(0)
        if kk is None or not np.all(np.isfinite(kk)):
            raise InputError(f"{table.source}: the sample column 'k' must hold numbers only")
        if kk.size > 1 and not np.all(np.diff(kk) == 1):
            i = int(np.flatnonzero(np.diff(kk) != 1)[0]) + 1
            raise InputError(f"{table.source}: the sample column 'k' must count up by 1: {table.where(i)} breaks it")
        T = 1.0 if T is None else T
    elif T is None:
        T = 1.0
    # the values
    chosen = ins + outs
    X = np.empty((table.n, len(chosen)))
    mask = np.zeros(X.shape, dtype=bool)
    allow_nan = missing == "mask" or bool(meta and meta.get("masked"))
    for c, name in enumerate(chosen):
        col = table.column(header.index(name))
        fast = _fast_column(col)
        if fast is not None and np.all(np.isfinite(fast)):
            X[:, c] = fast
            continue
        for i, cell in enumerate(col):
            v = _cell_value(cell)
            if v is None or not math.isfinite(v):
                if not allow_nan:
                    raise InputError(f"{table.source}: {table.where(i)}, tag {name!r}: {_show(cell)} is not a finite "
                                     f"number (a missing or BAD sample); missing='mask' keeps it masked")
                mask[i, c] = True
                X[i, c] = np.nan
            else:
                X[i, c] = v
    m = len(ins)
    extra = None
    if signals_csv and groups:
        extra = {g: np.column_stack([_column_values(table, header.index(h)) for h in hs]) for g, hs in groups.items()}
    units = table.units
    if meta is not None and inputs is None and outputs is None:
        iu, ou = meta.get("input_units"), meta.get("output_units")
        uo, yo, t0 = meta.get("u_op"), meta.get("y_op"), float(meta.get("t0", 0.0))
        per = meta.get("period")
        if period is not None and per is not None and int(period) != int(per):
            raise InputError(f"period = {period} disagrees with the period {per} of {table.source}")
        period = period if period is not None else per
        if meta.get("extra"):
            extra = {}
            for g, width in meta["extra"].items():
                extra[g] = np.column_stack([_column_values(table, header.index(f"{g}{j + 1}"))
                                            for j in range(int(width))])
    else:
        iu = [units[header.index(c)] if units else None for c in ins]
        ou = [units[header.index(c)] if units else None for c in outs]
        uo = yo = None
        t0 = float(t[0]) * factor if t is not None and t.size and not stamps else 0.0
    iu = input_units if input_units is not None else iu
    ou = output_units if output_units is not None else ou
    if u_op is not None:
        uo = as_float_array("u_op", u_op, shape=(m,))
        X[:, :m] -= uo
    if y_op is not None:
        yo = as_float_array("y_op", y_op, shape=(len(outs),))
        X[:, m:] -= yo
    prov = meta.get("provenance") if meta is not None else None
    return ExperimentRecord(X[:, :m], X[:, m:], T, period=period, inputs=ins, outputs=outs, input_units=iu,
                            output_units=ou, u_op=uo, y_op=yo, t0=t0, mask=[mask] if mask.any() else None,
                            extra=extra, provenance=prov)


def _column_values(table: _Table, j: int) -> NDArray[np.float64]:
    """Column ``j`` of ``table`` as finite floats (the extra signals of a ``signals.csv``)."""
    out = np.empty(table.n)
    for i, cell in enumerate(table.column(j)):
        v = _cell_value(cell)
        if v is None or not math.isfinite(v):
            raise InputError(f"{table.source}: {table.where(i)}, column {table.header[j]!r}: {_show(cell)} is not "
                             f"a finite number")
        out[i] = v
    return out


def read_record(path: str | Path, *, inputs: Any = None, outputs: Any = None, T: float | None = None,
                period: int | None = None, missing: str = "refuse", units_row: Any = "auto",
                time_column: Any = "auto", time_unit: str = "min", input_units: Any = None,
                output_units: Any = None, u_op: Any = None, y_op: Any = None) -> ExperimentRecord:
    """Read a record from a CSV file: crident's ``signals.csv``, a :meth:`ExperimentRecord.to_csv` file or a
    plant historian export (see the module notes).

    Parameters
    ----------
    path : str or Path
        The file.
    inputs, outputs : list of str or int, optional
        Tag names, or counts (the first value columns after the time column; ``outputs`` counts the columns
        after the inputs).  Default: the ``u*`` columns and the ``y*`` columns of a ``signals.csv``, or the
        channels of a ``to_csv`` file; with ``inputs`` alone the outputs are all the other value columns.
    T : float, optional
        Sampling time (min).  With a time column it must agree with it (to ``1e-6``) and is then used as
        given; without one it is required for a single-row file, else defaults to 1.0.
    period : int, optional
        The period in samples.
    missing : {"refuse", "mask"}
        A sample that is not a finite number (empty, ``BAD``, ``NaN``, any text): refused naming the row,
        the line and the tag, or kept as NaN and marked in ``mask``.  A ``to_csv`` file of a masked record
        keeps its mask.
    units_row : {"auto", True, False}
        Whether the row below the header holds units.  ``"auto"``: it does when its time cell is no time and
        every value cell is text that is not a missing marker or empty.
    time_column : "auto", str or None
        The time column: by default a column named as in :data:`TIME_NAMES` (``t_min`` of a
        ``signals.csv``), else the first column when it holds timestamps; ``None`` for none.
    time_unit : {"min", "s", "h", "ms"}
        Unit of a numeric time column other than ``t_min`` (timestamps are converted to minutes).
    input_units, output_units : list, optional
        Units overriding the units row.
    u_op, y_op : array_like, optional
        An operating point subtracted from the values read (the record holds deviations).

    Returns
    -------
    ExperimentRecord
        One experiment; ``t0`` the first time (min) of a numeric time column.

    Raises
    ------
    InputError
        An unreadable file, duplicate tags, an unknown tag, a missing or BAD sample under
        ``missing="refuse"``, a time column that is not uniform (the row named) or constant (the column
        named), a ``T`` that disagrees with it.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise InputError(f"{path}: cannot read the file ({exc.strerror})") from exc
    source = str(path)
    meta, rows = _split_lines(text)
    if not rows:
        raise InputError(f"{source}: the file holds no header")
    header_line, header = rows[0]
    body = rows[1:]
    while header and not header[-1] and all(len(r) < len(header) or not r[len(header) - 1] for _, r in body):
        header = header[:-1]
    header = [h if h else f"column{j + 1}" for j, h in enumerate(header)]
    seen: dict[str, int] = {}
    for j, h in enumerate(header):
        if h in seen:
            raise InputError(f"{source}: the tag {h!r} heads columns {seen[h] + 1} and {j + 1} (duplicate tags)")
        seen[h] = j
    for line, r in body:
        if len(r) > len(header) and any(c for c in r[len(header):]):
            raise InputError(f"{source}: line {line} has {len(r)} cells, the header {len(header)}")
    units = None
    if body and units_row not in (False, None):
        if units_row not in ("auto", True):
            raise InputError(f"units_row must be 'auto', True or False, got {units_row!r}")
        first = body[0][1] + [""] * max(0, len(header) - len(body[0][1]))
        lower = [h.lower() for h in header]
        tjs = [lower.index(n) for n in TIME_NAMES if n in lower]
        tcol = tjs[0] if tjs else (0 if _timestamp(first[0]) is not None else None)
        if time_column not in ("auto", None) and str(time_column) in header:
            tcol = header.index(str(time_column))
        vals = [c for j, c in enumerate(first[:len(header)]) if j != tcol and lower[j] not in ("k", "experiment")]
        is_units = units_row is True or (
            (tcol is None or (_number(first[tcol]) is None and _timestamp(first[tcol]) is None))
            and all(_number(c) is None for c in vals)
            and any(c.lower() not in _MISSING_TEXT for c in vals))
        if is_units:
            units = [c if c else None for c in first[:len(header)]]
            body = body[1:]
    if not body:
        raise InputError(f"{source}: the file holds no data row")
    table = _Table(source=source, header=header, cells=[r for _, r in body], values=None,
                   lines=[line for line, _ in body], units=units, meta=meta)
    if meta is not None and "experiment" in header:
        ej = header.index("experiment")
        col = table.column(ej)
        recs = []
        start = 0
        for i in range(1, len(col) + 1):
            if i == len(col) or col[i] != col[start]:
                part = _Table(source=source, header=header, cells=table.cells[start:i] if table.cells else None,
                              values=None, lines=table.lines[start:i], units=units, meta=meta)
                recs.append(_build(part, inputs=inputs, outputs=outputs, T=T, period=period, missing=missing,
                                   time_column=time_column, time_unit=time_unit, input_units=input_units,
                                   output_units=output_units, u_op=u_op, y_op=y_op))
                start = i
        out = recs[0]
        for r in recs[1:]:
            out = out.merge(r)
        return out
    return _build(table, inputs=inputs, outputs=outputs, T=T, period=period, missing=missing,
                  time_column=time_column, time_unit=time_unit, input_units=input_units, output_units=output_units,
                  u_op=u_op, y_op=y_op)


def read_records(paths: Sequence[str | Path], **kw: Any) -> ExperimentRecord:
    """Several files (:func:`read_record` with the same keywords) as one record with one experiment per file
    (:meth:`ExperimentRecord.merge`; the files must agree in channels, ``T`` and period)."""
    if isinstance(paths, (str, Path)):
        paths = [paths]
    paths = list(paths)
    if not paths:
        raise InputError("paths: give at least one file")
    out = read_record(paths[0], **kw)
    for p in paths[1:]:
        out = out.merge(read_record(p, **kw))
    return out
