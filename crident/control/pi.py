"""PI controllers as :class:`~crident.formulations.controllers.LinearController` objects.

- :func:`pi_controller`: the discrete decentralised PI with the steady-state decoupler and the
  Prett-Garcia tuning of (2.132), from any plant's steady-state gain (a :class:`~crident.plants.LinearPlant`,
  any model with ``.gain()``, or the gain matrix itself).  It reuses
  :func:`crident.formulations.controllers.pi_with_decoupler`.
- :func:`imc_pi_gains`: the proportional gains of the IMC (Chien-Ogunnaike) rule for a decentralised PI with
  given integral times and closed-loop time constant, from the diagonal steady-state gains.
- :func:`continuous_pi`: the continuous decentralised PI of (2.137),
  ``C(s) = diag(Kc_ii (1 + 1/(tau_ii s)))``, discretised at ``T`` by the zero-order hold of its state space
  (``method="zoh"``, the default) or by Tustin's rule (``method="tustin"``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from crident.errors import InputError, as_float_array, require_finite
from crident.formulations.controllers import LinearController, StaticGain, pi_with_decoupler

__all__ = ["THESIS_2_137", "continuous_pi", "imc_pi_gains", "pi_controller"]

THESIS_2_137: dict[str, Any] = {"Kc": (-2.69, 2.26), "tau": (5.0, 5.0), "T": 2.0}
"""The tuning printed with (2.137) for the Weischedel-McAvoy column: ``Kc = (-2.69, 2.26)``, ``tau = 5`` min,
sampled at the ``T = 2`` min of Table 7."""


class _Gain:
    """A plant-like wrapper of a gain matrix (only ``gain()``)."""

    def __init__(self, K: np.ndarray) -> None:
        self.K = K

    def gain(self) -> np.ndarray:
        return self.K


def _gain_matrix(plant_or_gain: Any) -> np.ndarray:
    obj = plant_or_gain.gain() if callable(getattr(plant_or_gain, "gain", None)) else plant_or_gain
    try:
        K = np.asarray(obj, dtype=float)
    except (TypeError, ValueError) as exc:
        raise InputError("plant_or_gain must be a plant or model with gain() or a real gain matrix, got "
                         f"{type(plant_or_gain).__name__}") from exc
    if K.ndim != 2 or K.shape[0] != K.shape[1] or K.size == 0:
        raise InputError(f"plant_or_gain must be square for the steady-state decoupler K^-1 diag(k_ii): its gain has "
                         f"shape {K.shape}")
    if not np.all(np.isfinite(K)):
        raise InputError("plant_or_gain: the steady-state gain must be finite")
    s = np.linalg.svd(K, compute_uv=False)
    if s[-1] <= 1e-12 * max(s[0], 1e-300):
        raise InputError(f"plant_or_gain: the steady-state gain is singular (singular values {s.tolist()}); the "
                         "decoupler K^-1 diag(k_ii) does not exist")
    if np.any(np.diag(K) == 0):
        raise InputError("plant_or_gain: a diagonal steady-state gain k_ii is zero, Kc_ii = (1 - exp(-T/lam)) / k_ii "
                         "is undefined")
    return K


def pi_controller(plant_or_gain: Any, lam: float = 25.0, tau: Any = 75.0, T: float = 15.0,
                  decouple: bool = True, tuning: str = "thesis") -> LinearController:
    """The discrete decentralised PI with steady-state decoupler of (2.132), as a 1-DOF controller.

    ``u = D_ss diag(Kc_ii (z - exp(-T/tau_i)) / (z - 1)) (r - y)`` with ``Kc_ii = (1 - exp(-T/lam)) / k_ii``,
    ``D_ss = K^-1 diag(k_11, ..., k_mm)`` and ``K = P(0)``.  The thesis uses ``lam = 25``, ``tau = 75`` and
    ``T = 15`` for Model0 (2.46).

    Parameters
    ----------
    plant_or_gain : LinearPlant, object with ``gain()``, or array_like, shape (m, m)
        The plant (or a fitted model) whose steady-state gain ``K`` designs the controller.
    lam : float
        Closed-loop time constant lambda (min), > 0.
    tau : float or array_like, shape (m,)
        Integral times tau_i (min), > 0.
    T : float
        Sampling time (min), > 0.
    decouple : bool
        Include the decoupler ``D_ss`` (default); ``False`` gives the plain decentralised PI.
    tuning : {"thesis", "pole"}
        The proportional gain as (2.132) prints it (default), or scaled by ``1 / (1 - exp(-T/tau_i))`` so that
        a decoupled first-order loop of time constant ``tau_i`` has its pole at ``exp(-T/lam)``; see
        :func:`crident.formulations.controllers.pi_with_decoupler`.

    Returns
    -------
    LinearController
        ``m`` integrator states, inputs ``[r; y]`` (``m + m``), ``m`` controls; 1-DOF.

    Raises
    ------
    InputError
        A non-square or singular gain (``plant_or_gain``), a zero diagonal gain, ``lam``, ``tau`` or ``T``
        not finite and > 0.
    """
    lam = require_finite("lam", lam, positive=True)
    T = require_finite("T", T, positive=True)
    tau_arr = np.atleast_1d(as_float_array("tau", tau, finite=False))
    if tau_arr.ndim != 1 or not np.all(np.isfinite(tau_arr)) or not np.all(tau_arr > 0):
        raise InputError(f"tau must be finite and > 0 (a number or one per loop), got {tau!r}")
    K = _gain_matrix(plant_or_gain)
    if tau_arr.size not in (1, K.shape[0]):
        raise InputError(f"tau must be a number or have {K.shape[0]} entries (one per loop), got {tau_arr.size}")
    pi, dss = pi_with_decoupler(_Gain(K), lam=lam, tau=tau_arr if tau_arr.size > 1 else float(tau_arr[0]), T=T,
                                 tuning=tuning)
    taus = ", ".join(f"{t:g}" for t in tau_arr)
    pi.name = f"pi(lam={lam:g}, tau={taus}, T={T:g})"
    return pi.as_linear_controller(dss if decouple else None)


def imc_pi_gains(plant_or_gain: Any, tau: Any, tau_cl: Any) -> np.ndarray:
    """Proportional gains of a decentralised PI by the IMC rule: ``Kc_i = tau_i / (K_ii tau_cl,i)``.

    For a first-order loop ``K_ii / (tau_i s + 1)`` under ``Kc_i (1 + 1 / (tau_i s))`` (the integral time equal
    to the time constant) the loop gain is ``1 / (tau_cl,i s)``, so the closed loop is ``1 / (tau_cl,i s + 1)``:
    a first-order response of time constant ``tau_cl,i`` (Chien and Fruehauf's IMC-PI without dead time).  The
    sign of ``Kc_i`` is that of ``K_ii``.  With (2.137)'s ``tau = 5`` and ``tau_cl = 2.5`` min this is the PI
    of Table 8's case F (:data:`THESIS_2_137` prints ``Kc`` in the units of the thesis' model).

    Parameters
    ----------
    plant_or_gain : object with ``gain()``, or array_like, shape (m, m)
        The plant or fitted model (its steady-state gain) or the gain matrix; only its diagonal is used.
    tau : float or array_like, shape (m,)
        Integral times ``tau_i`` (min), > 0 (the loops' time constants).
    tau_cl : float or array_like, shape (m,)
        Closed-loop time constants (min), > 0.

    Returns
    -------
    ndarray, shape (m,)
        ``Kc`` (units of u per unit of y), for :func:`continuous_pi`.

    Raises
    ------
    InputError
        A gain that is not a finite square matrix, a zero diagonal gain, ``tau`` or ``tau_cl`` not finite and
        > 0 or of the wrong length.
    """
    obj = plant_or_gain.gain() if callable(getattr(plant_or_gain, "gain", None)) else plant_or_gain
    K = as_float_array("plant_or_gain", obj, ndim=2)
    m = K.shape[0]
    if K.shape != (m, m) or m == 0:
        raise InputError(f"plant_or_gain: the steady-state gain must be square (one loop per output), got shape "
                         f"{K.shape}")
    k = np.diag(K)
    if np.any(k == 0):
        raise InputError(f"plant_or_gain: a diagonal gain K_ii is zero (diagonal {k.tolist()}); Kc_i = tau_i / "
                         "(K_ii tau_cl) is undefined")

    def per_loop(name: str, v: Any) -> np.ndarray:
        a = np.atleast_1d(as_float_array(name, v))
        if a.ndim != 1 or a.size not in (1, m) or not np.all(a > 0):
            raise InputError(f"{name} must be finite and > 0, a number or one per loop ({m}), got {v!r}")
        return np.broadcast_to(a, (m,))

    return per_loop("tau", tau) / (k * per_loop("tau_cl", tau_cl))


def continuous_pi(Kc: Any, tau: Any, T: float, method: str = "zoh", decoupler: Any | None = None,
                  name: str = "pi_c") -> LinearController:
    """The continuous decentralised PI of (2.137), ``C(s) = diag(Kc_i (1 + 1/(tau_i s)))``, sampled at ``T``.

    The continuous state space is ``x' = e``, ``u = (Kc/tau) x + Kc e`` per channel.  Discretisations:

    - ``"zoh"``: zero-order hold of that state space (the error held over a sample),
      ``x(k+1) = x(k) + T e(k)``, so ``C(z) = Kc (1 + T / (tau (z - 1)))``;
    - ``"tustin"``: the bilinear rule ``s = (2/T)(z - 1)/(z + 1)``,
      ``C(z) = Kc (1 + T (z + 1) / (2 tau (z - 1)))``, realised as ``x(k+1) = x(k) + T e(k)``,
      ``u = (Kc/tau) x + Kc (1 + T/(2 tau)) e``.

    Parameters
    ----------
    Kc : array_like, shape (m,)
        Proportional gains (units of u per unit of e); the thesis' (2.137) values are in :data:`THESIS_2_137`.
    tau : float or array_like, shape (m,)
        Integral (reset) times (min), > 0.
    T : float
        Sampling time (min), > 0.
    method : {"zoh", "tustin"}
        Discretisation.
    decoupler : StaticGain or array_like, optional
        A static matrix applied after the PI.
    name : str
        Label.

    Returns
    -------
    LinearController
        1-DOF, ``m`` integrator states.
    """
    T = require_finite("T", T, positive=True)
    Kc_arr = np.atleast_1d(as_float_array("Kc", Kc, finite=False))
    if Kc_arr.ndim != 1 or not np.all(np.isfinite(Kc_arr)):
        raise InputError(f"Kc must be a finite vector of gains, got {Kc!r}")
    tau_arr = np.atleast_1d(as_float_array("tau", tau, finite=False))
    if tau_arr.size == 1:
        tau_arr = np.full(Kc_arr.size, float(tau_arr[0]))
    if tau_arr.shape != Kc_arr.shape or not np.all(np.isfinite(tau_arr)) or not np.all(tau_arr > 0):
        raise InputError(f"tau must be finite and > 0, one per gain in Kc ({Kc_arr.size}), got {tau!r}")
    if method not in ("zoh", "tustin"):
        raise InputError(f"method must be 'zoh' or 'tustin', got {method!r}")
    m = Kc_arr.size
    D = Kc_arr if method == "zoh" else Kc_arr * (1.0 + T / (2.0 * tau_arr))
    ctrl = LinearController.from_error(np.eye(m), T * np.eye(m), np.diag(Kc_arr / tau_arr), np.diag(D), T,
                                       name=f"{name}({method})")
    if decoupler is None:
        return ctrl
    return ctrl.series(decoupler if isinstance(decoupler, StaticGain) else np.asarray(decoupler, dtype=float))
