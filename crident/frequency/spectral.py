"""Spectral analysis (Blackman-Tukey), thesis Chapter 3, (3.3): ``G(w) = Phi_yu(w) Phi_u(w)^{-1}`` from
lag-windowed covariance estimates.

With the sample covariances ``R_yu(tau) = 1/N sum_t y(t + tau) u(t)^T`` and ``R_u(tau)`` (means removed) and
the Hamming lag window ``W(tau) = 0.54 + 0.46 cos(pi tau / L)`` for ``|tau| <= L`` (0 beyond),

.. math::

    \\Phi_{yu}(\\omega) = \\sum_{\\tau=-L}^{L} W(\\tau) R_{yu}(\\tau) e^{-j \\omega \\tau}, \\qquad
    \\hat G(e^{j\\omega}) = \\Phi_{yu}(\\omega) \\Phi_u(\\omega)^{-1}.

The estimate is evaluated on DFT bins ``k`` of a period of ``Ns`` samples (``omega = 2 pi k / Ns`` per
sample, ``2 pi k / (Ns T)`` rad/min), in the convention of
:meth:`crident.plants.LinearPlant.line_response`.  The window trades variance against the bias of
smoothing the spectra over a width of about ``2 pi / L``: the estimate approaches the truth as the data
and ``L`` grow together.
"""

from __future__ import annotations

import numbers
from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from crident.errors import InputError
from crident.frequency.data import _as_2d, grid_record
from crident.frequency.response import FrequencyResponse

RCOND = 1e-10
"""A line whose input spectrum ``Phi_u`` has a reciprocal condition number below this is undefined."""


def hamming_lag_window(L: int) -> NDArray[np.float64]:
    """``W(tau) = 0.54 + 0.46 cos(pi tau / L)`` for ``tau = -L .. L``, shape ``(2L + 1,)``."""
    tau = np.arange(-L, L + 1)
    return 0.54 + 0.46 * np.cos(np.pi * tau / L)


def covariances(a: NDArray[np.float64], b: NDArray[np.float64], L: int) -> NDArray[np.float64]:
    """``R_ab(tau) = 1/N sum_t a(t + tau) b(t)^T`` for ``tau = -L .. L``, shape ``(2L + 1, pa, pb)``, by FFT."""
    N = a.shape[0]
    n = int(2 ** np.ceil(np.log2(2 * N)))
    A = np.fft.rfft(a, n=n, axis=0)
    B = np.fft.rfft(b, n=n, axis=0)
    r = np.fft.irfft(A[:, :, None] * B.conj()[:, None, :], n=n, axis=0) / N  # r[tau] for tau >= 0, wraps below
    lags = np.arange(-L, L + 1)
    return r[np.mod(lags, n)]


def spa(u: Any, y: Any = None, Ns: int | None = None, lags: int | None = None, T: float | None = None, *,
        lines: Sequence[int] | None = None, skip: int = 0, rcond: float = RCOND) -> FrequencyResponse:
    """Spectral-analysis estimate with a Hamming lag window, (3.3).

    Parameters
    ----------
    u : ExperimentRecord or array_like, shape (N, m)
        A :class:`crident.record.ExperimentRecord` (one or several experiments: the covariances are pooled,
        each experiment's mean removed and no lag crossing a boundary), or the input samples (with ``y``; any
        length ``N > lags``; need not be periodic).
    y : array_like, shape (N, p)
        Output samples (with raw ``u`` only).
    Ns : int, optional
        The grid: lines are DFT bins of a period of ``Ns`` samples (default: the record's period).
    lags : int
        Window width ``L`` (``1 <= L < N``), required.
    T : float, optional
        Sampling time, minutes: the record's (must match when given), default 1 for raw arrays.
    lines : sequence of int, optional
        Bins ``1 <= k < Ns/2`` to evaluate (default: all of them).
    skip : int, optional
        Whole cycles of the period ``Ns`` dropped at the start of every experiment (``record.cycles(skip)``),
        default 0.
    rcond : float, optional
        See :data:`RCOND`.

    Returns
    -------
    FrequencyResponse
        Method ``"spa"``; every element defined on lines where ``Phi_u`` is invertible; no noise variance.
    """
    rec, Ns = grid_record(u, y, Ns, T, skip, "spectral analysis")
    T = rec.T
    parts = [(_as_2d("u", ue), _as_2d("y", ye)) for ue, ye in rec.experiments]
    N = min(ue.shape[0] for ue, _ in parts)
    if not (isinstance(lags, numbers.Integral) and not isinstance(lags, bool)) or not 1 <= lags < N:
        raise InputError(f"lags must be an integer window width 1 <= L < N = {N} samples, got {lags!r}")
    idx = np.arange(1, (Ns + 1) // 2) if lines is None else np.asarray(lines)
    if idx.ndim != 1 or idx.size == 0 or not np.issubdtype(idx.dtype, np.integer) or \
            np.any((idx < 1) | (2 * idx >= Ns)):
        raise InputError(f"lines must be integer DFT bins 1 <= k < Ns/2 = {Ns / 2:g}, got {lines!r}")
    parts = [(ue - ue.mean(axis=0), ye - ye.mean(axis=0)) for ue, ye in parts]
    if len(parts) == 1:
        u, y = parts[0]
        Ryu, Ru = covariances(y, u, lags), covariances(u, u, lags)
    else:  # pooled: sum_e N_e R_e / sum_e N_e, each experiment's lags inside it
        n_all = sum(ue.shape[0] for ue, _ in parts)
        Ryu = sum(ue.shape[0] * covariances(ye, ue, lags) for ue, ye in parts) / n_all
        Ru = sum(ue.shape[0] * covariances(ue, ue, lags) for ue, _ in parts) / n_all
        u, y = parts[0]
    W = hamming_lag_window(int(lags))
    tau = np.arange(-lags, lags + 1)
    E = W[None, :] * np.exp(-2j * np.pi * np.outer(idx, tau) / Ns)  # (lines, 2L+1)
    Pyu = np.einsum("lt,tij->lij", E, Ryu)
    Pu = np.einsum("lt,tij->lij", E, Ru)
    m, p = u.shape[1], y.shape[1]
    G = np.full((idx.size, p, m), np.nan + 0j)
    ok = 1.0 / np.linalg.cond(Pu) > rcond
    G[ok] = np.linalg.solve(np.swapaxes(Pu[ok], 1, 2), np.swapaxes(Pyu[ok], 1, 2)).swapaxes(1, 2)
    D = np.repeat(np.repeat(ok[:, None, None], p, axis=1), m, axis=2)
    return FrequencyResponse(G, idx.astype(np.int64), Ns, float(T), D, None, method="spa")
