"""Empirical transfer-function estimate (ETFE) from multi-cycle periodic data, thesis Chapter 3, (3.2).

For a periodic input the DFT of one cycle of the steady-state output is ``Y[k] = G(e^{j w_k}) U[k]`` on
every bin ``k``.  The estimate uses the kept cycles (after ``skip`` cycles of transient) of one or more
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

from crident.errors import InputError, require_finite
from crident.frequency.data import cycle_spectra, periodic_record
from crident.frequency.response import FrequencyResponse

POWER_RTOL = 1e-10
"""The ``"power"`` rule: an input has power on a bin when its power there exceeds this fraction of its largest
bin power.  (The ``"floor"`` rule uses it too, as a lower bound: exact data keep the old answer.)"""

FLOOR_FACTOR = 100.0
"""The ``"floor"`` rule: a bin is excited when its power exceeds this factor (20 dB) times the noise floor."""

FLOOR_SPREAD = 1.5
"""A noise floor varies from bin to bin (exponentially distributed power: upper over lower quartile about 4.8);
a group of designed lines of equal amplitude does not.  Bins whose quartile ratio is below this are no floor."""

ZERO_RTOL = 1e-24
"""Bins whose power is below this fraction of the input's largest are numerically zero (no signal, no noise
floor: float round-off of exact data, or the empty bins of a signal that repeats within its period)."""

FLOOR_MIN_BINS = 3
"""The noise floor is the median of at least this many bins; with fewer below the lines there is none."""

EXCITATION_RULES = ("floor", "power")
"""How the data say which input excites which bin when no layout does (:func:`excitation`)."""

RANK_RTOL = 1e-8
"""Excitation directions are independent when the smallest singular value of the stacked ``U_c[k, J]``
exceeds this fraction of the largest."""


def bin_power(U: NDArray[np.complex128], groups: Any = None) -> NDArray[np.float64]:
    """The power of the periodic part of every input on every bin, shape ``(Ns//2 + 1, m)``.

    ``|mean_c U_c[k, j]|^2`` over the cycles ``c`` of each record (``groups[c]`` its record; default one record),
    averaged over the records: noise that varies from cycle to cycle falls by the number of cycles, a line
    keeps its power, and records of distinct directions (``[s, s]``, ``[s, -s]``) do not cancel.
    """
    g = np.zeros(U.shape[0], dtype=np.int64) if groups is None else np.asarray(groups, dtype=np.int64)
    if g.shape != (U.shape[0],):
        raise InputError(f"groups must give the record of each of the {U.shape[0]} cycles, got shape {g.shape}")
    labels = np.unique(g)
    return np.mean([np.abs(U[g == r].mean(axis=0)) ** 2 for r in labels], axis=0)


def cycle_noise(U: NDArray[np.complex128], groups: Any = None) -> NDArray[np.float64]:
    """The cycle-to-cycle noise power of every input, shape ``(m,)``: the median over the bins above DC of
    ``sum_c |U_c[k, j] - mean_{c' in record} U_c'[k, j]|^2 / (K - records)`` (zero for data
    whose cycles repeat exactly, rounded or not; zero without two cycles in some record)."""
    g = np.zeros(U.shape[0], dtype=np.int64) if groups is None else np.asarray(groups, dtype=np.int64)
    labels = np.unique(g)
    dof = U.shape[0] - labels.size
    if dof <= 0:
        return np.zeros(U.shape[2])
    D = U.copy()
    for r in labels:
        D[g == r] -= U[g == r].mean(axis=0)
    S = np.sum(np.abs(D) ** 2, axis=0) / dof  # (bins, m)
    return np.median(S[1:], axis=0) if S.shape[0] > 1 else np.zeros(U.shape[2])


def noise_floor_split(P: NDArray[np.float64], factor: float = FLOOR_FACTOR) -> NDArray[np.bool_]:
    """Which bins of one input's power ``P`` (shape ``(bins,)``, e.g. from :func:`bin_power`) stand above its
    noise floor.

    The rule (documented threshold, median-based): bins below ``ZERO_RTOL`` times the largest are numerically
    zero and never excited.  Sort the others by power, ``p_1 >= p_2 >= ... >= p_n``.  The excited bins are the
    ``k`` strongest for the largest ``k`` with ``p_k > factor * median(p_{k+1}, ..., p_n) >= p_{k+1}`` over at least
    ``FLOOR_MIN_BINS`` remaining bins that vary like noise (upper quartile at least ``FLOOR_SPREAD`` times the
    lower): the median of the bins below the lines is the floor, and the weakest line stands ``factor`` (20 dB)
    above it.  Exponentially distributed noise power exceeds 100 times its median with probability
    ``exp(-69)``; a weaker group of designed lines of one amplitude (exact data) is flat, so it is no floor.
    With no such ``k`` (exact data, a broadband input, or lines no higher than the noise) every non-zero bin
    counts.

    Returns
    -------
    ndarray of bool, shape (bins,)
    """
    P = np.asarray(P, dtype=float)
    top = float(P.max(initial=0.0))
    E = np.zeros(P.shape, dtype=bool)
    if not top > 0:
        return E
    live = np.flatnonzero(P > ZERO_RTOL * top)
    order = live[np.argsort(-P[live], kind="stable")]
    p = P[order]
    n = p.size
    keep = n
    for k in range(n - FLOOR_MIN_BINS, 0, -1):  # largest k first: the weakest line above the floor
        r = n - k  # p is sorted: the median of p[k:] is its middle element (or the mean of the middle two)
        med = p[k + r // 2] if r % 2 else 0.5 * (p[k + r // 2 - 1] + p[k + r // 2])
        if p[k - 1] > factor * med >= p[k]:  # the threshold splits exactly there: the rest is all floor
            q25, q75 = np.quantile(p[k:], [0.25, 0.75])
            if q75 >= FLOOR_SPREAD * q25:
                keep = k
                break
    E[order[:keep]] = True
    return E


def excitation(U: NDArray[np.complex128], layout: Any = None, rtol: float = POWER_RTOL, *, rule: str = "floor",
               floor_factor: float = FLOOR_FACTOR, groups: Any = None, Ns: int | None = None) -> NDArray[np.bool_]:
    """Which input excites which bin, shape ``(Ns//2 + 1, m)`` (``False`` on DC and Nyquist).

    Parameters
    ----------
    U : ndarray of complex, shape (K, Ns//2 + 1, m)
        Per-cycle DFTs of the inputs.
    layout : crident.signals.layout.Layout, optional
        When given, its lines say which input excites which bin (its amplitude matrix): the design decides.
    rtol : float, optional
        The ``"power"`` rule's fraction (:data:`POWER_RTOL`), also the ``"floor"`` rule's lower bound.
    rule : {"floor", "power"}, optional
        Without a layout: ``"floor"`` (default) counts a bin when its periodic power (:func:`bin_power`) stands
        ``floor_factor`` above the input's noise floor (:func:`noise_floor_split`), so data rounded to a few
        digits or with additive noise keep their designed lines and no other; ``"power"`` counts a bin when
        its mean power exceeds ``rtol`` times the input's largest (exact data only).
    floor_factor : float, optional
        See :data:`FLOOR_FACTOR`.
    groups : array_like of int, shape (K,), optional
        The record of every cycle (:func:`crident.frequency.data.cycle_spectra` with ``groups=True``).
    Ns : int, optional
        The period (default the layout's, else ``2 (bins - 1)``: give it for an odd period, whose last bin
        lies below Nyquist).
    """
    if rule not in EXCITATION_RULES:
        raise InputError(f"excitation must be one of {EXCITATION_RULES}, got {rule!r}")
    floor_factor = require_finite("floor_factor", floor_factor, positive=True)
    nb, m = U.shape[1], U.shape[2]
    Ns = layout.Ns if layout is not None else 2 * (nb - 1) if Ns is None else int(Ns)
    if layout is not None:
        if layout.channels != m:
            raise InputError(f"layout has {layout.channels} channels, the data have {m} inputs")
        E = np.zeros((nb, m), dtype=bool)
        A = layout.amplitude_matrix()
        for ln, row in zip(layout.lines, A, strict=True):
            E[ln.index] |= (np.abs(row) > 0) | np.isin(np.arange(m), ln.channels) & ln.free
    elif rule == "power":
        P = np.mean(np.abs(U) ** 2, axis=0)
        P[0] = 0.0
        top = P.max(axis=0)
        E = (P > rtol * np.where(top > 0, top, np.inf)) & (top > 0)
    else:
        P = bin_power(U, groups)
        P[0] = 0.0
        if Ns % 2 == 0:
            P[Ns // 2] = 0.0
        top = P.max(axis=0)
        E = np.stack([noise_floor_split(P[:, j], floor_factor) for j in range(m)], axis=1)
        E &= P > rtol * top
    E[0] = False
    if Ns % 2 == 0:
        E[Ns // 2] = False
    return E


def checked_excitation(U: NDArray[np.complex128], layout: Any = None, rtol: float = POWER_RTOL, *,
                       rule: str = "floor", floor_factor: float = FLOOR_FACTOR, groups: Any = None,
                       Ns: int | None = None) -> NDArray[np.bool_]:
    """:func:`excitation`, refusing a layout line that the data do not excite (an input without power above its
    noise floor on a line the layout assigns to it: an :class:`InputError` naming the input and the line)."""
    E = excitation(U, layout, rtol, rule=rule, floor_factor=floor_factor, groups=groups, Ns=Ns)
    if layout is not None:
        seen = excitation(U, None, rtol, rule=rule, floor_factor=floor_factor, groups=groups, Ns=layout.Ns)
        if rule == "floor":
            # an input whose designed line powers themselves span more than the floor factor (a modified zippered
            # design with a large gamma: correlated lines ~gamma^2 above the uncorrelated ones) would have its
            # weaker designed lines read as the floor: for it, a line counts when it has any power (rule "power")
            A = np.abs(layout.amplitude_matrix()) ** 2
            wide = [j for j in range(A.shape[1]) if np.any(A[:, j] > 0)
                    and A[:, j].max() > floor_factor * A[A[:, j] > 0, j].min()]
            if wide:
                by_power = excitation(U, None, rtol, rule="power", groups=groups, Ns=layout.Ns)
                seen[:, wide] = by_power[:, wide]
        missing = E & ~seen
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


def etfe(u: Any, y: Any = None, Ns: int | None = None, T: float | None = None, *, skip: int | None = None,
         layout: Any = None, lines: Sequence[int] | None = None, excitation: str = "floor",
         floor_factor: float = FLOOR_FACTOR, power_rtol: float = POWER_RTOL, rank_rtol: float = RANK_RTOL,
         skip_cycles: int | None = None) -> FrequencyResponse:
    """ETFE of a multi-cycle periodic experiment (or several), thesis (3.2).

    Parameters
    ----------
    u : ExperimentRecord or array_like, shape (N, m), or list of arrays
        A :class:`crident.record.ExperimentRecord` (its period, ``T`` and experiments), or the input samples
        (with ``y``); ``N`` a whole number of periods.  Several experiments (the same period, e.g. modified
        zippered designs with distinct directions) are pooled cycle by cycle.
    y : array_like, shape (N, p), or list of arrays
        Output samples (with raw ``u`` only).
    Ns : int, optional
        Period in samples: the record's (must match when given); required with raw arrays.
    T : float, optional
        Sampling time in minutes (places the lines at ``w = 2 pi k / (Ns T)`` rad/min): the record's (must
        match when given), default 1 for raw arrays.
    skip : int, optional
        Whole cycles dropped at the start of every experiment (transient), default 1 (``skip_cycles``, the
        former name, is still accepted).
    layout : crident.signals.layout.Layout, optional
        The design: which input excites which line.  Without it the data decide (``excitation``).
    excitation : {"floor", "power"}, optional
        How the data decide without a layout (:func:`excitation`): the noise floor (default) or the legacy
        relative power ``power_rtol``.
    floor_factor : float, optional
        See :data:`FLOOR_FACTOR`.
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
    rec, Ns, skip = periodic_record(u, y, Ns, T, skip, skip_cycles, "the ETFE")
    T = rec.T
    U, Y, groups = cycle_spectra(list(rec.experiments), Ns, skip, groups=True)
    K, nb, m = U.shape
    p = Y.shape[2]
    if layout is not None and layout.Ns != Ns:
        raise InputError(f"layout has Ns = {layout.Ns}, the period is {Ns}")
    E = checked_excitation(U, layout, power_rtol, rule=excitation, floor_factor=floor_factor, groups=groups, Ns=Ns)
    idx = select_lines(E, Ns, lines)
    # directions must stand above the cycle-to-cycle noise: noise alone must not resolve correlated lines
    u_noise = cycle_noise(U, groups) if excitation == "floor" else np.zeros(m)
    L = idx.size
    G = np.full((L, p, m), np.nan + 0j)
    D = np.zeros((L, p, m), dtype=bool)
    V = np.full((L, p, m), np.nan)
    for l, k in enumerate(idx):
        J = np.flatnonzero(E[k])
        Uk = U[:, k, J]  # (K, |J|)
        Yk = Y[:, k, :]  # (K, p)
        s = np.linalg.svd(Uk, compute_uv=False)
        if s.size < J.size or s[-1] <= rank_rtol * s[0] or s[-1] ** 2 <= floor_factor * K * u_noise[J].max():
            continue  # fewer independent directions than inputs on this line (above the noise): undefined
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
