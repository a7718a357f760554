"""Empirical transfer-function estimate (ETFE) from multi-cycle periodic data, thesis Chapter 3, (3.2).

For a periodic input the DFT of one cycle of the steady-state output is ``Y[k] = G(e^{j w_k}) U[k]`` on
every bin ``k``.  The estimate uses the kept cycles (after ``skip_cycles`` of transient) of one or more
records:

* a line excited by one input ``j`` alone (zippered designs) gives the column ``G[:, j]`` as the average
  over the kept cycles of ``Y_c[k] / U_c[k, j]`` (the ratio of the averaged DFTs, (3.2), for a periodic
  input whose cycles are equal);
* a line excited by several inputs ``J`` (the correlated lines of a modified zippered design, shifted
  designs) gives the columns ``G[:, J]`` only when the kept cycles carry ``|J|`` independent excitation
  directions ``U_c[k, J]`` (distinct experiments, or distinct cycles): the least-squares solution of
  ``Y_c[k] = G[:, J] U_c[k, J]`` over the cycles.  With fewer directions those elements are marked
  undefined.

The one-input case is the same least-squares solution, so one formula serves both.  The noise variance of
each element is the cycle-to-cycle spread: ``sigma_i^2 [(U^H U)^{-1}]_{jj}`` with ``sigma_i^2`` the
residual variance of output ``i`` over the ``K - |J|`` spare cycles (``nan`` without spare cycles).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from crident.errors import InputError
from crident.frequency.data import as_records, check_period, cycle_spectra
from crident.frequency.response import FrequencyResponse

POWER_RTOL = 1e-10
"""An input has power on a bin when its power there exceeds this fraction of its largest bin power."""

RANK_RTOL = 1e-8
"""Excitation directions are independent when the smallest singular value of the stacked ``U_c[k, J]``
exceeds this fraction of the largest."""


def excitation(U: NDArray[np.complex128], layout: Any = None, rtol: float = POWER_RTOL) -> NDArray[np.bool_]:
    """Which input excites which bin, shape ``(Ns//2 + 1, m)`` (``False`` on DC and Nyquist).

    Parameters
    ----------
    U : ndarray of complex, shape (K, Ns//2 + 1, m)
        Per-cycle DFTs of the inputs.
    layout : crident.signals.layout.Layout, optional
        When given, its lines say which input excites which bin (its amplitude matrix); otherwise the input
        power decides (``> rtol`` times the input's largest bin power, averaged over cycles).
    """
    nb, m = U.shape[1], U.shape[2]
    Ns = 2 * (nb - 1) if layout is None else layout.Ns
    if layout is not None:
        if layout.channels != m:
            raise InputError(f"layout has {layout.channels} channels, the data have {m} inputs")
        E = np.zeros((nb, m), dtype=bool)
        A = layout.amplitude_matrix()
        for ln, row in zip(layout.lines, A, strict=True):
            E[ln.index] |= (np.abs(row) > 0) | np.isin(np.arange(m), ln.channels) & ln.free
    else:
        P = np.mean(np.abs(U) ** 2, axis=0)
        P[0] = 0.0
        top = P.max(axis=0)
        E = (P > rtol * np.where(top > 0, top, np.inf)) & (top > 0)
    E[0] = False
    if Ns % 2 == 0:
        E[Ns // 2] = False
    return E


def checked_excitation(U: NDArray[np.complex128], layout: Any = None, rtol: float = POWER_RTOL) -> NDArray[np.bool_]:
    """:func:`excitation`, refusing a layout line that the data do not excite (an input without power on a
    line the layout assigns to it: an :class:`InputError` naming the input and the line)."""
    E = excitation(U, layout, rtol)
    if layout is not None:
        missing = E & ~excitation(U, None, rtol)
        if np.any(missing):
            k, j = np.argwhere(missing)[0]
            raise InputError(f"input u{j + 1} has no power on line {int(k)}, which the layout says it excites "
                             f"({int(missing.sum())} such lines in all)")
    return E


def select_lines(E: NDArray[np.bool_], Ns: int, lines: Sequence[int] | None = None) -> NDArray[np.int64]:
    """The bins to estimate: ``lines`` (checked: on ``1 <= k < Ns/2`` and excited by some input) or every
    excited bin of the excitation table ``E`` (:func:`excitation`, shape ``(Ns//2 + 1, m)``)."""
    if lines is None:
        idx = np.flatnonzero(E.any(axis=1))
    else:
        idx = np.asarray(lines)
        if idx.ndim != 1 or idx.size == 0 or not np.issubdtype(idx.dtype, np.integer):
            raise InputError(f"lines must be a non-empty 1-D list of integer DFT bins, got {lines!r}")
        out = idx[(idx < 1) | (2 * idx >= Ns)]
        if out.size:
            raise InputError(f"lines must lie on 1 <= line < Ns/2 = {Ns / 2:g}, got {out[:5].tolist()}")
        dead = idx[~E[idx].any(axis=1)]
        if dead.size:
            raise InputError(f"lines: no input has power on requested line(s) {dead[:8].tolist()} (an estimate "
                             f"needs an excited input on every line)")
    if idx.size == 0:
        raise InputError("the inputs have no power on any line between DC and Nyquist: nothing to estimate")
    return idx.astype(np.int64)


def etfe(u: Any, y: Any, Ns: int, T: float = 1.0, *, skip_cycles: int = 1, layout: Any = None,
         lines: Sequence[int] | None = None, power_rtol: float = POWER_RTOL,
         rank_rtol: float = RANK_RTOL) -> FrequencyResponse:
    """ETFE of a multi-cycle periodic experiment (or several), thesis (3.2).

    Parameters
    ----------
    u, y : array_like, shapes (N, m) and (N, p), or lists of such records
        Input and output samples; ``N`` a whole number of periods.  Several records (experiments with the
        same period, e.g. modified zippered designs with distinct directions) are pooled cycle by cycle.
    Ns : int
        Period in samples.
    T : float, optional
        Sampling time in minutes (places the lines at ``w = 2 pi k / (Ns T)`` rad/min).
    skip_cycles : int, optional
        Cycles dropped at the start of every record (transient), default 1.
    layout : crident.signals.layout.Layout, optional
        The design: which input excites which line.  Without it the input power decides.
    lines : sequence of int, optional
        The bins to estimate (default: every bin some input excites).  A requested bin on which no input
        has power is refused, and so is a bin the layout assigns to an input without power there.
    power_rtol, rank_rtol : float, optional
        See :data:`POWER_RTOL` and :data:`RANK_RTOL`.

    Returns
    -------
    FrequencyResponse
        Shape ``(lines, p, m)``; ``defined[l, :, j]`` where input ``j`` excites line ``l`` and the
        directions resolve it; ``noise_variance`` when at least two cycles are kept.
    """
    Ns = check_period(Ns)
    if not (np.isfinite(T) and T > 0):
        raise InputError(f"T must be a finite sampling time > 0 (minutes), got {T!r}")
    U, Y = cycle_spectra(as_records(u, y), Ns, skip_cycles)
    K, nb, m = U.shape
    p = Y.shape[2]
    if layout is not None and layout.Ns != Ns:
        raise InputError(f"layout has Ns = {layout.Ns}, the period is {Ns}")
    E = checked_excitation(U, layout, power_rtol)
    idx = select_lines(E, Ns, lines)
    L = idx.size
    G = np.full((L, p, m), np.nan + 0j)
    D = np.zeros((L, p, m), dtype=bool)
    V = np.full((L, p, m), np.nan)
    for l, k in enumerate(idx):
        J = np.flatnonzero(E[k])
        Uk = U[:, k, J]  # (K, |J|)
        Yk = Y[:, k, :]  # (K, p)
        s = np.linalg.svd(Uk, compute_uv=False)
        if s.size < J.size or s[-1] <= rank_rtol * s[0]:
            continue  # fewer independent directions than inputs on this line: undefined
        X, *_ = np.linalg.lstsq(Uk, Yk, rcond=None)  # (|J|, p): Yk = Uk X, X = G[:, J]^T
        G[l][:, J] = X.T
        D[l][:, J] = True
        dof = K - J.size
        if dof > 0:
            R = Yk - Uk @ X
            sigma2 = np.sum(np.abs(R) ** 2, axis=0) / dof  # (p,)
            ginv = np.real(np.diag(np.linalg.inv(Uk.conj().T @ Uk)))  # (|J|,)
            V[l][:, J] = np.outer(sigma2, ginv)
    return FrequencyResponse(G, idx.astype(np.int64), Ns, float(T), D, V if K >= 2 else None, method="etfe")
