"""Uncertainty bounds of a frequency-response estimate from periodic data (thesis Chapter 4, Section 2 and 3.2.1).

``siso_circle``
    The confidence circle of a SISO ETFE (4.1) (Bayard 1993): ``eps^2 = sigma^2 |W|^2 F_{1-kappa}(2, nu) /
    (Phi_u n_cycle)``, and its multiplicative form (4.2) ``l_m = eps / |p*|``.
``etfe_bound``
    The MIMO ETFE bound of Bayard & Hadaegh (1994), (4.23)-(4.35): per element, ``P~ = Y_bar / U`` over the
    cycles, ``|P - P~|^2 <= rho = var^(P~) F_{1-gamma}(2, 2 (n_cycle - 1))`` with ``var^(P~) = sum_l |Y^l -
    Y_bar|^2 / (n_cycle (n_cycle - 1) |U|^2)`` ((4.31)-(4.34) with ``|W^|^2 = sum_l |Y^l - Y_bar|^2 / (N_s (n_cycle
    - 1))``, ``alpha = 2 Phi_u / N_s``, ``Phi_u = |U|^2 / N_s``), and the Frobenius bound (4.35) ``sigma_max(P -
    P~) <= eps = sqrt(sum rho)`` with probability ``(1 - gamma)^(p m)``.

Reading of the printed formulas (the numbers decide): (4.32)'s ``F(2, 2 m(n1) - 2)`` and (4.33)'s ``N_s (n_cycle -
m)`` are read with ``n_cycle`` cycles, ``2 (n_cycle - 1)`` degrees of freedom and ``n_cycle - 1``: for a circular
complex Gaussian error ``e`` with variance ``v`` and an estimate ``v^`` from ``n_cycle`` cycles,
``|e|^2 / v^ ~ F(2, 2 (n_cycle - 1))`` exactly, which is what makes ``rho`` a ``(1 - gamma)`` region
(``tests/test_robust_bounds.py`` measures the coverage).  (4.33) is per ``(n2, n1)``, summed over the cycles.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import scipy.stats

from crident.errors import InputError, as_float_array, as_record, require_finite

__all__ = ["EtfeBound", "etfe_bound", "fisher_quantile", "siso_circle"]


def fisher_quantile(confidence: float, dfn: float, dfd: float) -> float:
    """The ``confidence`` quantile of the Fisher distribution ``F(dfn, dfd)`` (e.g. ``F_.95(2, 120) = 3.072``)."""
    c = require_finite("confidence", confidence)
    if not 0 < c < 1:
        raise InputError(f"confidence must be in (0, 1), got {confidence!r}")
    require_finite("dfn", dfn, positive=True)
    require_finite("dfd", dfd, positive=True)
    return float(scipy.stats.f.ppf(c, dfn, dfd))


def siso_circle(p_star: object, noise_spectrum: object, input_spectrum: object, n_cycle: int, nu: float,
                confidence: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
    """The ETFE confidence circle (4.1) and its multiplicative bound (4.2), per line.

    Parameters
    ----------
    p_star : array_like of complex, shape (lines,)
        The ETFE ``p*(w_i)``.
    noise_spectrum : array_like, shape (lines,)
        ``sigma^2 |W(e^{-j w_i T})|^2``, the noise spectrum at the lines (output units squared per unit of
        ``input_spectrum``'s convention).
    input_spectrum : array_like, shape (lines,)
        ``Phi_u(w_i)`` (> 0), in the same convention as ``noise_spectrum``.
    n_cycle : int
        Cycles averaged (>= 1).
    nu : float
        Denominator degrees of freedom of the Fisher statistic (``2 (n_cycle - 1)`` for a cycle-to-cycle
        noise estimate).
    confidence : float
        ``1 - kappa``.

    Returns
    -------
    eps, l_m : numpy.ndarray
        The radius ``eps_i`` and ``eps_i / |p*(w_i)|``, shape ``(lines,)``.
    """
    try:
        p = np.asarray(p_star, dtype=complex).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise InputError("p_star must be a numeric (complex) array of shape (lines,)") from exc
    as_float_array("p_star (real part)", p.real)
    as_float_array("p_star (imaginary part)", p.imag)
    phv = as_float_array("noise_spectrum", noise_spectrum, shape=(p.size,))
    phu = as_float_array("input_spectrum", input_spectrum, shape=(p.size,))
    if np.any(phv < 0):
        raise InputError("noise_spectrum must be >= 0 on every line")
    if np.any(phu <= 0):
        raise InputError("input_spectrum must be > 0 on every line (an unexcited line has no circle)")
    if not isinstance(n_cycle, int | np.integer) or n_cycle < 1:
        raise InputError(f"n_cycle must be an integer >= 1, got {n_cycle!r}")
    F = fisher_quantile(confidence, 2, nu)
    eps = np.sqrt(phv * F / (phu * n_cycle))
    with np.errstate(divide="ignore"):
        lm = np.where(np.abs(p) > 0, eps / np.where(np.abs(p) > 0, np.abs(p), 1.0), np.inf)
    return eps, lm


@dataclass
class EtfeBound:
    """The MIMO ETFE and its uncertainty bound on DFT bins ``indices``.

    Attributes
    ----------
    indices : numpy.ndarray of int
        DFT bins ``k`` (frequency ``2 pi k / (Ns T)``), ``(lines,)``.
    P : numpy.ndarray of complex
        ``P~`` ``(lines, p, m)``; ``nan`` where input ``n1`` does not excite bin ``k`` in its experiment.
    rho : numpy.ndarray
        ``rho^{1-gamma}`` per element ``(lines, p, m)`` ((4.31)-(4.32)); ``nan`` where undefined.
    eps : numpy.ndarray
        ``sqrt(sum rho)`` over the defined elements of a line (4.35), ``(lines,)``.
    complete : numpy.ndarray of bool
        Every element of the line is defined (then ``eps`` bounds ``sigma_max(P - P~)``).
    probability : float
        ``(1 - gamma)^(p m)``, the joint confidence of a complete line.
    n_cycle : int
    dof : float
        ``2 (n_cycle - 1)``.
    """

    indices: np.ndarray
    P: np.ndarray
    rho: np.ndarray
    eps: np.ndarray
    complete: np.ndarray
    probability: float
    n_cycle: int
    dof: float


def etfe_bound(experiments: Sequence[tuple[object, object]], Ns: int, indices: object, *, confidence: float = 0.95,
               skip: int = 0, rel_excitation: float = 1e-8) -> EtfeBound:
    """The Bayard-Hadaegh ETFE bound (4.23)-(4.35) from periodic experiments.

    Parameters
    ----------
    experiments : sequence of (u, y)
        One experiment per input ``n1`` (``m`` of them): ``u`` ``(N, m)`` and ``y`` ``(N, p)`` samples with
        ``N = n_total Ns``; in experiment ``n1`` column ``n1`` of ``u`` is the excitation whose response is
        estimated (other inputs must not excite the same bins; a zippered design's single record may be
        passed ``m`` times).
    Ns : int
        Samples per period.
    indices : array_like of int
        DFT bins to estimate, ``1 <= k < Ns / 2``.
    confidence : float
        ``1 - gamma`` per element.
    skip : int
        Leading cycles dropped (transient).
    rel_excitation : float
        A bin counts as excited by input ``n1`` when ``|U| > rel_excitation max |U|``.

    Returns
    -------
    EtfeBound
    """
    if not isinstance(Ns, int | np.integer) or Ns < 2:
        raise InputError(f"Ns must be an integer >= 2, got {Ns!r}")
    if not isinstance(skip, int | np.integer) or skip < 0:
        raise InputError(f"skip must be an integer >= 0, got {skip!r}")
    idx = np.asarray(indices)
    if idx.ndim != 1 or idx.size == 0 or idx.dtype.kind not in "iu" or np.any(idx < 1) or np.any(2 * idx >= Ns):
        raise InputError(f"indices must be a non-empty 1-D integer array of bins 1 <= k < Ns/2 = {Ns / 2}")
    if len(experiments) == 0:
        raise InputError("experiments must hold one (u, y) pair per input")
    m = len(experiments)
    F = None
    P = rho = None
    n_cycle = None
    for n1, pair in enumerate(experiments):
        try:
            u_raw, y_raw = pair
        except (TypeError, ValueError) as exc:
            raise InputError(f"experiments[{n1}] must be a pair (u, y)") from exc
        u, y = as_record(u_raw, y_raw, inputs=m, name=f"experiments[{n1}]")
        N = u.shape[0]
        if N % Ns:
            raise InputError(f"experiments[{n1}] has {N} samples, not a whole number of periods Ns = {Ns}")
        cycles = N // Ns - skip
        if cycles < 2:
            raise InputError(f"experiments[{n1}] keeps {cycles} cycle(s) after skip = {skip}; the noise estimate "
                             "needs at least 2")
        if n_cycle is None:
            n_cycle = cycles
            F = fisher_quantile(confidence, 2, 2 * (n_cycle - 1))
            p = y.shape[1]
            P = np.full((idx.size, p, m), np.nan, complex)
            rho = np.full((idx.size, p, m), np.nan)
        elif cycles != n_cycle:
            raise InputError(f"experiments[{n1}] keeps {cycles} cycles, experiments[0] {n_cycle}: use equal lengths")
        if y.shape[1] != P.shape[1]:
            raise InputError(f"experiments[{n1}] has {y.shape[1]} outputs, experiments[0] {P.shape[1]}")
        ys = y[skip * Ns :].reshape(n_cycle, Ns, -1)
        us = u[skip * Ns :, n1].reshape(n_cycle, Ns)
        Y = np.fft.fft(ys, axis=1)[:, idx, :]  # (cycles, lines, p), (4.25)
        U = np.fft.fft(us, axis=1)[:, idx].mean(axis=0)  # (lines,), (4.26); periodic input, mean of the cycles
        Ubar = np.abs(np.fft.fft(us.mean(axis=0)))
        excited = np.abs(U) > rel_excitation * max(float(np.max(Ubar)), np.finfo(float).tiny)
        Yb = Y.mean(axis=0)  # (4.24)
        var = np.sum(np.abs(Y - Yb[None]) ** 2, axis=0) / (n_cycle * (n_cycle - 1))  # var of Y_bar
        P[excited, :, n1] = Yb[excited] / U[excited, None]  # (4.23)
        rho[excited, :, n1] = var[excited] / np.abs(U[excited, None]) ** 2 * F  # (4.31)-(4.34)
    defined = np.isfinite(rho)
    eps = np.sqrt(np.sum(np.where(defined, rho, 0.0), axis=(1, 2)))
    complete = np.all(defined, axis=(1, 2))
    return EtfeBound(indices=idx.astype(int), P=P, rho=rho, eps=eps, complete=complete,
                     probability=float(confidence ** (P.shape[1] * m)), n_cycle=int(n_cycle), dof=2.0 * (n_cycle - 1))
