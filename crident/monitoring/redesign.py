"""The redesign suggested by a fitted model (issue 20, step 6): a new gamma and direction from its gain.

When a stage ends without meeting the halt rule and the next stage is open loop, the session records what the
fitted model suggests for the next modified zippered design (Chapter 2, Section 5; Chapter 4, (4.117)-(4.122)):

* the gain ``K = P^(1)`` (the model's steady state) and its singular values;
* the correlated direction: the low-gain input direction of ``K`` (:func:`crident.signals.gamma.low_gain_direction`,
  the right singular vector of the smallest singular value, as ``v2`` of (4.118)/(4.121));
* the range of ``gamma`` of (2.76) (:func:`crident.signals.gamma.gamma_range` along that direction, as (4.119) and
  (4.122)) and its arithmetic midpoint, the thesis' ``gamma_avg`` (46.574 = (29.99 + 63.16)/2);
* the slowest time constant of the model's real stable poles (``-T / ln z``), a hint for the next ``tau_H``.

The suggestion is recorded beside the design the next stage runs; it does not change that design (a design with
a ``prepare(context)`` hook may use it: the context carries the same gain).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from crident.errors import InputError, as_float_array, require_finite

__all__ = ["RedesignSuggestion", "slowest_time_constant", "suggest_redesign"]


@dataclass(frozen=True)
class RedesignSuggestion:
    """What a fitted gain suggests for the next modified zippered design.

    Attributes
    ----------
    gain : ndarray of float, shape (p, m)
        The fitted steady-state gain ``K`` (output units per input unit).
    singular_values : ndarray of float, shape (min(p, m),)
        Of ``K``, descending.
    condition : float
        ``sigma_max / sigma_min`` of ``K`` (``inf`` when singular).
    direction : ndarray of float, shape (m,)
        The low-gain input direction (unit norm, first component negative).
    gamma_range : tuple of float
        ``(gamma_min, gamma_max)`` of (2.76) along ``direction``, dimensionless.
    gamma : float
        The midpoint ``(gamma_min + gamma_max) / 2``.
    tau_slowest : float or None
        The slowest time constant of the model's real poles in ``(0, 1)``, minutes (``None``: no such pole or no
        model given).
    """

    gain: np.ndarray
    singular_values: np.ndarray
    condition: float
    direction: np.ndarray
    gamma_range: tuple[float, float]
    gamma: float
    tau_slowest: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready numbers."""
        return {"gain": self.gain.tolist(), "singular_values": self.singular_values.tolist(),
                "condition": float(self.condition), "direction": self.direction.tolist(),
                "gamma_range": [float(self.gamma_range[0]), float(self.gamma_range[1])], "gamma": float(self.gamma),
                "tau_slowest": self.tau_slowest}


def slowest_time_constant(poles: Any, T: float) -> float | None:
    """``max(-T / ln z)`` over the real poles ``0 < z < 1`` of a discrete model, minutes (``None`` if none).

    Parameters
    ----------
    poles : array_like of complex
        The discrete poles.
    T : float
        Sampling time, minutes.
    """
    T = require_finite("T", T, positive=True)
    z = np.asarray(poles, dtype=complex).ravel()
    real = z[(np.abs(z.imag) <= 1e-12 * np.maximum(1.0, np.abs(z))) & (z.real > 0) & (z.real < 1)].real
    return None if real.size == 0 else float(np.max(-T / np.log(real)))


def suggest_redesign(gain: Any, *, model: Any = None, T: float | None = None,
                     uncorrelated_amplitude: float | Any = 1.0) -> RedesignSuggestion:
    """The gamma and direction of the next modified zippered design from a fitted gain (module notes).

    Parameters
    ----------
    gain : array_like, shape (p, m)
        The fitted steady-state gain, finite.
    model : optional
        The fitted model, for :func:`slowest_time_constant` (anything :func:`crident.systems.to_discrete` takes).
    T : float, optional
        Sampling time, minutes (with ``model``).
    uncorrelated_amplitude : float or array_like, shape (m,)
        The uncorrelated lines' amplitude relative to the correlated base amplitude (see
        :func:`crident.signals.gamma.gamma_range`; default 1, the thesis' reading).

    Returns
    -------
    RedesignSuggestion

    Raises
    ------
    InputError
        A gain that is not a finite 2-D array, or one whose low-gain direction excites some output not at all
        (no finite gamma).
    """
    from crident.signals.gamma import gamma_range, low_gain_direction

    K = as_float_array("gain", gain, ndim=2)
    sv = np.linalg.svd(K, compute_uv=False)
    cond = float(sv[0] / sv[-1]) if sv[-1] > 0 else float("inf")
    d = np.asarray(low_gain_direction(K), dtype=float)
    lo, hi = gamma_range(K, d, uncorrelated_amplitude=uncorrelated_amplitude)
    tau = None
    if model is not None:
        if T is None:
            raise InputError("T: the model's time constant needs the sampling time (min)")
        from crident.systems import to_discrete

        tau = slowest_time_constant(np.linalg.eigvals(to_discrete(model, T).A), T)
    return RedesignSuggestion(K.copy(), sv, cond, d, (lo, hi), 0.5 * (lo + hi), tau)
