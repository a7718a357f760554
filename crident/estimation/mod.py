"""Model-on-Demand (MoD) estimation: local polynomial regression with an adaptive bandwidth, thesis
Chapter 5, Section 2, (5.1)-(5.5), after Stenman, Gustafsson and Ljung (1996), "Just in time models for
dynamical systems", and Stenman (1999).

The data ``(phi_i, y_i)``, ``i = 1 .. N``, are stored.  A prediction at a query point ``phi`` solves the
weighted least-squares problem (5.3)

    beta_hat = argmin_beta  sum_i  w_i (y_i - m(phi_i, beta))^2,   w_i = pi_i W(||phi_i - phi||_M / h),

with the local model (5.4) ``m(phi_i, beta) = beta_0 + beta_1^T (phi_i - phi)`` (local linear, order 1),
plus ``sum_{a <= b} beta_ab (phi_i - phi)_a (phi_i - phi)_b`` (local quadratic, order 2), or ``beta_0`` alone
(local constant, order 0).  The prediction is (5.5) ``y_hat = beta_0``.  ``pi_i`` are optional prior
weights (``1 / sigma_i^2`` when the noise variances are known), ``W`` a kernel of the names in
:data:`KERNELS`, and ``||x||_M = sqrt(x^T M x)`` a scaled distance (by default ``M = diag(1 / std_a^2)``,
the standard deviation of every regressor coordinate in the data).

**Adaptive bandwidth.**  The neighbours are the ``k`` points nearest to ``phi`` in ``||.||_M``
(``scipy.spatial.cKDTree`` on the scaled coordinates ``z = L^T phi``, ``M = L L^T``); the bandwidth is
``h_k = (1 + BANDWIDTH_MARGIN) d_(k)``, the distance of the ``k``-th neighbour, so that the ``k``-th point
still has a (small) weight with the compact kernels.  ``k`` runs over ``n_candidates`` values spaced
geometrically from ``k_min`` to ``k_max`` (every integer when they are fewer), and the ``k`` that
minimises a *localized* criterion of the local fit is kept.  With the local residuals
``r_i = y_i - m(phi_i, beta_hat)`` of the ``k`` neighbours, the kernel weights ``kappa_i = W(d_i / h_k)``,
the effective number of points ``n_k = sum_i kappa_i``, the local parameter count ``d`` and the local noise
variance ``s_k^2 = sum_i w_i r_i^2 / sum_i w_i``:

* ``criterion="gcv"`` (default), the localized generalized cross-validation
  ``GCV(k) = s_k^2 / (1 - d / n_k)^2``; with the uniform kernel and no prior weights it is the ordinary
  GCV ``(RSS / k) / (1 - d / k)^2`` of the ``k``-point least-squares fit (the trace of its hat matrix is
  ``d``);
* ``criterion="aic"``, the localized Akaike criterion ``AIC(k) = log(s_k^2) + 2 d / n_k``;
* ``criterion="cp"``, the localized Mallows criterion for known noise variances ``sigma_i^2`` (then
  ``w_i = kappa_i / sigma_i^2``): ``Cp(k) = (sum_i w_i r_i^2 - n_k + 2 tau_k) / n_k`` with
  ``tau_k = tr((X^T W X)^+ X^T diag(kappa w) X)``.  Since ``E sum_i w_i r_i^2 = n_k - tau_k`` for pure noise
  and ``tau_k`` is also the kernel-weighted sum of the fitted values' variances over ``sigma_i^2``, it is an
  unbiased estimate of the kernel-weighted mean of ``MSE(y_hat_i) / sigma_i^2`` over the neighbourhood
  (``tau_k = d`` for the uniform kernel).  It needs ``noise_variance=``.

For GCV and AIC a candidate with ``n_k <= d`` scores ``+inf``; when every candidate does, the largest ``k`` is kept.

**Variance of the estimate.**  ``y_hat = sum_i l_i y_i`` with ``l = e_1^T (X^T W X)^+ X^T W``.  With known
noise variances ``sigma_i^2`` (``noise_variance=``; then ``pi_i = 1 / sigma_i^2``) the variance is
``sum_i l_i^2 sigma_i^2``; otherwise the noise is modelled as ``sigma^2 / pi_i`` and
``sigma^2`` is estimated locally as ``sum_i w_i r_i^2 / (n_k - d)``.

**Why no solver.**  Every prediction is its own small weighted least-squares problem (``d`` parameters,
at most ``k_max`` rows) whose solution is closed form; MoD needs one per prediction target at the rate of
about 1 ms (one per sample of a free-run simulation, one per MPC step).  Building a
:class:`~crident.formulations.Formulation` and solving it through the registry costs far more: the ARX fit
through the closed-form ``lstsq`` backend takes 13 ms (median, ``benchmarks/results_arx.md``), for every
candidate bandwidth of every prediction.  So this module computes the normal equations of all candidate
bandwidths at once with numpy (a pseudo-inverse of the equilibrated ``d x d`` Gram matrices) and imports
neither ``crident.formulations`` nor ``crident.solvers``; the models it produces are plain objects.  The
products are small: on a loaded machine a multithreaded BLAS can cost more than it gains
(``OPENBLAS_NUM_THREADS=1``; ``benchmarks/bench_mod.py``).

:class:`MoDModel` is the NARX form (5.1)-(5.2): the regressor of output sample ``t`` is
``phi(t) = [y(t-1) .. y(t-na), u(t-nk) .. u(t-nk-nb+1)]`` (lag-major, all channels of a lag together, as
:func:`crident.plants.arx.arx_regressors` but with ``+y``), one :class:`LocalPolynomial` over the stored
regressors and their KD-tree, with a bandwidth of its own for every output.
"""

from __future__ import annotations

import numbers
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.spatial import cKDTree

from crident.errors import InputError
from crident.plants.arx import arx_regressors, check_orders
from crident.record import ExperimentRecord
from crident.signals.metrics import i_eval

BANDWIDTH_MARGIN = 1e-2
"""The bandwidth of ``k`` neighbours is ``(1 + BANDWIDTH_MARGIN)`` times the ``k``-th distance."""

PINV_RCOND = 1e-12
"""Relative cutoff of the singular values of the local Gram matrix (a rank-deficient neighbourhood gives
the minimum-norm local fit)."""


def _tricube(u: NDArray[np.float64]) -> NDArray[np.float64]:
    a = 1.0 - u * u * u
    np.maximum(a, 0.0, out=a)
    return a * a * a


def _epanechnikov(u: NDArray[np.float64]) -> NDArray[np.float64]:
    a = 1.0 - u * u
    return np.maximum(a, 0.0, out=a)


def _gaussian(u: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.exp(-0.5 * u * u)


def _uniform(u: NDArray[np.float64]) -> NDArray[np.float64]:
    return (u <= 1.0).astype(float)


KERNELS: dict[str, Callable[[NDArray[np.float64]], NDArray[np.float64]]] = {
    "tricube": _tricube,
    "epanechnikov": _epanechnikov,
    "gaussian": _gaussian,
    "uniform": _uniform,
}
"""Kernels ``W(u)`` of the normalised distance ``u = d / h >= 0``, all with ``W(0) = 1``: tricube
``(1 - u^3)^3``, Epanechnikov ``1 - u^2`` (both zero for ``u >= 1``), Gaussian ``exp(-u^2 / 2)`` (truncated
to the ``k`` neighbours) and uniform (1 for ``u <= 1``)."""

CRITERIA = ("gcv", "aic", "cp")
"""Local bandwidth criteria (see the module notes)."""


def n_local_parameters(n: int, order: int) -> int:
    """Number ``d`` of parameters of a local polynomial of ``order`` (0, 1 or 2) in ``n`` regressors:
    ``1``, ``1 + n`` or ``1 + n + n (n + 1) / 2``."""
    return 1 + (n if order >= 1 else 0) + (n * (n + 1) // 2 if order >= 2 else 0)


def _int(value: Any, name: str, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or int(value) < low:
        raise InputError(f"{name} must be an integer >= {low}, got {value!r}")
    return int(value)


def _basis(D: NDArray[np.float64], order: int) -> NDArray[np.float64]:
    """Local polynomial basis of the offsets ``D`` (..., n): ``[1, D, D_a D_b (a <= b)]`` up to ``order``."""
    cols = [np.ones(D.shape[:-1] + (1,))]
    if order >= 1:
        cols.append(D)
    if order >= 2:
        a, b = np.triu_indices(D.shape[-1])
        cols.append(D[..., a] * D[..., b])
    return np.concatenate(cols, axis=-1)


def scaling_transform(X: NDArray[np.float64], scaling: Any) -> NDArray[np.float64]:
    """The matrix ``L`` (n, n) of the scaled coordinates ``z = phi L``, so that ``||z_a - z_b||_2 =
    ||phi_a - phi_b||_M`` with ``M = L L^T``.

    Parameters
    ----------
    X : ndarray, shape (N, n)
        Stored regressors.
    scaling : {"std", "none"} or array_like
        ``"std"``: ``M = diag(1 / std_a^2)`` (a constant coordinate keeps scale 1); ``"none"``: ``M = I``;
        an array of shape ``(n,)``: positive scales ``s_a`` (``M = diag(1 / s_a^2)``, distances in units of
        ``s``); an array of shape ``(n, n)``: the symmetric positive-definite ``M`` itself.
    """
    n = X.shape[1]
    if isinstance(scaling, str):
        if scaling == "none":
            return np.eye(n)
        if scaling == "std":
            s = X.std(axis=0)
            s = np.where(s > 0, s, 1.0)
            return np.diag(1.0 / s)
        raise InputError(f"scaling must be 'std', 'none', positive scales (n,) or a positive-definite matrix "
                         f"(n, n), got {scaling!r}")
    S = np.asarray(scaling, dtype=float)
    if S.shape == (n,):
        if not np.all(np.isfinite(S) & (S > 0)):
            raise InputError(f"scaling: the per-coordinate scales must be finite and > 0, got {S.tolist()}")
        return np.diag(1.0 / S)
    if S.shape == (n, n):
        if not (np.all(np.isfinite(S)) and np.allclose(S, S.T, rtol=1e-12, atol=0.0)):
            raise InputError("scaling: the distance matrix M must be finite and symmetric")
        try:
            return np.linalg.cholesky(S)
        except np.linalg.LinAlgError:
            raise InputError("scaling: the distance matrix M must be positive definite") from None
    raise InputError(f"scaling must be 'std', 'none', an array of shape ({n},) or ({n}, {n}), got shape {S.shape}")


@dataclass(frozen=True)
class LocalEstimate:
    """The MoD estimates at ``Q`` query points for ``q`` response columns.

    Attributes
    ----------
    estimate : ndarray, shape (Q, q)
        ``y_hat = beta_0`` (5.5).
    variance : ndarray, shape (Q, q)
        Variance of ``y_hat`` (known noise variances, or the local estimate of ``sigma^2``; see the module).
    k : ndarray of int, shape (Q, q)
        Number of neighbours chosen.
    bandwidth : ndarray, shape (Q, q)
        Bandwidth ``h`` in scaled distance units.
    criterion : ndarray, shape (Q, q)
        Value of the local criterion at the chosen ``k``.
    gradient : ndarray, shape (Q, q, n)
        ``beta_1``, the local linearisation ``d y_hat / d phi`` (zeros for order 0).
    """

    estimate: NDArray[np.float64]
    variance: NDArray[np.float64]
    k: NDArray[np.int64]
    bandwidth: NDArray[np.float64]
    criterion: NDArray[np.float64]
    gradient: NDArray[np.float64]


class LocalPolynomial:
    """Local polynomial (MoD) regression over stored data with an adaptive bandwidth (see the module notes).

    Parameters
    ----------
    X : array_like, shape (N, n)
        Stored regressors ``phi_i`` (finite).
    y : array_like, shape (N,) or (N, q)
        Stored responses (finite); each column gets its own bandwidth unless ``joint``.
    order : int, optional
        0 (local constant), 1 (local linear (5.4), default) or 2 (local quadratic).
    kernel : str, optional
        A name of :data:`KERNELS` (default ``"tricube"``).
    k_min, k_max : int, optional
        Range of the number of neighbours.  ``d <= k_min <= k_max <= N`` with ``d`` the local parameter count
        (:func:`n_local_parameters`).  Defaults: ``k_min = min(N, 2 d + 2)``, ``k_max = min(N, max(k_min, 20 d))``.
    scaling : str or array_like, optional
        Distance scaling (:func:`scaling_transform`; default ``"std"``).
    criterion : {"gcv", "aic"}, optional
        Local bandwidth criterion (default ``"gcv"``).
    n_candidates : int, optional
        Number of ``k`` values tried between ``k_min`` and ``k_max`` (geometric; default 12).
    weights : array_like, shape (N,), optional
        Prior weights ``pi_i > 0`` (noise variance ``sigma^2 / pi_i``).
    noise_variance : array_like, shape (N,) or (N, q), optional
        Known noise variances ``sigma_i^2 > 0`` of the responses; then ``pi_i = 1 / sigma_i^2`` (per column)
        and the variance of the estimate uses them.  Not together with ``weights``.
    joint : bool, optional
        One bandwidth for all columns, by the criterion of the summed residual powers (the complex least
        squares of a real and an imaginary part).

    Raises
    ------
    InputError
        Non-finite data, shapes that do not match, an unknown kernel or criterion, an order not in 0..2,
        ``k_min > k_max``, ``k_min`` below ``d``, ``k_max`` above ``N``, or bad weights or scaling.
    """

    def __init__(self, X: ArrayLike, y: ArrayLike, *, order: int = 1, kernel: str = "tricube",
                 k_min: int | None = None, k_max: int | None = None, scaling: Any = "std",
                 criterion: str = "gcv", n_candidates: int = 12, weights: ArrayLike | None = None,
                 noise_variance: ArrayLike | None = None, joint: bool = False) -> None:
        X = np.asarray(X, dtype=float)
        if X.ndim == 1:
            X = X[:, None]
        if X.ndim != 2 or X.shape[0] < 1 or X.shape[1] < 1:
            raise InputError(f"X must have shape (N, n) with N, n >= 1, got {np.shape(X)}")
        if not np.all(np.isfinite(X)):
            row = int(np.argwhere(~np.isfinite(X))[0, 0])
            raise InputError(f"X must hold finite regressors: row {row} is not finite")
        Y = np.asarray(y, dtype=float)
        self.squeeze = Y.ndim == 1
        if Y.ndim == 1:
            Y = Y[:, None]
        if Y.ndim != 2 or Y.shape[0] != X.shape[0]:
            raise InputError(f"y must have shape (N={X.shape[0]},) or (N, q), got {np.shape(y)}")
        if not np.all(np.isfinite(Y)):
            row = int(np.argwhere(~np.isfinite(Y))[0, 0])
            raise InputError(f"y must hold finite responses: row {row} is not finite")
        N, n = X.shape
        self.order = _int(order, "order", 0)
        if self.order > 2:
            raise InputError(f"order must be 0 (local constant), 1 (local linear) or 2 (local quadratic), got {order}")
        if kernel not in KERNELS:
            raise InputError(f"kernel must be one of {', '.join(KERNELS)}, got {kernel!r}")
        if criterion not in CRITERIA:
            raise InputError(f"criterion must be one of {', '.join(CRITERIA)}, got {criterion!r}")
        self.kernel, self.criterion = kernel, criterion
        d = n_local_parameters(n, self.order)
        self.d = d
        k_min = min(N, 2 * d + 2) if k_min is None else _int(k_min, "k_min", 1)
        k_max = min(N, max(k_min, 20 * d)) if k_max is None else _int(k_max, "k_max", 1)
        if k_min > k_max:
            raise InputError(f"k_min must be <= k_max, got k_min = {k_min} > k_max = {k_max}")
        if k_min < d:
            raise InputError(f"k_min = {k_min} is below the number of local parameters d = {d} (order {self.order} "
                             f"in {n} regressors)")
        if k_max > N:
            raise InputError(f"k_max = {k_max} is above the number of stored data N = {N}")
        self.k_min, self.k_max = k_min, k_max
        nc = _int(n_candidates, "n_candidates", 1)
        cand = np.unique(np.round(np.geomspace(k_min, k_max, nc)).astype(np.int64)) if nc > 1 else np.array([k_max])
        if k_max - k_min + 1 <= nc:
            cand = np.arange(k_min, k_max + 1, dtype=np.int64)
        self.candidates = cand
        q = Y.shape[1]
        if weights is not None and noise_variance is not None:
            raise InputError("weights and noise_variance cannot both be given (noise_variance sets the weights)")
        self.known_variance = noise_variance is not None
        if criterion == "cp" and not self.known_variance:
            raise InputError("criterion='cp' needs the noise variances (noise_variance=)")
        if noise_variance is not None:
            V = np.asarray(noise_variance, dtype=float)
            if V.ndim == 1:
                V = np.repeat(V[:, None], q, axis=1)
            if V.shape != (N, q) or not np.all(np.isfinite(V) & (V > 0)):
                raise InputError(f"noise_variance must be finite and > 0 with shape (N={N},) or ({N}, {q})")
            self.sigma2 = V
            P = 1.0 / V
        else:
            P = np.ones((N, 1)) if weights is None else np.asarray(weights, dtype=float)
            if P.ndim == 1:
                P = P[:, None]
            if P.shape != (N, 1) or not np.all(np.isfinite(P) & (P > 0)):
                raise InputError(f"weights must be finite and > 0 with shape (N={N},)")
            P = np.repeat(P, q, axis=1)
            self.sigma2 = None
        self.prior = P
        self._groups = [np.arange(q)] if np.all(P == P[:, :1]) else [np.array([c]) for c in range(q)]
        self._unit_prior = bool(np.all(P == 1.0))
        self._inside = (np.arange(k_max)[None, :] < cand[:, None]).astype(float)  # (C, K): the k_c nearest
        self.joint = bool(joint)
        self.L = scaling_transform(X, scaling)
        self.X, self.Y, self.Z = X, Y, X @ self.L
        self.tree = cKDTree(self.Z)

    @property
    def n(self) -> int:
        """Number of regressors."""
        return int(self.X.shape[1])

    @property
    def N(self) -> int:
        """Number of stored data."""
        return int(self.X.shape[0])

    def predict(self, x: ArrayLike) -> LocalEstimate:
        """MoD estimates at the query points ``x``, shape ``(n,)`` or ``(Q, n)`` (see :class:`LocalEstimate`)."""
        x = np.asarray(x, dtype=float)
        if x.ndim == 1:
            x = x[None, :]
        if x.ndim != 2 or x.shape[1] != self.n:
            raise InputError(f"x must have shape ({self.n},) or (Q, {self.n}), got {np.shape(x)}")
        if not np.all(np.isfinite(x)):
            raise InputError("x must hold finite query points")
        Q, q = x.shape[0], self.Y.shape[1]
        est, var, crit, band = (np.empty((Q, q)) for _ in range(4))
        kk = np.empty((Q, q), dtype=np.int64)
        grad = np.zeros((Q, q, self.n))
        dist, idx = self.tree.query(x @ self.L, k=self.k_max)
        dist = np.asarray(dist).reshape(Q, self.k_max)
        idx = np.asarray(idx).reshape(Q, self.k_max)
        for t in range(Q):
            e, v, k, h, c, g = self._local(x[t], dist[t], idx[t])
            est[t], var[t], kk[t], band[t], crit[t], grad[t] = e, v, k, h, c, g
        return LocalEstimate(est, var, kk, band, crit, grad)

    def _local(self, x: NDArray[np.float64], dist: NDArray[np.float64], idx: NDArray[np.int64]) -> tuple[Any, ...]:
        """All candidate bandwidths of one query at once; returns the chosen per-column quantities.

        The sums over the neighbours are matrix products of the candidates' weights ``(C, K)`` with
        per-neighbour products (``B_j B_j^T``, ``B_j y_j``, ``y_j^2``: ``(K, d^2 + d q + q)``, one BLAS product),
        so each candidate costs one row; the weighted residual power follows from the normal equations,
        ``sum_j w_j r_j^2 = sum_j w_j y_j^2 - beta^T X^T W y`` (the responses are first centred on the nearest
        neighbour's, against cancellation).
        """
        cand, d = self.candidates, self.d
        C = cand.size
        h = (1.0 + BANDWIDTH_MARGIN) * dist[cand - 1]
        h[h <= 0] = 1.0  # all k neighbours on the query point: equal weights
        kappa = KERNELS[self.kernel](dist[None, :] * (1.0 / h)[:, None])
        kappa *= self._inside
        n_eff = kappa.sum(axis=1)  # (C,)
        Yn = self.Y[idx]
        q = Yn.shape[1]
        y0 = Yn[0].copy()
        Yc = Yn - y0
        # offsets in scaled coordinates over the widest bandwidth (beta_0 does not depend on the column
        # scaling; the Gram matrices are equilibrated below)
        h_ref = h[-1]
        B = _basis((self.X[idx] - x) @ (self.L / h_ref), self.order)  # (K, d)
        BB = (B[:, :, None] * B[:, None, :]).reshape(-1, d * d)  # (K, d^2)
        est, wr2, wsum, lev, tau = (np.empty((C, q)) for _ in range(5))
        grad = np.zeros((C, self.n, q))
        for g in self._groups:
            ng = len(g)
            Yg = Yc[:, g]  # (K, |g|)
            w = kappa if self._unit_prior else kappa * self.prior[idx, g[0]]  # (C, K)
            M = np.concatenate([BB, (B[:, :, None] * Yg[:, None, :]).reshape(-1, d * ng), Yg * Yg], axis=1)
            S = w @ M
            G = S[:, :d * d].reshape(C, d, d)
            rhs = S[:, d * d:d * d + d * ng].reshape(C, d, ng)
            sc = 1.0 / np.sqrt(np.maximum(G.reshape(C, -1)[:, ::d + 1], 1e-300))  # equilibration
            E = sc[:, :, None] * sc[:, None, :]
            Gi = np.linalg.pinv(G * E, rcond=PINV_RCOND) * E
            beta = Gi @ rhs  # (C, d, |g|)
            est[:, g] = beta[:, 0, :] + y0[g]
            wr2[:, g] = np.maximum(S[:, d * d + d * ng:] - np.sum(beta * rhs, axis=1), 0.0)
            wsum[:, g] = w.sum(axis=1)[:, None]
            if self.order >= 1:
                grad[:, :, g] = beta[:, 1:1 + self.n, :]
            if self.criterion == "cp":  # tau = tr(G^+ sum_j kappa_j w_j B_j B_j^T)
                tau[:, g] = np.einsum("cij,cji->c", Gi, ((kappa * w) @ BB).reshape(C, d, d))[:, None]
            # y_hat = sum_j l_j y_j with l_j = w_j B_j^T e1, so sum_j l_j^2 v_j = e1^T (sum_j w_j^2 v_j B_j B_j^T) e1
            e1 = Gi[:, 0, :]
            for c in g:
                v = self.sigma2[idx, c] if self.known_variance else \
                    (1.0 if self._unit_prior else 1.0 / self.prior[idx, c])
                S2 = ((w * w * v) @ BB).reshape(C, d, d)
                lev[:, c] = np.einsum("cd,cde,ce->c", e1, S2, e1)
                if not self.known_variance:  # the same for every column of the group
                    lev[:, g] = lev[:, [c]]
                    break
        scale = np.maximum(np.mean(Yc**2, axis=0), 1e-300)  # a floor for exact fits (log of zero)
        s2 = np.maximum(wr2 / wsum, 1e-30 * scale)
        if self.joint:
            s2 = np.repeat(s2.sum(axis=1, keepdims=True), q, axis=1)
        ok = n_eff > d if self.criterion != "cp" else np.ones(C, dtype=bool)
        with np.errstate(divide="ignore", invalid="ignore"):
            if self.criterion == "gcv":
                score = s2 / (1.0 - d / n_eff[:, None]) ** 2
            elif self.criterion == "aic":
                score = np.log(s2) + 2.0 * d / n_eff[:, None]
            else:
                cp = wr2 - n_eff[:, None] + 2.0 * tau
                if self.joint:
                    cp = np.repeat(cp.sum(axis=1, keepdims=True) / q, q, axis=1)
                score = cp / n_eff[:, None]
        score[~ok] = np.inf
        best = np.argmin(score, axis=0)  # (q,)
        best[np.all(np.isinf(score), axis=0)] = C - 1
        cols = np.arange(q)
        if self.known_variance:
            var = lev[best, cols]
        else:
            var = wr2[best, cols] / np.maximum(n_eff[best] - d, 1.0) * lev[best, cols]
        g_out = (grad[best, :, cols] / h_ref) @ self.L.T  # (q, n): d y_hat / d phi
        return est[best, cols], var, cand[best], h[best], score[best, cols], g_out


def lagged_regressors(u: ArrayLike, y: ArrayLike, na: int, nb: int, nk: int) -> tuple[NDArray[np.float64],
                                                                                      NDArray[np.float64]]:
    """The NARX regressors (5.2) of a record and their targets.

    Returns
    -------
    Phi : ndarray, shape (N - n0, na p + nb m)
        Row ``t - n0`` is ``[y(t-1) .. y(t-na), u(t-nk) .. u(t-nk-nb+1)]`` (each lag's channels together),
        ``n0 = max(na, nk + nb - 1)``.
    Y : ndarray, shape (N - n0, p)
        ``y(t)``.
    """
    Phi, Y = arx_regressors(u, y, na, nb, nk)
    p = Y.shape[1]
    Phi[:, :na * p] *= -1.0  # arx_regressors carries -y (the ARX sign convention)
    return Phi, Y


class MoDModel:
    """A Model-on-Demand NARX model (5.1)-(5.2): the fitted model is the stored data.

    Parameters
    ----------
    na : int, optional
        Output lags (``>= 0``; default 1).
    nb : int, optional
        Input lags (``>= 1``; default 1).
    nk : int, optional
        Input delay, samples (``>= 0``; default 1).
    order, kernel, k_min, k_max, scaling, criterion, n_candidates
        As in :class:`LocalPolynomial`.  The thesis' MoD models of the column (Table 13) use order 1,
        ``k_min = 20``, ``k_max = 756``; ``k_max`` must not exceed the regressor rows of the record.
        ``k_min > k_max`` is refused here, before any data; ``k_min`` below the local parameter count ``d``
        and either bound above the record's regressor rows in :meth:`fit`.

    Notes
    -----
    The input lags follow the brief of issue 12: ``nb`` terms ``u(t-nk) .. u(t-nk-nb+1)`` (the printed (5.2)
    ends at ``u(t-nb-nk)``, which would be ``nb + 1`` terms).  Predictions at the stored regressors include
    the stored sample itself (no leave-one-out): judge a model on a separate validation record.

    Attributes
    ----------
    estimator_ : LocalPolynomial
        The local estimator over the stored regressors (one bandwidth per output), after :meth:`fit`.
    n0 : int
        ``max(na, nk + nb - 1)``, the first sample whose regressor lies inside a record.
    """

    def __init__(self, na: int = 1, nb: int = 1, nk: int = 1, *, order: int = 1, kernel: str = "tricube",
                 k_min: int | None = None, k_max: int | None = None, scaling: Any = "std",
                 criterion: str = "gcv", n_candidates: int = 12) -> None:
        self.na, self.nb, self.nk = check_orders(na, nb, nk)
        self.n0 = max(self.na, self.nk + self.nb - 1)
        k_lo = None if k_min is None else _int(k_min, "k_min", 1)
        k_hi = None if k_max is None else _int(k_max, "k_max", 1)
        if k_lo is not None and k_hi is not None and k_lo > k_hi:  # refused before any data are read
            raise InputError(f"k_min must be <= k_max, got k_min = {k_lo} > k_max = {k_hi}")
        self.options = dict(order=order, kernel=kernel, k_min=k_min, k_max=k_max, scaling=scaling,
                            criterion=criterion, n_candidates=n_candidates)
        self.estimator_: LocalPolynomial | None = None

    def __repr__(self) -> str:
        return f"MoDModel(na={self.na}, nb={self.nb}, nk={self.nk}, order={self.options['order']})"

    def fit(self, u: Any, y: ArrayLike | None = None, T: float | None = None, *, period: int | None = None,
            skip: int = 0) -> MoDModel:
        """Store the regressors (5.2) of a record, or of ``u`` (N, m), ``y`` (N, p) at sampling time ``T``
        (minutes; default 1 for raw arrays, the record's otherwise).

        A :class:`crident.record.ExperimentRecord` of several experiments stores the regressors of each
        (no lag crosses an experiment boundary).  ``skip`` drops whole cycles at the start of every experiment
        (``record.cycles(skip)``; ``period`` gives raw arrays theirs).

        Raises
        ------
        InputError
            Non-finite samples, an order the record cannot fill (no more than ``n0`` samples, or fewer
            regressor rows than ``k_min``/``k_max``: the message names the orders and the counts), or the
            estimator's refusals.
        """
        rec = ExperimentRecord.of(u, y, T=T, period=period)  # the one path: a record, or the arrays as one
        if skip:
            rec = rec.cycles(skip)
        T = rec.T
        parts = []
        for e, (ue, ye) in enumerate(rec.experiments):
            N = ue.shape[0]
            if N <= self.n0:
                where = "the record" if rec.n_experiments == 1 else f"experiment {e}"
                raise InputError(f"NARX order na={self.na}, nb={self.nb}, nk={self.nk} needs more than n0 = "
                                 f"{self.n0} samples to fill one regressor, {where} has {N}")
            parts.append(lagged_regressors(ue, ye, self.na, self.nb, self.nk))
        Phi, Y = (parts[0] if len(parts) == 1 else
                  (np.vstack([q[0] for q in parts]), np.vstack([q[1] for q in parts])))
        N = sum(rec.samples)
        k_max = self.options["k_max"]
        rows = Phi.shape[0]
        if k_max is not None and isinstance(k_max, numbers.Integral) and k_max > rows:
            raise InputError(f"k_max = {k_max} is above the {rows} regressor rows that NARX order na={self.na}, "
                             f"nb={self.nb}, nk={self.nk} fills from {N} samples")
        k_min = self.options["k_min"]
        if k_min is not None and isinstance(k_min, numbers.Integral) and k_min > rows:
            raise InputError(f"k_min = {k_min} is above the {rows} regressor rows that NARX order na={self.na}, "
                             f"nb={self.nb}, nk={self.nk} fills from {N} samples")
        self.m, self.p, self.T = rec.m, Y.shape[1], float(T)
        self.estimator_ = LocalPolynomial(Phi, Y, **self.options)
        return self

    def _check(self) -> LocalPolynomial:
        if self.estimator_ is None:
            raise InputError("MoDModel: call fit(u, y) first")
        return self.estimator_

    def _signals(self, u: ArrayLike, y: ArrayLike | None, rows: int | None = None) -> tuple[Any, Any]:
        u = np.asarray(u, dtype=float)
        if u.ndim == 1:
            u = u[:, None]
        if u.ndim != 2 or u.shape[1] != self.m or not np.all(np.isfinite(u)):
            raise InputError(f"u must be finite with shape (N, m={self.m}), got {np.shape(u)}")
        if y is None:
            return u, None
        y = np.asarray(y, dtype=float)
        if y.ndim == 1:
            y = y[:, None]
        want = u.shape[0] if rows is None else rows
        if y.ndim != 2 or y.shape != (want, self.p) or not np.all(np.isfinite(y)):
            raise InputError(f"y must be finite with shape ({want}, p={self.p}), got {np.shape(y)}")
        return u, y

    def predict(self, u: ArrayLike, y: ArrayLike) -> NDArray[np.float64]:
        """One-step-ahead predictions ``y_hat(t | t-1)`` from the measured record, shape ``(N, p)``; the first
        ``n0`` rows are ``nan`` (no regressor)."""
        est = self._check()
        u, y = self._signals(u, y)
        N = u.shape[0]
        out = np.full((N, self.p), np.nan)
        if N > self.n0:
            Phi, _ = lagged_regressors(u, y, self.na, self.nb, self.nk)
            out[self.n0:] = est.predict(Phi).estimate
        return out

    def regressor(self, u: NDArray[np.float64], y: NDArray[np.float64], t: int) -> NDArray[np.float64]:
        """The regressor (5.2) of sample ``t`` from the rows of ``y`` and ``u`` before it (``t >= n0``)."""
        ys = [y[t - i] for i in range(1, self.na + 1)]
        us = [u[t - self.nk - i] for i in range(self.nb)]
        return np.concatenate(ys + us) if ys or us else np.zeros(0)

    def simulate(self, u: ArrayLike, y_init: ArrayLike) -> NDArray[np.float64]:
        """Free-run simulation: the model's own past outputs in its regressors.

        Parameters
        ----------
        u : array_like, shape (N, m)
            Inputs.
        y_init : array_like, shape (n0, p)
            The first ``n0`` outputs (measured), which start the recursion.

        Returns
        -------
        ndarray, shape (N, p)
            ``y_init`` then the simulated outputs.
        """
        est = self._check()
        u, y0 = self._signals(u, y_init, rows=self.n0)
        N = u.shape[0]
        y = np.zeros((N, self.p))
        y[:self.n0] = y0[:N]
        for t in range(self.n0, N):
            y[t] = est.predict(self.regressor(u, y, t)).estimate[0]
        return y

    def i_eval(self, u: ArrayLike, y: ArrayLike, kind: str = "simulate") -> NDArray[np.float64]:
        """The fit measure (2.136), the percent unexplained variance (:func:`crident.signals.metrics.i_eval`), per
        output, of the model on the record ``(u, y)``, as :meth:`crident.plants.NARXModel.i_eval`.

        Parameters
        ----------
        u, y : array_like, shapes (N, m) and (N, p)
        kind : {"simulate", "predict"}
            ``"simulate"`` (default): the free run started from the first ``n0`` measured outputs (left out of
            the comparison); ``"predict"``: the one-step predictions.
        """
        u2, y2 = self._signals(u, y)
        if kind == "predict":
            yh = self.predict(u2, y2)
        elif kind == "simulate":
            yh = self.simulate(u2, y2[:self.n0])
            yh[:self.n0] = np.nan
        else:
            raise InputError(f"kind must be 'simulate' or 'predict', got {kind!r}")
        return i_eval(y2, yh)
