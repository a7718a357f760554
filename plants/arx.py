"""Multivariable ARX models ``A(q) y = B(q) u + e``: a plain object (numpy only, no solver).

Model
-----
With ``p`` outputs, ``m`` inputs and orders ``[na, nb, nk]``,

.. math::

    y(t) + A_1 y(t-1) + \\dots + A_{na} y(t-na) = B_1 u(t-nk) + \\dots + B_{nb} u(t-nk-nb+1) + e(t),

with ``A(q) = I + A_1 q^{-1} + ... + A_na q^{-na}`` monic (``A_k`` full ``(p, p)`` matrices: the outputs
are coupled, as MATLAB's ``arx`` with scalar orders expands them) and ``B(q) = sum_k B_k q^{-(nk+k-1)}``
(``B_k`` of shape ``(p, m)``).  Stacking the regressor

``phi(t) = [-y(t-1); ...; -y(t-na); u(t-nk); ...; u(t-nk-nb+1)]`` (length ``na p + nb m``)

gives ``y(t) = Theta^T phi(t) + e(t)`` with ``Theta^T = [A_1, ..., A_na, B_1, ..., B_nb]``, shape
``(na p + nb m, p)``: the same regressor for every output, one column of ``Theta`` per output.  This is
the parameterisation :func:`arx_regressors` and :mod:`crident.estimation` use.

Time is in the plant's units (minutes for the thesis plants); the model is discrete at the sampling
time ``T`` of the data it was fitted on, and its frequency responses follow the convention of
:class:`crident.plants.LinearPlant` (``line_response`` at ``z = exp(j 2 pi i / Ns)``).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from crident.plants.narx import NARXModel
from numpy.typing import ArrayLike, NDArray

from crident.errors import InputError, as_float_array, as_record, as_signal, require_finite, require_int

__all__ = ["ARXModel", "arx_regressors", "check_orders"]


def check_orders(na: Any, nb: Any, nk: Any) -> tuple[int, int, int]:
    """The orders ``(na, nb, nk)`` as ints: ``na >= 0``, ``nb >= 1``, ``nk >= 0`` (an :class:`InputError`
    names the bad one)."""
    return require_int("na", na, 0), require_int("nb", nb, 1), require_int("nk", nk, 0)


def arx_regressors(u: ArrayLike, y: ArrayLike, na: int, nb: int, nk: int, *,
                   checked: bool = False) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The ARX least-squares data ``Phi`` and ``Y`` of a record (see the module notes).

    Parameters
    ----------
    u : array_like, shape (N, m)
        Inputs.
    y : array_like, shape (N, p)
        Outputs (same ``N``).
    na, nb, nk : int
        Orders.
    checked : bool, optional
        ``u`` and ``y`` are already finite float64 arrays ``(N, m)`` and ``(N, p)`` (the experiments of an
        :class:`~crident.record.ExperimentRecord`, which checked them): skip the record check.

    Returns
    -------
    Phi : ndarray, shape (N - n0, na p + nb m)
        Row ``t - n0`` is ``phi(t)^T`` for ``t = n0 .. N-1``, ``n0 = max(na, nk + nb - 1)`` (the first
        sample whose regressor lies inside the record).
    Y : ndarray, shape (N - n0, p)
        ``y(t)`` for the same ``t``.
    """
    na, nb, nk = check_orders(na, nb, nk)
    if not checked:
        u, y = as_record(u, y)
    N = y.shape[0]
    n0 = max(na, nk + nb - 1)
    rows = max(N - n0, 0)
    t = np.arange(n0, n0 + rows)
    cols = [-y[t - k] for k in range(1, na + 1)] + [u[t - nk - k] for k in range(nb)]
    Phi = np.hstack(cols) if cols else np.zeros((rows, 0))
    return Phi, y[t].copy()


class ARXModel:
    """A discrete MIMO ARX model ``A(q) y = B(q) u + e`` (see the module notes).

    Parameters
    ----------
    A : array_like, shape (na, p, p)
        ``A_1 .. A_na`` (``A_0 = I`` is implied; ``na = 0`` gives an FIR model, shape ``(0, p, p)``).
    B : array_like, shape (nb, p, m)
        ``B_1 .. B_nb``, the coefficients of ``u(t-nk) .. u(t-nk-nb+1)``.
    nk : int
        Input delay in samples, ``>= 0``.
    T : float
        Sampling time (time units of the data, minutes for the thesis plants), ``> 0``.
    noise_variance : array_like, shape (p, p), optional
        Covariance of ``e`` (the estimator sets the residual covariance).
    covariance : array_like, shape (n_parameters, n_parameters), optional
        Covariance of ``vec(Theta)`` (columns of ``Theta`` stacked, one per output), set by the estimator.
    name : str
        Label.

    Attributes
    ----------
    na, nb, nk : int
        Orders.
    shape : tuple of int
        ``(p, m)``.
    """

    def __init__(self, A: ArrayLike, B: ArrayLike, nk: int, T: float, *, noise_variance: ArrayLike | None = None,
                 covariance: ArrayLike | None = None, name: str = "arx") -> None:
        Bv = as_float_array("B", B, ndim=3, min_rows=1, layout="(nb >= 1, p, m)")
        nb, p, m = Bv.shape
        Av = as_float_array("A", A)
        if Av.size == 0:
            Av = np.zeros((0, p, p))
        Av = as_float_array("A", Av, shape=(None, p, p), layout=f"(na, p={p}, p={p}) like B's p")
        self.A, self.B = Av.copy(), Bv.copy()
        self.na, self.nb = int(Av.shape[0]), int(nb)
        self.nk = require_int("nk", nk, 0)
        self.T = require_finite("T", T, positive=True)
        self.name = str(name)
        self.noise_variance = None if noise_variance is None else np.asarray(noise_variance, dtype=float)
        self.covariance = None if covariance is None else np.asarray(covariance, dtype=float)
        self.input_names = tuple(f"u{j + 1}" for j in range(m))
        self.output_names = tuple(f"y{i + 1}" for i in range(p))

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_theta(cls, theta: ArrayLike, na: int, nb: int, nk: int, p: int, m: int, T: float,
                   **kwargs: Any) -> ARXModel:
        """The model of a parameter matrix ``Theta`` (shape ``(na p + nb m, p)``, the module's layout) or
        its column-stacked vector ``vec(Theta)`` (``n_parameters`` entries)."""
        na, nb, nk = check_orders(na, nb, nk)
        n = na * p + nb * m
        th = as_float_array("theta", theta)
        if th.ndim == 1 and th.size == n * p:
            th = th.reshape(p, n).T
        if th.shape != (n, p):
            raise InputError(f"theta must have shape ({n}, {p}) or {n * p} entries for na={na}, nb={nb}, "
                             f"p={p}, m={m}, got {np.shape(theta)}")
        Tt = th.T  # (p, n) = [A_1 .. A_na, B_1 .. B_nb]
        A = np.stack([Tt[:, k * p:(k + 1) * p] for k in range(na)]) if na else np.zeros((0, p, p))
        B = np.stack([Tt[:, na * p + k * m: na * p + (k + 1) * m] for k in range(nb)])
        return cls(A, B, nk, T, **kwargs)

    @property
    def theta(self) -> NDArray[np.float64]:
        """``Theta``, shape ``(na p + nb m, p)`` (module layout)."""
        return np.hstack([*self.A, *self.B]).T.copy()

    @property
    def shape(self) -> tuple[int, int]:
        """``(p, m)``: outputs and inputs."""
        return int(self.B.shape[1]), int(self.B.shape[2])

    @property
    def orders(self) -> tuple[int, int, int]:
        """``(na, nb, nk)``."""
        return self.na, self.nb, self.nk

    @property
    def n_parameters(self) -> int:
        """Free parameters ``p (na p + nb m)``."""
        p, m = self.shape
        return p * (self.na * p + self.nb * m)

    @property
    def standard_errors(self) -> NDArray[np.float64] | None:
        """Standard errors of ``Theta`` (shape ``(na p + nb m, p)``), or ``None`` without a covariance."""
        if self.covariance is None:
            return None
        p = self.shape[0]
        return np.sqrt(np.clip(np.diag(self.covariance), 0.0, None)).reshape(p, -1).T

    def __repr__(self) -> str:
        p, m = self.shape
        return f"<ARXModel {self.name!r} p={p} m={m} na={self.na} nb={self.nb} nk={self.nk} T={self.T:g}>"

    # ------------------------------------------------------------------ time domain
    @property
    def _lags(self) -> int:
        """Input lags the state holds: ``nk + nb - 1`` (the largest lag of ``u``)."""
        return self.nk + self.nb - 1

    def _input_lag_coefficients(self) -> NDArray[np.float64]:
        """``Bbar_k`` for lags ``k = 0 .. nk + nb - 1``, shape ``(nk + nb, p, m)`` (zeros below ``nk``)."""
        p, m = self.shape
        out = np.zeros((self.nk + self.nb, p, m))
        out[self.nk:] = self.B
        return out

    def predict(self, u: ArrayLike, y: ArrayLike) -> NDArray[np.float64]:
        """One-step-ahead prediction ``yhat(t) = y(t) - A(q) y(t) + B(q) u(t)`` from measured data.

        Parameters
        ----------
        u : array_like, shape (N, m)
        y : array_like, shape (N, p)

        Returns
        -------
        ndarray, shape (N, p)
            ``yhat(t)`` for ``t >= n0 = max(na, nk + nb - 1)``; the first ``n0`` rows, whose regressor
            reaches before the record, are NaN.
        """
        p, m = self.shape
        u, y = as_record(u, y, m, p)
        Phi, _ = arx_regressors(u, y, self.na, self.nb, self.nk)
        out = np.full((y.shape[0], p), np.nan)
        n0 = y.shape[0] - Phi.shape[0]
        out[n0:] = Phi @ self.theta
        return out

    def simulate(self, u: ArrayLike, y0: ArrayLike | None = None, u0: ArrayLike | None = None) -> NDArray[np.float64]:
        """Free-run simulation ``A(q) y = B(q) u`` (no noise).

        Parameters
        ----------
        u : array_like, shape (N, m)
            Inputs ``u(0) .. u(N-1)``.
        y0 : array_like, shape (na, p), optional
            Past outputs ``y(-na) .. y(-1)`` in time order; default zero.
        u0 : array_like, shape (nk + nb - 1, m), optional
            Past inputs ``u(-(nk+nb-1)) .. u(-1)`` in time order; default zero.

        Returns
        -------
        ndarray, shape (N, p)
            ``y(0) .. y(N-1)``.

        Notes
        -----
        Runs as the equivalent linear NARX (:meth:`crident.plants.NARXModel.from_arx`), whose recursion applies
        the input terms to all samples at once and the ``A`` polynomial as one matrix per sample.
        """
        p, m = self.shape
        u = as_signal("u", u, m)
        L = self._lags
        yp = np.zeros((self.na, p)) if y0 is None else as_signal("y0", y0, p)
        up = np.zeros((L, m)) if u0 is None else as_signal("u0", u0, m)
        if yp.shape[0] != self.na:
            raise InputError(f"y0 must have na={self.na} rows (past outputs), got {yp.shape[0]}")
        if up.shape[0] != L:
            raise InputError(f"u0 must have nk + nb - 1 = {L} rows (past inputs), got {up.shape[0]}")
        return NARXModel.from_arx(self).simulate(u, yp, up)  # the one lagged recursion of the plants

    def discretize(self, T: float | None = None) -> tuple[NDArray[np.float64], NDArray[np.float64],
                                                          NDArray[np.float64], NDArray[np.float64]]:
        """A discrete state-space realisation ``x+ = A x + B u``, ``y = C x + D u`` (as
        :meth:`crident.plants.LinearPlant.discretize` returns it).

        Parameters
        ----------
        T : float, optional
            Must equal the model's sampling time (an ARX model is discrete; it is not resampled).

        Returns
        -------
        A : ndarray, shape (n, n)
        B : ndarray, shape (n, m)
        C : ndarray, shape (p, n)
        D : ndarray, shape (p, m)
            ``B_1`` when ``nk = 0``, else zero.

        Notes
        -----
        The state is the non-minimal ``x(t) = [y(t-1); ...; y(t-na); u(t-1); ...; u(t-nk-nb+1)]``
        (``n = na p + (nk + nb - 1) m``), so ``y(t) = C x(t) + D u(t)`` is the difference equation and
        a zero state is the model at rest.
        """
        self._check_T(T)
        p, m = self.shape
        na, L = self.na, self._lags
        n = na * p + L * m
        Bbar = self._input_lag_coefficients()
        C = np.zeros((p, n))
        for k in range(1, na + 1):
            C[:, (k - 1) * p:k * p] = -self.A[k - 1]
        for k in range(1, L + 1):
            C[:, na * p + (k - 1) * m: na * p + k * m] = Bbar[k]
        D = Bbar[0].copy()
        A = np.zeros((n, n))
        B = np.zeros((n, m))
        if na:
            A[0:p] = C  # y(t) enters the first output slot
            B[0:p] = D
            for k in range(1, na):
                A[k * p:(k + 1) * p, (k - 1) * p:k * p] = np.eye(p)
        if L:
            o = na * p
            B[o:o + m] = np.eye(m)
            for k in range(1, L):
                A[o + k * m:o + (k + 1) * m, o + (k - 1) * m:o + k * m] = np.eye(m)
        return A, B, C, D

    def _check_T(self, T: float | None) -> None:
        if T is not None and not math.isclose(require_finite("T", T, positive=True), self.T, rel_tol=1e-12):
            raise InputError(f"T = {T} differs from the ARX model's sampling time {self.T}: a discrete model is "
                             "evaluated at the sampling time it was fitted at")

    # ------------------------------------------------------------------ frequency domain
    def response_z(self, z: ArrayLike) -> NDArray[np.complex128]:
        """``A(z)^-1 B(z)`` at complex points ``z`` (shape ``(nz,)``): ``(nz, p, m)`` complex."""
        zz = np.atleast_1d(np.asarray(z, dtype=complex))
        p, m = self.shape
        zi = 1.0 / zz
        Az = np.broadcast_to(np.eye(p, dtype=complex), (zz.size, p, p)).copy()
        for k in range(1, self.na + 1):
            Az += zi[:, None, None] ** k * self.A[k - 1][None]
        Bz = np.zeros((zz.size, p, m), dtype=complex)
        for k in range(self.nb):
            Bz += zi[:, None, None] ** (self.nk + k) * self.B[k][None]
        return np.linalg.solve(Az, Bz)

    def frequency_response(self, w: ArrayLike) -> NDArray[np.complex128]:
        """Frequency response at ``z = exp(j w T)`` with the model's own sampling time ``T`` (a discrete system:
        the convention of python-control and :mod:`crident.systems`).

        Parameters
        ----------
        w : array_like, shape (nw,)
            Frequencies (rad per time unit, rad/min for the thesis plants).

        Returns
        -------
        ndarray, shape (nw, p, m)
        """
        w_arr = np.atleast_1d(np.asarray(w, dtype=float))
        if w_arr.ndim != 1 or not np.all(np.isfinite(w_arr)):
            raise InputError("w must be a scalar or 1-D array of finite frequencies")
        return self.response_z(np.exp(1j * w_arr * self.T))

    def line_response(self, indices: ArrayLike, Ns: int, T: float) -> NDArray[np.complex128]:
        """Response on DFT lines, ``z = exp(j 2 pi i_l / Ns)`` (the :class:`LinearPlant` convention).

        Parameters
        ----------
        indices : array_like of int, shape (n,)
        Ns : int
            Period in samples, ``>= 1``.
        T : float
            Sampling time; must equal the model's.

        Returns
        -------
        ndarray, shape (n, p, m)
        """
        self._check_T(T)
        Ns = require_int("Ns", Ns, 1)
        idx = np.atleast_1d(np.asarray(indices))
        if idx.ndim != 1 or not (np.issubdtype(idx.dtype, np.integer) or idx.size == 0):
            raise InputError("indices must be a 1-D array of integer DFT bin indices")
        return self.response_z(np.exp(2j * np.pi * idx.astype(float) / Ns))

    def periodic_steady_state(self, u: ArrayLike, T: float | None = None) -> NDArray[np.float64]:
        """Periodic steady-state output for one period ``u`` (shape ``(Ns, m)``): ``irfft(H rfft(u))``."""
        self._check_T(T)
        p, m = self.shape
        u = as_signal("u", u, m)
        Ns = u.shape[0]
        U = np.fft.rfft(u, axis=0)
        H = self.line_response(np.arange(U.shape[0]), Ns, self.T)
        return np.fft.irfft(np.einsum("kpm,km->kp", H, U), n=Ns, axis=0)

    def gain(self) -> NDArray[np.float64]:
        """Steady-state gain ``A(1)^-1 B(1)``, shape ``(p, m)``.

        Raises
        ------
        InputError
            ``A(1) = I + sum A_k`` is singular (the model integrates: no finite gain).
        """
        p, _m = self.shape
        A1 = np.eye(p) + self.A.sum(axis=0)
        s = np.linalg.svd(A1, compute_uv=False)
        if s[-1] <= 1e-12 * max(s[0], 1.0):
            raise InputError(f"the ARX model {self.name!r} has a singular A(1) (smallest singular value "
                             f"{s[-1]:.3g}): it integrates and has no finite steady-state gain")
        return np.linalg.solve(A1, self.B.sum(axis=0))

    def poles(self) -> NDArray[np.complex128]:
        """Eigenvalues of the state matrix of :meth:`discretize` (the model's poles, plus zeros for the
        input delay line)."""
        return np.linalg.eigvals(self.discretize()[0])

    def describe(self) -> dict[str, Any]:
        """JSON-ready description (orders, shape, sampling time, coefficients)."""
        p, m = self.shape
        return {"model": "ARX", "name": self.name, "na": self.na, "nb": self.nb, "nk": self.nk, "p": p, "m": m,
                "T": self.T, "A": self.A.tolist(), "B": self.B.tolist()}
