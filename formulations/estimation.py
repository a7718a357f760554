"""Estimation as formulations: the weighted linear least-squares block.

``LeastSquares(Phi, Y, weights)`` is an objective block whose decision variable is the parameter matrix
``Theta`` (``n`` regressors by ``p`` outputs, stored column by column as the vector ``theta`` of ``n p``
entries) and whose objective is

.. math::

    \\| W \\odot (\\Phi \\Theta - Y) \\|_F^2 = \\sum_{k, i} \\big(w_{k i} (\\phi_k^T \\theta_i - Y_{k i})\\big)^2 .

It publishes the weighted residual ``W (Phi Theta - Y)`` (shape ``(N, p)``) as a signal and names it in
its ``residual`` attribute (structure term ``least-squares``), so the closed-form ``lstsq`` backend
factors the residual's Jacobian (QR/SVD of ``Phi``, not the normal equations), while Clarabel and cvxpy
take the same model through the conic reduction (a convex QP without constraints).  The block is written
once against the algebra, like every other block, and builds in numpy, CasADi and Pyomo.

It also declares ``linear-residual``: it holds ``W Phi`` and ``W Y`` as constant matrices and gives them by
:meth:`LeastSquares.linear_residual` (a :class:`~crident.formulations.residual.LinearResidual`, one part per
output; the outputs of an unweighted fit share one matrix), so ``lstsq``, Clarabel and cvxpy read the
regressor itself and build no symbolic graph.  The data are read-only copies (assigning ``Phi``, ``Y`` or
``weights`` anew is allowed, and the derived matrices and the data hash of :meth:`LeastSquares.describe` are
recomputed for the new arrays; writing into them is refused).
"""

from __future__ import annotations

import hashlib
import itertools
from typing import Any

import numpy as np
from crident.formulations import structure as S
from crident.formulations.algebra import Context, SignalInfo, VariableSpec
from crident.formulations.blocks import Block, check_name
from crident.formulations.residual import LinearResidual, ResidualPart

from crident.errors import InputError, as_float_array

__all__ = ["LeastSquares"]


_VERSIONS = itertools.count()
"""Versions of the blocks' data: every assignment of ``Phi``, ``Y`` or ``weights`` takes the next number."""


def _frozen(a: np.ndarray) -> np.ndarray:
    """A read-only float copy of ``a`` (the block's data cannot change under its cached hash)."""
    out = np.array(a, dtype=float, copy=True)
    out.setflags(write=False)
    return out


def _data_property(name: str, doc: str) -> property:
    """A read-only data array of :class:`LeastSquares` (2-D, finite; a vector is one column), kept as ``_<name>``;
    assigning it takes a read-only copy and drops what was derived from the old arrays."""

    def get(self: LeastSquares) -> np.ndarray:
        return getattr(self, f"_{name}")

    def put(self: LeastSquares, value: Any) -> None:
        setattr(self, f"_{name}", _frozen(as_float_array(name, value, ndim=2, column=True,
                                                         layout="(rows = equations, columns)")))
        self._changed()

    return property(get, put, doc=doc)


class LeastSquares(Block):
    """Objective block ``min ||W (Phi Theta - Y)||^2`` over ``Theta`` (see the module notes).

    Parameters
    ----------
    Phi : array_like, shape (N, n)
        Regressors, one equation per row.
    Y : array_like, shape (N, p) or (N,)
        Targets, one column per output (each column has its own parameter vector, all share ``Phi``).
    weights : array_like, shape (N,) or (N, p), optional
        Nonnegative factors ``w`` multiplying the residual entries (the objective weighs squared residuals
        by ``w**2``); default ones.
    name : str
        Block name (default ``"ls"``); the variable is ``<name>.theta`` and the published signal
        ``residual``.
    residual : str
        Name of the published residual signal (default ``"residual"``).

    Attributes
    ----------
    Phi, Y, weights : numpy.ndarray
        Read-only copies of the data (``weights`` broadcast to ``(N, p)``).  They may be assigned anew (a
        reweighting loop rewrites the rows); the shapes are checked together when the model is next built.

    Raises
    ------
    InputError
        ``Phi`` or ``Y`` not finite 2-D arrays, row counts that differ, no equations, weights of the wrong
        shape, negative or not finite.
    """

    _structure = frozenset({S.SMOOTH, S.LINEAR, S.QUADRATIC_OBJECTIVE, S.OBJECTIVE, S.LEAST_SQUARES,
                            S.LINEAR_RESIDUAL})
    _publishes = "residual"

    def __init__(self, Phi: Any, Y: Any, weights: Any = None, name: str = "ls", residual: str = "residual") -> None:
        self._cache: dict[str, Any] = {}
        self.Phi = Phi
        self.Y = Y
        if self.Phi.shape[0] != self.Y.shape[0]:
            raise InputError(f"Phi and Y must have the same number of rows (equations), got {self.Phi.shape[0]} "
                             f"and {self.Y.shape[0]}")
        if self.Phi.shape[0] < 1 or self.Phi.shape[1] < 1:
            raise InputError(f"Phi must have at least one row and one column, got shape {self.Phi.shape}")
        N, p = self.Y.shape
        if weights is None:
            self._weights = _frozen(np.ones((N, p)))
        else:
            W = as_float_array("weights", weights, column=True, finite=False)
            if W.ndim != 2 or W.shape[0] != N or W.shape[1] not in (1, p):
                raise InputError(f"weights must have shape (N={N},) or (N={N}, p={p}), got {np.shape(weights)}")
            self.weights = np.broadcast_to(W, (N, p))
        self.name = check_name(name, "LeastSquares.name")
        self.residual = check_name(residual, "LeastSquares.residual")

    # the data: read-only copies; a new assignment drops what was derived from the old arrays
    Phi = _data_property("Phi", "Regressors, shape ``(N, n)`` (read-only).")
    Y = _data_property("Y", "Targets, shape ``(N, p)`` (read-only).")

    @property
    def weights(self) -> np.ndarray:
        """Residual factors, shape ``(N, p)`` (read-only)."""
        return self._weights

    @weights.setter
    def weights(self, value: Any) -> None:
        W = as_float_array("weights", value, ndim=2, column=True, finite=False)
        if not np.all(np.isfinite(W)) or np.any(W < 0):
            raise InputError("weights must be finite and >= 0")
        self._weights = _frozen(W)
        self._changed()

    def _changed(self) -> None:
        self._cache.clear()
        self._version = next(_VERSIONS)

    def _checked(self) -> None:
        N, p = self._Y.shape
        if self._Phi.shape[0] != N or self._weights.shape != (N, p):
            raise InputError(f"LeastSquares {self.name!r}: Phi {self._Phi.shape}, Y {self._Y.shape} and weights "
                             f"{self._weights.shape} must have the same rows N and weights the shape (N, p)")

    def __getstate__(self) -> dict[str, Any]:
        state = dict(self.__dict__)
        state["_cache"] = {}
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        self.__dict__.update(state)
        for k in ("_Phi", "_Y", "_weights"):
            self.__dict__[k] = _frozen(self.__dict__[k])

    @property
    def n_regressors(self) -> int:
        """``n``, the columns of ``Phi``."""
        return int(self.Phi.shape[1])

    @property
    def n_outputs(self) -> int:
        """``p``, the columns of ``Y``."""
        return int(self.Y.shape[1])

    @property
    def variable(self) -> str:
        """Full name of the decision variable (``<name>.theta``)."""
        return f"{self.name}.theta"

    def theta_matrix(self, values: dict[str, np.ndarray]) -> np.ndarray:
        """``Theta`` (shape ``(n, p)``) from solved variable values (``Result.values``)."""
        v = np.asarray(values[self.variable], dtype=float).reshape(-1)
        return v.reshape(self.n_outputs, self.n_regressors).T.copy()

    def linear_residual(self) -> LinearResidual:
        """The residual as constant matrices (structure ``linear-residual``): one part per output ``i``,
        ``r_i = (w_i Phi) theta_i - w_i Y_i`` (rows ``N``, columns ``n``); all parts share one matrix object
        (``Phi`` itself when unweighted) when every output has the same weights.  Cached until the data are
        assigned anew."""
        cached = self._cache.get("residual")
        if cached is None or cached.variable != self.variable:  # new data, or the block renamed
            self._checked()
            Phi, Y, W = self._Phi, self._Y, self._weights
            n, p = self.n_regressors, self.n_outputs
            ones = W == 1.0
            if ones.all():  # unweighted: Phi and the columns of Y themselves
                A_of = [Phi] * p
                targets = Y
            else:
                shared = _frozen(W[:, :1] * Phi) if bool(np.all(W == W[:, :1])) else None
                A_of = [shared if shared is not None else _frozen(W[:, i:i + 1] * Phi) for i in range(p)]
                targets = _frozen(W * Y)
            parts = [ResidualPart(A_of[i], targets[:, i], i * n, (i + 1) * n) for i in range(p)]
            # Phi, Y and the weights are checked finite on assignment; only weighted products could overflow
            self._cache["residual"] = LinearResidual(self.variable, n * p, parts, check_finite=A_of[0] is not Phi,
                                                     signal=self.residual, channels=self._channels())
            self._cache["targets"] = targets
        return self._cache["residual"]

    def build(self, ctx: Context) -> None:
        data = self.linear_residual()
        theta = ctx.variable("theta", data.size, init=0.0)
        if all(part.A is data.parts[0].A for part in data.parts):  # one shared matrix: one product, A Theta - B
            Theta = ctx.ops.hstack([theta[part.start:part.stop, :] for part in data.parts])
            res = ctx.ops.matmul(data.parts[0].A, Theta) - ctx.const(self._targets())
        else:
            res = ctx.ops.hstack([ctx.ops.matmul(part.A, theta[part.start:part.stop, :]) - ctx.const(part.b[:, None])
                                  for part in data.parts])
        ctx.set_signal(self.residual, res, SignalInfo(list(self._channels())), liftable=False)
        ctx.minimize_squares(res)

    def declared_variables(self) -> dict[str, VariableSpec]:
        """The one variable :meth:`build` declares, ``<name>.theta`` (unbounded, started at 0), stated without a
        build (:meth:`crident.formulations.Formulation.summary` of a one-block model reads it)."""
        size = self.n_regressors * self.n_outputs
        return {self.variable: VariableSpec(self.variable, size, np.full(size, -np.inf), np.full(size, np.inf), 0.0,
                                            self.name)}

    def _channels(self) -> tuple[str, ...]:
        """Channel names of the residual signal, one per output (``<residual>1``, ...)."""
        return tuple(f"{self.residual}{i + 1}" for i in range(self.n_outputs))

    def _targets(self) -> np.ndarray:
        """The weighted targets ``W Y`` (shape ``(N, p)``, read-only; ``Y`` itself when unweighted)."""
        self.linear_residual()
        return self._cache["targets"]

    def fingerprint_key(self) -> dict[str, Any]:
        """The key :meth:`Formulation.fingerprint` uses: :meth:`describe` without the data hash, with the
        version of the data instead (the arrays are read-only and every assignment takes a new version), so
        fingerprints never hash the regressor."""
        return {"block": "LeastSquares", "name": self.name, "residual": self.residual, "shape": self._Phi.shape,
                "outputs": self.n_outputs, "data_version": self._version}

    def describe(self) -> dict[str, Any]:
        if "sha1" not in self._cache:
            h = hashlib.sha1()
            for a in (self._Phi, self._Y, self._weights):
                h.update(np.ascontiguousarray(a).tobytes())
            self._cache["sha1"] = h.hexdigest()
        return {"block": "LeastSquares", "name": self.name, "equations": int(self.Phi.shape[0]),
                "regressors": self.n_regressors, "outputs": self.n_outputs, "data_sha1": self._cache["sha1"]}
