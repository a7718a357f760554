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
"""

from __future__ import annotations

import hashlib
from typing import Any

import numpy as np
from crident.formulations import structure as S
from crident.formulations.algebra import Context, SignalInfo
from crident.formulations.blocks import Block, check_name

from crident.errors import InputError, as_float_array

__all__ = ["LeastSquares"]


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

    Raises
    ------
    InputError
        ``Phi`` or ``Y`` not finite 2-D arrays, row counts that differ, no equations, weights of the wrong
        shape, negative or not finite.
    """

    _structure = frozenset({S.SMOOTH, S.LINEAR, S.QUADRATIC_OBJECTIVE, S.OBJECTIVE, S.LEAST_SQUARES})
    _publishes = "residual"

    def __init__(self, Phi: Any, Y: Any, weights: Any = None, name: str = "ls", residual: str = "residual") -> None:
        self.Phi = as_float_array("Phi", Phi, ndim=2, column=True, layout="(rows = equations, columns)")
        self.Y = as_float_array("Y", Y, ndim=2, column=True, layout="(rows = equations, columns)")
        if self.Phi.shape[0] != self.Y.shape[0]:
            raise InputError(f"Phi and Y must have the same number of rows (equations), got {self.Phi.shape[0]} "
                             f"and {self.Y.shape[0]}")
        if self.Phi.shape[0] < 1 or self.Phi.shape[1] < 1:
            raise InputError(f"Phi must have at least one row and one column, got shape {self.Phi.shape}")
        N, p = self.Y.shape
        if weights is None:
            W = np.ones((N, p))
        else:
            W = as_float_array("weights", weights, column=True, finite=False)
            if W.ndim != 2 or W.shape[0] != N or W.shape[1] not in (1, p):
                raise InputError(f"weights must have shape (N={N},) or (N={N}, p={p}), got {np.shape(weights)}")
            if not np.all(np.isfinite(W)) or np.any(W < 0):
                raise InputError("weights must be finite and >= 0")
            W = np.broadcast_to(W, (N, p)).copy()
        self.weights = W
        self.name = check_name(name, "LeastSquares.name")
        self.residual = check_name(residual, "LeastSquares.residual")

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

    def build(self, ctx: Context) -> None:
        n, p = self.n_regressors, self.n_outputs
        theta = ctx.variable("theta", n * p, init=0.0)
        cols = []
        for i in range(p):
            r = ctx.ops.matmul(self.Phi, theta[i * n:(i + 1) * n, :]) - ctx.const(self.Y[:, i:i + 1])
            if not np.all(self.weights[:, i] == 1.0):
                r = ctx.const(self.weights[:, i:i + 1]) * r
            cols.append(r)
        res = ctx.ops.hstack(cols)
        ctx.set_signal(self.residual, res, SignalInfo([f"{self.residual}{i + 1}" for i in range(p)]),
                       liftable=False)
        ctx.minimize_squares(res)

    def describe(self) -> dict[str, Any]:
        h = hashlib.sha1()
        for a in (self.Phi, self.Y, self.weights):
            h.update(np.ascontiguousarray(a).tobytes())
        return {"block": "LeastSquares", "name": self.name, "equations": int(self.Phi.shape[0]),
                "regressors": self.n_regressors, "outputs": self.n_outputs, "data_sha1": h.hexdigest()}
