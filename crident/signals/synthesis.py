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

import numpy as np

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


def schroeder_phases(layout: Layout, trig: str = "cos") -> np.ndarray:
    """Schroeder phases (2.112) for every line, shape ``(n_lines,)``, in rad, wrapped to ``[0, 2 pi)``.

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
    if trig not in TRIG_FORMS:
        raise ValueError(f"trig must be one of {TRIG_FORMS}, got {trig!r}")
    C = np.abs(layout.coefficient_matrix())  # (n_lines, m), snow lines at their upper bound
    idx = layout.indices
    phases = np.zeros(layout.n_lines)
    assigned = np.zeros(layout.n_lines, dtype=bool)
    for c in range(layout.channels):
        rows = np.flatnonzero(C[:, c] > 0)
        if rows.size == 0:
            continue
        # power per harmonic of this channel (several lines on one harmonic add their amplitudes)
        harm, inv = np.unique(idx[rows], return_inverse=True)
        amp = np.zeros(harm.size)
        np.add.at(amp, inv, C[rows, c])
        alpha = amp**2 / np.sum(amp**2)
        cum = np.cumsum(harm * alpha)
        phi = 2.0 * np.pi * cum[inv]
        take = ~assigned[rows]
        phases[rows[take]] = phi[take]
        assigned[rows[take]] = True
    if trig == "sin":
        phases = phases - np.pi / 2.0
    return np.mod(phases, 2.0 * np.pi)


def phases_by_name(layout: Layout, name: str, seed: int | None = 0) -> np.ndarray:
    """Phases ``"zero"``, ``"schroeder"`` or ``"random"`` (with ``seed``) for ``layout``."""
    if name == "zero":
        return zero_phases(layout)
    if name == "schroeder":
        return schroeder_phases(layout)
    if name == "random":
        return random_phases(layout, seed)
    raise ValueError(f"phases must be one of ('zero', 'schroeder', 'random'), got {name!r}")


def synthesize(layout: Layout, phases: np.ndarray | str | None = None, scales: np.ndarray | None = None,
               seed: int | None = 0) -> np.ndarray:
    """One period of the signals of ``layout``, shape ``(Ns, m)`` (thin wrapper of
    :meth:`Layout.synthesize`).

    Parameters
    ----------
    layout : Layout
        The layout.
    phases : array_like of shape (n_lines,) or {"zero", "schroeder", "random"}, optional
        Line phases in rad (default zeros), or the name of a phasing rule.
    scales : array_like of shape (n_lines,), optional
        Amplitude scales (default 1, upper bound for snow lines).
    seed : int, optional
        Seed for ``phases="random"``.
    """
    if isinstance(phases, str):
        phases = phases_by_name(layout, phases, seed)
    return layout.synthesize(phases, scales)
