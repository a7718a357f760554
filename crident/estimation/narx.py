"""Polynomial NARX estimation (2.135) by least squares, built as a formulation and solved through the registry.

``NARX(orders, solver="lstsq").fit(u, y, T=...)`` follows :class:`crident.estimation.ARX`: the constructor
takes the orders (Table 6's by default) and the solver; :meth:`NARX.fit` returns the estimator with the
fitted :class:`crident.plants.NARXModel` in ``model_`` (and ``theta_``, ``noise_variance_``,
``residuals_``, ``result_``).  A NARX is linear in its parameters, so the fit is the
:class:`~crident.formulations.LeastSquares` block on the regressors of
:func:`crident.plants.narx.narx_regressors`:

- every output with the same orders: one ``Phi`` shared by the outputs, ``Y`` with one column per output;
- outputs with different orders: a block-diagonal ``Phi`` over the outputs and one stacked target column.

Any backend that accepts the block gives the same parameters (``lstsq`` in closed form, ``clarabel`` and
``cvxpy`` through the conic reduction; they agree to 1e-8 on a well-conditioned record).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from typing import Any

import numpy as np

from crident.errors import InputError, SolveFailed, require_finite
from crident.formulations import Formulation, LeastSquares
from crident.plants.narx import NARXModel, NARXOrders, narx_regressors, per_output_orders, table6_orders
from crident.record import ExperimentRecord
from crident.solvers import SolveWarning, solve

__all__ = ["NARX"]


def _regressors(u: Any, y: Any, o: NARXOrders) -> tuple[np.ndarray, np.ndarray, int]:
    """:func:`narx_regressors` of one record, or of lists of arrays (one per experiment) built per experiment
    and stacked (no lag crosses an experiment boundary)."""
    if not isinstance(u, (list, tuple)):
        return narx_regressors(u, y, o)
    parts = [narx_regressors(ue, ye, o) for ue, ye in zip(u, y, strict=True)]
    return np.vstack([q[0] for q in parts]), np.vstack([q[1] for q in parts]), parts[0][2]


class NARX:
    """Least-squares estimator of a polynomial NARX model (2.135) (see the module notes).

    Parameters
    ----------
    orders : NARXOrders or sequence of NARXOrders, optional
        Orders per output (one applies to every output); default Table 6's for a 2 x 2 system
        (:func:`crident.plants.narx.table6_orders`, 55 parameters per output).
    solver : str
        A registered backend that accepts the least-squares formulation (default ``"lstsq"``).
    options : dict, optional
        Backend options.

    Attributes
    ----------
    model_ : NARXModel
        The fitted model (after :meth:`fit`).
    theta_ : list of ndarray
        Parameters per output (term order of :func:`crident.plants.narx.narx_terms`).
    noise_variance_ : ndarray, shape (p,)
        Residual variance per output, ``sum e^2 / (N' - n)``.
    residuals_ : ndarray, shape (N', p)
        Equation errors ``y - Phi theta`` on the fitted rows.
    rank_ : list of int
        Numerical rank of each output's regressor matrix (full after a successful fit).
    result_ : crident.solvers.Result
        The verified solve.
    """

    def __init__(self, orders: NARXOrders | Sequence[NARXOrders] | None = None, solver: str = "lstsq",
                 options: dict[str, Any] | None = None) -> None:
        if orders is None:
            orders = table6_orders()
        orders = per_output_orders(orders)
        if not isinstance(solver, str):
            raise InputError(f"solver must be a backend name, got {solver!r}")
        if options is not None and not isinstance(options, dict):
            raise InputError(f"options must be a dict of backend options, got {type(options).__name__}")
        self.orders = orders
        self.solver = solver
        self.options = dict(options or {})

    def __repr__(self) -> str:
        p, m = self.orders[0].shape
        return f"NARX(p={p}, m={m}, solver={self.solver!r})"

    @property
    def shared(self) -> bool:
        """True when every output has the same orders (one ``Phi`` for all outputs)."""
        return all(o == self.orders[0] for o in self.orders)

    def formulation(self, u: Any, y: Any) -> tuple[Formulation, LeastSquares, list[np.ndarray]]:
        """The least-squares formulation of a record, its block and each output's ``Phi``.

        Raises
        ------
        InputError
            Bad shapes, non-finite data, a record the orders cannot fill, or fewer equations than
            parameters (the message names both counts).
        """
        p = self.orders[0].shape[0]
        data = [_regressors(u, y, o) for o in self.orders]
        N = sum(np.asarray(ye).shape[0] for ye in y) if isinstance(y, (list, tuple)) else \
            np.asarray(y).shape[0] if np.ndim(y) else 0
        for i, (Phi, _Y, n0) in enumerate(data):
            if Phi.shape[0] < Phi.shape[1]:
                raise InputError(
                    f"NARX output {i + 1} has {Phi.shape[1]} parameters but the data give {Phi.shape[0]} equations "
                    f"(N={N} samples minus n0={n0} initial ones): fewer equations than parameters; use more data "
                    "or lower orders")
        if self.shared:
            Phi, Y, _ = data[0]
            block = LeastSquares(Phi, Y, name="narx")
        else:
            n_eq = [d[0].shape[0] for d in data]
            n_par = [d[0].shape[1] for d in data]
            Phi = np.zeros((sum(n_eq), sum(n_par)))
            r = c = 0
            for Pi, _Y, _n0 in data:
                Phi[r:r + Pi.shape[0], c:c + Pi.shape[1]] = Pi
                r, c = r + Pi.shape[0], c + Pi.shape[1]
            Y = np.concatenate([d[1][:, i] for i, d in enumerate(data)])[:, None]
            block = LeastSquares(Phi, Y, name="narx")
        f = Formulation(blocks=[block], name=f"narx_{p}x{self.orders[0].shape[1]}", lift=False)
        return f, block, [d[0] for d in data]

    def fit(self, u: Any, y: Any = None, T: float | None = None, *, period: int | None = None,
            skip: int = 0) -> NARX:
        """Fit to a record (one or several experiments) or to raw arrays.

        Parameters
        ----------
        u : ExperimentRecord or array_like, shape (N, m)
            The record (:class:`crident.record.ExperimentRecord`; its experiments are stacked, no lag
            crossing a boundary), or the inputs (deviations).
        y : array_like, shape (N, p)
            Measured outputs (deviations; with raw ``u`` only).
        T : float, optional
            Sampling time (time units of the plant), ``> 0``: the record's (must match when given), default 1
            for raw arrays.
        period : int, optional
            Period in samples (raw arrays; a record carries its own), needed by ``skip``.
        skip : int, optional
            Whole cycles dropped at the start of every experiment (``record.cycles(skip)``), default 0.

        Returns
        -------
        NARX
            ``self``, with ``model_`` and the other fitted attributes set.

        Raises
        ------
        InputError
            Bad shapes or values, or orders the data cannot support (see :meth:`formulation`).
        SolveFailed
            A regressor matrix without full column rank (the input does not excite every term; ``lstsq``
            reports it in its status, the other backends are refused before the solve), or a solve that did
            not end ok (the message carries the backend's status).
        """
        rec = ExperimentRecord.of(u, y, T=T, period=period)  # the one path: a record, or the arrays as one
        if skip:
            rec = rec.cycles(skip)
        T = require_finite("T", rec.T, positive=True)
        us, ys = [e[0] for e in rec.experiments], [e[1] for e in rec.experiments]
        u, y = (us, ys) if len(us) > 1 else (us[0], ys[0])
        f, block, Phis = self.formulation(u, y)
        if self.solver == "lstsq":  # the closed form factors Phi and reports a rank deficiency in its status
            ranks = [P.shape[1] for P in Phis]
        else:
            ranks = [int(np.linalg.matrix_rank(P)) for P in Phis]
            for i, (P, r) in enumerate(zip(Phis, ranks, strict=True)):
                if r < P.shape[1]:
                    raise SolveFailed(f"NARX fit: the regressor matrix of output {i + 1} has rank {r} < {P.shape[1]} "
                                      "terms (the data do not determine the parameters; excite more or lower the "
                                      "orders)")
        with warnings.catch_warnings():  # a result that is not ok is raised below, with its status
            warnings.simplefilter("ignore", SolveWarning)
            res = solve(f, solver=self.solver, options=self.options or None)
        if not res.ok:
            raise SolveFailed(f"NARX fit through {self.solver!r} ended with status {res.status!r}: {res.message}")
        Theta = block.theta_matrix(res.values)
        p = len(self.orders)
        if self.shared:
            theta = [Theta[:, i].copy() for i in range(p)]
        else:
            sizes = np.cumsum([0] + [P.shape[1] for P in Phis])
            theta = [Theta[sizes[i]:sizes[i + 1], 0].copy() for i in range(p)]
        Ys = [_regressors(u, y, o)[1][:, i] for i, o in enumerate(self.orders)]
        E = [Ys[i] - Phis[i] @ theta[i] for i in range(p)]
        lam = np.array([float(e @ e) / (e.size - P.shape[1]) if e.size > P.shape[1] else np.nan
                        for e, P in zip(E, Phis, strict=True)])
        self.theta_ = theta
        self.rank_ = ranks
        self.noise_variance_ = lam
        n_rows = min(e.size for e in E)
        self.residuals_ = np.column_stack([e[e.size - n_rows:] for e in E])
        self.result_ = res
        self.model_ = NARXModel(theta, self.orders, T, noise_variance=lam, name=f"narx[{self.solver}]")
        return self

    def _fitted(self) -> NARXModel:
        if not hasattr(self, "model_"):
            raise InputError("the NARX estimator is not fitted: call fit(u, y) first")
        return self.model_

    def predict(self, u: Any, y: Any) -> np.ndarray:
        """One-step prediction of the fitted model (:meth:`NARXModel.predict`)."""
        return self._fitted().predict(u, y)

    def simulate(self, u: Any, y0: Any = None, u0: Any = None) -> np.ndarray:
        """Free-run simulation of the fitted model (:meth:`NARXModel.simulate`)."""
        return self._fitted().simulate(u, y0, u0)
