"""The library's own exception types.

:class:`InputError` is raised for every condition a user can cause with a bad argument, spec key or file:
its message names the parameter and the rule it breaks.  It subclasses :class:`ValueError`, so code that
catches ``ValueError`` keeps working.  The command line maps exactly these errors to exit code 2; any
other exception is a bug in crident and shows as one (a traceback, exit code 1).

The checks every layer shares live here too: :func:`require_finite` for a number, :func:`require_int` for an
integer (bools and non-integers refused, a range), :func:`require_choice` for one of a set of values,
:func:`require_bool` for a flag, :func:`require_fraction` for a probability or level in ``(0, 1)``,
:func:`as_float_array` for an array (its rules: numeric and real, a number of dimensions, an exact shape, a
number of columns, at least so many rows or columns, finite entries), :func:`as_signal` for a signal of
samples ``(N, channels)`` and :func:`as_record` for an input/output record (two signals of the same length).
This module imports nothing of crident, so plants, signals, formulations and frequency can all use it.

:class:`SolveFailed` marks a solve that did not produce a usable result (a failed or interrupted backend
run) where the caller asked for one.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Sequence
from numbers import Integral, Real
from typing import Any

import numpy as np
from numpy.typing import NDArray


class InputError(ValueError):
    """A bad input: the message names the parameter and the rule it breaks."""


class SolveFailed(RuntimeError):
    """A solve ended without a usable result; the message carries the backend's status."""


def require_finite(name: str, value: float, *, positive: bool = False, nonnegative: bool = False) -> float:
    """``value`` as a float, refused with an :class:`InputError` naming ``name`` when it is not a finite
    number (or not ``> 0`` / ``>= 0`` when asked)."""
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a number, got {value!r}") from exc
    if isinstance(value, bool):
        raise InputError(f"{name} must be a number, got {value!r}")
    if v != v or v in (float("inf"), float("-inf")):
        raise InputError(f"{name} must be finite, got {value!r}")
    if positive and not v > 0:
        raise InputError(f"{name} must be > 0, got {value!r}")
    if nonnegative and not v >= 0:
        raise InputError(f"{name} must be >= 0, got {value!r}")
    return v


def _int_rule(low: int | None, high: int | None) -> str:
    if low is not None and high is not None:
        return f" in {low}..{high}"
    if low is not None:
        return f" >= {low}"
    return f" <= {high}" if high is not None else ""


def require_int(name: str, value: Any, low: int | None = None, high: int | None = None, *, what: str = "",
                integral_float: bool = False, optional: bool = False, short_range: bool = False) -> Any:
    """``value`` as an ``int``, refused with an :class:`InputError` naming ``name`` unless it is an integer
    within ``low .. high`` (both inclusive, each optional).

    ``bool`` (and ``numpy.bool_``), strings, NaN, inf and fractional numbers are refused; numpy integers are
    accepted.

    Parameters
    ----------
    name : str
        The parameter, as the user knows it (``"starts"``, ``"--seeds:"``).
    value : Any
        What the user gave.
    low, high : int, optional
        Inclusive bounds.
    what : str, optional
        What the number counts; the messages then name ``"name (what)"``.
    integral_float : bool, optional
        Accept an integral float such as ``4.0`` (default: only ``int`` and numpy integers).
    optional : bool, optional
        Accept ``None`` (returned as it is); the message then says ``must be None or an integer``.
    short_range : bool, optional
        Say a range failure apart from a type failure: ``name must be an integer, got 1.5`` and ``name must
        be >= 1, got 0`` (the signal layer's wording).  Default: one message, ``name must be an integer >= 1,
        got 0``, for both.

    Returns
    -------
    int or None
        The integer (``None`` only when ``optional``).
    """
    if type(value) is int and (low is None or value >= low) and (high is None or value <= high):
        return value  # the common case, without building the messages
    if optional and value is None:
        return None
    label = f"{name} ({what})" if what else name
    rule = _int_rule(low, high)
    either = "None or " if optional else ""
    whole = f"{label} must be {either}an integer{rule}, got {value!r}"
    if isinstance(value, bool | np.bool_) or not isinstance(value, Integral | Real):
        raise InputError(f"{label} must be {either}an integer, got {value!r}" if short_range else whole)
    if not isinstance(value, Integral):
        v = float(value)
        if not integral_float or not math.isfinite(v) or v != math.floor(v):
            raise InputError(f"{label} must be {either}an integer, got {value!r}" if short_range else whole)
    iv = int(value)
    if (low is not None and iv < low) or (high is not None and iv > high):
        if not short_range:
            raise InputError(whole)
        side = f">= {low}" if low is not None and iv < low else f"<= {high}"
        raise InputError(f"{label} must be {side}, got {iv}")
    return iv


def require_choice(name: str, value: Any, choices: Collection[Any], *, joined: bool = False) -> Any:
    """``value`` when it is one of ``choices``, else an :class:`InputError`: ``name must be one of <choices>,
    got <value>`` (``choices`` shown as given, or ``a, b, c`` with ``joined``).  A ``bool`` matches only a bool
    (``True`` is not the choice ``1``)."""
    try:
        ok = any(value == c and isinstance(value, bool) == isinstance(c, bool) for c in choices)
    except (TypeError, ValueError):  # e.g. an array compared with a string
        ok = False
    if not ok:
        shown = ", ".join(map(str, choices)) if joined else choices
        raise InputError(f"{name} must be one of {shown}, got {value!r}")
    return value


def require_bool(name: str, value: Any) -> bool:
    """``value`` as a ``bool`` when it is ``True`` or ``False`` (``numpy.bool_`` too), else an
    :class:`InputError` ``name must be True or False`` (``1``, ``"yes"`` and ``None`` are refused)."""
    if not isinstance(value, bool | np.bool_):
        raise InputError(f"{name} must be True or False, got {value!r}")
    return bool(value)


def require_fraction(name: str, value: Any, *, low_open: bool = True, high_open: bool = True) -> float:
    """``value`` as a float in ``(0, 1)`` (a probability, a confidence level, a forgetting factor), else an
    :class:`InputError` naming ``name`` and the interval; ``low_open=False`` / ``high_open=False`` admit
    ``0`` / ``1``."""
    v = require_finite(name, value)
    interval = f"{'(' if low_open else '['}0, 1{')' if high_open else ']'}"
    if not ((v > 0.0 if low_open else v >= 0.0) and (v < 1.0 if high_open else v <= 1.0)):
        raise InputError(f"{name} must be in {interval}, got {value!r}")
    return v


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


def _render_shape(shape: Sequence[int | None]) -> str:
    parts = ["any" if s is None else str(int(s)) for s in shape]
    return "(" + ", ".join(parts) + ("," if len(parts) == 1 else "") + ")"


def as_float_array(name: str, value: Any, *, ndim: int | None = None, shape: Sequence[int | None] | None = None,
                   columns: int | None = None, min_rows: int = 0, min_columns: int = 0, finite: bool = True,
                   column: bool = False, layout: str | None = None,
                   axes: tuple[str, str] | None = None) -> NDArray[np.float64]:
    """``value`` as a float ndarray, refused with an :class:`InputError` that names ``name`` and the rule.

    The rules are checked in this order; each is skipped when its argument is left at the default.

    1. numeric: ``value`` converts to a float array (a ragged list, a string or an object that is not a number
       does not) and is real (a complex array with a nonzero imaginary part is refused);
    2. ``column``: a 1-D array is taken as one column, ``(N,) -> (N, 1)`` (before the dimension rule);
    3. ``ndim``: the number of dimensions;
    4. ``shape``: the exact shape, ``None`` for any length on that axis; an empty ``value`` is reshaped to a
       ``shape`` that has no ``None`` and a zero in it (e.g. ``[]`` to ``(0, 0)`` for a static controller's
       ``A``; an array without entries has nothing that could mismatch);
    5. ``columns``: the length of the last axis (the channels of a signal);
    6. ``min_rows``, ``min_columns``: at least so many entries on the first / last axis;
    7. ``finite``: no NaN or inf; the message names the first bad entry and counts all of them.

    Parameters
    ----------
    name : str
        The parameter, as the caller's user knows it (``"u"``, ``"LinearController.A"``).
    value : array_like
        What the user gave.
    ndim, shape, columns, min_rows, min_columns, finite, column
        The rules above.
    layout : str, optional
        How the expected shape reads in a message, e.g. ``"(N, channels)"``: the dimension and shape rules
        then say ``name must have shape (N, channels)``.
    axes : tuple of str, optional
        Names of the two axes of a 2-D array, e.g. ``("sample", "channel")``: the finite rule then says
        ``name must hold finite samples: sample 17 of channel 2 is nan`` (the first axis counted from 0 as
        an index, the second from 1 as the channels ``u1, u2, ...`` are named).

    Returns
    -------
    ndarray of float64
        A new array when a conversion or reshape was needed, else ``value`` itself (do not write into it).

    Raises
    ------
    InputError
        The first rule broken, in the order above.
    """
    expected = layout or (_render_shape(shape) if shape is not None else "")
    of = f" of shape {expected}" if expected else ""
    try:
        raw = np.asarray(value)
        bad_complex = np.iscomplexobj(raw) and bool(np.any(raw.imag != 0))
        a = np.asarray(raw.real if np.iscomplexobj(raw) else raw, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be a numeric array{of}, got {type(value).__name__}") from exc
    if bad_complex:
        raise InputError(f"{name} must be real, got complex values")
    if column and a.ndim == 1:
        a = a[:, None]
    if ndim is not None and a.ndim != ndim:
        if layout:
            raise InputError(f"{name} must have shape {layout}, got {raw.shape}")
        raise InputError(f"{name} must be a {ndim}-D array, got shape {raw.shape}")
    if shape is not None:
        want = tuple(shape)
        if a.size == 0 and None not in want and 0 in want:
            a = a.reshape(want)
        if a.ndim != len(want) or any(w is not None and int(w) != s for w, s in zip(want, a.shape, strict=True)):
            raise InputError(f"{name} must have shape {layout or _render_shape(want)}, got {a.shape}")
    if columns is not None and (a.ndim < 1 or a.shape[-1] != columns):
        raise InputError(f"{name} must have {_plural(int(columns), 'column')}, got shape {a.shape}")
    like = f" (shape {layout})" if layout else ""
    if min_rows and (a.ndim < 1 or a.shape[0] < min_rows):
        raise InputError(f"{name} must have at least {_plural(int(min_rows), 'row')}{like}, got shape {a.shape}")
    if min_columns and (a.ndim < 1 or a.shape[-1] < min_columns):
        raise InputError(f"{name} must have at least {_plural(int(min_columns), 'column')}{like}, got shape {a.shape}")
    if finite:
        bad = ~np.isfinite(a)
        if bad.any():
            where = tuple(int(i) for i in np.argwhere(bad)[0])
            n_bad = int(bad.sum())
            v = float(a[where])
            if axes is not None and a.ndim == 2:
                what = axes[0] + "s"
                raise InputError(f"{name} must hold finite {what}: {axes[0]} {where[0]} of {axes[1]} {where[1] + 1} "
                                 f"is {v!r} ({n_bad} non-finite {what} in all)")
            at = f"{name}[{', '.join(map(str, where))}]" if where else name
            raise InputError(f"{name} must contain only finite values (no NaN or inf): {at} is {v!r} "
                             f"({n_bad} of {a.size} not finite)")
    return a


def as_signal(name: str, value: Any, channels: int | None = None, **rules: Any) -> NDArray[np.float64]:
    """A record of samples as a float array of shape ``(N, channels)``: :func:`as_float_array` with the
    signal convention (a 1-D array is one channel, 2-D required, ``channels`` columns when given).

    Parameters
    ----------
    name : str
        The parameter (``"u"``, ``"y0"``).
    value : array_like, shape (N,) or (N, channels)
        The samples, one row per sampling instant.
    channels : int, optional
        The number of columns required.
    **rules
        Further rules of :func:`as_float_array` (``min_rows``, ``finite``, ``axes``, ...).

    Returns
    -------
    ndarray, shape (N, channels)
    """
    return as_float_array(name, value, ndim=2, column=True, columns=channels, layout="(N, channels)", **rules)


def as_record(u: Any, y: Any, inputs: int | None = None, outputs: int | None = None, *, name: str = "",
              **rules: Any) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """An input/output record: ``u`` and ``y`` as signals (:func:`as_signal`) with the same number of samples.

    Parameters
    ----------
    u : array_like, shape (N, m)
        Inputs.
    y : array_like, shape (N, p)
        Outputs.
    inputs, outputs : int, optional
        ``m`` and ``p`` when required.
    name : str, optional
        The record's name; the messages then start with ``"name: "`` (``"record: u must ..."``).
    **rules
        Further rules of :func:`as_float_array` for both signals.

    Returns
    -------
    u : ndarray, shape (N, m)
    y : ndarray, shape (N, p)
    """
    pre = f"{name}: " if name else ""
    u_arr = as_signal(f"{pre}u", u, inputs, **rules)
    y_arr = as_signal(f"{pre}y", y, outputs, **rules)
    if u_arr.shape[0] != y_arr.shape[0]:
        raise InputError(f"{pre}u and y must have the same number of samples N, got {u_arr.shape[0]} and "
                         f"{y_arr.shape[0]}")
    return u_arr, y_arr
