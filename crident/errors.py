"""The library's own exception types.

:class:`InputError` is raised for every condition a user can cause with a bad argument, spec key or file:
its message names the parameter and the rule it breaks.  It subclasses :class:`ValueError`, so code that
catches ``ValueError`` keeps working.  The command line maps exactly these errors to exit code 2; any
other exception is a bug in crident and shows as one (a traceback, exit code 1).

:class:`SolveFailed` marks a solve that did not produce a usable result (a failed or interrupted backend
run) where the caller asked for one.
"""

from __future__ import annotations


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
