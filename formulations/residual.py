"""Explicit linear residuals: a least-squares objective given as constant matrices, readable without a graph.

A block that declares the structure terms ``least-squares`` and ``linear-residual``
(:data:`crident.formulations.structure.LINEAR_RESIDUAL`) sets the objective ``||r||^2`` of a residual that
is affine in one of its decision variables and holds that residual as data,

.. math::

    r = \\operatorname{vec}(\\text{residual signal}) = A x - b ,

given by its ``linear_residual()`` method as a :class:`LinearResidual`.  ``A`` is block diagonal over
contiguous slices of ``x`` (:class:`ResidualPart`: ``r_k = A_k x[start_k:stop_k] - b_k``, the parts' rows
stacked in order); parts may share one matrix object (the outputs of an unweighted fit share ``Phi``), so a
closed-form backend factors it once.

:func:`explicit_residual` says when a whole formulation is such a residual (its objective block declares the
term, the model's only variable is the residual's, no constraint family): the ``lstsq`` backend then solves
``min ||A x - b||`` from ``A`` and ``b`` directly and the conic reduction forms ``P = 2 A'A``, ``q = -2 A'b``
from them, with no CasADi graph built.  The same block still builds in every realisation (Ipopt and Pyomo
take the graph as before).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from crident.formulations import structure as S

from crident.errors import InputError

if TYPE_CHECKING:
    from crident.formulations.core import Formulation

__all__ = ["LinearResidual", "ResidualPart", "explicit_residual"]


@dataclass(frozen=True)
class ResidualPart:
    """One diagonal block of an explicit residual: ``r_k = A x[start:stop] - b``.

    Attributes
    ----------
    A : numpy.ndarray, shape (rows, stop - start)
        Constant matrix (units of the residual per unit of the variable); may be shared with other parts.
    b : numpy.ndarray, shape (rows,)
        Constant target (units of the residual).
    start, stop : int
        The slice of the flat variable vector this part multiplies.
    """

    A: np.ndarray
    b: np.ndarray
    start: int
    stop: int

    @property
    def rows(self) -> int:
        """Residual entries of this part."""
        return int(self.A.shape[0])


@dataclass(frozen=True)
class LinearResidual:
    """The residual ``r = A x - b`` of a least-squares block over its variable ``x`` (see the module notes).

    Parameters
    ----------
    variable : str
        Full name of the decision variable ``x`` (``"arx.theta"``).
    size : int
        Entries of ``x``.
    parts : sequence of ResidualPart
        The diagonal blocks, in the order of their rows in ``r``; their slices must cover ``0 .. size``
        contiguously and in order.
    check_finite : bool
        Refuse non-finite matrices and targets (default True; a caller whose data are already checked finite
        may skip the scan).
    signal : str, optional
        The published signal whose columns the residual is, one part per channel (all parts of equal rows):
        then :meth:`crident.formulations.Formulation.evaluate` computes that signal as ``A x - b`` directly,
        without a numpy build of the model.
    channels : sequence of str
        The channel names of ``signal``, one per part.

    Raises
    ------
    InputError
        Parts whose slices do not tile ``0 .. size`` in order, a matrix whose columns do not match its slice,
        a target whose length is not the matrix's rows, or data that are not finite.
    """

    variable: str
    size: int
    parts: tuple[ResidualPart, ...]
    signal: str | None
    channels: tuple[str, ...]

    def __init__(self, variable: str, size: int, parts: Sequence[ResidualPart], check_finite: bool = True,
                 signal: str | None = None, channels: Sequence[str] = ()) -> None:
        object.__setattr__(self, "variable", str(variable))
        object.__setattr__(self, "size", int(size))
        object.__setattr__(self, "parts", tuple(parts))
        object.__setattr__(self, "signal", None if signal is None else str(signal))
        object.__setattr__(self, "channels", tuple(str(c) for c in channels))
        if self.signal is not None and (len(self.channels) != len(self.parts)
                                        or len({q.rows for q in self.parts}) > 1):
            raise InputError(f"LinearResidual signal {self.signal!r}: one channel name per part and parts of equal "
                             f"rows are needed, got {len(self.channels)} names for {len(self.parts)} parts")
        pos = 0
        for k, p in enumerate(self.parts):
            if p.start != pos or p.stop < p.start:
                raise InputError(f"LinearResidual part {k} covers entries {p.start}:{p.stop} of {variable!r}; the "
                                 f"parts must tile 0..{size} in order (expected start {pos})")
            if np.ndim(p.A) != 2 or p.A.shape[1] != p.stop - p.start:
                raise InputError(f"LinearResidual part {k}: A must have shape (rows, {p.stop - p.start}), got "
                                 f"{np.shape(p.A)}")
            if np.shape(p.b) != (p.A.shape[0],):
                raise InputError(f"LinearResidual part {k}: b must have shape ({p.A.shape[0]},), got {np.shape(p.b)}")
            pos = p.stop
        seen: set[int] = set()
        for k, p in enumerate(self.parts if check_finite else ()):
            for what, arr in (("A", p.A), ("b", p.b)):
                if id(arr) not in seen and not np.all(np.isfinite(arr)):
                    raise InputError(f"LinearResidual part {k}: {what} must be finite")
                seen.add(id(arr))
        if pos != self.size:
            raise InputError(f"LinearResidual parts cover {pos} entries of {variable!r}, which has {size}")

    @property
    def rows(self) -> int:
        """Entries of ``r``."""
        return int(sum(p.rows for p in self.parts))

    def residual(self, x: Any) -> np.ndarray:
        """``r = A x - b`` at ``x`` (shape ``(size,)``), shape ``(rows,)``."""
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.size != self.size:
            raise InputError(f"x must have {self.size} entries (variable {self.variable!r}), got {x.size}")
        return np.concatenate([p.A @ x[p.start:p.stop] - p.b for p in self.parts]) if self.parts else np.zeros(0)

    def jacobian(self) -> Any:
        """``A`` as one sparse block-diagonal matrix (``scipy.sparse.csr_matrix``, shape ``(rows, size)``), the
        structural zeros of every part dropped; a matrix shared by several parts is converted once."""
        import scipy.sparse as sp

        done: dict[int, Any] = {}
        blocks = []
        for p in self.parts:
            if id(p.A) not in done:
                m = sp.csr_matrix(p.A)
                m.eliminate_zeros()
                done[id(p.A)] = m
            blocks.append(done[id(p.A)])
        if not blocks:
            return sp.csr_matrix((0, self.size))
        return sp.block_diag(blocks, format="csr")

    def signal_value(self, x: Any) -> np.ndarray:
        """The residual as its signal, shape ``(rows per part, parts)``: column ``k`` is
        ``A_k x[start_k:stop_k] - b_k`` (needs ``signal``)."""
        if self.signal is None:
            raise InputError("this LinearResidual names no signal")
        x = np.asarray(x, dtype=float).reshape(-1)
        rows = self.parts[0].rows if self.parts else 0
        out = np.empty((rows, len(self.parts)))
        for k, p in enumerate(self.parts):
            out[:, k] = p.A @ x[p.start:p.stop] - p.b
        return out

    def target(self) -> np.ndarray:
        """``b`` of all parts stacked, shape ``(rows,)``."""
        return np.concatenate([p.b for p in self.parts]) if self.parts else np.zeros(0)


def explicit_residual(formulation: Formulation) -> LinearResidual | None:
    """The explicit residual of a model that is one, else ``None``.

    A model is one when the block that sets its objective declares ``least-squares`` and ``linear-residual``
    and gives a :class:`LinearResidual` (``linear_residual()``), the model's variables are exactly that
    residual's variable (of its size), and the model has no constraint family.  Variable bounds are left to
    the reader (the ``lstsq`` backend refuses them, the conic reduction adds their rows).  The test reads the
    memoised numpy build of the model (:meth:`Formulation.summary`): no symbolic graph is built.
    """
    memo = formulation.pin_memo() if hasattr(formulation, "pin_memo") else None
    if memo is not None and "explicit_residual" in memo:  # asked already in this solve (the model is pinned)
        return memo["explicit_residual"]
    out = _explicit_residual(formulation)
    if memo is not None:
        memo["explicit_residual"] = out
    return out


def _explicit_residual(formulation: Formulation) -> LinearResidual | None:
    obj = formulation.objective
    if obj is None or not {S.LEAST_SQUARES, S.LINEAR_RESIDUAL} <= obj.structure:
        return None
    get = getattr(obj, "linear_residual", None)
    if not callable(get):
        return None
    summary = formulation.summary()
    if summary.objective is not obj or summary.constraint_families:
        return None
    data = get()
    if not isinstance(data, LinearResidual):
        return None
    specs = summary.variables
    if list(specs) != [data.variable] or specs[data.variable].size != data.size:
        return None
    return data
