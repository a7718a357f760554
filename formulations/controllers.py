"""Small discrete LTI controllers with a per-line frequency response, for :class:`ClosedLoop`.

A controller here is any object with ``line_response(indices, Ns, T) -> (n, m, p)``: its frequency
response on the DFT lines ``i_l`` of a period of ``Ns`` samples at sampling time ``T``, evaluated at
``z = exp(j 2 pi i_l / Ns)`` (the convention of :meth:`crident.plants.LinearPlant.line_response`).
This module holds the decentralized PI controller with a steady-state decoupler of Chapter 2,
Section 8.4.2, (2.132); a controller package proper is issue #6.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from crident.errors import InputError, require_finite


def _z(indices: np.ndarray, Ns: int) -> np.ndarray:
    idx = np.asarray(indices)
    if idx.ndim != 1 or not np.issubdtype(idx.dtype, np.integer):
        raise InputError("indices must be a 1-D array of integer DFT bin indices")
    if int(Ns) != Ns or Ns < 1:
        raise InputError(f"Ns must be an integer >= 1, got {Ns!r}")
    return np.exp(1j * 2.0 * np.pi * idx / int(Ns))


@dataclass
class DiscretePI:
    """Decentralized discrete PI: ``u_i = Kc_i (z - exp(-T / tau_i)) / (z - 1) e_i`` ((2.132) without
    the decoupler), i.e. ``u_i(k) = u_i(k-1) + Kc_i (e_i(k) - exp(-T/tau_i) e_i(k-1))``.

    Parameters
    ----------
    Kc : array_like, shape (m,)
        Proportional gains (units of u per unit of e).
    tau : array_like, shape (m,)
        Integral times (time units of ``T``), > 0.
    T : float
        Sampling time the controller is designed for (the lines must be sampled at it).
    name : str
        Label for descriptions.
    """

    Kc: np.ndarray
    tau: np.ndarray
    T: float
    name: str = "pi"

    def __post_init__(self) -> None:
        self.Kc = np.atleast_1d(np.asarray(self.Kc, dtype=float))
        self.tau = np.broadcast_to(np.asarray(self.tau, dtype=float), self.Kc.shape).copy()
        if self.Kc.ndim != 1 or not np.all(np.isfinite(self.Kc)):
            raise InputError(f"DiscretePI.Kc must be a finite vector, got {self.Kc!r}")
        if not np.all(self.tau > 0):
            raise InputError(f"DiscretePI.tau must be > 0, got {self.tau!r}")
        self.T = require_finite("DiscretePI.T", self.T, positive=True)

    @property
    def a(self) -> np.ndarray:
        """The zeros ``exp(-T / tau_i)``."""
        return np.exp(-self.T / self.tau)

    def line_response(self, indices: np.ndarray, Ns: int, T: float) -> np.ndarray:
        """Shape ``(n, m, m)`` complex, diagonal; the integrator has no finite response at bin 0."""
        if not np.isclose(float(T), self.T, rtol=1e-12, atol=0.0):
            raise InputError(f"DiscretePI was designed for T = {self.T}, the signal is sampled at T = {T}")
        z = _z(indices, Ns)
        if np.any(np.isclose(z, 1.0)):
            raise InputError("DiscretePI has an integrator: its response on bin 0 (DC) is infinite")
        n, m = z.size, self.Kc.size
        out = np.zeros((n, m, m), dtype=complex)
        for i in range(m):
            out[:, i, i] = self.Kc[i] * (z - self.a[i]) / (z - 1.0)
        return out


@dataclass
class StaticGain:
    """A constant matrix ``K`` as an LTI object (the same response on every line), e.g. a decoupler."""

    K: np.ndarray
    name: str = "gain"

    def __post_init__(self) -> None:
        K = np.asarray(self.K, dtype=float)
        if K.ndim != 2 or not np.all(np.isfinite(K)):
            raise InputError(f"StaticGain.K must be a finite 2-D matrix, got shape {K.shape}")
        self.K = K

    def line_response(self, indices: np.ndarray, Ns: int, T: float) -> np.ndarray:
        """Shape ``(n, rows, cols)``: ``K`` on every line."""
        n = np.asarray(indices).size
        return np.broadcast_to(self.K.astype(complex), (n, *self.K.shape)).copy()


def steady_state_decoupler(plant: Any) -> StaticGain:
    """``D_ss = K^-1 diag(k_11, ..., k_mm)`` with ``K = P(0)`` the plant's steady-state gain ((2.132))."""
    K = np.asarray(plant.gain(), dtype=float)
    if K.ndim != 2 or K.shape[0] != K.shape[1]:
        raise InputError(f"steady_state_decoupler needs a square plant, got gain shape {K.shape}")
    if abs(np.linalg.det(K)) < 1e-12 * max(1.0, np.abs(K).max()) ** K.shape[0]:
        raise InputError("steady_state_decoupler: the plant's steady-state gain is singular")
    return StaticGain(np.linalg.solve(K, np.diag(np.diag(K))), name="decoupler")


def pi_with_decoupler(plant: Any, lam: float = 25.0, tau: float = 75.0, T: float = 15.0) -> tuple[DiscretePI,
                                                                                                 StaticGain]:
    """The decentralized PI controller with steady-state decoupler of (2.132).

    ``C(z) = D_ss diag(Kc_ii (z - exp(-T/tau)) / (z - 1))`` with ``Kc_ii = (1 - exp(-T/lam)) / k_ii`` and
    ``D_ss = K^-1 diag(k_11, k_22)``, ``K = P(0)``.  The thesis uses ``lam = 25``, ``tau = 75`` and
    ``T = 15`` for Model0 (2.46).

    Returns
    -------
    (DiscretePI, StaticGain)
        The controller and the decoupler, for ``ClosedLoop(plant, controller, decoupler)``.
    """
    lam = require_finite("lam", lam, positive=True)
    K = np.asarray(plant.gain(), dtype=float)
    k = np.diag(K)
    if np.any(k == 0):
        raise InputError("pi_with_decoupler: a diagonal steady-state gain k_ii is zero")
    Kc = (1.0 - np.exp(-T / lam)) / k
    return DiscretePI(Kc, tau, T), steady_state_decoupler(plant)
