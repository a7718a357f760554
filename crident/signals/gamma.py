r"""Power adjustment ``gamma`` of the correlated harmonics of a modified zippered spectrum.

The modified zippered spectrum (thesis Chapter 2, Section 5, (2.60)-(2.77)) adds to the ``m``
uncorrelated (zippered) lines of every group one *correlated* line shared by all channels, aligned
with a user-selected input direction ``d`` (usually the low-gain direction) and scaled by ``gamma``.
(2.76) asks that ``gamma`` place the output power at the correlated frequency inside the interval
spanned by the output power of the uncorrelated harmonics, for every output.

Reconstructed rule
------------------
The thesis does not spell out how its quoted end points are computed; the reading below is the one
that reproduces its numbers (see the table).  Let ``K`` (``n x m``) be the gain (or a frequency
response), ``A_c`` the cosine amplitude of the uncorrelated line of channel ``c`` (default 1, the
correlated base amplitude being 1 as well) and

.. math::

    \tilde d = \sqrt{m}\, d / \lVert d \rVert_2

the direction scaled to the total power of the unadjusted correlated vector ``[1 ... 1]`` of
(2.71) (so ``[1 1]`` is used as is, and a unit low-gain vector ``v`` is multiplied by
``sqrt(2)``).  The correlated line drives channel ``c`` with amplitude ``gamma |d~_c|`` and phase
offset ``arg d~_c - arg d~_1`` (2.73), (2.77).  With power ``Phi = amplitude^2 / 2`` per line:

.. math::

    \Phi_{y_j}(\omega_c) = \tfrac12 |K_{jc}|^2 A_c^2 \quad (c = 1..m, \text{ uncorrelated}),
    \qquad
    \Phi_{y_j}(\omega_*) = \tfrac12 \gamma^2 |(K \tilde d)_j|^2 \quad (\text{correlated}).

For each output ``j`` the value ``gamma_j`` puts the correlated output power at the centre, on a
logarithmic (dB) scale, of that output's uncorrelated powers -- which lies inside the interval
``[min_c Phi_yj(w_c), max_c Phi_yj(w_c)]`` of (2.76):

.. math::

    \Phi_{y_j}(\omega_*) = \Big(\prod_{c=1}^m \Phi_{y_j}(\omega_c)\Big)^{1/m}
    \iff
    \gamma_j = \frac{\big(\prod_{c=1}^m |K_{jc}| A_c\big)^{1/m}}{|(K \tilde d)_j|},

and the quoted range is the span of these per-output values,

.. math::

    \gamma_{\min} = \min_j \gamma_j \le \gamma \le \gamma_{\max} = \max_j \gamma_j .

Reproduction (``center="geometric"``, ``A_c = 1``; thesis values as printed)::

    eq.     plant / gain            direction            ours [lo, hi]       thesis [lo, hi]
    (2.78)  Model0 (2.46)           v_low (2.48)         [56.6777, 88.6016]  [56.68, 88.60]
    (2.79)  Model0 (2.46)           [1 1]                [62.2123, 77.7841]  [62.21, 77.78]
    (2.134) W-McAvoy est. (2.133)   [1 1]                [11.0944, 15.0289]  [11.08, 15.03]
    (4.119) J-S stage 2 (4.117)     v_low of (4.117)     [29.5121, 62.1792]  [29.9906, 63.1574]
    (4.122) J-S stage 3a (4.120)    v_low of (4.120)     [54.0725, 84.4036]  [54.25, 84.65]

(2.78) and (2.79) match to every printed digit.  (2.134) and (4.122) differ by less than the
change that rounding the printed gain matrix (2 and 3 decimals) can cause (see
:func:`gamma_range_envelope`); (2.134) only matches with ``d = [1 1]`` -- the direction
``[0.7331 0.6801]`` named in the text gives ``[66.48, 117.59]``.  (4.119) is 1.6 % low at both
ends (the ratio ``lo/hi`` agrees to 0.05 %), beyond the rounding of (4.117): the thesis used a
slightly different gain or uncorrelated amplitudes (``uncorrelated_amplitude=1.016`` reproduces
both ends to 0.05 %).

Candidate rules rejected (each fails at least one of (2.78)/(2.79)): per-output ``min``/``max`` of
``|K_jc|/|(K d)_j|`` (naive (2.76) end points, intersection or union over outputs), any rule with
an un-normalised or unit-norm ``v``, ``inf``-norm scaling of ``d``, power (``gamma^2``) ratios,
arithmetic mean of amplitudes (gives 77.79 for (2.79)) and of powers (88.61 for (2.78)), row sums
and row 2-norms.  The arithmetic and harmonic means are kept as options (``center``).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from typing import Literal

import numpy as np

from crident.errors import InputError, require_choice, require_finite

Center = Literal["geometric", "arithmetic", "harmonic"]
_CENTERS = ("geometric", "arithmetic", "harmonic")


def _check_gain(K: object) -> np.ndarray:
    try:
        Ka = np.asarray(K)
        Ka = Ka.astype(complex if np.iscomplexobj(Ka) else float)
    except (TypeError, ValueError) as exc:
        raise InputError(f"K must be a numeric 2-D array (n outputs x m inputs), got {K!r}") from exc
    if Ka.ndim != 2 or Ka.shape[0] < 1 or Ka.shape[1] < 1:
        raise InputError(f"K must be a non-empty 2-D array (n outputs x m inputs), got shape {Ka.shape}")
    if not np.all(np.isfinite(Ka)):
        raise InputError("K must contain only finite values")
    return Ka


def _unit_scale(Ka: np.ndarray) -> np.ndarray:
    """``Ka`` times the power of two (an exact scaling) that puts ``max |K|`` in ``[0.5, 1)``, so that
    ``K @ d``, the SVD and the products of the gamma rule neither overflow nor underflow for gains near
    the ends of the float range (every quantity of this module is invariant under ``K -> c K``)."""
    top = float(np.abs(Ka).max())
    if top == 0.0:
        return Ka
    e = -int(np.frexp(top)[1])
    if np.iscomplexobj(Ka):
        return np.ldexp(Ka.real, e) + 1j * np.ldexp(Ka.imag, e)
    return np.ldexp(Ka, e)


def _check_direction(direction: object, m: int) -> np.ndarray:
    try:
        d = np.asarray(direction)
        d = d.astype(complex if np.iscomplexobj(d) else float).reshape(-1)
    except (TypeError, ValueError) as exc:
        raise InputError(f"direction must be a numeric vector of length m, got {direction!r}") from exc
    if d.shape != (m,):
        raise InputError(f"direction must have length m = K.shape[1] = {m}, got shape {d.shape}")
    if not np.all(np.isfinite(d)):
        raise InputError("direction must contain only finite values")
    if not np.any(d != 0):
        raise InputError("direction must be nonzero (it defines the correlated input direction)")
    return d


def scaled_direction(direction: Sequence[complex] | np.ndarray) -> np.ndarray:
    r"""Direction scaled to ``||d~||_2 = sqrt(m)``: the per-channel factors of the correlated line.

    ``d~ = sqrt(m) d / ||d||_2``, so the correlated line with scale ``gamma`` drives channel ``c``
    with cosine amplitude ``gamma |d~_c|`` (relative to the base amplitude) and phase offset
    ``arg d~_c - arg d~_1`` (2.73), (2.77).  ``[1 1]`` is returned unchanged; a unit vector is
    multiplied by ``sqrt(m)``.

    Parameters
    ----------
    direction : array_like, shape (m,)
        Nonzero, finite input direction (real or complex, any norm).

    Returns
    -------
    numpy.ndarray
        Shape ``(m,)``, dimensionless.
    """
    d = np.asarray(direction)
    d = _check_direction(d, d.size)
    return np.sqrt(d.size) * d / np.linalg.norm(d)


def low_gain_direction(K: Sequence[Sequence[float]] | np.ndarray) -> np.ndarray:
    """Unit input direction of the smallest singular value of ``K``.

    The right singular vector ``v_k`` (``k = min(n, m)``, last column of ``V`` in
    ``K = U S V^H``).  Its sign (for complex ``K``, its phase) is fixed so that the first nonzero
    component is real and negative, matching the second column ``[-0.7077, -0.7066]`` of ``V`` in
    (2.48) for Model0.

    Parameters
    ----------
    K : array_like, shape (n, m)
        Finite gain matrix (real or complex).

    Returns
    -------
    numpy.ndarray
        Shape ``(m,)``, unit 2-norm.
    """
    Ka = _unit_scale(_check_gain(K))
    _, _, Vh = np.linalg.svd(Ka)
    v = np.conj(Vh[min(Ka.shape) - 1])
    first = v[np.flatnonzero(np.abs(v) > 1e-14 * np.abs(v).max())[0]]
    v = -v * np.conj(first) / abs(first)
    return v.real.copy() if not np.iscomplexobj(Ka) else v


def output_gammas(
    K: Sequence[Sequence[complex]] | np.ndarray,
    direction: Sequence[complex] | np.ndarray,
    *,
    uncorrelated_amplitude: float | Sequence[float] | np.ndarray = 1.0,
    center: Center = "geometric",
) -> np.ndarray:
    r"""Per-output scale ``gamma_j`` that centres the correlated output power of output ``j``.

    ``gamma_j = M_c(|K_jc| A_c) / |(K d~)_j|`` with ``d~`` from :func:`scaled_direction` and
    ``M_c`` the ``center`` mean over the channels: geometric (default; centre in dB of the
    uncorrelated output powers), arithmetic or harmonic mean of the amplitudes.

    Parameters
    ----------
    K : array_like, shape (n, m)
        Gain matrix or frequency response (output units per input unit), finite.
    direction : array_like, shape (m,)
        Correlated input direction, nonzero (any norm; only its direction matters).
    uncorrelated_amplitude : float or array_like, shape (m,)
        Cosine amplitude ``A_c > 0`` of each channel's uncorrelated line, relative to the base
        amplitude of the correlated line.  Default 1.
    center : {"geometric", "arithmetic", "harmonic"}
        Mean used for the centre of the uncorrelated output amplitudes.

    Returns
    -------
    numpy.ndarray
        Shape ``(n,)``, dimensionless ``gamma_j >= 0``.

    Raises
    ------
    ValueError
        For a bad ``K``, ``direction``, ``uncorrelated_amplitude`` or ``center``, or when
        ``(K d)_j = 0`` for some output (no finite ``gamma`` reaches it).
    """
    Ka = _check_gain(K)
    n, m = Ka.shape
    Ka = _unit_scale(Ka)  # gamma_j is invariant under K -> c K
    d = scaled_direction(_check_direction(direction, m))
    try:
        A = np.broadcast_to(np.asarray(uncorrelated_amplitude, dtype=float), (m,))
    except ValueError as exc:
        raise InputError(
            f"uncorrelated_amplitude must be a scalar or have length m = {m}, got {uncorrelated_amplitude!r}"
        ) from exc
    if not np.all(np.isfinite(A)) or np.any(A <= 0):
        raise InputError(f"uncorrelated_amplitude must be finite and > 0, got {A.tolist()}")
    require_choice("center", center, _CENTERS)
    amp = np.abs(Ka) * A[None, :]  # uncorrelated output amplitudes |K_jc| A_c, shape (n, m)
    if center == "geometric":
        num = np.prod(amp, axis=1) ** (1.0 / m)
    elif center == "arithmetic":
        num = amp.mean(axis=1)
    else:
        with np.errstate(divide="ignore"):
            num = np.where(np.all(amp > 0, axis=1), 1.0 / np.mean(1.0 / amp, axis=1), 0.0)
    y = np.abs(Ka @ d)  # correlated output amplitudes per unit gamma, shape (n,)
    tiny = 1e-14 * max(float(np.abs(Ka).max()), np.finfo(float).tiny)
    if np.any(y <= tiny):
        j = int(np.flatnonzero(y <= tiny)[0])
        raise InputError(
            f"direction gives (K @ direction)[{j}] = 0: output {j} is not excited by the correlated "
            "line, so no finite gamma satisfies (2.76)"
        )
    return num / y


def gamma_range(
    K: Sequence[Sequence[complex]] | np.ndarray,
    direction: Sequence[complex] | np.ndarray | None = None,
    *,
    uncorrelated_amplitude: float | Sequence[float] | np.ndarray = 1.0,
    center: Center = "geometric",
) -> tuple[float, float]:
    r"""Range ``[gamma_min, gamma_max]`` of the correlated-harmonic scale per (2.76).

    ``gamma_min = min_j gamma_j`` and ``gamma_max = max_j gamma_j`` with
    ``gamma_j = (prod_c |K_jc| A_c)^(1/m) / |(K d~)_j|``, ``d~ = sqrt(m) d / ||d||_2`` (module
    docstring): at ``gamma = gamma_j`` the correlated output power of output ``j`` sits at the dB
    centre of its uncorrelated output powers, inside the interval of (2.76).

    Parameters
    ----------
    K : array_like, shape (n, m)
        Gain matrix (or frequency response), finite, output units per input unit.
    direction : array_like, shape (m,), optional
        Correlated input direction, nonzero, any norm.  Default: :func:`low_gain_direction` of K.
    uncorrelated_amplitude : float or array_like, shape (m,)
        Uncorrelated line amplitude per channel relative to the correlated base amplitude (> 0).
    center : {"geometric", "arithmetic", "harmonic"}
        Centre of the uncorrelated amplitudes; ``"geometric"`` reproduces the thesis.

    Returns
    -------
    tuple of float
        ``(gamma_min, gamma_max)``, dimensionless, ``0 <= gamma_min <= gamma_max``.

    Examples
    --------
    >>> K = [[87.8, -86.4], [108.2, -109.6]]          # Model0 (2.46)
    >>> [round(g, 2) for g in gamma_range(K)]          # (2.78)
    [56.68, 88.6]
    >>> [round(g, 2) for g in gamma_range(K, [1, 1])]  # (2.79)
    [62.21, 77.78]
    """
    Ka = _check_gain(K)
    d = low_gain_direction(Ka) if direction is None else direction
    g = output_gammas(Ka, d, uncorrelated_amplitude=uncorrelated_amplitude, center=center)
    return float(g.min()), float(g.max())


def gamma_range_envelope(
    K: Sequence[Sequence[float]] | np.ndarray,
    direction: Sequence[float] | np.ndarray | None = None,
    *,
    half_width: float,
    center: Center = "geometric",
) -> tuple[tuple[float, float], tuple[float, float]]:
    """Spread of :func:`gamma_range` when every entry of ``K`` moves by up to ``half_width``.

    Used to judge a printed range against a gain matrix printed to a few decimals: ``K`` rounded to
    ``p`` decimals has ``half_width = 0.5 * 10**-p``.  Every entry is set to ``K_jc + s half_width``,
    ``s in {-1, 0, 1}`` (all ``3**(n m)`` combinations); with ``direction=None`` the low-gain
    direction is recomputed for each perturbed matrix, as the author would have.

    Parameters
    ----------
    K : array_like, shape (n, m)
        Real, finite gain matrix with ``n * m <= 9``.
    direction : array_like, shape (m,), optional
        Fixed direction; default: low-gain direction of each perturbed ``K``.
    half_width : float
        Perturbation per entry, >= 0, same units as ``K``.
    center : {"geometric", "arithmetic", "harmonic"}
        As in :func:`gamma_range`.

    Returns
    -------
    tuple
        ``((lo_min, lo_max), (hi_min, hi_max))``: ranges of ``gamma_min`` and ``gamma_max``.
    """
    Ka = _check_gain(K)
    if np.iscomplexobj(Ka):
        raise InputError("K must be real for gamma_range_envelope")
    if Ka.size > 9:
        raise InputError(f"K must have at most 9 entries for gamma_range_envelope, got {Ka.size}")
    h = require_finite("half_width", half_width)
    if not h >= 0.0:
        raise InputError(f"half_width must be finite and >= 0, got {half_width!r}")
    los: list[float] = []
    his: list[float] = []
    for s in itertools.product((-1.0, 0.0, 1.0), repeat=Ka.size):
        Kp = Ka + h * np.reshape(s, Ka.shape)
        lo, hi = gamma_range(Kp, direction, center=center)
        los.append(lo)
        his.append(hi)
    return (min(los), max(los)), (min(his), max(his))
