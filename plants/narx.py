"""Polynomial NARX models of the thesis' (2.135): a plain object (numpy only, no solver).

Model
-----
For output ``i`` of a ``p x m`` system (Sriniwas et al., 1995; thesis (2.135)),

.. math::

    y_i(k) = \\theta^{(0)} + \\sum_{c} \\sum_{l=1}^{n'_{y_c}} \\theta\\, y_c(k-l)
             + \\sum_{j} \\sum_{l=\\rho_j}^{\\rho_j + n'_{u_j}} \\theta\\, u_j(k-l)
             + \\sum_{a \\le b} \\theta_{ab}\\, z_a(k) z_b(k),

where the *quadratic regressor* ``z(k)`` stacks ``y_c(k-l)`` for ``l = 1 .. n_{y_c}`` (every output ``c``)
and ``u_j(k-l)`` for ``l = rho_j .. rho_j + n_{u_j}`` (every input ``j``), and the last sum runs over every
product of two entries of ``z`` (squares included): the squares and lag products of one signal
(``theta^(5)`` .. ``theta^(8)`` of (2.135)) and every cross product of two signals (``theta^(9)`` and the
terms its "..." stands for: ``y_1 u_2``, ``y_2 u_1``, ``y_2 u_2``, ``y_1 y_2`` and ``u_1 u_2``).

The input sums of (2.135) run from ``rho`` to ``rho + n`` *inclusive*: ``n + 1`` lags.  With Table 6's
orders (``n'_y = n'_u = 4``, ``n_y = 2``, ``n_u = 1``, ``rho = 1`` for both channels of a 2 x 2 system)
this reading gives the 55 parameters per output that Table 6 states: 1 constant, ``4 + 4`` output lags,
``5 + 5`` input lags (19 monomials) and the ``8 * 9 / 2 = 36`` products of ``z = [y_1(k-1), y_1(k-2),
y_2(k-1), y_2(k-2), u_1(k-1), u_1(k-2), u_2(k-1), u_2(k-2)]``.  (Reading the input sums as ``n`` lags gives
38, and leaving out any of the cross products gives fewer than 55.)  An input order of ``-1`` is the empty
sum ``rho .. rho - 1`` (no term of that input), so a linear ARX model is the NARX with ``n'_u = nb - 1``,
``rho = nk`` and no quadratic terms (:meth:`NARXModel.from_arx`).

Terms
-----
A term is a tuple of factors, each factor ``(signal, channel, lag)`` with ``signal`` ``"y"`` or ``"u"``:
``()`` is the constant, one factor a monomial, two factors a product.  :func:`narx_terms` lists them in the
order of the parameters: constant, output lags (channel by channel, lag by lag), input lags, then the
products ``z_a z_b`` for ``a <= b`` in the order of ``z``.  The formulations' predictor blocks
(:mod:`crident.formulations.predictors`) read this plain representation (``model.terms``, ``model.theta``),
so the model stays free of any solver or formulation.

Time is in the plant's units (minutes for the thesis plants); signals are deviations from the operating
point the data were taken at, and the model is discrete at the sampling time ``T`` of its data.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from crident.errors import InputError, as_float_array, as_record, as_signal, require_finite
from crident.signals.limits import require_int
from crident.signals.metrics import i_eval

__all__ = ["NARXModel", "NARXOrders", "Term", "narx_regressors", "narx_terms", "table6_orders"]

Term = tuple[tuple[str, int, int], ...]
"""A regressor term: ``()`` (constant) or a tuple of ``(signal, channel, lag)`` factors."""


def _ints(value: Any, n: int, name: str, low: int) -> tuple[int, ...]:
    if isinstance(value, bool | np.bool_) or np.isscalar(value):
        value = [value] * n
    vals = list(value)
    if len(vals) != n:
        raise InputError(f"{name} must have {n} entries (one per channel), got {len(vals)}")
    return tuple(require_int(f"{name}[{k}]", v, low) for k, v in enumerate(vals))


@dataclass(frozen=True)
class NARXOrders:
    """Orders of one output's polynomial NARX (2.135), one row of Table 6.

    Parameters
    ----------
    ny_lin : tuple of int, shape (p,)
        ``n'_y``: monomial lags of every output, ``y_c(k-1) .. y_c(k-n'_yc)`` (``>= 0``).
    nu_lin : tuple of int, shape (m,)
        ``n'_u``: monomial lags of every input, ``u_j(k-rho_j) .. u_j(k-rho_j-n'_uj)`` (``n'_u + 1`` terms;
        ``-1``: none).
    ny_quad : tuple of int, shape (p,)
        ``n_y``: output lags in the quadratic regressor (``>= 0``).
    nu_quad : tuple of int, shape (m,)
        ``n_u``: input lags ``rho_j .. rho_j + n_uj`` in the quadratic regressor (``-1``: none).
    delay : tuple of int, shape (m,)
        ``rho``: input delays in samples (``>= 0``; ``0`` is a direct feedthrough).
    constant : bool
        Include ``theta^(0)`` (default True, as (2.135)).
    """

    ny_lin: tuple[int, ...]
    nu_lin: tuple[int, ...]
    ny_quad: tuple[int, ...]
    nu_quad: tuple[int, ...]
    delay: tuple[int, ...]
    constant: bool = True

    @classmethod
    def create(cls, p: int, m: int, ny_lin: Any, nu_lin: Any, ny_quad: Any = 0, nu_quad: Any = -1,
               delay: Any = 1, constant: bool = True) -> NARXOrders:
        """Checked orders for ``p`` outputs and ``m`` inputs; a scalar applies to every channel.

        Raises
        ------
        InputError
            A count that is not an integer, out of range (``n'_y, n_y, rho >= 0``; ``n'_u, n_u >= -1``) or a
            sequence of the wrong length (the message names the order).
        """
        p = require_int("p", p, 1, what="outputs")
        m = require_int("m", m, 1, what="inputs")
        if not isinstance(constant, bool | np.bool_):
            raise InputError(f"constant must be True or False, got {constant!r}")
        return cls(_ints(ny_lin, p, "ny_lin (n'_y)", 0), _ints(nu_lin, m, "nu_lin (n'_u)", -1),
                   _ints(ny_quad, p, "ny_quad (n_y)", 0), _ints(nu_quad, m, "nu_quad (n_u)", -1),
                   _ints(delay, m, "delay (rho)", 0), bool(constant))

    @classmethod
    def from_row(cls, row: Sequence[int], p: int = 2, m: int = 2, constant: bool = True) -> NARXOrders:
        """The orders of a row of Table 6: ``[n'_y1..n'_yp, n'_u1..n'_um, n_y1..n_yp, n_u1..n_um,
        rho_1..rho_m]`` (``3 m + 2 p`` entries)."""
        row = list(row)
        if len(row) != 2 * p + 3 * m:
            raise InputError(f"a Table 6 row for p={p}, m={m} has {2 * p + 3 * m} entries, got {len(row)}")
        i = 0
        parts = []
        for n in (p, m, p, m, m):
            parts.append(row[i:i + n])
            i += n
        return cls.create(p, m, *parts, constant=constant)

    @property
    def shape(self) -> tuple[int, int]:
        """``(p, m)``."""
        return len(self.ny_lin), len(self.nu_lin)

    def describe(self) -> dict[str, Any]:
        """JSON-ready orders."""
        return {"ny_lin": list(self.ny_lin), "nu_lin": list(self.nu_lin), "ny_quad": list(self.ny_quad),
                "nu_quad": list(self.nu_quad), "delay": list(self.delay), "constant": self.constant}


def table6_orders(p: int = 2, m: int = 2) -> list[NARXOrders]:
    """Table 6's orders for every output: ``n'_y = n'_u = 4``, ``n_y = 2``, ``n_u = 1``, ``rho = 1``
    (55 parameters per output for the 2 x 2 column)."""
    return [NARXOrders.create(p, m, 4, 4, 2, 1, 1) for _ in range(p)]


def narx_terms(orders: NARXOrders) -> list[Term]:
    """The regressor terms of one output (see the module notes), in parameter order."""
    p, m = orders.shape
    terms: list[Term] = [()] if orders.constant else []
    for c in range(p):
        terms += [(("y", c, lag),) for lag in range(1, orders.ny_lin[c] + 1)]
    for j in range(m):
        rho = orders.delay[j]
        terms += [(("u", j, lag),) for lag in range(rho, rho + orders.nu_lin[j] + 1)]
    z = [("y", c, lag) for c in range(p) for lag in range(1, orders.ny_quad[c] + 1)]
    z += [("u", j, lag) for j in range(m) for lag in range(orders.delay[j], orders.delay[j] + orders.nu_quad[j] + 1)]
    terms += [(z[a], z[b]) for a in range(len(z)) for b in range(a, len(z))]
    return terms


def _max_lags(terms: Sequence[Term]) -> tuple[int, int]:
    """Largest output lag and largest input lag over ``terms``."""
    ly = max((f[2] for t in terms for f in t if f[0] == "y"), default=0)
    lu = max((f[2] for t in terms for f in t if f[0] == "u"), default=0)
    return ly, lu


def _evaluate_terms(terms: Sequence[Term], u: NDArray[np.float64], y: NDArray[np.float64],
                    t: NDArray[np.int64]) -> NDArray[np.float64]:
    """Regressor matrix ``(len(t), len(terms))``: every term at the times ``t`` (indices into ``u``, ``y``)."""
    cols = []
    for term in terms:
        col = np.ones(t.size)
        for sig, ch, lag in term:
            col = col * (y if sig == "y" else u)[t - lag, ch]
        cols.append(col)
    return np.column_stack(cols) if cols else np.zeros((t.size, 0))


def narx_regressors(u: ArrayLike, y: ArrayLike, orders: NARXOrders) -> tuple[NDArray[np.float64],
                                                                           NDArray[np.float64], int]:
    """The least-squares data of one output's NARX over a record.

    Parameters
    ----------
    u : array_like, shape (N, m)
    y : array_like, shape (N, p)
    orders : NARXOrders

    Returns
    -------
    Phi : ndarray, shape (N - n0, n_terms)
        Row ``k - n0`` holds every term (:func:`narx_terms`) at ``k = n0 .. N-1``.
    Y : ndarray, shape (N - n0, p)
        ``y(k)`` at the same ``k`` (every output: the column of the output modelled is the target).
    n0 : int
        First sample whose regressor lies inside the record (the largest lag).

    Raises
    ------
    InputError
        Shapes that do not match the orders, non-finite data, or a record of at most ``n0`` samples (the
        orders need ``n0`` past samples before the first equation).
    """
    p, m = orders.shape
    u, y = as_record(u, y, m, p)
    terms = narx_terms(orders)
    n0 = max(_max_lags(terms))
    N = y.shape[0]
    if N <= n0:
        raise InputError(f"the NARX orders reach {n0} samples into the past: the record needs more than n0={n0} "
                         f"samples to give one equation, got N={N}")
    t = np.arange(n0, N)
    return _evaluate_terms(terms, u, y, t), y[t].copy(), n0


def per_output_orders(orders: NARXOrders | Sequence[NARXOrders]) -> list[NARXOrders]:
    """The orders of each output: one :class:`NARXOrders` repeated for all ``p`` outputs, or a sequence of ``p``
    of them, all of the same shape ``(p, m)``.

    Raises
    ------
    InputError
        Anything else, naming the count and the shapes given.
    """
    if isinstance(orders, NARXOrders):
        orders = [orders] * orders.shape[0]
    orders = list(orders)
    if not orders or not all(isinstance(o, NARXOrders) for o in orders):
        raise InputError("orders must be a NARXOrders or a sequence of NARXOrders (one per output)")
    p, m = orders[0].shape
    if len(orders) != p or any(o.shape != (p, m) for o in orders):
        raise InputError(f"orders must be given for each of the p={p} outputs, all of shape (p={p}, m={m}); got "
                         f"{len(orders)} of shapes {[o.shape for o in orders]}")
    return orders


class NARXModel:
    """A discrete MIMO polynomial NARX model (2.135) (see the module notes).

    Parameters
    ----------
    theta : sequence of array_like
        One parameter vector per output, ``theta[i]`` with ``len(narx_terms(orders[i]))`` entries in term
        order; or an array ``(n_terms, p)`` when every output has the same orders.
    orders : NARXOrders or sequence of NARXOrders
        Orders per output (one is used for every output).
    T : float
        Sampling time (time units of the data), ``> 0``.
    noise_variance : array_like, shape (p,), optional
        Equation-error variance per output (the estimator sets it).
    name : str
        Label.

    Attributes
    ----------
    orders : list of NARXOrders
    terms : list of list of Term
        Per output, the regressor terms in parameter order.
    theta : list of ndarray
        Per output, the parameters.
    """

    def __init__(self, theta: Any, orders: NARXOrders | Sequence[NARXOrders], T: float = 1.0, *,
                 noise_variance: ArrayLike | None = None, name: str = "narx") -> None:
        orders = per_output_orders(orders)
        p, m = orders[0].shape
        self.orders = orders
        self.terms = [narx_terms(o) for o in orders]
        counts = [len(t) for t in self.terms]
        th = theta
        if isinstance(theta, np.ndarray) and theta.ndim == 2:
            th = [theta[:, i] for i in range(theta.shape[1])]
        th = list(th)
        if len(th) != p:
            raise InputError(f"theta must hold one parameter vector per output (p={p}), got {len(th)}")
        self.theta = []
        for i, (v, n) in enumerate(zip(th, counts, strict=True)):
            a = as_float_array(f"theta[{i}]", v).reshape(-1)
            if a.size != n:
                raise InputError(f"theta[{i}] must have {n} entries (the terms of output {i + 1}), got {a.size}")
            self.theta.append(a.copy())
        self.T = require_finite("T", T, positive=True)
        self.noise_variance = None if noise_variance is None else np.asarray(noise_variance, dtype=float)
        self.name = str(name)
        self.input_names = tuple(f"u{j + 1}" for j in range(m))
        self.output_names = tuple(f"y{i + 1}" for i in range(p))

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_arx(cls, arx: Any) -> NARXModel:
        """The linear NARX of an ARX model (an object with ``A`` ``(na, p, p)``, ``B`` ``(nb, p, m)``, ``nk``
        and ``T``, such as :class:`crident.plants.ARXModel`): ``n'_y = na``, ``n'_u = nb - 1``,
        ``rho = nk``, no constant and no quadratic terms; the two simulate alike."""
        if callable(getattr(arx, "to_arx", None)) and not hasattr(arx, "nk"):
            arx = arx.to_arx()
        A, B = np.asarray(arx.A, dtype=float), np.asarray(arx.B, dtype=float)
        if B.ndim != 3 or A.ndim != 3:
            raise InputError("from_arx needs an ARX model with A (na, p, p) and B (nb, p, m)")
        na, (nb, p, m) = A.shape[0], B.shape
        o = NARXOrders.create(p, m, na, nb - 1, 0, -1, int(arx.nk), constant=False)
        theta = np.zeros((len(narx_terms(o)), p))
        for i in range(p):
            row = [-A[k, i, c] for c in range(p) for k in range(na)]
            row += [B[k, i, j] for j in range(m) for k in range(nb)]
            theta[:, i] = row
        return cls(theta, o, float(arx.T), name=f"narx({getattr(arx, 'name', 'arx')})")

    @property
    def shape(self) -> tuple[int, int]:
        """``(p, m)``: outputs and inputs."""
        return self.orders[0].shape

    @property
    def n_parameters(self) -> list[int]:
        """Parameters per output (55 each for Table 6's orders on a 2 x 2 system)."""
        return [len(t) for t in self.terms]

    @property
    def lags(self) -> tuple[int, int]:
        """``(ly, lu)``: the largest output lag and the largest input lag of any term (the past the
        simulation needs)."""
        ly = max(_max_lags(t)[0] for t in self.terms)
        lu = max(_max_lags(t)[1] for t in self.terms)
        return ly, lu

    @property
    def linear(self) -> bool:
        """True when no term is a product (the model is affine in its past)."""
        return all(len(t) <= 1 for terms in self.terms for t in terms)

    def __repr__(self) -> str:
        p, m = self.shape
        return f"<NARXModel {self.name!r} p={p} m={m} parameters={self.n_parameters} T={self.T:g}>"

    # ------------------------------------------------------------------ time domain
    def predict(self, u: ArrayLike, y: ArrayLike) -> NDArray[np.float64]:
        """One-step-ahead prediction from measured data.

        Parameters
        ----------
        u : array_like, shape (N, m)
        y : array_like, shape (N, p)

        Returns
        -------
        ndarray, shape (N, p)
            ``yhat(k)`` from the measured past; the first rows whose terms reach before the record are NaN.
        """
        p, m = self.shape
        u, y = as_record(u, y, m, p)
        out = np.full(y.shape, np.nan)
        for i in range(p):
            n0 = max(_max_lags(self.terms[i]))
            t = np.arange(n0, y.shape[0])
            out[t, i] = _evaluate_terms(self.terms[i], u, y, t) @ self.theta[i]
        return out

    def _recursion_plan(self) -> tuple[list[Term], NDArray[np.float64], NDArray[np.int64], NDArray[np.int64],
                                       NDArray[np.float64]]:
        """The terms of all outputs sorted for :meth:`simulate`'s recursion.

        The slot vector at time ``k`` is ``w(k) = [1, y(k-ly), .., y(k-1), u(k-lu), .., u(k)]`` (samples in
        time order, each with its channels: ``1 + p ly + m (lu + 1)`` entries).

        Returns
        -------
        input_terms : list of Term
            The terms without an output factor (constant, input lags and their products), each once.
        C_in : ndarray, shape (len(input_terms), p)
            Their coefficients per output.
        a, b : ndarray of int, shape (n_y,)
            The terms with an output factor as ``w[a] w[b]`` (``b = 0`` for a monomial), each once.
        C_y : ndarray, shape (n_y, p)
            Their coefficients per output.
        """
        p, m = self.shape
        ly, lu = self.lags

        def slot(f: tuple[str, int, int]) -> int:
            sig, ch, lag = f
            return 1 + (ly - lag) * p + ch if sig == "y" else 1 + p * ly + (lu - lag) * m + ch

        inputs: dict[Term, NDArray[np.float64]] = {}
        outputs: dict[Term, NDArray[np.float64]] = {}
        for i, (terms, th) in enumerate(zip(self.terms, self.theta, strict=True)):
            for term, c in zip(terms, th, strict=True):
                group = outputs if any(f[0] == "y" for f in term) else inputs
                group.setdefault(term, np.zeros(p))[i] += c
        slots = [[slot(f) for f in t] + [0] for t in outputs]
        return (list(inputs), np.array(list(inputs.values())).reshape(-1, p),
                np.array([s[0] for s in slots], dtype=np.int64), np.array([s[1] for s in slots], dtype=np.int64),
                np.array(list(outputs.values())).reshape(-1, p))

    def simulate(self, u: ArrayLike, y0: ArrayLike | None = None, u0: ArrayLike | None = None) -> NDArray[np.float64]:
        """Free-run simulation: every output fed back (no noise).

        The terms without an output factor are evaluated for all samples at once; the recursion then adds,
        sample by sample, the output lags' monomials (one product with a matrix) and the products that hold
        an output.  :meth:`crident.plants.ARXModel.simulate` runs through this recursion too.

        Parameters
        ----------
        u : array_like, shape (N, m)
            Inputs ``u(0) .. u(N-1)``.
        y0 : array_like, shape (ly, p), optional
            Past outputs ``y(-ly) .. y(-1)`` in time order (``ly = lags[0]``); default zero.
        u0 : array_like, shape (lu, m), optional
            Past inputs ``u(-lu) .. u(-1)`` in time order (``lu = lags[1]``); default zero.

        Returns
        -------
        ndarray, shape (N, p)
            ``y(0) .. y(N-1)``; an unstable model's run may overflow to inf (numpy warnings suppressed).
        """
        p, m = self.shape
        u = as_signal("u", u, m)
        ly, lu = self.lags
        yp = np.zeros((ly, p)) if y0 is None else as_signal("y0", y0, p)
        up = np.zeros((lu, m)) if u0 is None else as_signal("u0", u0, m)
        if yp.shape[0] != ly:
            raise InputError(f"y0 must have ly={ly} rows (past outputs y(-ly) .. y(-1)), got {yp.shape[0]}")
        if up.shape[0] != lu:
            raise InputError(f"u0 must have lu={lu} rows (past inputs u(-lu) .. u(-1)), got {up.shape[0]}")
        N = u.shape[0]
        input_terms, C_in, a, b, C_y = self._recursion_plan()
        ue = np.vstack([up, u])
        ye = np.vstack([yp, np.zeros((N, p))])
        with np.errstate(over="ignore", invalid="ignore"):
            # the terms of inputs only, all samples at once: y(k) starts as sum_t C_in[t] prod u_j(k - lag)
            if input_terms:
                ye[ly:] = _evaluate_terms(input_terms, ue, ue, np.arange(lu, lu + N)) @ C_in
            ny = p * ly
            if not np.any(b):  # affine in the past outputs (an ARX model): one matrix L_y on y(k-ly) .. y(k-1)
                L_y = np.zeros((ny, p))
                np.add.at(L_y, a - 1, C_y)
                for k in range(N if ly else 0):
                    ye[ly + k] += ye[k:k + ly].reshape(-1) @ L_y
            else:
                w = np.ones(1 + ny + m * (lu + 1))
                for k in range(N):
                    w[1:1 + ny] = ye[k:k + ly].reshape(-1)
                    w[1 + ny:] = ue[k:k + lu + 1].reshape(-1)
                    ye[ly + k] += (w[a] * w[b]) @ C_y
        return ye[ly:].copy()

    def periodic_response(self, u: ArrayLike, tol: float = 1e-13, max_iter: int = 50) -> NDArray[np.float64]:
        """The periodic response to one period ``u`` (shape ``(Ns, m)``): the periodic orbit of the model.

        Shooting on the past outputs: the state ``x = [y(-ly) .. y(-1)]`` is mapped by one period's free run
        (with the periodic input past ``u(Ns-lu) .. u(Ns-1)``) to the last ``ly`` outputs, ``F(x)``; the orbit
        is the fixed point ``x = F(x)``, found from rest by Newton's method on ``x - F(x)`` (Jacobian by
        finite differences; exact in one step for a linear model), falling back to plain iteration of ``F``
        when a Newton step does not reduce the defect.  It stops when ``|x - F(x)| <= tol`` relative to the
        largest output, or after ``max_iter`` steps (the last run is returned; its defect shows in a
        predictor's ``dynamics`` residual).

        Returns
        -------
        ndarray, shape (Ns, p)
            One period ``y(0) .. y(Ns-1)`` started from the orbit's state.
        """
        p, m = self.shape
        u = as_signal("u", u, m)
        max_iter = require_int("max_iter", max_iter, 1)
        Ns = u.shape[0]
        ly, lu = self.lags
        if max(ly, lu) > Ns:
            raise InputError(f"the model reaches {max(ly, lu)} samples back, more than the period Ns={Ns}")
        u0 = u[Ns - lu:] if lu else None
        if not ly:
            return self.simulate(u, None, u0)

        def run(x: NDArray[np.float64]) -> NDArray[np.float64]:
            return self.simulate(u, x.reshape(ly, p), u0)

        def F(x: NDArray[np.float64]) -> NDArray[np.float64]:
            return run(x)[Ns - ly:].reshape(-1)

        x = np.zeros(ly * p)
        with np.errstate(over="ignore", invalid="ignore"):
            for _ in range(max_iter):
                fx = F(x)
                g = x - fx
                scale = max(1.0, float(np.max(np.abs(fx))) if np.all(np.isfinite(fx)) else 1.0)
                if not np.all(np.isfinite(g)) or np.max(np.abs(g)) <= tol * scale:
                    break
                h = 1e-7 * max(1.0, float(np.max(np.abs(x))))
                J = np.eye(x.size) - np.column_stack([(F(x + h * e) - fx) / h for e in np.eye(x.size)])
                try:
                    x_new = x - np.linalg.solve(J, g)
                except np.linalg.LinAlgError:
                    x_new = fx
                g_new = x_new - F(x_new)
                if not np.all(np.isfinite(g_new)) or np.max(np.abs(g_new)) >= np.max(np.abs(g)):
                    x_new = fx  # Newton did not help: one period of plain iteration
                x = x_new
        return run(x)

    def i_eval(self, u: ArrayLike, y: ArrayLike, kind: str = "simulate") -> NDArray[np.float64]:
        """The fit measure (2.136) (:func:`crident.signals.metrics.i_eval`) of the model on a record, per output, in
        percent.

        Parameters
        ----------
        u, y : array_like, shapes (N, m) and (N, p)
        kind : {"simulate", "predict"}
            ``"simulate"`` (default): ``yhat`` is the free run from rest (as the design predictors use the
            model); ``"predict"``: the one-step prediction.
        """
        if kind == "simulate":
            return i_eval(y, self.simulate(u))
        if kind == "predict":
            return i_eval(y, self.predict(u, y))
        raise InputError(f"kind must be 'simulate' or 'predict', got {kind!r}")

    def describe(self) -> dict[str, Any]:
        """JSON-ready description (orders, shape, sampling time, parameters)."""
        p, m = self.shape
        return {"model": "NARX", "name": self.name, "p": p, "m": m, "T": self.T,
                "orders": [o.describe() for o in self.orders], "n_parameters": self.n_parameters,
                "theta": [t.tolist() for t in self.theta]}

    def _check_T(self, T: float | None) -> None:
        if T is not None and not math.isclose(require_finite("T", T, positive=True), self.T, rel_tol=1e-12):
            raise InputError(f"T = {T} differs from the NARX model's sampling time {self.T}")
