"""The solver-side cache of compiled problems.

Compiled problems (CasADi ``nlpsol`` objects, the Pyomo ``.nl`` round trip, Pólya's stacked layout,
the lp formulations of ``polya-ipopt``) belong to the solvers, not to the formulation: they live in a
:class:`weakref.WeakKeyDictionary` from the formulation object to ``{key: compiled}``, so they go
away with the formulation, and the key holds ``formulation.fingerprint()`` (the blocks' descriptions and
content digests), so a model changed after a solve (a limit block appended, a weight parameter updated, a
controller's gain array changed in place, a ``Recursion``'s function swapped) is compiled again instead of
reusing the old problem.

The cache is per process: a worker of a parallel multistart (``solve(..., workers=2)``) compiles
its own copy once.
"""

from __future__ import annotations

import threading
import time
import weakref
from collections.abc import Callable, Hashable
from typing import Any, TypeVar

T = TypeVar("T")

_STORE: weakref.WeakKeyDictionary[Any, dict[Hashable, Any]] = weakref.WeakKeyDictionary()
_LOCK = threading.RLock()


def options_key(options: dict[str, Any] | None) -> str:
    """A hashable, order-independent text of an option set (``repr`` of the sorted items)."""
    return repr(sorted((options or {}).items()))


def compiled(formulation: Any, backend: str, options: dict[str, Any] | None, build: Callable[[], T],
             extra: Hashable = ()) -> tuple[T, float]:
    """The compiled problem of ``formulation`` for ``backend`` and ``options``, built on first use.

    Parameters
    ----------
    formulation : Formulation
        The model (held weakly).
    backend : str
        Name of what is compiled (``"ipopt"``, ``"pyomo"``, ``"polya-stacked"`` ...).
    options : dict or None
        The options the compiled object depends on.
    build : callable
        ``build() -> compiled``, called when the key ``(formulation.fingerprint(), backend,
        options, extra)`` is not cached.
    extra : hashable, optional
        Any further part of the key (for example the ``(p, reference)`` of an lp problem).

    Returns
    -------
    compiled : object
        The cached or freshly built object.
    seconds : float
        Wall time spent building it in this call (0.0 on a cache hit).

    Notes
    -----
    Entries of the same formulation under an older fingerprint are dropped when a new fingerprint
    is seen: the model has changed, the old problems are stale.
    """
    fp = formulation.fingerprint()
    key = (fp, backend, options_key(options), extra)
    with _LOCK:
        entries = _STORE.get(formulation)
        if entries is None:
            entries = {}
            _STORE[formulation] = entries
        if key in entries:
            return entries[key], 0.0
        for k in [k for k in entries if k[0] != fp]:
            del entries[k]
    t0 = time.perf_counter()
    obj = build()
    secs = time.perf_counter() - t0
    with _LOCK:
        entries[key] = obj
    return obj, secs


def entries(formulation: Any) -> dict[Hashable, Any]:
    """A copy of the cached ``{key: compiled}`` of ``formulation`` (empty when none)."""
    with _LOCK:
        return dict(_STORE.get(formulation, {}))


def clear(formulation: Any | None = None) -> None:
    """Drop the compiled problems of ``formulation`` (of every formulation when ``None``)."""
    with _LOCK:
        if formulation is None:
            _STORE.clear()
        else:
            _STORE.pop(formulation, None)
