"""Size limits and shared argument checks of the signal layer.

One limit is shared by every part of :mod:`crident.signals` that makes or plans a period of samples --
the layouts, the PRBS generator and the design guidelines -- so that a design the guideline returns is
always one the generators accept:

* :data:`NS_MAX` -- the largest supported period, ``2**31`` samples (int32 indexing of a period, and
  ``8 * 2**31`` bytes = 16 GiB for one channel of float64 samples).
* :data:`MEMORY_BUDGET` -- the default memory budget of one generated signal, 2 GiB.  A generator
  estimates the bytes it will allocate with :func:`estimate_bytes` *before* allocating and refuses
  (an :class:`~crident.errors.InputError` that states the estimate) when it exceeds the budget.  The
  budget is a machine resource, not a design rule: pass ``budget=`` to the generator, or set the
  environment variable ``CRIDENT_MEMORY_BUDGET`` (bytes) to change the default.
"""

from __future__ import annotations

import datetime as _dt
import math
import os
from typing import Any

import numpy as np

from crident.errors import InputError, require_finite
from crident.errors import require_int as _require_int

NS_MAX = 2**31
"""Largest supported period in samples (shared by layouts, PRBS and guidelines)."""

MEMORY_BUDGET = 2 * 1024**3
"""Default memory budget of one generated signal, bytes (2 GiB); see :func:`memory_budget`."""


def memory_budget(budget: Any = None) -> int:
    """The memory budget in bytes: ``budget`` if given, else ``$CRIDENT_MEMORY_BUDGET``, else
    :data:`MEMORY_BUDGET`.

    Parameters
    ----------
    budget : int, optional
        Explicit budget in bytes, ``> 0``.

    Returns
    -------
    int
        Budget in bytes.
    """
    if budget is None:
        env = os.environ.get("CRIDENT_MEMORY_BUDGET")
        if env is None:
            return MEMORY_BUDGET
        try:
            budget = float(env)
        except ValueError as exc:
            raise InputError(f"CRIDENT_MEMORY_BUDGET must be a number of bytes, got {env!r}") from exc
        name = "CRIDENT_MEMORY_BUDGET"
    else:
        name = "budget"
    return int(require_finite(name, budget, positive=True))


def estimate_bytes(Ns: int, channels: int = 1, *, work_rows: int = 0, itemsize: int = 8) -> int:
    """Estimated peak bytes of one period of ``channels`` signals of ``Ns`` samples.

    Parameters
    ----------
    Ns : int
        Samples per period.
    channels : int, optional
        Number of channels (output columns).
    work_rows : int, optional
        Additional full-length float work arrays the generator holds at its peak (e.g. a base channel
        and its rolled copy).
    itemsize : int, optional
        Bytes per sample (8 for float64).

    Returns
    -------
    int
        ``Ns * (channels + work_rows) * itemsize`` bytes.
    """
    return int(Ns) * (int(channels) + int(work_rows)) * int(itemsize)


def check_budget(what: str, nbytes: int, budget: Any = None) -> None:
    """Refuse an allocation of ``nbytes`` above the budget with an :class:`InputError` stating both."""
    limit = memory_budget(budget)
    if nbytes > limit:
        raise InputError(
            f"{what} would need about {format_bytes(nbytes)} ({nbytes} bytes), more than the memory budget "
            f"of {format_bytes(limit)}; reduce the size, or raise the budget (budget=..., or the environment "
            f"variable CRIDENT_MEMORY_BUDGET in bytes)"
        )


def format_bytes(n: float) -> str:
    """``n`` bytes as a short human-readable string (binary units)."""
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if abs(n) < 1024 or unit == "PiB":
            return f"{n:.3g} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1024
    return f"{n:.3g} PiB"  # pragma: no cover


def check_Ns_limit(name: str, Ns: float, rule: str = "") -> None:
    """Refuse a period above :data:`NS_MAX` with a message naming ``name`` and the rule."""
    if not Ns <= NS_MAX:
        why = f" ({rule})" if rule else ""
        raise InputError(f"{name}: Ns = {float(Ns):.6g}{why} exceeds the largest supported period "
                         f"2**31 = {NS_MAX} samples (crident.signals.limits.NS_MAX)")


def require_int(name: str, value: Any, minimum: int | None = None, maximum: int | None = None,
                what: str = "") -> int:
    """``value`` as an ``int``; an :class:`InputError` naming ``name`` unless it is an integer (an
    integral float such as ``4.0`` is accepted; ``bool``, NaN, inf, ``1.5`` and strings are not)
    within ``minimum .. maximum``: :func:`crident.errors.require_int` in the signal layer's wording
    (``name must be an integer, got 1.5``; ``name must be >= 1, got 0``)."""
    return _require_int(name, value, minimum, maximum, what=what, integral_float=True, short_range=True)


def check_seed(seed: Any, name: str = "seed") -> int | None:
    """A seed for :func:`numpy.random.default_rng`: ``None`` or an integer ``>= 0`` (``bool``,
    ``1.5``, ``-1``, a datetime are refused with an :class:`InputError` naming ``seed``)."""
    if seed is None:
        return None
    if isinstance(seed, _dt.date | _dt.time | _dt.timedelta):
        raise InputError(f"{name} must be an integer >= 0 (or None), got {seed!r}")
    return require_int(name, seed, 0, what="random seed, an integer >= 0")


def finite_array(name: str, value: Any, shape: tuple[int, ...] | None = None) -> np.ndarray:
    """``value`` as a float array, refused with an :class:`InputError` naming ``name`` when it is not
    numeric, not finite, or (when given) not of ``shape`` after flattening to it."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name} must be an array of numbers, got {value!r}") from exc
    if shape is not None:
        if a.size != math.prod(shape):
            raise InputError(f"{name} must have shape {shape}, got {a.shape}")
        a = a.reshape(shape)
    if not np.all(np.isfinite(a)):
        bad = np.flatnonzero(~np.isfinite(a.reshape(-1)))
        raise InputError(f"{name} must be finite, got a non-finite value at flat index {int(bad[0])}")
    return a
