"""Small discrete LTI controllers with a per-line frequency response, for :class:`ClosedLoop`.

A controller here is any object with ``line_response(indices, Ns, T) -> (n, m, p)``: its frequency
response on the DFT lines ``i_l`` of a period of ``Ns`` samples at sampling time ``T``, evaluated at
``z = exp(j 2 pi i_l / Ns)`` (the convention of :meth:`crident.plants.LinearPlant.line_response`).
This module holds the decentralized PI controller with a steady-state decoupler of Chapter 2,
Section 8.4.2, (2.132), and :class:`LinearController`, the state-space form ``x+ = A x + B [r; y]``,
``u = C x + D [r; y]`` that every linear controller converts to (for time simulation, poles and 2-DOF
``loop_responses``).  The controller constructors proper live in :mod:`crident.control`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from crident.errors import InputError, as_float_array, require_choice, require_finite
from crident.systems import DiscreteSS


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
        self.Kc = np.atleast_1d(as_float_array("DiscretePI.Kc", self.Kc, finite=False))
        if self.Kc.ndim != 1 or not np.all(np.isfinite(self.Kc)):
            raise InputError(f"DiscretePI.Kc must be a finite vector, got {self.Kc!r}")
        tau = as_float_array("DiscretePI.tau", self.tau, finite=False)
        if tau.size not in (1, self.Kc.size):
            raise InputError(f"DiscretePI.tau must have one entry or one per channel ({self.Kc.size}), "
                             f"got shape {tau.shape}")
        self.tau = np.broadcast_to(tau.reshape(-1) if tau.size > 1 else tau.reshape(()), self.Kc.shape).copy()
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

    def as_linear_controller(self, decoupler: Any | None = None) -> LinearController:
        """The PI as a :class:`LinearController` (1-DOF, ``e = r - y``), optionally followed by ``decoupler``
        (a :class:`StaticGain` or matrix, ``u = D_ss C(z) e``).

        Realisation: one integrator per channel, ``x_i(k+1) = x_i(k) + e_i(k)``,
        ``u_i(k) = Kc_i (1 - a_i) x_i(k) + Kc_i e_i(k)``, which is ``Kc_i (z - a_i) / (z - 1)``.
        """
        m = self.Kc.size
        ctrl = LinearController.from_error(np.eye(m), np.eye(m), np.diag(self.Kc * (1.0 - self.a)), np.diag(self.Kc),
                                           self.T, name=self.name)
        return ctrl if decoupler is None else ctrl.series(decoupler)


@dataclass
class StaticGain:
    """A constant matrix ``K`` as an LTI object (the same response on every line), e.g. a decoupler."""

    K: np.ndarray
    name: str = "gain"

    def __post_init__(self) -> None:
        K = as_float_array("StaticGain.K", self.K, finite=False)
        if K.ndim != 2 or not np.all(np.isfinite(K)):
            raise InputError(f"StaticGain.K must be a finite 2-D matrix, got shape {K.shape}")
        self.K = K

    def line_response(self, indices: np.ndarray, Ns: int, T: float) -> np.ndarray:
        """Shape ``(n, rows, cols)``: ``K`` on every line."""
        n = np.asarray(indices).size
        return np.broadcast_to(self.K.astype(complex), (n, *self.K.shape)).copy()

    def __matmul__(self, other: Any) -> Any:
        """``gain @ controller``: a :class:`LinearController` (or :class:`DiscretePI`) followed by this gain,
        as a :class:`LinearController`; ``gain @ gain`` is the product :class:`StaticGain`."""
        if isinstance(other, StaticGain):
            return StaticGain(self.K @ other.K, name=f"{self.name}*{other.name}")
        if isinstance(other, DiscretePI):
            return other.as_linear_controller(self)
        if isinstance(other, LinearController):
            return other.series(self)
        return NotImplemented


def steady_state_decoupler(plant: Any) -> StaticGain:
    """``D_ss = K^-1 diag(k_11, ..., k_mm)`` with ``K = P(0)`` the plant's steady-state gain ((2.132))."""
    K = np.asarray(plant.gain(), dtype=float)
    if K.ndim != 2 or K.shape[0] != K.shape[1]:
        raise InputError(f"steady_state_decoupler needs a square plant, got gain shape {K.shape}")
    if abs(np.linalg.det(K)) < 1e-12 * max(1.0, np.abs(K).max()) ** K.shape[0]:
        raise InputError("steady_state_decoupler: the plant's steady-state gain is singular")
    return StaticGain(np.linalg.solve(K, np.diag(np.diag(K))), name="decoupler")


PI_TUNINGS = ("thesis", "pole")


def pi_with_decoupler(plant: Any, lam: float = 25.0, tau: Any = 75.0, T: float = 15.0,
                      tuning: str = "thesis") -> tuple[DiscretePI, StaticGain]:
    """The decentralized PI controller with steady-state decoupler of (2.132).

    ``C(z) = D_ss diag(Kc_ii (z - exp(-T/tau)) / (z - 1))`` with ``D_ss = K^-1 diag(k_11, k_22)``,
    ``K = P(0)``.  The thesis uses ``lam = 25``, ``tau = 75`` and ``T = 15`` for Model0 (2.46).

    Parameters
    ----------
    plant : object with ``gain()``
        The plant or model whose steady-state gain ``K`` designs the controller.
    lam : float
        Closed-loop time constant lambda (min), > 0.
    tau : float or array_like, shape (m,)
        Integral times (min), > 0.
    T : float
        Sampling time (min), > 0.
    tuning : {"thesis", "pole"}
        ``"thesis"`` (default): ``Kc_ii = (1 - exp(-T/lam)) / k_ii`` as (2.132) prints it.  On a decoupled
        first-order loop ``k (1 - a)/(z - a)`` with ``a = exp(-T/tau)`` this puts the closed-loop pole at
        ``1 - (1 - exp(-T/lam)) (1 - a)`` (0.918 for Model0: a time constant of about 176 min, not lam).
        ``"pole"``: ``Kc_ii = (1 - exp(-T/lam)) / (k_ii (1 - exp(-T/tau_i)))``, which puts that pole at
        ``exp(-T/lam)`` exactly when the decoupled loop is first order with time constant ``tau_i``
        (Model0: every element has tau = 75).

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
    require_choice("tuning", tuning, PI_TUNINGS)
    Kc = (1.0 - np.exp(-T / lam)) / k
    pi = DiscretePI(Kc, tau, T)
    if tuning == "pole":
        pi = DiscretePI(Kc / (1.0 - pi.a), pi.tau, pi.T)
    return pi, steady_state_decoupler(plant)


class LinearController:
    """A discrete LTI controller in state space with the inputs ``[r; y]`` (a 2-DOF law):

    ``x(k+1) = A x(k) + B [r(k); y(k)]``, ``u(k) = C x(k) + D [r(k); y(k)]``, sampled at ``T``.

    Splitting ``B = [B_r, B_y]`` and ``D = [D_r, D_y]``, the per-line law is ``U = K_r R - K_y Y`` with
    ``K_r(z) = C (zI - A)^-1 B_r + D_r`` and ``K_y(z) = -(C (zI - A)^-1 B_y + D_y)``.  The controller is
    1-DOF (an error feedback ``u = K (r - y)``) exactly when ``B_y = -B_r`` and ``D_y = -D_r``; then
    :meth:`line_response` gives ``K``.  The object also runs in time: :meth:`reset` and
    :meth:`step` ``(r_k, y_k) -> u_k``.

    Parameters
    ----------
    A : array_like, shape (n, n)
        State matrix (``n = 0`` for a static law).
    B : array_like, shape (n, 2 p)
        Input matrix; the first ``p`` columns act on ``r``, the last ``p`` on ``y``.
    C : array_like, shape (m, n)
        Output matrix (``m`` controls).
    D : array_like, shape (m, 2 p)
        Feedthrough from ``[r; y]``.
    T : float
        Sampling time (min), > 0.
    name : str
        Label for descriptions.
    """

    def __init__(self, A: Any, B: Any, C: Any, D: Any, T: float, name: str = "controller") -> None:
        D_arr = np.atleast_2d(as_float_array("LinearController.D", D, finite=False))
        if D_arr.ndim != 2 or D_arr.shape[1] % 2 or D_arr.shape[1] == 0:
            raise InputError(f"LinearController.D must have shape (m, 2p) (inputs [r; y]), got {D_arr.shape}")
        m, p = D_arr.shape[0], D_arr.shape[1] // 2
        A_arr = as_float_array("LinearController.A", A, finite=False)
        n = 0 if A_arr.size == 0 else (A_arr.shape[0] if A_arr.ndim == 2 else -1)
        if n < 0:
            raise InputError(f"LinearController.A must be a square matrix, got shape {A_arr.shape}")
        self.A = as_float_array("LinearController.A", A_arr, shape=(n, n))
        self.B = as_float_array("LinearController.B", B, shape=(n, 2 * p))
        self.C = as_float_array("LinearController.C", C, shape=(m, n))
        self.D = as_float_array("LinearController.D", D_arr, shape=(m, 2 * p))
        self.T = require_finite("LinearController.T", T, positive=True)
        self.name = str(name)
        self._x = np.zeros(n)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_error(cls, A: Any, B: Any, C: Any, D: Any, T: float, name: str = "controller") -> LinearController:
        """The 1-DOF controller ``x+ = A x + B e``, ``u = C x + D e`` with ``e = r - y`` (``B`` (n, p),
        ``D`` (m, p)), written with the inputs ``[r; y]``."""
        B_e = np.asarray(B, dtype=float)
        D_e = np.atleast_2d(np.asarray(D, dtype=float))
        if B_e.size == 0:
            B_e = np.zeros((0, D_e.shape[1]))
        return cls(A, np.hstack([B_e, -B_e]), C, np.hstack([D_e, -D_e]), T, name=name)

    @classmethod
    def static(cls, K: Any, T: float, name: str = "gain") -> LinearController:
        """The static error feedback ``u = K (r - y)``, ``K`` of shape (m, p)."""
        K_arr = np.atleast_2d(np.asarray(K, dtype=float))
        return cls.from_error(np.zeros((0, 0)), np.zeros((0, K_arr.shape[1])), np.zeros((K_arr.shape[0], 0)),
                              K_arr, T, name=name)

    # ------------------------------------------------------------------ shape
    @property
    def n(self) -> int:
        """Number of states."""
        return self.A.shape[0]

    @property
    def m(self) -> int:
        """Number of controls (the plant's inputs)."""
        return self.C.shape[0]

    @property
    def p(self) -> int:
        """Number of measured outputs (and of setpoints)."""
        return self.D.shape[1] // 2

    @property
    def is_one_dof(self) -> bool:
        """True when the law is an error feedback ``u = K (r - y)`` (``B_y = -B_r``, ``D_y = -D_r``)."""
        p = self.p
        return bool(np.array_equal(self.B[:, :p], -self.B[:, p:]) and np.array_equal(self.D[:, :p], -self.D[:, p:]))

    def state_space(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(A, B, C, D)`` with the inputs ``[r; y]`` (copies)."""
        return self.A.copy(), self.B.copy(), self.C.copy(), self.D.copy()

    def poles(self) -> np.ndarray:
        """The controller's own poles, the eigenvalues of ``A`` (shape (n,), complex)."""
        return np.linalg.eigvals(self.A) if self.n else np.zeros(0, dtype=complex)

    def __repr__(self) -> str:
        return f"<LinearController {self.name!r} n={self.n} m={self.m} p={self.p} T={self.T:g}>"

    # ------------------------------------------------------------------ frequency domain
    def _check_T(self, T: float) -> None:
        if not np.isclose(float(T), self.T, rtol=1e-12, atol=0.0):
            raise InputError(f"{self.name}: the controller is sampled at T = {self.T}, the signal at T = {T}")

    def to_discrete(self) -> DiscreteSS:
        """The controller as a :class:`crident.systems.DiscreteSS` (inputs ``[r; y]``, outputs ``u``)."""
        return DiscreteSS(self.A, self.B, self.C, self.D, self.T, name=self.name)

    def _response_z(self, zz: np.ndarray) -> np.ndarray:
        """``C (zI - A)^-1 B + D`` at the points ``zz``, refusing a pole of the controller."""
        if self.n:
            lam = self.poles()
            gap = np.abs(zz[:, None] - lam[None, :])
            if np.any(gap <= 1e-12 * (1.0 + np.abs(lam))[None, :]):
                bad = zz[np.any(gap <= 1e-12 * (1.0 + np.abs(lam))[None, :], axis=1)][0]
                raise InputError(f"{self.name}: z = {bad:.6g} is a pole of the controller (an integrator on bin 0 "
                                 "has an infinite response)")
        return self.to_discrete()(zz)

    def frequency_response(self, w: Any) -> np.ndarray:
        """``C (zI - A)^-1 B + D`` at ``z = exp(j w T)`` (``w`` in rad/min, shape (nw,)): shape (nw, m, 2p).

        Raises :class:`InputError` when a ``z`` is a pole of the controller (e.g. ``w = 0`` with an
        integrator)."""
        w_arr = np.atleast_1d(np.asarray(w, dtype=float))
        if w_arr.ndim != 1 or not np.all(np.isfinite(w_arr)):
            raise InputError(f"{self.name}: w must be a scalar or 1-D array of finite frequencies (rad/min)")
        return self._response_z(np.exp(1j * w_arr * self.T))

    def loop_responses(self, indices: np.ndarray, Ns: int, T: float) -> tuple[np.ndarray, np.ndarray]:
        """``(K_r, K_y)``, each (n_lines, m, p) complex, with ``U_l = K_r,l R_l - K_y,l Y_l`` at
        ``z = exp(j 2 pi i_l / Ns)``."""
        self._check_T(T)
        K = self._response_z(_z(indices, Ns))
        p = self.p
        return K[:, :, :p], -K[:, :, p:]

    def line_response(self, indices: np.ndarray, Ns: int, T: float) -> np.ndarray:
        """The error-feedback response ``K`` (n_lines, m, p) of a 1-DOF controller (``u = K (r - y)``).

        Raises :class:`InputError` for a 2-DOF controller (use :meth:`loop_responses`)."""
        if not self.is_one_dof:
            raise InputError(f"{self.name} is a 2-DOF controller (B_y != -B_r or D_y != -D_r): it has no single "
                             "line_response; use loop_responses")
        return self.loop_responses(indices, Ns, T)[0]

    # ------------------------------------------------------------------ composition
    def series(self, decoupler: Any) -> LinearController:
        """The controller followed by a static matrix: ``u' = K u`` with ``K`` (m', m) an array or a
        :class:`StaticGain` (e.g. a steady-state decoupler)."""
        K = as_float_array("decoupler", decoupler.K if isinstance(decoupler, StaticGain) else decoupler)
        if K.ndim != 2 or K.shape[1] != self.m:
            raise InputError(f"decoupler must be a matrix with {self.m} columns (the controller's outputs), "
                             f"got shape {np.shape(K)}")
        name = f"{getattr(decoupler, 'name', 'gain')}*{self.name}"
        return LinearController(self.A, self.B, K @ self.C, K @ self.D, self.T, name=name)

    # ------------------------------------------------------------------ time domain
    def reset(self, x0: Any = None) -> None:
        """Set the state to ``x0`` (shape (n,); default zero, the controller at rest)."""
        if x0 is None:
            self._x = np.zeros(self.n)
        else:  # any shape with n entries, as a vector
            x = as_float_array("x0", x0, finite=False).reshape(-1)
            self._x = as_float_array("x0", x, shape=(self.n,)).copy()

    @property
    def state(self) -> np.ndarray:
        """The current state (a copy), shape (n,)."""
        return self._x.copy()

    def step(self, r: Any, y: Any) -> np.ndarray:
        """One sample: ``u_k = C x_k + D [r_k; y_k]``, then ``x_{k+1} = A x_k + B [r_k; y_k]``.

        Parameters
        ----------
        r, y : array_like, shape (p,)
            Setpoint and measured output at sample ``k``.

        Returns
        -------
        ndarray, shape (m,)
        """
        w = np.concatenate([np.asarray(r, dtype=float).reshape(-1), np.asarray(y, dtype=float).reshape(-1)])
        if w.size != 2 * self.p:
            raise InputError(f"{self.name}.step: r and y must each have {self.p} entries, got {w.size} in all")
        u = self.C @ self._x + self.D @ w
        self._x = self.A @ self._x + self.B @ w
        return u
