"""Phases and time-signal synthesis for spectrum layouts.

The phase of line ``l`` is the ``phi_l`` of :class:`crident.signals.layout.Layout`: the signal is
``u_c(k) = sum_l a_l A_lc cos(omega_l k T + phi_l + theta_lc)``.

Schroeder phases (2.112)
------------------------
``phi_i = 2 pi sum_{j <= i} j alpha_j``, where ``j`` runs over the **harmonic indices** of the grid
(as in (2.112), whose sum runs over the whole grid with ``alpha_j = 0`` on unexcited harmonics) and
``alpha_j`` is the normalised power of the channel, ``alpha_j = |C_jc|^2 / sum_i |C_ic|^2`` with
``C`` the complex coefficients of the channel (snow lines at their initial scale, the upper bound).
Each channel is phased over its own lines; a line that drives several channels (a correlated or
shifted line) takes the phase computed for the lowest-numbered channel it drives (channel 0 for
every shared line of the thesis' layouts).

The formula is stated for ``cos`` (``trig="cos"``, default).  The thesis' Figure 3 example (10 equal
harmonics: CF 4.4721 with zero phases, 1.8767 with Schroeder phases) is reproduced, to four decimals,
by harmonics 1..10 on a grid of ``Ns = 69`` samples (or a multiple), with the Schroeder phases
applied to **sines**, ``sin(omega_i k T + phi_i)`` = ``trig="sin"`` (cosine phases ``phi_i - pi/2``):
CF = 1.87674.  Zero phases with cosines give ``sqrt(20) = 4.47214`` on any grid.  We searched
``Ns = 21 .. 2000``, harmonic sets (1..10 and shifted or odd-harmonic sets), the variants ``i(i+1)``,
``i^2``, ``i(i-1)`` of the quadratic phase (times 1/2, 1, 2) and cos/sin: with harmonics 1..10 the only
hits are (2.112) on sines at ``Ns = 69, 138, 207``; the few other hits (e.g. harmonics 3..12 with
``pi i^2/10`` on sines at ``Ns = 109``) are isolated coincidences of an oscillating function of ``Ns``.
The continuous-time values are 1.9162 (cos) and 1.8877 (sin).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from crident.errors import InputError, require_choice
from crident.signals.layout import Layout
from crident.signals.limits import check_seed

TRIG_FORMS = ("cos", "sin")


def zero_phases(layout: Layout) -> np.ndarray:
    """All phases zero, shape ``(n_lines,)``."""
    return np.zeros(layout.n_lines)


def random_phases(layout: Layout, seed: int | np.random.Generator | None = 0) -> np.ndarray:
    """Independent phases uniform on ``[0, 2 pi)``, shape ``(n_lines,)``.

    Parameters
    ----------
    layout : Layout
        The layout whose lines are phased.
    seed : int or numpy.random.Generator, optional
        Seed of :func:`numpy.random.default_rng` (or a generator), default 0.
    """
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(check_seed(seed))
    return rng.uniform(0.0, 2.0 * np.pi, size=layout.n_lines)


def _per_channel_phases(layout: Layout, rule: Callable[[np.ndarray, np.ndarray], np.ndarray]) -> np.ndarray:
    """Phase every channel over its own harmonics with ``rule(harmonics, powers) -> phases``.

    ``powers`` are the normalised powers of the channel's harmonics (several lines on one harmonic add
    their amplitudes; snow lines at their upper bound).  A line that drives several channels takes the
    phase computed on the lowest channel it drives.
    """
    C = np.abs(layout.coefficient_matrix())  # (n_lines, m), snow lines at their upper bound
    idx = layout.indices
    phases = np.zeros(layout.n_lines)
    assigned = np.zeros(layout.n_lines, dtype=bool)
    for c in range(layout.channels):
        rows = np.flatnonzero(C[:, c] > 0)
        if rows.size == 0:
            continue
        harm, inv = np.unique(idx[rows], return_inverse=True)
        amp = np.zeros(harm.size)
        np.add.at(amp, inv, C[rows, c])
        alpha = amp**2 / np.sum(amp**2)
        phi = rule(harm, alpha)[inv]
        take = ~assigned[rows]
        phases[rows[take]] = phi[take]
        assigned[rows[take]] = True
    return phases


def _check_trig(trig: str) -> None:
    require_choice("trig:", trig, TRIG_FORMS, joined=True)


def schroeder_phases(layout: Layout, trig: str = "cos") -> np.ndarray:
    """Schroeder phases (2.112) for every line, shape ``(n_lines,)``, in rad, wrapped to ``[0, 2 pi)``.

    (2.112) is Schroeder's rule for a **flat** spectrum; for unequal powers see
    :func:`schroeder_phases_weighted`.

    Parameters
    ----------
    layout : Layout
        The layout.
    trig : {"cos", "sin"}, optional
        ``"cos"`` (default) uses (2.112) directly as the cosine phase; ``"sin"`` applies it to sines,
        i.e. returns ``phi - pi/2`` (the convention of the thesis' Figure 3, see the module notes).

    Returns
    -------
    numpy.ndarray
        One phase per line; a shared line gets the phase computed on its lowest channel.
    """
    _check_trig(trig)
    phases = _per_channel_phases(layout, lambda harm, alpha: 2.0 * np.pi * np.cumsum(harm * alpha))
    if trig == "sin":
        phases = phases - np.pi / 2.0
    return np.mod(phases, 2.0 * np.pi)


def weighted_schroeder_rule(harmonics: np.ndarray, powers: np.ndarray) -> np.ndarray:
    """Schroeder's (1970) phases for arbitrary powers: ``phi_k = -2 pi sum_{l<k} (k - l) p_l``.

    Parameters
    ----------
    harmonics : numpy.ndarray of int, shape (n,)
        Sorted harmonic indices ``k`` of the excited lines.
    powers : numpy.ndarray, shape (n,)
        Their normalised powers ``p`` (summing to 1); unexcited harmonics have ``p = 0``, so the sum runs
        over the excited ones only.

    Returns
    -------
    numpy.ndarray, shape (n,)
        The phases in rad (not wrapped), ``phi_1 = 0`` on the first line.
    """
    k = np.asarray(harmonics, dtype=float)
    p = np.asarray(powers, dtype=float)
    # sum_{l<k} (k - l) p_l = k P(<k) - Q(<k) with the cumulative sums P = sum p_l, Q = sum l p_l
    P = np.concatenate(([0.0], np.cumsum(p)[:-1]))
    Q = np.concatenate(([0.0], np.cumsum(k * p)[:-1]))
    return -2.0 * np.pi * (k * P - Q)


def schroeder_phases_weighted(layout: Layout, trig: str = "cos") -> np.ndarray:
    """Power-weighted Schroeder phases (Schroeder 1970), shape ``(n_lines,)``, rad, wrapped to ``[0, 2 pi)``.

    ``phi_k = phi_1 - 2 pi sum_{l<k} (k - l) p_l`` over the harmonic indices ``k`` of each channel, with
    ``p_l`` the channel's normalised powers (see :func:`weighted_schroeder_rule`); each channel is phased
    over its own lines, a shared line takes the phase of its lowest channel, as in
    :func:`schroeder_phases`.

    On a flat spectrum (equal powers on harmonics ``1..N``) this is (2.112) reflected in time and
    shifted: ``phi_k = -pi k (k - 1) / N = -phi_k^{(2.112)} + 2 pi k / N``, so the signal is the (2.112)
    signal run backwards and delayed by ``Ns / N`` samples and has the same crest factor (exactly when
    ``N`` divides ``Ns``).  On a two-level spectrum (a primary band and a secondary band at lower
    power) it keeps the energy spread over the period where (2.112) does not: with the standard zippered
    layout of Table 2 (2 channels, Ns = 210, ns = na = 26, hf = 0.1 read as power) the larger crest
    factor is 2.14 against 2.52 for (2.112) (3.23 against 2.14 at Ns = 420); on a flat band of 26 lines
    with a power-0.1 secondary band up to Nyquist (Ns = 210) 1.94 against 2.83.  The modified zippered
    layout of Table 2 (gamma = 64.5) gives 2.46 against 2.68.

    Parameters
    ----------
    layout : Layout
        The layout.
    trig : {"cos", "sin"}, optional
        As in :func:`schroeder_phases`.
    """
    _check_trig(trig)
    phases = _per_channel_phases(layout, weighted_schroeder_rule)
    if trig == "sin":
        phases = phases - np.pi / 2.0
    return np.mod(phases, 2.0 * np.pi)


PHASE_RULES: dict[str, str] = {
    "zero": "all phases zero",
    "schroeder": "Schroeder phases (2.112), for flat spectra",
    "random": "independent uniform phases on [0, 2 pi) (with seed)",
    "schroeder-weighted": "power-weighted Schroeder phases (Schroeder 1970), for any spectrum",
}
"""The phasing rules of :func:`phases_by_name`, with a one-line description each."""

PHASE_NAMES: tuple[str, ...] = tuple(PHASE_RULES)
"""The names :func:`phases_by_name` accepts."""

DEFAULT_START_PHASES = "schroeder-weighted"
"""The rule used where a start (or fixed phases) is needed and none is named."""


def phases_by_name(layout: Layout, name: str, seed: int | None = 0) -> np.ndarray:
    """Phases of rule ``name`` (one of :data:`PHASE_NAMES`, ``"random"`` with ``seed``) for ``layout``.

    Raises
    ------
    InputError
        For an unknown name.
    """
    if name == "zero":
        return zero_phases(layout)
    if name == "schroeder":
        return schroeder_phases(layout)
    if name == "schroeder-weighted":
        return schroeder_phases_weighted(layout)
    if name == "random":
        return random_phases(layout, seed)
    raise InputError(f"phases: unknown value {name!r}; allowed: {', '.join(PHASE_NAMES)}")


def synthesize(layout: Layout, phases: np.ndarray | str | None = None, scales: np.ndarray | None = None,
               seed: int | None = 0) -> np.ndarray:
    """One period of the signals of ``layout``, shape ``(Ns, m)`` (thin wrapper of
    :meth:`Layout.synthesize`).

    Parameters
    ----------
    layout : Layout
        The layout.
    phases : array_like of shape (n_lines,) or str, optional
        Line phases in rad (default zeros), or the name of a phasing rule (:data:`PHASE_NAMES`).
    scales : array_like of shape (n_lines,), optional
        Amplitude scales (default 1, upper bound for snow lines).
    seed : int, optional
        Seed for ``phases="random"``.
    """
    if isinstance(phases, str):
        phases = phases_by_name(layout, phases, seed)
    return layout.synthesize(phases, scales)
